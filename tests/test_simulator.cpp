#include <gtest/gtest.h>

#include <cmath>
#include <numbers>

#include "gyrofuse/base/error.hpp"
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
  EXPECT_THROW(ArraySimulator{s}, gyrofuse::Error);
}

// GIVEN a positions programme WHEN it plays THEN the board rests for dwell_s at each pose, and
// each turn, about x, y, z in turn, integrates to turn_deg (a half-sine, trapezoid sum).
TEST(Simulator, PositionsTurnNinetyDegreesBetweenRests) {
  SimulationSpec s = basic(1);
  MotionSegment p;
  p.kind = MotionKind::kPositions;
  p.poses = 4;
  p.dwell_s = 5.0;
  p.turn_s = 2.0;
  p.axes_mask = 7;
  s.motion = {p};
  s.duration_s = segment_duration(p);
  EXPECT_DOUBLE_EQ(s.duration_s, 4 * 5.0 + 3 * 2.0);
  const ArraySimulator sim(s);
  for (int turn = 0; turn < 3; ++turn) {
    const double start = turn * 7.0 + 5.0;
    for (int axis = 0; axis < 3; ++axis) {
      double angle = 0.0;
      for (double t = start; t < start + 2.0; t += 1e-4) angle += 1e-4 * sim.truth_rate(t, axis);
      EXPECT_NEAR(angle, axis == turn ? 90.0 : 0.0, 1e-3) << "turn " << turn << " axis " << axis;
    }
    EXPECT_EQ(sim.truth_rate(start - 2.5, turn), 0.0);  // mid-rest
  }
  EXPECT_EQ(sim.truth_rate(25.5, 0), 0.0);  // the last pose has no turn after it
}

// GIVEN a chip on the underside with 1 % scale errors and almost no noise WHEN the board turns
// THEN it reads diag(1 + s) M^T omega: (-1.01 omega_y, -0.99 omega_x, -1.02 omega_z); and a
// jittered clock scatters the stamps by clock_jitter_s, in order, within 0.45 periods.
TEST(Simulator, UndersideChipReadsTheTurnedRateAndTheClockJitters) {
  SimulationSpec s = basic(1);
  s.gyros[0].arw_deg_per_sqrt_h.fill(1e-9);
  s.gyros[0].mounting = *parse_mounting("-y-x-z");
  s.gyros[0].scale_factor_ppm = {10000.0, -10000.0, 20000.0};
  s.clock_jitter_s = 0.001;
  MotionSegment sine;
  sine.kind = MotionKind::kSine;
  sine.amplitude_dps = 30.0;
  sine.frequency_hz = 0.3;
  sine.axes_mask = 7;
  s.motion = {sine};
  s.duration_s = 20.0;
  ArraySimulator sim(s);
  std::vector<double> m(3);
  std::array<double, 3> w{};
  double t = 0.0, previous = -1.0, ss = 0.0;
  long k = 0;
  while (sim.next(t, w, m)) {
    EXPECT_NEAR(m[0], -1.01 * w[1], 1e-6);
    EXPECT_NEAR(m[1], -0.99 * w[0], 1e-6);
    EXPECT_NEAR(m[2], -1.02 * w[2], 1e-6);
    EXPECT_NEAR(w[0], sim.truth_rate(t, 0), 1e-12);  // the truth is taken at the jittered instant
    const double jitter = t - static_cast<double>(k++) * 0.01;
    EXPECT_LE(std::abs(jitter), 0.45 * 0.01);
    EXPECT_GT(t, previous);
    previous = t;
    ss += jitter * jitter;
  }
  EXPECT_NEAR(std::sqrt(ss / static_cast<double>(k)), 0.001, 0.0001);  // 2000 draws: 1.6 % 1-sigma
}

namespace {
/// Lag-1 autocorrelation, variance, and variance of means over `block` samples, about the mean.
struct SampleShape {
  double lag1 = 0.0, variance = 0.0, block_mean_variance = 0.0;
};
SampleShape shape_of(const std::vector<double>& y, size_t block) {
  double mean = 0.0;
  for (double v : y) mean += v;
  mean /= static_cast<double>(y.size());
  SampleShape s;
  double lag = 0.0, blocks = 0.0;
  for (size_t k = 0; k < y.size(); ++k) {
    s.variance += (y[k] - mean) * (y[k] - mean);
    if (k + 1 < y.size()) lag += (y[k] - mean) * (y[k + 1] - mean);
  }
  for (size_t b = 0; b + block <= y.size(); b += block, blocks += 1.0) {
    double m = 0.0;
    for (size_t k = b; k < b + block; ++k) m += y[k];
    m = m / static_cast<double>(block) - mean;
    s.block_mean_variance += m * m;
  }
  s.lag1 = lag / s.variance;
  s.variance /= static_cast<double>(y.size());
  s.block_mean_variance /= blocks;
  return s;
}
}  // namespace

// GIVEN white noise of 0.6 deg/s through each chip's digital low-pass filter (a 20 Hz first
// order, as a DLPF setting; a Bartlett window of 2 x 4 taps, as the ADIS1640x average) WHEN
// simulated for 3 h THEN the samples are the filter's closed form: first order, an AR(1) of
// lag-1 correlation a = exp(-2 pi 20 Hz dt) with (1 - a) / (1 + a) of the variance; Bartlett,
// lag-1 correlation 1 - 1.5 / (T^2 + 0.5) with (2 T^2 + 1) / (3 T^3) of it; and both leave the
// variance of 1 s means, the ARW, as it was. Tolerances: 4 standard errors of each estimate
// over 1.08 M samples (lag-1 0.004, variance 1 %, 10,800 block means 5.5 %).
TEST(Simulator, ChipLowPassFiltersShapeTheNoiseAsTheirClosedForm) {
  SimulationSpec white = basic(1);
  white.duration_s = 3 * 3600.0;
  ArraySimulator plain_sim(white);
  const SampleShape plain = shape_of(run_axis(plain_sim, 0), 100);
  const double a = std::exp(-2.0 * std::numbers::pi * 20.0 * 0.01);
  struct Case {
    LowPassSpec filter;
    double lag1, variance_ratio;
  };
  const Case cases[] = {{{LowPassSpec::Kind::kFirstOrder, 20.0, 0}, a, (1.0 - a) / (1.0 + a)},
                        {{LowPassSpec::Kind::kBartlett, 0.0, 4}, 1.0 - 1.5 / 16.5, 33.0 / 192.0}};
  for (const Case& c : cases) {
    SimulationSpec s = white;
    s.lowpass = c.filter;
    ArraySimulator sim(s);
    const SampleShape shaped = shape_of(run_axis(sim, 0), 100);
    EXPECT_NEAR(shaped.lag1, c.lag1, 0.004) << static_cast<int>(c.filter.kind);
    EXPECT_NEAR(shaped.variance / plain.variance, c.variance_ratio, 0.01 * c.variance_ratio);
    EXPECT_NEAR(shaped.block_mean_variance / plain.block_mean_variance, 1.0, 0.055);
    double sum = 0.0;
    for (double h : c.filter.impulse_response(0.01)) sum += h;
    EXPECT_NEAR(sum, 1.0, 1e-9);  // DC gain 1
  }
  SimulationSpec bad = white;
  bad.lowpass = {LowPassSpec::Kind::kFirstOrder, 0.0, 0};
  EXPECT_NE(validate(bad).find("lowpass.cutoff_hz"), std::string::npos);
  bad.lowpass = {LowPassSpec::Kind::kBartlett, 0.0, 0};
  EXPECT_NE(validate(bad).find("lowpass.taps"), std::string::npos);
}
