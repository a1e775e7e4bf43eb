#pragma once
// Ground-only fusion (docs/fusion.md, "The ground reference"): rate models fitted to the whole
// capture by maximum likelihood, and a fixed-interval Rauch-Tung-Striebel smoother of the rate
// that uses both sides of every sample, in bounded memory.
//
// The array enters through its BLUE z = w^T y (w = R^-1 1 / 1^T R^-1 1). With D any (N-1) x N
// difference matrix (D 1 = 0), y -> (z, D y) is invertible and cov(w^T n, D n) = w^T R D^T = 0,
// so the likelihood factors into p(z | rate + w^T b) p(D y | D b): the differences carry no
// rate. The smoother of z is therefore the exact posterior of the rate whenever the common bias
// w^T b is a priori independent of the differential biases (equal drifts and priors, or
// Q_b w and P_0 w proportional to 1), and drops only that prior link otherwise.
#include <Eigen/Core>
#include <array>
#include <cstddef>
#include <functional>
#include <limits>
#include <optional>
#include <span>
#include <vector>

#include "gyrofuse/core/model.hpp"
#include "gyrofuse/core/step_series.hpp"

namespace gyrofuse::core {

/// The rate of the BLUE z = rate + c + v, c = w^T b the common bias. The rate follows continuous
/// white-noise jerk (the "Wiener process acceleration" model, Bar-Shalom, Li & Kirubarajan 2001,
/// sec. 6.2.3) and c a random walk: state [rate_dps, accel_dps_per_s, common_bias_dps],
///   F = [1 dt 0; 0 1 0; 0 0 1],  Q = q [dt^3/3 dt^2/2 0; dt^2/2 dt 0; 0 0 0] + diag(0, 0, q_c),
///   h = [1 0 1],  q = jerk PSD in deg^2/s^5,  q_c = w^T Q_b w,  P_0 = diag(p0_rate, p0_accel, w^T P_0b w).
/// Coloured: a fourth state s, the coloured part of the BLUE's noise, s(k+1) = phi s(k) + u with
/// stationary variance ar_var (docs/fusion.md, "Coloured noise"); h = [1 0 1 1], and v is the
/// white part only.
/// T is double for one series, or a vector of several lanes' parameters that the smoother steps
/// at once (the recursions below are written once for both).
template <bool Coloured, typename T = double>
struct BasicJerkRateSystem {
  static constexpr int kStates = Coloured ? 4 : 3;
  static constexpr int kRate = 0;
  static constexpr int kAccel = 1;
  static constexpr int kBias = 2;
  static constexpr int kColoured = 3;  ///< only when Coloured
  static constexpr std::array<double, kStates> kObservation = [] {
    std::array<double, kStates> h{};
    h.fill(1.0);
    h[kAccel] = 0.0;
    return h;
  }();
  using State = Eigen::Matrix<double, kStates, 1>;
  using Cov = Eigen::Matrix<double, kStates, kStates>;

  T dt_s = 0.01;
  T p0_rate_dps2 = 1.0;
  T p0_accel_dps2_per_s2 = 1.0e4;  ///< diffuse: (100 deg/s^2)^2
  T p0_bias_dps2 = 0.0;            ///< of the common bias
  T q_bias_dps2 = 0.0;             ///< the common bias's random walk per step
  T ar_coeff = 0.0;                ///< phi of the coloured state (Coloured only)
  T ar_var_dps2 = 0.0;             ///< its stationary variance (Coloured only)

  [[nodiscard]] Cov transition() const;
  [[nodiscard]] Cov noise(double jerk_psd_deg2_per_s5) const;
  [[nodiscard]] Cov prior() const;
  [[nodiscard]] static State observation() { return Eigen::Map<const State>(kObservation.data()); }
  /// x = F x (the smoother's inner loop, written out for this F).
  template <typename X>
  void predict_state(X& x) const {
    if constexpr (Coloured) x[kColoured] *= ar_coeff;
    x[kRate] += dt_s * x[kAccel];
  }
  /// P = F P F^T + Q(q), for any symmetric p(r, c).
  template <typename P>
  void predict_covariance(P& p, const T& jerk_psd_deg2_per_s5) const {
    const T dt2 = dt_s * dt_s, p01 = p(kRate, kAccel) + dt_s * p(kAccel, kAccel);
    if constexpr (Coloured) {
      const T rate_s = ar_coeff * (p(kRate, kColoured) + dt_s * p(kAccel, kColoured));
      p(kColoured, kColoured) = ar_coeff * ar_coeff * p(kColoured, kColoured) + (1.0 - ar_coeff * ar_coeff) * ar_var_dps2;
      p(kAccel, kColoured) = p(kColoured, kAccel) = ar_coeff * p(kAccel, kColoured);
      p(kBias, kColoured) = p(kColoured, kBias) = ar_coeff * p(kBias, kColoured);
      p(kRate, kColoured) = p(kColoured, kRate) = rate_s;
    }
    p(kRate, kRate) += dt_s * (p(kRate, kAccel) + p01) + jerk_psd_deg2_per_s5 * dt2 * dt_s / 3.0;
    p(kRate, kAccel) = p(kAccel, kRate) = p01 + jerk_psd_deg2_per_s5 * dt2 / 2.0;
    p(kAccel, kAccel) += jerk_psd_deg2_per_s5 * dt_s;
    p(kRate, kBias) = p(kBias, kRate) = p(kRate, kBias) + dt_s * p(kAccel, kBias);
    p(kBias, kBias) += q_bias_dps2;
  }
  /// The adjoint one step back (the smoother's backward pass): lambda = F^T lambda.
  template <typename X>
  void adjoint_state(X& lambda) const {
    lambda[kAccel] += dt_s * lambda[kRate];
    if constexpr (Coloured) lambda[kColoured] *= ar_coeff;
  }
  /// Lambda = F^T Lambda F, for any symmetric l(r, c): F's columns are e_rate, e_accel + dt
  /// e_rate, e_bias (and phi e_coloured), and entry (i, j) is column i^T Lambda column j.
  template <typename P>
  void adjoint_covariance(P& l) const {
    if constexpr (Coloured) {
      l(kAccel, kColoured) = ar_coeff * (l(kAccel, kColoured) + dt_s * l(kRate, kColoured));
      l(kRate, kColoured) *= ar_coeff;
      l(kBias, kColoured) *= ar_coeff;
      l(kColoured, kColoured) *= ar_coeff * ar_coeff;
    }
    l(kAccel, kAccel) += dt_s * (2.0 * l(kRate, kAccel) + dt_s * l(kRate, kRate));
    l(kRate, kAccel) += dt_s * l(kRate, kRate);
    l(kAccel, kBias) += dt_s * l(kRate, kBias);
  }
};
using JerkRateSystem = BasicJerkRateSystem<false>;
using ColouredJerkRateSystem = BasicJerkRateSystem<true>;

/// The board's own rate model (paper eq. 1-4): omega(k+1) = a omega(k) + w, var(w) = q_rate.
template <typename T = double>
struct BasicArRateSystem {
  static constexpr int kStates = 1;
  static constexpr int kRate = 0;
  static constexpr std::array<double, kStates> kObservation{1.0};
  using State = Eigen::Matrix<double, 1, 1>;
  using Cov = Eigen::Matrix<double, 1, 1>;

  T dt_s = 0.01;
  T ar_coeff = 1.0;
  T p0_rate_dps2 = 1.0;

  [[nodiscard]] Cov transition() const { return Cov::Constant(ar_coeff); }
  [[nodiscard]] Cov noise(double q_rate_dps2) const { return Cov::Constant(q_rate_dps2); }
  [[nodiscard]] Cov prior() const { return Cov::Constant(p0_rate_dps2); }
  [[nodiscard]] static State observation() { return State::Ones(); }
  template <typename X>
  void predict_state(X& x) const { x[kRate] *= ar_coeff; }
  template <typename P>
  void predict_covariance(P& p, const T& q_rate_dps2) const { p(kRate, kRate) = ar_coeff * ar_coeff * p(kRate, kRate) + q_rate_dps2; }
  template <typename X>
  void adjoint_state(X& lambda) const { lambda[kRate] *= ar_coeff; }
  template <typename P>
  void adjoint_covariance(P& l) const { l(kRate, kRate) *= ar_coeff * ar_coeff; }
};
using ArRateSystem = BasicArRateSystem<>;

/// The measurement model: z = h^T x + v (System::observation()), var(v) = var_dps2 (the BLUE's
/// variance 1 / 1^T R^-1 1).
struct RateMeasurement {
  double var_dps2 = 0.0;
};

/// The process noise of each step: `constant`, or per_step[k] for the transition into step k.
struct ProcessNoise {
  double constant = 0.0;
  std::span<const float> per_step;
  [[nodiscard]] double at(std::size_t k) const { return per_step.empty() ? constant : per_step[k]; }
};

/// One smoothed step.
struct SmoothedRate {
  double rate_dps = 0.0;
  double var_dps2 = 0.0;          ///< the smoothed variance of the rate, P_{k|n}[rate][rate]
  double accel_dps_per_s = 0.0;   ///< the smoothed acceleration (0 for the AR rate model)
};

/// Receives the smoothed steps first .. first + block.size() - 1, in time order within a
/// block and the blocks from the end of the capture to its start.
using SmoothedBlockFn = std::function<void(std::size_t first, std::span<const SmoothedRate> block)>;

/// Steps per checkpoint of the smoother: memory O(n / block + block).
inline constexpr std::size_t kSmootherBlock = 4096;

/// What the backward pass computes. A pass that reads only means (the reweighting passes) skips
/// the adjoint's covariance recursion; its means are the full pass's, bit for bit, and its
/// var_dps2 is NaN.
enum class SmoothedOutputs { kMeanAndVariance, kMeanOnly };

/// Fixed-interval smoother of z_dps (NaN: no measurement at that step; the smoother still
/// estimates it), x_0 ~ N(0, prior()): the RTS posterior (Rauch, Tung & Striebel 1965) by the
/// modified Bryson-Frazier recursion (Bierman 1977), which needs no matrix inverse since every
/// update is a scalar. A forward Kalman filter keeps one checkpoint per `block` steps; the
/// backward pass reruns each block from its checkpoint and smooths it, so no covariance
/// history of the whole capture is held. Throws Error(kBadInput) for a measurement variance
/// that is not > 0.
template <typename System>
void smooth_rate(const System& system, RateMeasurement measurement, ProcessNoise noise, std::span<const double> z_dps,
                 const SmoothedBlockFn& visit, std::size_t block = kSmootherBlock,
                 SmoothedOutputs outputs = SmoothedOutputs::kMeanAndVariance);

/// One lane of smooth_lanes: a series with its own system, measurement and process noise, read
/// a block at a time.
template <typename System>
struct SmootherLane {
  System system;
  RateMeasurement measurement;
  double constant_noise = 0.0;                  ///< the process noise when per_step is null
  const StepReader<float>* per_step = nullptr;  ///< q_k for the transition into step k
  const StepReader<double>* z_dps = nullptr;
  double z_offset_dps = 0.0;                    ///< subtracted from every z as it is read
};
/// Receives lane `lane`'s smoothed steps first .. first + block.size() - 1, in the order of
/// SmoothedBlockFn; within a block position every lane is visited in turn.
using LaneBlockFn = std::function<void(std::size_t lane, std::size_t first, std::span<const SmoothedRate> block)>;

/// smooth_rate of L series of the same length at once, step by step in lockstep: the lanes'
/// recursions are independent, so the processor overlaps what one lane's latency leaves idle.
/// Memory O(L (block + steps / block)) whatever the series' length. Each lane's output equals
/// smooth_rate's of that lane alone, bit for bit.
template <typename System, std::size_t L>
void smooth_lanes(const std::array<SmootherLane<System>, L>& lanes, const LaneBlockFn& visit, std::size_t block = kSmootherBlock,
                  SmoothedOutputs outputs = SmoothedOutputs::kMeanAndVariance);

/// Log-likelihood of z under the forward filter, from its innovations:
/// -1/2 sum (ln 2 pi S_k + nu_k^2 / S_k) (Schweppe 1965).
template <typename System>
[[nodiscard]] double innovation_log_likelihood(const System& system, RateMeasurement measurement, double process_noise,
                                               std::span<const double> z_dps);

/// A process noise fitted by maximum likelihood, with its 1-sigma from the observed information.
struct ProcessNoiseFit {
  double value = 0.0;              ///< jerk PSD (deg^2/s^5) or q_rate (deg^2/s^2 per step)
  double ln_sigma = 0.0;           ///< 1-sigma of ln(value), 1 / sqrt(-d^2 l / d(ln q)^2)
  double log_likelihood = 0.0;
  bool at_bound = false;           ///< the maximum lies on the search range's edge
};

/// The fit reads at most this many steps: a longer capture contributes kFitBlocks blocks spread
/// evenly over it, each filtered from the prior, and the log-likelihood is their sum.
inline constexpr std::size_t kFitBlocks = 16;
inline constexpr std::size_t kFitSteps = std::size_t{1} << 18;

/// Maximises the innovation log-likelihood over ln q in [ln lo, ln hi]: a grid of one point
/// per two decades, then golden-section search in the best bracket to 1e-3 in ln q.
/// z_offset_dps is subtracted from every z as it is read.
template <typename System>
[[nodiscard]] ProcessNoiseFit fit_process_noise(const System& system, RateMeasurement measurement, const StepReader<double>& z_dps,
                                                double z_offset_dps, double lo, double hi);
template <typename System>
[[nodiscard]] ProcessNoiseFit fit_process_noise(const System& system, RateMeasurement measurement, std::span<const double> z_dps,
                                                double lo, double hi) {
  return fit_process_noise(system, measurement, SpanReader<double>(z_dps), 0.0, lo, hi);
}

/// One axis as the ground smoother reads it: the BLUE per step, z = w^T y (NaN where any reading
/// is missing), and each gyro's mean over the steps where z is finite. The means carry the
/// differential biases D b, which tell the common bias w^T b apart when the biases' priors
/// differ (P_0 w not proportional to 1): the prior link the reduced model would otherwise drop.
struct BlueSeries {
  std::vector<double> z_dps;
  std::vector<double> gyro_mean_dps;
};
/// Builds one axis's BlueSeries a step at a time (blue_series, the report's grid and `fuse`).
class BlueBuilder {
 public:
  explicit BlueBuilder(const ArrayModel& model);
  /// One step's N readings in dps; a non-finite BLUE is a gap and counts in no mean.
  void add(std::span<const double> y_dps);
  /// A step without readings.
  void gap() { out_.z_dps.push_back(std::numeric_limits<double>::quiet_NaN()); }
  /// Room for this many steps, so a long series is not regrown (and briefly held twice).
  void reserve(std::size_t steps) { out_.z_dps.reserve(steps); }
  [[nodiscard]] std::size_t steps() const { return taken_ + out_.z_dps.size(); }
  /// The steps added since the last call, handed over, while the means go on accumulating: a
  /// caller that writes a long series away a block at a time holds one block.
  [[nodiscard]] std::vector<double> take_steps();
  [[nodiscard]] BlueSeries finish() &&;

 private:
  Eigen::VectorXd w_;
  BlueSeries out_;
  std::size_t used_ = 0, taken_ = 0;
};

/// samples_dps[k * N + i].
[[nodiscard]] BlueSeries blue_series(const ArrayModel& model, std::span<const double> samples_dps);

/// The common bias given the differential biases read from the gyros' means (constant biases,
/// exact as the capture grows): c_hat = w^T P_0 D^T (D P_0 D^T)^-1 D y_mean, and its variance
/// w^T P_0 w - w^T P_0 D^T (D P_0 D^T)^-1 D P_0 w, D the adjacent differences. Without a usable
/// P_0 (singular D P_0 D^T), c_hat = 0 and the prior variance w^T P_0 w.
struct CommonBiasPrior {
  double mean_dps = 0.0;
  double var_dps2 = 0.0;
};
[[nodiscard]] CommonBiasPrior common_bias_prior(const ArrayModel& model, std::span<const double> gyro_mean_dps);

/// The ground reference, `--method smoother`: the jerk model with a process noise fitted to
/// every step of the capture (docs/fusion.md). Starting from the ML fit of one jerk PSD, each
/// iteration smooths and sets q_k = max(da_k^2, mean of da^2 over +-window, floor) / dt, da_k
/// the smoothed change of acceleration into step k: iteratively reweighted least squares for a
/// scale-mixture (sparse) jerk prior, which lets the rate turn a corner within a step while it
/// averages over tens of seconds where the board holds still.
struct GroundOptions {
  int iterations = 4;                ///< reweighting passes before the final one
  double window_s = 0.1;             ///< the local mean of da^2 that keeps smooth motion smooth
  double longest_smoothing_s = 3600.0; ///< floor: q_min = r dt (2 pi / longest)^4
  /// smoother-fixed with this jerk PSD instead of the ML fit (the report's frontier sweep).
  std::optional<double> jerk_psd_deg2_per_s5;
};

/// What a ground smoother fitted, for the report.
struct GroundFit {
  ProcessNoiseFit single;            ///< the one jerk PSD of the capture (smoother-fixed); not
                                     ///< fitted (value only) when GroundOptions gives it
  double floor_deg2_per_s5 = 0.0;    ///< the adaptive smoother's q_min
  double manoeuvre_fraction = 0.0;   ///< steps whose fitted q exceeds 100 x q_min
};

/// One axis through a ground smoother: rate and its smoothed 1-sigma per step.
struct GroundSeries {
  std::vector<double> rate_dps;
  std::vector<double> sigma_dps;
  GroundFit fit;
};
enum class GroundMethod { kSmoother, kSmootherFixed };
[[nodiscard]] GroundSeries smooth_axis(const ArrayModel& model, GroundMethod method, const BlueSeries& blue,
                                       const GroundOptions& options = {});

/// The same, block by block in reverse (SmoothedBlockFn), for callers that only accumulate.
GroundFit smooth_axis_blocks(const ArrayModel& model, GroundMethod method, const BlueSeries& blue,
                             const SmoothedBlockFn& visit, const GroundOptions& options = {});

/// One axis as smooth_axes_blocks reads it: the BLUE per step (BlueSeries's z_dps) a block at a
/// time, and the gyros' means.
struct BlueAxis {
  const StepReader<double>* z_dps = nullptr;
  std::vector<double> gyro_mean_dps;
};
/// smooth_axis_blocks of several axes at once, up to three as lanes of one smoother
/// (smooth_lanes; a white and a coloured model run in separate lanes), of any length: memory
/// is a few blocks, and the adaptive smoother's per-step noise is kept in tapes from `tapes`.
/// `visit` receives (axis, first, block); one fit per axis. The axes' options may differ in
/// their jerk PSD and window, not in iterations. Each axis's output equals smooth_axis_blocks's.
std::vector<GroundFit> smooth_axes_blocks(std::span<const ArrayModel> models, GroundMethod method, std::span<const BlueAxis> blue,
                                          const LaneBlockFn& visit, std::span<const GroundOptions> options,
                                          const FloatTapes& tapes = memory_float_tape);

/// The model's AR rate with q_rate fitted by ML on the BLUE series (`--fit-rate-model`), the
/// best causal rate model of the board's form.
[[nodiscard]] ProcessNoiseFit fit_rate_walk(const ArrayModel& model, const StepReader<double>& z_dps);
[[nodiscard]] inline ProcessNoiseFit fit_rate_walk(const ArrayModel& model, std::span<const double> z_dps) {
  return fit_rate_walk(model, SpanReader<double>(z_dps));
}

}  // namespace gyrofuse::core
