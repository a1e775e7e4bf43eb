// The simulation spec reader (docs/simulator.md) on specs a user got wrong.
#include <gtest/gtest.h>
#include <unistd.h>

#include <array>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <string>
#include <utility>
#include <vector>

#include "gyrofuse/base/error.hpp"
#include "gyrofuse/core/simulator.hpp"
#include "gyrofuse/formats/model_json.hpp"

namespace fs = std::filesystem;
using namespace gyrofuse;

namespace {

fs::path scratch(const std::string& name) {
  return fs::temp_directory_path() / ("gyrofuse_spec_" + std::to_string(::getpid()) + "_" + name);
}

/// The message of the bad-input error reading `text` as a spec raises, or "" when it reads.
std::string spec_error(const fs::path& spec, const std::string& text) {
  std::ofstream(spec) << text;
  try {
    (void)formats::read_simulation_spec(spec);
  } catch (const Error& e) {
    EXPECT_EQ(e.kind(), ErrorKind::kBadInput);
    return e.what();
  }
  return "";
}

}  // namespace

// GIVEN a simulation spec whose thermal profile is malformed, or whose turntable CSV is missing,
// WHEN read THEN the error names the spec file and the key as well as the profile or the CSV
// (found by fuzzing: the profile's error named only its text).
TEST(SimulationSpec, NamesItselfAndTheKeyWhenAProfileOrFileItNamesIsBad) {
  const fs::path spec = scratch("bad_file.json");
  const std::string gyro = R"("gyros": [{"arw_deg_per_sqrt_h": 3.3}])";
  const std::vector<std::pair<std::string, std::string>> cases = {
      {R"("thermal": {"profile": "cy&le:-10:50:60:2"})", ": thermal.profile: thermal profile 'cy&le:-10:50:60:2': expected soak:T"},
      {R"("motion": [{"kind": "table", "table_csv": "no_such_table.csv"}])", ": motion[0].table_csv: "},
      {R"("thermal": {"profile": "no_such_profile.csv"})", ": thermal.profile: "}};
  for (const auto& [key, expected] : cases) {
    const std::string error = spec_error(spec, R"({"rate_hz": 10, "duration_s": 30, )" + key + ", " + gyro + "}");
    EXPECT_EQ(error.rfind(spec.string() + expected, 0), 0u) << key << ": " << error;
  }
}

// GIVEN seeds that are not whole numbers a uint64 holds (found by fuzzing: 3.3e122 converted
// with undefined behaviour) WHEN read THEN each is an error naming the key and the range;
// the largest uint64 reads exactly.
TEST(SimulationSpec, ASeedMustBeAWholeNumberItsTypeHolds) {
  const fs::path spec = scratch("seed.json");
  const auto with_seed = [](const std::string& seed) {
    return R"({"rate_hz": 10, "duration_s": 30, "seed": )" + seed + R"(, "gyros": [{"arw_deg_per_sqrt_h": 3.3}]})";
  };
  for (const std::string seed : {"3.3e122", "-1", "2.5", "18446744073709551616"})
    EXPECT_EQ(spec_error(spec, with_seed(seed)), spec.string() + ": 'seed' must be a whole number in 0..18446744073709551615") << seed;
  EXPECT_EQ(spec_error(spec, with_seed("18446744073709551615")), "");
  EXPECT_EQ(formats::read_simulation_spec(spec).seed, 18446744073709551615ull);
}

// GIVEN the filtered presets and specs with a malformed lowpass WHEN read THEN the presets give
// their filters (and the ADIS16405 its 0.05 deg/s output steps), and each error names the key.
TEST(SimulationSpec, TheLowPassKeyAndTheFilteredPresets) {
  const fs::path presets = fs::path(GYROFUSE_SOURCE_DIR) / "assets" / "presets";
  const core::SimulationSpec dlpf = formats::read_simulation_spec(presets / "mpu3300-dlpf20.json");
  EXPECT_EQ(dlpf.lowpass.kind, core::LowPassSpec::Kind::kFirstOrder);
  EXPECT_EQ(dlpf.lowpass.cutoff_hz, 20.0);
  EXPECT_EQ(dlpf.gyros.size(), 6u);
  core::SimulationSpec adis = formats::read_simulation_spec(presets / "adis16405-imu.json");
  EXPECT_EQ(adis.gyros.size(), 1u);
  EXPECT_EQ(adis.gyro_part, "ADIS16405");
  adis.duration_s = 10.0;
  core::ArraySimulator sim(adis);
  std::vector<double> m(3);
  std::array<double, 3> truth{};
  double t = 0.0;
  while (sim.next(t, truth, m))
    for (double v : m) EXPECT_NEAR(v / 0.05, std::round(v / 0.05), 1e-9);
  const fs::path spec = scratch("lowpass.json");
  const std::string head = R"({"gyros": [{"arw_deg_per_sqrt_h": 1}], "lowpass": )";
  EXPECT_NE(spec_error(spec, head + R"({"kind": "butterworth"}})").find("lowpass: 'kind' must be \"first-order\" or \"bartlett\""),
            std::string::npos);
  EXPECT_NE(spec_error(spec, head + R"({"kind": "first-order"}})").find("lowpass: a first-order filter needs 'cutoff_hz'"), std::string::npos);
  EXPECT_NE(spec_error(spec, head + R"({"kind": "bartlett", "taps": 0}})").find("lowpass.taps must be in [1, 1024]"), std::string::npos);
  EXPECT_NE(spec_error(spec, head + R"({"kind": "bartlett", "taps": 2, "order": 3}})").find("lowpass: unknown key 'order'"), std::string::npos);
  EXPECT_EQ(spec_error(spec, head + R"({"kind": "bartlett", "taps": 2}})"), "");
}
