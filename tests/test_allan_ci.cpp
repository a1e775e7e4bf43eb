// Confidence intervals of the deviations at every tau (Greenhall EDF, noise identification),
// the Hadamard and total deviations, and the IEEE 952 readings on simulated gyros whose terms
// are known.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <functional>

#include "gyrofuse/base/error.hpp"
#include "gyrofuse/core/allan.hpp"
#include "gyrofuse/core/simulator.hpp"

using namespace gyrofuse::core;

namespace {

/// NIST SP 1065 Table 5: the simple EDF approximations (Howe, Allan & Barnes 1981) of the
/// overlapping ADEV for n phase points, kept here as an independent cross-check.
double table5_edf(double n, double m, int alpha) {
  switch (alpha) {
    case 2: return (n + 1.0) * (n - 2.0 * m) / (2.0 * (n - m));
    case 0: return (3.0 * (n - 1.0) / (2.0 * m) - 2.0 * (n - 2.0) / n) * (4.0 * m * m) / (4.0 * m * m + 5.0);
    case -1: return m == 1.0 ? 2.0 * (n - 2.0) * (n - 2.0) / (2.3 * n - 4.9) : 5.0 * n * n / (4.0 * m * (n + 3.0 * m));
    default: return (n - 2.0) / (m * (n - 3.0) * (n - 3.0)) * ((n - 1.0) * (n - 1.0) - 3.0 * m * (n - 1.0) + 4.0 * m * m);
  }
}

/// Exact AVAR at factor m of a stationary rate with autocovariance r(k):
/// (2 Var(S_A) - 2 Cov(S_A, S_B)) / (2 m^2) for the sums S of two adjacent windows.
double avar_from_autocovariance(const std::function<double(long long)>& r, long long m) {
  double var = static_cast<double>(m) * r(0);
  for (long long k = 1; k < m; ++k) var += 2.0 * static_cast<double>(m - k) * r(k);
  double cov = 0.0;
  for (long long k = 1; k < 2 * m; ++k) cov += static_cast<double>(std::min(k, 2 * m - k)) * r(k);
  return (2.0 * var - 2.0 * cov) / (2.0 * static_cast<double>(m * m));
}

enum class Noise { kWhite, kFlicker, kRandomWalk };

/// Unit-level rate noise at tau0 = 1 s and the exact ADEV it has at factor m:
/// - white: unit variance, AVAR = 1 / m;
/// - flicker: a bank of first-order Gauss-Markov processes, two per decade from 0.5 to n samples
///   (flat ADEV across the curve), started stationary; AVAR from their autocovariance;
/// - random walk: the continuous walk W (unit rate) averaged over each sample, drawn exactly as
///   (W_k + W_{k+1}) / 2 plus the bridge's N(0, 1/12); AVAR = m / 3 (K^2 tau / 3).
struct NoiseSource {
  Noise kind;
  size_t n;
  GaussMarkovBank bank = bias_instability_bank(0.5, 8192.0);

  std::vector<double> draw(std::uint64_t seed) const {
    NormalSource normal(seed);
    std::vector<double> y(n);
    if (kind == Noise::kWhite) {
      for (double& v : y) v = normal.next();
    } else if (kind == Noise::kRandomWalk) {
      double w = 0.0;
      for (double& v : y) {
        const double next = w + normal.next();
        v = 0.5 * (w + next) + normal.next() / std::sqrt(12.0);
        w = next;
      }
    } else {
      std::vector<double> x(bank.corr_time_s.size());
      for (double& c : x) c = bank.sigma_per_unit_b * normal.next();
      for (double& v : y) {
        v = 0.0;
        for (size_t c = 0; c < x.size(); ++c) {
          const double phi = std::exp(-1.0 / bank.corr_time_s[c]);
          x[c] = phi * x[c] + bank.sigma_per_unit_b * std::sqrt(1.0 - phi * phi) * normal.next();
          v += x[c];
        }
      }
    }
    return y;
  }

  double adev(long long m) const {
    if (kind == Noise::kWhite) return std::sqrt(1.0 / static_cast<double>(m));
    if (kind == Noise::kRandomWalk) return std::sqrt(static_cast<double>(m) / 3.0);
    return std::sqrt(avar_from_autocovariance(
        [&](long long k) {
          double r = 0.0;
          for (double t : bank.corr_time_s) r += bank.sigma_per_unit_b * bank.sigma_per_unit_b * std::exp(-static_cast<double>(k) / t);
          return r;
        },
        m));
  }
};

}  // namespace

// The figures of Greenhall & Riley's algorithm for white rate noise, 1 h at 100 Hz
// (N = 360,000 samples), overlapping ADEV, and for random-walk rate at m = 16,384.
TEST(AllanCi, GreenhallEdfMatchesTheCheckFigures) {
  const long long phase_points = 360001;
  auto edf = [&](int alpha, long long m) {
    return greenhall_edf(Estimator::kOverlappingAllan, alpha, m, phase_points - 2 * m);
  };
  EXPECT_NEAR(edf(0, 2048), 261.4, 0.05);
  EXPECT_NEAR(edf(0, 32768), 14.3, 0.05);
  EXPECT_NEAR(edf(0, 65536), 6.1, 0.05);
  EXPECT_NEAR(edf(0, 131072), 2.2, 0.05);
  EXPECT_NEAR(edf(-2, 16384), 18.8, 0.05);
}

// Where both apply (n = 10,001 phase points, m up to n / 5), Howe's simple formulas agree with
// Greenhall's within 15 % for every type; on white rate noise within 2 %, and exactly at m = 1
// (the differences correlate only at lag 1, by -1/2).
TEST(AllanCi, GreenhallEdfAgreesWithNistTable5) {
  const double n = 10001.0;
  for (int alpha : {2, 0, -1, -2})
    for (long long m : {1, 2, 4, 16, 64, 256, 1024, 2000}) {
      const double ratio = greenhall_edf(Estimator::kOverlappingAllan, alpha, m, static_cast<long long>(n) - 2 * m) /
                           table5_edf(n, static_cast<double>(m), alpha);
      EXPECT_NEAR(ratio, 1.0, alpha == 0 ? 0.02 : 0.15) << "alpha " << alpha << " m " << m;
    }
  // M terms, 2 (M - 1) pairs at lag 1 with correlation squared 1/4: 1/EDF = (1 + (M - 1) / (2M)) / M.
  EXPECT_NEAR(greenhall_edf(Estimator::kOverlappingAllan, 0, 1, 9999), 9999.0 / (1.5 - 0.5 / 9999.0), 1e-6);
  // The modified variance at m = 1 is the Allan variance.
  EXPECT_EQ(greenhall_edf(Estimator::kModifiedAllan, -1, 1, 9999), greenhall_edf(Estimator::kOverlappingAllan, -1, 1, 9999));
  EXPECT_THROW((void)greenhall_edf(Estimator::kOverlappingAllan, -3, 4, 100), gyrofuse::Error);
}

// GIVEN 300 seeds each of white, flicker and random-walk rate noise (8192 samples, octave grid
// up to m = 2048, where the ADEV has fewer than 2 independent windows), WHEN every interval is
// computed, THEN at every tau the nominal 68.3 % interval covers the exact ADEV in a fraction
// within binomial bounds: sd = sqrt(0.683 * 0.317 / 300) = 0.027, and +-3.63 sd keeps the
// family-wise false alarm of the 36 cells under 1 % (Bonferroni).
TEST(AllanCi, IntervalsCoverTheTruthAtEveryTau) {
  constexpr int kRuns = 300;
  const double bound = 3.63 * std::sqrt(0.683 * 0.317 / kRuns);
  for (Noise kind : {Noise::kWhite, Noise::kFlicker, Noise::kRandomWalk}) {
    const NoiseSource source{kind, 8192};
    std::vector<int> inside;
    std::vector<double> taus;
    for (int r = 0; r < kRuns; ++r) {
      const AllanCurve c = overlapping_adev(source.draw(1000 * static_cast<std::uint64_t>(kind) + static_cast<std::uint64_t>(r) + 1), 1.0);
      if (inside.empty()) {
        inside.assign(c.points.size(), 0);
        for (const auto& p : c.points) taus.push_back(p.tau_s);
      }
      ASSERT_EQ(c.points.size(), inside.size());
      for (size_t i = 0; i < c.points.size(); ++i) {
        const double truth = source.adev(std::llround(c.points[i].tau_s));
        inside[i] += c.points[i].ci_lo <= truth && truth <= c.points[i].ci_hi ? 1 : 0;
      }
    }
    ASSERT_EQ(taus.back(), 2048.0);
    for (size_t i = 0; i < inside.size(); ++i)
      EXPECT_NEAR(inside[i] / static_cast<double>(kRuns), 0.683, bound)
          << "noise " << static_cast<int>(kind) << " tau " << taus[i];
  }
}

// The case that showed the old failure: white rate noise, sigma 0.3 deg/s, 1 h at 100 Hz.
// THEN the noise type never reads as quantization at long tau, the types never rise with tau,
// and every interval's half-widths are within 25 % of those of Greenhall's EDF for white rate
// noise.
TEST(AllanCi, WhiteNoiseIntervalsMatchGreenhallAtEveryTau) {
  NormalSource normal(42);
  std::vector<double> y(360000);
  for (double& v : y) v = 0.3 * normal.next();
  const AllanCurve c = overlapping_adev(y, 0.01);
  ASSERT_GE(c.points.size(), 17u);
  for (size_t i = 0; i < c.points.size(); ++i) {
    const AllanPoint& p = c.points[i];
    EXPECT_LE(p.alpha, 0) << p.tau_s;
    if (i > 0) {
      EXPECT_LE(p.alpha, c.points[i - 1].alpha) << p.tau_s;
    }
    const long long m = std::llround(p.tau_s / 0.01);
    const double edf = greenhall_edf(Estimator::kOverlappingAllan, 0, m, static_cast<long long>(y.size()) + 1 - 2 * m);
    const double lo = p.adev * std::sqrt(edf / chi2_quantile(0.8415, edf));
    const double hi = p.adev * std::sqrt(edf / chi2_quantile(0.1585, edf));
    EXPECT_NEAR((p.adev - p.ci_lo) / (p.adev - lo), 1.0, 0.25) << p.tau_s;
    EXPECT_NEAR((p.ci_hi - p.adev) / (hi - p.adev), 1.0, 0.25) << p.tau_s;
    EXPECT_LE(p.edf, static_cast<double>(p.n_windows));
  }
}

// A constant rate ramp (a thermal bias drift) is a quadratic angle, which third differences
// cancel: the Hadamard deviation is zero up to rounding, while the ADEV grows with tau.
TEST(AllanCi, HadamardDeviationIgnoresARateRamp) {
  std::vector<double> y(20000);
  for (size_t k = 0; k < y.size(); ++k) y[k] = 1e-3 * static_cast<double>(k);
  const DeviationCurve h = overlapping_hdev(y, 0.01);
  const AllanCurve a = overlapping_adev(y, 0.01);
  // Rounding of the angle (up to 2e5 deg) allows about 1e-16 * 2e5 / tau per difference.
  for (size_t i = 0; i < h.tau_s.size(); ++i) EXPECT_LT(h.dev[i], 1e-9) << h.tau_s[i];
  EXPECT_GT(a.points.back().adev, 1.0);
}

// On white noise the Hadamard and Allan deviations have the same expectation: on one record
// each HDEV lies inside the ADEV's interval at its tau (10 % margin for the two estimators'
// own scatter), and over 300 records the HDEV's 68.3 % interval covers sigma / sqrt(m) within
// the binomial bounds of the coverage test above.
TEST(AllanCi, HadamardDeviationOfWhiteNoiseEqualsTheAdev) {
  NormalSource normal(8);
  std::vector<double> y(100000);
  for (double& v : y) v = normal.next();
  const DeviationCurve h = overlapping_hdev(y, 1.0);
  const AllanCurve a = overlapping_adev(y, 1.0);
  ASSERT_GE(h.tau_s.size(), 14u);
  for (size_t i = 0; i < h.tau_s.size(); ++i) {
    EXPECT_EQ(h.tau_s[i], a.points[i].tau_s);
    EXPECT_GE(h.dev[i], a.points[i].ci_lo * 0.9) << h.tau_s[i];
    EXPECT_LE(h.dev[i], a.points[i].ci_hi * 1.1) << h.tau_s[i];
  }
  constexpr int kRuns = 300;
  const long long factors[] = {1, 16, 256};
  int covered[3] = {0, 0, 0};
  for (int r = 0; r < kRuns; ++r) {
    NormalSource run(7000 + static_cast<std::uint64_t>(r));
    std::vector<double> z(4096);
    for (double& v : z) v = run.next();
    const DeviationCurve c = overlapping_hdev(z, 1.0);
    for (size_t f = 0; f < 3; ++f) {
      const auto at = std::find(c.tau_s.begin(), c.tau_s.end(), static_cast<double>(factors[f]));
      ASSERT_NE(at, c.tau_s.end());
      const size_t i = static_cast<size_t>(at - c.tau_s.begin());
      const double truth = 1.0 / std::sqrt(c.tau_s[i]);
      covered[f] += c.ci_lo[i] <= truth && truth <= c.ci_hi[i] ? 1 : 0;
    }
  }
  for (size_t f = 0; f < 3; ++f)
    EXPECT_NEAR(covered[f] / static_cast<double>(kRuns), 0.683, 3.63 * std::sqrt(0.683 * 0.317 / kRuns)) << factors[f];
}

// The total deviation at the longest tau against NIST SP 1065 eq. (25) summed directly over the
// reflected angle, before its bias correction (white noise: none).
TEST(AllanCi, TotalDeviationMatchesItsDefinition) {
  NormalSource normal(3);
  std::vector<double> y(1000);
  for (double& v : y) v = normal.next();
  const AllanCurve c = overlapping_adev(y, 1.0);
  std::vector<double> theta(y.size() + 1, 0.0);
  double mean = 0.0;
  for (double v : y) mean += v / static_cast<double>(y.size());
  for (size_t k = 0; k < y.size(); ++k) theta[k + 1] = theta[k] + (y[k] - mean);
  const long long n = static_cast<long long>(y.size());
  auto star = [&](long long i) {  // the reflected angle
    if (i < 0) return 2.0 * theta[0] - theta[static_cast<size_t>(-i)];
    if (i > n) return 2.0 * theta[static_cast<size_t>(n)] - theta[static_cast<size_t>(2 * n - i)];
    return theta[static_cast<size_t>(i)];
  };
  int checked = 0;
  for (const AllanPoint& p : c.points) {
    const long long m = std::llround(p.tau_s);
    if (16 * m <= n) {
      EXPECT_TRUE(std::isnan(p.totdev));
      continue;
    }
    double s = 0.0;
    for (long long i = 1; i < n; ++i) s += std::pow(star(i - m) - 2.0 * theta[static_cast<size_t>(i)] + star(i + m), 2);
    const double direct = std::sqrt(s / (2.0 * static_cast<double>(m * m) * static_cast<double>(n - 1)));
    if (p.alpha == 0) {
      EXPECT_NEAR(p.totdev / direct, 1.0, 1e-12) << m;
    }
    EXPECT_LE(p.totdev_ci_lo, p.totdev);
    EXPECT_GE(p.totdev_ci_hi, p.totdev);
    ++checked;
  }
  EXPECT_GE(checked, 3);
}

namespace {

struct Terms {
  double n_deg_per_sqrt_h, b_deg_per_h, k_deg_per_h_per_sqrt_h;
};

/// One simulated gyro at 10 Hz for 24 h with the flicker floor spanning 1 to 100 s.
std::vector<double> simulate_gyro(const Terms& t, std::uint64_t seed) {
  SimulationSpec spec;
  spec.rate_hz = 10.0;
  spec.duration_s = 24 * 3600.0;
  spec.seed = seed;
  spec.bias_corr_time_min_s = 1.0;
  spec.bias_corr_time_max_s = 100.0;
  GyroNoiseSpec g;
  g.arw_deg_per_sqrt_h.fill(t.n_deg_per_sqrt_h);
  g.bias_instability_deg_per_h.fill(t.b_deg_per_h);
  g.rrw_deg_per_h_per_sqrt_h.fill(t.k_deg_per_h_per_sqrt_h);
  spec.gyros = {g};
  ArraySimulator sim(spec);
  std::vector<double> y, measured(3);
  std::array<double, 3> truth{};
  double time = 0.0;
  while (sim.next(time, truth, measured)) y.push_back(measured[0]);
  return y;
}

/// The flicker part's ADEV / 0.664 at tau, in deg/h: what B reads there on the simulator, whose
/// Gauss-Markov bank reaches the nominal floor only at its peak.
double bank_b_deg_per_h(double b_deg_per_h, double tau_s) {
  const GaussMarkovBank bank = bias_instability_bank(1.0, 100.0);
  const double sigma = bank.sigma_per_unit_b * b_deg_per_h / 3600.0;
  double avar = 0.0;
  for (double t : bank.corr_time_s) avar += gauss_markov_avar(sigma * sigma, t, tau_s);
  return std::sqrt(avar) / 0.664 * 3600.0;
}

void expect_within(const std::optional<SlopeReading>& r, double truth, const char* what) {
  ASSERT_TRUE(r) << what << " not read";
  EXPECT_FALSE(r->upper_bound) << what;
  // Twice the stated 1-sigma: 95 % for a correct statement.
  EXPECT_NEAR(r->value / truth, 1.0, 2.0 * r->rel_uncertainty) << what << " read " << r->value << " of " << truth;
}

}  // namespace

// GIVEN a gyro with white noise N, a bias-instability floor B and a rate random walk K, and each
// pair of them, WHEN the IEEE 952 terms are read, THEN every term present is read within twice
// its stated 1-sigma, and no absent term is reported as a value (B may be an upper bound).
TEST(AllanCi, ReadsEveryPresentTermAndNoAbsentOne) {
  struct Case {
    Terms terms;
    bool n, b, k;
  };
  // "Absent" N is 0.005 deg/sqrt(h), below the floor at every tau (the simulator needs N > 0).
  const Case cases[] = {{{0.2, 10.0, 15.0}, true, true, true},
                        {{0.2, 10.0, 1e-9}, true, true, false},
                        {{0.2, 1e-9, 15.0}, true, false, true},
                        {{0.005, 10.0, 15.0}, false, true, true}};
  for (const Case& c : cases) {
    SCOPED_TRACE(testing::Message() << "N " << c.terms.n_deg_per_sqrt_h << " B " << c.terms.b_deg_per_h << " K "
                                    << c.terms.k_deg_per_h_per_sqrt_h);
    const NoiseReadings r = read_noise_terms(overlapping_adev(simulate_gyro(c.terms, 5), 0.1));
    if (c.n) expect_within(r.arw_deg_per_sqrt_h, c.terms.n_deg_per_sqrt_h, "N");
    else EXPECT_FALSE(r.arw_deg_per_sqrt_h);
    if (c.k) expect_within(r.rrw_deg_per_h_per_sqrt_h, c.terms.k_deg_per_h_per_sqrt_h, "K");
    else EXPECT_FALSE(r.rrw_deg_per_h_per_sqrt_h);
    if (c.b) {
      expect_within(r.bias_instability_deg_per_h, bank_b_deg_per_h(c.terms.b_deg_per_h, r.bias_instability_tau_s), "B");
    } else {
      ASSERT_TRUE(r.bias_instability_deg_per_h);
      EXPECT_TRUE(r.bias_instability_deg_per_h->upper_bound);
      EXPECT_NE(r.bias_instability_note.find("bounds B"), std::string::npos);
    }
    EXPECT_FALSE(r.quantization_deg);
  }
}

// The case: white rate noise N = 1.8 deg/sqrt(h) plus a rate random walk K = 68.3
// deg/h/sqrt(h), 4 h at 100 Hz. K is read (its +1/2 slope spans more than a decade) and the
// curve's minimum is only an upper bound on B, marked as such.
TEST(AllanCi, WhiteNoiseAndRandomWalkGiveKAndOnlyABoundOnB) {
  NormalSource normal(21);
  const double fs = 100.0, n_dps_per_sqrt_s = 1.8 / 60.0, k_dps_per_s_per_sqrt_s = 68.3 / 216000.0;
  std::vector<double> y(static_cast<size_t>(4 * 3600 * fs));
  double w = 0.0;
  for (double& v : y) {
    w += k_dps_per_s_per_sqrt_s * std::sqrt(1.0 / fs) * normal.next();
    v = w + n_dps_per_sqrt_s * std::sqrt(fs) * normal.next();
  }
  const NoiseReadings r = read_noise_terms(overlapping_adev(y, 1.0 / fs));
  expect_within(r.arw_deg_per_sqrt_h, 1.8, "N");
  expect_within(r.rrw_deg_per_h_per_sqrt_h, 68.3, "K");
  ASSERT_TRUE(r.bias_instability_deg_per_h);
  EXPECT_TRUE(r.bias_instability_deg_per_h->upper_bound);
}
