#include <gtest/gtest.h>
#include <unistd.h>

#include <cmath>
#include <filesystem>
#include <string>

#include "gyrofuse/base/error.hpp"
#include "gyrofuse/core/fusion.hpp"
#include "gyrofuse/core/identify.hpp"
#include "gyrofuse/core/simulator.hpp"
#include "gyrofuse/pipeline/decode_export.hpp"
#include "gyrofuse/pipeline/inputs.hpp"
#include "model_data.hpp"

using namespace gyrofuse;

namespace {
core::SimulationSpec identifiable_spec() {
  core::SimulationSpec s;
  s.rate_hz = 10.0;
  s.duration_s = 4 * 3600.0;
  s.seed = 99;
  s.rho_white = 0.2;
  s.rho_bias = 0.3;
  s.bias_corr_time_min_s = 1.0;
  s.bias_corr_time_max_s = 100.0;
  for (double arw : {0.3, 0.35, 0.4, 0.32}) {
    core::GyroNoiseSpec g;
    g.arw_deg_per_sqrt_h.fill(arw);
    g.bias_instability_deg_per_h.fill(20.0);
    s.gyros.push_back(g);
  }
  return s;
}

struct Capture {
  std::vector<std::vector<double>> axes;  // [axis][k * N + i]
  std::vector<double> truth_x;
};

Capture simulate(const core::SimulationSpec& spec) {
  core::ArraySimulator sim(spec);
  const int n = sim.gyro_count();
  Capture c;
  c.axes.resize(3);
  std::vector<double> m(static_cast<size_t>(3 * n));
  std::array<double, 3> tr{};
  double t = 0;
  while (sim.next(t, tr, m)) {
    for (int a = 0; a < 3; ++a)
      for (int i = 0; i < n; ++i) c.axes[static_cast<size_t>(a)].push_back(m[static_cast<size_t>(a * n + i)]);
    c.truth_x.push_back(tr[0]);
  }
  return c;
}
}  // namespace

// GIVEN a simulated static capture of a known array WHEN its model is identified THEN fusing
// with the identified model is within 5 % of fusing with the true model.
TEST(Identify, RoundTripThroughFusion) {
  const core::SimulationSpec spec = identifiable_spec();
  const Capture cap = simulate(spec);
  const core::IdentifiedModel id = core::identify_model(cap.axes, 4, 0.1, {});
  const core::ArrayModel truth = core::ArraySimulator(spec).true_model().axis[core::kAxisX];
  for (size_t i = 0; i < 4; ++i) EXPECT_NEAR(id.model.axis[0].sigma_dps[i] / truth.sigma_dps[i], 1.0, 0.02) << i;
  EXPECT_NEAR(id.model.axis[0].rho_white, 0.2, 0.02);
  for (core::Method method : {core::Method::kBlue, core::Method::kKfSequential, core::Method::kKfDynamic}) {
    const core::FuserFactory with_truth(truth, {method, false});
    const core::FuserFactory with_id(id.model.axis[core::kAxisX], {method, false});
    const double e_truth = test::rms(core::fuse_axis(with_truth, core::Arith::kDouble, cap.axes[0]).rate_dps, cap.truth_x, 1000);
    const double e_id = test::rms(core::fuse_axis(with_id, core::Arith::kDouble, cap.axes[0]).rate_dps, cap.truth_x, 1000);
    EXPECT_LT(e_id, 1.05 * e_truth) << core::method_name(method);
  }
}

// GIVEN a static capture too short for the Allan floor (white noise this strong meets the
// 20 deg/h floor near tau = 180 s, and the capture is 200 s) WHEN it is identified THEN the white
// noise is read, within its stated uncertainty, and the bias drift is an upper bound that holds,
// marked as a bound; only a capture too short for the white noise is refused, with what it needs.
TEST(Identify, AShortCaptureGivesTheWhiteNoiseAndABoundOnTheBiasDrift) {
  core::SimulationSpec spec = identifiable_spec();
  spec.duration_s = 200.0;
  spec.bias_corr_time_max_s = 3000.0;  // a floor from about 200 s to 3000 s
  for (auto& g : spec.gyros) g.arw_deg_per_sqrt_h.fill(3.0);
  const core::ArrayModel truth = core::ArraySimulator(spec).true_model().axis[core::kAxisX];
  const core::IdentifiedModel id = core::identify_model(simulate(spec).axes, 4, 0.1, {});
  // The bound is on the random walk identify matches to the floor: what the same board's 12 h
  // capture, which shows the floor, gives.
  core::SimulationSpec long_spec = spec;
  long_spec.duration_s = 12 * 3600.0;
  const core::IdentifiedModel floor_read = core::identify_model(simulate(long_spec).axes, 4, 0.1, {});
  for (size_t i = 0; i < 4; ++i) {
    // 3 stated sigmas: four gyros, one fixed seed, no room for a 5 % outlier to flake.
    EXPECT_NEAR(id.model.axis[0].sigma_dps[i], truth.sigma_dps[i], 3.0 * id.uncertainty[0].sigma_dps[i]) << i;
    EXPECT_TRUE(id.uncertainty[0].q_bias_is_upper_bound[i]) << i;
    EXPECT_EQ(id.uncertainty[0].q_bias_dps2[i], 0.0) << i;
    ASSERT_FALSE(floor_read.uncertainty[0].q_bias_is_upper_bound[i]) << i;
    EXPECT_GE(id.model.axis[0].q_bias_dps2[i], floor_read.model.axis[0].q_bias_dps2[i]) << i;
  }
  EXPECT_NEAR(id.model.axis[0].rho_white, 0.2, 0.1);
  spec.duration_s = 20.0;  // 200 samples at 10 Hz
  try {
    (void)core::identify_model(simulate(spec).axes, 4, 0.1, {});
    FAIL() << "expected a refusal";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("needs at least 1000 samples (100 s at this rate)"), std::string::npos) << e.what();
  }
}

// A slowly moving bias must not inflate the white-noise covariance from first differences.
TEST(Identify, FirstDifferencesIgnoreASlowBias) {
  core::NormalSource normal(3);
  const size_t n = 100000;
  std::vector<double> y(2 * n), ramped;
  for (size_t k = 0; k < n; ++k) {
    const double common = normal.next();
    y[2 * k] = 0.6 * (0.8 * common + 0.6 * normal.next());
    y[2 * k + 1] = 0.5 * (0.8 * common + 0.6 * normal.next());
  }
  ramped = y;
  for (size_t k = 0; k < n; ++k) ramped[2 * k] += 5.0 * std::sin(2e-4 * static_cast<double>(k));
  const core::WhiteNoiseStats a = core::white_noise_statistics(y, 2);
  const core::WhiteNoiseStats b = core::white_noise_statistics(ramped, 2);
  EXPECT_NEAR(a.covariance_dps2(0, 0), 0.36, 0.36 * 0.02);
  EXPECT_NEAR(a.correlation(0, 1), 0.64, 0.01);
  EXPECT_NEAR(b.covariance_dps2(0, 0) / a.covariance_dps2(0, 0), 1.0, 1e-3);
  EXPECT_NEAR(b.correlation(0, 1), a.correlation(0, 1), 1e-3);
}

// GIVEN the golden capture WHEN identify reads it as a capture (int16 counts on the frames'
// grid, one axis or channel at a time) and as the CSV `decode` writes of it (its doubles on the
// grid through a disk temporary) THEN both give the same model: the values are the same doubles, so only the period (the
// frames' exact 10 ms against the median of the CSV's stamps, 1e-12 apart) and the last digits
// of sums taken over it may differ.
TEST(Identify, ACaptureAndItsDecodedCsvGiveTheSameModel) {
  const std::filesystem::path capture = std::filesystem::path(GYROFUSE_SOURCE_DIR) / "tests/golden/capture";
  const std::filesystem::path csv = std::filesystem::temp_directory_path() / ("gyrofuse_identify_golden_" + std::to_string(::getpid()) + ".csv");
  (void)pipeline::export_capture(capture, csv, {});
  const core::BoardModel from_capture = pipeline::identify_input(capture, {}, {}).model;
  const core::BoardModel from_csv = pipeline::identify_input(csv, {}, {}).model;
  std::filesystem::remove(csv);
  EXPECT_EQ(from_capture.dt_s(), 0.01);
  EXPECT_NEAR(from_csv.dt_s(), 0.01, 1e-12);
  for (int a = 0; a < 3; ++a) {
    const core::ArrayModel &m = from_capture.axis[static_cast<size_t>(a)], &c = from_csv.axis[static_cast<size_t>(a)];
    EXPECT_NEAR(m.rho_white, c.rho_white, 1e-12);
    EXPECT_NEAR(m.rho_bias, c.rho_bias, 1e-9);
    for (size_t i = 0; i < m.sigma_dps.size(); ++i) {
      EXPECT_NEAR(m.sigma_dps[i], c.sigma_dps[i], 1e-12 * c.sigma_dps[i]);
      EXPECT_NEAR(m.q_bias_dps2[i], c.q_bias_dps2[i], 1e-9 * c.q_bias_dps2[i]);
      EXPECT_NEAR(m.p0_bias_dps2[i], c.p0_bias_dps2[i], 1e-9 * c.p0_bias_dps2[i]);
    }
  }
}
