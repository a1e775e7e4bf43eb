// Equivalent degrees of freedom of the overlapping variances and the identification of the
// power-law noise type they need (docs/allan.md, "Confidence intervals").
#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <optional>
#include <vector>

#include "gyrofuse/core/allan.hpp"
#include "gyrofuse/base/error.hpp"

namespace gyrofuse::core {

namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();

/// Generalised autocovariance of the phase for S_y ~ f^alpha, up to a constant.
/// @note Greenhall & Riley 2003, eq. (7).
double sw(double t, int alpha) {
  const double a = std::abs(t);
  const double log_term = a > 0.0 ? std::log(a) : 0.0;
  switch (alpha) {
    case 2: return -a;
    case 1: return t * t * log_term;
    case 0: return a * a * a;
    case -1: return std::pow(t, 4) * log_term;
    case -2: return std::pow(a, 5);
    case -3: return std::pow(t, 6) * log_term;
    case -4: return std::pow(a, 7);
    default: throw_bad_input("Greenhall EDF: alpha must be in [-4, 2]");
  }
}

/// The same after the filter of factor F (F = m: the tau average; F = 1: MDEV's extra
/// average; F = infinity: its continuous limit). Greenhall & Riley 2003, eq. (8).
double sx(double t, double f, int alpha) {
  if (std::isinf(f)) return sw(t, alpha + 2);
  return f * f * (2.0 * sw(t, alpha) - sw(t - 1.0 / f, alpha) - sw(t + 1.0 / f, alpha));
}

/// Autocovariance of the d-th difference: sum_k (-1)^k C(2d, d+k) sx(t + k).
/// Greenhall & Riley 2003, eq. (9).
double sz(double t, double f, int alpha, int d) {
  static constexpr std::array<std::array<double, 4>, 4> kBinomial = {{
      {1, 0, 0, 0}, {2, 1, 0, 0}, {6, 4, 1, 0}, {20, 15, 6, 1}}};  // C(2d, d + k), k = 0..d
  double s = kBinomial[static_cast<size_t>(d)][0] * sx(t, f, alpha);
  for (int k = 1; k <= d; ++k)
    s += (k % 2 ? -1.0 : 1.0) * kBinomial[static_cast<size_t>(d)][static_cast<size_t>(k)] *
         (sx(t - k, f, alpha) + sx(t + k, f, alpha));
  return s;
}

/// Greenhall & Riley 2003, eq. (10).
double basic_sum(double j_count, double m_terms, double s, double f, int alpha, int d) {
  double sum = std::pow(sz(0.0, f, alpha, d), 2) + (1.0 - j_count / m_terms) * std::pow(sz(j_count / s, f, alpha, d), 2);
  for (int j = 1; j < static_cast<int>(j_count); ++j)
    sum += 2.0 * (1.0 - j / m_terms) * std::pow(sz(j / s, f, alpha, d), 2);
  return sum;
}

struct Coefficients {
  double a0, a1;
};

/// Greenhall & Riley 2003, Table 1 (modified variances, F = 1), rows alpha = 2..-4, columns d = 1..3.
Coefficients table1(int alpha, int d) {
  static constexpr Coefficients kTable[7][3] = {
      {{2.0 / 3, 1.0 / 3}, {7.0 / 9, 1.0 / 2}, {22.0 / 25, 2.0 / 3}}, {{0.840, 0.345}, {0.997, 0.616}, {1.141, 0.843}},
      {{1.079, 0.368}, {1.033, 0.607}, {1.184, 0.848}},            {{0, 0}, {1.048, 0.534}, {1.180, 0.816}},
      {{0, 0}, {1.302, 0.535}, {1.175, 0.777}},                    {{0, 0}, {0, 0}, {1.194, 0.703}},
      {{0, 0}, {0, 0}, {1.489, 0.702}}};
  return kTable[2 - alpha][d - 1];
}

/// Greenhall & Riley 2003, Table 2 (unmodified variances, F = m).
Coefficients table2(int alpha, int d) {
  static constexpr Coefficients kTable[7][3] = {
      {{3.0 / 2, 1.0 / 2}, {35.0 / 18, 1.0}, {231.0 / 100, 3.0 / 2}}, {{78.6, 25.2}, {790.0, 410.0}, {9950.0, 6520.0}},
      {{2.0 / 3, 1.0 / 6}, {2.0 / 3, 1.0 / 3}, {7.0 / 9, 1.0 / 2}},  {{0, 0}, {0.852, 0.375}, {0.997, 0.617}},
      {{0, 0}, {1.079, 0.368}, {1.033, 0.607}},                      {{0, 0}, {0, 0}, {1.053, 0.553}},
      {{0, 0}, {0, 0}, {1.302, 0.535}}};
  return kTable[2 - alpha][d - 1];
}

/// Greenhall & Riley 2003, Table 3 (alpha = 1, unmodified: sz(0)^2 grows as (b0 + b1 ln m)^2).
Coefficients table3(int d) {
  static constexpr Coefficients kTable[3] = {{6.0, 4.0}, {15.23, 12.0}, {47.8, 40.0}};
  return kTable[d - 1];
}

/// White phase noise (alpha = +2) in an unmodified variance: the d-th differences of white
/// phase correlate only at lags l m (l = 1..d), with correlation sum_j c_j c_{j+l} / sum_j c_j^2
/// for the signed binomial c. Counting the pairs of M terms gives the EDF exactly; for many
/// terms it is Greenhall's case 4 (a0 = C(4d, 2d) / C(2d, d)^2, a1 = d / 2).
double white_phase_inverse_edf(int d, double m, double m_terms) {
  std::array<double, 4> c{};  // signed binomial coefficients of order d
  double binom = 1.0;
  for (int j = 0; j <= d; ++j) {
    c[static_cast<size_t>(j)] = (j % 2 ? -1.0 : 1.0) * binom;
    binom = binom * (d - j) / (j + 1);
  }
  double norm = 0.0;
  for (int j = 0; j <= d; ++j) norm += c[static_cast<size_t>(j)] * c[static_cast<size_t>(j)];
  double inverse = 1.0;
  for (int l = 1; l <= d; ++l) {
    double cov = 0.0;
    for (int j = 0; j + l <= d; ++j) cov += c[static_cast<size_t>(j)] * c[static_cast<size_t>(j + l)];
    inverse += 2.0 * std::max(0.0, 1.0 - l * m / m_terms) * std::pow(cov / norm, 2);
  }
  return inverse / m_terms;
}

/// Unmodified variances, alpha <= 0 and alpha = 1: Greenhall & Riley 2003, cases 2 and 3.
double unmodified_inverse_edf(int alpha, int d, double m, double m_terms) {
  constexpr double kJmax = 100.0;
  const double s = m;
  const double j_count = std::min(m_terms, (d + 1) * s);
  const double r = m_terms / s;
  if (alpha == 1) {
    const auto [b0, b1] = table3(d);
    const double log_norm = std::pow(b0 + b1 * std::log(m), 2);
    if (j_count <= kJmax) return basic_sum(j_count, m_terms, s, m, 1, d) / (std::pow(sz(0.0, m, 1, d), 2) * m_terms);
    if (r > d + 1) {
      const auto [a0, a1] = table2(1, d);
      return (a0 - a1 / r) / (log_norm * r);
    }
    const double m_prime = kJmax / r;
    return basic_sum(kJmax, kJmax, m_prime, m_prime, 1, d) / (log_norm * kJmax);
  }
  // Greenhall's F = m models phase averaged over tau0 (counter data) and applies it where
  // m (d + 1) <= 100. A gyro's angle is the exact sum of its rate samples, not averaged, which is
  // F = infinity at every m: at m = 1 on white rate noise this gives the exact EDF M / 1.5.
  if (j_count <= kJmax)
    return basic_sum(j_count, m_terms, s, kInf, alpha, d) / (std::pow(sz(0.0, kInf, alpha, d), 2) * m_terms);
  if (r > d + 1) {
    const auto [a0, a1] = table2(alpha, d);
    return (a0 - a1 / r) / r;
  }
  const double m_prime = kJmax / r;
  return basic_sum(kJmax, kJmax, m_prime, kInf, alpha, d) / (std::pow(sz(0.0, kInf, alpha, d), 2) * kJmax);
}

/// Modified variances (F = 1): Greenhall & Riley 2003, case 1.
double modified_inverse_edf(int alpha, int d, double m, double m_terms) {
  constexpr double kJmax = 100.0;
  const double s = m;
  const double j_count = std::min(m_terms, (d + 1) * s);
  const double r = m_terms / s;
  const double norm = std::pow(sz(0.0, 1.0, alpha, d), 2);
  if (j_count <= kJmax) return basic_sum(j_count, m_terms, s, 1.0, alpha, d) / (norm * m_terms);
  if (r > d + 1) {
    const auto [a0, a1] = table1(alpha, d);
    return (a0 - a1 / r) / r;
  }
  const double m_prime = kJmax / r;
  return basic_sum(kJmax, kJmax, m_prime, 1.0, alpha, d) / (norm * kJmax);
}

}  // namespace

int difference_order(Estimator e) { return e == Estimator::kOverlappingHadamard ? 3 : 2; }

double greenhall_edf(Estimator estimator, int alpha, long long m, long long terms) {
  const int d = difference_order(estimator);
  if (m < 1 || terms < 1) throw_bad_input("Greenhall EDF: m and the number of terms must be >= 1");
  if (alpha > 2 || alpha + 2 * d <= 1)
    throw_bad_input("Greenhall EDF: alpha + 2 d must exceed 1 and alpha must be at most 2");
  const double md = static_cast<double>(m), terms_d = static_cast<double>(terms);
  double inverse;
  // At m = 1 the modified variance is the Allan variance (one sample averaged): the same EDF.
  if (estimator == Estimator::kModifiedAllan && m > 1) inverse = modified_inverse_edf(alpha, d, md, terms_d);
  else if (alpha == 2) inverse = white_phase_inverse_edf(d, md, terms_d);
  else inverse = unmodified_inverse_edf(alpha, d, md, terms_d);
  return 1.0 / inverse;
}

namespace {

/// Lag-1 autocorrelation over the pairs where both values are present (Riley & Greenhall
/// 2004, eq. 2).
std::optional<double> lag1_autocorrelation(const std::vector<double>& z) {
  double sum = 0.0;
  size_t count = 0;
  for (double v : z)
    if (!std::isnan(v)) {
      sum += v;
      ++count;
    }
  if (count < 3) return std::nullopt;
  const double mean = sum / static_cast<double>(count);
  double num = 0.0, den = 0.0;
  for (size_t k = 0; k < z.size(); ++k) {
    if (std::isnan(z[k])) continue;
    den += (z[k] - mean) * (z[k] - mean);
    if (k + 1 < z.size() && !std::isnan(z[k + 1])) num += (z[k] - mean) * (z[k + 1] - mean);
  }
  if (!(den > 0.0)) return std::nullopt;
  return num / den;
}

void remove_linear_trend(std::vector<double>& z) {
  double n = 0, sx = 0, sy = 0, sxx = 0, sxy = 0;
  for (size_t k = 0; k < z.size(); ++k) {
    if (std::isnan(z[k])) continue;
    const double x = static_cast<double>(k);
    n += 1;
    sx += x;
    sy += z[k];
    sxx += x * x;
    sxy += x * z[k];
  }
  const double det = n * sxx - sx * sx;
  if (!(det > 0.0)) return;
  const double slope = (n * sxy - sx * sy) / det, intercept = (sy - slope * sx) / n;
  for (size_t k = 0; k < z.size(); ++k) z[k] -= intercept + slope * static_cast<double>(k);
}

/// Weighted isotonic regression, non-increasing (pool adjacent violators).
std::vector<double> non_increasing_fit(const std::vector<double>& value, const std::vector<double>& weight) {
  struct Block {
    double mean, weight;
    size_t count;
  };
  std::vector<Block> blocks;
  for (size_t i = 0; i < value.size(); ++i) {
    blocks.push_back({value[i], weight[i], 1});
    while (blocks.size() > 1 && blocks[blocks.size() - 2].mean < blocks.back().mean) {
      const Block b = blocks.back();
      blocks.pop_back();
      Block& a = blocks.back();
      a.mean = (a.mean * a.weight + b.mean * b.weight) / (a.weight + b.weight);
      a.weight += b.weight;
      a.count += b.count;
    }
  }
  std::vector<double> fit;
  for (const Block& b : blocks) fit.insert(fit.end(), b.count, b.mean);
  return fit;
}

}  // namespace

std::optional<double> acf_noise_alpha(std::span<const double> block_means, int max_differences) {
  if (block_means.size() < kMinAcfAverages) return std::nullopt;
  std::vector<double> z(block_means.begin(), block_means.end());
  remove_linear_trend(z);
  for (int d = 0;; ++d) {
    const std::optional<double> r1 = lag1_autocorrelation(z);
    if (!r1) return std::nullopt;
    const double rho = *r1 / (1.0 + *r1);
    if (rho < 0.25 || d >= max_differences) return -2.0 * (rho + d);
    std::vector<double> diff(z.size() - 1);
    for (size_t k = 0; k + 1 < z.size(); ++k) diff[k] = z[k + 1] - z[k];  // NaN propagates
    z.swap(diff);
  }
}

std::vector<int> gyro_noise_types(const std::vector<std::optional<double>>& acf_alpha, const std::vector<double>& weight,
                                  const std::vector<double>& slope_alpha, int alpha_min) {
  const size_t n = slope_alpha.size();
  std::vector<double> values, weights;
  std::vector<size_t> at;
  for (size_t i = 0; i < n; ++i)
    if (acf_alpha[i]) {
      values.push_back(*acf_alpha[i]);
      weights.push_back(weight[i]);
      at.push_back(i);
    }
  const std::vector<double> fit = non_increasing_fit(values, weights);
  std::vector<int> alpha(n, 0);
  std::vector<bool> from_acf(n, false);
  for (size_t j = 0; j < at.size(); ++j) {
    alpha[at[j]] = static_cast<int>(std::clamp(std::lround(fit[j]), static_cast<long>(alpha_min), 2L));
    from_acf[at[j]] = true;
  }
  // Without enough averages for the ACF: the slope, held within one step of the previous type.
  std::optional<int> previous;
  for (size_t i = 0; i < n; ++i) {
    if (!from_acf[i]) {
      int a = static_cast<int>(std::clamp(std::lround(slope_alpha[i]), static_cast<long>(alpha_min), 2L));
      if (previous) a = std::clamp(a, std::max(alpha_min, *previous - 1), *previous);
      alpha[i] = a;
    }
    previous = alpha[i];
  }
  return alpha;
}

namespace {

/// Regularised lower incomplete gamma P(a, x).
double gamma_p(double a, double x) {
  if (x <= 0.0) return 0.0;
  const double log_prefix = -x + a * std::log(x) - std::lgamma(a);
  if (x < a + 1.0) {
    double term = 1.0 / a, sum = term;
    for (int k = 1; k < 100000; ++k) {
      term *= x / (a + k);
      sum += term;
      if (std::abs(term) < std::abs(sum) * 1e-16) break;
    }
    return std::min(1.0, sum * std::exp(log_prefix));
  }
  // Continued fraction for Q(a, x) (modified Lentz).
  constexpr double kTiny = 1e-300;
  double b = x + 1.0 - a, c = 1.0 / kTiny, d = 1.0 / b, h = d;
  for (int i = 1; i < 100000; ++i) {
    const double an = -i * (i - a);
    b += 2.0;
    d = an * d + b;
    if (std::abs(d) < kTiny) d = kTiny;
    c = b + an / c;
    if (std::abs(c) < kTiny) c = kTiny;
    d = 1.0 / d;
    const double delta = d * c;
    h *= delta;
    if (std::abs(delta - 1.0) < 1e-16) break;
  }
  return std::max(0.0, 1.0 - std::exp(log_prefix) * h);
}

/// Standard normal quantile (Acklam's rational approximation, relative error < 1.2e-9).
double normal_quantile(double p) {
  static const double a[] = {-3.969683028665376e+01, 2.209460984245205e+02, -2.759285104469687e+02,
                             1.383577518672690e+02,  -3.066479806614716e+01, 2.506628277459239e+00};
  static const double b[] = {-5.447609879822406e+01, 1.615858368580409e+02, -1.556989798598866e+02,
                             6.680131188771972e+01,  -1.328068155288572e+01};
  static const double c[] = {-7.784894002430293e-03, -3.223964580411365e-01, -2.400758277161838e+00,
                             -2.549732539343734e+00, 4.374664141464968e+00,  2.938163982698783e+00};
  static const double d[] = {7.784695709041462e-03, 3.224671290700398e-01, 2.445134137142996e+00, 3.754408661907416e+00};
  if (p < 0.02425) {
    const double q = std::sqrt(-2.0 * std::log(p));
    return (((((c[0] * q + c[1]) * q + c[2]) * q + c[3]) * q + c[4]) * q + c[5]) / ((((d[0] * q + d[1]) * q + d[2]) * q + d[3]) * q + 1.0);
  }
  if (p > 1.0 - 0.02425) return -normal_quantile(1.0 - p);
  const double q = p - 0.5, r = q * q;
  return (((((a[0] * r + a[1]) * r + a[2]) * r + a[3]) * r + a[4]) * r + a[5]) * q /
         (((((b[0] * r + b[1]) * r + b[2]) * r + b[3]) * r + b[4]) * r + 1.0);
}

}  // namespace

double chi2_quantile(double p, double dof) {
  if (!(p > 0.0 && p < 1.0) || !(dof > 0.0)) throw_bad_input("chi2_quantile: p in (0,1), dof > 0");
  if (dof > 1000.0) {
    // Wilson-Hilferty: relative error below 1e-5 at this many degrees of freedom, and O(1)
    // where the incomplete gamma series would need thousands of terms per evaluation.
    const double h = 2.0 / (9.0 * dof);
    const double t = 1.0 - h + normal_quantile(p) * std::sqrt(h);
    return dof * t * t * t;
  }
  double lo = 0.0, hi = std::max(1.0, dof);
  while (gamma_p(0.5 * dof, 0.5 * hi) < p) hi *= 2.0;
  for (int it = 0; it < 200 && hi - lo > 1e-12 * hi; ++it) {
    const double mid = 0.5 * (lo + hi);
    (gamma_p(0.5 * dof, 0.5 * mid) < p ? lo : hi) = mid;
  }
  return 0.5 * (lo + hi);
}

}  // namespace gyrofuse::core
