#pragma once
// Reproducible simulator of an N-gyro, 3-axis array (docs/simulator.md).
// Noise terms follow IEEE Std 952-1997 Annex C: white rate noise from the ARW, bias
// instability approximated by a sum of first-order Gauss-Markov processes, rate random walk,
// a constant bias, a scale-factor error and quantisation to an LSB.
#include <array>
#include <cstdint>
#include <random>
#include <span>
#include <string>
#include <utility>
#include <vector>

#include "gyrofuse/core/board.hpp"
#include "gyrofuse/core/model.hpp"

namespace gyrofuse::core {

/// How one chip's bias and scale factor follow temperature (docs/thermal.md), per chip axis.
/// With x = T_e - T0 for the sense element's temperature T_e:
///   bias += c1 x + c2 x^2 + h d / 2,   scale factor *= 1 + s x 1e-6,
/// where d is +1 while T_e rises and -1 while it falls (a play hysteresis of width h).
struct GyroThermalSpec {
  using PerAxis = std::array<double, 3>;
  PerAxis bias_dps_per_c{0.0, 0.0, 0.0};
  PerAxis bias_dps_per_c2{0.0, 0.0, 0.0};
  PerAxis scale_ppm_per_c{0.0, 0.0, 0.0};
  PerAxis hysteresis_dps{0.0, 0.0, 0.0};
  double lag_s = 0.0;           ///< first-order lag of the chip behind the board
  double self_heating_c = 0.0;  ///< the chip's rise above the board once warm
  double element_lag_s = 0.0;   ///< first-order lag of the sense element behind the chip's sensor
};

/// The board's temperature against time: soak:T, ramp:FROM:TO:RATE (degC, degC/min, then held),
/// cycle:LO:HI:RATE:N (N round trips LO -> HI -> LO, then held) or a table t_s,temp_c.
struct ThermalProfile {
  enum class Kind { kNone, kSoak, kRamp, kCycle, kTable };
  Kind kind = Kind::kNone;      ///< kNone: no temperature is simulated (a constant 25 degC is sent)
  double from_c = 25.0, to_c = 25.0;
  double rate_c_per_min = 1.0;
  int cycles = 1;
  std::vector<double> table_t_s, table_temp_c;  ///< linearly interpolated, ends held
  [[nodiscard]] bool enabled() const { return kind != Kind::kNone; }
  [[nodiscard]] double temperature_c(double t_s) const;
};

/// One chip: its noise per chip axis x, y, z, and how it sits on the board.
struct GyroNoiseSpec {
  using PerAxis = std::array<double, 3>;
  PerAxis arw_deg_per_sqrt_h{0.0, 0.0, 0.0};
  PerAxis bias_instability_deg_per_h{0.0, 0.0, 0.0};
  PerAxis rrw_deg_per_h_per_sqrt_h{0.0, 0.0, 0.0};
  PerAxis bias_dps{0.0, 0.0, 0.0};          ///< constant bias
  PerAxis scale_factor_ppm{0.0, 0.0, 0.0};
  /// Scale-factor nonlinearity and asymmetry of each chip axis, on its rate r (deg/s) after K:
  /// r (1 + q r 1e-6 + sgn(r) a / 2 1e-6), q in ppm per deg/s (a quadratic term: q F ppm of
  /// full scale F on symmetric plateaus up to F) and a the asymmetry (k+ - k-) / k in ppm.
  PerAxis scale_quadratic_ppm_per_dps{0.0, 0.0, 0.0};
  PerAxis scale_asymmetry_ppm{0.0, 0.0, 0.0};
  /// Small rotation of the chip away from its nominal mounting, about board x, y, z.
  PerAxis misalignment_deg{0.0, 0.0, 0.0};
  /// Nominal mounting, rate_board = M rate_chip: a signed permutation (a chip turned or on the
  /// underside); the model the simulator writes carries it. The noise correlations across
  /// gyros hold in the board frame, so that the per-axis model describes them exactly.
  Mounting mounting = Mounting::Identity();
  GyroThermalSpec thermal;  ///< applies when the spec has a thermal profile
};

enum class MotionKind { kStatic, kSteps, kSine, kChirp, kTable, kPositions, kTurns };

/// One segment of the motion profile, applied to the axes in axes_mask (bit 0 = x).
struct MotionSegment {
  MotionKind kind = MotionKind::kStatic;
  double duration_s = 0.0;         ///< 0: lasts to the end of the run
  double amplitude_dps = 0.0;
  double frequency_hz = 0.0;       ///< sine; chirp start frequency
  double end_frequency_hz = 0.0;   ///< chirp end frequency (linear sweep over the segment)
  double step_period_s = 10.0;     ///< steps: the rate alternates 0, +A, 0, -A every period
  std::vector<double> table_t_s;   ///< turntable profile, linearly interpolated, relative
  std::vector<double> table_rate_dps;  ///< to the segment start; the last value is held
  /// positions: `poses` rests of dwell_s, with a turn of turn_deg in turn_s between each two
  /// (a half-sine rate), about the axes of axes_mask in turn. turns: the same rests, with hand
  /// turns of exactly turn_deg between them, about the axes of axes_mask in turn, each axis
  /// turned one way and then back (a raised-cosine rate, smooth at both ends, so that the
  /// samples' sum is the turn's angle to well below 1 ppm).
  int poses = 20;
  double dwell_s = 23.0;
  double turn_s = 2.0;
  double turn_deg = 90.0;
  unsigned axes_mask = 1;
};

/// Positions and turns: rests with turns between them, about the axes of the mask in turn.
[[nodiscard]] constexpr bool is_posed(MotionKind kind) { return kind == MotionKind::kPositions || kind == MotionKind::kTurns; }

/// The segment's length in s: positions and turns compute it from their poses; 0 lasts to the end.
[[nodiscard]] double segment_duration(const MotionSegment& segment);
/// A programme's length in s: its segments' lengths summed.
[[nodiscard]] double programme_duration(std::span<const MotionSegment> programme);

/// A rate-table programme (IEEE Std 952 rate transfer test): about each axis of axes_mask in
/// turn, plateaus of +-5, 10, 20, 50, 100, 200 and 300 deg/s of plateau_s each, reached by 0.5 s
/// ramps, with a rest of rest_s before each and after the last; one table segment per axis.
[[nodiscard]] std::vector<MotionSegment> rate_step_programme(unsigned axes_mask, double plateau_s = 10.0, double rest_s = 15.0);

/// The digital low-pass filter a chip runs on its samples before it outputs them (datasheets
/// give it as a bandwidth or a window length), at the output rate. Each chip axis has its own.
struct LowPassSpec {
  enum class Kind { kNone, kFirstOrder, kBartlett };
  Kind kind = Kind::kNone;
  /// kFirstOrder: y_k = a y_(k-1) + (1 - a) x_k, a = exp(-2 pi cutoff_hz dt); on white noise
  /// an AR(1) of lag-1 correlation a and variance (1 - a) / (1 + a) of the input's.
  double cutoff_hz = 0.0;
  /// kBartlett: two moving averages of `taps` samples in cascade, a triangular window of
  /// 2 taps - 1 samples (the ADIS1640x's averaging filter); lag-1 correlation 1 - 1.5 / (taps^2 + 0.5).
  int taps = 0;
  [[nodiscard]] bool enabled() const { return kind != Kind::kNone; }
  /// The filter's impulse response at the sample rate (first order: truncated at 1e-12).
  [[nodiscard]] std::vector<double> impulse_response(double dt_s) const;
};

/// A chip axis's filter state.
class LowPassFilter {
 public:
  LowPassFilter(const LowPassSpec& spec, double dt_s);
  /// The filtered value after input x; the first input fills the history (no start transient).
  double step(double x);

 private:
  std::vector<double> h_, history_;  ///< FIR taps (Bartlett), newest input first
  double a_ = 0.0, y_ = 0.0;
  bool started_ = false;
};

struct SimulationSpec {
  double rate_hz = 100.0;
  double duration_s = 60.0;
  std::uint64_t seed = 1;
  std::vector<GyroNoiseSpec> gyros;
  double rho_white = 0.0;
  double rho_bias = 0.0;
  double lsb_dps = 0.0;                  ///< quantisation step; 0 disables it
  LowPassSpec lowpass;                   ///< every chip's filter, before the quantisation
  std::string gyro_part;                 ///< the part a board of this spec announces (<= 16 bytes); empty: unnamed
  double clock_jitter_s = 0.0;           ///< 1-sigma of each sample instant about its nominal time
  double bias_corr_time_min_s = 30.0;    ///< Gauss-Markov time constants span [min, max]
  double bias_corr_time_max_s = 3000.0;
  bool earth_rate = false;
  double latitude_deg = 0.0;             ///< board level, x north, y east, z down
  std::vector<MotionSegment> motion;     ///< empty: static
  ThermalProfile thermal;
  double thermal_reference_c = 25.0;     ///< T0 of the thermal coefficients
  double temperature_noise_c = 0.02;     ///< 1-sigma of each temperature reading, before its 0.01 degC step
};

/// Returns an empty string when usable, else a message naming the field.
[[nodiscard]] std::string validate(const SimulationSpec& spec);

/// Gauss-Markov components used to approximate a bias-instability floor.
struct GaussMarkovBank {
  std::vector<double> corr_time_s;
  double sigma_per_unit_b = 0.0;  ///< sigma of each component per 1 dps of B
};
/// Time constants two per decade over [min, max]; equal variances scaled so that the
/// maximum of their summed Allan deviation equals 0.664 B (IEEE 952 flicker floor).
[[nodiscard]] GaussMarkovBank bias_instability_bank(double min_s, double max_s);

/// Closed-form Allan variance of a first-order Gauss-Markov process of variance var and
/// correlation time t_s, averaged over tau_s:
///   (var T^2 / tau^2) (2 tau/T - 3 + 4 e^{-tau/T} - e^{-2 tau/T}).
[[nodiscard]] double gauss_markov_avar(double var, double t_s, double tau_s);

/// Deterministic standard normal draws (Marsaglia polar method on mt19937_64), identical on
/// every platform for a given seed, unlike std::normal_distribution.
class NormalSource {
 public:
  explicit NormalSource(std::uint64_t seed) : engine_(seed) {}
  double next();

 private:
  std::mt19937_64 engine_;
  double spare_ = 0.0;
  bool has_spare_ = false;
};

class ArraySimulator {
 public:
  explicit ArraySimulator(SimulationSpec spec);  ///< throws Error(kBadInput)

  [[nodiscard]] int gyro_count() const { return n_; }
  [[nodiscard]] long long sample_count() const { return total_; }
  [[nodiscard]] double dt_s() const { return dt_s_; }
  [[nodiscard]] const SimulationSpec& spec() const { return spec_; }

  /// Produces the next sample: truth_dps[axis] in the board frame and measured_dps[axis * N +
  /// gyro] on each chip's own axes, at t_s (jittered when clock_jitter_s > 0).
  /// Returns false when the run is over.
  bool next(double& t_s, std::array<double, 3>& truth_dps, std::span<double> measured_dps);

  /// The fusion model that matches this spec (docs/simulator.md), per board axis, with the
  /// chips' nominal mounting: the white noise and the rate random walk exactly, the
  /// Gauss-Markov bias as the random walk with the same per-step increment variance, and a
  /// rate model fitted to the motion.
  [[nodiscard]] BoardModel true_model() const;

  /// Each chip's temperature reading at the last sample, in 0.01 degC steps; empty without a
  /// thermal profile.
  [[nodiscard]] std::span<const double> temperatures_c() const { return reading_c_; }

  /// Truth at time t_s for one axis: the motion profile plus the Earth rate.
  [[nodiscard]] double truth_rate(double t_s, int axis) const;

  /// Gyro i's true transfer matrix, chip output per board rate (scale factor x misalignment x
  /// nominal mounting), what a rate-table calibration estimates.
  [[nodiscard]] const Eigen::Matrix3d& transfer_matrix(int gyro) const { return chip_from_board_[static_cast<std::size_t>(gyro)]; }

 private:
  SimulationSpec spec_;
  int n_ = 0;
  double dt_s_ = 0.0;
  long long total_ = 0;
  long long k_ = 0;
  GaussMarkovBank bank_;
  std::vector<double> white_chol_;  ///< lower Cholesky factor of C(rho_white), N x N
  std::vector<double> bias_chol_;   ///< lower Cholesky factor of C(rho_bias), N x N
  std::vector<double> gm_state_;    ///< [axis][component][gyro]
  std::vector<double> gm_phi_;
  std::vector<double> gm_drive_;    ///< [axis][component][gyro]
  std::vector<Eigen::Matrix3d> chip_from_board_;  ///< per gyro: scale x misalignment x nominal mounting
  /// Per gyro and board axis a: the chip axis that reads it, and the sign it reads it with.
  std::vector<std::array<std::pair<size_t, double>, 3>> chip_axis_;
  std::vector<double> rw_state_;    ///< [axis][gyro]
  /// Per gyro: the chip's and the sense element's temperatures, the reading, the hysteresis side.
  std::vector<double> chip_c_, element_c_, reading_c_;
  std::vector<int> rising_;
  std::vector<LowPassFilter> lowpass_;  ///< [chip axis][gyro]; empty without one
  void step_temperatures(double t_s);
  NormalSource normal_;
};

}  // namespace gyrofuse::core
