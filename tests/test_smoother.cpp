// The ground reference (core/smoother.hpp): the smoother against a dense batch solution,
// the ML fit against the process noise that made the data, and the smoothed 1-sigma against
// the errors it claims.
#include <gtest/gtest.h>

#include <Eigen/Cholesky>
#include <cmath>
#include <limits>
#include <string>

#include "gyrofuse/base/error.hpp"
#include "gyrofuse/core/fusion.hpp"
#include "gyrofuse/core/smoother.hpp"
#include "model_data.hpp"

using namespace gyrofuse;
using core::JerkRateSystem;

namespace {

constexpr double kNan = std::numeric_limits<double>::quiet_NaN();

/// Everything a smoother run returns, in time order.
struct Smoothed {
  std::vector<double> rate_dps, var_dps2;
};

template <typename System>
Smoothed run_smoother(const System& system, double r, core::ProcessNoise q, const std::vector<double>& z,
                 std::size_t block = core::kSmootherBlock, core::SmoothedOutputs outputs = core::SmoothedOutputs::kMeanAndVariance) {
  Smoothed s{std::vector<double>(z.size()), std::vector<double>(z.size())};
  core::smooth_rate(system, {r}, q, z, [&](std::size_t first, std::span<const core::SmoothedRate> block) {
    for (std::size_t j = 0; j < block.size(); ++j) {
      s.rate_dps[first + j] = block[j].rate_dps;
      s.var_dps2[first + j] = block[j].var_dps2;
    }
  }, block, outputs);
  return s;
}

/// A fixed-size matrix copied entry by entry (GCC 12 warns falsely about Eigen's vectorised
/// copy of a 1 x 1 matrix).
template <typename M>
Eigen::MatrixXd dense(const M& m) {
  Eigen::MatrixXd d(m.rows(), m.cols());
  for (Eigen::Index i = 0; i < m.rows(); ++i)
    for (Eigen::Index j = 0; j < m.cols(); ++j) d(i, j) = m(i, j);
  return d;
}

/// The inverse of a small SPD matrix through a checked LDLT (dynamic size: GCC 12 warns
/// falsely about Eigen's 1 x 1 fixed-size LDLT).
Eigen::MatrixXd spd_inverse(const Eigen::MatrixXd& a) {
  const Eigen::LDLT<Eigen::MatrixXd> ldlt(a);
  EXPECT_EQ(ldlt.info(), Eigen::Success);
  return ldlt.solve(Eigen::MatrixXd::Identity(a.rows(), a.cols()));
}

/// The same posterior as one dense weighted least-squares problem over every state of the
/// window: minimise x_0^T P_0^-1 x_0 + sum_k (x_k - F x_{k-1})^T Q_k^-1 (.) + sum_k (z_k - x_k[0])^2 / r,
/// solved through the information matrix by LDLT; its inverse is the posterior covariance.
template <typename System>
Smoothed dense_batch(const System& system, double r, const std::vector<float>& q, const std::vector<double>& z) {
  constexpr int s = System::kStates;
  const Eigen::Index n = static_cast<Eigen::Index>(z.size()), dim = s * n;
  Eigen::MatrixXd info = Eigen::MatrixXd::Zero(dim, dim);
  Eigen::VectorXd rhs = Eigen::VectorXd::Zero(dim);
  info.topLeftCorner(s, s) += spd_inverse(dense(system.prior()));
  const Eigen::MatrixXd f = dense(system.transition());
  for (Eigen::Index k = 1; k < n; ++k) {
    const Eigen::MatrixXd qi = spd_inverse(dense(system.noise(q[static_cast<std::size_t>(k)])));
    Eigen::MatrixXd a = Eigen::MatrixXd::Zero(s, dim);  // x_k - F x_{k-1}
    a.block(0, s * k, s, s).setIdentity();
    a.block(0, s * (k - 1), s, s) = -f;
    info += a.transpose() * qi * a;
  }
  Eigen::VectorXd h(s);
  for (int i = 0; i < s; ++i) h[i] = System::observation()[i];
  for (Eigen::Index k = 0; k < n; ++k)
    if (std::isfinite(z[static_cast<std::size_t>(k)])) {
      info.block(s * k, s * k, s, s) += h * h.transpose() / r;
      rhs.segment(s * k, s) += h * z[static_cast<std::size_t>(k)] / r;
    }
  const Eigen::LDLT<Eigen::MatrixXd> ldlt(info);
  EXPECT_EQ(ldlt.info(), Eigen::Success);
  const Eigen::VectorXd x = ldlt.solve(rhs);
  const Eigen::MatrixXd cov = ldlt.solve(Eigen::MatrixXd::Identity(dim, dim));
  Smoothed out;
  for (Eigen::Index k = 0; k < n; ++k) {
    out.rate_dps.push_back(x[s * k]);
    out.var_dps2.push_back(cov(s * k, s * k));
  }
  return out;
}

/// z = rate + common bias + v, drawn from the model the smoother assumes (jerk PSD q).
std::vector<double> jerk_data(const JerkRateSystem& system, double q, double r, std::size_t n, std::uint64_t seed,
                              std::vector<double>* truth = nullptr) {
  core::NormalSource normal(seed);
  const JerkRateSystem::Cov lq = system.noise(q).llt().matrixL();
  const JerkRateSystem::Cov l0 = system.prior().llt().matrixL();
  auto draw = [&normal] { return JerkRateSystem::State(normal.next(), normal.next(), normal.next()); };
  JerkRateSystem::State x = l0 * draw();
  std::vector<double> z;
  for (std::size_t k = 0; k < n; ++k) {
    if (k > 0) x = system.transition() * x + lq * draw();
    if (truth) truth->push_back(x[JerkRateSystem::kRate]);
    z.push_back(JerkRateSystem::observation().dot(x) + std::sqrt(r) * normal.next());
  }
  return z;
}

double max_abs_diff(const std::vector<double>& a, const std::vector<double>& b) {
  double d = 0.0;
  for (std::size_t k = 0; k < a.size(); ++k) d = std::max(d, std::abs(a[k] - b[k]));
  return d;
}

}  // namespace

// GIVEN a known linear-Gaussian model with a process noise that changes every step and a gap
// WHEN the checkpointed smoother runs, in blocks of 32 steps, THEN its rate and variance equal the dense batch
// solution's estimate and covariance diagonal to 1e-9 (well-conditioned: the information
// matrix of 300 states is solved to about 1e-12).
TEST(Smoother, EqualsTheDenseBatchSolution) {
  const JerkRateSystem system{0.01, 1.0, 100.0, 0.01, 1e-6};
  const double r = 0.09;
  std::vector<double> z = jerk_data(system, 200.0, r, 150, 5);
  for (std::size_t k = 60; k < 70; ++k) z[k] = kNan;
  std::vector<float> q(z.size());
  for (std::size_t k = 0; k < q.size(); ++k) q[k] = static_cast<float>(k % 7 == 0 ? 5000.0 : 20.0 + k);
  const Smoothed smoothed = run_smoother(system, r, core::ProcessNoise{0.0, q}, z, 32);
  const Smoothed batch = dense_batch(system, r, q, z);
  EXPECT_LT(max_abs_diff(smoothed.rate_dps, batch.rate_dps), 1e-9);
  EXPECT_LT(max_abs_diff(smoothed.var_dps2, batch.var_dps2), 1e-9);
  EXPECT_TRUE(std::isfinite(smoothed.rate_dps[65]));  // the gap is estimated from both sides
}

// The same for the board's AR(1) rate model, over checkpoint blocks of 64 steps: the block
// boundaries carry the smoothed state exactly.
TEST(Smoother, TheArRateEqualsTheDenseBatchAcrossBlocks) {
  const core::ArRateSystem system{0.01, 0.999, 1.0};
  const double r = 0.05;
  const std::size_t n = 300;
  core::NormalSource normal(9);
  std::vector<double> z(n);
  double rate = 0.0;
  for (double& v : z) v = (rate = 0.999 * rate + 0.01 * normal.next()) + std::sqrt(r) * normal.next();
  const std::vector<float> q(n, 1e-4f);
  const Smoothed smoothed = run_smoother(system, r, core::ProcessNoise{0.0, q}, z, 64);
  const Smoothed batch = dense_batch(system, r, q, z);
  EXPECT_LT(max_abs_diff(smoothed.rate_dps, batch.rate_dps), 1e-9);
  EXPECT_LT(max_abs_diff(smoothed.var_dps2, batch.var_dps2), 1e-9);
}

// GIVEN data made with a known jerk PSD WHEN the PSD is fitted by maximum likelihood THEN the
// truth lies within the fit's stated 2-sigma on at least 17 of 20 seeds (expected 19; 17 or
// fewer happens with probability 0.08 % if the 1-sigma is right), and the 1-sigma is not
// inflated: the normalised errors' RMS is within [0.5, 1.6].
TEST(Smoother, MaximumLikelihoodRecoversTheJerkPsdWithinItsTwoSigma) {
  const JerkRateSystem system{0.01, 1.0, 100.0, 1e-4, 1e-9};
  const double q = 300.0, r = 0.09;
  int inside = 0;
  double ss = 0.0;
  for (std::uint64_t seed = 1; seed <= 20; ++seed) {
    const std::vector<double> z = jerk_data(system, q, r, 20000, seed);
    const core::ProcessNoiseFit fit = core::fit_process_noise(system, {r}, z, 1e-4, 1e8);
    const double e = (std::log(fit.value) - std::log(q)) / fit.ln_sigma;
    inside += std::abs(e) <= 2.0;
    ss += e * e;
    EXPECT_FALSE(fit.at_bound);
  }
  EXPECT_GE(inside, 17);
  const double rms = std::sqrt(ss / 20.0);
  EXPECT_GT(rms, 0.5);
  EXPECT_LT(rms, 1.6);
}

// NEES over 200 Monte-Carlo runs at fixed steps is chi2(200): the smoothed 1-sigma of an array
// with random biases (their common mode included) matches its errors. The array's rate follows
// the jerk model; smoother-fixed fits the PSD on each run.
TEST(Smoother, SmoothedSigmaIsConsistentWithItsErrors) {
  core::ArrayModel m = test::six_gyro_model(0.2);
  m.sigma_dps.assign(6, 0.6);
  m.q_bias_dps2.assign(6, 1e-8);
  m.p0_bias_dps2.assign(6, 0.01);
  const JerkRateSystem system{m.dt_s, m.p0_rate_dps2, 1.0e4, 1e-6, 1e-12};  // for the rate alone
  constexpr int kRuns = 200;
  constexpr std::size_t kSteps = 3000;
  for (std::size_t step : {std::size_t{0}, std::size_t{1500}, kSteps - 1}) {
    double nees = 0.0;
    for (int run = 0; run < kRuns; ++run) {
      std::vector<double> truth;
      (void)jerk_data(system, 50.0, 0.0, kSteps, 500 + static_cast<std::uint64_t>(run), &truth);
      core::ArrayModel static_rate = m;
      static_rate.q_rate_dps2 = 0.0;
      static_rate.rate_ar_coeff = 1.0;
      static_rate.p0_rate_dps2 = 0.0;
      test::ModelData d = test::draw_from_model(static_rate, static_cast<long>(kSteps), 9000 + static_cast<std::uint64_t>(run));
      for (std::size_t k = 0; k < kSteps; ++k)
        for (std::size_t i = 0; i < 6; ++i) d.samples_dps[k * 6 + i] += truth[k] - d.rate_dps[k];
      const core::GroundSeries out = core::smooth_axis(m, core::GroundMethod::kSmootherFixed, core::blue_series(m, d.samples_dps));
      const double e = out.rate_dps[step] - truth[step];
      nees += e * e / (out.sigma_dps[step] * out.sigma_dps[step]);
    }
    // chi2(200) two-sided 99.9 % bounds.
    EXPECT_GT(nees, 140.7) << "step " << step;
    EXPECT_LT(nees, 274.4) << "step " << step;
  }
}

// GIVEN a series with gaps WHEN smoothed for means only (the reweighting passes) THEN the means
// are the full pass's bit for bit, across the blocks and the gaps (the adjoint's mean recursion
// never reads its covariance), and the variance says it was not computed.
TEST(Smoother, AMeanOnlyPassGivesTheSameMeansAndNoVariance) {
  JerkRateSystem system;
  system.dt_s = 0.01;
  system.p0_bias_dps2 = 1e-4;  // a common bias that is uncertain and drifts: every P stays positive definite
  system.q_bias_dps2 = 1e-10;
  std::vector<double> z(10000);
  for (std::size_t k = 0; k < z.size(); ++k) z[k] = k % 997 < 20 ? kNan : std::sin(0.003 * static_cast<double>(k)) + 0.01 * std::cos(7.1 * k);
  const core::ProcessNoise q{5.0, {}};
  const Smoothed full = run_smoother(system, 1e-4, q, z, 1024);
  const Smoothed means = run_smoother(system, 1e-4, q, z, 1024, core::SmoothedOutputs::kMeanOnly);
  ASSERT_EQ(means.rate_dps.size(), full.rate_dps.size());
  EXPECT_EQ(means.rate_dps, full.rate_dps);
  for (std::size_t k = 0; k < z.size(); ++k) ASSERT_TRUE(std::isnan(means.var_dps2[k])) << k;
  EXPECT_GT(full.var_dps2[5000], 0.0);
}

// GIVEN a measurement variance of 0 (the update's 1 / S would be unbounded) WHEN smoothed THEN
// a bad-input error, not a NaN series.
TEST(Smoother, RefusesAMeasurementWithoutVariance) {
  const std::vector<double> z(100, 1.0);
  try {
    (void)run_smoother(JerkRateSystem{}, 0.0, core::ProcessNoise{1.0, {}}, z);
    FAIL() << "no error";
  } catch (const Error& e) {
    EXPECT_EQ(e.kind(), ErrorKind::kBadInput);
    EXPECT_NE(std::string(e.what()).find("measurement variance"), std::string::npos) << e.what();
  }
}
