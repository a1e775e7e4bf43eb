#include <gtest/gtest.h>

#include <cmath>

#include "gyrofuse/core/simulator.hpp"
#include "gyrofuse/core/identify.hpp"

using namespace gyrofuse::core;

namespace {
SimulationSpec basic(int n) {
  SimulationSpec s;
  s.rate_hz = 100.0;
  s.duration_s = 200.0;
  GyroNoiseSpec g;
  g.arw_deg_per_sqrt_h.fill(3.6);  // 0.6 dps at 100 Hz
  s.gyros.assign(static_cast<size_t>(n), g);
  return s;
}
std::vector<double> run_axis(ArraySimulator& sim, int axis, std::vector<double>* truth = nullptr) {
  const int n = sim.gyro_count();
  std::vector<double> out, m(static_cast<size_t>(3 * n));
  std::array<double, 3> tr{};
  double t = 0;
  while (sim.next(t, tr, m)) {
    for (int i = 0; i < n; ++i) out.push_back(m[static_cast<size_t>(axis * n + i)]);
    if (truth) truth->push_back(tr[static_cast<size_t>(axis)]);
  }
  return out;
}
}  // namespace

TEST(Simulator, SameSeedSameData) {
  ArraySimulator a(basic(3)), b(basic(3));
  EXPECT_EQ(run_axis(a, 1), run_axis(b, 1));
  SimulationSpec other = basic(3);
  other.seed = 2;
  ArraySimulator c(other), d(basic(3));
  EXPECT_NE(run_axis(c, 1), run_axis(d, 1));
}

TEST(Simulator, WhiteNoiseFollowsTheArwAndTheCorrelation) {
  SimulationSpec s = basic(4);
  s.rho_white = 0.3;
  ArraySimulator sim(s);
  const std::vector<double> y = run_axis(sim, 0);
  double var = 0.0;
  for (double v : y) var += v * v;
  var /= static_cast<double>(y.size());
  EXPECT_NEAR(std::sqrt(var), 3.6 / 60.0 / std::sqrt(0.01), 0.01);
  const WhiteNoiseStats ws = white_noise_statistics(y, 4);
  EXPECT_NEAR(ws.rho_mean, 0.3, 0.02);
}

TEST(Simulator, SineMotionAndQuantisation) {
  SimulationSpec s = basic(2);
  s.lsb_dps = 0.00875;
  MotionSegment seg;
  seg.kind = MotionKind::kSine;
  seg.amplitude_dps = 20.0;
  seg.frequency_hz = 0.25;
  seg.axes_mask = 2;  // y only
  s.motion = {seg};
  ArraySimulator sim(s);
  EXPECT_NEAR(sim.truth_rate(1.0, 1), 20.0, 1e-12);  // sin(pi / 2)
  EXPECT_EQ(sim.truth_rate(1.0, 0), 0.0);
  for (double v : run_axis(sim, 1)) {
    const double counts = v / 0.00875;
    ASSERT_NEAR(counts, std::round(counts), 1e-6);
  }
}

TEST(Simulator, SegmentsPlayInSequence) {
  SimulationSpec s = basic(1);
  MotionSegment a, b;
  a.kind = MotionKind::kStatic;
  a.duration_s = 10.0;
  b.kind = MotionKind::kTable;
  b.table_t_s = {0.0, 10.0};
  b.table_rate_dps = {0.0, 50.0};
  s.motion = {a, b};
  ArraySimulator sim(s);
  EXPECT_EQ(sim.truth_rate(5.0, 0), 0.0);
  EXPECT_NEAR(sim.truth_rate(15.0, 0), 25.0, 1e-12);
  EXPECT_NEAR(sim.truth_rate(100.0, 0), 50.0, 1e-12);  // the last value is held
}

TEST(Simulator, EarthRateAtLatitude) {
  SimulationSpec s = basic(1);
  s.earth_rate = true;
  s.latitude_deg = 30.0;
  ArraySimulator sim(s);
  EXPECT_NEAR(sim.truth_rate(0.0, 0), 15.041067 / 3600.0 * std::cos(M_PI / 6), 1e-12);
  EXPECT_NEAR(sim.truth_rate(0.0, 2), -15.041067 / 3600.0 * 0.5, 1e-12);
}

// The bank's closed-form ADEV peaks at 0.664 B by construction; check the closed form against
// an independent numerical Allan variance of the exact autocovariance sigma^2 e^{-|t|/T}.
TEST(Simulator, GaussMarkovAllanVarianceClosedForm) {
  const double var = 2.0, t_c = 5.0, tau = 7.0;
  // AVAR = (1/tau^2) int int over two adjacent windows of the autocovariance, discretised.
  const int steps = 1400;
  const double h = tau / steps;
  auto r = [&](double d) { return var * std::exp(-std::abs(d) / t_c); };
  double same = 0.0, cross = 0.0;
  for (int i = 0; i < steps; ++i)
    for (int j = 0; j < steps; ++j) {
      const double ti = (i + 0.5) * h, tj = (j + 0.5) * h;
      same += r(ti - tj);
      cross += r(ti - (tj + tau));
    }
  same *= h * h / (tau * tau);
  cross *= h * h / (tau * tau);
  EXPECT_NEAR(gauss_markov_avar(var, t_c, tau) / (same - cross), 1.0, 1e-4);
}

TEST(Simulator, InvalidSpecsAreNamed) {
  SimulationSpec s = basic(3);
  s.rho_white = -0.6;
  EXPECT_NE(validate(s).find("rho_white"), std::string::npos);
  s = basic(0);
  EXPECT_NE(validate(s).find("gyros"), std::string::npos);
  s = basic(2);
  s.rate_hz = 0;
  EXPECT_NE(validate(s).find("rate_hz"), std::string::npos);
  EXPECT_THROW(ArraySimulator{s}, std::invalid_argument);
}
