// What the array tells about itself while it moves: the N-cornered hat and the mounting check.
#include <Eigen/Cholesky>
#include <algorithm>
#include <array>
#include <cmath>
#include <span>
#include <tuple>
#include <utility>

#include "gyrofuse/core/identify.hpp"
#include "rest_windows.hpp"
#include "row_blocks.hpp"

namespace gyrofuse::core {

namespace {

/// Variance of a series of first differences, robust to the few where the rate did not cancel
/// (turns seen through unequal scale factors): the values within 5 sigma of the median, sigma
/// from the MAD. The clipped variance, not the MAD itself, is the estimate: a MAD of values
/// quantised to an LSB comparable to the noise is biased by the LSB, the variance is not.
/// Clipping at 3.5 to 6.5 true sigmas (a MAD off by 30 %) biases it by under 1 %.
/// The median and the MAD come from at most 2^20 of the values spread evenly over the series:
/// they only place the clip, and 2^20 Gaussian values place it to 0.1 % of sigma (1.25 / sqrt(n)
/// for the median, about 1.1 / sqrt(n) for the MAD), which moves the clipped variance by under
/// 1e-6 of itself (the density at 5 sigma is 1.5e-6).
struct Clipped {
  double median = 0.0, limit = INFINITY, sum = 0.0, sq = 0.0, kept = 0.0;
  /// The clip from the sample (reordered).
  static Clipped about(std::vector<double>& sample) {
    Clipped c;
    if (sample.empty()) return c;
    const auto mid = sample.begin() + static_cast<std::ptrdiff_t>(sample.size() / 2);
    std::nth_element(sample.begin(), mid, sample.end());
    c.median = *mid;
    for (double& v : sample) v = std::abs(v - c.median);
    std::nth_element(sample.begin(), mid, sample.end());
    c.limit = *mid > 0.0 ? 5.0 * 1.4826 * *mid : INFINITY;
    return c;
  }
  void add(double v) {
    if (!std::isfinite(v) || !(std::abs(v - median) <= limit)) return;
    sum += v;
    sq += v * v;
    kept += 1.0;
  }
  [[nodiscard]] double variance() const { return kept > 1.0 ? (sq - sum * sum / kept) / (kept - 1.0) : NAN; }
};

/// One pair's first differences of y_i - y_j, v_k = (y_i - y_j)(k + 1) - (y_i - y_j)(k).
double pair_difference(std::span<const double> before, std::span<const double> row, size_t i, size_t j) {
  return (row[i] - row[j]) - (before[i] - before[j]);
}

/// Pairs of gyros (i, j), i < j, whose differences the N-cornered hat reads.
using GyroPair = std::pair<size_t, size_t>;

/// The clipped sums and finite counts of G pairs over one run of rows (for_each_row_run), after
/// `clipped` and `finite`: each pair's sums in order of the rows, in registers for the run, where
/// a row at a time through all pairs kept them in memory.
template <size_t G>
[[gnu::noinline]] void add_pair_run(const double* run, size_t pairs, size_t n, const GyroPair* ij, Clipped* clipped, size_t* finite) {
  std::array<GyroPair, G> pair;
  std::array<Clipped, G> c;
  std::array<size_t, G> f;
  std::copy_n(ij, G, pair.begin());
  std::copy_n(clipped, G, c.begin());
  std::copy_n(finite, G, f.begin());
  for (size_t k = 1; k <= pairs; ++k) {
    const std::span<const double> before(run + (k - 1) * n, n), row(run + k * n, n);
    for (size_t g = 0; g < G; ++g) {
      const double v = pair_difference(before, row, pair[g].first, pair[g].second);
      f[g] += std::isfinite(v) ? 1 : 0;
      c[g].add(v);
    }
  }
  std::copy_n(c.begin(), G, clipped);
  std::copy_n(f.begin(), G, finite);
}

/// add_pair_run of every pair, three at a time (their 15 sums fit the registers).
void add_pairs_run(const double* run, size_t pairs, size_t n, const std::vector<GyroPair>& ij, std::vector<Clipped>& clipped,
                   std::vector<size_t>& finite) {
  for (size_t p = 0; p < ij.size();) {
    const size_t left = ij.size() - p;
    if (left >= 3) {
      add_pair_run<3>(run, pairs, n, &ij[p], &clipped[p], &finite[p]);
      p += 3;
    } else if (left == 2) {
      add_pair_run<2>(run, pairs, n, &ij[p], &clipped[p], &finite[p]);
      p += 2;
    } else {
      add_pair_run<1>(run, pairs, n, &ij[p], &clipped[p], &finite[p]);
      p += 1;
    }
  }
}

/// Half the robust variance of every pair's first differences (robust_variance): s_i^2 + s_j^2
/// for white noise. Two passes over the rows: the finite differences of at most 2^20 rows,
/// spread evenly over them, that place the median and the MAD, then the clipped sums.
std::vector<double> pair_variances(const RowBlocks& block, size_t rows, size_t n, long long& pairs) {
  constexpr std::size_t kMaxValues = std::size_t{1} << 20;
  std::vector<GyroPair> ij;
  for (size_t i = 0; i < n; ++i)
    for (size_t j = i + 1; j < n; ++j) ij.emplace_back(i, j);
  EvenSample every(rows > 1 ? rows - 1 : 0, kMaxValues);
  std::vector<std::vector<double>> sample(ij.size());
  detail::for_each_row_pair(block, rows, n, [&](std::span<const double> before, std::span<const double> row) {
    if (!every.take()) return;
    for (size_t p = 0; p < ij.size(); ++p)
      if (const double v = pair_difference(before, row, ij[p].first, ij[p].second); std::isfinite(v)) sample[p].push_back(v);
  });
  std::vector<Clipped> clipped;
  for (auto& s : sample) clipped.push_back(Clipped::about(s));
  std::vector<size_t> finite(ij.size(), 0);
  detail::for_each_row_run(block, rows, n, [&](const double* run, size_t count) { add_pairs_run(run, count, n, ij, clipped, finite); });
  pairs = ij.empty() ? 0 : static_cast<long long>(finite.back());
  std::vector<double> out;
  for (size_t p = 0; p < ij.size(); ++p) out.push_back(finite[p] < 2 ? NAN : clipped[p].variance() / 2.0);
  return out;
}

/// Sample statistics of the three axes of two gyros over the samples where all six are finite:
/// (ref x, y, z, gyro x, y, z) a sample at a time.
struct AxisCorrelation {
  Eigen::Matrix<double, 6, 1> sum = Eigen::Matrix<double, 6, 1>::Zero();
  Eigen::Matrix<double, 6, 6> sq = Eigen::Matrix<double, 6, 6>::Zero();
  double count = 0.0;
  void add(const Eigen::Matrix<double, 6, 1>& v) {
    if (!v.allFinite()) return;
    sum += v;
    sq += v * v.transpose();
    count += 1.0;
  }
  [[nodiscard]] Eigen::Matrix3d correlation() const {
    Eigen::Matrix3d c = Eigen::Matrix3d::Zero();
    if (count < 3.0) return c;
    const Eigen::Matrix<double, 6, 6> cov = (sq - sum * sum.transpose() / count) / (count - 1.0);
    for (int r = 0; r < 3; ++r)
      for (int q = 0; q < 3; ++q) {
        const double denom = std::sqrt(cov(r, r) * cov(3 + q, 3 + q));
        c(r, q) = denom > 0.0 ? cov(r, 3 + q) / denom : 0.0;
      }
    return c;
  }
};

/// The signed permutation P maximising sum_r P(r, q) C(r, q): 6 permutations, the sign of each
/// entry then follows from C.
MountingCheck best_signed_permutation(const Eigen::Matrix3d& c) {
  static constexpr int kPermutations[6][3] = {{0, 1, 2}, {0, 2, 1}, {1, 0, 2}, {1, 2, 0}, {2, 0, 1}, {2, 1, 0}};
  MountingCheck best;
  double best_score = -1.0;
  for (const auto& p : kPermutations) {
    double score = 0.0;
    for (int r = 0; r < 3; ++r) score += std::abs(c(r, p[r]));
    if (score <= best_score) continue;
    best_score = score;
    best.detected.setZero();
    for (int r = 0; r < 3; ++r) {
      best.detected(r, p[r]) = c(r, p[r]) < 0.0 ? -1.0 : 1.0;
      best.correlation[static_cast<size_t>(r)] = std::abs(c(r, p[r]));
    }
  }
  best.determined = *std::min_element(best.correlation.begin(), best.correlation.end()) >= 0.5;
  return best;
}

}  // namespace

HatEstimate n_cornered_hat(std::span<const double> y, int n) {
  return detail::n_cornered_hat(detail::rows_of(y, static_cast<size_t>(n)), y.size() / static_cast<size_t>(n), n);
}

HatEstimate detail::n_cornered_hat(const RowBlocks& block, size_t count, int n) {
  HatEstimate out;
  if (n < 3) return out;
  const auto nn = static_cast<size_t>(n);
  const size_t rows = nn * (nn - 1) / 2;
  Eigen::MatrixXd a = Eigen::MatrixXd::Zero(static_cast<Eigen::Index>(rows), n);
  const std::vector<double> variances = pair_variances(block, count, nn, out.pairs);
  const Eigen::VectorXd s = Eigen::Map<const Eigen::VectorXd>(variances.data(), static_cast<Eigen::Index>(rows));
  Eigen::Index row = 0;
  for (size_t i = 0; i < nn; ++i)
    for (size_t j = i + 1; j < nn; ++j, ++row) a(row, static_cast<Eigen::Index>(i)) = a(row, static_cast<Eigen::Index>(j)) = 1.0;
  if (!s.allFinite() || out.pairs < 2) return out;
  // Least squares: A^T A = (N - 2) I + 1 1^T is positive definite for N >= 3.
  const Eigen::LDLT<Eigen::MatrixXd> normal(a.transpose() * a);
  if (normal.info() != Eigen::Success || !normal.isPositive()) return out;
  const Eigen::MatrixXd g = normal.solve(a.transpose());  // var_i = sum_row g(i, row) S_row
  const Eigen::VectorXd var = g * s;
  // var(S) of a sample variance of m Gaussian values: 2 S^2 / m.
  const Eigen::VectorXd var_s = s.array().square() * (2.0 / static_cast<double>(out.pairs));
  for (int i = 0; i < n; ++i) {
    const double v = std::max(var[i], 0.0);
    const double sd_var = std::sqrt((g.row(i).array().square() * var_s.transpose().array()).sum());
    out.sigma_dps.push_back(std::sqrt(v));
    out.sigma_1sigma_dps.push_back(v > 0.0 ? sd_var / (2.0 * std::sqrt(v)) : std::sqrt(sd_var));
  }
  return out;
}

namespace {

/// The smallest value v of d (reordered) with at least `recurs` values in [v, v (1 + 1e-6)],
/// taking the values in ascending runs from the smallest; 0 when none. Only the smallest
/// values are sorted, more of them while their runs do not decide it: the first run that
/// recurs is found the same as in d sorted whole.
double smallest_recurring(std::vector<double>& d, std::size_t recurs) {
  for (std::size_t sorted = std::min(d.size(), 8 * recurs);; sorted = std::min(d.size(), 8 * sorted)) {
    const auto end_sorted = d.begin() + static_cast<std::ptrdiff_t>(sorted);
    std::nth_element(d.begin(), end_sorted - 1, d.end());
    std::sort(d.begin(), end_sorted);
    for (std::size_t k = 0; k < sorted;) {
      std::size_t end = k;
      while (end < sorted && d[end] <= d[k] * (1.0 + 1e-6)) ++end;
      if (end - k >= recurs) return d[k];
      if (end == sorted && sorted < d.size()) break;  // the run may go on past the sorted values
      k = end;
    }
    if (sorted == d.size()) return 0.0;
  }
}

}  // namespace

double output_step_dps(std::span<const double> y) { return output_step_dps(SpanReader<double>(y)); }

double output_step_dps(const StepReader<double>& y) {
  constexpr std::size_t kMaxDifferences = 1'000'000, kRead = 65536;
  std::vector<double> d, buffer;
  double previous = NAN;
  for (std::size_t first = 0; first < y.size() && d.size() < kMaxDifferences; first += kRead) {
    const std::span<const double> part = y.view(first, std::min(kRead, y.size() - first), buffer);
    for (std::size_t j = 0; j < part.size() && d.size() < kMaxDifferences; ++j) {
      const double step = std::abs(part[j] - previous);
      if (std::isfinite(step) && step > 0.0) d.push_back(step);
      previous = part[j];
    }
  }
  if (d.size() < 100) return 0.0;
  // The step is the smallest difference that recurs (a glitch's differences do not): at least
  // 0.1 % of them within 1e-6 of it.
  const double step = smallest_recurring(d, std::max<std::size_t>(10, d.size() / 1000));
  if (step == 0.0) return 0.0;
  const auto on_grid = std::count_if(d.begin(), d.end(), [step](double v) {
    const double units = v / step;
    return std::abs(units - std::round(units)) <= 1e-6 * std::max(1.0, units);
  });
  return static_cast<double>(on_grid) >= 0.99 * static_cast<double>(d.size()) ? step : 0.0;
}

namespace {

/// Within each rest, about its mean: the per-sample scatter, the lag-1 correlation and the
/// scatter of whole `block`-sample means (each rest loses one degree of freedom to its mean).
/// Two passes over each rest, a window at a time.
struct RestScatter {
  double ss = 0.0, lag = 0.0, dof = 0.0, block_ss = 0.0, block_dof = 0.0;
  /// The squares about the mean and the lag-1 products of one window's finite samples
  /// [begin, end) of a rest that ends at `last`, after `sums`; a function of its own, as
  /// fold_steps's blocks are.
  [[gnu::noinline]] static std::pair<double, double> add_scatter(const detail::Window& w, std::size_t begin, std::size_t end, std::size_t last,
                                                               double mean, std::pair<double, double> sums) {
    auto [squares, lagged] = sums;
    for (std::size_t k = begin; k < end; ++k) {
      if (!std::isfinite(w[k])) continue;
      squares += (w[k] - mean) * (w[k] - mean);
      if (k + 1 < last && std::isfinite(w[k + 1])) lagged += (w[k] - mean) * (w[k + 1] - mean);
    }
    return {squares, lagged};
  }
  void add(const StepReader<double>& y, const StaticSegment& r, std::size_t block) {
    const detail::FiniteSum f = detail::finite_sum(y, r, block);
    if (f.count < 2.0) return;
    const double mean = f.sum / f.count;
    std::vector<double> means;  // of the whole seconds: a second with a gap is skipped
    detail::for_each_rest_window(y, r, block, [&](const detail::Window& w, std::size_t begin, std::size_t end) {
      std::tie(ss, lag) = add_scatter(w, begin, end, r.last, mean, {ss, lag});
      for (std::size_t b = begin; b < end && b + block <= r.last; b += block) {
        double m = 0.0;
        for (std::size_t k = b; k < b + block; ++k) m += w[k];
        if (std::isfinite(m)) means.push_back(m / static_cast<double>(block));
      }
    });
    dof += f.count - 1.0;
    add_block_means(means);
  }
  /// The rest's block means about their mean.
  void add_block_means(const std::vector<double>& means) {
    if (means.size() < 2) return;
    double mean = 0.0;
    for (double m : means) mean += m / static_cast<double>(means.size());
    for (double m : means) block_ss += (m - mean) * (m - mean);
    block_dof += static_cast<double>(means.size() - 1);
  }
};

}  // namespace

SampleNoise sample_noise(const StaticSamples& board, const std::vector<StaticSegment>& rests, int axis, double dt_s, const DoubleTapes& tapes) {
  SampleNoise out;
  const auto block = static_cast<std::size_t>(std::max(1.0, std::round(1.0 / dt_s)));
  for (int i = 0; i < board.gyros; ++i) {
    const std::unique_ptr<StepTape<double>> y = copy_to_tape(ChannelSeries(board, axis, i), tapes);
    RestScatter s;
    for (const StaticSegment& r : rests) s.add(*y, r, block);
    out.sigma_sample_dps.push_back(s.dof > 0.0 ? std::sqrt(s.ss / s.dof) : NAN);
    out.lag1_correlation.push_back(s.ss > 0.0 ? s.lag / s.ss : NAN);
    out.sigma_1s_mean_dps.push_back(s.block_dof > 0.0 ? std::sqrt(s.block_ss / s.block_dof) : NAN);
    out.output_step_dps.push_back(output_step_dps(*y));
    out.coloured.push_back(fit_coloured_noise(*y, rests, dt_s));
  }
  return out;
}

std::vector<MountingCheck> check_mounting(const StaticSamples& board) {
  std::vector<MountingCheck> out;
  if (board.axes != kBoardAxes || board.gyros < 2) return out;
  constexpr size_t kBlock = 65536;
  const auto n = static_cast<size_t>(board.gyros);
  std::vector<AxisCorrelation> pairs(n);  // gyro 0 against gyro i, in one pass a block at a time
  std::array<std::vector<double>, kBoardAxes> y;
  Eigen::Matrix<double, 6, 1> v;
  for (size_t first = 0; first < board.count; first += kBlock) {
    const size_t count = std::min(kBlock, board.count - first);
    for (int a = 0; a < kBoardAxes; ++a) board.block(a, first, count, y[static_cast<size_t>(a)]);
    for (size_t i = 1; i < n; ++i)
      for (size_t j = 0; j < count; ++j) {
        for (size_t a = 0; a < 3; ++a) {
          v[static_cast<Eigen::Index>(a)] = y[a][j * n];
          v[static_cast<Eigen::Index>(3 + a)] = y[a][j * n + i];
        }
        pairs[i].add(v);
      }
  }
  for (size_t i = 0; i < n; ++i) {
    MountingCheck check = best_signed_permutation(i == 0 ? Eigen::Matrix3d::Identity() : pairs[i].correlation());
    check.gyro = static_cast<int>(i);
    out.push_back(check);
  }
  return out;
}

}  // namespace gyrofuse::core
