// Static segments without a truth: core::find_static_segments on constructed series, and a
// report of a capture that rests and then moves, whose static statistics must be those of the
// rest and not of the motion.
#include <gtest/gtest.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>

#include "gyrofuse/core/segments.hpp"
#include "gyrofuse/core/simulator.hpp"

namespace fs = std::filesystem;
using namespace gyrofuse;

namespace {

constexpr double kDt = 0.01;

/// Poses of `pose_s` at the given rates, with `turn_s` turns of 45 deg/s peak between, plus
/// white noise of sigma_dps.
std::vector<double> multi_position(const std::vector<double>& rates_dps, double pose_s, double turn_s, double sigma_dps) {
  core::NormalSource normal(11);
  std::vector<double> y;
  for (size_t p = 0; p < rates_dps.size(); ++p) {
    for (int k = 0; k < static_cast<int>(pose_s / kDt); ++k) y.push_back(rates_dps[p] + sigma_dps * normal.next());
    if (p + 1 == rates_dps.size()) break;
    for (int k = 0; k < static_cast<int>(turn_s / kDt); ++k)
      y.push_back(45.0 * std::sin(M_PI * k * kDt / turn_s) + sigma_dps * normal.next());
  }
  return y;
}

}  // namespace

TEST(StaticSegments, EachPoseOfAMultiPositionTestIsOneSegmentAtItsOwnRate) {
  // GIVEN three 23 s poses at Earth-rate-sized rates with 2 s turns between, noise 0.25 deg/s
  const std::vector<double> rates = {0.004, -0.003, 0.0021};
  const std::vector<double> y = multi_position(rates, 23.0, 2.0, 0.25);
  const auto segments = core::find_static_segments(y, kDt);
  // THEN one segment per pose, its ends within one 1 s window of the pose's, at the pose's rate
  ASSERT_EQ(segments.size(), 3u);
  for (size_t p = 0; p < 3; ++p) {
    const double start_s = static_cast<double>(p) * 25.0, end_s = start_s + 23.0;
    EXPECT_NEAR(static_cast<double>(segments[p].first) * kDt, start_s, 1.0) << p;
    EXPECT_NEAR(static_cast<double>(segments[p].last) * kDt, end_s, 1.0) << p;
    const double n = static_cast<double>(segments[p].last - segments[p].first);
    EXPECT_NEAR(segments[p].rate_dps, rates[p], 4.0 * 0.25 / std::sqrt(n)) << p;  // 4 standard errors
  }
}

namespace {
/// 1.4826 MAD of the finite first differences over sqrt(2), by nth_element over all of them.
double white_sigma_in_memory(const std::vector<double>& y) {
  std::vector<double> d;
  for (std::size_t k = 1; k < y.size(); ++k)
    if (std::isfinite(y[k]) && std::isfinite(y[k - 1])) d.push_back(std::abs(y[k] - y[k - 1]));
  std::nth_element(d.begin(), d.begin() + static_cast<std::ptrdiff_t>(d.size() / 2), d.end());
  return 1.4826 * d[d.size() / 2] / std::sqrt(2.0);
}
}  // namespace

// The noise scale is the exact median of the differences, found in passes with a bounded
// count: for Gaussian noise with gaps (the median's bin is kept and selected in), and for a
// quantised series whose median bin holds millions of equal differences (the bin is refined
// down to one bit pattern, where every value is that value).
TEST(StaticSegments, TheNoiseScaleIsTheExactMedianOfTheDifferences) {
  core::NormalSource normal(5);
  std::vector<double> gaussian(1000000);
  for (double& v : gaussian) v = 0.02 * normal.next();
  for (std::size_t k = 1000; k < 1200; ++k) gaussian[k] = NAN;
  std::vector<double> quantised(6000000);  // 43 % of its differences are one step: 2.6 M, beyond the 2^21 kept
  for (double& v : quantised) v = 0.0175 * std::round(normal.next());
  for (const std::vector<double>* y : {&gaussian, &quantised})
    EXPECT_EQ(core::white_sigma(core::SpanReader<double>(*y)), white_sigma_in_memory(*y));
  EXPECT_TRUE(std::isnan(core::white_sigma(core::SpanReader<double>(std::vector<double>{1.0, NAN, 2.0}))));
}

TEST(StaticSegments, WhiteNoiseIsOneSegmentAndMotionIsNone) {
  core::NormalSource normal(12);
  std::vector<double> still(6000), moving(6000);
  for (size_t k = 0; k < still.size(); ++k) {
    still[k] = 0.6 * normal.next();
    moving[k] = 20.0 * std::sin(2.0 * M_PI * 0.2 * static_cast<double>(k) * kDt) + 0.6 * normal.next();
  }
  // At 100 Hz and at 10 Hz (where a 1 s window would hold too few samples to test a 1-sigma).
  for (const double dt_s : {kDt, 0.1}) {
    const auto s = core::find_static_segments(still, dt_s);
    ASSERT_EQ(s.size(), 1u) << dt_s;
    EXPECT_EQ(s[0].first, 0u);
    EXPECT_EQ(s[0].last, still.size());
  }
  EXPECT_TRUE(core::find_static_segments(moving, kDt).empty());
}

// GIVEN a capture that rests for 60 s and then follows a 20 deg/s sine, with no truth file
// WHEN it is reported THEN the static statistics come from the rest alone: the fused precision
// equals the one measured against the true rate over the same slots (both are the spread about
// the mean), not the sine's spread, and summary.json says which segments were used.
TEST(StaticSegments, AReportWithoutATruthMeasuresWhereTheBoardRests) {
  const fs::path dir = fs::temp_directory_path() / ("gyrofuse_segments_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  fs::create_directories(dir);
  nlohmann::json preset;
  std::ifstream(fs::path(GYROFUSE_SOURCE_DIR) / "assets" / "presets" / "l3g4200d-array.json") >> preset;
  preset["duration_s"] = 120;
  preset["motion"] = {{{"kind", "static"}, {"duration_s", 60}}, {{"kind", "sine"}, {"amplitude_dps", 20}, {"frequency_hz", 0.2}}};
  std::ofstream(dir / "rest-then-sine.json") << preset.dump();
  const std::string exe = GYROFUSE_EXE, d = dir.string();
  auto run = [](const std::string& cmd) { return std::system((cmd + " > /dev/null 2>&1").c_str()); };
  ASSERT_EQ(run(exe + " simulate --preset " + d + "/rest-then-sine.json --out " + d + "/data.csv --truth " + d + "/truth.csv --model-out " +
                d + "/model.json"),
            0);
  ASSERT_EQ(run(exe + " report " + d + "/data.csv --model " + d + "/model.json --out " + d + "/plain"), 0);
  ASSERT_EQ(run(exe + " report " + d + "/data.csv --model " + d + "/model.json --truth " + d + "/truth.csv --out " + d + "/truth"), 0);
  auto summary = [&](const char* which) {
    std::ifstream in(dir / which / "summary.json");
    return nlohmann::json::parse(in);
  };
  const nlohmann::json plain = summary("plain"), truth = summary("truth");
  EXPECT_EQ(plain["error_reference"], "static segments");
  // x rests 60 s, y and z all 120 s (the sine drives x), less 10 s of settling each.
  for (const auto& axis : plain["static_segments"]) {
    EXPECT_EQ(axis["segments"].get<int>(), 1) << axis.dump();
    EXPECT_NEAR(axis["static"]["value"].get<double>(), axis["axis"] == "x" ? 50.0 : 110.0, 0.015) << axis.dump();
  }
  // The truth's static slots are the same but one: the sine starts at 0 deg/s, so the truth
  // stays constant one sample longer. One slot in 5000 moves a 1-sigma by about 1e-4.
  const double p = plain["metrics"]["fused_rate_precision_dps"]["value"].get<double>();
  EXPECT_NEAR(p, truth["metrics"]["fused_rate_precision_dps"]["value"].get<double>(), 1e-3 * p);
  EXPECT_LT(p, 0.2);  // the sine's spread is 14 deg/s
  EXPECT_TRUE(truth["static_segments"].is_null());
}
