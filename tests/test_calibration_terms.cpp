// The calibration's further terms against the simulator's truth: the scale factor's quadratic
// nonlinearity and asymmetry, its temperature coefficient on a rate table through a temperature
// ramp, the relative calibration of an array in motion with no reference, and the calibration
// key of model.json read back to the bit.
#include <gtest/gtest.h>

#include <Eigen/LU>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>

#include "calibration_runs.hpp"
#include "gyrofuse/base/error.hpp"
#include "gyrofuse/formats/calibration_json.hpp"
#include "gyrofuse/formats/model_json.hpp"

using namespace gyrofuse;

namespace {

/// One chip axis's rate through the simulator's nonlinearity, noise-free: r (1 + q r 1e-6 +
/// sgn(r) a / 2 1e-6), as docs/simulator.md defines it.
double nonlinear(double r, double q, double a) { return r * (1.0 + 1e-6 * (q * r + (r > 0 ? 0.5 : -0.5) * a)); }

/// A noise-free one-gyro spec with the given nonlinearity on chip x, its reading sampled at a
/// constant rate about board x.
double noise_free_reading(double rate_dps, double q, double a) {
  core::SimulationSpec spec;
  spec.rate_hz = 100.0;
  spec.duration_s = 0.1;
  core::GyroNoiseSpec g;
  g.arw_deg_per_sqrt_h = {1e-9, 1e-9, 1e-9};
  g.scale_quadratic_ppm_per_dps = {q, 0.0, 0.0};
  g.scale_asymmetry_ppm = {a, 0.0, 0.0};
  spec.gyros = {g};
  core::MotionSegment seg;
  seg.kind = core::MotionKind::kSteps;
  seg.amplitude_dps = rate_dps;
  seg.step_period_s = 0.01;  // 0 for one sample, then the rate
  spec.motion = {seg};
  core::ArraySimulator sim(spec);
  std::array<double, 3> truth{};
  std::vector<double> y(3);
  double t = 0.0;
  while (sim.next(t, truth, y) && truth[0] == 0.0) {}
  EXPECT_EQ(truth[0], rate_dps);
  return y[0];
}

}  // namespace

// GIVEN a chip axis with a quadratic term and an asymmetry and no noise WHEN it reads +-200 deg/s
// THEN its reading is the definition's to rounding.
TEST(SimulatorNonlinearity, AChipAxisReadsItsQuadraticAndAsymmetricTerms) {
  for (double r : {200.0, -200.0}) EXPECT_NEAR(noise_free_reading(r, 0.5, 2000.0), nonlinear(r, 0.5, 2000.0), 1e-9) << r;
  EXPECT_NEAR(noise_free_reading(200.0, 0.0, 0.0), 200.0, 1e-9);
}

namespace {

/// The two-sided board with quadratic terms of 0.2-0.6 ppm/(deg/s) (60-180 ppm of 300 deg/s full
/// scale) and asymmetries of 500-1500 ppm on every chip axis but gyro 1's; `quiet` divides its
/// white noise and bias instability by 30 (a tactical-grade array's 0.03-0.13 deg/sqrt(h)) and
/// leaves out the 0.061 deg/s quantisation.
struct NonlinearRun {
  std::array<double, 3> q{0.2, -0.4, 0.6}, asym{500.0, -1000.0, 1500.0};
  test::TableRun run;
  NonlinearRun(std::uint64_t seed, bool quiet) {
    run = test::simulate_table(seed, 7, [&](core::SimulationSpec& spec) {
      for (std::size_t i = 1; i < spec.gyros.size(); ++i) {
        spec.gyros[i].scale_quadratic_ppm_per_dps = q;
        spec.gyros[i].scale_asymmetry_ppm = asym;
      }
      if (!quiet) return;
      spec.lsb_dps = 0.0;
      for (core::GyroNoiseSpec& g : spec.gyros)
        for (std::size_t a = 0; a < 3; ++a) g.arw_deg_per_sqrt_h[a] /= 30.0, g.bias_instability_deg_per_h[a] /= 30.0;
    });
  }
  [[nodiscard]] double q_true(std::size_t gyro, std::size_t axis) const { return gyro == 0 ? 0.0 : q[axis]; }
  [[nodiscard]] double asym_true(std::size_t gyro, std::size_t axis) const { return gyro == 0 ? 0.0 : asym[axis]; }
};

}  // namespace

// GIVEN the two-sided board with quadratic terms and asymmetries WHEN calibrated on a rate table
// THEN every quadratic term and asymmetry is within 3 stated sigma of the truth (their 1 sigma,
// 60-220 ppm of full scale for the quadratic and 100-390 ppm for the asymmetry, is the white noise
// of the 10 s plateaus' and the 15 s rests' means: ARW up to 4 deg/sqrt(h)); on the same board
// thirty times quieter the quadratic is within 20 ppm of full scale and the asymmetry within 50 ppm.
TEST(Calibration, TheQuadraticTermAndTheAsymmetryAreRecovered) {
  for (const bool quiet : {false, true}) {
    const NonlinearRun nl(31, quiet);
    const core::ArrayCalibration cal = test::calibrate(nl.run);
    const double fs = cal.full_scale_dps;
    ASSERT_EQ(fs, 300.0);
    for (std::size_t i = 0; i < cal.gyro.size(); ++i)
      for (std::size_t a = 0; a < 3; ++a) {
        const core::ChipAxisCalibration& c = cal.gyro[i].axis[a];
        ASSERT_EQ(c.plateau_residuals.size(), 14u);
        const std::string where = (quiet ? "quiet gyro " : "gyro ") + std::to_string(i + 1) + " axis " + std::to_string(a);
        EXPECT_NEAR(c.scale_quadratic_ppm_per_dps, nl.q_true(i, a), 3.0 * c.scale_quadratic_1sigma_ppm_per_dps) << where;
        EXPECT_NEAR(c.asymmetry_ppm, nl.asym_true(i, a), 3.0 * c.asymmetry_1sigma_ppm) << where;
        if (!quiet) continue;
        EXPECT_NEAR(c.scale_quadratic_ppm_per_dps * fs, nl.q_true(i, a) * fs, 20.0) << where;
        EXPECT_NEAR(c.asymmetry_ppm, nl.asym_true(i, a), 50.0) << where;
      }
  }
}

// GIVEN a two-sided board on a rate table at three soak temperatures (5, 25, 45 degC), each chip's
// scale changing by up to 100 ppm/degC (the preset's parts) WHEN calibrated with the chips'
// temperatures THEN every scale factor's temperature coefficient is within 3 stated sigma and
// 5 ppm/degC of the truth, and the scale factors at T0 = 25 degC within 100 ppm; without the
// temperatures the scale factors are the soaks' average and the fit's residual is larger.
TEST(Calibration, TheScaleFactorsTemperatureCoefficientIsFittedAtSeveralSoaks) {
  const test::TableRun run = test::simulate_table(41, 7, test::three_soaks);
  const int n = static_cast<int>(run.truth.size());
  const core::ArrayCalibration cal =
      core::calibrate_rate_table(run.samples, n, 1.0 / run.spec.rate_hz, run.reference, run.nominal, {}, run.temp_c);
  ASSERT_TRUE(cal.scale_thermal_fitted);
  EXPECT_EQ(cal.plateaus, 3 * 42);
  const core::ArrayCalibration plain = test::calibrate(run);
  for (std::size_t i = 0; i < cal.gyro.size(); ++i)
    for (int a = 0; a < 3; ++a) {
      const core::ChipAxisCalibration& c = cal.gyro[i].axis[static_cast<std::size_t>(a)];
      const std::string where = "gyro " + std::to_string(i + 1) + " axis " + std::to_string(a);
      const double truth = run.spec.gyros[i].thermal.scale_ppm_per_c[static_cast<std::size_t>(a)];
      EXPECT_NEAR(c.scale_ppm_per_c, truth, 3.0 * c.scale_ppm_per_c_1sigma) << where;
      EXPECT_NEAR(c.scale_ppm_per_c, truth, 5.0) << where;
      EXPECT_NEAR(c.scale_factor_error_ppm, test::true_scale_error_ppm(run, i, c, a), 100.0) << where;
      EXPECT_GT(plain.gyro[i].axis[static_cast<std::size_t>(a)].residual_rms_dps, c.residual_rms_dps) << where;
      EXPECT_TRUE(std::isnan(plain.gyro[i].axis[static_cast<std::size_t>(a)].scale_ppm_per_c)) << where;
    }
}

namespace {

/// The two-sided board in motion about each axis in turn (200 s of a 60 deg/s sine each, then
/// 200 s about all three at once), with no reference given to the fit.
test::TableRun simulate_manoeuvre(std::uint64_t seed) {
  test::TableRun run;
  run.spec = formats::read_simulation_spec(std::string(GYROFUSE_SOURCE_DIR) + "/assets/presets/two-sided-array.json");
  run.spec.seed = seed;
  run.spec.duration_s = 800.0;
  run.spec.motion.clear();
  for (const auto& [mask, f] : {std::pair{1u, 0.05}, {2u, 0.07}, {4u, 0.11}, {7u, 0.13}}) {
    core::MotionSegment seg;
    seg.kind = core::MotionKind::kSine;
    seg.duration_s = 200.0;
    seg.amplitude_dps = 60.0;
    seg.frequency_hz = f;
    seg.axes_mask = mask;
    run.spec.motion.push_back(seg);
  }
  core::ArraySimulator sim(run.spec);
  std::vector<double> row(static_cast<std::size_t>(3 * sim.gyro_count()));
  std::array<double, 3> truth{};
  double t = 0.0;
  while (sim.next(t, truth, row)) run.samples.insert(run.samples.end(), row.begin(), row.end());
  for (int i = 0; i < sim.gyro_count(); ++i) {
    run.truth.push_back(sim.transfer_matrix(i));
    run.nominal.push_back(run.spec.gyros[static_cast<std::size_t>(i)].mounting);
  }
  return run;
}

}  // namespace

// GIVEN the two-sided board in motion and no reference WHEN calibrated relative to the array THEN
// each gyro's matrix is the truth in the array's gauge, K_i (mean_{j != i} M_j K_j)^-1 for the
// nominal mountings M_j, every element within 4 stated sigma (72 elements: at 3 sigma one run in
// five would fail by chance alone) and 3e-4; the nominal mountings,
// chips on the underside included, are found without a base model; and a scale error that every
// gyro shares is not seen (the common mode is not observable).
TEST(Calibration, RelativeCalibrationInMotionRecoversEachGyroInTheArraysGauge) {
  const test::TableRun run = simulate_manoeuvre(51);
  const int n = static_cast<int>(run.truth.size());
  const core::ArrayCalibration cal = core::calibrate_relative(run.samples, n, 1.0 / run.spec.rate_hz, {});
  EXPECT_EQ(cal.method, core::CalibrationMethod::kRelative);
  EXPECT_EQ(cal.board_axis_turned, (std::array<bool, 3>{true, true, true}));
  for (std::size_t i = 0; i < cal.gyro.size(); ++i) {
    Eigen::Matrix3d others = Eigen::Matrix3d::Zero();
    for (std::size_t j = 0; j < cal.gyro.size(); ++j)
      if (j != i) others += run.nominal[j] * run.truth[j] / static_cast<double>(n - 1);
    const Eigen::Matrix3d expected = run.truth[i] * others.partialPivLu().solve(Eigen::Matrix3d::Identity());
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 3; ++c) {
        const double sigma = cal.gyro[i].transfer_1sigma(r, c);
        EXPECT_NEAR(cal.gyro[i].transfer(r, c), expected(r, c), std::max(4.0 * sigma, 1e-9)) << "gyro " << i + 1 << " " << r << c;
        EXPECT_NEAR(cal.gyro[i].transfer(r, c), expected(r, c), 3e-4) << "gyro " << i + 1 << " " << r << c;
      }
    EXPECT_EQ(core::nearest_signed_permutation(cal.gyro[i].transfer), run.nominal[i]) << "gyro " << i + 1;
  }
  test::TableRun common = run;
  for (double& v : common.samples) v *= 1.01;  // every gyro 1 % more sensitive
  const core::ArrayCalibration same = core::calibrate_relative(common.samples, n, 1.0 / run.spec.rate_hz, run.nominal);
  for (std::size_t i = 0; i < cal.gyro.size(); ++i)
    EXPECT_LT((same.gyro[i].transfer - cal.gyro[i].transfer).cwiseAbs().maxCoeff(), 1e-6) << "gyro " << i + 1;
}

TEST(Calibration, RelativeCalibrationRefusesOneGyroAndAnArrayAtRest) {
  const std::vector<double> one(3 * 1000, 0.0);
  EXPECT_THROW((void)core::calibrate_relative(one, 1, 0.01, {}), Error);
  std::vector<double> still(3 * 2 * 1000);
  for (std::size_t k = 0; k < still.size(); ++k) still[k] = 0.01 * std::sin(0.37 * static_cast<double>(k));
  try {
    (void)core::calibrate_relative(still, 2, 0.01, {core::Mounting::Identity(), core::Mounting::Identity()});
    FAIL() << "calibrated an array at rest";
  } catch (const Error& e) {
    EXPECT_EQ(e.kind(), ErrorKind::kBadInput);
    EXPECT_NE(std::string(e.what()).find("does not move"), std::string::npos) << e.what();
  }
}

namespace {

/// Equal to the bit, NaN equal to NaN.
bool same_bits(double a, double b) { return std::memcmp(&a, &b, sizeof a) == 0 || (std::isnan(a) && std::isnan(b)); }

void expect_same_axis(const core::ChipAxisCalibration& a, const core::ChipAxisCalibration& b) {
  EXPECT_EQ(a.board_axis, b.board_axis);
  EXPECT_EQ(a.sign, b.sign);
  EXPECT_EQ(a.determined, b.determined);
  for (const auto& [x, y] : {std::pair{a.scale_factor_error_ppm, b.scale_factor_error_ppm},
                             {a.scale_factor_error_1sigma_ppm, b.scale_factor_error_1sigma_ppm},
                             {a.nonlinearity_ppm_fs, b.nonlinearity_ppm_fs},
                             {a.asymmetry_ppm, b.asymmetry_ppm},
                             {a.scale_quadratic_ppm_per_dps, b.scale_quadratic_ppm_per_dps},
                             {a.scale_ppm_per_c, b.scale_ppm_per_c},
                             {a.bias_dps, b.bias_dps},
                             {a.residual_rms_dps, b.residual_rms_dps},
                             {a.misalignment_mrad[0], b.misalignment_mrad[0]},
                             {a.misalignment_1sigma_mrad[1], b.misalignment_1sigma_mrad[1]}})
    EXPECT_TRUE(same_bits(x, y)) << x << " against " << y;
  EXPECT_EQ(a.misalignment_towards, b.misalignment_towards);
  ASSERT_EQ(a.plateau_residuals.size(), b.plateau_residuals.size());
  for (std::size_t j = 0; j < a.plateau_residuals.size(); ++j) {
    EXPECT_TRUE(same_bits(a.plateau_residuals[j].rate_dps, b.plateau_residuals[j].rate_dps));
    EXPECT_TRUE(same_bits(a.plateau_residuals[j].residual_dps, b.plateau_residuals[j].residual_dps));
  }
}

}  // namespace

// GIVEN a rate-table calibration with an axis left unturned (NaN figures) WHEN written into
// model.json and read back THEN every figure is the same to the bit, NaN where it was NaN; a
// calibration key of the wrong shape is refused naming the file and the key.
TEST(Calibration, TheCalibrationKeyReadsBackToTheBit) {
  const test::TableRun run = test::simulate_table(61, 0b011);
  const core::ArrayCalibration cal = test::calibrate(run);
  const std::filesystem::path path = std::filesystem::temp_directory_path() / "gyrofuse_calibration_roundtrip.json";
  core::BoardModel model = core::ArraySimulator(run.spec).true_model();
  model.mounting.clear();
  for (const core::GyroCalibration& g : cal.gyro) model.mounting.push_back(g.mounting);
  formats::write_calibrated_model(path, model, cal, "test");
  const std::optional<core::ArrayCalibration> back = formats::read_model_calibration(path);
  ASSERT_TRUE(back);
  EXPECT_EQ(back->method, cal.method);
  EXPECT_EQ(back->board_axis_turned, cal.board_axis_turned);
  EXPECT_EQ(back->plateaus, cal.plateaus);
  ASSERT_EQ(back->gyro.size(), cal.gyro.size());
  for (std::size_t i = 0; i < cal.gyro.size(); ++i) {
    EXPECT_EQ(back->gyro[i].transfer, cal.gyro[i].transfer);
    EXPECT_EQ(back->gyro[i].transfer_1sigma, cal.gyro[i].transfer_1sigma);
    for (std::size_t a = 0; a < 3; ++a) expect_same_axis(back->gyro[i].axis[a], cal.gyro[i].axis[a]);
  }
  std::ofstream(path) << R"({"dt_s": 0.01, "sigma_dps": [0.1], "q_bias_dps2": [1e-8], "rho_white": 0, "rho_bias": 0,
    "rate_ar_coeff": 1, "q_rate_dps2": 1, "p0_rate_dps2": 1, "p0_bias_dps2": [1], "calibration": {"method": "guesswork"}})";
  try {
    (void)formats::read_model_calibration(path);
    FAIL() << "read a malformed calibration";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find(path.string() + ": 'calibration"), std::string::npos) << e.what();
  }
}

