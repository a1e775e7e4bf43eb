#include <gtest/gtest.h>

#include "gyrofuse/core/model.hpp"

using namespace gyrofuse::core;

namespace {
ArrayModel three_gyros() {
  ArrayModel m;
  m.sigma_dps = {0.5, 0.6, 0.7};
  m.q_bias_dps2 = {1e-8, 2e-8, 3e-8};
  m.p0_bias_dps2 = {0.01, 0.01, 0.01};
  m.rho_white = 0.2;
  m.rho_bias = 0.5;
  return m;
}
}  // namespace

TEST(Model, ValidModelHasNoError) { EXPECT_EQ(validate(three_gyros()), ""); }

TEST(Model, WrongListLengthIsNamed) {
  ArrayModel m = three_gyros();
  m.q_bias_dps2.pop_back();
  EXPECT_NE(validate(m).find("q_bias_dps2"), std::string::npos);
}

TEST(Model, CorrelationOutsidePositiveDefiniteRangeIsRejected) {
  // C(rho) for N = 3 is positive definite only for -1/2 < rho < 1.
  ArrayModel m = three_gyros();
  m.rho_white = -0.5;
  EXPECT_NE(validate(m).find("rho_white"), std::string::npos);
  m.rho_white = -0.49;
  EXPECT_EQ(validate(m), "");
  m.rho_bias = 1.0;
  EXPECT_NE(validate(m).find("rho_bias"), std::string::npos);
}

TEST(Model, AbsurdParametersAreRejected) {
  ArrayModel m = three_gyros();
  m.dt_s = -1;
  EXPECT_NE(validate(m).find("dt_s"), std::string::npos);
  m = three_gyros();
  m.sigma_dps[1] = 0.0;
  EXPECT_NE(validate(m).find("sigma_dps[1]"), std::string::npos);
  m = three_gyros();
  m.rate_ar_coeff = 1.5;
  EXPECT_NE(validate(m).find("rate_ar_coeff"), std::string::npos);
}

TEST(Model, CovariancesFollowPaperEq26Structure) {
  const ArrayModel m = three_gyros();
  const Eigen::MatrixXd r = white_noise_covariance(m);
  EXPECT_DOUBLE_EQ(r(0, 0), 0.25);
  EXPECT_DOUBLE_EQ(r(0, 2), 0.2 * 0.5 * 0.7);
  const Eigen::MatrixXd q = bias_increment_covariance(m);
  EXPECT_DOUBLE_EQ(q(1, 1), 2e-8);
  EXPECT_DOUBLE_EQ(q(1, 2), 0.5 * std::sqrt(2e-8 * 3e-8));
}
