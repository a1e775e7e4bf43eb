#include "gyrofuse/core/allan.hpp"

#include <Eigen/Cholesky>
#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <limits>
#include <memory>
#include <numbers>
#include <stdexcept>

namespace gyrofuse::core {

namespace {

/// Cumulative sum of the mean-removed series ("angle"); missing samples contribute 0 and are
/// counted separately. Within blocks of 4096 samples the running sum is a plain double that
/// starts at zero (so its rounding error stays tiny), and the block offsets are carried in long
/// double: nothing is lost over 24 h at 1 kHz, at the speed of a double loop. The buffers are
/// reused by the calling thread, since first-touching 70 MB per call costs more than the sums.
struct Integrated {
  const double* theta = nullptr;          ///< theta[k] = sum_{j<k} (y_j - mean), k = 0..n
  const std::uint32_t* missing = nullptr; ///< NaN count among y_0..y_{k-1}; only with gaps
  size_t size = 0;                        ///< n + 1
  bool has_missing = false;
};

Integrated integrate(std::span<const double> y, int slot = 0) {
  thread_local std::vector<double> theta_buf[2];
  thread_local std::vector<std::uint32_t> missing_buf[2];
  long double sum = 0.0L;
  size_t finite = 0;
  for (double v : y)
    if (!std::isnan(v)) {
      sum += v;
      ++finite;
    }
  const double mean = finite > 0 ? static_cast<double>(sum / static_cast<long double>(finite)) : 0.0;
  Integrated out;
  out.size = y.size() + 1;
  out.has_missing = finite != y.size();
  auto& theta = theta_buf[slot];
  if (theta.size() < out.size) theta.resize(out.size);
  auto& missing = missing_buf[slot];
  if (out.has_missing && missing.size() < out.size) missing.resize(out.size);
  constexpr size_t kBlock = 4096;
  long double base = 0.0L;
  std::uint32_t miss = 0;
  theta[0] = 0.0;
  if (out.has_missing) missing[0] = 0;
  for (size_t start = 0; start < y.size(); start += kBlock) {
    const size_t end = std::min(y.size(), start + kBlock);
    const double offset = static_cast<double>(base);
    double local = 0.0;
    if (!out.has_missing) {
      for (size_t k = start; k < end; ++k) {
        local += y[k] - mean;
        theta[k + 1] = offset + local;
      }
    } else {
      for (size_t k = start; k < end; ++k) {
        if (std::isnan(y[k])) ++miss;
        else local += y[k] - mean;
        theta[k + 1] = offset + local;
        missing[k + 1] = miss;
      }
    }
    base += local;
  }
  out.theta = theta.data();
  out.missing = out.has_missing ? missing.data() : nullptr;
  return out;
}

/// Sum of squared second differences of theta at lag m, and the windows used.
std::pair<double, long long> second_difference_sum(const Integrated& in, long long m) {
  const double* th = in.theta;
  const long long windows = static_cast<long long>(in.size) - 2 * m;
  if (!in.has_missing) {
    // Four accumulators break the dependency chain without reassociating within one.
    double s0 = 0, s1 = 0, s2 = 0, s3 = 0;
    long long k = 0;
    for (; k + 3 < windows; k += 4) {
      const double d0 = th[k + 2 * m] - 2.0 * th[k + m] + th[k];
      const double d1 = th[k + 1 + 2 * m] - 2.0 * th[k + 1 + m] + th[k + 1];
      const double d2 = th[k + 2 + 2 * m] - 2.0 * th[k + 2 + m] + th[k + 2];
      const double d3 = th[k + 3 + 2 * m] - 2.0 * th[k + 3 + m] + th[k + 3];
      s0 += d0 * d0;
      s1 += d1 * d1;
      s2 += d2 * d2;
      s3 += d3 * d3;
    }
    for (; k < windows; ++k) {
      const double d = th[k + 2 * m] - 2.0 * th[k + m] + th[k];
      s0 += d * d;
    }
    return {(s0 + s1) + (s2 + s3), std::max(windows, 0LL)};
  }
  const std::uint32_t* miss = in.missing;
  double s = 0.0;
  long long used = 0;
  for (long long k = 0; k < windows; ++k) {
    if (miss[k + 2 * m] != miss[k]) continue;
    const double d = th[k + 2 * m] - 2.0 * th[k + m] + th[k];
    s += d * d;
    ++used;
  }
  return {s, used};
}

/// NIST SP 1065 Table 5: simple EDF of the overlapping ADEV for n_phase phase points.
double simple_edf(double n, double m, int alpha) {
  double edf;
  switch (alpha) {
    case 2: edf = (n + 1.0) * (n - 2.0 * m) / (2.0 * (n - m)); break;
    case 0: edf = (3.0 * (n - 1.0) / (2.0 * m) - 2.0 * (n - 2.0) / n) * (4.0 * m * m) / (4.0 * m * m + 5.0); break;
    case -1:
      edf = (m == 1.0) ? 2.0 * (n - 2.0) * (n - 2.0) / (2.3 * n - 4.9) : 5.0 * n * n / (4.0 * m * (n + 3.0 * m));
      break;
    default:  // -2, random-walk FM
      edf = (n - 2.0) / (m * (n - 3.0) * (n - 3.0)) * ((n - 1.0) * (n - 1.0) - 3.0 * m * (n - 1.0) + 4.0 * m * m);
      break;
  }
  return std::max(edf, 1.0);
}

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

int alpha_from_slope(double adev_slope) {
  // ADEV slope s = -(alpha + 1) / 2 for -2 <= alpha <= 1; alpha = 2 also has s = -1.
  const long a = std::lround(-2.0 * adev_slope - 1.0);
  if (a >= 1) return 2;
  return static_cast<int>(std::clamp(a, -2L, 0L));
}

std::vector<double> local_slopes(const std::vector<AllanPoint>& p) {
  std::vector<double> seg;
  for (size_t i = 1; i < p.size(); ++i)
    seg.push_back(std::log(p[i].adev / p[i - 1].adev) / std::log(p[i].tau_s / p[i - 1].tau_s));
  std::vector<double> slope(p.size(), -0.5);
  for (size_t i = 0; i < p.size(); ++i) {
    if (seg.empty()) break;
    if (i == 0) slope[i] = seg.front();
    else if (i == p.size() - 1) slope[i] = seg.back();
    else slope[i] = 0.5 * (seg[i - 1] + seg[i]);
  }
  return slope;
}

}  // namespace

namespace {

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
  if (!(p > 0.0 && p < 1.0) || !(dof > 0.0)) throw std::invalid_argument("chi2_quantile: p in (0,1), dof > 0");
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

std::vector<long long> tau_factors(long long n, TauGrid grid) {
  std::vector<long long> m;
  const long long max_m = (n - 1) / 2;
  switch (grid) {
    case TauGrid::kOctave:
      for (long long v = 1; v <= max_m; v *= 2) m.push_back(v);
      break;
    case TauGrid::kDense:
      for (int j = 0;; ++j) {
        const long long v = std::llround(std::pow(10.0, j / 10.0));
        if (v > max_m) break;
        if (m.empty() || v != m.back()) m.push_back(v);
      }
      break;
    case TauGrid::kAll:
      for (long long v = 1; v <= max_m; ++v) m.push_back(v);
      break;
  }
  return m;
}

AllanCurve overlapping_adev(std::span<const double> rate, double tau0_s, TauGrid grid, double confidence) {
  if (rate.size() < 3) throw std::invalid_argument("Allan deviation needs at least 3 samples");
  if (!(tau0_s > 0.0 && std::isfinite(tau0_s))) throw std::invalid_argument("tau0_s must be > 0");
  if (!(confidence > 0.0 && confidence < 1.0)) throw std::invalid_argument("confidence must be in (0, 1)");
  const Integrated in = integrate(rate);
  AllanCurve curve;
  curve.confidence = confidence;
  for (long long m : tau_factors(static_cast<long long>(rate.size()), grid)) {
    const auto [sum, windows] = second_difference_sum(in, m);
    if (windows == 0) continue;
    AllanPoint p;
    p.tau_s = static_cast<double>(m) * tau0_s;
    p.adev = std::sqrt(sum / (2.0 * static_cast<double>(m) * static_cast<double>(m) * static_cast<double>(windows)));
    p.n_windows = windows;
    if (p.adev > 0.0) curve.points.push_back(p);
  }
  const std::vector<double> slope = local_slopes(curve.points);
  const double p_lo = 0.5 * (1.0 - confidence), p_hi = 0.5 * (1.0 + confidence);
  for (size_t i = 0; i < curve.points.size(); ++i) {
    AllanPoint& p = curve.points[i];
    const double m = std::round(p.tau_s / tau0_s);
    p.alpha = alpha_from_slope(slope[i]);
    p.edf = simple_edf(static_cast<double>(p.n_windows) + 2.0 * m, m, p.alpha);
    p.ci_lo = p.adev * std::sqrt(p.edf / chi2_quantile(p_hi, p.edf));
    p.ci_hi = p.adev * std::sqrt(p.edf / chi2_quantile(p_lo, p.edf));
  }
  return curve;
}

ModifiedCurve modified_adev(std::span<const double> rate, double tau0_s, TauGrid grid) {
  if (rate.size() < 4) throw std::invalid_argument("modified Allan deviation needs at least 4 samples");
  if (!(tau0_s > 0.0 && std::isfinite(tau0_s))) throw std::invalid_argument("tau0_s must be > 0");
  const Integrated in = integrate(rate);
  const double* th = in.theta;
  ModifiedCurve out;
  for (long long m : tau_factors(static_cast<long long>(rate.size()), grid)) {
    const long long d_count = static_cast<long long>(in.size) - 2 * m;  // d_0 .. d_{d_count-1}
    const long long windows = d_count - m + 1;                          // sums of m consecutive d
    if (windows < 1) break;
    auto d = [&](long long i) { return th[i + 2 * m] - 2.0 * th[i + m] + th[i]; };
    auto clean = [&](long long j) {  // samples j .. j + 3m - 1 all present
      return !in.has_missing || in.missing[j + 3 * m] == in.missing[j];
    };
    // Running sum S_j = d_j + ... + d_{j+m-1}, recomputed every max(4096, m) steps to bound
    // rounding: each recomputation costs m, so a tau costs O(N) whatever m is.
    const long long refresh = std::max(4096LL, m);
    double sum = 0.0, acc = 0.0;
    long long used = 0;
    for (long long j = 0; j < windows; ++j) {
      if (j % refresh == 0) {
        sum = 0.0;
        for (long long i = j; i < j + m; ++i) sum += d(i);
      } else {
        sum += d(j + m - 1) - d(j - 1);
      }
      if (!clean(j)) continue;
      acc += sum * sum;
      ++used;
    }
    const double md = static_cast<double>(m);
    out.tau_s.push_back(md * tau0_s);
    out.n_windows.push_back(used);
    out.mdev.push_back(used ? std::sqrt(acc / (2.0 * md * md * md * md * static_cast<double>(used)))
                            : std::numeric_limits<double>::quiet_NaN());
  }
  return out;
}

double allan_covariance(std::span<const double> a, std::span<const double> b, long long m) {
  if (a.size() != b.size()) throw std::invalid_argument("allan_covariance: series differ in length");
  // A sample missing in either series is missing in both.
  std::vector<double> ma(a.begin(), a.end()), mb(b.begin(), b.end());
  for (size_t k = 0; k < a.size(); ++k)
    if (std::isnan(a[k]) || std::isnan(b[k])) ma[k] = mb[k] = std::numeric_limits<double>::quiet_NaN();
  const Integrated ia = integrate(ma, 0), ib = integrate(mb, 1);
  const long long windows = static_cast<long long>(ia.size) - 2 * m;
  double s = 0.0;
  long long used = 0;
  for (long long k = 0; k < windows; ++k) {
    if (ia.has_missing && ia.missing[static_cast<size_t>(k + 2 * m)] != ia.missing[static_cast<size_t>(k)]) continue;
    const double da = ia.theta[static_cast<size_t>(k + 2 * m)] - 2.0 * ia.theta[static_cast<size_t>(k + m)] +
                      ia.theta[static_cast<size_t>(k)];
    const double db = ib.theta[static_cast<size_t>(k + 2 * m)] - 2.0 * ib.theta[static_cast<size_t>(k + m)] +
                      ib.theta[static_cast<size_t>(k)];
    s += da * db;
    ++used;
  }
  if (used == 0) return std::numeric_limits<double>::quiet_NaN();
  return s / (2.0 * static_cast<double>(m) * static_cast<double>(m) * static_cast<double>(used));
}

namespace {

/// Fits log(adev) = log(c) + slope log(tau / tau_ref) over the longest run of points whose
/// local slope lies within tol of the target; value = c (the line at tau_ref).
/// Runs need at least two points; with `first`, the earliest such run wins over the longest.
std::optional<SlopeReading> fit_slope(const AllanCurve& curve, const std::vector<double>& slope, double target,
                                      double tau_ref, double tol, double tau_min, double tau_max, bool first = false) {
  const auto& p = curve.points;
  auto holds = [&](size_t i) {
    return std::abs(slope[i] - target) <= tol && p[i].tau_s >= tau_min && p[i].tau_s <= tau_max;
  };
  size_t best_start = 0, best_len = 0;
  for (size_t i = 0; i < p.size();) {
    if (!holds(i)) {
      ++i;
      continue;
    }
    size_t j = i;
    while (j < p.size() && holds(j)) ++j;
    if (j - i > best_len && !(first && best_len >= 2)) {
      best_len = j - i;
      best_start = i;
    }
    i = j;
  }
  if (best_len < 2) return std::nullopt;  // one point shows no slope
  double wsum = 0.0, acc = 0.0, edf_max = 0.0;
  for (size_t i = best_start; i < best_start + best_len; ++i) {
    const double w = p[i].edf;
    acc += w * (std::log(p[i].adev) - target * std::log(p[i].tau_s / tau_ref));
    wsum += w;
    edf_max = std::max(edf_max, p[i].edf);
  }
  SlopeReading r;
  r.value = std::exp(acc / wsum);
  r.tau_lo_s = p[best_start].tau_s;
  r.tau_hi_s = p[best_start + best_len - 1].tau_s;
  r.points = static_cast<int>(best_len);
  // ADEV points on one curve are strongly correlated, so the best single point bounds it.
  r.rel_uncertainty = 1.0 / std::sqrt(2.0 * edf_max);
  return r;
}

SlopeReading scaled(SlopeReading r, double factor) {
  r.value *= factor;
  return r;
}

}  // namespace

NoiseReadings read_noise_terms(const AllanCurve& curve) {
  NoiseReadings out;
  const auto& p = curve.points;
  if (p.size() < 2) {
    out.bias_instability_note = "too few Allan points";
    return out;
  }
  const std::vector<double> slope = local_slopes(p);
  constexpr double kTol = 0.12;
  constexpr double kInf = std::numeric_limits<double>::infinity();
  // On a gyro's curve the terms appear in tau order Q (-1), N (-1/2), B (0), K (+1/2); each
  // later term is searched only beyond the earlier ones, so a filtered output's low-tau hump
  // is never read as a bias-instability floor.
  // C.2: sigma = N / sqrt(tau); N in deg/sqrt(s) -> x60 for deg/sqrt(h).
  // The white-noise region is the first -1/2 run: a Gauss-Markov drift also falls as tau^-1/2
  // beyond its correlation times.
  if (auto r = fit_slope(curve, slope, -0.5, 1.0, kTol, 0.0, kInf, true)) out.arw_deg_per_sqrt_h = scaled(*r, 60.0);
  const double after_arw = out.arw_deg_per_sqrt_h ? out.arw_deg_per_sqrt_h->tau_hi_s : 0.0;
  // C.1: sigma = sqrt(3) Q / tau, so Q is the line's value at tau = sqrt(3) s, in deg.
  const double before_arw = out.arw_deg_per_sqrt_h ? out.arw_deg_per_sqrt_h->tau_lo_s : kInf;
  if (auto r = fit_slope(curve, slope, -1.0, std::sqrt(3.0), kTol, 0.0, before_arw)) out.quantization_deg = *r;
  // C.3: B = (flat region's minimum) / 0.664. The flat region is the longest run of points
  // with |slope| <= 0.25 and enough degrees of freedom to trust; without one, an interior
  // minimum with the curve rising after it is accepted. A curve still falling at its longest
  // tau has not shown its floor.
  constexpr double kFlat = 0.25;
  constexpr double kMinEdf = 5.0;
  // C.4: sigma = K sqrt(tau / 3); K in deg/s/sqrt(s) -> x216000 for deg/h/sqrt(h).
  if (auto r = fit_slope(curve, slope, 0.5, 3.0, kTol, after_arw, kInf)) out.rrw_deg_per_h_per_sqrt_h = scaled(*r, 216000.0);
  const double before_rrw = out.rrw_deg_per_h_per_sqrt_h ? out.rrw_deg_per_h_per_sqrt_h->tau_lo_s : kInf;
  auto flat = [&](size_t i) {
    return std::abs(slope[i]) <= kFlat && p[i].edf >= kMinEdf && p[i].tau_s >= after_arw && p[i].tau_s <= before_rrw;
  };
  size_t best_lo = 0, best_len = 0;
  for (size_t i = 0; i < p.size();) {
    if (!flat(i)) {
      ++i;
      continue;
    }
    size_t j = i;
    while (j < p.size() && flat(j)) ++j;
    if (j - i > best_len) {
      best_lo = i;
      best_len = j - i;
    }
    i = j;
  }
  size_t lo = 0, hi = 0;
  if (best_len >= 2) {
    lo = best_lo;
    hi = best_lo + best_len - 1;
  } else {
    size_t first = 0;
    while (first + 1 < p.size() && p[first].tau_s < after_arw) ++first;
    size_t last = p.size();
    while (last > first + 1 && p[last - 1].tau_s > before_rrw) --last;
    const auto it = std::min_element(p.begin() + static_cast<long>(first), p.begin() + static_cast<long>(last),
                                     [](const AllanPoint& a, const AllanPoint& b) { return a.adev < b.adev; });
    lo = hi = static_cast<size_t>(it - p.begin());
  }
  size_t imin = lo;
  for (size_t i = lo; i <= hi; ++i)
    if (p[i].adev < p[imin].adev) imin = i;
  if (best_len < 2 && imin + 1 >= p.size()) {
    out.bias_instability_note = "the Allan deviation is still falling at the longest tau (" +
                                std::to_string(p.back().tau_s) + " s): the capture is too short to show the "
                                "bias-instability floor";
  } else if (best_len < 2 && (imin == 0 || p[imin].tau_s < after_arw)) {
    out.bias_instability_note = "the Allan deviation rises from the shortest tau: no flat region";
  } else {
    SlopeReading r;
    r.value = p[imin].adev / 0.664 * 3600.0;
    r.tau_lo_s = p[lo].tau_s;
    r.tau_hi_s = p[hi].tau_s;
    r.points = static_cast<int>(hi - lo + 1);
    r.rel_uncertainty = 1.0 / std::sqrt(2.0 * p[imin].edf);
    out.bias_instability_deg_per_h = r;
    out.bias_instability_tau_s = p[imin].tau_s;
  }

  // Weighted NNLS of the combined model: every subset of active terms, best feasible fit.
  const int kTerms = 4;
  auto basis = [](double tau, int j) {
    switch (j) {
      case 0: return 3.0 / (tau * tau);
      case 1: return 1.0 / tau;
      case 2: return 2.0 * std::numbers::ln2 / std::numbers::pi;
      default: return tau / 3.0;
    }
  };
  double best_cost = std::numeric_limits<double>::infinity();
  Eigen::Vector4d best = Eigen::Vector4d::Zero();
  for (int mask = 1; mask < (1 << kTerms); ++mask) {
    std::vector<int> active;
    for (int j = 0; j < kTerms; ++j)
      if (mask & (1 << j)) active.push_back(j);
    const int k = static_cast<int>(active.size());
    Eigen::MatrixXd a(static_cast<Eigen::Index>(p.size()), k);
    Eigen::VectorXd b(static_cast<Eigen::Index>(p.size()));
    for (size_t i = 0; i < p.size(); ++i) {
      const double avar = p[i].adev * p[i].adev;
      const double w = std::sqrt(p[i].edf / 2.0) / avar;  // 1 / sd(AVAR)
      for (int c = 0; c < k; ++c) a(static_cast<Eigen::Index>(i), c) = w * basis(p[i].tau_s, active[static_cast<size_t>(c)]);
      b[static_cast<Eigen::Index>(i)] = w * avar;
    }
    const Eigen::LDLT<Eigen::MatrixXd> ldlt(a.transpose() * a);
    if (ldlt.info() != Eigen::Success || !ldlt.isPositive()) continue;
    const Eigen::VectorXd coef = ldlt.solve(a.transpose() * b);
    if (coef.minCoeff() < 0.0) continue;
    const double cost = (a * coef - b).squaredNorm();
    if (cost < best_cost) {
      best_cost = cost;
      best.setZero();
      for (int c = 0; c < k; ++c) best[active[static_cast<size_t>(c)]] = coef[c];
    }
  }
  out.combined.quantization_deg = std::sqrt(best[0]);
  out.combined.arw_deg_per_sqrt_h = std::sqrt(best[1]) * 60.0;
  out.combined.bias_instability_deg_per_h = std::sqrt(best[2]) * 3600.0;
  out.combined.rrw_deg_per_h_per_sqrt_h = std::sqrt(best[3]) * 216000.0;
  return out;
}

}  // namespace gyrofuse::core
