#include "gyrofuse/core/allan.hpp"

#include <Eigen/Cholesky>
#include <Eigen/Core>
#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <memory>
#include <numbers>
#include <optional>
#include <utility>

#include "gyrofuse/base/error.hpp"
#include "lanes.hpp"

namespace gyrofuse::core {

namespace {

/// Steps a deviation's passes read at a time: a multiple of 4096 (the integral's blocks) and of
/// 4 (the sums' lanes).
constexpr size_t kChunk = 32768;

/// Averages the ACF identification reads at most: its r1 is then known to +-0.004, while the
/// short tau of a long capture would otherwise cost a pass over every sample each.
constexpr size_t kMaxAcfAverages = 65536;

/// The angle and gap count at the block edges j m (j = 0 .. min(kMaxAcfAverages, n / m)) of one
/// averaging factor: what the ACF noise identification reads.
struct BlockEdges {
  long long m = 0;
  std::vector<double> theta, missing;
};

/// Cumulative sum of the mean-removed series ("angle") on a tape; missing samples contribute 0
/// and are counted on a second tape (exact in a double). Within blocks of 4096 samples the
/// running sum is a plain double that starts at zero (so its rounding error stays tiny), and
/// the block offsets are carried in long double: nothing is lost over 24 h at 1 kHz, at the
/// speed of a double loop.
struct Integrated {
  std::unique_ptr<StepTape<double>> theta;    ///< theta[k] = sum_{j<k} (y_j - mean), k = 0..n
  std::unique_ptr<StepTape<double>> missing;  ///< NaN count among y_0..y_{k-1}; only with gaps
  size_t size = 0;                            ///< n + 1
  bool has_missing = false;
  std::vector<BlockEdges> edges;              ///< of the factors given to integrate
};

/// The running integral of a mean-removed series as every path makes it (integrate, RowAngles),
/// so that each gets the same bits: blocks of kBlock samples from index 0, each block's sum a
/// plain double from zero on the blocks' offset carried in long double, and the count of
/// missing samples.
struct RunningAngle {
  static constexpr size_t kBlock = 4096;
  long double base = 0.0L;
  double offset = 0.0, local = 0.0, gaps = 0.0;
  /// Begins the next block: the last block's sum joins the offset.
  void next_block() {
    base += local;
    local = 0.0;
    offset = static_cast<double>(base);
  }
  /// Adds y, a NaN as missing; returns the integral through it.
  double add(double y, double mean) {
    step(y, mean, local, gaps);
    return offset + local;
  }
  /// A whole block of `count` samples from its start: the integral through each into theta and
  /// the gap count into missing (when given). A function of its own, so that the sums stay in
  /// registers: inlined, GCC kept the block's sum in the member's memory, stored at every sample.
  [[gnu::noinline]] void add_block(const double* y, size_t count, double mean, double* theta, double* missing) {
    next_block();
    const double at = offset;
    double sum = 0.0, missed = gaps;
    for (size_t k = 0; k < count; ++k) {
      step(y[k], mean, sum, missed);
      theta[k] = at + sum;
      if (missing) missing[k] = missed;
    }
    local = sum;
    gaps = missed;
  }

 private:
  static void step(double y, double mean, double& sum, double& missed) {
    if (std::isnan(y)) missed += 1.0;
    else sum += y - mean;
  }
};

/// A series read at first + lag for each of its lags, a chunk at a time, in lockstep.
template <size_t K>
class Lagged {
 public:
  Lagged(const StepReader<double>& series, std::array<long long, K> lags) : series_(series), lags_(lags) {}
  std::array<const double*, K> at(long long first, long long count) {
    std::array<const double*, K> p{};
    for (size_t i = 0; i < K; ++i) p[i] = series_.view(static_cast<size_t>(first + lags_[i]), static_cast<size_t>(count), buffers_[i]).data();
    return p;
  }

 private:
  const StepReader<double>& series_;
  std::array<long long, K> lags_;
  std::array<std::vector<double>, K> buffers_;
};

/// fn(first, count) over [begin, end) in chunks of kChunk.
template <typename Fn>
void in_chunks(long long begin, long long end, Fn fn) {
  for (long long first = begin; first < end; first += static_cast<long long>(kChunk))
    fn(first, std::min(static_cast<long long>(kChunk), end - first));
}

/// Sum and count of the finite samples.
std::pair<long double, size_t> finite_sum(const StepReader<double>& y) {
  using Sum = std::pair<long double, size_t>;
  return fold_steps(y, Sum{0.0L, 0}, [](Sum acc, size_t, double v) { return std::isnan(v) ? acc : Sum{acc.first + v, acc.second + 1}; });
}

/// Keeps the angle and gap count at the block edges of each factor among indices
/// first .. first + count - 1, whose values are theta[0..count) and missing[0..count).
void keep_edges(std::vector<BlockEdges>& edges, size_t n, size_t first, size_t count, const double* theta, const double* missing) {
  for (BlockEdges& e : edges) {
    const auto m = static_cast<size_t>(e.m);
    const size_t last_edge = std::min(kMaxAcfAverages, n / m) * m;
    for (size_t k = (first + m - 1) / m * m; k < first + count && k <= last_edge; k += m) {
      e.theta.push_back(theta[k - first]);
      e.missing.push_back(missing ? missing[k - first] : 0.0);
    }
  }
}

/// The integral of y, two passes over it, and the block edges of `acf_factors`.
Integrated integrate(const StepReader<double>& y, const DoubleTapes& tapes, std::span<const long long> acf_factors) {
  const size_t n = y.size();
  const auto [sum, finite] = finite_sum(y);
  const double mean = finite > 0 ? static_cast<double>(sum / static_cast<long double>(finite)) : 0.0;
  Integrated out;
  out.size = n + 1;
  out.has_missing = finite != n;
  out.theta = tapes(out.size);
  if (out.has_missing) out.missing = tapes(out.size);
  for (long long m : acf_factors) out.edges.push_back({m, {}, {}});
  std::vector<double> buffer, theta(kChunk), missing(out.has_missing ? kChunk : 0);
  const double zero = 0.0;
  out.theta->write(0, std::span(&zero, 1));
  if (out.has_missing) out.missing->write(0, std::span(&zero, 1));
  keep_edges(out.edges, n, 0, 1, &zero, out.has_missing ? &zero : nullptr);
  RunningAngle angle;
  in_chunks(0, static_cast<long long>(n), [&](long long first, long long count) {
    const std::span<const double> ys = y.view(static_cast<size_t>(first), static_cast<size_t>(count), buffer);
    for (size_t start = 0; start < ys.size(); start += RunningAngle::kBlock)  // kChunk is a multiple of kBlock
      angle.add_block(ys.data() + start, std::min(RunningAngle::kBlock, ys.size() - start), mean, theta.data() + start,
                      out.has_missing ? missing.data() + start : nullptr);
    const auto written = static_cast<size_t>(count), at = static_cast<size_t>(first) + 1;
    out.theta->write(at, std::span<const double>(theta.data(), written));
    if (out.has_missing) out.missing->write(at, std::span<const double>(missing.data(), written));
    keep_edges(out.edges, n, at, written, theta.data(), out.has_missing ? missing.data() : nullptr);
  });
  return out;
}

/// Adds the squared second differences c[t] - 2 b[t] + a[t], t in [0, count), to four
/// accumulators: lane t % 4 for the first `quads` (a multiple of 4), the first lane beyond.
/// Four accumulators break the dependency chain without reassociating within one, and a sum
/// taken in pieces that start at multiples of 4 is the same to the bit as in one go.
GYROFUSE_LANE_LOOP void add_squares(const double* a, const double* b, const double* c, long long count, long long quads, std::array<double, 4>& acc) {
  auto [s0, s1, s2, s3] = acc;  // in registers: acc may alias the inputs as far as the compiler knows
  long long t = 0;
  for (; t < quads; t += 4) {
    const double d0 = c[t] - 2.0 * b[t] + a[t];
    const double d1 = c[t + 1] - 2.0 * b[t + 1] + a[t + 1];
    const double d2 = c[t + 2] - 2.0 * b[t + 2] + a[t + 2];
    const double d3 = c[t + 3] - 2.0 * b[t + 3] + a[t + 3];
    s0 += d0 * d0;
    s1 += d1 * d1;
    s2 += d2 * d2;
    s3 += d3 * d3;
  }
  for (; t < count; ++t) {
    const double d = c[t] - 2.0 * b[t] + a[t];
    s0 += d * d;
  }
  acc = {s0, s1, s2, s3};
}

/// add_squares over the windows that hold no gap (gaps_after[t] == gaps_before[t]), counting
/// them: a window with a gap adds an exact 0, so the lanes run without a branch.
GYROFUSE_LANE_LOOP void add_gapped_squares(const double* a, const double* b, const double* c, const double* gaps_before, const double* gaps_after,
                        long long count, long long quads, std::array<double, 4>& acc, long long& used) {
  auto [s0, s1, s2, s3] = acc;  // in registers: acc and used may alias the inputs as far as the compiler knows
  long long clean = 0;
  const auto square = [&](long long t) {
    const bool whole = gaps_after[t] == gaps_before[t];
    clean += whole;
    const double d = c[t] - 2.0 * b[t] + a[t];
    return whole ? d * d : 0.0;
  };
  long long t = 0;
  for (; t < quads; t += 4) {
    s0 += square(t);
    s1 += square(t + 1);
    s2 += square(t + 2);
    s3 += square(t + 3);
  }
  for (; t < count; ++t) s0 += square(t);
  acc = {s0, s1, s2, s3};
  used += clean;
}

/// add_gapped_squares in pieces of 4096 windows: a piece whose last window has seen no more
/// gaps than its first (the counts are cumulative) holds none, and takes add_squares, which
/// adds the same squares in the same lanes without reading the counts. A whole static segment
/// is such pieces, bit for bit the sum of add_gapped_squares.
void add_clean_squares(const double* a, const double* b, const double* c, const double* gaps_before, const double* gaps_after,
                       long long count, long long quads, std::array<double, 4>& acc, long long& used) {
  constexpr long long kPiece = 4096;  // a multiple of 4: each piece's lanes are where one pass puts them
  for (long long o = 0; o < count; o += kPiece) {
    const long long n = std::min(kPiece, count - o), q = std::clamp(quads - o, 0LL, n);
    if (gaps_after[o + n - 1] == gaps_before[o]) {
      add_squares(a + o, b + o, c + o, n, q, acc);
      used += n;
    } else {
      add_gapped_squares(a + o, b + o, c + o, gaps_before + o, gaps_after + o, n, q, acc, used);
    }
  }
}

/// The gap count before step k of the integral, read alone.
double gaps_before(const Integrated& in, long long k) {
  double v = 0.0;
  in.missing->read(static_cast<size_t>(k), std::span<double>(&v, 1));
  return v;
}

/// The first `quads` of a chunk [first, first + count) of windows whose whole fours end at `quads_end`.
long long quads_in(long long quads_end, long long first, long long count) { return std::clamp(quads_end - first, 0LL, count); }

/// Sums of squared second differences of theta at each lag m of `ms`, and the windows used, in
/// one pass: each distinct lag among 0, m and 2 m is read once a chunk, so octave factors share
/// most of their streams (2 m is the next factor's m). Each factor is fed its chunks from 0 in
/// order, its windows' lanes as add_squares lays them.
std::vector<std::pair<double, long long>> long_lag_sums(const Integrated& in, std::span<const long long> ms) {
  const auto size = static_cast<long long>(in.size);
  std::vector<long long> lags{0}, gap_lags{0};
  long long longest = 0;  // windows of the shortest lag
  for (long long m : ms) {
    lags.insert(lags.end(), {m, 2 * m});
    gap_lags.push_back(2 * m);
    longest = std::max(longest, size - 2 * m);
  }
  for (std::vector<long long>* v : {&lags, &gap_lags}) {
    std::sort(v->begin(), v->end());
    v->erase(std::unique(v->begin(), v->end()), v->end());
  }
  const auto index = [](const std::vector<long long>& v, long long lag) { return static_cast<size_t>(std::lower_bound(v.begin(), v.end(), lag) - v.begin()); };
  std::vector<std::vector<double>> theta_buffers(lags.size()), gap_buffers(gap_lags.size());
  std::vector<const double*> theta(lags.size()), gaps(gap_lags.size());
  std::vector<std::array<double, 4>> acc(ms.size(), {0.0, 0.0, 0.0, 0.0});
  std::vector<long long> used(ms.size(), 0);
  in_chunks(0, longest, [&](long long first, long long count) {
    const auto stream = [&](const StepTape<double>& tape, long long lag, std::vector<double>& buffer) -> const double* {
      const long long n = std::clamp(size - first - lag, 0LL, count);  // a long lag's stream ends before the chunk does
      return n > 0 ? tape.view(static_cast<size_t>(first + lag), static_cast<size_t>(n), buffer).data() : nullptr;
    };
    for (size_t i = 0; i < lags.size(); ++i) theta[i] = stream(*in.theta, lags[i], theta_buffers[i]);
    bool gaps_read = false;  // the gap streams, read only for a chunk whose windows hold a gap
    for (size_t j = 0; j < ms.size(); ++j) {
      const long long m = ms[j], windows = size - 2 * m, quads = windows - windows % 4, n = std::min(count, windows - first);
      if (n <= 0) continue;
      const double *a = theta[0], *b = theta[index(lags, m)], *c = theta[index(lags, 2 * m)];
      if (!in.has_missing || gaps_before(in, first) == gaps_before(in, first + n - 1 + 2 * m)) {
        add_squares(a, b, c, n, quads_in(quads, first, n), acc[j]);  // as add_clean_squares sums a chunk without gaps
        used[j] += n;
        continue;
      }
      for (size_t i = 0; i < gap_lags.size() && !gaps_read; ++i) gaps[i] = stream(*in.missing, gap_lags[i], gap_buffers[i]);
      gaps_read = true;
      add_clean_squares(a, b, c, gaps[0], gaps[index(gap_lags, 2 * m)], n, quads_in(quads, first, n), acc[j], used[j]);
    }
  });
  std::vector<std::pair<double, long long>> out;
  for (size_t j = 0; j < ms.size(); ++j) out.emplace_back((acc[j][0] + acc[j][1]) + (acc[j][2] + acc[j][3]), used[j]);
  return out;
}

/// Sums of squared second differences of theta at every factor of `ms`, and the windows used:
/// the factors whose three streams fit in cache together (m <= kBlock) in one pass over theta
/// (and the gap counts), block by block; the others in one pass of their own (long_lag_sums).
/// A day of 100 Hz samples has 16 octave factors up to kBlock, so the passes over its 69 MB
/// fall from 22 to 2.
std::vector<std::pair<double, long long>> second_difference_sums(const Integrated& in, std::span<const long long> ms) {
  constexpr long long kBlock = 32768;  ///< doubles: the streams of one block span at most 3 x 256 KB
  const auto size = static_cast<long long>(in.size);
  long long widest = 0;
  for (long long m : ms)
    if (m <= kBlock) widest = std::max(widest, m);
  std::vector<std::array<double, 4>> acc(ms.size(), {0.0, 0.0, 0.0, 0.0});
  std::vector<long long> used(ms.size(), 0);
  std::vector<double> theta_buffer, gaps_buffer;
  for (long long start = 0; start < size - 2 && widest > 0; start += kBlock) {
    const auto first = static_cast<size_t>(start), span = static_cast<size_t>(std::min(size, start + kBlock + 2 * widest) - start);
    const double* w = in.theta->view(first, span, theta_buffer).data();
    const double* g = in.has_missing ? in.missing->view(first, span, gaps_buffer).data() : nullptr;
    for (std::size_t j = 0; j < ms.size(); ++j) {
      const long long m = ms[j], windows = size - 2 * m, quads = windows - windows % 4;
      const long long count = std::min(start + kBlock, windows) - start;
      if (m > kBlock || count <= 0) continue;
      if (g) add_clean_squares(w, w + m, w + 2 * m, g, g + 2 * m, count, quads_in(quads, start, count), acc[j], used[j]);
      else add_squares(w, w + m, w + 2 * m, count, quads_in(quads, start, count), acc[j]);
    }
  }
  std::vector<long long> long_lags;
  for (long long m : ms)
    if (m > kBlock) long_lags.push_back(m);
  const std::vector<std::pair<double, long long>> long_sums = long_lag_sums(in, long_lags);
  std::vector<std::pair<double, long long>> out(ms.size());
  for (std::size_t j = 0, l = 0; j < ms.size(); ++j) {
    const long long windows = size - 2 * ms[j];
    const double sum = (acc[j][0] + acc[j][1]) + (acc[j][2] + acc[j][3]);
    if (ms[j] > kBlock) out[j] = long_sums[l++];
    else out[j] = {sum, in.has_missing ? used[j] : std::max(windows, 0LL)};
  }
  return out;
}

/// The squared third differences p3 - 3 p2 + 3 p1 - p0 of `count` windows, of those whose gap
/// counts gaps[0] and gaps[1] agree (all without gaps), after `sums` (the sum and the windows);
/// a function of its own, as fold_steps's blocks are.
[[gnu::noinline]] std::pair<double, long long> add_third_differences(const std::array<const double*, 4>& p, const double* const* gaps, long long count,
                                                                   std::pair<double, long long> sums) {
  auto [sum, used] = sums;
  const auto [p0, p1, p2, p3] = p;
  for (long long t = 0; t < count; ++t) {
    if (gaps && gaps[1][t] != gaps[0][t]) continue;
    const double d = p3[t] - 3.0 * p2[t] + 3.0 * p1[t] - p0[t];
    sum += d * d;
    ++used;
  }
  return {sum, used};
}

/// Sum of squared third differences of theta at lag m (the Hadamard variance), and the
/// windows used.
std::pair<double, long long> third_difference_sum(const Integrated& in, long long m) {
  const long long windows = static_cast<long long>(in.size) - 3 * m;
  Lagged<4> th(*in.theta, {0, m, 2 * m, 3 * m});
  std::optional<Lagged<2>> miss;
  if (in.has_missing) miss.emplace(*in.missing, std::array<long long, 2>{0, 3 * m});
  std::pair<double, long long> sums{0.0, 0};
  in_chunks(0, windows, [&](long long first, long long count) {
    std::array<const double*, 2> gaps{};
    if (miss) gaps = miss->at(first, count);
    sums = add_third_differences(th.at(first, count), miss ? gaps.data() : nullptr, count, sums);
  });
  return sums;
}

/// Sum of the squared sums of m consecutive second differences S_j = d_j + ... + d_{j+m-1},
/// d_i = theta_{i+2m} - 2 theta_{i+m} + theta_i, over the windows whose 3m - 1 samples are all
/// present (the modified Allan variance), and the windows used. S_j runs from S_{j-1}, and is
/// recomputed every max(4096, m) steps to bound rounding: each recomputation costs m, so a
/// tau costs O(N) whatever m is.
std::pair<double, long long> modified_sum(const Integrated& in, long long m) {
  const long long windows = static_cast<long long>(in.size) - 3 * m + 1;
  const long long refresh = std::max(4096LL, m);
  Lagged<3> fresh(*in.theta, {0, m, 2 * m});
  Lagged<4> th(*in.theta, {0, m, 2 * m, 3 * m});  // theta at j - 1 + i m
  std::optional<Lagged<2>> miss;                  // gaps before sample j and after j + 3m - 2
  if (in.has_missing) miss.emplace(*in.missing, std::array<long long, 2>{1, 3 * m});
  const auto clean = [&](long long j) {
    if (!in.has_missing) return true;
    double before = 0.0, after = 0.0;
    in.missing->read(static_cast<size_t>(j), std::span(&before, 1));
    in.missing->read(static_cast<size_t>(j + 3 * m - 1), std::span(&after, 1));
    return before == after;
  };
  double acc = 0.0;
  long long used = 0;
  for (long long r = 0; r < windows; r += refresh) {
    double sum = 0.0;
    in_chunks(r, r + m, [&](long long first, long long count) {
      const auto [a, b, c] = fresh.at(first, count);
      double running = sum;
      for (long long t = 0; t < count; ++t) running += c[t] - 2.0 * b[t] + a[t];
      sum = running;
    });
    if (clean(r)) {
      acc += sum * sum;
      ++used;
    }
    in_chunks(r, std::min(r + refresh, windows) - 1, [&](long long first, long long count) {  // j - 1
      const auto [p0, p1, p2, p3] = th.at(first, count);
      std::array<const double*, 2> gaps{};
      if (miss) gaps = miss->at(first, count);
      double running = sum, squares = acc;
      for (long long t = 0; t < count; ++t) {
        running += (p3[t] - 2.0 * p2[t] + p1[t]) - (p2[t] - 2.0 * p1[t] + p0[t]);  // + d_{j+m-1} - d_{j-1}
        if (miss && gaps[1][t] != gaps[0][t]) continue;
        squares += running * running;
        ++used;
      }
      sum = running;
      acc = squares;
    });
  }
  return {acc, used};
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

/// The first (at most kMaxAcfAverages) non-overlapping averages of the rate over m samples,
/// from the angle at the block edges; NaN where a block has a gap.
std::vector<double> block_means(const Integrated& in, long long m) {
  const auto e = std::find_if(in.edges.begin(), in.edges.end(), [m](const BlockEdges& b) { return b.m == m; });
  if (e == in.edges.end()) throw_bad_input("allan: no block edges kept for an averaging factor");
  std::vector<double> z(e->theta.size() - 1);
  for (size_t j = 0; j < z.size(); ++j)
    z[j] = e->missing[j + 1] != e->missing[j] ? std::numeric_limits<double>::quiet_NaN()
                                              : (e->theta[j + 1] - e->theta[j]) / static_cast<double>(m);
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

void check_series(const StepReader<double>& rate, double tau0_s, double confidence, size_t min_samples) {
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
  double th0 = 0.0, thn = 0.0;
  in.theta->read(0, std::span(&th0, 1));
  in.theta->read(static_cast<size_t>(n), std::span(&thn, 1));
  for (size_t k = 0; k < curve.points.size(); ++k) {
    AllanPoint& p = curve.points[k];
    const long long m = std::llround(p.tau_s / tau0_s);
    if (16 * m <= n || 2 * m > n) continue;
    // NIST SP 1065 eq. (25): every centre i = 1..n-1 of the angle reflected at both ends.
    double s = adev_sums[k];
    // With 2m <= n, centre i < m reaches back past the start only, and its mirror n - i
    // forward past the end only: theta*(-k) = 2 theta_0 - theta_k, theta*(n + k) = 2 theta_n - theta_(n-k).
    // Per chunk of centres i0 .. i0 + count - 1, the falling indices are read as rising runs.
    Lagged<3> rising(*in.theta, {0, m, n - m});  // theta_i, theta_(i+m), theta_(n-m+i)
    Lagged<3> falling(*in.theta, {m, n - m, n});  // theta_(m-i), theta_(n-i-m), theta_(n-i), reversed
    in_chunks(1, m, [&](long long first, long long count) {
      const auto [up_i, up_im, up_nmi] = rising.at(first, count);
      const auto [down_mi, down_nim, down_ni] = falling.at(1 - first - count, count);
      double sum = s;
      for (long long t = 0; t < count; ++t) {
        const long long r = count - 1 - t;
        const double head = (2.0 * th0 - down_mi[r]) - 2.0 * up_i[t] + up_im[t];
        const double tail = down_nim[r] - 2.0 * down_ni[r] + (2.0 * thn - up_nmi[t]);
        sum += head * head + tail * tail;
      }
      s = sum;
    });
    const double md = static_cast<double>(m), t_over_tau = static_cast<double>(n) / md;
    const double totvar = s / (2.0 * md * md * static_cast<double>(n - 1)) / total_variance_bias(p.alpha, 1.0 / t_over_tau);
    p.totdev = std::sqrt(totvar);
    p.totdev_edf = total_variance_edf(p.alpha, t_over_tau, p.edf);
    const Interval ci = chi2_interval(p.totdev, p.totdev_edf, curve.confidence);
    p.totdev_ci_lo = ci.lo;
    p.totdev_ci_hi = ci.hi;
  }
}

/// The integrals of N channels at indices first, first + 1, ..., made as the rows are read by
/// RunningAngle, so each value equals the channel's integral on a tape to the bit.
class RowAngles {
 public:
  RowAngles(const RowBlocks& rows, size_t count, std::span<const double> means)
      : rows_(rows), count_(count), n_(means.size()), means_(means.begin(), means.end()), state_(n_) {
    theta_.resize(n_ * kChunk);
    missing_.resize(n_ * kChunk);
  }
  /// theta[i][k] and the gap count before k, k = next .. next + len - 1 (len <= kChunk), of channel i
  /// at theta(i)[k - next], missing(i)[k - next].
  void advance(size_t len) {
    const size_t read = next_ < count_ ? std::min(len, count_ - next_) : 0;
    if (read > 0) rows_(next_, read, buffer_);
    for (size_t i = 0; i < n_; ++i) advance_channel(i, len, read);
    next_ += len;
  }
  [[nodiscard]] const double* theta(size_t i) const { return theta_.data() + i * kChunk; }
  [[nodiscard]] const double* missing(size_t i) const { return missing_.data() + i * kChunk; }

 private:
  struct Channel {
    RunningAngle angle;
    double last = 0.0;  ///< the integral through the last sample read
  };
  void advance_channel(size_t i, size_t len, size_t read) {
    Channel c = state_[i];
    double* theta = theta_.data() + i * kChunk;
    double* missing = missing_.data() + i * kChunk;
    const double mean = means_[i];
    for (size_t t = 0; t < len; ++t) {
      theta[t] = c.last;
      missing[t] = c.angle.gaps;
      if (t >= read) continue;
      if ((next_ + t) % RunningAngle::kBlock == 0) c.angle.next_block();
      c.last = c.angle.add(buffer_[t * n_ + i], mean);
    }
    state_[i] = c;
  }

  const RowBlocks& rows_;
  size_t count_, n_, next_ = 0;
  std::vector<double> means_;
  std::vector<Channel> state_;
  std::vector<double> buffer_, theta_, missing_;
};

/// Each channel's mean over its finite samples (0 without any), summed in long double as `integrate` does.
std::vector<double> channel_means(const RowBlocks& rows, size_t count, size_t n) {
  std::vector<long double> sum(n, 0.0L);
  std::vector<size_t> finite(n, 0);
  std::vector<double> buffer;
  for (size_t first = 0; first < count; first += kChunk) {
    const size_t len = std::min(kChunk, count - first);
    rows(first, len, buffer);
    for (size_t t = 0; t < len; ++t)
      for (size_t i = 0; i < n; ++i)
        if (const double v = buffer[t * n + i]; !std::isnan(v)) {
          sum[i] += v;
          ++finite[i];
        }
  }
  std::vector<double> means(n, 0.0);
  for (size_t i = 0; i < n; ++i)
    if (finite[i] > 0) means[i] = static_cast<double>(sum[i] / static_cast<long double>(finite[i]));
  return means;
}

/// Sums of the products of every two channels' second differences over `len` windows, for the
/// pairs whose windows hold no gap: the lower triangle of `sum` and `used`.
void add_products(const std::array<const RowAngles*, 3>& at, size_t len, Eigen::MatrixXd& sum, Eigen::MatrixXd& used) {
  const auto n = static_cast<size_t>(sum.rows());
  std::vector<double> d(n);
  std::vector<char> whole(n);
  for (size_t t = 0; t < len; ++t) {
    for (size_t i = 0; i < n; ++i) {
      d[i] = at[2]->theta(i)[t] - 2.0 * at[1]->theta(i)[t] + at[0]->theta(i)[t];
      whole[i] = at[2]->missing(i)[t] == at[0]->missing(i)[t];
    }
    for (size_t i = 0; i < n; ++i) {
      if (!whole[i]) continue;
      const auto r = static_cast<Eigen::Index>(i);
      for (size_t j = 0; j <= i; ++j)
        if (whole[j]) {
          sum(r, static_cast<Eigen::Index>(j)) += d[i] * d[j];
          used(r, static_cast<Eigen::Index>(j)) += 1.0;
        }
    }
  }
}

}  // namespace

AllanCurve overlapping_adev(std::span<const double> rate, double tau0_s, TauGrid grid, double confidence) {
  return overlapping_adev(SpanReader<double>(rate), tau0_s, grid, reused_memory_tape<double>, confidence);
}
AllanCurve overlapping_adev(std::span<const double> rate, double tau0_s, std::span<const long long> factors, double confidence) {
  return overlapping_adev(SpanReader<double>(rate), tau0_s, factors, reused_memory_tape<double>, confidence);
}
DeviationCurve modified_adev(std::span<const double> rate, double tau0_s, TauGrid grid, double confidence) {
  return modified_adev(SpanReader<double>(rate), tau0_s, grid, reused_memory_tape<double>, confidence);
}
DeviationCurve modified_adev(std::span<const double> rate, double tau0_s, std::span<const long long> factors, double confidence) {
  return modified_adev(SpanReader<double>(rate), tau0_s, factors, reused_memory_tape<double>, confidence);
}
DeviationCurve overlapping_hdev(std::span<const double> rate, double tau0_s, TauGrid grid, double confidence) {
  return overlapping_hdev(SpanReader<double>(rate), tau0_s, grid, reused_memory_tape<double>, confidence);
}
DeviationCurve overlapping_hdev(std::span<const double> rate, double tau0_s, std::span<const long long> factors, double confidence) {
  return overlapping_hdev(SpanReader<double>(rate), tau0_s, factors, reused_memory_tape<double>, confidence);
}
double allan_covariance(std::span<const double> a, std::span<const double> b, long long m) {
  if (a.size() != b.size()) throw_bad_input("allan_covariance: series differ in length");
  const RowBlocks rows = [a, b](size_t first, size_t count, std::vector<double>& out) {
    out.resize(2 * count);
    for (size_t k = 0; k < count; ++k) out[2 * k] = a[first + k], out[2 * k + 1] = b[first + k];
  };
  return allan_covariances(rows, a.size(), 2, m)(1, 0);
}

AllanCurve overlapping_adev(const StepReader<double>& rate, double tau0_s, TauGrid grid, const DoubleTapes& tapes, double confidence) {
  check_series(rate, tau0_s, confidence, 3);
  return overlapping_adev(rate, tau0_s, tau_factors(static_cast<long long>(rate.size()), grid), tapes, confidence);
}

AllanCurve overlapping_adev(const StepReader<double>& rate, double tau0_s, std::span<const long long> given, const DoubleTapes& tapes,
                            double confidence) {
  check_series(rate, tau0_s, confidence, 3);
  const std::vector<long long> factors = reachable(given, (static_cast<long long>(rate.size()) - 1) / 2);
  const Integrated in = integrate(rate, tapes, factors);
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

DeviationCurve modified_adev(const StepReader<double>& rate, double tau0_s, TauGrid grid, const DoubleTapes& tapes, double confidence) {
  check_series(rate, tau0_s, confidence, 4);
  return modified_adev(rate, tau0_s, tau_factors(static_cast<long long>(rate.size()), grid), tapes, confidence);
}

DeviationCurve modified_adev(const StepReader<double>& rate, double tau0_s, std::span<const long long> given, const DoubleTapes& tapes,
                             double confidence) {
  check_series(rate, tau0_s, confidence, 4);
  const std::vector<long long> factors = reachable(given, (static_cast<long long>(rate.size()) - 1) / 2);
  const Integrated in = integrate(rate, tapes, factors);
  DeviationCurve out;
  out.confidence = confidence;
  for (long long m : factors) {
    if (static_cast<long long>(in.size) - 3 * m + 1 < 1) break;
    const auto [acc, used] = modified_sum(in, m);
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

DeviationCurve overlapping_hdev(const StepReader<double>& rate, double tau0_s, TauGrid grid, const DoubleTapes& tapes, double confidence) {
  check_series(rate, tau0_s, confidence, 4);
  return overlapping_hdev(rate, tau0_s, tau_factors(static_cast<long long>(rate.size()), grid), tapes, confidence);
}

DeviationCurve overlapping_hdev(const StepReader<double>& rate, double tau0_s, std::span<const long long> given, const DoubleTapes& tapes,
                                double confidence) {
  check_series(rate, tau0_s, confidence, 4);
  const std::vector<long long> factors = reachable(given, (static_cast<long long>(rate.size()) - 1) / 2);
  const Integrated in = integrate(rate, tapes, factors);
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

Eigen::MatrixXd allan_covariances(const RowBlocks& rows, size_t count, int n, long long m) {
  if (n < 1 || m < 1) throw_bad_input("allan_covariances: need a channel and a factor of at least 1");
  const auto nn = static_cast<Eigen::Index>(n);
  Eigen::MatrixXd sum = Eigen::MatrixXd::Zero(nn, nn), used = Eigen::MatrixXd::Zero(nn, nn);
  const long long windows = static_cast<long long>(count) + 1 - 2 * m;
  if (windows > 0) {
    const std::vector<double> means = channel_means(rows, count, static_cast<size_t>(n));
    RowAngles at0(rows, count, means), at1(rows, count, means), at2(rows, count, means);
    in_chunks(0, m, [&](long long, long long len) { at1.advance(static_cast<size_t>(len)); });
    in_chunks(0, 2 * m, [&](long long, long long len) { at2.advance(static_cast<size_t>(len)); });
    in_chunks(0, windows, [&](long long, long long len) {
      for (RowAngles* c : {&at0, &at1, &at2}) c->advance(static_cast<size_t>(len));
      add_products({&at0, &at1, &at2}, static_cast<size_t>(len), sum, used);
    });
  }
  const double scale = 2.0 * static_cast<double>(m) * static_cast<double>(m);
  Eigen::MatrixXd cov(nn, nn);
  for (Eigen::Index i = 0; i < nn; ++i)
    for (Eigen::Index j = 0; j <= i; ++j)
      cov(i, j) = cov(j, i) = used(i, j) > 0.0 ? sum(i, j) / (scale * used(i, j)) : std::numeric_limits<double>::quiet_NaN();
  return cov;
}

}  // namespace gyrofuse::core
