// Golden regression, as PX4 does it: a recorded capture (tests/golden/capture, 20 s of the
// emulated L3G4200D board, seed 424242) is reported, and summary.json is compared field by field
// with tests/golden/summary-expected.json. Regenerate after an intended change with
//   GYROFUSE_UPDATE_GOLDEN=1 build/tests/gyrofuse_tests --gtest_filter=Golden.*
// and review the diff before committing it.
#include <gtest/gtest.h>
#include <unistd.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>

namespace fs = std::filesystem;
using nlohmann::json;

namespace {

/// The fields that pin the behaviour: link accounting exactly, numbers to a relative 1e-6
/// (the same code on another compiler or CPU may round the last digits differently).
json extract(const json& s) {
  json g;
  g["link"] = s["link"];
  g["link"].erase("start_utc");
  g["input"] = {{"samples", s["input"]["samples"]}, {"sha256", s["input"]["sha256"]}, {"gaps_samples", s["input"]["gaps_samples"]}};
  g["model_source"] = s["model"]["source"];
  g["raw_rms_error"] = s["raw_rms_error"];
  for (const auto& m : s["methods"])
    g["methods"][m["method"].get<std::string>()] = {{"static_rms_error", m["static_rms_error"]["value"]},
                                                    {"dynamic_rms_error", m["dynamic_rms_error"]["value"]}};
  for (const auto& r : s["table2"])
    g["table2"][r["axis"].get<std::string>() + " " + r["source"].get<std::string>()] = {
        {"bias", r["bias"]["value"]}, {"rate_precision_1sigma", r["rate_precision_1sigma"]["value"]}, {"arw", r["arw"]["value"]}};
  g["metrics"] = s["metrics"];
  g["onboard_vs_reference"] = s["onboard_vs_reference"];
  g["verdict"] = s["verdict"]["result"];
  return g;
}

void compare(const json& expected, const json& actual, const std::string& path) {
  if (expected.is_object()) {
    ASSERT_TRUE(actual.is_object()) << path;
    for (const auto& [k, v] : expected.items()) {
      ASSERT_TRUE(actual.contains(k)) << path << "." << k << " missing";
      compare(v, actual[k], path + "." + k);
    }
    EXPECT_EQ(expected.size(), actual.size()) << path;
  } else if (expected.is_number_float()) {
    ASSERT_TRUE(actual.is_number()) << path;
    const double e = expected.get<double>(), a = actual.get<double>();
    EXPECT_LE(std::abs(a - e), 1e-6 * std::abs(e) + 1e-12) << path << ": expected " << e << ", got " << a;
  } else {
    EXPECT_EQ(expected, actual) << path;
  }
}

}  // namespace

TEST(Golden, RecordedCaptureReportMatchesTheCheckedInSummary) {
  const fs::path golden = fs::path(GYROFUSE_SOURCE_DIR) / "tests" / "golden";
  const fs::path out = fs::temp_directory_path() / ("gyrofuse_golden_" + std::to_string(::getpid()));
  fs::remove_all(out);
  const std::string cmd = std::string(GYROFUSE_EXE) + " report " + (golden / "capture").string() + " --out " + out.string() +
                          " > /dev/null 2>&1";
  ASSERT_EQ(std::system(cmd.c_str()), 0);
  std::ifstream in(out / "summary.json");
  const json actual = extract(json::parse(in));
  const fs::path expected_path = golden / "summary-expected.json";
  if (std::getenv("GYROFUSE_UPDATE_GOLDEN")) {
    std::ofstream(expected_path) << actual.dump(2) << '\n';
    GTEST_SKIP() << "golden file rewritten: " << expected_path;
  }
  std::ifstream ein(expected_path);
  ASSERT_TRUE(ein) << expected_path;
  compare(json::parse(ein), actual, "summary");
}
