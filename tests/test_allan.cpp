#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <random>

#include "gyrofuse/base/error.hpp"
#include "gyrofuse/core/allan.hpp"
#include "gyrofuse/core/simulator.hpp"
#include "gyrofuse/pipeline/disk_tape.hpp"

using namespace gyrofuse::core;

namespace {
std::vector<double> white(size_t n, double sigma, std::uint64_t seed) {
  NormalSource normal(seed);
  std::vector<double> y(n);
  for (double& v : y) v = sigma * normal.next();
  return y;
}
/// NIST SP 1065 section 12.4 test data: n(i+1) = 16807 n(i) mod 2147483647, n(1) = 1234567890,
/// divided by 2147483647, 1000 frequency values at tau0 = 1 s.
std::vector<double> nist_sp1065_data() {
  std::vector<double> y(1000);
  long long n = 1234567890;
  for (double& v : y) {
    v = static_cast<double>(n) / 2147483647.0;
    n = (16807LL * n) % 2147483647LL;
  }
  return y;
}
const AllanPoint* at_m(const AllanCurve& c, double tau_s) {
  for (const auto& p : c.points)
    if (std::abs(p.tau_s - tau_s) < 1e-9 * tau_s) return &p;
  return nullptr;
}
}  // namespace

// NIST SP 1065 (Riley, Handbook of Frequency Stability Analysis), section 12.4: the 1000-point
// frequency data set from the generator n(i+1) = 16807 n(i) mod 2147483647, n(1) = 1234567890,
// divided by 2147483647, tau0 = 1 s. Published overlapping ADEV to 7 digits.
TEST(Allan, MatchesTheNistSp1065TestSet) {
  const std::vector<double> y = nist_sp1065_data();
  const AllanCurve c = overlapping_adev(y, 1.0, TauGrid::kAll);
  const double expected[3][2] = {{1.0, 2.922319e-01}, {10.0, 9.159953e-02}, {100.0, 3.241343e-02}};
  for (const auto& e : expected) {
    const AllanPoint* p = at_m(c, e[0]);
    ASSERT_NE(p, nullptr);
    EXPECT_NEAR(p->adev / e[1], 1.0, 1e-6) << "tau " << e[0];
  }
}

// The same NIST data set: published modified Allan deviation (NIST SP 1065, section 12.4).
TEST(Allan, ModifiedDeviationMatchesTheNistSp1065TestSet) {
  const std::vector<double> y = nist_sp1065_data();
  const DeviationCurve c = modified_adev(y, 1.0, TauGrid::kAll);
  const double expected[3][2] = {{1.0, 2.922319e-01}, {10.0, 6.172376e-02}, {100.0, 2.170921e-02}};
  for (const auto& e : expected) {
    const auto it = std::find(c.tau_s.begin(), c.tau_s.end(), e[0]);
    ASSERT_NE(it, c.tau_s.end());
    EXPECT_NEAR(c.dev[static_cast<size_t>(it - c.tau_s.begin())] / e[1], 1.0, 1e-6) << "tau " << e[0];
  }
}

// Beyond m = 4096 the running sum of second differences is refreshed every m windows (so each
// tau stays O(N)); at m = 8192 it must still equal the definition summed directly, O(N m).
TEST(Allan, ModifiedDeviationAtLongTauEqualsTheDirectSum) {
  NormalSource normal(5);
  std::vector<double> y(40000);
  for (double& v : y) v = 0.3 * normal.next();
  const DeviationCurve c = modified_adev(y, 0.01, TauGrid::kOctave);
  ASSERT_EQ(c.tau_s.back(), 81.92);
  const long long m = 8192;
  std::vector<long double> theta(y.size() + 1, 0.0L);
  for (size_t k = 0; k < y.size(); ++k) theta[k + 1] = theta[k] + y[k];
  const long long windows = static_cast<long long>(theta.size()) - 3 * m + 1;
  long double acc = 0.0L;
  for (long long j = 0; j < windows; ++j) {
    long double s = 0.0L;
    for (long long i = j; i < j + m; ++i) s += theta[static_cast<size_t>(i + 2 * m)] - 2 * theta[static_cast<size_t>(i + m)] + theta[static_cast<size_t>(i)];
    acc += s * s;
  }
  const double direct = std::sqrt(static_cast<double>(acc / (2.0L * m * m * m * m * windows)));
  EXPECT_EQ(c.n_windows.back(), windows);
  EXPECT_NEAR(c.dev.back() / direct, 1.0, 1e-9);
}

TEST(Allan, RandomWalkRecoversKAndItsSlope) {
  const double fs = 10.0, k_dps_per_sqrt_s = 1e-3;
  NormalSource normal(77);
  std::vector<double> y(200000);
  double w = 0.0;
  for (double& v : y) {
    w += k_dps_per_sqrt_s * std::sqrt(1.0 / fs) * normal.next();
    v = w;
  }
  const NoiseReadings r = read_noise_terms(overlapping_adev(y, 1.0 / fs));
  ASSERT_TRUE(r.rrw_deg_per_h_per_sqrt_h);
  EXPECT_NEAR(r.rrw_deg_per_h_per_sqrt_h->value / (k_dps_per_sqrt_s * 216000.0), 1.0, 0.10);
  EXPECT_GE(r.rrw_deg_per_h_per_sqrt_h->points, 3);
}

TEST(Allan, GaussMarkovBiasInstabilityIsRecovered) {
  SimulationSpec spec;
  spec.rate_hz = 10.0;
  spec.duration_s = 6 * 3600.0;
  spec.seed = 5;
  spec.bias_corr_time_min_s = 1.0;
  spec.bias_corr_time_max_s = 100.0;
  GyroNoiseSpec g;
  g.arw_deg_per_sqrt_h.fill(0.2);  // white noise meets the 10 deg/h floor near tau = 3 s
  g.bias_instability_deg_per_h.fill(10.0);
  spec.gyros = {g};
  ArraySimulator sim(spec);
  std::vector<double> y;
  std::array<double, 3> truth{};
  std::vector<double> m(3);
  double t = 0;
  while (sim.next(t, truth, m)) y.push_back(m[0]);
  const NoiseReadings r = read_noise_terms(overlapping_adev(y, 0.1));
  ASSERT_TRUE(r.bias_instability_deg_per_h) << r.bias_instability_note;
  EXPECT_NEAR(r.bias_instability_deg_per_h->value / 10.0, 1.0, 0.20);
  EXPECT_NEAR(r.combined.bias_instability_deg_per_h / 10.0, 1.0, 0.35);
  ASSERT_TRUE(r.arw_deg_per_sqrt_h);
  EXPECT_NEAR(r.arw_deg_per_sqrt_h->value / 0.2, 1.0, 0.10);
}

// Angle quantisation of step q with subtractive dither: the rounding errors are then exactly
// independent and uniform, the IEEE Std 952 model of quantisation noise: white angle noise of
// variance q^2 / 12, ADEV = sqrt(3) Q / tau with Q = q / sqrt(12) (Annex C.1).
TEST(Allan, QuantisedAngleShowsMinusOneSlope) {
  const double q = 0.01, fs = 100.0, rate = 0.123456789;
  std::mt19937_64 engine(17);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  std::vector<double> y(100000);
  double prev = 0.0;
  for (size_t k = 0; k < y.size(); ++k) {
    const double dither = q * unit(engine);
    const double angle = std::round((rate * static_cast<double>(k + 1) / fs + dither) / q) * q - dither;
    y[k] = (angle - prev) * fs;
    prev = angle;
  }
  const NoiseReadings r = read_noise_terms(overlapping_adev(y, 1.0 / fs));
  ASSERT_TRUE(r.quantization_deg);
  EXPECT_NEAR(r.quantization_deg->value / (q / std::sqrt(12.0)), 1.0, 0.05);
  EXPECT_GE(r.quantization_deg->points, 3);
  EXPECT_FALSE(r.arw_deg_per_sqrt_h);
}

TEST(Allan, GapsRemoveExactlyTheWindowsThatTouchThemAndDoNotBias) {
  const size_t n = 50000, gap_at = 20000, gap = 700;
  std::vector<double> y = white(n, 1.0, 9);
  const AllanCurve full = overlapping_adev(y, 1.0);
  for (size_t k = gap_at; k < gap_at + gap; ++k) y[k] = NAN;
  const AllanCurve holed = overlapping_adev(y, 1.0);
  ASSERT_GE(full.points.size(), holed.points.size());
  for (size_t i = 0; i < holed.points.size(); ++i) {
    const long long m = std::llround(holed.points[i].tau_s);
    if (2 * m > static_cast<long long>(gap_at)) break;  // windows must fit beside the gap
    // A window [k, k + 2m) touches [gap_at, gap_at + gap) for gap + 2m - 1 values of k.
    EXPECT_EQ(holed.points[i].n_windows, full.points[i].n_windows - static_cast<long long>(gap) - 2 * m + 1);
    const double truth = 1.0 / std::sqrt(static_cast<double>(m));
    if (m <= 256) {
      EXPECT_LT(holed.points[i].ci_lo, truth * 1.15) << m;
      EXPECT_GT(holed.points[i].ci_hi, truth * 0.85) << m;
    }
  }
}

TEST(Allan, TauGrids) {
  EXPECT_EQ(tau_factors(100, TauGrid::kOctave), (std::vector<long long>{1, 2, 4, 8, 16, 32}));
  const auto dense = tau_factors(100000, TauGrid::kDense);
  // about 10 per decade up to (N - 1) / 2
  EXPECT_GE(dense.size(), 40u);
  EXPECT_LE(dense.back(), 49999);
  EXPECT_EQ(tau_factors(11, TauGrid::kAll).size(), 5u);
}

TEST(Allan, ChiSquaredQuantilesMatchTables) {
  EXPECT_NEAR(chi2_quantile(0.975, 10), 20.483, 1e-3);
  EXPECT_NEAR(chi2_quantile(0.025, 10), 3.247, 1e-3);
  EXPECT_NEAR(chi2_quantile(0.5, 1), 0.4549, 1e-4);
  EXPECT_NEAR(chi2_quantile(0.95, 2.5), 6.8, 0.5);  // between the dof 2 (5.991) and 3 (7.815) rows
  // Across the switch to Wilson-Hilferty at 1000 dof the quantile is continuous.
  EXPECT_NEAR(chi2_quantile(0.8415, 1000.5) / chi2_quantile(0.8415, 999.5), 1.0, 2e-3);
  EXPECT_NEAR(chi2_quantile(0.975, 2000.0), 2125.84, 0.05);
}

TEST(Allan, RejectsTooShortSeries) {
  const std::vector<double> y = {1.0, 2.0};
  EXPECT_THROW((void)overlapping_adev(y, 1.0), gyrofuse::Error);
}

namespace {
void expect_same(const DeviationCurve& disk, const DeviationCurve& memory) {
  EXPECT_EQ(disk.tau_s, memory.tau_s);
  EXPECT_EQ(disk.dev, memory.dev);
  EXPECT_EQ(disk.n_windows, memory.n_windows);
  EXPECT_EQ(disk.alpha, memory.alpha);
  EXPECT_EQ(disk.ci_lo, memory.ci_lo);
}

/// NIST SP 1065 eq. (25) summed as written, over the angle reflected at both ends.
double total_deviation_by_definition(const std::vector<double>& y, long long m) {
  long double mean = 0.0L;
  for (double v : y) mean += v;
  mean /= static_cast<long double>(y.size());
  std::vector<long double> theta(y.size() + 1, 0.0L);
  for (size_t k = 0; k < y.size(); ++k) theta[k + 1] = theta[k] + (y[k] - mean);
  const auto n = static_cast<long long>(y.size());
  const auto star = [&](long long i) {
    if (i < 0) return 2.0L * theta[0] - theta[static_cast<size_t>(-i)];
    if (i > n) return 2.0L * theta[static_cast<size_t>(n)] - theta[static_cast<size_t>(2 * n - i)];
    return theta[static_cast<size_t>(i)];
  };
  long double s = 0.0L;
  for (long long i = 1; i < n; ++i) {
    const long double d = star(i - m) - 2.0L * theta[static_cast<size_t>(i)] + star(i + m);
    s += d * d;
  }
  return std::sqrt(static_cast<double>(s / (2.0L * static_cast<long double>(m * m) * static_cast<long double>(n - 1))));
}
/// The overlapping ADEV at factor m summed as written (NIST SP 1065 eq. 14), in long double,
/// over the windows without a gap.
double adev_by_definition(const std::vector<double>& y, long long m) {
  long double mean = 0.0L;
  std::size_t finite = 0;
  for (double v : y)
    if (!std::isnan(v)) mean += v, ++finite;
  mean /= static_cast<long double>(finite);
  std::vector<long double> theta(y.size() + 1, 0.0L);
  std::vector<std::size_t> gaps(y.size() + 1, 0);
  for (size_t k = 0; k < y.size(); ++k) {
    theta[k + 1] = theta[k] + (std::isnan(y[k]) ? 0.0L : y[k] - mean);
    gaps[k + 1] = gaps[k] + (std::isnan(y[k]) ? 1 : 0);
  }
  const auto mm = static_cast<size_t>(m);
  long double s = 0.0L;
  std::size_t used = 0;
  for (size_t t = 0; t + 2 * mm <= y.size(); ++t) {
    if (gaps[t + 2 * mm] != gaps[t]) continue;
    const long double d = theta[t + 2 * mm] - 2.0L * theta[t + mm] + theta[t];
    s += d * d;
    ++used;
  }
  return std::sqrt(static_cast<double>(s / (2.0L * static_cast<long double>(m * m) * static_cast<long double>(used))));
}
}  // namespace

// GIVEN a series longer than the passes' chunks (32,768 steps), so that the sums at the long tau
// read three cursors a chunk at a time and the total deviation reads its ends in reverse,
// WHEN its deviations are computed with the integral on disk and in memory,
// THEN they are the same to the bit, with and without gaps, the ADEV at every factor equals its
// definition (those beyond a chunk, 65,536 and 131,072, summed in one pass that shares their
// lags; with gaps, the windows clear of them summed without reading the gap counts), and the
// total deviation at the longest tau equals its definition.
TEST(Allan, DeviationsOfASeriesOnDiskEqualThoseInMemory) {
  std::vector<double> y = white(300000, 0.4, 12);
  const auto tapes = gyrofuse::pipeline::disk_tapes<double>();
  for (const bool gaps : {false, true}) {
    if (gaps)
      for (size_t k = 100000; k < 100050; ++k) y[k] = NAN;
    const SpanReader<double> series(y);
    const AllanCurve disk = overlapping_adev(series, 0.01, TauGrid::kOctave, tapes), memory = overlapping_adev(y, 0.01);
    ASSERT_EQ(disk.points.size(), memory.points.size());
    for (size_t i = 0; i < disk.points.size(); ++i) {
      const AllanPoint &d = disk.points[i], &m = memory.points[i];
      EXPECT_EQ(d.adev, m.adev);
      EXPECT_EQ(d.n_windows, m.n_windows);
      EXPECT_EQ(d.alpha, m.alpha);
      EXPECT_EQ(std::isnan(d.totdev), std::isnan(m.totdev));
      if (!std::isnan(d.totdev)) {
        EXPECT_EQ(d.totdev, m.totdev);
      }
    }
    for (size_t i = 0; i < disk.points.size(); ++i)
      EXPECT_NEAR(disk.points[i].adev / adev_by_definition(y, std::llround(disk.points[i].tau_s / 0.01)), 1.0, 1e-9) << i;
    expect_same(modified_adev(series, 0.01, TauGrid::kOctave, tapes), modified_adev(y, 0.01));
    expect_same(overlapping_hdev(series, 0.01, TauGrid::kOctave, tapes), overlapping_hdev(y, 0.01));
    if (gaps) continue;
    const AllanPoint& longest = disk.points.back();
    ASSERT_EQ(longest.tau_s, 1310.72);
    ASSERT_EQ(longest.alpha, 0);  // white: the total variance needs no bias correction
    EXPECT_NEAR(longest.totdev / total_deviation_by_definition(y, 131072), 1.0, 1e-9);
  }
}

namespace {

/// Allan covariance by its definition: half the mean product of the two series' differences of
/// adjacent m-sample means, over the windows in which neither series has a gap. The means come
/// from prefix sums in long double, the gaps from prefix counts.
double allan_covariance_by_definition(const std::vector<double>& a, const std::vector<double>& b, size_t m) {
  const size_t n = a.size();
  std::vector<long double> sa(n + 1, 0.0L), sb(n + 1, 0.0L);
  std::vector<size_t> gaps(n + 1, 0);
  for (size_t k = 0; k < n; ++k) {
    const bool gap = std::isnan(a[k]) || std::isnan(b[k]);
    sa[k + 1] = sa[k] + (gap ? 0.0L : a[k]);
    sb[k + 1] = sb[k] + (gap ? 0.0L : b[k]);
    gaps[k + 1] = gaps[k] + (gap ? 1 : 0);
  }
  long double sum = 0.0L;
  size_t used = 0;
  for (size_t t = 0; t + 2 * m <= n; ++t) {
    if (gaps[t + 2 * m] != gaps[t]) continue;
    const long double da = (sa[t + 2 * m] - 2.0L * sa[t + m] + sa[t]) / static_cast<long double>(m);
    const long double db = (sb[t + 2 * m] - 2.0L * sb[t + m] + sb[t]) / static_cast<long double>(m);
    sum += da * db / 2.0L;
    ++used;
  }
  return static_cast<double>(sum / static_cast<long double>(used));
}

}  // namespace

// GIVEN three channels that share a component, with gaps at different places in two of them,
// longer than a pass's chunk (32,768 rows), so the three cursors cross chunks and, at the
// longest factor, start more than a chunk apart,
// WHEN the Allan covariances of all pairs are taken in one pass,
// THEN each equals its definition over the windows that neither channel of the pair has a gap
// in, the diagonal equals the overlapping Allan variance, and the matrix is symmetric.
TEST(Allan, CovariancesOfAllPairsEqualTheirDefinition) {
  constexpr size_t kRows = 140000, kChannels = 3;
  const std::vector<double> shared = white(kRows, 0.5, 21);
  std::vector<std::vector<double>> ch;
  for (size_t i = 0; i < kChannels; ++i) {
    ch.push_back(white(kRows, 0.2 + 0.1 * static_cast<double>(i), 22 + i));
    for (size_t k = 0; k < kRows; ++k) ch[i][k] += shared[k] + 0.01 * static_cast<double>(i);
  }
  for (size_t k = 30000; k < 30010; ++k) ch[1][k] = NAN;
  for (size_t k = 100000; k < 100300; ++k) ch[2][k] = NAN;
  const RowBlocks rows = [&](size_t first, size_t count, std::vector<double>& out) {
    out.resize(count * kChannels);
    for (size_t k = 0; k < count; ++k)
      for (size_t i = 0; i < kChannels; ++i) out[k * kChannels + i] = ch[i][first + k];
  };
  for (const long long m : {1LL, 37LL, 20000LL}) {
    const Eigen::MatrixXd cov = allan_covariances(rows, kRows, kChannels, m);
    for (size_t i = 0; i < kChannels; ++i)
      for (size_t j = 0; j < kChannels; ++j) {
        const double expected = allan_covariance_by_definition(ch[i], ch[j], static_cast<size_t>(m));
        EXPECT_NEAR(cov(static_cast<Eigen::Index>(i), static_cast<Eigen::Index>(j)) / expected, 1.0, 1e-9) << i << ", " << j << " at m = " << m;
      }
    const std::array<long long, 1> factor{m};
    const AllanPoint p = overlapping_adev(ch[0], 1.0, factor).points.at(0);
    EXPECT_NEAR(cov(0, 0) / (p.adev * p.adev), 1.0, 1e-12);
  }
  EXPECT_EQ(allan_covariance(ch[1], ch[2], 37), allan_covariances(rows, kRows, kChannels, 37)(2, 1));
}

// The modified deviation's window j sums d_j .. d_{j+m-1}, which read samples j .. j + 3m - 2:
// one missing sample removes exactly the 3m - 1 windows that reach it.
TEST(Allan, ModifiedDeviationLeavesOutExactlyTheWindowsThatReachAGap) {
  const size_t n = 20000;
  std::vector<double> y = white(n, 1.0, 21);
  y[n / 2] = NAN;
  const DeviationCurve c = modified_adev(y, 1.0, TauGrid::kOctave);
  ASSERT_GE(c.tau_s.size(), 10u);
  for (size_t i = 0; i < c.tau_s.size(); ++i) {
    const auto m = static_cast<long long>(c.tau_s[i]);
    if (3 * m > static_cast<long long>(n / 2)) break;
    EXPECT_EQ(c.n_windows[i], static_cast<long long>(n) + 2 - 3 * m - (3 * m - 1)) << "m " << m;
  }
}
