// gyrofuse demo end to end: the emulated L3G4200D board over a real pty, the serial capture,
// the report. What the README promises a newcomer, checked on what the demo writes.
#include <gtest/gtest.h>
#include <unistd.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <regex>

#include "png_image.hpp"
#include "process.hpp"

namespace fs = std::filesystem;
using nlohmann::json;

namespace {

double method_value(const json& summary, const std::string& method, const char* key) {
  for (const auto& m : summary["methods"])
    if (m["method"] == method) return m[key]["value"].get<double>();
  ADD_FAILURE() << "no method " << method;
  return NAN;
}

/// The ground reference on the demo programme (issue 13's targets): static at most 5 % and
/// dynamic at most 12 % of raw, against 50 % for the BLUE. This seed measures 0.84 % and 3.6 %;
/// the bounds are the targets, not the measurement, so a change that loses the adaptive noise
/// (smoother-fixed measures 5.5 % and 14.3 %) fails here.
void expect_ground_reference_targets(const json& s) {
  EXPECT_LT(method_value(s, "smoother", "static_pct_of_raw"), 5.0);
  EXPECT_LT(method_value(s, "smoother", "dynamic_pct_of_raw"), 12.0);
  EXPECT_LT(method_value(s, "smoother-fixed", "dynamic_pct_of_raw"), method_value(s, "kf-sequential fitted", "dynamic_pct_of_raw"));
  EXPECT_EQ(s["best_ground_reference"]["method"], "smoother");
  // The sweep brackets the fit: the curve of each swept method passes through its fitted row.
  ASSERT_EQ(s["frontier"]["smoother_fixed"].size(), 7u);
  EXPECT_DOUBLE_EQ(s["frontier"]["smoother_fixed"][3]["dynamic_pct_of_raw"]["value"].get<double>(),
                   method_value(s, "smoother-fixed", "dynamic_pct_of_raw"));
  EXPECT_DOUBLE_EQ(s["frontier"]["kf_sequential"][3]["static_pct_of_raw"]["value"].get<double>(),
                   method_value(s, "kf-sequential fitted", "static_pct_of_raw"));
}

}  // namespace

// GIVEN nothing but the built tool WHEN `gyrofuse demo --out DIR` runs THEN it exits 0, prints
// where the report is and a two-line summary, and the report is whole: every frame of the
// 400 s board arrived over the pty with no CRC failure or gap, the errors are against the
// simulator's truth, the float32 firmware matches the float32 reference exactly, the methods
// rank as the theory says in the static segment, and every figure the page shows is a PNG.
TEST(Demo, EmulatesCapturesAndReportsTheBoard) {
  const fs::path out = fs::temp_directory_path() / ("gyrofuse_demo_" + std::to_string(::getpid())), log = out.string() + ".log";
  fs::remove_all(out);
  const pid_t pid = gyrofuse::test::spawn({"demo", "--out", out.string()}, log);
  ASSERT_EQ(gyrofuse::test::wait_exit(pid), 0);
  std::ifstream in_log(log);
  const std::string printed((std::istreambuf_iterator<char>(in_log)), std::istreambuf_iterator<char>());
  // The product's answer comes first: the verdict against the preset's shipped spec, with the
  // limit a 400 s capture cannot reach (bias instability needs hours) listed as not checked.
  EXPECT_EQ(printed.find("demo verdict: PASS against \"L3G4200D six-gyro board\""), printed.find("demo verdict:")) << printed;
  EXPECT_NE(printed.find("demo verdict: PASS"), std::string::npos) << printed;
  EXPECT_NE(printed.find("  not checked fused_bias_instability_deg_per_h: needs 7200 s"), std::string::npos) << printed;
  EXPECT_NE(printed.find("  pass fused_rate_precision_dps = "), std::string::npos) << printed;
  std::smatch where;
  ASSERT_TRUE(std::regex_search(printed, where, std::regex("demo report: (\\S+index\\.html)"))) << printed;
  EXPECT_EQ(fs::path(where[1].str()), fs::absolute(out / "report" / "index.html"));
  EXPECT_NE(printed.find("  link: 440 frames"), std::string::npos) << printed;  // 400 science + 40 housekeeping
  EXPECT_NE(printed.find("  turntable RMS error (deg/s): raw"), std::string::npos) << printed;

  std::ifstream in(out / "report" / "summary.json");
  const json s = json::parse(in);
  EXPECT_EQ(s["verdict"]["result"], "PASS");
  // Static: the 300 s at rest and the programme's first 5 s at 0 deg/s, less 10 s of settling;
  // none of the programme's later plateaus holds for more than 10 s.
  EXPECT_NEAR(s["static_duration"]["value"].get<double>(), 295.0, 0.015);
  EXPECT_EQ(s["input"]["samples"].get<int>(), 40000);  // 400 s at 100 Hz
  EXPECT_EQ(s["link"]["frames_rejected_crc"].get<int>(), 0);
  EXPECT_EQ(s["link"]["sequence_gaps"].get<int>(), 0);
  EXPECT_EQ(s["error_reference"], "truth");
  EXPECT_NE(s["truth_source"].get<std::string>().find("truth.csv, the capture's own"), std::string::npos);  // found, not passed
  EXPECT_EQ(s["onboard_vs_reference"]["rms"]["value"].get<double>(), 0.0);
  EXPECT_EQ(s["onboard_vs_reference"]["max"]["value"].get<double>(), 0.0);
  const double raw = s["raw_rms_error"]["static"]["value"].get<double>();
  const double mean = method_value(s, "mean", "static_rms_error");
  const double kf = method_value(s, "kf-sequential", "static_rms_error");
  // The mean of six gyros with white-noise correlation rho: sigma^2 (1 + 5 rho) / 6. Within 5 %:
  // about 1e5 static samples per gyro (3 axes) pin each RMS to 0.2 %, and the biases add a little.
  const double rho = s["theory"]["rho_white_estimated"].get<double>();
  EXPECT_NEAR(mean / raw, std::sqrt((1.0 + 5.0 * rho) / 6.0), 0.05 * std::sqrt((1.0 + 5.0 * rho) / 6.0));
  EXPECT_LT(kf, mean);
  EXPECT_LT(method_value(s, "kf-dynamic", "dynamic_rms_error"), s["raw_rms_error"]["dynamic"]["value"].get<double>());

  // The board runs kf-sequential in float32: its 1 Hz outputs have the reference's error
  // distribution, so the 1-sigma of the on-board row matches kf-sequential's. About 400
  // samples, correlated over the filter's few-second time constant: 20 % is a wide bound.
  for (const char* axis : {"x", "y", "z"}) {
    double board = NAN, reference = NAN;
    for (const auto& row : s["table2"]) {
      if (row["axis"] != axis) continue;
      if (row["source"] == "on-board (1 Hz)") board = row["rate_precision_1sigma"]["value"].get<double>();
      if (row["source"] == "kf-sequential") reference = row["rate_precision_1sigma"]["value"].get<double>();
    }
    EXPECT_NEAR(board / reference, 1.0, 0.2) << axis;
  }

  // The preset's rate is a random walk, so kf-sequential has no steady state: the report says
  // so instead of dropping the row in silence.
  ASSERT_EQ(s["methods_not_run"].size(), 1u);
  EXPECT_EQ(s["methods_not_run"][0]["method"], "kf-sequential steady");
  EXPECT_NE(s["methods_not_run"][0]["reason"].get<std::string>().find("rate_ar_coeff"), std::string::npos);
  EXPECT_EQ(s["methods"].size(), 9u);

  expect_ground_reference_targets(s);

  std::ifstream in_html(out / "report" / "index.html");
  const std::string html((std::istreambuf_iterator<char>(in_html)), std::istreambuf_iterator<char>());
  const std::regex img("<img src=\"([^\"]+)\"");
  int figures = 0;
  for (auto it = std::sregex_iterator(html.begin(), html.end(), img); it != std::sregex_iterator(); ++it, ++figures) {
    const auto png = gyrofuse::test::read_png(out / "report" / (*it)[1].str());
    EXPECT_EQ(png.width, 1600) << (*it)[1].str();
    EXPECT_EQ(png.height, 900) << (*it)[1].str();
  }
  // time series, Allan, residual, link health, comparison, frontier, histogram, and the rate transfer
  // about x: the demo's truth rests and turns the table about x, so the report calibrates x.
  EXPECT_EQ(figures, 8);
  EXPECT_TRUE(s["calibration"]["fitted"].get<bool>()) << s["calibration"].dump();
  EXPECT_EQ(s["calibration"]["board_axes_turned"], (json{{"x", true}, {"y", false}, {"z", false}}));
  EXPECT_NE(html.find("src=\"calibration_residual_x.png\""), std::string::npos);
}
