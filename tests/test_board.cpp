// Real arrays: per-axis models, chips mounted turned or on the underside, and identification
// from a multi-position test while the board moves between poses.
#include <gtest/gtest.h>

#include <Eigen/LU>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <random>

#include <nlohmann/json.hpp>

#include "gyrofuse/core/board.hpp"
#include "gyrofuse/core/fusion.hpp"
#include "gyrofuse/core/identify.hpp"
#include "gyrofuse/core/simulator.hpp"
#include "gyrofuse/base/error.hpp"
#include "gyrofuse/pipeline/fuse_file.hpp"
#include "gyrofuse/formats/model_json.hpp"
#include "model_data.hpp"

using namespace gyrofuse;
namespace fs = std::filesystem;

namespace {

const core::Mounting kUnderside = *core::parse_mounting("-y-x-z");

/// Eight chips, the last four on the underside reading (-y, -x, -z) of the top ones; white
/// noise that differs per chip and per axis, 1 % scale-factor errors, 62.5 Hz in counts with a
/// jittered clock, and 20 poses of 23 s with 2 s turns between.
core::SimulationSpec eight_chip_board(bool with_errors) {
  core::SimulationSpec s;
  s.rate_hz = 62.5;
  s.seed = 812;
  s.lsb_dps = 0.00875;
  s.clock_jitter_s = 0.0004;
  s.bias_corr_time_min_s = 30.0;
  s.bias_corr_time_max_s = 3000.0;
  for (int i = 0; i < 8; ++i) {
    core::GyroNoiseSpec g;
    g.arw_deg_per_sqrt_h = {1.0 + 0.3 * i, 2.0 + 0.1 * i, 1.5 + 0.2 * (7 - i)};
    g.bias_instability_deg_per_h.fill(5.0);
    g.bias_dps = {0.02 * i, -0.01 * i, 0.05};
    if (with_errors) {
      g.scale_factor_ppm = {10000.0 * ((i % 3) - 1), 5000.0, -8000.0};
      g.misalignment_deg = {0.5, -0.5, 0.3};
    }
    if (i >= 4) g.mounting = kUnderside;
    s.gyros.push_back(g);
  }
  core::MotionSegment positions;
  positions.kind = core::MotionKind::kPositions;
  positions.poses = 20;
  positions.dwell_s = 23.0;
  positions.turn_s = 2.0;
  positions.axes_mask = 7;
  s.motion = {positions};
  s.duration_s = core::segment_duration(positions);
  return s;
}

struct Capture {
  std::vector<double> t_s;
  std::vector<std::vector<double>> axes;  ///< chip axes, [axis][k * N + i]
};

Capture simulate(const core::SimulationSpec& spec) {
  core::ArraySimulator sim(spec);
  const auto n = static_cast<size_t>(sim.gyro_count());
  Capture c;
  c.axes.resize(3);
  std::vector<double> m(3 * n);
  std::array<double, 3> truth{};
  double t = 0.0;
  while (sim.next(t, truth, m)) {
    c.t_s.push_back(t);
    for (size_t a = 0; a < 3; ++a)
      for (size_t i = 0; i < n; ++i) c.axes[a].push_back(m[a * n + i]);
  }
  return c;
}

/// The samples of one BLUE step, by the closed form for uncorrelated gyros:
/// w_i = sigma_i^-2 / sum_j sigma_j^-2, variance 1 / sum_j sigma_j^-2.
void expect_closed_form_blue(const core::ArrayModel& m, std::span<const double> y, const core::RateEstimate<double>& est) {
  double info = 0.0, weighted = 0.0;
  for (int i = 0; i < m.gyro_count(); ++i) {
    const double inv = 1.0 / (m.sigma_dps[static_cast<size_t>(i)] * m.sigma_dps[static_cast<size_t>(i)]);
    info += inv;
    weighted += inv * y[static_cast<size_t>(i)];
  }
  EXPECT_NEAR(est.rate_dps, weighted / info, 1e-12);
  EXPECT_NEAR(est.sigma_dps, 1.0 / std::sqrt(info), 1e-15);
}

fs::path temp(const std::string& name) { return fs::temp_directory_path() / ("gyrofuse_board_" + name); }

std::string slurp(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  return {std::istreambuf_iterator<char>(in), {}};
}

}  // namespace

TEST(Mounting, NamesRoundTripAndOnlySignedPermutationsParse) {
  for (const char* name : {"+x+y+z", "-y-x-z", "+z-x+y", "-x-y+z"}) {
    const auto m = core::parse_mounting(name);
    ASSERT_TRUE(m) << name;
    EXPECT_EQ(core::mounting_name(*m), name);
    EXPECT_NEAR(std::abs(m->determinant()), 1.0, 0.0);
  }
  for (const char* bad : {"+x+x+z", "x+y+z", "+x+y", "+x+y+w", "*x+y+z", "+x+y+z+"}) EXPECT_FALSE(core::parse_mounting(bad)) << bad;
  core::Mounting skew = core::Mounting::Identity();
  skew(0, 1) = 0.01;
  EXPECT_EQ(core::mounting_name(skew), "matrix");
}

// GIVEN an underside chip's row WHEN it is turned into the board frame THEN each value moves and
// changes sign exactly, and a gap on one chip axis stays on the board axis that reads it.
TEST(Mounting, ASignedPermutationMovesValuesExactly) {
  const std::vector<core::Mounting> mounting = {core::Mounting::Identity(), kUnderside};
  std::vector<double> row = {1.1, 2.2, 3.3, NAN, 5.5, 6.6};  // [axis * 2 + gyro]: x1 x2 y1 y2 z1 z2
  core::to_board_frame(mounting, 2, row);
  EXPECT_EQ(row[0], 1.1);
  EXPECT_TRUE(std::isnan(row[1]));  // board x of gyro 2 is its chip's -y, the gap
  EXPECT_EQ(row[2], 3.3);
  EXPECT_EQ(row[3], -2.2);          // board y is chip -x
  EXPECT_EQ(row[4], 5.5);
  EXPECT_EQ(row[5], -6.6);
}

// GIVEN three axes with their own noise WHEN the BLUE runs on each THEN each axis equals the
// closed form of its own model, and the Kalman filters run one fuser per axis.
TEST(PerAxisModel, TheBlueOfEachAxisIsItsOwnClosedForm) {
  core::BoardModel b = core::BoardModel::uniform(test::six_gyro_model());
  b.axis[core::kAxisY].sigma_dps = {0.12, 0.53, 0.3, 0.2, 0.45, 0.25};
  b.axis[core::kAxisZ].sigma_dps = {0.9, 0.1, 0.4, 0.4, 0.2, 0.7};
  ASSERT_EQ(core::validate(b), "");
  const core::BoardFactory factory(b, {core::Method::kBlue, false});
  EXPECT_NE(&factory.axis(core::kAxisX), &factory.axis(core::kAxisY));
  core::BoardFuser<double> fuser(factory.axes());
  const std::array<std::vector<double>, 3> y = {std::vector<double>{1.0, 1.2, 0.8, 1.1, 0.9, 1.05},
                                                std::vector<double>{-2.0, -2.3, -1.9, -2.1, -2.2, -1.8},
                                                std::vector<double>{0.3, 0.1, 0.5, 0.2, 0.4, 0.35}};
  const std::array<std::span<const double>, 3> ys = {y[0], y[1], y[2]};
  std::array<core::RateEstimate<double>, 3> est{};
  fuser.step(ys.data(), est.data());
  for (int a = 0; a < 3; ++a) expect_closed_form_blue(b.axis[static_cast<size_t>(a)], y[static_cast<size_t>(a)], est[static_cast<size_t>(a)]);

  // The shared covariance recursion is kept only where the axes share the model.
  const core::BoardFactory shared(core::BoardModel::uniform(test::six_gyro_model()), {core::Method::kKfSequential, false});
  EXPECT_EQ(&shared.axis(core::kAxisX), &shared.axis(core::kAxisZ));
}

// GIVEN three axes with models of their own (noise, drift, correlation and q_rate differ) and
// readings with gaps WHEN kf-sequential fuses them on one BoardFuser, the axes' filters stepped
// side by side a reading at a time, in double and in float THEN each axis's estimates and 1-sigma
// equal those of a fuser of its own model alone, bit for bit.
TEST(PerAxisModel, KalmanFiltersSteppedSideBySideEqualEachAxisAlone) {
  core::BoardModel b = core::BoardModel::uniform(test::six_gyro_model(0.1));
  b.axis[core::kAxisY].sigma_dps = {0.12, 0.53, 0.3, 0.2, 0.45, 0.25};
  b.axis[core::kAxisY].rho_bias = -0.1;
  b.axis[core::kAxisZ].sigma_dps = {0.9, 0.1, 0.4, 0.4, 0.2, 0.7};
  b.axis[core::kAxisZ].q_rate_dps2 = 1e-3;
  b.axis[core::kAxisZ].q_bias_dps2[3] = 4e-9;
  ASSERT_EQ(core::validate(b), "");
  std::mt19937 rng(29);
  std::normal_distribution<double> noise(0.0, 0.5);
  const auto expect_alone = [&]<typename S>(S) {
    const core::BoardFactory factory(b, {core::Method::kKfSequential, false});
    core::BoardFuser<S> board(factory.axes());
    std::array<std::unique_ptr<core::AxisFuser<S>>, 3> alone;
    for (int a = 0; a < 3; ++a) alone[static_cast<size_t>(a)] = factory.axis(a).template make<S>();
    std::array<std::vector<S>, 3> y;
    for (auto& v : y) v.resize(6);
    for (int k = 0; k < 3000; ++k) {
      std::array<core::RateEstimate<S>, 3> est{};
      const bool gap = k % 500 >= 490;
      for (int a = 0; a < 3; ++a)
        for (auto& v : y[static_cast<size_t>(a)]) v = static_cast<S>(std::sin(0.01 * k + a) + noise(rng));
      const std::array<std::span<const S>, 3> ys = {y[0], y[1], y[2]};
      if (gap) board.skip(est.data());
      else board.step(ys.data(), est.data());
      for (int a = 0; a < 3; ++a) {
        core::AxisFuser<S>& own_fuser = *alone[static_cast<size_t>(a)];
        const core::RateEstimate<S> own = gap ? own_fuser.skip() : own_fuser.step(ys[static_cast<size_t>(a)]);
        ASSERT_EQ(own.rate_dps, est[static_cast<size_t>(a)].rate_dps) << k << " axis " << a;
        ASSERT_EQ(own.sigma_dps, est[static_cast<size_t>(a)].sigma_dps) << k << " axis " << a;
      }
    }
  };
  expect_alone(0.0);
  expect_alone(0.0f);
}

TEST(ModelJson, PerAxisKeysAndMountingRoundTrip) {
  core::BoardModel b = core::BoardModel::uniform(test::six_gyro_model());
  b.axis[core::kAxisZ].sigma_dps[2] = 0.9;
  b.axis[core::kAxisY].rho_white = 0.04;
  b.mounting.assign(6, core::Mounting::Identity());
  b.mounting[4] = kUnderside;
  b.mounting[5](0, 1) = 0.01;  // a general matrix, written as rows
  const fs::path p = temp("model.json");
  formats::write_model(p, b, "test");
  const std::string text = slurp(p);
  EXPECT_NE(text.find("\"-y-x-z\""), std::string::npos);
  const nlohmann::json written = nlohmann::json::parse(text);
  EXPECT_TRUE(written["sigma_dps"].is_object());    // differs on z: {"x": [...], "y": [...], "z": [...]}
  EXPECT_TRUE(written["rho_white"].is_object());    // differs on y
  EXPECT_TRUE(written["q_bias_dps2"].is_array());   // shared: one list, as before
  const core::BoardModel back = formats::read_model(p);
  for (int a = 0; a < 3; ++a) EXPECT_EQ(back.axis[static_cast<size_t>(a)], b.axis[static_cast<size_t>(a)]) << a;
  ASSERT_EQ(back.mounting.size(), 6u);
  for (size_t i = 0; i < 6; ++i) EXPECT_EQ(back.mounting[i], b.mounting[i]) << i;

  auto message = [&](const std::string& json) {
    std::ofstream(p) << json;
    try {
      (void)formats::read_model(p);
    } catch (const Error& e) {
      return std::string(e.what());
    }
    return std::string("no error");
  };
  const std::string base =
      R"("dt_s":0.01,"q_bias_dps2":[1e-8,1e-8],"rho_bias":0,"rate_ar_coeff":1,)"
      R"("q_rate_dps2":1e-6,"p0_rate_dps2":1,"p0_bias_dps2":[0.01,0.01])";
  const std::string shared = base + R"(,"sigma_dps":[0.5,0.6],"rho_white":0)";
  EXPECT_NE(message("{" + shared + R"(,"mounting":["+x+y+z","+x+x+z"]})").find("mounting[1]: '+x+x+z' is not a signed permutation"), std::string::npos);
  EXPECT_NE(message("{" + shared + R"(,"mounting":["+x+y+z"]})").find("mounting has 1 entries, the model has 2 gyros"), std::string::npos);
  EXPECT_NE(message("{" + shared + R"(,"mounting":[[[1,0,0],[0,1,0],[0,0,0]],"+x+y+z"]})").find("mounting[0] is singular"), std::string::npos);
  EXPECT_NE(message("{" + base + R"(,"rho_white":0,"sigma_dps":{"x":[0.5,0.6],"y":[0.5],"z":[0.5,0.6]}})").find("axis y: q_bias_dps2 has 2 entries, sigma_dps has 1"),
            std::string::npos);
  EXPECT_NE(message("{" + base + R"(,"sigma_dps":[0.5,0.6],"rho_white":{"x":0,"y":0,"z":0,"w":0}})").find("'rho_white': per-axis keys are x, y and z, not 'w'"),
            std::string::npos);
  EXPECT_NE(message("{" + base + R"(,"sigma_dps":[0.5,0.6],"rho_white":{"x":0,"y":0}})").find("the per-axis form needs x, y and z; z is missing"),
            std::string::npos);
  EXPECT_NE(message("{" + base + R"(,"sigma_dps":[0.5,0.6],"rho_white":{"x":0,"y":"a","z":0}})").find("'rho_white'.y must be a number"), std::string::npos);
  EXPECT_EQ(message("{" + shared + "}"), "no error");  // an old file stays valid
}

// GIVEN an aligned array's samples and the same samples as four underside chips read them
// WHEN each is fused, the underside one with its mounting in model.json THEN every method
// gives the aligned array's output, byte for byte (a signed permutation is exact).
TEST(Mounting, UndersideChipsWithTheirMountingFuseAsTheAlignedArray) {
  core::SimulationSpec spec = eight_chip_board(false);
  for (auto& g : spec.gyros) g.mounting = core::Mounting::Identity();
  spec.duration_s = 60.0;
  const Capture aligned = simulate(spec);
  const size_t n = 8, count = aligned.t_s.size();
  GyroTable board, chips;
  board.gyros = chips.gyros = 8;
  board.axes = chips.axes = 3;
  board.t_s = chips.t_s = aligned.t_s;
  std::vector<double> row(3 * n);
  for (size_t k = 0; k < count; ++k) {
    for (size_t a = 0; a < 3; ++a)
      for (size_t i = 0; i < n; ++i) row[a * n + i] = aligned.axes[a][k * n + i];
    board.rate_dps.insert(board.rate_dps.end(), row.begin(), row.end());
    for (size_t i = 4; i < n; ++i) {  // chip = M^T board: chip x = -board y, chip y = -board x, chip z = -board z
      const double bx = row[i], by = row[n + i], bz = row[2 * n + i];
      row[i] = -by;
      row[n + i] = -bx;
      row[2 * n + i] = -bz;
    }
    chips.rate_dps.insert(chips.rate_dps.end(), row.begin(), row.end());
  }
  core::BoardModel model = core::ArraySimulator(spec).true_model();
  std::vector<core::Mounting> mounting(n, core::Mounting::Identity());
  for (size_t i = 4; i < n; ++i) mounting[i] = kUnderside;
  for (core::Method method : core::kAllMethods) {
    const core::BoardFactory factory(model, {method, false});
    (void)pipeline::fuse_table(board, {factory, {}, core::ThermalModel{}}, core::Arith::kDouble, temp("aligned.csv"), "aligned");
    (void)pipeline::fuse_table(chips, {factory, mounting, core::ThermalModel{}}, core::Arith::kDouble, temp("underside.csv"), "underside");
    const std::string expected = slurp(temp("aligned.csv"));
    ASSERT_GT(expected.size(), 10000u);
    EXPECT_EQ(slurp(temp("underside.csv")), expected) << core::method_name(method);
    (void)pipeline::fuse_table(chips, {factory, {}, core::ThermalModel{}}, core::Arith::kDouble, temp("unmounted.csv"), "unmounted");
    EXPECT_NE(slurp(temp("unmounted.csv")), expected) << core::method_name(method);
  }
}

// GIVEN a multi-position capture of a board with four underside chips, per-axis noise, scale
// and alignment errors, counts and a jittered clock WHEN it is identified THEN the 20 rests are
// found; each chip's white noise is recovered within its stated uncertainty; the four underside
// chips are named with their signed permutation; and the N-cornered hat, which uses the turns
// too, agrees with the static estimates within their combined uncertainty.
TEST(IdentifyMultiPosition, FindsThePosesAndRecoversEveryAxisNoise) {
  const core::SimulationSpec spec = eight_chip_board(true);
  const Capture cap = simulate(spec);
  const core::BoardModel truth = core::ArraySimulator(spec).true_model();
  core::IdentifyOptions options;
  options.detect_mounting = true;
  const core::IdentifiedModel id = core::identify_model(cap.axes, 8, 1.0 / spec.rate_hz, options);

  EXPECT_EQ(id.segments.size(), 20u);
  EXPECT_GT(id.static_s, 20 * 23.0 - 20 * 3.0);  // at most a window lost at each end of a rest
  EXPECT_LE(id.static_s, 20 * 23.0);

  ASSERT_EQ(id.mounting_checks.size(), 8u);
  for (const core::MountingCheck& m : id.mounting_checks) {
    EXPECT_TRUE(m.determined) << m.gyro;
    EXPECT_EQ(core::mounting_name(m.detected), m.gyro >= 4 ? "-y-x-z" : "+x+y+z") << m.gyro;
  }
  ASSERT_EQ(id.model.mounting.size(), 8u);
  for (size_t i = 0; i < 8; ++i) EXPECT_EQ(id.model.mounting[i], truth.mounting[i]) << i;

  int within_2sigma = 0;
  for (size_t a = 0; a < 3; ++a)
    for (size_t i = 0; i < 8; ++i) {
      const double est = id.model.axis[a].sigma_dps[i], want = truth.axis[a].sigma_dps[i];
      const double u = id.uncertainty[a].sigma_dps[i];
      EXPECT_NEAR(est, want, 3.0 * u) << "axis " << a << " gyro " << i;  // 24 values: 3 sigma keeps a fixed seed honest
      within_2sigma += std::abs(est - want) <= 2.0 * u;
      const core::HatEstimate& hat = id.hat[a];
      ASSERT_EQ(hat.sigma_dps.size(), 8u);
      EXPECT_NEAR(hat.sigma_dps[i], est, 3.0 * std::hypot(hat.sigma_1sigma_dps[i], u)) << "hat, axis " << a << " gyro " << i;
    }
  EXPECT_GE(within_2sigma, 20);  // 95 % of 24 is 22.8
  for (size_t a = 0; a < 3; ++a) EXPECT_TRUE(id.uncertainty[a].q_bias_is_upper_bound[0]) << "23 s rests cannot show a 5 deg/h floor";
}

// GIVEN the same board without the turns' correction WHEN identify does not detect THEN the
// model keeps the chips' frames, and the checks still name the four underside chips.
TEST(IdentifyMultiPosition, WithoutDetectionTheChecksStillNameTheUndersideChips) {
  const Capture cap = simulate(eight_chip_board(false));
  const core::IdentifiedModel id = core::identify_model(cap.axes, 8, 1.0 / 62.5, {});
  EXPECT_TRUE(id.model.mounting.empty());
  EXPECT_EQ(id.segments.size(), 20u);  // the segments come from the corrected frame in any case
  for (const core::MountingCheck& m : id.mounting_checks)
    EXPECT_EQ(m.detected == core::Mounting::Identity(), m.gyro < 4) << m.gyro;
}

// The N-cornered hat on white noise drawn from a known model, the board moving: every sigma
// within 3 of its stated 1-sigma, and that 1-sigma within a factor 2 of the scatter the
// closed form predicts for a MAD-based variance.
TEST(NCorneredHat, RecoversEachGyroWhileTheRateMoves) {
  core::ArrayModel m = test::gyro_model(5);
  m.q_bias_dps2.assign(5, 0.0);
  m.q_rate_dps2 = 4.0;  // a rate wandering by 2 deg/s a step: it cancels in every difference
  const test::ModelData d = test::draw_from_model(m, 40000, 17);
  const core::HatEstimate h = core::n_cornered_hat(d.samples_dps, 5);
  ASSERT_EQ(h.sigma_dps.size(), 5u);
  for (size_t i = 0; i < 5; ++i) {
    EXPECT_NEAR(h.sigma_dps[i], m.sigma_dps[i], 3.0 * h.sigma_1sigma_dps[i]) << i;
    EXPECT_LT(h.sigma_1sigma_dps[i], 0.02 * m.sigma_dps[i]) << i;
  }
  EXPECT_TRUE(core::n_cornered_hat(std::span(d.samples_dps).first(2 * 1000), 2).sigma_dps.empty());
}

// GIVEN static samples that are not white (y_k = e_k + theta e_{k-1}, theta = -0.3, as a real
// IMU's negative lag-1 correlation) WHEN identified THEN the lag-1 correlation reads
// theta / (1 + theta^2) = -0.275, the per-sample scatter sqrt(1 + theta^2) sigma_e, and sigma_dps
// the first-difference level sigma_sample sqrt(1 - r1), as docs/allan.md says it holds.
TEST(IdentifyCorrelatedSamples, ReportsTheLagOneCorrelationAndWhichSigmaTheModelHolds) {
  const double theta = -0.3, sigma_e = 0.05;
  const size_t n = 3, count = 60000;
  core::NormalSource normal(5);
  std::vector<std::vector<double>> axes(3, std::vector<double>(count * n));
  for (auto& axis : axes) {
    std::vector<double> previous(n, 0.0);
    for (size_t k = 0; k < count; ++k)
      for (size_t i = 0; i < n; ++i) {
        const double e = sigma_e * normal.next();
        axis[k * n + i] = e + theta * previous[i];
        previous[i] = e;
      }
  }
  const core::IdentifiedModel id = core::identify_model(axes, 3, 0.01, {});
  ASSERT_EQ(id.segments.size(), 1u);
  for (size_t a = 0; a < 3; ++a)
    for (size_t i = 0; i < n; ++i) {
      const double r1 = id.sample_noise[a].lag1_correlation[i], s = id.sample_noise[a].sigma_sample_dps[i];
      EXPECT_NEAR(r1, theta / (1 + theta * theta), 0.02) << a << i;  // 1-sigma about 0.005 for 60,000 samples
      EXPECT_NEAR(s / (sigma_e * std::sqrt(1 + theta * theta)), 1.0, 0.02) << a << i;
      EXPECT_NEAR(id.model.axis[a].sigma_dps[i] / (s * std::sqrt(1 - r1)), 1.0, 0.01) << a << i;
      // The mean of 100 samples: variance sigma_e^2 ((1 + theta)^2 100 - 2 theta) / 100^2;
      // 600 seconds give its sigma to 3 % (1-sigma).
      const double one_second = sigma_e * std::sqrt((1 + theta) * (1 + theta) * 100 - 2 * theta) / 100;
      EXPECT_NEAR(id.sample_noise[a].sigma_1s_mean_dps[i] / one_second, 1.0, 0.12) << a << i;
      EXPECT_EQ(id.sample_noise[a].output_step_dps[i], 0.0);  // not quantised
    }
}

// GIVEN samples in output steps of 0.05 deg/s (an ADIS16405's), at any offset, with noise
// larger or smaller than the step and a few glitches off the grid WHEN their step is sought THEN
// it is 0.05 deg/s, also past more small distinct differences than are sorted first; samples on
// no grid give 0.
TEST(IdentifyOutputStep, FindsTheGridTheSamplesLieOn) {
  core::NormalSource normal(11);
  const double step = 0.05;
  for (const double sigma : {0.3, 0.03}) {
    std::vector<double> y(100000), raw(y.size());
    for (size_t k = 0; k < y.size(); ++k) {
      raw[k] = 0.013 + sigma * normal.next();
      y[k] = 0.0071 + std::round(raw[k] / step) * step;
    }
    EXPECT_NEAR(core::output_step_dps(y), step, 1e-12) << sigma;
    for (size_t k = 0; k < y.size(); k += 2500) y[k] += 0.0123 * normal.next();  // 0.04 % glitches
    EXPECT_NEAR(core::output_step_dps(y), step, 1e-12) << sigma;
    EXPECT_EQ(core::output_step_dps(raw), 0.0) << sigma;
  }
  EXPECT_EQ(core::output_step_dps(std::vector<double>(1000, 0.25)), 0.0);  // constant: no step shows
  // 900 distinct differences below the step (0.9 %: more than the 0.8 % sorted first, fewer than
  // the 1 % allowed off the grid) still leave the step to be found past them.
  std::vector<double> z(100000, 0.0);
  for (size_t k = 1; k < z.size(); ++k) z[k] = z[k - 1] + (k <= 900 ? 1e-7 * static_cast<double>(k) : (k % 2 ? step : -step));
  EXPECT_NEAR(core::output_step_dps(z), step, 1e-12);
}

// A board that never rests 10 s is refused, saying what capture identify needs.
TEST(IdentifyMultiPosition, ABoardThatNeverRestsIsRefusedWithWhatItNeeds) {
  core::SimulationSpec spec = eight_chip_board(false);
  core::MotionSegment sine;
  sine.kind = core::MotionKind::kSine;
  sine.amplitude_dps = 20.0;
  sine.frequency_hz = 0.2;
  sine.axes_mask = 7;
  spec.motion = {sine};
  spec.duration_s = 120.0;
  try {
    (void)core::identify_model(simulate(spec).axes, 8, 1.0 / 62.5, {});
    FAIL() << "identified a board that never rests";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("the board never rests for 10 s on end"), std::string::npos) << e.what();
  }
}
