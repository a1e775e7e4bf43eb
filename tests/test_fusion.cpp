#include <gtest/gtest.h>

#include <cmath>
#include <Eigen/Eigenvalues>
#include <map>

#include "gyrofuse/base/error.hpp"
#include "gyrofuse/core/fusion.hpp"
#include "gyrofuse/core/simulator.hpp"
#include "model_data.hpp"

using namespace gyrofuse;
using core::Arith;
using core::FuserFactory;
using core::Method;

namespace {

core::FusedSeries run(const core::ArrayModel& m, Method method, const std::vector<double>& y,
                      Arith arith = Arith::kDouble, bool steady = false) {
  const FuserFactory f(m, {method, steady});
  return core::fuse_axis(f, arith, y);
}

double max_abs_diff(const std::vector<double>& a, const std::vector<double>& b) {
  double d = 0.0;
  for (size_t k = 0; k < a.size(); ++k) d = std::max(d, std::abs(a[k] - b[k]));
  return d;
}

}  // namespace

// GIVEN uncorrelated measurement noise WHEN each gyro is a scalar update (paper eq. 22-25)
// THEN the result equals the batch gain of eq. (11) to rounding.
TEST(Fusion, SequentialEqualsBatchWithDiagonalR) {
  const core::ArrayModel m = test::six_gyro_model(0.0);
  const auto data = test::draw_from_model(m, 3000, 11);
  const auto seq = run(m, Method::kKfSequential, data.samples_dps);
  const auto batch = run(m, Method::kKfBatch, data.samples_dps);
  EXPECT_LT(max_abs_diff(seq.rate_dps, batch.rate_dps), 1e-12);
  EXPECT_LT(max_abs_diff(seq.sigma_dps, batch.sigma_dps), 1e-12);
}

TEST(Fusion, SequentialEqualsBatchAfterWhiteningCorrelatedR) {
  const core::ArrayModel m = test::six_gyro_model(0.4);
  const auto data = test::draw_from_model(m, 3000, 12);
  const auto seq = run(m, Method::kKfSequential, data.samples_dps);
  const auto batch = run(m, Method::kKfBatch, data.samples_dps);
  EXPECT_LT(max_abs_diff(seq.rate_dps, batch.rate_dps), 1e-12);
  EXPECT_LT(max_abs_diff(seq.sigma_dps, batch.sigma_dps), 1e-12);
}

// GIVEN any array size, with and without correlated noise WHEN kf-sequential runs (fixed
// sizes for the board's N = 6, Eigen::Dynamic otherwise, in whitened coordinates) THEN it equals
// the batch update of eq. (11) in the original coordinates to rounding.
TEST(Fusion, SequentialEqualsBatchForEveryArraySize) {
  for (int n : {1, 2, 5, 6, 7, 16})
    for (double rho : {0.0, 0.4}) {
      const core::ArrayModel m = test::gyro_model(n, rho);
      const auto data = test::draw_from_model(m, 2000, 100 + static_cast<std::uint64_t>(n));
      const auto seq = run(m, Method::kKfSequential, data.samples_dps);
      const auto batch = run(m, Method::kKfBatch, data.samples_dps);
      EXPECT_LT(max_abs_diff(seq.rate_dps, batch.rate_dps), 1e-12) << "N " << n << " rho " << rho;
      EXPECT_LT(max_abs_diff(seq.sigma_dps, batch.sigma_dps), 1e-12) << "N " << n << " rho " << rho;
    }
}

// GIVEN correlated noise WHEN the sequential updates ignore the correlation (no whitening)
// THEN they no longer equal the batch update: the scalar form needs uncorrelated rows.
TEST(Fusion, SequentialWithoutWhiteningDiffersFromBatchForCorrelatedR) {
  const core::ArrayModel truth = test::six_gyro_model(0.4);
  core::ArrayModel ignoring = truth;
  ignoring.rho_white = 0.0;
  const auto data = test::draw_from_model(truth, 3000, 13);
  const auto naive = run(ignoring, Method::kKfSequential, data.samples_dps);
  const auto batch = run(truth, Method::kKfBatch, data.samples_dps);
  EXPECT_GT(max_abs_diff(naive.rate_dps, batch.rate_dps), 1e-3);
  EXPECT_GT(max_abs_diff(naive.sigma_dps, batch.sigma_dps), 1e-3);
}

// BLUE and mean variance sigma^2 (1 + (N-1) rho) / N, within 3 % on 1e6 samples.
class EquicorrelatedVariance : public ::testing::TestWithParam<double> {};

TEST_P(EquicorrelatedVariance, MeanAndBlueMatchTheory) {
  const double rho = GetParam();
  core::ArrayModel m = test::six_gyro_model(rho);
  m.sigma_dps.assign(6, 0.6);
  const long steps = 1'000'000;
  // White noise only: a constant zero rate and zero bias.
  core::NormalSource normal(1234);
  const Eigen::MatrixXd l = test::chol(core::white_noise_covariance(m));
  std::vector<double> y(static_cast<size_t>(steps) * 6);
  Eigen::VectorXd e(6);
  for (long k = 0; k < steps; ++k) {
    for (int i = 0; i < 6; ++i) e[i] = normal.next();
    const Eigen::VectorXd v = l * e;
    for (int i = 0; i < 6; ++i) y[static_cast<size_t>(k * 6 + i)] = v[i];
  }
  const double theory = core::equicorrelated_mean_variance(0.6, rho, 6);
  for (Method method : {Method::kMean, Method::kBlue}) {
    const auto out = run(m, method, y);
    double s = 0.0;
    for (double r : out.rate_dps) s += r * r;
    const double var = s / static_cast<double>(steps);
    EXPECT_NEAR(var / theory, 1.0, 0.03) << core::method_name(method) << " rho=" << rho;
    EXPECT_NEAR(out.sigma_dps.front() * out.sigma_dps.front(), theory, 1e-12 * theory);
  }
}

INSTANTIATE_TEST_SUITE_P(Rho, EquicorrelatedVariance, ::testing::Values(0.0, 0.3, -0.15));

TEST(Fusion, BlueWeightsEqualTheMeanForEqualVarianceAndRho) {
  core::ArrayModel m = test::six_gyro_model(0.3);
  m.sigma_dps.assign(6, 0.6);
  const FuserFactory f(m, {Method::kBlue, false});
  for (int i = 0; i < 6; ++i) EXPECT_NEAR(f.blue_weights()[i], 1.0 / 6.0, 1e-14);
}

TEST(Fusion, BlueBeatsMeanWithUnequalSigmas) {
  core::ArrayModel m = test::six_gyro_model(0.0);
  m.sigma_dps = {0.2, 0.4, 0.6, 0.8, 1.0, 1.2};
  const FuserFactory blue(m, {Method::kBlue, false});
  const FuserFactory mean(m, {Method::kMean, false});
  const double y[6] = {0, 0, 0, 0, 0, 0};
  const double s_blue = blue.make<double>()->step(y).sigma_dps;
  const double s_mean = mean.make<double>()->step(y).sigma_dps;
  // 1 / sum(1/sigma_i^2) against sum(sigma_i^2) / N^2.
  double inv = 0.0, sum = 0.0;
  for (double s : m.sigma_dps) {
    inv += 1.0 / (s * s);
    sum += s * s;
  }
  EXPECT_NEAR(s_blue * s_blue, 1.0 / inv, 1e-12);
  EXPECT_NEAR(s_mean * s_mean, sum / 36.0, 1e-12);
  EXPECT_LT(s_blue, s_mean);
}

// NEES: over independent Monte-Carlo runs, sum (e / sigma)^2 at a fixed step is chi2(runs).
TEST(Fusion, KalmanSigmaIsConsistentWithItsErrors) {
  const core::ArrayModel m = test::six_gyro_model(0.2);
  constexpr int kRuns = 200;
  for (Method method : {Method::kKfSequential, Method::kKfBatch}) {
    for (long step : {10L, 300L, 2000L}) {
      double nees = 0.0;
      for (int r = 0; r < kRuns; ++r) {
        const auto data = test::draw_from_model(m, step, 1000 + static_cast<std::uint64_t>(r));
        const auto out = run(m, method, data.samples_dps);
        const double e = out.rate_dps.back() - data.rate_dps.back();
        nees += e * e / (out.sigma_dps.back() * out.sigma_dps.back());
      }
      // chi2(200) two-sided 99.9 % bounds: 140.7 and 274.4.
      EXPECT_GT(nees, 140.7) << core::method_name(method) << " step " << step;
      EXPECT_LT(nees, 274.4) << core::method_name(method) << " step " << step;
    }
  }
}

// GIVEN a model whose covariance converges within the run WHEN the time-varying filters (whitened
// coordinates) and the constant-gain ones (DARE in the original coordinates, an independent
// computation) fuse the same data THEN, after the transient, they agree, for the board's N and
// for other N.
TEST(Fusion, SteadyStateConvergesToTheTimeVaryingFilter) {
  for (int n : {3, 6, 9}) {
    // Faster bias drift than the default, so the covariance converges within the run.
    core::ArrayModel m = test::gyro_model(n, 0.2);
    for (double& q : m.q_bias_dps2) q *= 1000.0;
    m.rate_ar_coeff = 0.99;
    m.q_rate_dps2 = 1e-3;
    const auto data = test::draw_from_model(m, 40000, 21);
    for (Method method : {Method::kKfSequential, Method::kKfDynamic}) {
      const auto full = run(m, method, data.samples_dps);
      const auto steady = run(m, method, data.samples_dps, Arith::kDouble, true);
      double late = 0.0;
      for (size_t k = 30000; k < full.rate_dps.size(); ++k) late = std::max(late, std::abs(full.rate_dps[k] - steady.rate_dps[k]));
      EXPECT_LT(late, 1e-6) << core::method_name(method) << " N " << n;
      EXPECT_NEAR(full.sigma_dps.back(), steady.sigma_dps.back(), 1e-9) << core::method_name(method) << " N " << n;
    }
  }
}

TEST(Fusion, SteadyStateIsRefusedWithoutProcessNoise) {
  core::ArrayModel m = test::six_gyro_model(0.0);
  m.q_bias_dps2.assign(6, 0.0);
  m.q_rate_dps2 = 0.0;
  m.rate_ar_coeff = 1.0;
  EXPECT_THROW(FuserFactory(m, {Method::kKfSequential, true}), gyrofuse::Error);
  EXPECT_THROW(FuserFactory(m, {Method::kKfBatch, true}), gyrofuse::Error);
}

TEST(Fusion, CovarianceStaysPositiveDefiniteOverTenMillionSteps) {
  // P is data-independent, so constant inputs exercise the same recursion; the reported sigma
  // must stay finite, positive and at the converged value.
  const core::ArrayModel m = test::six_gyro_model(0.3);
  const FuserFactory f(m, {Method::kKfSequential, false});
  const FuserFactory ss(m, {Method::kKfSequential, true});
  auto fuser = f.make<double>();
  const double y[6] = {0.1, 0.2, -0.1, 0.0, 0.05, 0.3};
  double sigma = 0.0;
  for (long k = 0; k < 10'000'000; ++k) {
    sigma = fuser->step(y).sigma_dps;
    if (!(sigma > 0.0) || !std::isfinite(sigma)) FAIL() << "sigma " << sigma << " at step " << k;
  }
  EXPECT_NEAR(sigma, ss.steady_state()->sigma_dps, 1e-9 * sigma);
}

// kf-dynamic differences cancel the rate: its error does not depend on the motion.
TEST(Fusion, DynamicFilterErrorDoesNotGrowWithAmplitudeWhileSlowKfLags) {
  core::ArrayModel m = test::six_gyro_model(0.0);
  m.rate_ar_coeff = 1.0;
  m.q_rate_dps2 = 1e-6;  // a slow rate model, tuned for static data
  const long steps = 20000;
  const auto noise = test::draw_from_model([&] {
    core::ArrayModel z = m;
    z.q_rate_dps2 = 0.0;
    z.p0_rate_dps2 = 1e-30;
    return z;
  }(), steps, 31);
  std::vector<double> dyn_err, seq_err;
  for (double amplitude : {1.0, 10.0, 100.0}) {
    std::vector<double> y = noise.samples_dps, truth(static_cast<size_t>(steps));
    for (long k = 0; k < steps; ++k) {
      truth[static_cast<size_t>(k)] = amplitude * std::sin(2.0 * M_PI * 0.5 * k * m.dt_s);
      for (int i = 0; i < 6; ++i) y[static_cast<size_t>(k * 6 + i)] += truth[static_cast<size_t>(k)];
    }
    dyn_err.push_back(test::rms(run(m, Method::kKfDynamic, y).rate_dps, truth, 1000));
    seq_err.push_back(test::rms(run(m, Method::kKfSequential, y).rate_dps, truth, 1000));
  }
  EXPECT_NEAR(dyn_err[2] / dyn_err[0], 1.0, 0.10);
  EXPECT_NEAR(dyn_err[1] / dyn_err[0], 1.0, 0.10);
  EXPECT_GT(seq_err[2], 10.0 * dyn_err[2]);
  EXPECT_GT(seq_err[2], 5.0 * seq_err[0]);
}

TEST(Fusion, DynamicNeedsTwoGyros) {
  core::ArrayModel m = test::six_gyro_model(0.0);
  m.sigma_dps.resize(1);
  m.q_bias_dps2.resize(1);
  m.p0_bias_dps2.resize(1);
  EXPECT_THROW(FuserFactory(m, {Method::kKfDynamic, false}), gyrofuse::Error);
}

TEST(Fusion, MissingSamplesArePredictedThrough) {
  const core::ArrayModel m = test::six_gyro_model(0.0);
  auto data = test::draw_from_model(m, 500, 41);
  for (int i = 0; i < 6; ++i) data.samples_dps[static_cast<size_t>(300 * 6 + i)] = NAN;
  const auto out = run(m, Method::kKfSequential, data.samples_dps);
  // Over a gap the uncertainty grows, and it shrinks again with the next sample.
  EXPECT_GT(out.sigma_dps[300], out.sigma_dps[299]);
  EXPECT_LT(out.sigma_dps[301], out.sigma_dps[300]);
  EXPECT_TRUE(std::isfinite(out.rate_dps[300]));
  EXPECT_TRUE(std::isnan(run(m, Method::kMean, data.samples_dps).rate_dps[300]));
}

TEST(Fusion, MethodNamesRoundTrip) {
  for (Method m : core::kAllMethods) EXPECT_EQ(core::parse_method(core::method_name(m)), m);
  EXPECT_FALSE(core::parse_method("kalman"));
}

// float32 (the board) against double (the reference) over 24 h at 100 Hz. Each step rounds
// O(3 N) float operations on quantities of size <= Y (the largest |y|), each off by at most
// u Y with u = 2^-24. The closed loop (I - K H) F forgets a perturbation at 1 - rho per step,
// rho its spectral radius (the slow rate / common-bias mode), so independent roundings
// accumulate to about 3 N u Y / sqrt(2 (1 - rho)); the bound allows 4 times that
// (docs/fusion.md).
TEST(Fusion, Float32StaysWithinTheRoundingBoundOver24Hours) {
  core::ArrayModel m = test::six_gyro_model(0.1);
  const FuserFactory f(m, {Method::kKfSequential, false});
  const FuserFactory ss(m, {Method::kKfSequential, true});
  Eigen::MatrixXd h = Eigen::MatrixXd::Zero(6, 7);
  h.col(0).setOnes();
  h.rightCols(6).setIdentity();
  Eigen::MatrixXd fmat = Eigen::MatrixXd::Identity(7, 7);
  fmat(0, 0) = m.rate_ar_coeff;
  const Eigen::MatrixXd closed = (Eigen::MatrixXd::Identity(7, 7) - ss.steady_state()->gain * h) * fmat;
  const double rho = closed.eigenvalues().cwiseAbs().maxCoeff();
  const double forget = 1.0 - rho;
  auto fd = f.make<double>();
  auto ff = f.make<float>();
  core::NormalSource normal(8);
  const long steps = 8'640'000;
  double y_max = 0.0, worst = 0.0, sum_sq = 0.0;
  double yd[6];
  float yf[6];
  for (long k = 0; k < steps; ++k) {
    const double omega = 20.0 * std::sin(2.0 * M_PI * 0.01 * k * m.dt_s);
    for (int i = 0; i < 6; ++i) {
      yd[i] = static_cast<double>(static_cast<float>(omega + 0.6 * normal.next()));  // the board's float samples
      yf[i] = static_cast<float>(yd[i]);
      y_max = std::max(y_max, std::abs(yd[i]));
    }
    const double d = fd->step(yd).rate_dps;
    const double s = ff->step(yf).rate_dps;
    worst = std::max(worst, std::abs(d - s));
    sum_sq += (d - s) * (d - s);
  }
  const double u = std::ldexp(1.0, -24);
  const double bound = 4.0 * 3.0 * 6.0 * u * y_max / std::sqrt(2.0 * forget);
  // Roundings of independent sign add in quadrature: the RMS error is about sqrt(3 N) u Y over
  // the same forgetting. A formulation that amplifies rounding (for example a state that carries
  // the rate in every component) breaks this long before it reaches the worst-case bound.
  const double rms = std::sqrt(sum_sq / static_cast<double>(steps));
  const double rms_bound = std::sqrt(3.0 * 6.0) * u * y_max / std::sqrt(2.0 * forget);
  RecordProperty("float32_max_abs_diff_dps", std::to_string(worst));
  RecordProperty("float32_bound_dps", std::to_string(bound));
  RecordProperty("float32_rms_diff_dps", std::to_string(rms));
  RecordProperty("float32_rms_bound_dps", std::to_string(rms_bound));
  EXPECT_LT(worst, bound) << "1 - rho " << forget << " y_max " << y_max;
  EXPECT_LT(rms, rms_bound) << "1 - rho " << forget << " y_max " << y_max;
  EXPECT_GT(worst, 0.0);  // float32 really ran in float
}

// The paper's static test (section 3.1) on the L3G4200D preset: error against the truth of
// every method, as a fraction of the raw error. Theory: a static Kalman filter averages over
// time and beats every instantaneous combination; kf-dynamic removes the differential bias
// the BLUE keeps; BLUE <= mean; the mean beats one gyro by about sqrt(N / (1 + (N-1) rho)).
TEST(Fusion, StaticPresetOrderingMatchesTheory) {
  const auto spec = [] {
    core::SimulationSpec s;
    s.rate_hz = 100.0;
    s.duration_s = 600.0;
    s.seed = 2019;
    s.rho_white = 0.1;
    s.rho_bias = 0.3;
    s.lsb_dps = 0.00875;
    const double arw[6] = {3.3, 3.5, 3.6, 3.7, 3.8, 3.6};
    for (double a : arw) {
      core::GyroNoiseSpec g;
      g.arw_deg_per_sqrt_h.fill(a);
      g.bias_instability_deg_per_h.fill(8.94);
      g.bias_dps = {0.03, -0.02, 0.01};
      s.gyros.push_back(g);
    }
    return s;
  }();
  core::ArraySimulator sim(spec);
  const core::ArrayModel model = sim.true_model().axis[core::kAxisX];
  std::vector<double> x, truth, m(18);
  std::array<double, 3> tr{};
  double t;
  while (sim.next(t, tr, m)) {
    for (int i = 0; i < 6; ++i) x.push_back(m[static_cast<size_t>(i)]);
    truth.push_back(tr[0]);
  }
  double raw = 0.0;
  for (size_t k = 0; k < truth.size(); ++k)
    for (int i = 0; i < 6; ++i) raw += std::pow(x[k * 6 + static_cast<size_t>(i)] - truth[k], 2);
  raw = std::sqrt(raw / (6.0 * static_cast<double>(truth.size())));
  std::map<std::string, double> rms;
  for (Method method : core::kAllMethods)
    rms[std::string(core::method_name(method))] = test::rms(run(model, method, x).rate_dps, truth, 1000) / raw;
  for (const auto& [name, r] : rms) RecordProperty("static_fraction_of_raw_" + name, std::to_string(r));
  EXPECT_NEAR(raw, 0.6, 0.05);
  EXPECT_NEAR(rms["mean"], std::sqrt((1.0 + 5.0 * 0.1) / 6.0), 0.03);
  EXPECT_LE(rms["blue"], rms["mean"] * 1.001);
  EXPECT_LE(rms["kf-dynamic"], rms["blue"] * 1.01);
  EXPECT_LT(rms["kf-sequential"], 0.5 * rms["kf-dynamic"]);
  EXPECT_NEAR(rms["kf-batch"], rms["kf-sequential"], 1e-9);
}

// Three axes through one covariance recursion give exactly what three separate filters give.
TEST(Fusion, SharedCovarianceAcrossAxesIsBitExact) {
  const core::ArrayModel m = test::six_gyro_model(0.2);
  std::vector<std::vector<double>> axes;
  for (std::uint64_t seed : {51u, 52u, 53u}) {
    auto d = test::draw_from_model(m, 3000, seed);
    for (int i = 0; i < 6; ++i) d.samples_dps[static_cast<size_t>(1200 * 6 + i)] = NAN;  // a common gap
    axes.push_back(d.samples_dps);
  }
  const std::vector<std::span<const double>> spans(axes.begin(), axes.end());
  for (Method method : {Method::kKfSequential, Method::kKfBatch, Method::kKfDynamic, Method::kBlue})
    for (Arith arith : {Arith::kDouble, Arith::kFloat32}) {
      const FuserFactory f(m, {method, false});
      const auto shared = core::fuse_axes(f, arith, spans);
      ASSERT_EQ(shared.size(), 3u);
      for (size_t a = 0; a < 3; ++a) {
        const auto alone = core::fuse_axis(f, arith, axes[a]);
        for (size_t k = 0; k < alone.rate_dps.size(); ++k) {
          if (std::isnan(alone.rate_dps[k])) {
            ASSERT_TRUE(std::isnan(shared[a].rate_dps[k]));
            continue;
          }
          ASSERT_EQ(shared[a].rate_dps[k], alone.rate_dps[k]) << core::method_name(method) << " axis " << a << " k " << k;
          ASSERT_EQ(shared[a].sigma_dps[k], alone.sigma_dps[k]);
        }
      }
    }
}

// BoardFuser, the push-based form the report streams through: every method and variant, the
// three axes stepped together with a common gap, equals fuse_axis on each axis bit for bit.
TEST(Fusion, BoardFuserStreamsEveryMethodBitExact) {
  const core::ArrayModel m = test::six_gyro_model(0.2);
  std::vector<std::vector<double>> axes;
  for (std::uint64_t seed : {61u, 62u, 63u}) axes.push_back(test::draw_from_model(m, 2000, seed).samples_dps);
  const size_t gap = 700;  // sample 700 is missing on every axis
  for (auto& a : axes)
    for (int i = 0; i < 6; ++i) a[gap * 6 + static_cast<size_t>(i)] = NAN;
  const std::pair<Method, bool> variants[] = {{Method::kMean, false},         {Method::kBlue, false},
                                              {Method::kKfSequential, false}, {Method::kKfSequential, true},
                                              {Method::kKfBatch, false},      {Method::kKfDynamic, false},
                                              {Method::kKfDynamic, true}};
  for (const auto& [method, steady] : variants) {
    const FuserFactory f(m, {method, steady});
    core::BoardFuser<double> board(f, 3);
    std::vector<core::FusedSeries> alone;
    for (const auto& a : axes) alone.push_back(core::fuse_axis(f, Arith::kDouble, a));
    std::array<core::RateEstimate<double>, 3> est{};
    for (size_t k = 0; k < 2000; ++k) {
      std::array<std::span<const double>, 3> y;
      for (size_t a = 0; a < 3; ++a) y[a] = std::span<const double>(&axes[a][k * 6], 6);
      if (k == gap) board.skip(est.data());
      else board.step(y.data(), est.data());
      for (size_t a = 0; a < 3; ++a) {
        const double expected = alone[a].rate_dps[k];
        if (std::isnan(expected)) ASSERT_TRUE(std::isnan(est[a].rate_dps)) << core::method_name(method) << " k " << k;
        else ASSERT_EQ(est[a].rate_dps, expected) << core::method_name(method) << (steady ? " steady" : "") << " axis " << a << " k " << k;
      }
    }
  }
}
