// Temperature: the thermal fit against simulated tests with known coefficients, the
// compensation against a constant-temperature array, the lag against apparent hysteresis, and
// the temperatures' way through decode, the CSV and model.json.
#include <gtest/gtest.h>
#include <unistd.h>

#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>

#include "emulated_capture.hpp"
#include "gyrofuse/core/allan.hpp"
#include "gyrofuse/core/simulator.hpp"
#include "gyrofuse/core/thermal.hpp"
#include "gyrofuse/formats/csv.hpp"
#include "gyrofuse/pipeline/decode_export.hpp"
#include "gyrofuse/pipeline/fuse_file.hpp"
#include "gyrofuse/base/error.hpp"
#include "gyrofuse/pipeline/inputs.hpp"
#include "gyrofuse/pipeline/sample_grid.hpp"
#include "gyrofuse/core/identify.hpp"
#include "gyrofuse/formats/model_json.hpp"

namespace fs = std::filesystem;
using namespace gyrofuse;

namespace {

fs::path scratch(const std::string& name) {
  const auto p = fs::temp_directory_path() / ("gyrofuse_thermal_" + std::to_string(::getpid()) + "_" + name);
  fs::remove_all(p);
  return p;
}

/// Three aligned L3G4200D-like gyros at 20 Hz (window means of a minute carry the same noise
/// as at 100 Hz: ARW 3.3 deg/sqrt(h), bias instability 9 deg/h) with the given thermal terms.
core::SimulationSpec thermal_array(const std::string& profile, double duration_s, std::uint64_t seed) {
  core::SimulationSpec s;
  s.rate_hz = 20.0;
  s.duration_s = duration_s;
  s.seed = seed;
  s.thermal = formats::parse_thermal_profile(profile);
  const double c1[3][3] = {{0.02, -0.015, 0.01}, {0.025, 0.005, 0.018}, {0.012, 0.022, -0.008}};
  const double c2[3][3] = {{1e-4, -5e-5, 2e-4}, {-1.5e-4, 0.0, 8e-5}, {5e-5, 1.2e-4, -1e-4}};
  for (int i = 0; i < 3; ++i) {
    core::GyroNoiseSpec g;
    g.arw_deg_per_sqrt_h.fill(3.3);
    g.bias_instability_deg_per_h.fill(8.94);
    for (int a = 0; a < 3; ++a) {
      g.thermal.bias_dps_per_c[static_cast<size_t>(a)] = c1[i][a];
      g.thermal.bias_dps_per_c2[static_cast<size_t>(a)] = c2[i][a];
    }
    g.thermal.lag_s = 60.0;
    s.gyros.push_back(g);
  }
  return s;
}

/// A run of the simulator as fit_thermal takes it: readings and board-axis rates [k * N + i].
struct SimRun {
  int gyros = 0;
  double dt_s = 0.0;
  std::vector<double> temps_c;
  std::array<std::vector<double>, 3> rates_dps;
  std::vector<std::uint8_t> rests;  ///< the board never moves
};
SimRun simulate(const core::SimulationSpec& spec) {
  core::ArraySimulator sim(spec);
  SimRun r;
  r.gyros = sim.gyro_count();
  r.dt_s = sim.dt_s();
  const size_t n = static_cast<size_t>(r.gyros);
  std::vector<double> measured(3 * n);
  std::array<double, 3> truth{};
  double t = 0.0;
  while (sim.next(t, truth, measured)) {
    for (size_t i = 0; i < n; ++i) {
      r.temps_c.push_back(sim.temperatures_c()[i]);
      for (size_t a = 0; a < 3; ++a) r.rates_dps[a].push_back(measured[a * n + i]);
    }
    r.rests.push_back(1);
  }
  return r;
}

core::ThermalFit fit(const SimRun& r, core::ThermalFitOptions options = {}) {
  return core::fit_thermal(r.temps_c, {r.rates_dps[0], r.rates_dps[1], r.rates_dps[2]}, r.rests, r.dt_s, r.gyros, options);
}

/// Mean of the gyros on board axis x, one value per sample.
std::vector<double> array_mean_x(const SimRun& r) {
  std::vector<double> out;
  const size_t n = static_cast<size_t>(r.gyros);
  for (size_t k = 0; k < r.rests.size(); ++k) {
    double s = 0.0;
    for (size_t i = 0; i < n; ++i) s += r.rates_dps[0][k * n + i];
    out.push_back(s / static_cast<double>(n));
  }
  return out;
}

}  // namespace

// GIVEN two thermal cycles from -20 to 60 degC at 4 degC/min (ramps up and down) of an array
// with known c1 and c2 (and c3 = 0) WHEN fitted THEN c1 and c2 fall within the fit's stated
// 2 sigma on at least 90 % of the channels (95 % expected; 101 and 100 of 108 measured), and
// the BIC picks the true degree 2 on most of them (103 of 108 measured).
TEST(Thermal, RampsUpAndDownRecoverTheCoefficientsWithinTheirStatedUncertainty) {
  int channels = 0, c1_within = 0, c2_within = 0, degree_two = 0;
  for (std::uint64_t seed = 1; seed <= 12; ++seed) {
    const core::SimulationSpec spec = thermal_array("cycle:-20:60:4:2", 4800.0, seed);
    const core::ThermalFit f = fit(simulate(spec));
    ASSERT_TRUE(f.warnings.empty()) << f.warnings.front();
    for (size_t i = 0; i < 3; ++i) {
      ASSERT_TRUE(f.gyro[i].fitted);
      for (size_t a = 0; a < 3; ++a) {
        const core::ThermalChannelFit& c = f.gyro[i].axis[a];
        const core::GyroThermalSpec& truth = spec.gyros[i].thermal;
        ++channels;
        c1_within += std::abs(c.coeff[1] - truth.bias_dps_per_c[a]) <= 2.0 * c.coeff_1sigma(1);
        c2_within += std::abs(c.coeff[2] - truth.bias_dps_per_c2[a]) <= 2.0 * c.coeff_1sigma(2) || truth.bias_dps_per_c2[a] == 0.0;
        degree_two += c.degree == 2 || (c.degree == 1 && truth.bias_dps_per_c2[a] == 0.0);
        EXPECT_LT(c.residual_rms_dps, 0.02) << "seed " << seed;  // window-mean noise is about 0.008 deg/s
      }
    }
  }
  EXPECT_GE(c1_within, channels * 9 / 10) << c1_within << " of " << channels;
  EXPECT_GE(c2_within, channels * 9 / 10) << c2_within << " of " << channels;
  EXPECT_GE(degree_two, channels * 3 / 4) << degree_two << " of " << channels;
}

// GIVEN a single ramp WHEN fitted THEN the coefficients are close, but the fit warns that a
// drift over time cannot be told from the slope, so that its 1-sigma is optimistic.
TEST(Thermal, ASingleRampIsFittedWithAWarning) {
  const core::SimulationSpec spec = thermal_array("ramp:-20:60:2", 2700.0, 1);
  const core::ThermalFit f = fit(simulate(spec));
  ASSERT_EQ(f.warnings.size(), 3u);
  EXPECT_NE(f.warnings[0].find("moves one way only"), std::string::npos) << f.warnings[0];
  for (size_t i = 0; i < 3; ++i)
    for (size_t a = 0; a < 3; ++a) {
      const double c1 = spec.gyros[i].thermal.bias_dps_per_c[a];
      EXPECT_NEAR(f.gyro[i].axis[a].coeff[1], c1, 0.1 * std::abs(c1) + 3e-4);
    }
}

// GIVEN an array through three thermal cycles, and the same array (same seed, so the same
// noise) held at 25 degC WHEN the cycle is compensated with its own fit THEN its Allan
// deviation at every tau lies within the constant-temperature curve's confidence interval
// widened by its own, while uncompensated it is far above it beyond 100 s.
TEST(Thermal, CompensationBringsTheAllanDeviationBackToAConstantTemperature) {
  const SimRun cycle = simulate(thermal_array("cycle:-10:50:3:3", 7200.0, 7));
  const SimRun still = simulate(thermal_array("soak:25", 7200.0, 7));
  const core::AllanCurve before = core::overlapping_adev(array_mean_x(cycle), cycle.dt_s);
  SimRun compensated = cycle;
  core::compensate_thermal(fit(cycle).model, compensated.temps_c,
                           {compensated.rates_dps[0], compensated.rates_dps[1], compensated.rates_dps[2]}, cycle.dt_s, 3);
  const core::AllanCurve after = core::overlapping_adev(array_mean_x(compensated), cycle.dt_s);
  const core::AllanCurve constant = core::overlapping_adev(array_mean_x(still), still.dt_s);
  ASSERT_EQ(after.points.size(), constant.points.size());
  for (size_t p = 0; p < constant.points.size(); ++p) {
    const auto& c = constant.points[p];
    const auto& a = after.points[p];
    EXPECT_TRUE(a.ci_lo <= c.ci_hi && c.ci_lo <= a.ci_hi) << "tau " << c.tau_s << ": " << a.adev << " vs " << c.adev;
    if (c.tau_s >= 100.0) {
      EXPECT_GT(before.points[p].adev, 3.0 * c.ci_hi) << "tau " << c.tau_s;
    }
  }
}

// GIVEN sense elements that lag their chip's temperature sensor by 120 s, and no hysteresis
// WHEN the fit ignores the lag THEN rising and falling temperatures disagree far beyond the
// fit's uncertainty; WHEN it estimates the lag (the default) THEN the hysteresis goes (below
// 3 sigma, or a tenth of what the ignored lag showed) and the lag found is near 120 s. A true hysteresis of 0.05 deg/s, with the lag given, is recovered
// within 2 sigma.
TEST(Thermal, ALagIgnoredShowsAsHysteresisAndModelledMakesItGo) {
  core::SimulationSpec lagging = thermal_array("cycle:-10:50:2:2", 7200.0, 3);
  for (auto& g : lagging.gyros) g.thermal.element_lag_s = 120.0;
  const SimRun run = simulate(lagging);
  core::ThermalFitOptions ignored;
  ignored.lag_s = 0.0;
  const core::ThermalFit without = fit(run, ignored), with = fit(run);
  for (size_t i = 0; i < 3; ++i) {
    EXPECT_NEAR(with.gyro[i].lag_s, 120.0, 30.0) << "gyro " << i + 1;
    for (size_t a = 0; a < 3; ++a) {
      const core::ThermalChannelFit &w = without.gyro[i].axis[a], &m = with.gyro[i].axis[a];
      EXPECT_GT(std::abs(w.hysteresis_dps), 3.0 * w.hysteresis_1sigma_dps) << "gyro " << i + 1 << " axis " << a;
      // What is left comes from the lag's own error (about 2 s here), which the 1-sigma omits.
      EXPECT_LT(std::abs(m.hysteresis_dps), std::max(3.0 * m.hysteresis_1sigma_dps, 0.1 * std::abs(w.hysteresis_dps)))
          << "gyro " << i + 1 << " axis " << a;
    }
  }
  EXPECT_FALSE(without.warnings.empty());

  core::SimulationSpec hysteretic = thermal_array("cycle:-10:50:2:2", 7200.0, 4);
  for (auto& g : hysteretic.gyros) g.thermal.hysteresis_dps.fill(0.05);
  // A lag and a hysteresis both part rising from falling; only the axes' different slopes tell
  // them apart, so with a true hysteresis the lag is given (docs/thermal.md).
  const core::ThermalFit h = fit(simulate(hysteretic), ignored);
  for (const auto& g : h.gyro)
    for (const auto& c : g.axis) EXPECT_NEAR(c.hysteresis_dps, 0.05, 2.0 * c.hysteresis_1sigma_dps);
}

// GIVEN a board held within 2 degC WHEN fitted THEN nothing is fitted and the warning says why.
TEST(Thermal, ARangeTooSmallToFitIsAWarningNotAFit) {
  const core::ThermalFit f = fit(simulate(thermal_array("ramp:24:26:1", 1200.0, 1)));
  for (const auto& g : f.gyro) EXPECT_FALSE(g.fitted);
  ASSERT_EQ(f.warnings.size(), 3u);
  EXPECT_NE(f.warnings[0].find("a thermal fit needs 5 degC"), std::string::npos) << f.warnings[0];
  for (const auto& axis : f.model.coeff)
    for (const auto& c : axis) EXPECT_EQ(c, (std::array<double, 3>{}));
}

TEST(Thermal, ProfilesFollowTheirProgrammes) {
  const core::ThermalProfile ramp = formats::parse_thermal_profile("ramp:-20:60:1");
  EXPECT_DOUBLE_EQ(ramp.temperature_c(0.0), -20.0);
  EXPECT_DOUBLE_EQ(ramp.temperature_c(600.0), -10.0);   // 10 min at 1 degC/min
  EXPECT_DOUBLE_EQ(ramp.temperature_c(99999.0), 60.0);  // then held
  const core::ThermalProfile cycle = formats::parse_thermal_profile("cycle:-20:60:1:3");
  EXPECT_DOUBLE_EQ(cycle.temperature_c(4800.0), 60.0);  // the top after one 80 min leg
  EXPECT_DOUBLE_EQ(cycle.temperature_c(9600.0 + 2400.0), 20.0);
  EXPECT_DOUBLE_EQ(cycle.temperature_c(3 * 9600.0 + 10.0), -20.0);  // held after 3 round trips
  const fs::path csv = scratch("profile.csv");
  std::ofstream(csv) << "t_s,temp_c\n0,10\n100,30\n";
  EXPECT_DOUBLE_EQ(formats::parse_thermal_profile(csv.string()).temperature_c(25.0), 15.0);
  for (const char* bad : {"ramp:1:2", "cycle:0:10:1:0", "soak:abc", "ramp:0:10:-1", "cycle:0:10:1:2.5", "soak:500"}) {
    try {
      (void)formats::parse_thermal_profile(bad);
      ADD_FAILURE() << bad << " was accepted";
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find(bad), std::string::npos) << e.what();
    }
  }
}

// GIVEN a board through a ramp WHEN its capture is decoded THEN every row carries its frame's
// temperatures, in 0.01 degC steps, rising with the ramp; the generic CSV reads them back.
TEST(Thermal, DecodeAndTheCsvCarryTheTemperatures) {
  emulator::EmulatorOptions board = test::preset_board("l3g4200d-array", 60);
  board.spec.thermal = formats::parse_thermal_profile("ramp:10:30:10");
  const fs::path capture = scratch("capture"), csv = capture / "decoded.csv";
  test::write_emulated_capture(capture, board);
  (void)pipeline::export_capture(capture, csv, {});
  const GyroTable table = formats::read_gyro_csv(csv);
  ASSERT_TRUE(table.has_temperature);
  ASSERT_EQ(table.temperature_c.size(), table.samples() * 6);
  const link::DecodedCapture decoded = link::decode_capture(capture);
  EXPECT_EQ(table.temperature_c, decoded.table.temperature_c);
  for (size_t k = 0; k < table.samples(); ++k)
    for (size_t i = 0; i < 6; ++i) {
      const double t = table.temperature_c[k * 6 + i];
      EXPECT_EQ(t, std::round(t * 100.0) / 100.0);
      if (k % 100 != 0) {
        EXPECT_EQ(t, table.temperature_c[(k - 1) * 6 + i]);  // one reading per frame
      }
    }
  EXPECT_NEAR(table.temperature_c.front(), 10.0, 0.2);
  // 10 degC/min for a minute reaches 20 degC; a chip 60 s behind, warming 2 degC, is near 15.
  EXPECT_GT(table.temperature_c.back(), 13.0);
}

TEST(Thermal, TheCsvTakesTemperaturesBeforeOrAfterTheOnboardColumns) {
  const fs::path a = scratch("a.csv"), b = scratch("b.csv"), bad = scratch("bad.csv");
  std::ofstream(a) << "t_s,g1,g2,temp_c_1,temp_c_2,onboard_x,onboard_y,onboard_z\n0,1,2,20.5,21,,,\n0.01,1,2,20.5,,0.1,0.2,0.3\n";
  std::ofstream(b) << "t_s,g1,g2,onboard_x,onboard_y,onboard_z,temp_c_1,temp_c_2\n0,1,2,,,,20.5,21\n0.01,1,2,0.1,0.2,0.3,20.5,\n";
  for (const fs::path& p : {a, b}) {
    const GyroTable t = formats::read_gyro_csv(p);
    ASSERT_TRUE(t.has_temperature && t.has_onboard) << p;
    EXPECT_EQ(t.temperature_c[0], 20.5);
    EXPECT_EQ(t.temperature_c[1], 21.0);
    EXPECT_TRUE(std::isnan(t.temperature_c[3]));
    EXPECT_EQ(t.onboard_dps[5], 0.3);
  }
  std::ofstream(bad) << "t_s,g1,g2,temp_c_1,temp_c_3\n0,1,2,3,4\n";
  try {
    (void)formats::read_gyro_csv(bad);
    ADD_FAILURE() << "temp_c_3 for gyro 2 was accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find(":1: column 5 must be temp_c_2"), std::string::npos) << e.what();
  }
}

// GIVEN a model with per-axis thermal coefficients WHEN written and read THEN it is the same;
// a thermal key with the wrong number of gyros is an error naming the key and the axis.
TEST(Thermal, ModelJsonRoundTripsTheThermalKeysAndNamesAWrongLength) {
  core::BoardModel m = core::ArraySimulator(thermal_array("ramp:0:40:2", 60.0, 1)).true_model();
  m.thermal.lag_s = {0.0, 30.0, 45.5};
  m.thermal.coeff[2][1][2] = 1e-6;  // a cubic term on one axis
  const fs::path p = scratch("model.json");
  formats::write_model(p, m, "test");
  EXPECT_EQ(formats::read_model(p).thermal, m.thermal);
  nlohmann::json j = nlohmann::json::parse(std::ifstream(p));
  j["thermal"]["bias_dps_per_c"] = {{"x", {0.01, 0.02, 0.03}}, {"y", {0.01, 0.02}}, {"z", {0.01, 0.02, 0.03}}};
  std::ofstream(p) << j.dump();
  try {
    (void)formats::read_model(p);
    ADD_FAILURE() << "a thermal key of 2 gyros for 3 was accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("'thermal': 'bias_dps_per_c'.y must list 3 gyros"), std::string::npos) << e.what();
  }
}

// GIVEN an array with a chip on the underside (mounting -y-x-z) through two cycles WHEN
// identified with its mounting and --thermal THEN model.json's thermal coefficients are in the
// board frame: the underside chip's board x is its -y, as the true model says.
TEST(Thermal, IdentifyWritesBoardFrameCoefficientsForAnUndersideChip) {
  core::SimulationSpec spec = thermal_array("cycle:-20:60:4:2", 4800.0, 2);
  spec.gyros[2].mounting = *core::parse_mounting("-y-x-z");
  const fs::path csv = scratch("underside.csv");
  (void)pipeline::write_simulation(spec, {csv, {}, {}, "test", {}});
  const core::BoardModel truth = core::ArraySimulator(spec).true_model();
  core::IdentifyOptions options;
  options.mounting = truth.mounting;
  const core::ThermalFitOptions thermal;
  const core::IdentifiedModel id = pipeline::identify_input(csv, {}, options, &thermal);
  ASSERT_TRUE(id.thermal_fit);
  for (size_t a = 0; a < 3; ++a)
    for (size_t i = 0; i < 3; ++i) {
      const double c1 = truth.thermal.coeff[a][i][0];
      EXPECT_NEAR(id.model.thermal.coeff[a][i][0], c1, 0.05 * std::abs(c1) + 3e-4) << "axis " << a << " gyro " << i + 1;
    }
  EXPECT_EQ(truth.thermal.coeff[0][2][0], -spec.gyros[2].thermal.bias_dps_per_c[1]);  // board x reads chip -y
}

// GIVEN the same thermal cycle as three-axis and as single-axis gyros (the x columns alone, a
// shape the CSV format documents) WHEN identified with --thermal THEN the single-axis fit lands
// on axis x with the three-axis fit's coefficients, its compensated residual within 2x of the
// three-axis one, and fuse compensates the single-axis input with it.
TEST(Thermal, SingleAxisGyrosAreFittedAndCompensatedLikeThreeAxisOnes) {
  const core::SimulationSpec spec = thermal_array("cycle:-20:60:4:2", 4800.0, 3);
  const fs::path csv3 = scratch("three_axis.csv"), csv1 = scratch("single_axis.csv");
  (void)pipeline::write_simulation(spec, {csv3, {}, {}, "test", {}});
  const GyroTable t = formats::read_gyro_csv(csv3);
  {
    std::vector<std::string> header = {"t_s"};
    for (int i = 0; i < t.gyros; ++i) header.push_back("g" + std::to_string(i + 1));
    for (int i = 0; i < t.gyros; ++i) header.push_back("temp_c_" + std::to_string(i + 1));
    formats::CsvWriter out(csv1, header);
    std::vector<double> row(1 + 2 * static_cast<std::size_t>(t.gyros));
    for (std::size_t k = 0; k < t.samples(); ++k) {
      row[0] = t.t_s[k];
      for (std::size_t i = 0; i < static_cast<std::size_t>(t.gyros); ++i) {
        row[1 + i] = t.rate_dps[k * 3 * static_cast<std::size_t>(t.gyros) + i];  // axis x of gyro i
        row[1 + static_cast<std::size_t>(t.gyros) + i] = t.temperature_c[k * static_cast<std::size_t>(t.gyros) + i];
      }
      out.row(row);
    }
    out.close();
  }
  const core::ThermalFitOptions thermal;
  const core::IdentifiedModel three = pipeline::identify_input(csv3, {}, {}, &thermal);
  const core::IdentifiedModel one = pipeline::identify_input(csv1, {}, {}, &thermal);
  ASSERT_TRUE(one.thermal_fit && three.thermal_fit);
  EXPECT_EQ(one.thermal_fit->axes, 1);
  for (std::size_t i = 0; i < 3; ++i) {
    const core::ThermalChannelFit &x1 = one.thermal_fit->gyro[i].axis[0], &x3 = three.thermal_fit->gyro[i].axis[0];
    ASSERT_TRUE(one.thermal_fit->gyro[i].fitted) << i;
    EXPECT_NEAR(x1.coeff[1], x3.coeff[1], 3.0 * x3.coeff_1sigma(1) + 1e-4) << "gyro " << i + 1;
    EXPECT_LT(x1.residual_rms_dps, 2.0 * x3.residual_rms_dps) << "gyro " << i + 1;
  }
  const fs::path model = scratch("single_axis_model.json"), fused = scratch("single_axis_fused.csv");
  formats::write_model(model, one.model, "test");
  const pipeline::FuseFileResult r = pipeline::fuse_input(csv1, model, {core::Method::kBlue, false}, core::Arith::kDouble, fused);
  EXPECT_EQ(r.rows, t.samples());
}

namespace {

/// A thermal cycle through rests and turns about each axis, with a telemetry gap of 100 s.
GyroTable thermal_positions_table() {
  core::SimulationSpec spec = thermal_array("cycle:-20:60:4:2", 4800.0, 5);
  core::MotionSegment positions;
  positions.kind = core::MotionKind::kPositions;
  positions.poses = 16;
  positions.dwell_s = 280.0;
  positions.turn_s = 20.0;
  positions.axes_mask = 7;
  spec.motion = {positions};
  const fs::path csv = scratch("passes.csv");
  (void)pipeline::write_simulation(spec, {csv, {}, {}, "test", {}});
  GyroTable t = formats::read_gyro_csv(csv);
  const std::ptrdiff_t n = t.gyros, gap = 2000, at = 40000;
  t.t_s.erase(t.t_s.begin() + at, t.t_s.begin() + at + gap);
  t.rate_dps.erase(t.rate_dps.begin() + at * 3 * n, t.rate_dps.begin() + (at + gap) * 3 * n);
  t.temperature_c.erase(t.temperature_c.begin() + at * n, t.temperature_c.begin() + (at + gap) * n);
  return t;
}

/// Per sample, whether the board rests on every axis, from the axes in memory ([a][k * N + i]):
/// each axis's array mean inside one of its find_static_segments (the in-memory reference of
/// core::rests_of_all_axes).
std::vector<std::uint8_t> rest_flags(const std::vector<std::vector<double>>& axes, int gyros, double dt_s) {
  const auto n = static_cast<std::size_t>(gyros);
  const std::size_t samples = axes.front().size() / n;
  std::vector<std::uint8_t> rest(samples, 1);
  std::vector<double> mean(samples);
  for (const std::vector<double>& axis : axes) {
    for (std::size_t k = 0; k < samples; ++k) {
      double sum = 0.0;
      for (std::size_t i = 0; i < n; ++i) sum += axis[k * n + i];
      mean[k] = sum / static_cast<double>(n);
    }
    std::vector<std::uint8_t> axis_rest(samples, 0);
    for (const core::StaticSegment& s : core::find_static_segments(mean, dt_s))
      std::fill(axis_rest.begin() + static_cast<std::ptrdiff_t>(s.first), axis_rest.begin() + static_cast<std::ptrdiff_t>(s.last), 1);
    for (std::size_t k = 0; k < samples; ++k) rest[k] &= axis_rest[k];
  }
  return rest;
}

/// A grid's temperatures, [slot * N + i], read a gyro at a time.
std::vector<double> grid_temperatures(const pipeline::SampleGrid& g) {
  const auto n = static_cast<std::size_t>(g.gyros());
  std::vector<double> out(g.slots() * n), gyro;
  for (std::size_t i = 0; i < n; ++i) {
    g.temperatures_c(static_cast<int>(i), 0, g.slots(), gyro);
    for (std::size_t s = 0; s < g.slots(); ++s) out[s * n + i] = gyro[s];
  }
  return out;
}

}  // namespace

// GIVEN a thermal cycle through rests and turns with a telemetry gap, on a SampleGrid WHEN it is
// fitted in passes (its ThermalSamples and the rests of its StaticSamples) THEN the rests are
// exactly the samples rest_flags marks in memory, the fit is the in-memory fit of the
// grid's samples to the bit, and once the grid compensates with it every reading equals
// compensate_thermal's of the samples in memory, bit for bit.
TEST(Thermal, AGridIsFittedAndCompensatedInPassesAsItsSamplesInMemory) {
  pipeline::SampleGrid g = pipeline::SampleGrid::from_table(thermal_positions_table(), 0.05);
  ASSERT_EQ(g.samples() + 2000, g.slots());
  std::vector<std::vector<double>> axes;
  for (int a = 0; a < 3; ++a) axes.push_back(g.axis_samples(a));
  const std::vector<double> temps = grid_temperatures(g);
  const std::vector<std::uint8_t> flags = rest_flags(axes, g.gyros(), g.dt_s());
  const std::vector<core::StaticSegment> rests = core::rests_of_all_axes(g.static_samples(), g.dt_s());
  ASSERT_GT(rests.size(), 10u);  // the 16 poses, less those the gap or a slow bias step splits or drops
  std::vector<std::uint8_t> covered(g.slots(), 0);
  for (const core::StaticSegment& r : rests) std::fill(covered.begin() + static_cast<std::ptrdiff_t>(r.first), covered.begin() + static_cast<std::ptrdiff_t>(r.last), 1);
  EXPECT_EQ(covered, flags);

  const core::ThermalFit in_memory = core::fit_thermal(temps, {axes[0], axes[1], axes[2]}, flags, g.dt_s(), g.gyros());
  const core::ThermalFit in_passes = core::fit_thermal(g.thermal_samples(), rests, g.dt_s());
  EXPECT_EQ(in_passes.model, in_memory.model);
  ASSERT_EQ(in_passes.gyro.size(), 3u);
  for (std::size_t i = 0; i < 3; ++i) {
    ASSERT_TRUE(in_passes.gyro[i].fitted) << "gyro " << i + 1;
    EXPECT_GT(in_passes.gyro[i].windows.size(), 50u);
    EXPECT_EQ(in_passes.gyro[i].windows.size(), in_memory.gyro[i].windows.size());
    for (std::size_t a = 0; a < 3; ++a) {
      EXPECT_EQ(in_passes.gyro[i].axis[a].coeff, in_memory.gyro[i].axis[a].coeff) << "gyro " << i + 1 << " axis " << a;
      EXPECT_EQ(in_passes.gyro[i].axis[a].hysteresis_1sigma_dps, in_memory.gyro[i].axis[a].hysteresis_1sigma_dps);
    }
  }

  const std::vector<std::vector<double>> raw = axes;
  core::compensate_thermal(in_memory.model, temps, {axes[0], axes[1], axes[2]}, g.dt_s(), g.gyros());
  g.set_thermal(in_passes.model);
  std::size_t differ = 0, changed = 0, finite = 0;
  for (std::size_t a = 0; a < 3; ++a) {
    const std::vector<double> compensated = g.axis_samples(static_cast<int>(a));
    ASSERT_EQ(compensated.size(), axes[a].size());
    for (std::size_t k = 0; k < compensated.size(); ++k) {
      if (std::isnan(axes[a][k])) {
        differ += !std::isnan(compensated[k]);
        continue;
      }
      ++finite;
      differ += std::memcmp(&axes[a][k], &compensated[k], sizeof(double)) != 0;
      changed += compensated[k] != raw[a][k];
    }
  }
  EXPECT_EQ(differ, 0u);
  EXPECT_GT(changed, finite * 9 / 10);  // the bias moves by up to 1 dps over the cycle

  // AND with a mounting as well, the block reads (rows, channels) equal the reading of each slot.
  g.set_mounting(std::vector<core::Mounting>(3, *core::parse_mounting("-y-x-z")));
  const std::size_t n = 3;
  std::vector<double> rows(g.slots() * n), channel;
  std::size_t blocks_differ = 0;
  const auto same = [](double a, double b) { return std::isnan(a) ? std::isnan(b) : std::memcmp(&a, &b, sizeof a) == 0; };
  for (int a = 0; a < 3; ++a) {
    g.read_rows(0, g.slots(), a, rows.data());
    for (int i = 0; i < 3; ++i) {
      g.channel_samples(a, i, 0, g.slots(), channel);
      for (std::size_t s = 0; s < g.slots(); ++s) {
        const double v = g.value_dps(s, a, i);
        blocks_differ += !same(v, rows[s * n + static_cast<std::size_t>(i)]) + !same(v, channel[s]);
      }
    }
  }
  EXPECT_EQ(blocks_differ, 0u);
}
