// The report's Calibration section and its spec limits, end to end through the command line: a
// rate-table run reported with its truth is calibrated and judged; a model that carries a
// calibration is reported without a truth; a relative calibration shows the gyros agreeing in
// motion; the scale's temperature coefficients are written and compensated by fuse.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>
#include <string>

#include "gyrofuse/base/tables.hpp"
#include "calibration_runs.hpp"
#include "gyrofuse/formats/csv.hpp"
#include "gyrofuse/pipeline/inputs.hpp"
#include "process.hpp"

namespace fs = std::filesystem;
using nlohmann::json;
using namespace gyrofuse;

namespace {

fs::path scratch(const std::string& name) {
  const fs::path dir = fs::temp_directory_path() / "gyrofuse_calibration_report";
  fs::create_directories(dir);
  return dir / name;
}

test::ShellResult gyrofuse_cli(const std::string& args) { return test::shell(std::string(GYROFUSE_EXE) + " " + args); }

json read_json(const fs::path& p) { return json::parse(std::ifstream(p)); }

std::string read_text(const fs::path& p) {
  std::ostringstream s;
  s << std::ifstream(p).rdbuf();
  return s.str();
}

/// A simulated rate-table run of the two-sided board (19 min), its truth and the true transfer
/// matrices, written once for the tests of this file.
struct TableFiles {
  fs::path csv = scratch("table.csv"), truth = scratch("truth.csv"), transfer = scratch("true_k.json"), model = scratch("true_model.json");
  TableFiles() {
    if (fs::exists(transfer)) return;
    const test::ShellResult r = gyrofuse_cli("simulate --preset two-sided-array --motion rate-steps --seed 14 --out " + csv.string() +
                                             " --truth " + truth.string() + " --model-out " + model.string() + " --calibration-out " +
                                             transfer.string());
    EXPECT_EQ(r.code, 0) << r.out;
  }
};
const TableFiles& table_files() {
  static const TableFiles files;
  return files;
}

/// A spec with the three rate-table limits at the given scale-factor limit.
fs::path rate_table_spec(const std::string& name, double scale_max_ppm) {
  const fs::path p = scratch(name);
  std::ofstream(p) << "name = \"rate table\"\n[limits.scale_factor_error_ppm]\nmax = " << scale_max_ppm
                   << "\n[limits.scale_factor_nonlinearity_ppm]\nmax = 2000\n[limits.misalignment_mrad]\nmax = 20\n";
  return p;
}

/// The true scale-factor error of a chip axis as the report names it ("+x", "-y" ...).
double true_scale_error_ppm(const json& transfer, std::size_t gyro, std::size_t chip_axis, const std::string& board_axis) {
  const std::size_t c = static_cast<std::size_t>(board_axis[1] - 'x');
  const double sign = board_axis[0] == '-' ? -1.0 : 1.0;
  return (sign * transfer["gyros"][gyro]["transfer"][chip_axis][c].get<double>() - 1.0) * 1e6;
}

}  // namespace

// GIVEN a rate-table run of a two-sided board with its truth WHEN reported against a spec with
// the rate-table limits THEN summary.json's calibration is the rate transfer fit (every scale
// factor within 100 ppm of the simulator's truth), the three metrics are the largest figures,
// each limit is checked and passes, and the page has the section and its residual figures; with
// a scale-factor limit of 100 ppm, the verdict fails on it.
TEST(CalibrationReport, ARateTableRunWithItsTruthIsCalibratedAndJudged) {
  const TableFiles& f = table_files();
  const fs::path out = scratch("report_pass");
  const test::ShellResult r = gyrofuse_cli("report " + f.csv.string() + " --truth " + f.truth.string() + " --out " + out.string() +
                                           " --spec " + rate_table_spec("pass.toml", 30000).string());
  ASSERT_EQ(r.code, 0) << r.out;
  const json s = read_json(out / "summary.json"), truth = read_json(f.transfer);
  const json& cal = s["calibration"];
  ASSERT_TRUE(cal["fitted"].get<bool>()) << cal.dump();
  EXPECT_EQ(cal["method"], "rate table (IEEE Std 952 rate transfer test)");
  EXPECT_EQ(cal["plateaus"], 42);
  double worst = 0.0;
  for (std::size_t i = 0; i < cal["gyros"].size(); ++i)
    for (std::size_t a = 0; a < 3; ++a) {
      const json& axis = cal["gyros"][i]["axes"][std::string("chip_") + "xyz"[a]];
      const double fitted = axis["scale_factor_error_ppm"].get<double>();
      EXPECT_NEAR(fitted, true_scale_error_ppm(truth, i, a, axis["board_axis"].get<std::string>()), 100.0) << "gyro " << i + 1 << " " << a;
      worst = std::max(worst, std::abs(fitted));
    }
  EXPECT_DOUBLE_EQ(s["metrics"]["scale_factor_error_ppm"]["value"].get<double>(), worst);
  EXPECT_EQ(s["metrics"]["misalignment_mrad"]["unit"], "mrad");
  int checked = 0;
  for (const json& c : s["verdict"]["checks"]) {
    const std::string m = c["metric"];
    if (m == "scale_factor_error_ppm" || m == "scale_factor_nonlinearity_ppm" || m == "misalignment_mrad") {
      EXPECT_TRUE(c["pass"].get<bool>()) << c.dump();
      ++checked;
    }
  }
  EXPECT_EQ(checked, 3);
  const std::string html = read_text(out / "index.html");
  EXPECT_NE(html.find("<h2>Calibration</h2>"), std::string::npos);
  for (const char* axis : {"x", "y", "z"}) EXPECT_NE(html.find(std::string("src=\"calibration_residual_") + axis + ".png\""), std::string::npos) << axis;

  const fs::path tight = scratch("report_fail");
  const test::ShellResult t = gyrofuse_cli("report " + f.csv.string() + " --truth " + f.truth.string() + " --out " + tight.string() +
                                           " --spec " + rate_table_spec("fail.toml", 100).string());
  EXPECT_EQ(t.code, 1) << t.out;
  const json ts = read_json(tight / "summary.json");
  EXPECT_EQ(ts["verdict"]["result"], "FAIL");
  EXPECT_NE(ts["verdict"]["reasons"].dump().find("scale_factor_error_ppm"), std::string::npos) << ts["verdict"].dump();
}

// GIVEN the shipped rate-table specs WHEN a static capture without a reference is judged by one
// THEN its calibration limits fail as not measured (the reason to ship them apart from the
// board specs); the board spec of the same part does not name them.
TEST(CalibrationReport, TheShippedRateTableSpecsNeedACalibration) {
  const fs::path data = scratch("static.csv"), out = scratch("report_static");
  ASSERT_EQ(gyrofuse_cli("simulate --preset l3g4200d-array --duration 60 --seed 3 --out " + data.string()).code, 0);
  const fs::path spec = fs::path(GYROFUSE_SOURCE_DIR) / "assets/specs/l3g4200d-rate-table.toml";
  const test::ShellResult r = gyrofuse_cli("report " + data.string() + " --out " + out.string() + " --spec " + spec.string());
  EXPECT_EQ(r.code, 1) << r.out;
  const json s = read_json(out / "summary.json");
  EXPECT_FALSE(s.contains("calibration"));
  EXPECT_NE(s["verdict"]["reasons"].dump().find("scale_factor_error_ppm"), std::string::npos) << s["verdict"].dump();
  EXPECT_EQ(read_text(fs::path(GYROFUSE_SOURCE_DIR) / "assets/specs/l3g4200d-board.toml").find("scale_factor"), std::string::npos);
  const fs::path mpu = fs::path(GYROFUSE_SOURCE_DIR) / "assets/specs/mpu3300-rate-table.toml";
  EXPECT_NE(gyrofuse_cli("report " + data.string() + " --out " + scratch("report_mpu").string() + " --spec " + mpu.string()).code, 3);
}

// GIVEN a model written by calibrate WHEN a capture without a truth is reported with it THEN
// the section is the model's calibration, figure for figure as calibrate wrote it.
TEST(CalibrationReport, AModelThatCarriesACalibrationIsReportedWithoutATruth) {
  const TableFiles& f = table_files();
  const fs::path model = scratch("calibrated.json"), data = scratch("static_two_sided.csv"), out = scratch("report_model");
  ASSERT_EQ(gyrofuse_cli("calibrate " + f.csv.string() + " --truth " + f.truth.string() + " --model " + f.model.string() + " --out " +
                         model.string())
                .code,
            0);
  ASSERT_EQ(gyrofuse_cli("simulate --preset two-sided-array --motion static --duration 60 --seed 5 --out " + data.string()).code, 0);
  const test::ShellResult r = gyrofuse_cli("report " + data.string() + " --model " + model.string() + " --out " + out.string());
  ASSERT_EQ(r.code, 0) << r.out;
  const json s = read_json(out / "summary.json"), written = read_json(model)["calibration"];
  EXPECT_EQ(s["calibration"]["source"], "the calibration of --model " + model.string());
  EXPECT_EQ(s["calibration"]["gyros"], written["gyros"]);
  EXPECT_TRUE(s["metrics"].contains("scale_factor_error_ppm"));
}

// GIVEN a two-sided board turned by hand about each axis (24 turns of 90 deg) and no reference
// WHEN calibrated with --relative and the same capture reported with that model THEN the gyros'
// disagreement in motion, over 1.5 times their noise floor (their disagreement at rest) through
// the nominal mounting (0.5-2 % scale errors at up to 70 deg/s), falls to within 1.1 times the
// floor; a sine about all axes at once cannot tell the axes apart and is refused, exit 3.
TEST(CalibrationReport, ARelativeCalibrationMakesTheGyrosAgreeInMotion) {
  const fs::path data = scratch("motion.csv"), model = scratch("true_motion_model.json"), rel = scratch("relative.json");
  const fs::path out = scratch("report_relative");
  ASSERT_EQ(gyrofuse_cli("simulate --preset two-sided-array --motion turns:90:24 --seed 8 --out " + data.string() + " --model-out " +
                         model.string())
                .code,
            0);
  const test::ShellResult c = gyrofuse_cli("calibrate " + data.string() + " --relative --model " + model.string() + " --out " + rel.string());
  ASSERT_EQ(c.code, 0) << c.out;
  ASSERT_EQ(read_json(rel)["calibration"]["method"], "relative to the array in motion");
  const test::ShellResult r = gyrofuse_cli("report " + data.string() + " --model " + rel.string() + " --out " + out.string());
  ASSERT_EQ(r.code, 0) << r.out;
  const json d = read_json(out / "summary.json")["calibration"]["disagreement_in_motion"];
  const double before = d["nominal_mounting"]["value"].get<double>(), after = d["model_mounting"]["value"].get<double>();
  const double floor = d["at_rest"]["value"].get<double>();
  EXPECT_GT(before, 1.5 * floor) << d.dump();
  EXPECT_LT(after, 1.1 * floor) << d.dump();
  EXPECT_EQ(gyrofuse_cli("calibrate " + data.string() + " --relative --truth " + scratch("none.csv").string() + " --out " + rel.string()).code, 2);
  const fs::path sine = scratch("sine_all_axes.csv");
  ASSERT_EQ(gyrofuse_cli("simulate --preset two-sided-array --motion sine --amplitude-dps 60 --frequency-hz 0.05 --axes xyz --duration 120 "
                         "--seed 8 --out " + sine.string()).code,
            0);
  const test::ShellResult bad = gyrofuse_cli("calibrate " + sine.string() + " --relative --model " + model.string() + " --out " + rel.string());
  EXPECT_EQ(bad.code, 3) << bad.out;
  EXPECT_NE(bad.out.find("nearly proportional"), std::string::npos) << bad.out;
}


// GIVEN a rate-table run at three soak temperatures (5, 25, 45 degC) WHEN calibrated THEN
// model.json carries each gyro axis's scale coefficient in ppm/degC; and a manoeuvre at 85 degC,
// 60 degC from T0, smoothed with that model comes closer to the truth than with the same model
// less those coefficients.
TEST(CalibrationReport, TheScalesTemperatureCoefficientsAreWrittenAndFuseCompensatesThem) {
  const fs::path data = scratch("soak_table.csv"), truth = scratch("soak_truth.csv"), base = scratch("soak_base.json"), cal = scratch("soak_cal.json");
  core::SimulationSpec spec = formats::read_simulation_spec(fs::path(GYROFUSE_SOURCE_DIR) / "assets/presets/two-sided-array.json");
  spec.seed = 17;
  test::three_soaks(spec);
  (void)pipeline::write_simulation(spec, {data, truth, base, "three soaks", {}});
  const test::ShellResult c = gyrofuse_cli("calibrate " + data.string() + " --truth " + truth.string() + " --model " + base.string() +
                                           " --out " + cal.string());
  ASSERT_EQ(c.code, 0) << c.out;
  EXPECT_NE(c.out.find("scale factor against temperature (ppm/degC, 1s), T0 = 25 degC"), std::string::npos) << c.out;
  json doc = read_json(cal);
  ASSERT_TRUE(doc["thermal"].contains("scale_ppm_per_c")) << doc["thermal"].dump();
  const fs::path without = scratch("soak_cal_without.json");
  doc["thermal"].erase("scale_ppm_per_c");
  std::ofstream(without) << doc.dump(2);
  const fs::path man = scratch("hot_man.csv"), man_truth = scratch("hot_man_truth.csv");
  ASSERT_EQ(gyrofuse_cli("simulate --preset two-sided-array --motion sine --amplitude-dps 200 --frequency-hz 0.2 --axes xyz --duration 300 "
                         "--thermal soak:85 --seed 19 --out " + man.string() + " --truth " + man_truth.string())
                .code,
            0);
  double err[2];
  for (int with = 0; with < 2; ++with) {
    const fs::path fused = scratch(with ? "hot_with.csv" : "hot_without.csv");
    const test::ShellResult f =
        gyrofuse_cli("fuse " + man.string() + " --method smoother --model " + (with ? cal : without).string() + " --out " + fused.string());
    ASSERT_EQ(f.code, 0) << f.out;
    err[with] = test::rms_error(fused, man_truth)[0];
  }
  EXPECT_LT(err[1], 0.9 * err[0]) << "with " << err[1] << " without " << err[0];
}

// GIVEN a calibrated model (general matrices as mountings) WHEN a manoeuvre with its truth is fused
// by `fuse --method blue` and reported THEN the report's BLUE dynamic RMS is the RMS of fuse's
// output against the truth over the same slots (after the filters' 10 s), to rounding: both
// apply the mounting the same way.
TEST(CalibrationReport, FuseAndReportApplyACalibratedMountingAlike) {
  const TableFiles& f = table_files();
  const fs::path model = scratch("alike.json"), man = scratch("alike_man.csv"), man_truth = scratch("alike_truth.csv");
  ASSERT_EQ(gyrofuse_cli("calibrate " + f.csv.string() + " --truth " + f.truth.string() + " --model " + f.model.string() + " --out " +
                         model.string())
                .code,
            0);
  ASSERT_EQ(gyrofuse_cli("simulate --preset two-sided-array --motion sine --amplitude-dps 100 --frequency-hz 0.2 --axes xyz "
                         "--duration 60 --seed 23 --out " + man.string() + " --truth " + man_truth.string())
                .code,
            0);
  const fs::path fused = scratch("alike_blue.csv"), out = scratch("alike_report");
  ASSERT_EQ(gyrofuse_cli("fuse " + man.string() + " --method blue --model " + model.string() + " --out " + fused.string()).code, 0);
  ASSERT_EQ(gyrofuse_cli("report " + man.string() + " --truth " + man_truth.string() + " --model " + model.string() + " --out " + out.string()).code, 0);
  const std::array<double, 3> rms = test::rms_error(fused, man_truth, static_cast<std::size_t>(std::ceil(10.0 * 62.5)));
  const double pooled = std::sqrt((rms[0] * rms[0] + rms[1] * rms[1] + rms[2] * rms[2]) / 3.0);  // the same rows on each axis
  double reported = NAN;
  const json summary = read_json(out / "summary.json");
  for (const json& m : summary["methods"])
    if (m["method"] == "blue") reported = m["dynamic_rms_error"]["value"].get<double>();
  EXPECT_NEAR(reported, pooled, 1e-9 * reported);
}

// GIVEN hand turns cut in the middle of the second turn WHEN calibrated from the turns THEN exit 3 naming
// the file and the time of the turn that never came to rest.
TEST(CalibrationReport, TurnsThatDoNotComeToRestAreExitThreeNamingTheFileAndTheTime) {
  const fs::path turns = scratch("turns.csv"), cut = scratch("turns_cut.csv");
  ASSERT_EQ(gyrofuse_cli("simulate --preset two-sided-array --motion turns:90:6 --seed 2 --out " + turns.string()).code, 0);
  {
    std::ifstream in(turns);
    std::ofstream out(cut);
    std::string line;
    for (std::size_t k = 0; std::getline(in, line) && k <= static_cast<std::size_t>((15.0 + 2.0 + 15.0 + 1.0) * 62.5); ++k) out << line << "\n";
  }
  const test::ShellResult r = gyrofuse_cli("calibrate " + cut.string() + " --turn-angle-deg 90 --out " + scratch("cut.json").string());
  EXPECT_EQ(r.code, 3) << r.out;
  EXPECT_NE(r.out.find(cut.string()), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("does not come to rest before the end"), std::string::npos) << r.out;
}
