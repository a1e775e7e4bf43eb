#pragma once
// Overlapping Allan deviation with confidence intervals, and the IEEE Std 952-1997 Annex C
// noise readings (docs/allan.md).
#include <optional>
#include <span>
#include <string>
#include <vector>

namespace gyrofuse::core {

enum class TauGrid { kOctave, kDense, kAll };

struct AllanPoint {
  double tau_s = 0.0;
  double adev = 0.0;       ///< in the unit of the input series (dps for rates)
  double ci_lo = 0.0;      ///< lower bound of the confidence interval, same unit
  double ci_hi = 0.0;
  long long n_windows = 0; ///< overlapping windows of 2 tau free of missing samples
  double edf = 0.0;        ///< equivalent degrees of freedom used for the interval
  int alpha = 0;           ///< power-law noise exponent assumed for the EDF
};

struct AllanCurve {
  std::vector<AllanPoint> points;
  double confidence = 0.683;  ///< two-sided coverage of [ci_lo, ci_hi]
};

/// Name of the confidence-interval method written to the outputs.
inline constexpr const char* kAllanCiMethod =
    "chi-squared with the simple EDF estimators of NIST SP 1065 Table 5 (Howe, Allan & Barnes "
    "1981); noise type from the local ADEV slope";

/// Overlapping Allan deviation of a rate series sampled every tau0_s, computed from the
/// long-double cumulative sum of the mean-removed series (O(N) per tau). NaN samples are
/// missing: no window that contains one is used. Throws std::invalid_argument when fewer than
/// 3 samples or tau0_s <= 0.
/// @note NIST SP 1065 eq. (14); IEEE Std 952-1997 Annex C eq. (C.1).
[[nodiscard]] AllanCurve overlapping_adev(std::span<const double> rate, double tau0_s,
                                          TauGrid grid = TauGrid::kOctave, double confidence = 0.683);

/// Modified Allan deviation (NIST SP 1065 eq. 15) on the same grid, from the same prefix sums:
/// the second differences d_i = theta_{i+2m} - 2 theta_{i+m} + theta_i are summed over m
/// consecutive windows before squaring, which separates white from flicker phase noise.
/// Returns one value per tau (NaN where no window fits, m <= (n - 1) / 3); points with missing
/// samples inside are skipped as in overlapping_adev.
struct ModifiedCurve {
  std::vector<double> tau_s, mdev;
  std::vector<long long> n_windows;
};
[[nodiscard]] ModifiedCurve modified_adev(std::span<const double> rate, double tau0_s, TauGrid grid = TauGrid::kOctave);

/// The averaging factors m of a grid for n samples (m <= (n - 1) / 2).
[[nodiscard]] std::vector<long long> tau_factors(long long n, TauGrid grid);

/// Overlapping Allan covariance of two equally sampled series at averaging factor m
/// (Vaccaro & Zaki 2017), in unit^2. NaN in either series marks the sample missing.
[[nodiscard]] double allan_covariance(std::span<const double> a, std::span<const double> b, long long m);

/// Quantile of the chi-squared distribution with (real) dof degrees of freedom.
[[nodiscard]] double chi2_quantile(double p, double dof);

/// A fitted straight line of fixed slope on the log-log plot, over the tau range it holds.
struct SlopeReading {
  double value = 0.0;        ///< the coefficient, in the unit given by its name in NoiseReadings
  double tau_lo_s = 0.0;     ///< tau range of the points used
  double tau_hi_s = 0.0;
  int points = 0;
  double rel_uncertainty = 0.0;  ///< 1-sigma relative uncertainty from the points' EDF
};

/// IEEE Std 952-1997 Annex C readings of a rate series in dps.
struct NoiseReadings {
  std::optional<SlopeReading> arw_deg_per_sqrt_h;         ///< -1/2 line at tau = 1 s
  std::optional<SlopeReading> bias_instability_deg_per_h; ///< flat minimum / 0.664
  double bias_instability_tau_s = 0.0;                     ///< tau of that minimum
  std::optional<SlopeReading> rrw_deg_per_h_per_sqrt_h;   ///< +1/2 line at tau = 3 s
  std::optional<SlopeReading> quantization_deg;           ///< -1 line at tau = sqrt(3) s
  std::string bias_instability_note;                       ///< why B is absent, when it is
  /// Second opinion: weighted non-negative least squares of
  /// AVAR = 3 Q^2 / tau^2 + N^2 / tau + (2 ln 2 / pi) B^2 + K^2 tau / 3.
  struct Combined {
    double quantization_deg = 0.0;
    double arw_deg_per_sqrt_h = 0.0;
    double bias_instability_deg_per_h = 0.0;
    double rrw_deg_per_h_per_sqrt_h = 0.0;
  } combined;
};

/// @note IEEE Std 952-1997 Annex C, C.1 (Q), C.2 (N), C.3 (B), C.4 (K).
[[nodiscard]] NoiseReadings read_noise_terms(const AllanCurve& curve);

/// ARW in deg/sqrt(h) to the white-noise density in deg/s/sqrt(Hz) (= deg/sqrt(s)).
[[nodiscard]] inline double arw_to_density_dps_per_sqrt_hz(double arw_deg_per_sqrt_h) {
  return arw_deg_per_sqrt_h / 60.0;
}

}  // namespace gyrofuse::core
