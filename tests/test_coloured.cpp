// Coloured (filtered) noise: the model's lag covariances, the filters with shaping states, the
// consistency of what they state (NEES), and the white-plus-AR(1) fit of identify
// (docs/fusion.md and docs/allan.md, "Coloured noise"). Data come from tests/model_data.hpp,
// drawn from the model itself, not from the simulator.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <numeric>

#include "gyrofuse/core/allan.hpp"
#include "gyrofuse/formats/model_json.hpp"
#include "gyrofuse/core/fusion.hpp"
#include "gyrofuse/core/identify.hpp"
#include "gyrofuse/core/simulator.hpp"
#include "gyrofuse/core/smoother.hpp"
#include "model_data.hpp"

using namespace gyrofuse;
using core::FuserFactory;
using core::Method;

namespace {

constexpr int kSeeds = 20;

/// Six gyros whose samples correlate at lag 1 by r1: 90 % of each variance in the AR(1) part,
/// phi = r1 / 0.9. Small biases, so that the unobservable common bias of kf-dynamic (which its
/// stated sigma leaves out by design) stays far below every stated sigma.
core::ArrayModel coloured_model(double r1, double rho_white = 0.1) {
  core::ArrayModel m = test::six_gyro_model(rho_white);
  for (size_t i = 0; i < m.sigma_dps.size(); ++i) {
    const double total = m.sigma_dps[i];
    m.sigma_dps[i] = total * std::sqrt(0.1);
    m.ar_sigma_dps.push_back(total * std::sqrt(0.9));
    m.ar_coeff.push_back(r1 / 0.9);
    m.q_bias_dps2[i] = 1e-12;
    m.p0_bias_dps2[i] = 1e-8;
  }
  return m;
}

/// The same gyros as a white model, as identify wrote them before: sigma_dps the first-difference
/// level sqrt(g0 - g1).
core::ArrayModel white_equivalent(const core::ArrayModel& m) {
  core::ArrayModel w = m;
  for (size_t i = 0; i < m.sigma_dps.size(); ++i) {
    const double g0 = m.sigma_dps[i] * m.sigma_dps[i] + m.ar_sigma_dps[i] * m.ar_sigma_dps[i];
    const double g1 = m.ar_sigma_dps[i] * m.ar_sigma_dps[i] * m.ar_coeff[i];
    w.sigma_dps[i] = std::sqrt(g0 - g1);
  }
  w.ar_sigma_dps.clear();
  w.ar_coeff.clear();
  return w;
}

/// The output error a method states its sigma for: the rate error, and for the BLUE also minus
/// its weighted bias w^T b (it states the noise only).
std::vector<double> errors(const core::FusedSeries& f, const test::ModelData& d, const FuserFactory& factory) {
  const int n = factory.model().gyro_count();
  std::vector<double> e(f.rate_dps.size());
  for (size_t k = 0; k < e.size(); ++k) {
    e[k] = f.rate_dps[k] - d.rate_dps[k];
    if (factory.options().method == Method::kBlue)
      for (int i = 0; i < n; ++i) e[k] -= factory.blue_weights()[i] * d.bias_dps[k * static_cast<size_t>(n) + static_cast<size_t>(i)];
  }
  return e;
}

/// Average NEES over seeds and windows of single samples (every `window`-th one) or of window
/// means, with the dof of its chi-squared distribution (seeds x windows).
struct Nees {
  double sum = 0.0;
  double count = 0.0;
  void add(const std::vector<double>& e, const std::vector<double>& sigma, size_t window, bool means) {
    for (size_t j = 0; j < sigma.size(); ++j) {
      double m = 0.0;
      if (means)
        for (size_t k = j * window; k < (j + 1) * window; ++k) m += e[k] / static_cast<double>(window);
      else
        m = e[j * window];
      sum += m * m / (sigma[j] * sigma[j]);
      count += 1.0;
    }
  }
  [[nodiscard]] double mean() const { return sum / count; }
  /// The two-sided 95 % interval of the mean of `count` unit chi-squared terms.
  [[nodiscard]] std::pair<double, double> interval() const {
    return {core::chi2_quantile(0.025, count) / count, core::chi2_quantile(0.975, count) / count};
  }
};

std::vector<double> every(const std::vector<double>& sigma, size_t step) {
  std::vector<double> out;
  for (size_t k = 0; k < sigma.size(); k += step) out.push_back(sigma[k]);
  return out;
}

}  // namespace

// GIVEN the closed form of a window mean's variance WHEN n is small THEN it equals the double sum
// of the lag covariances R [L = 0] + C_ij phi_j^L, written out.
TEST(ColouredNoise, WindowMeanVarianceEqualsTheSumOfLagCovariances) {
  core::ArrayModel m = coloured_model(0.5, 0.2);
  m.ar_coeff = {0.2, 0.4, 0.55, 0.7, 0.9, -0.3};
  const Eigen::VectorXd w = FuserFactory(m, {Method::kBlue, false}).blue_weights();
  const Eigen::MatrixXd r = core::white_noise_covariance(m), c = core::coloured_noise_covariance(m);
  for (long n : {1L, 2L, 7L, 100L}) {
    double brute = 0.0;
    for (long k = 0; k < n; ++k)
      for (long l = 0; l < n; ++l)
        for (int i = 0; i < 6; ++i)
          for (int j = 0; j < 6; ++j) {
            // cov(n_i(k), n_j(l))
            const double lag = l >= k ? std::pow(m.ar_coeff[static_cast<size_t>(j)], static_cast<double>(l - k))
                                      : std::pow(m.ar_coeff[static_cast<size_t>(i)], static_cast<double>(k - l));
            brute += w[i] * w[j] * ((k == l ? r(i, j) : 0.0) + c(i, j) * lag);
          }
    brute /= static_cast<double>(n * n);
    EXPECT_NEAR(core::window_mean_variance(m, w, n), brute, 1e-12 * brute) << n;
  }
  EXPECT_NEAR(core::window_mean_variance(m, w, 1), w.dot(core::sample_noise_covariance(m) * w), 1e-15);
}

// GIVEN a white model WHEN the filters run in their general form (the window-tracking one)
// THEN they equal the fast filters to rounding: the general form is the same filter.
TEST(ColouredNoise, GeneralFormEqualsTheFastFiltersOnWhiteNoise) {
  const core::ArrayModel m = test::six_gyro_model(0.2);
  const auto data = test::draw_from_model(m, 4000, 5);
  for (Method method : {Method::kKfSequential, Method::kKfDynamic}) {
    const FuserFactory f(m, {method, false});
    const core::FusedSeries fast = core::fuse_axis(f, core::Arith::kDouble, data.samples_dps);
    const core::WindowedFusion general = core::fuse_axis_windows(f, data.samples_dps, 100);
    for (size_t k = 0; k < fast.rate_dps.size(); ++k) {
      ASSERT_NEAR(general.fused.rate_dps[k], fast.rate_dps[k], 1e-9) << core::method_name(method) << " step " << k;
      ASSERT_NEAR(general.fused.sigma_dps[k], fast.sigma_dps[k], 1e-9 * fast.sigma_dps[k]) << core::method_name(method);
    }
  }
}

// GIVEN samples whose noise correlates at lag 1 by r1 = 0.5 WHEN blue, kf-sequential and
// kf-dynamic fuse them with the coloured model THEN the average NEES of single samples, of 1 s
// means and of 10 s means over 20 seeds lies in its two-sided 95 % chi-squared interval.
TEST(ColouredNoise, StatedSigmasAreConsistentForSamplesAndMeans) {
  const core::ArrayModel m = coloured_model(0.5);
  for (Method method : {Method::kBlue, Method::kKfSequential, Method::kKfDynamic}) {
    const FuserFactory f(m, {method, false});
    Nees single, mean_1s, mean_10s;
    for (int seed = 0; seed < kSeeds; ++seed) {
      const auto data = test::draw_from_model(m, 30000, 5000 + static_cast<std::uint64_t>(seed));
      const core::WindowedFusion w1 = core::fuse_axis_windows(f, data.samples_dps, 100);
      const core::WindowedFusion w10 = core::fuse_axis_windows(f, data.samples_dps, 1000);
      const std::vector<double> e = errors(w1.fused, data, f);
      single.add(e, every(w1.fused.sigma_dps, 100), 100, false);
      mean_1s.add(e, w1.window_sigma_dps, 100, true);
      mean_10s.add(e, w10.window_sigma_dps, 1000, true);
    }
    for (const auto& [name, nees] : {std::pair{"single samples", single}, {"1 s means", mean_1s}, {"10 s means", mean_10s}}) {
      const auto [lo, hi] = nees.interval();
      EXPECT_GE(nees.mean(), lo) << core::method_name(method) << ", " << name;
      EXPECT_LE(nees.mean(), hi) << core::method_name(method) << ", " << name;
    }
  }
}

// GIVEN the same samples WHEN the white model (sigma_dps the first-difference level, as identify
// wrote it before) fuses them instead THEN its average NEES of 1 s means falls outside the
// interval: the test above can fail.
TEST(ColouredNoise, TheWhiteModelStatesOneSecondMeansWrongly) {
  const core::ArrayModel m = coloured_model(0.5);
  const FuserFactory f(white_equivalent(m), {Method::kBlue, false});
  Nees mean_1s;
  for (int seed = 0; seed < kSeeds; ++seed) {
    const auto data = test::draw_from_model(m, 30000, 900 + static_cast<std::uint64_t>(seed));
    const core::WindowedFusion w1 = core::fuse_axis_windows(f, data.samples_dps, 100);
    std::vector<double> e(w1.fused.rate_dps.size());
    for (size_t k = 0; k < e.size(); ++k) {
      e[k] = w1.fused.rate_dps[k] - data.rate_dps[k];
      for (int i = 0; i < 6; ++i) e[k] -= f.blue_weights()[i] * data.bias_dps[k * 6 + static_cast<size_t>(i)];
    }
    mean_1s.add(e, w1.window_sigma_dps, 100, true);
  }
  EXPECT_GT(mean_1s.mean(), 3.0 * mean_1s.interval().second);
}

// GIVEN r1 = 0.5 and a rate that wanders by about 0.01 deg/s in a second WHEN kf-sequential,
// kf-dynamic and the smoother fuse with the coloured model THEN their RMS error against the
// truth is at or below that of the white model.
TEST(ColouredNoise, ShapingStatesDoNotLoseAgainstTheWhiteModel) {
  core::ArrayModel m = coloured_model(0.5);
  m.q_rate_dps2 = 1e-6;
  const core::ArrayModel white = white_equivalent(m);
  double coloured_ss[3] = {}, white_ss[3] = {};
  for (int seed = 0; seed < 4; ++seed) {
    const auto data = test::draw_from_model(m, 30000, 700 + static_cast<std::uint64_t>(seed));
    int j = 0;
    for (Method method : {Method::kKfSequential, Method::kKfDynamic}) {
      coloured_ss[j] += std::pow(test::rms(core::fuse_axis(FuserFactory(m, {method, false}), core::Arith::kDouble, data.samples_dps).rate_dps,
                                           data.rate_dps, 3000), 2);
      white_ss[j] += std::pow(test::rms(core::fuse_axis(FuserFactory(white, {method, false}), core::Arith::kDouble, data.samples_dps).rate_dps,
                                        data.rate_dps, 3000), 2);
      ++j;
    }
    coloured_ss[2] += std::pow(test::rms(core::smooth_axis(m, core::GroundMethod::kSmoother, core::blue_series(m, data.samples_dps)).rate_dps,
                                         data.rate_dps, 3000), 2);
    white_ss[2] += std::pow(test::rms(core::smooth_axis(white, core::GroundMethod::kSmoother, core::blue_series(white, data.samples_dps)).rate_dps,
                                      data.rate_dps, 3000), 2);
  }
  const char* names[] = {"kf-sequential", "kf-dynamic", "smoother"};
  for (int j = 0; j < 3; ++j) EXPECT_LE(coloured_ss[j], white_ss[j]) << names[j];
}

namespace {

/// One channel of white noise, filtered by `taps` (normalised convolution), plus white noise of
/// white_sigma: the samples of a chip that filters inside.
std::vector<double> filtered_noise(const std::vector<double>& taps, double drive_sigma, double white_sigma, size_t n,
                                   std::uint64_t seed) {
  core::NormalSource normal(seed);
  std::vector<double> drive(n + taps.size()), y(n);
  for (double& v : drive) v = drive_sigma * normal.next();
  for (size_t k = 0; k < n; ++k) {
    double acc = white_sigma * normal.next();
    for (size_t j = 0; j < taps.size(); ++j) acc += taps[j] * drive[k + taps.size() - 1 - j];
    y[k] = acc;
  }
  return y;
}

/// A first-order recursion c = phi c + u plus white noise, started stationary.
std::vector<double> ar1_noise(double ar_sigma, double phi, double white_sigma, size_t n, std::uint64_t seed) {
  core::NormalSource normal(seed);
  std::vector<double> y(n);
  double c = ar_sigma * normal.next();
  const double drive = ar_sigma * std::sqrt(1.0 - phi * phi);
  for (size_t k = 0; k < n; ++k) {
    if (k > 0) c = phi * c + drive * normal.next();
    y[k] = c + white_sigma * normal.next();
  }
  return y;
}

/// The exact 1-sigma of a filter's output and of its means over `block` samples, for a white
/// drive of unit variance: sqrt(sum h^2) and sqrt(sum g^2), g = box(block) / block * h.
std::pair<double, double> filtered_levels(const std::vector<double>& taps, size_t block) {
  double ss = 0.0;
  for (double h : taps) ss += h * h;
  std::vector<double> g(taps.size() + block - 1, 0.0);
  for (size_t b = 0; b < block; ++b)
    for (size_t j = 0; j < taps.size(); ++j) g[b + j] += taps[j] / static_cast<double>(block);
  double gs = 0.0;
  for (double v : g) gs += v * v;
  return {std::sqrt(ss), std::sqrt(gs)};
}

int within_two_sigma(double estimate, double sigma, double truth) { return std::abs(estimate - truth) <= 2.0 * sigma ? 1 : 0; }

}  // namespace

// GIVEN 2 h of white plus AR(1) noise at 100 Hz with known parameters WHEN fitted THEN each of
// the white sigma, the AR(1) sigma and phi lies within the stated 2 sigma on at least 17 of 20 seeds.
TEST(ColouredNoise, FitFindsTheParametersOfWhitePlusAr1) {
  const double white = 0.15, ar = 0.4, phi = 0.6;
  const size_t n = 720000;
  const std::vector<core::StaticSegment> rests{{0, n, NAN}};
  int hits[3] = {};
  for (int seed = 0; seed < kSeeds; ++seed) {
    const core::ColouredNoise c = core::fit_coloured_noise(ar1_noise(ar, phi, white, n, 1000 + static_cast<std::uint64_t>(seed)), rests, 0.01);
    ASSERT_TRUE(c.coloured);
    EXPECT_FALSE(c.at_floor);
    hits[0] += within_two_sigma(c.white_sigma_dps, c.white_sigma_1sigma_dps, white);
    hits[1] += within_two_sigma(c.ar_sigma_dps, c.ar_sigma_1sigma_dps, ar);
    hits[2] += within_two_sigma(c.ar_coeff, c.ar_coeff_1sigma, phi);
  }
  for (int h : hits) EXPECT_GE(h, 17);
}

// GIVEN Bartlett-filtered samples (two 4-sample averages, as the ADIS1640x; no AR(1) holds them
// exactly) WHEN fitted THEN the per-sample and the 1 s-mean sigma the fit states lie within their
// stated 2 sigma of the closed forms on at least 17 of 20 seeds.
TEST(ColouredNoise, FitStatesTheLevelsOfBartlettFilteredSamples) {
  const std::vector<double> taps{1. / 16, 2. / 16, 3. / 16, 4. / 16, 3. / 16, 2. / 16, 1. / 16};  // box4 * box4
  const double drive = 0.5, white = 0.02;
  const size_t n = 720000;
  const auto [sample_unit, mean_unit] = filtered_levels(taps, 100);
  const double sample = std::hypot(drive * sample_unit, white), mean_1s = std::hypot(drive * mean_unit, white / 10.0);
  const std::vector<core::StaticSegment> rests{{0, n, NAN}};
  int hits[2] = {};
  for (int seed = 0; seed < kSeeds; ++seed) {
    const core::ColouredNoise c = core::fit_coloured_noise(filtered_noise(taps, drive, white, n, 60 + static_cast<std::uint64_t>(seed)), rests, 0.01);
    ASSERT_TRUE(c.coloured);
    hits[0] += within_two_sigma(c.sample_sigma_dps, c.sample_sigma_1sigma_dps, sample);
    hits[1] += within_two_sigma(c.mean_1s_sigma_dps, c.mean_1s_sigma_1sigma_dps, mean_1s);
  }
  EXPECT_GE(hits[0], 17);
  EXPECT_GE(hits[1], 17);
}

// GIVEN white samples WHEN fitted THEN they are not coloured, and identify's model stays white.
TEST(ColouredNoise, WhiteSamplesStayWhite) {
  const size_t n = 360000;
  const core::ColouredNoise c = core::fit_coloured_noise(ar1_noise(0.0, 0.0, 0.3, n, 3), {{0, n, NAN}}, 0.01);
  EXPECT_FALSE(c.coloured);
  EXPECT_NEAR(c.sample_sigma_dps, 0.3, 0.003);
}

// GIVEN white samples on a bias that drifts far enough within the rest to correlate neighbours
// (lag-1 r near 0.1) WHEN fitted THEN they are not coloured: the drift does not reach the first
// and second differences that tell an AR part.
TEST(ColouredNoise, ABiasDriftIsNotColouredNoise) {
  const size_t n = 200000;
  std::vector<double> y = ar1_noise(0.0, 0.0, 0.1, n, 8);
  core::NormalSource normal(9);
  double bias = 0.0;
  for (double& v : y) v += (bias += 4e-4 * normal.next());  // a random walk: 0.18 deg/s over the capture
  double ss = 0.0, lag = 0.0, mean = std::accumulate(y.begin(), y.end(), 0.0) / static_cast<double>(n);
  for (size_t k = 0; k + 1 < n; ++k) ss += (y[k] - mean) * (y[k] - mean), lag += (y[k] - mean) * (y[k + 1] - mean);
  ASSERT_GT(lag / ss, 0.1);
  EXPECT_FALSE(core::fit_coloured_noise(y, {{0, n, NAN}}, 0.01).coloured);
}

// GIVEN 30 min at rest of the MPU-3300 preset with its 20 Hz DLPF (lag-1 r near 0.28, from the
// simulator, not the model) WHEN identified and fused by the BLUE THEN the model is coloured, the
// BLUE's stated sigma is within 3 % of the scatter of its output about 1 s means (x sqrt(n/(n-1)))
// and the stated 1-sigma of its 1 s means within 5 % of the Allan deviation of its output at
// tau = 1 s (which the chips' bias drift, unlike the scatter of the means, does not reach), on
// every axis.
TEST(ColouredNoise, TheDlpfPresetIsIdentifiedAndFusedWithTheLevelsItHas) {
  core::SimulationSpec spec = formats::read_simulation_spec(std::filesystem::path(GYROFUSE_SOURCE_DIR) / "assets" / "presets" / "mpu3300-dlpf20.json");
  spec.duration_s = 1800.0;
  spec.motion.clear();
  core::ArraySimulator sim(spec);
  const int n = sim.gyro_count();
  std::vector<std::vector<double>> axes(3);
  std::vector<std::array<double, 3>> truth;
  std::vector<double> m(static_cast<size_t>(3 * n));
  std::array<double, 3> tr{};
  double t = 0.0;
  while (sim.next(t, tr, m)) {
    for (int a = 0; a < 3; ++a)
      for (int i = 0; i < n; ++i) axes[static_cast<size_t>(a)].push_back(m[static_cast<size_t>(a * n + i)]);
    truth.push_back(tr);
  }
  const core::IdentifiedModel id = core::identify_model(axes, n, sim.dt_s(), {});
  const auto per_second = static_cast<size_t>(std::lround(1.0 / sim.dt_s()));
  for (size_t a = 0; a < 3; ++a) {
    const core::ArrayModel& model = id.model.axis[a];
    ASSERT_TRUE(model.coloured()) << a;
    const FuserFactory blue(model, {Method::kBlue, false});
    const core::WindowedFusion w = core::fuse_axis_windows(blue, axes[a], static_cast<long>(per_second));
    double within = 0.0, dof = 0.0, allan_ss = 0.0;
    std::vector<double> means;
    for (size_t first = 0; first + per_second <= truth.size(); first += per_second) {
      double mean = 0.0;
      for (size_t k = first; k < first + per_second; ++k) mean += (w.fused.rate_dps[k] - truth[k][a]) / static_cast<double>(per_second);
      for (size_t k = first; k < first + per_second; ++k) within += std::pow(w.fused.rate_dps[k] - truth[k][a] - mean, 2);
      dof += static_cast<double>(per_second - 1);
      means.push_back(mean);
    }
    for (size_t j = 1; j < means.size(); ++j) allan_ss += (means[j] - means[j - 1]) * (means[j] - means[j - 1]);
    EXPECT_NEAR(w.fused.sigma_dps.back() / std::sqrt(within / dof), 1.0, 0.03) << a;
    EXPECT_NEAR(w.window_sigma_dps.back() / std::sqrt(allan_ss / (2.0 * static_cast<double>(means.size() - 1))), 1.0, 0.05) << a;
    // Before, the white model (sigma_dps the first-difference level) stated less than that.
    EXPECT_LT(std::sqrt(core::window_mean_variance(white_equivalent(model), blue.blue_weights(), static_cast<long>(per_second))),
              0.9 * w.window_sigma_dps.back()) << a;
  }
}
