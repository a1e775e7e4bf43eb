// Rate-transfer calibration (core/calibration.hpp) against the simulator's true transfer
// matrices: a two-sided board (chips on the underside, 0.5-2 % scale errors, up to 0.5 deg
// misalignment) on a simulated rate table.
#include <gtest/gtest.h>

#include <Eigen/LU>
#include <cmath>
#include <filesystem>
#include <map>
#include <utility>
#include <sstream>
#include <fstream>
#include <nlohmann/json.hpp>
#include <vector>

#include "gyrofuse/base/error.hpp"
#include "gyrofuse/core/calibration.hpp"
#include "gyrofuse/core/simulator.hpp"
#include "gyrofuse/formats/csv.hpp"
#include "gyrofuse/formats/model_json.hpp"
#include "calibration_runs.hpp"
#include "process.hpp"

using namespace gyrofuse;
using test::TableRun;
using test::simulate_table;
using test::calibrate;
using test::true_scale_error_ppm;
using test::true_misalignment_mrad;
using test::rms_error;


// GIVEN a two-sided board on a rate table about all three axes
// WHEN each gyro's transfer matrix is fitted against the table's rate
// THEN every scale factor is within 100 ppm and 3 stated sigma of the truth, every misalignment
// within 0.2 mrad, and the mounting written undoes the true transfer matrix.
TEST(Calibration, RateTableRecoversEveryScaleFactorAndMisalignmentOfATwoSidedBoard) {
  const TableRun run = simulate_table(11);
  const core::ArrayCalibration cal = calibrate(run);
  ASSERT_EQ(cal.gyro.size(), run.truth.size());
  EXPECT_EQ(cal.board_axis_turned, (std::array<bool, 3>{true, true, true}));
  EXPECT_EQ(cal.plateaus, 3 * 14);
  for (std::size_t i = 0; i < cal.gyro.size(); ++i)
    for (int a = 0; a < 3; ++a) {
      const core::ChipAxisCalibration& c = cal.gyro[i].axis[static_cast<std::size_t>(a)];
      ASSERT_TRUE(c.determined);
      const double truth = true_scale_error_ppm(run, i, c, a);
      EXPECT_NEAR(c.scale_factor_error_ppm, truth, 100.0) << "gyro " << i + 1 << " axis " << a;
      EXPECT_NEAR(c.scale_factor_error_ppm, truth, 3.0 * c.scale_factor_error_1sigma_ppm) << "gyro " << i + 1 << " axis " << a;
      for (std::size_t s = 0; s < 2; ++s)
        EXPECT_NEAR(c.misalignment_mrad[s], true_misalignment_mrad(run, i, c, a, s), 0.2) << "gyro " << i + 1 << " axis " << a;
    }
  for (std::size_t i = 0; i < cal.gyro.size(); ++i)
    EXPECT_LT((cal.gyro[i].mounting * run.truth[i] - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff(), 2e-4) << i;
}

/// Coverage of one kind of element: how often the truth lies within 2 stated sigma, and the RMS
/// of the errors in stated sigma.
struct Coverage {
  int within = 0, count = 0;
  double z2 = 0.0;
  void add(double estimate, double truth, double sigma) {
    const double z = (estimate - truth) / sigma;
    within += std::abs(z) <= 2.0;
    ++count;
    z2 += z * z;
  }
  [[nodiscard]] double fraction() const { return static_cast<double>(within) / count; }
  [[nodiscard]] double rms_z() const { return std::sqrt(z2 / count); }
};

// The stated 1 sigma means what it says: over 20 seeds, for each kind of element (scale factor,
// misalignment) at least 17 of 20 lie within 2 sigma of the truth (95 % expected), and the
// errors measured in stated sigma have an RMS within 0.75-1.25 (so the sigma is not merely
// generous: 960 misalignments and 480 scale factors, correlated within a seed).
/// Every scale factor and misalignment of twenty calibrations against their truths: at least 17
/// of 20 within 2 sigma, and an RMS of the errors in sigma within 0.75-1.25.
template <typename Calibrate>
void expect_coverage_over_twenty_seeds(std::uint64_t first_seed, const Calibrate& calibrate_seed) {
  Coverage scale, tilt;
  for (std::uint64_t seed = first_seed; seed < first_seed + 20; ++seed) {
    const auto [run, cal] = calibrate_seed(seed);
    for (std::size_t i = 0; i < cal.gyro.size(); ++i)
      for (int a = 0; a < 3; ++a) {
        const core::ChipAxisCalibration& c = cal.gyro[i].axis[static_cast<std::size_t>(a)];
        scale.add(c.scale_factor_error_ppm, true_scale_error_ppm(run, i, c, a), c.scale_factor_error_1sigma_ppm);
        for (std::size_t s = 0; s < 2; ++s)
          tilt.add(c.misalignment_mrad[s], true_misalignment_mrad(run, i, c, a, s), c.misalignment_1sigma_mrad[s]);
      }
  }
  EXPECT_GE(scale.fraction(), 17.0 / 20.0) << scale.within << " of " << scale.count;
  EXPECT_GE(tilt.fraction(), 17.0 / 20.0) << tilt.within << " of " << tilt.count;
  EXPECT_NEAR(scale.rms_z(), 1.0, 0.25) << "scale factor";
  EXPECT_NEAR(tilt.rms_z(), 1.0, 0.25) << "misalignment";
}

TEST(Calibration, StatedUncertaintiesCoverTheTruthOverTwentySeeds) {
  expect_coverage_over_twenty_seeds(101, [](std::uint64_t seed) {
    TableRun run = simulate_table(seed);
    core::ArrayCalibration cal = calibrate(run);
    return std::pair{std::move(run), std::move(cal)};
  });
}

// GIVEN a table run about x and y only WHEN calibrated THEN the z column is not determined: the
// chip axes that read z report no scale factor or misalignment, and K keeps the base model's
// column instead of a guess.
TEST(Calibration, AnAxisThatWasNotTurnedIsReportedUndeterminedAndKeepsTheBaseModel) {
  const TableRun run = simulate_table(5, 0b011);
  const core::ArrayCalibration cal = calibrate(run);
  EXPECT_EQ(cal.board_axis_turned, (std::array<bool, 3>{true, true, false}));
  for (std::size_t i = 0; i < cal.gyro.size(); ++i) {
    const Eigen::Matrix3d base = run.nominal[i].transpose();  // a signed permutation: its inverse
    EXPECT_EQ(cal.gyro[i].transfer.col(2), base.col(2)) << i;
    EXPECT_EQ(cal.gyro[i].transfer_1sigma.col(2), Eigen::Vector3d::Zero()) << i;
    for (const core::ChipAxisCalibration& c : cal.gyro[i].axis) {
      EXPECT_EQ(c.determined, c.board_axis != 2);
      if (c.board_axis == 2) {
        EXPECT_TRUE(std::isnan(c.scale_factor_error_ppm));
      }
      for (std::size_t s = 0; s < 2; ++s) {
        if (c.misalignment_towards[s] == 2) {
          EXPECT_TRUE(std::isnan(c.misalignment_mrad[s]));
        }
      }
    }
  }
}

TEST(Calibration, AReferenceThatNeverRestsOrNeverMovesIsRefused) {
  TableRun run = simulate_table(3, 1);
  std::vector<double> moving = run.reference;
  for (std::size_t k = 0; k < moving.size(); k += 3) moving[k] += 1000.0;  // never near 0: the table spins throughout
  try {
    (void)core::calibrate_rate_table(run.samples, static_cast<int>(run.truth.size()), 0.01, moving, run.nominal);
    FAIL() << "calibrated without a rest";
  } catch (const Error& e) {
    EXPECT_EQ(e.kind(), ErrorKind::kBadInput);
    EXPECT_NE(std::string(e.what()).find("never rests"), std::string::npos) << e.what();
  }
  const std::vector<double> still(run.reference.size(), 0.0);
  EXPECT_THROW((void)core::calibrate_rate_table(run.samples, static_cast<int>(run.truth.size()), 0.01, still, run.nominal), Error);
}

namespace {

namespace fs = std::filesystem;

fs::path scratch(const std::string& name) {
  const fs::path dir = fs::temp_directory_path() / "gyrofuse_calibration";
  fs::create_directories(dir);
  return dir / name;
}

test::ShellResult gyrofuse_cli(const std::string& args) { return test::shell(std::string(GYROFUSE_EXE) + " " + args); }

/// The model with each gyro's mounting the inverse of its true transfer matrix (`simulate
/// --calibration-out`): what the gyros reach with a perfect calibration.
void write_true_calibration(const fs::path& model_json, const fs::path& transfer_json, const fs::path& out) {
  core::BoardModel model = formats::read_model(model_json);
  const nlohmann::json k = nlohmann::json::parse(std::ifstream(transfer_json));
  model.mounting.clear();
  for (const auto& g : k.at("gyros")) {
    Eigen::Matrix3d transfer;
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 3; ++c) transfer(r, c) = g.at("transfer").at(static_cast<std::size_t>(r)).at(static_cast<std::size_t>(c)).get<double>();
    const Eigen::FullPivLU<Eigen::Matrix3d> lu(transfer);
    ASSERT_TRUE(lu.isInvertible());
    model.mounting.push_back(lu.inverse());
  }
  formats::write_model(out, model, "true calibration");
}

}  // namespace

// GIVEN a rate-table run of a two-sided board and a separate 100 deg/s manoeuvre of the same board
// WHEN `calibrate` fits the run (noise terms from a base model, as a static identify gives them)
// THEN the manoeuvre fused with the calibrated model comes within 1.05x of what the same gyros
// reach with their true calibration, for BLUE and the smoother, on every axis, where the
// uncalibrated model is several times worse on x.
TEST(CalibrateCli, ACalibratedModelFusesAManoeuvreAsWellAsTheTrueCalibration) {
  const fs::path table = scratch("table.csv"), truth = scratch("table_truth.csv"), transfer = scratch("true_k.json");
  const fs::path model = scratch("true_model.json"), calibrated = scratch("calibrated.json"), ideal = scratch("ideal.json");
  ASSERT_EQ(gyrofuse_cli("simulate --preset two-sided-array --motion rate-steps --seed 4 --out " + table.string() + " --truth " +
                         truth.string() + " --model-out " + model.string() + " --calibration-out " + transfer.string())
                .code,
            0);
  const test::ShellResult cal = gyrofuse_cli("calibrate " + table.string() + " --truth " + truth.string() + " --model " + model.string() +
                                             " --out " + calibrated.string());
  ASSERT_EQ(cal.code, 0) << cal.out;
  EXPECT_NE(cal.out.find("43 rests, 42 moving segments (turns), 42 plateaus; full scale 300 deg/s"), std::string::npos) << cal.out;
  write_true_calibration(model, transfer, ideal);
  const fs::path man = scratch("man.csv"), man_truth = scratch("man_truth.csv");
  ASSERT_EQ(gyrofuse_cli("simulate --preset two-sided-array --motion sine --amplitude-dps 100 --frequency-hz 0.2 --axes xyz "
                         "--duration 300 --seed 9 --out " + man.string() + " --truth " + man_truth.string())
                .code,
            0);
  for (const char* method : {"blue", "smoother"}) {
    std::map<std::string, std::array<double, 3>> err;
    for (const auto& [name, m] : {std::pair{"nominal", model}, {"calibrated", calibrated}, {"ideal", ideal}}) {
      const fs::path fused = scratch(std::string(method) + "_" + name + ".csv");
      const test::ShellResult f = gyrofuse_cli("fuse " + man.string() + " --method " + method + " --model " + m.string() + " --out " + fused.string());
      ASSERT_EQ(f.code, 0) << f.out;
      err[name] = rms_error(fused, man_truth);
    }
    for (std::size_t a = 0; a < 3; ++a) EXPECT_LE(err["calibrated"][a], 1.05 * err["ideal"][a]) << method << " axis " << a;
    EXPECT_GT(err["nominal"][0], 3.0 * err["calibrated"][0]) << method;
  }
}

// The calibrated model reads back as written, to the bit, with its `calibration` key; bad
// references are refused naming the file.
TEST(CalibrateCli, TheCalibratedModelRoundTripsAndABadReferenceIsExitThreeNamingTheFile) {
  const fs::path table = scratch("rt_table.csv"), truth = scratch("rt_truth.csv"), out = scratch("rt_cal.json");
  ASSERT_EQ(gyrofuse_cli("simulate --preset two-sided-array --motion rate-steps:xy --seed 2 --out " + table.string() + " --truth " +
                         truth.string())
                .code,
            0);
  const test::ShellResult cal = gyrofuse_cli("calibrate " + table.string() + " --truth " + truth.string() + " --out " + out.string());
  ASSERT_EQ(cal.code, 0) << cal.out;
  EXPECT_NE(cal.out.find("not determined"), std::string::npos) << cal.out;  // z was not turned
  const core::BoardModel read = formats::read_model(out);
  const nlohmann::json doc = nlohmann::json::parse(std::ifstream(out));
  for (std::size_t i = 0; i < read.mounting.size(); ++i)
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 3; ++c)
        EXPECT_EQ(read.mounting[i](r, c), doc["mounting"][i][static_cast<std::size_t>(r)][static_cast<std::size_t>(c)].get<double>());
  EXPECT_EQ(doc["calibration"]["board_axes_turned"]["z"], false);
  EXPECT_TRUE(doc["calibration"]["gyros"][0]["axes"]["chip_z"]["scale_factor_error_ppm"].is_null());
  const fs::path rewritten = scratch("rt_again.json");
  formats::write_model(rewritten, read, "again");
  EXPECT_EQ(formats::read_model(rewritten).mounting, read.mounting);

  const fs::path late = scratch("late_truth.csv");
  std::ofstream(late) << "t_s,rate_dps_x,rate_dps_y,rate_dps_z\n5000,0,0,0\n5001,0,0,0\n";
  const test::ShellResult r = gyrofuse_cli("calibrate " + table.string() + " --truth " + late.string() + " --out " + scratch("x.json").string());
  EXPECT_EQ(r.code, 3) << r.out;
  EXPECT_NE(r.out.find(late.string() + ": its times 5000.000..5001.000 s do not overlap"), std::string::npos) << r.out;
  std::ofstream(late) << "t_s,rate_dps_x,rate_dps_y,rate_dps_z\n0,0,0,0\n0,1,0,0\n";
  const test::ShellResult m = gyrofuse_cli("calibrate " + table.string() + " --truth " + late.string() + " --out " + scratch("x.json").string());
  EXPECT_EQ(m.code, 3) << m.out;
  EXPECT_NE(m.out.find(late.string() + ":3"), std::string::npos) << m.out;
}

namespace {

/// The two-sided board turned by hand in a cube: 24 turns of exactly 90 deg in 2 s between 10 s
/// rests, about x, y and z in turn, each one way and then back.
TableRun simulate_turns(std::uint64_t seed, unsigned axes_mask = 7, int turns = 24) {
  TableRun run;
  run.spec = formats::read_simulation_spec(std::string(GYROFUSE_SOURCE_DIR) + "/assets/presets/two-sided-array.json");
  run.spec.seed = seed;
  core::MotionSegment seg;
  seg.kind = core::MotionKind::kTurns;
  seg.poses = turns + 1;
  seg.dwell_s = 10.0;
  seg.turn_s = 2.0;
  seg.turn_deg = 90.0;
  seg.axes_mask = axes_mask;
  run.spec.motion = {seg};
  run.spec.duration_s = core::segment_duration(seg);
  core::ArraySimulator sim(run.spec);
  std::vector<double> row(static_cast<std::size_t>(3 * sim.gyro_count()));
  double t = 0.0;
  std::array<double, 3> truth{};
  while (sim.next(t, truth, row)) run.samples.insert(run.samples.end(), row.begin(), row.end());
  for (int i = 0; i < sim.gyro_count(); ++i) {
    run.truth.push_back(sim.transfer_matrix(i));
    run.nominal.push_back(run.spec.gyros[static_cast<std::size_t>(i)].mounting);
  }
  return run;
}

core::ArrayCalibration calibrate_turns(const TableRun& run, const std::vector<core::Mounting>& base) {
  return core::calibrate_turns(run.samples, static_cast<int>(run.truth.size()), 1.0 / run.spec.rate_hz, base);
}

}  // namespace

// GIVEN 24 hand turns of 90 deg and no rate table WHEN calibrated from the turns alone (no base
// model: the nominal mounting is found, chips on the underside included)
// THEN every scale factor and misalignment is within 3 stated sigma of the truth, every
// misalignment's sigma at most 0.5 mrad, and each scale factor's sigma what the chip's white
// noise allows: N sqrt(T) / (theta sqrt(n)) for N its angle random walk (deg/sqrt(s)), T = 2.5 s
// the turn's window, n = 8 turns about its axis (the rests' means add about 3 %), within 0.7-1.4x.
TEST(Calibration, TurnsAloneRecoverEveryElementWithinThreeSigma) {
  const TableRun run = simulate_turns(21);
  const core::ArrayCalibration cal = calibrate_turns(run, {});
  EXPECT_EQ(cal.moving_segments, 24);
  EXPECT_EQ(cal.board_axis_turned, (std::array<bool, 3>{true, true, true}));
  for (std::size_t i = 0; i < cal.gyro.size(); ++i) {
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 3; ++c)
        EXPECT_EQ(std::abs(run.nominal[i](c, r)) > 0.5, std::abs(cal.gyro[i].mounting(c, r)) > 0.5) << "gyro " << i + 1 << " nominal";
    for (int a = 0; a < 3; ++a) {
      const core::ChipAxisCalibration& c = cal.gyro[i].axis[static_cast<std::size_t>(a)];
      ASSERT_TRUE(c.determined);
      const double arw_deg_per_sqrt_s = run.spec.gyros[i].arw_deg_per_sqrt_h[static_cast<std::size_t>(a)] / 60.0;
      const double floor_ppm = arw_deg_per_sqrt_s * std::sqrt(2.5) / (90.0 * std::sqrt(8.0)) * 1e6;
      EXPECT_GT(c.scale_factor_error_1sigma_ppm, 0.7 * floor_ppm) << "gyro " << i + 1 << " axis " << a;
      EXPECT_LT(c.scale_factor_error_1sigma_ppm, 1.4 * floor_ppm) << "gyro " << i + 1 << " axis " << a;
      EXPECT_NEAR(c.scale_factor_error_ppm, true_scale_error_ppm(run, i, c, a), 3.0 * c.scale_factor_error_1sigma_ppm)
          << "gyro " << i + 1 << " axis " << a;
      for (std::size_t s = 0; s < 2; ++s) {
        EXPECT_LE(c.misalignment_1sigma_mrad[s], 0.5) << "gyro " << i + 1 << " axis " << a;
        EXPECT_NEAR(c.misalignment_mrad[s], true_misalignment_mrad(run, i, c, a, s), 3.0 * c.misalignment_1sigma_mrad[s])
            << "gyro " << i + 1 << " axis " << a << " towards " << c.misalignment_towards[s];
      }
    }
  }
}

// The turns' stated sigma means what it says, over 20 seeds (as for the rate table).
TEST(Calibration, TurnUncertaintiesCoverTheTruthOverTwentySeeds) {
  expect_coverage_over_twenty_seeds(201, [](std::uint64_t seed) {
    TableRun run = simulate_turns(seed);
    core::ArrayCalibration cal = calibrate_turns(run, run.nominal);
    return std::pair{std::move(run), std::move(cal)};
  });
}

// GIVEN turns about x and y only THEN z is not determined and keeps the base model; GIVEN a
// capture cut in the middle of a turn THEN it is refused naming the time.
TEST(Calibration, TurnsThatMissAnAxisOrDoNotComeToRestAreSaidSo) {
  const TableRun xy = simulate_turns(7, 0b011, 16);
  const core::ArrayCalibration cal = calibrate_turns(xy, xy.nominal);
  EXPECT_EQ(cal.board_axis_turned, (std::array<bool, 3>{true, true, false}));
  for (std::size_t i = 0; i < cal.gyro.size(); ++i) EXPECT_EQ(cal.gyro[i].transfer.col(2), xy.nominal[i].transpose().col(2)) << i;

  TableRun cut = simulate_turns(8);
  const std::size_t width = 3 * cut.truth.size();
  const auto at = static_cast<std::size_t>((5 * 12.0 + 10.0 + 1.0) * cut.spec.rate_hz);  // 1 s into the sixth turn
  cut.samples.resize(at * width);
  try {
    (void)calibrate_turns(cut, cut.nominal);
    FAIL() << "calibrated a turn that never came to rest";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("does not come to rest before the end"), std::string::npos) << e.what();
  }
}

// GIVEN a table turning about x alone at a profile's rates (the profile simulate --turntable
// plays) WHEN calibrated with --table and --axis x THEN the x column is determined and matches
// the truth, y and z are not; a profile whose time goes back is refused naming its line.
TEST(CalibrateCli, AOneAxisTableProfileCalibratesItsAxisAndNamesABadProfile) {
  const fs::path profile = scratch("profile.csv"), data = scratch("profile_run.csv"), k = scratch("profile_k.json"), out = scratch("profile_cal.json");
  {
    std::ofstream p(profile);
    p << "t_s,rate_dps\n0,0\n15,0\n";
    double t = 15.0;
    for (double rate : {10.0, -10.0, 50.0, -50.0, 100.0, -100.0, 200.0, -200.0}) {
      p << t + 0.5 << "," << rate << "\n" << t + 10.5 << "," << rate << "\n" << t + 11.0 << ",0\n" << t + 26.0 << ",0\n";
      t += 26.0;
    }
  }
  ASSERT_EQ(gyrofuse_cli("simulate --preset two-sided-array --motion table --turntable " + profile.string() + " --axes x --duration 230 --seed 6 --out " +
                         data.string() + " --calibration-out " + k.string())
                .code,
            0);
  const test::ShellResult r = gyrofuse_cli("calibrate " + data.string() + " --table " + profile.string() + " --axis x --out " + out.string());
  ASSERT_EQ(r.code, 0) << r.out;
  const nlohmann::json doc = nlohmann::json::parse(std::ifstream(out));
  const nlohmann::json truth = nlohmann::json::parse(std::ifstream(k));
  EXPECT_EQ(doc["calibration"]["board_axes_turned"], (nlohmann::json{{"x", true}, {"y", false}, {"z", false}}));
  for (std::size_t i = 0; i < doc["calibration"]["gyros"].size(); ++i) {
    const auto& fitted = doc["calibration"]["gyros"][i]["transfer"];
    for (std::size_t row = 0; row < 3; ++row)
      EXPECT_NEAR(fitted[row][0].get<double>(), truth["gyros"][i]["transfer"][row][0].get<double>(), 3e-4) << "gyro " << i + 1 << " row " << row;
  }
  std::ofstream(profile) << "t_s,rate_dps\n0,0\n10,5\n9,0\n";
  const test::ShellResult bad = gyrofuse_cli("calibrate " + data.string() + " --table " + profile.string() + " --axis x --out " + out.string());
  EXPECT_EQ(bad.code, 3) << bad.out;
  EXPECT_NE(bad.out.find(profile.string() + ":4"), std::string::npos) << bad.out;
}
