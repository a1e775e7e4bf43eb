#include "gyrofuse/core/allan.hpp"

#include <Eigen/Cholesky>
#include <Eigen/Core>
#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <memory>
#include <numbers>

#include "gyrofuse/base/error.hpp"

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

/// Adds the squared second differences of theta at lag m for k in [begin, end), begin a multiple
/// of 4, to four accumulators: lane k % 4 for the windows in whole fours (k < quads), the first
/// lane beyond. Four accumulators break the dependency chain without reassociating within one,
/// and a sum taken in pieces is the same to the bit as in one go.
void add_squares(const double* th, long long m, long long begin, long long end, long long quads, std::array<double, 4>& acc) {
  auto& [s0, s1, s2, s3] = acc;
  long long k = begin;
  for (; k < std::min(end, quads); k += 4) {
    const double d0 = th[k + 2 * m] - 2.0 * th[k + m] + th[k];
    const double d1 = th[k + 1 + 2 * m] - 2.0 * th[k + 1 + m] + th[k + 1];
    const double d2 = th[k + 2 + 2 * m] - 2.0 * th[k + 2 + m] + th[k + 2];
    const double d3 = th[k + 3 + 2 * m] - 2.0 * th[k + 3 + m] + th[k + 3];
    s0 += d0 * d0;
    s1 += d1 * d1;
    s2 += d2 * d2;
    s3 += d3 * d3;
  }
  for (; k < end; ++k) {
    const double d = th[k + 2 * m] - 2.0 * th[k + m] + th[k];
    s0 += d * d;
  }
}

/// Sum of squared second differences of theta at lag m, and the windows used.
std::pair<double, long long> second_difference_sum(const Integrated& in, long long m) {
  const double* th = in.theta;
  const long long windows = static_cast<long long>(in.size) - 2 * m;
  if (!in.has_missing) {
    std::array<double, 4> acc{0.0, 0.0, 0.0, 0.0};
    add_squares(th, m, 0, windows, windows - windows % 4, acc);
    return {(acc[0] + acc[1]) + (acc[2] + acc[3]), std::max(windows, 0LL)};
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

/// second_difference_sum of every factor of `ms` without gaps, the same sums to the bit: the
/// factors whose three streams fit in cache together (m <= kBlock) are summed in one pass over
/// theta, block by block, each with its four accumulators fed in the same order as there; the
/// others one pass each. A day of 100 Hz samples has 16 octave factors up to kBlock, so the
/// passes over its 69 MB fall from 22 to 7.
std::vector<std::pair<double, long long>> second_difference_sums(const Integrated& in, std::span<const long long> ms) {
  constexpr long long kBlock = 32768;  ///< doubles: the streams of one block span at most 3 x 256 KB
  std::vector<std::pair<double, long long>> out(ms.size());
  if (in.has_missing) {
    for (std::size_t j = 0; j < ms.size(); ++j) out[j] = second_difference_sum(in, ms[j]);
    return out;
  }
  const double* th = in.theta;
  const auto size = static_cast<long long>(in.size);
  std::vector<std::array<double, 4>> acc(ms.size(), {0.0, 0.0, 0.0, 0.0});
  for (long long start = 0; start < size; start += kBlock)
    for (std::size_t j = 0; j < ms.size(); ++j) {
      const long long m = ms[j], windows = size - 2 * m, quads = windows - windows % 4;
      if (m > kBlock) continue;
      add_squares(th, m, start, std::min(start + kBlock, windows), quads, acc[j]);
    }
  for (std::size_t j = 0; j < ms.size(); ++j) {
    const long long windows = size - 2 * ms[j];
    out[j] = ms[j] > kBlock ? second_difference_sum(in, ms[j])
                            : std::pair{(acc[j][0] + acc[j][1]) + (acc[j][2] + acc[j][3]), std::max(windows, 0LL)};
  }
  return out;
}

/// Sum of squared third differences of theta at lag m (the Hadamard variance), and the
/// windows used.
std::pair<double, long long> third_difference_sum(const Integrated& in, long long m) {
  const double* th = in.theta;
  const long long windows = static_cast<long long>(in.size) - 3 * m;
  double s = 0.0;
  long long used = 0;
  for (long long k = 0; k < windows; ++k) {
    if (in.has_missing && in.missing[k + 3 * m] != in.missing[k]) continue;
    const double d = th[k + 3 * m] - 3.0 * th[k + 2 * m] + 3.0 * th[k + m] - th[k];
    s += d * d;
    ++used;
  }
  return {s, used};
}

/// Bias of the total variance against the Allan variance, 1 - a tau / T (NIST SP 1065 §5.2.11).
double total_variance_bias(int alpha, double tau_over_t) {
  const double a = alpha == -1 ? 1.0 / (3.0 * std::numbers::ln2) : alpha <= -2 ? 0.75 : 0.0;
  return 1.0 - a * tau_over_t;
}

/// NIST SP 1065 Table 7: EDF of the total variance, b T / tau - c; the ADEV's EDF for other types.
double total_variance_edf(int alpha, double t_over_tau, double adev_edf) {
  if (alpha > 0) return adev_edf;
  static constexpr double kB[3] = {1.50, 1.17, 0.93}, kC[3] = {0.0, 0.22, 0.36};
  const int row = std::min(-alpha, 2);
  return std::max(1.0, kB[row] * t_over_tau - kC[row]);
}

struct Interval {
  double lo, hi;
};

Interval chi2_interval(double dev, double edf, double confidence) {
  const double p_lo = 0.5 * (1.0 - confidence), p_hi = 0.5 * (1.0 + confidence);
  return {dev * std::sqrt(edf / chi2_quantile(p_hi, edf)), dev * std::sqrt(edf / chi2_quantile(p_lo, edf))};
}

/// Averages the ACF identification reads at most: its r1 is then known to +-0.004, while the
/// short tau of a long capture would otherwise cost a pass over every sample each.
constexpr size_t kMaxAcfAverages = 65536;

/// The first (at most kMaxAcfAverages) non-overlapping averages of the rate over m samples,
/// from the angle; NaN where a block has a gap.
std::vector<double> block_means(const Integrated& in, long long m) {
  const size_t blocks = std::min(kMaxAcfAverages, (in.size - 1) / static_cast<size_t>(m));
  std::vector<double> z(blocks);
  for (size_t j = 0; j < blocks; ++j) {
    const size_t a = j * static_cast<size_t>(m), b = a + static_cast<size_t>(m);
    z[j] = in.has_missing && in.missing[b] != in.missing[a] ? std::numeric_limits<double>::quiet_NaN()
                                                             : (in.theta[b] - in.theta[a]) / static_cast<double>(m);
  }
  return z;
}

/// Noise types of a curve's points: lag-1 ACF where there are enough averages; beyond, the
/// slope from the last point the ACF identified (over octaves, not the noisy local slope).
/// The slope of any of these deviations is -(alpha + 1) / 2 for the types they separate.
std::vector<int> noise_types(const Integrated& in, const std::vector<long long>& m, const std::vector<double>& tau_s,
                             const std::vector<double>& dev, int max_differences, int alpha_min) {
  std::vector<std::optional<double>> acf(m.size());
  std::vector<double> weight(m.size(), 0.0), slope_alpha(m.size());
  const std::vector<double> local = log_log_slopes(tau_s, dev);
  std::optional<size_t> anchor;
  for (size_t i = 0; i < m.size(); ++i) {
    const std::vector<double> z = block_means(in, m[i]);
    acf[i] = acf_noise_alpha(z, max_differences);
    weight[i] = static_cast<double>(z.size());
    if (acf[i]) anchor = i;
    const double slope = anchor && *anchor < i ? std::log(dev[i] / dev[*anchor]) / std::log(tau_s[i] / tau_s[*anchor])
                                               : local[i];
    slope_alpha[i] = -2.0 * slope - 1.0;
  }
  return gyro_noise_types(acf, weight, slope_alpha, alpha_min);
}

/// EDF of a point: Greenhall's for its type, never above the number of squared differences
/// summed. (Phase-noise types, whose EDF grows with the record rather than with tau, can only
/// lead a curve: gyro_noise_types keeps them out of the long tau.)
double point_edf(Estimator e, int alpha, long long m, long long windows) {
  return std::min(greenhall_edf(e, alpha, m, windows), static_cast<double>(windows));
}

/// Intervals of a deviation curve whose tau_s, dev, n_windows are filled.
void add_intervals(DeviationCurve& c, const Integrated& in, double tau0_s, Estimator e) {
  std::vector<long long> m;
  for (double t : c.tau_s) m.push_back(std::llround(t / tau0_s));
  const int d = difference_order(e);
  c.alpha = noise_types(in, m, c.tau_s, c.dev, d, 2 - 2 * d);
  for (size_t i = 0; i < c.tau_s.size(); ++i) {
    const double edf = point_edf(e, c.alpha[i], m[i], c.n_windows[i]);
    const Interval ci = chi2_interval(c.dev[i], edf, c.confidence);
    c.edf.push_back(edf);
    c.ci_lo.push_back(ci.lo);
    c.ci_hi.push_back(ci.hi);
  }
}

void check_series(std::span<const double> rate, double tau0_s, double confidence, size_t min_samples) {
  if (rate.size() < min_samples)
    throw_bad_input("the deviation needs at least " + std::to_string(min_samples) + " samples");
  if (!(tau0_s > 0.0 && std::isfinite(tau0_s))) throw_bad_input("tau0_s must be > 0");
  if (!(confidence > 0.0 && confidence < 1.0)) throw_bad_input("confidence must be in (0, 1)");
}

}  // namespace

std::vector<double> log_log_slopes(const std::vector<double>& tau_s, const std::vector<double>& dev) {
  std::vector<double> seg;
  for (size_t i = 1; i < tau_s.size(); ++i) seg.push_back(std::log(dev[i] / dev[i - 1]) / std::log(tau_s[i] / tau_s[i - 1]));
  std::vector<double> slope(tau_s.size(), -0.5);
  for (size_t i = 0; i < tau_s.size() && !seg.empty(); ++i) {
    if (i == 0) slope[i] = seg.front();
    else if (i == tau_s.size() - 1) slope[i] = seg.back();
    else slope[i] = 0.5 * (seg[i - 1] + seg[i]);
  }
  return slope;
}

namespace {
/// The given factors up to `largest`, checked: each >= 1 and increasing.
std::vector<long long> reachable(std::span<const long long> factors, long long largest) {
  std::vector<long long> out;
  for (std::size_t j = 0; j < factors.size(); ++j) {
    if (factors[j] < 1 || (j > 0 && factors[j] <= factors[j - 1]))
      throw_bad_input("the averaging factors must be whole numbers >= 1, increasing");
    if (factors[j] <= largest) out.push_back(factors[j]);
  }
  return out;
}
}  // namespace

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

namespace {

/// The total deviation of the points where the ADEV has fewer than 8 independent windows.
/// `adev_sums[i]` is the ADEV's sum of squared second differences at point i: the centres
/// m..n-m of the total variance, so only the 2 (m - 1) centres that reach beyond the ends remain.
void add_total_deviation(AllanCurve& curve, const Integrated& in, double tau0_s, const std::vector<double>& adev_sums) {
  if (in.has_missing) return;
  const long long n = static_cast<long long>(in.size) - 1;
  const double* th = in.theta;
  for (size_t k = 0; k < curve.points.size(); ++k) {
    AllanPoint& p = curve.points[k];
    const long long m = std::llround(p.tau_s / tau0_s);
    if (16 * m <= n || 2 * m > n) continue;
    // NIST SP 1065 eq. (25): every centre i = 1..n-1 of the angle reflected at both ends.
    double s = adev_sums[k];
    // With 2m <= n, centre i < m reaches back past the start only, and its mirror n - i
    // forward past the end only: theta*(-k) = 2 theta_0 - theta_k, theta*(n + k) = 2 theta_n - theta_(n-k).
    for (long long i = 1; i < m; ++i) {
      const double head = (2.0 * th[0] - th[m - i]) - 2.0 * th[i] + th[i + m];
      const double tail = th[n - i - m] - 2.0 * th[n - i] + (2.0 * th[n] - th[n - m + i]);
      s += head * head + tail * tail;
    }
    const double md = static_cast<double>(m), t_over_tau = static_cast<double>(n) / md;
    const double totvar = s / (2.0 * md * md * static_cast<double>(n - 1)) / total_variance_bias(p.alpha, 1.0 / t_over_tau);
    p.totdev = std::sqrt(totvar);
    p.totdev_edf = total_variance_edf(p.alpha, t_over_tau, p.edf);
    const Interval ci = chi2_interval(p.totdev, p.totdev_edf, curve.confidence);
    p.totdev_ci_lo = ci.lo;
    p.totdev_ci_hi = ci.hi;
  }
}

}  // namespace

AllanCurve overlapping_adev(std::span<const double> rate, double tau0_s, TauGrid grid, double confidence) {
  check_series(rate, tau0_s, confidence, 3);
  return overlapping_adev(rate, tau0_s, tau_factors(static_cast<long long>(rate.size()), grid), confidence);
}

AllanCurve overlapping_adev(std::span<const double> rate, double tau0_s, std::span<const long long> given, double confidence) {
  check_series(rate, tau0_s, confidence, 3);
  const std::vector<long long> factors = reachable(given, (static_cast<long long>(rate.size()) - 1) / 2);
  const Integrated in = integrate(rate);
  DeviationCurve c;
  c.confidence = confidence;
  std::vector<double> sums;
  const std::vector<std::pair<double, long long>> squares = second_difference_sums(in, factors);
  for (std::size_t j = 0; j < factors.size(); ++j) {
    const long long m = factors[j];
    const auto [sum, windows] = squares[j];
    if (windows == 0) continue;
    const double md = static_cast<double>(m);
    const double adev = std::sqrt(sum / (2.0 * md * md * static_cast<double>(windows)));
    if (!(adev > 0.0)) continue;
    sums.push_back(sum);
    c.tau_s.push_back(md * tau0_s);
    c.dev.push_back(adev);
    c.n_windows.push_back(windows);
  }
  add_intervals(c, in, tau0_s, Estimator::kOverlappingAllan);
  AllanCurve curve;
  curve.confidence = confidence;
  for (size_t i = 0; i < c.tau_s.size(); ++i) {
    AllanPoint p;
    p.tau_s = c.tau_s[i];
    p.adev = c.dev[i];
    p.ci_lo = c.ci_lo[i];
    p.ci_hi = c.ci_hi[i];
    p.n_windows = c.n_windows[i];
    p.edf = c.edf[i];
    p.alpha = c.alpha[i];
    curve.points.push_back(p);
  }
  add_total_deviation(curve, in, tau0_s, sums);
  return curve;
}

DeviationCurve modified_adev(std::span<const double> rate, double tau0_s, TauGrid grid, double confidence) {
  check_series(rate, tau0_s, confidence, 4);
  return modified_adev(rate, tau0_s, tau_factors(static_cast<long long>(rate.size()), grid), confidence);
}

DeviationCurve modified_adev(std::span<const double> rate, double tau0_s, std::span<const long long> given, double confidence) {
  check_series(rate, tau0_s, confidence, 4);
  const std::vector<long long> factors = reachable(given, (static_cast<long long>(rate.size()) - 1) / 2);
  const Integrated in = integrate(rate);
  const double* th = in.theta;
  DeviationCurve out;
  out.confidence = confidence;
  for (long long m : factors) {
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
    if (used == 0) continue;
    const double md = static_cast<double>(m);
    const double mdev = std::sqrt(acc / (2.0 * md * md * md * md * static_cast<double>(used)));
    if (!(mdev > 0.0)) continue;
    out.tau_s.push_back(md * tau0_s);
    out.n_windows.push_back(used);
    out.dev.push_back(mdev);
  }
  add_intervals(out, in, tau0_s, Estimator::kModifiedAllan);
  return out;
}

DeviationCurve overlapping_hdev(std::span<const double> rate, double tau0_s, TauGrid grid, double confidence) {
  check_series(rate, tau0_s, confidence, 4);
  return overlapping_hdev(rate, tau0_s, tau_factors(static_cast<long long>(rate.size()), grid), confidence);
}

DeviationCurve overlapping_hdev(std::span<const double> rate, double tau0_s, std::span<const long long> given, double confidence) {
  check_series(rate, tau0_s, confidence, 4);
  const std::vector<long long> factors = reachable(given, (static_cast<long long>(rate.size()) - 1) / 2);
  const Integrated in = integrate(rate);
  DeviationCurve out;
  out.confidence = confidence;
  for (long long m : factors) {
    if (3 * m > static_cast<long long>(rate.size())) break;
    const auto [sum, windows] = third_difference_sum(in, m);
    if (windows == 0) continue;
    const double md = static_cast<double>(m);
    // NIST SP 1065 eq. (18): HVAR = <(third difference of the angle)^2> / (6 tau^2).
    const double hdev = std::sqrt(sum / (6.0 * md * md * static_cast<double>(windows)));
    if (!(hdev > 0.0)) continue;
    out.tau_s.push_back(md * tau0_s);
    out.n_windows.push_back(windows);
    out.dev.push_back(hdev);
  }
  add_intervals(out, in, tau0_s, Estimator::kOverlappingHadamard);
  return out;
}

double allan_covariance(std::span<const double> a, std::span<const double> b, long long m) {
  if (a.size() != b.size()) throw_bad_input("allan_covariance: series differ in length");
  // A sample missing in either series is missing in both; the series are copied only when
  // their gaps differ (the channels of one array share theirs).
  const bool same_gaps = std::equal(a.begin(), a.end(), b.begin(), [](double x, double y) { return std::isnan(x) == std::isnan(y); });
  thread_local std::vector<double> ma, mb;
  if (!same_gaps) {
    ma.assign(a.begin(), a.end());
    mb.assign(b.begin(), b.end());
    for (size_t k = 0; k < a.size(); ++k)
      if (std::isnan(a[k]) || std::isnan(b[k])) ma[k] = mb[k] = std::numeric_limits<double>::quiet_NaN();
  }
  const Integrated ia = integrate(same_gaps ? a : std::span<const double>(ma), 0);
  const Integrated ib = integrate(same_gaps ? b : std::span<const double>(mb), 1);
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

}  // namespace gyrofuse::core
