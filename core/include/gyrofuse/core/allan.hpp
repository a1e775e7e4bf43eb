#pragma once
// Overlapping Allan, modified Allan, overlapping Hadamard and total deviations with confidence
// intervals from Greenhall's EDF, and the IEEE Std 952-1997 Annex C noise readings
// (docs/allan.md).
#include <Eigen/Core>
#include <limits>
#include <optional>
#include <span>
#include <string>
#include <vector>

#include "gyrofuse/core/step_series.hpp"

namespace gyrofuse::core {

enum class TauGrid { kOctave, kDense, kAll };

struct AllanPoint {
  double tau_s = 0.0;
  double adev = 0.0;       ///< in the unit of the input series (dps for rates)
  double ci_lo = 0.0;      ///< lower bound of the confidence interval, same unit
  double ci_hi = 0.0;
  long long n_windows = 0; ///< overlapping windows of 2 tau free of missing samples
  double edf = 0.0;        ///< equivalent degrees of freedom used for the interval
  int alpha = 0;           ///< power-law noise exponent of the rate, S_y ~ f^alpha, for the EDF
  /// Total deviation (NIST SP 1065 eq. 25, bias-corrected for alpha) and its interval, where
  /// the ADEV has fewer than 8 independent windows (m > n / 16) and the series has no gaps;
  /// NaN elsewhere.
  double totdev = kNan, totdev_ci_lo = kNan, totdev_ci_hi = kNan, totdev_edf = kNan;
  static constexpr double kNan = std::numeric_limits<double>::quiet_NaN();
};

struct AllanCurve {
  std::vector<AllanPoint> points;
  double confidence = 0.683;  ///< two-sided coverage of [ci_lo, ci_hi]
};

/// Name of the confidence-interval method written to the outputs.
inline constexpr const char* kAllanCiMethod =
    "chi-squared with the EDF of Greenhall & Riley (2003); noise type by the lag-1 autocorrelation "
    "(Riley & Greenhall 2004), non-increasing in tau, by the local slope beyond 30 averages";

/// Overlapping Allan deviation of a rate series sampled every tau0_s, computed from the
/// long-double cumulative sum of the mean-removed series (O(N) per tau). NaN samples are
/// missing: no window that contains one is used. Throws Error(kBadInput) when fewer than
/// 3 samples or tau0_s <= 0.
/// @note NIST SP 1065 eq. (14); IEEE Std 952-1997 Annex C eq. (C.1).
[[nodiscard]] AllanCurve overlapping_adev(std::span<const double> rate, double tau0_s,
                                          TauGrid grid = TauGrid::kOctave, double confidence = 0.683);

/// A deviation other than the ADEV on its own tau grid, with Greenhall intervals.
struct DeviationCurve {
  std::vector<double> tau_s, dev, ci_lo, ci_hi, edf;  ///< dev and bounds in the input's unit
  std::vector<long long> n_windows;
  std::vector<int> alpha;
  double confidence = 0.683;
};

/// Modified Allan deviation (NIST SP 1065 eq. 15) on the same grid, from the same prefix sums:
/// the second differences d_i = theta_{i+2m} - 2 theta_{i+m} + theta_i are summed over m
/// consecutive windows before squaring, which separates white from flicker phase noise.
/// One value per tau with m <= (n - 1) / 3; a tau whose every window has a gap is left out.
[[nodiscard]] DeviationCurve modified_adev(std::span<const double> rate, double tau0_s, TauGrid grid = TauGrid::kOctave,
                                           double confidence = 0.683);

/// Overlapping Hadamard deviation (NIST SP 1065 eq. 18): third differences of the angle, so a
/// constant rate ramp (a thermal bias drift) cancels. m <= (n - 1) / 3.
[[nodiscard]] DeviationCurve overlapping_hdev(std::span<const double> rate, double tau0_s, TauGrid grid = TauGrid::kOctave,
                                              double confidence = 0.683);

/// The averaging factors m of a grid for n samples (m <= (n - 1) / 2).
[[nodiscard]] std::vector<long long> tau_factors(long long n, TauGrid grid);

/// The three deviations at given averaging factors instead of a grid's: each m >= 1 and
/// increasing (tau = m tau0_s); factors the deviation cannot reach for n samples are left out.
/// Error(kBadInput) for factors out of order or below 1.
[[nodiscard]] AllanCurve overlapping_adev(std::span<const double> rate, double tau0_s, std::span<const long long> factors,
                                          double confidence = 0.683);
[[nodiscard]] DeviationCurve modified_adev(std::span<const double> rate, double tau0_s, std::span<const long long> factors,
                                           double confidence = 0.683);
[[nodiscard]] DeviationCurve overlapping_hdev(std::span<const double> rate, double tau0_s, std::span<const long long> factors,
                                              double confidence = 0.683);

/// Overlapping Allan covariance of two equally sampled series at averaging factor m
/// (Vaccaro & Zaki 2017), in unit^2. NaN in either series marks the sample missing.
[[nodiscard]] double allan_covariance(std::span<const double> a, std::span<const double> b, long long m);

/// The overlapping Allan covariance of every two of `n` channels at factor m, [i, j] in unit^2
/// (the diagonal is each channel's Allan variance), from `count` rows read a block at a time:
/// one pass for the means, then one with three cursors (lags 0, m, 2m), each integrating the
/// rows as it reads them, so nothing grows with `count`. A window counts for a pair when neither
/// channel has a gap (NaN) in it; NaN where a pair has none. Each channel's integral removes
/// its own mean, which cancels in a whole window.
[[nodiscard]] Eigen::MatrixXd allan_covariances(const RowBlocks& rows, std::size_t count, int n, long long m);

/// The same deviations of a series read in blocks, for one too long to hold (a week of 100 Hz
/// samples is 484 MB): the series is read twice, and its integral (with gaps, its gap counts
/// too) goes to tapes made by `tapes`, which the sums read at their lags (m, 2m, 3m) with one
/// cursor each. Equal to the forms above to the bit. The ACF noise identification keeps the
/// integral at its block edges as it is written: at most 65,537 values per factor.
[[nodiscard]] AllanCurve overlapping_adev(const StepReader<double>& rate, double tau0_s, TauGrid grid, const DoubleTapes& tapes,
                                          double confidence = 0.683);
[[nodiscard]] AllanCurve overlapping_adev(const StepReader<double>& rate, double tau0_s, std::span<const long long> factors,
                                          const DoubleTapes& tapes, double confidence = 0.683);
[[nodiscard]] DeviationCurve modified_adev(const StepReader<double>& rate, double tau0_s, TauGrid grid, const DoubleTapes& tapes,
                                           double confidence = 0.683);
[[nodiscard]] DeviationCurve modified_adev(const StepReader<double>& rate, double tau0_s, std::span<const long long> factors,
                                           const DoubleTapes& tapes, double confidence = 0.683);
[[nodiscard]] DeviationCurve overlapping_hdev(const StepReader<double>& rate, double tau0_s, TauGrid grid, const DoubleTapes& tapes,
                                              double confidence = 0.683);
[[nodiscard]] DeviationCurve overlapping_hdev(const StepReader<double>& rate, double tau0_s, std::span<const long long> factors,
                                              const DoubleTapes& tapes, double confidence = 0.683);

/// Quantile of the chi-squared distribution with (real) dof degrees of freedom.
[[nodiscard]] double chi2_quantile(double p, double dof);

/// The variance an EDF is for: difference order d = 2 (Allan) or 3 (Hadamard), filter F = m
/// (plain) or 1 (modified), stride S = m (overlapping).
enum class Estimator { kOverlappingAllan, kModifiedAllan, kOverlappingHadamard };
[[nodiscard]] int difference_order(Estimator estimator);

/// Equivalent degrees of freedom of an overlapping estimator at averaging factor m that sums
/// `terms` squared differences, for rate noise S_y(f) ~ f^alpha (alpha + 2 d > 1, alpha <= 2).
/// White phase noise (alpha = 2) of the unmodified variances is counted exactly; the rest is
/// Greenhall's algorithm. Throws Error(kBadInput) for an alpha outside its domain.
/// @note C. A. Greenhall and W. J. Riley, "Uncertainty of stability variances based on finite
/// differences", 35th PTTI, 2003, eq. (7)-(13) and Tables 1-3; NIST SP 1065 §5.3.
[[nodiscard]] double greenhall_edf(Estimator estimator, int alpha, long long m, long long terms);

/// Averages of the rate over tau needed for the ACF noise identification.
inline constexpr size_t kMinAcfAverages = 30;

/// Power-law exponent alpha of the rate from its non-overlapping averages over tau (NaN where a
/// block has a gap): linear trend removed, then differenced until the lag-1 autocorrelation
/// r1 gives rho = r1 / (1 + r1) < 0.25 or max_differences is reached; alpha = -2 (rho + d).
/// nullopt with fewer than kMinAcfAverages averages.
/// @note W. J. Riley and C. A. Greenhall, "Power law noise identification using the lag 1
/// autocorrelation", 18th EFTF, 2004.
[[nodiscard]] std::optional<double> acf_noise_alpha(std::span<const double> block_means, int max_differences);

/// Integer noise types of one curve's points in tau order. A gyro's noise follows the order
/// quantization (+2), angle random walk (0), bias instability (-1), rate random walk (-2), so
/// the ACF estimates are fitted non-increasing in tau (weighted by their averages) and rounded;
/// points without an ACF estimate take their slope estimate, held within one step below the
/// previous point's type. Types lie in [alpha_min, 2].
[[nodiscard]] std::vector<int> gyro_noise_types(const std::vector<std::optional<double>>& acf_alpha,
                                                const std::vector<double>& weight,
                                                const std::vector<double>& slope_alpha, int alpha_min);

/// Local log-log slope of a curve at each point (central where it can be).
[[nodiscard]] std::vector<double> log_log_slopes(const std::vector<double>& tau_s, const std::vector<double>& dev);

/// A fitted straight line of fixed slope on the log-log plot, over the tau range it holds.
struct SlopeReading {
  double value = 0.0;        ///< the coefficient, in the unit given by its name in NoiseReadings
  double tau_lo_s = 0.0;     ///< tau range of the points used
  double tau_hi_s = 0.0;
  int points = 0;
  double rel_uncertainty = 0.0;  ///< 1-sigma relative uncertainty from the points' EDF
  bool upper_bound = false;      ///< the value bounds the term from above; it was not seen
  bool from_total_deviation = false;  ///< read on the total deviation at the longest tau
};

/// IEEE Std 952-1997 Annex C readings of a rate series in dps.
struct NoiseReadings {
  std::optional<SlopeReading> arw_deg_per_sqrt_h;         ///< -1/2 line at tau = 1 s
  std::optional<SlopeReading> bias_instability_deg_per_h; ///< flat minimum / 0.664 (or its bound)
  double bias_instability_tau_s = 0.0;                     ///< tau of that minimum
  std::optional<SlopeReading> rrw_deg_per_h_per_sqrt_h;   ///< +1/2 line at tau = 3 s
  std::optional<SlopeReading> quantization_deg;           ///< -1 line at tau = sqrt(3) s
  std::string bias_instability_note;                       ///< why B is absent or only bounded
  /// Second opinion: weighted non-negative least squares of
  /// AVAR = 3 Q^2 / tau^2 + N^2 / tau + (2 ln 2 / pi) B^2 + K^2 tau / 3.
  struct Combined {
    double quantization_deg = 0.0;
    double arw_deg_per_sqrt_h = 0.0;
    double bias_instability_deg_per_h = 0.0;
    double rrw_deg_per_h_per_sqrt_h = 0.0;
  } combined;
};

/// N as a continuous-time white-rate density (Kalibr's gyroscope_noise_density):
/// 1 deg/sqrt(h) = (pi/180) rad / (60 sqrt(s)) = (pi/180) / 60 rad/s/sqrt(Hz).
[[nodiscard]] constexpr double arw_rad_per_s_per_sqrt_hz(double arw_deg_per_sqrt_h) {
  return arw_deg_per_sqrt_h * (3.14159265358979323846 / 180.0) / 60.0;
}
/// K as a continuous-time rate-random-walk density (Kalibr's gyroscope_random_walk):
/// 1 deg/h/sqrt(h) = (pi/180) rad / (3600 s)^(3/2) = (pi/180) / 216000 rad/s^2/sqrt(Hz).
[[nodiscard]] constexpr double rrw_rad_per_s2_per_sqrt_hz(double rrw_deg_per_h_per_sqrt_h) {
  return rrw_deg_per_h_per_sqrt_h * (3.14159265358979323846 / 180.0) / 216000.0;
}

/// @note IEEE Std 952-1997 Annex C, C.1 (Q), C.2 (N), C.3 (B), C.4 (K).
[[nodiscard]] NoiseReadings read_noise_terms(const AllanCurve& curve);

/// ARW in deg/sqrt(h) to the white-noise density in deg/s/sqrt(Hz) (= deg/sqrt(s)).
[[nodiscard]] inline double arw_to_density_dps_per_sqrt_hz(double arw_deg_per_sqrt_h) {
  return arw_deg_per_sqrt_h / 60.0;
}

}  // namespace gyrofuse::core
