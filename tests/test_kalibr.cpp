// Kalibr's imu.yaml: the unit conversions in closed form, a simulated gyro of known N and K read
// back in SI units within the identification's stated uncertainty, and the files identify writes.
#include <fmt/format.h>
#include <gtest/gtest.h>
#include <unistd.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <numbers>
#include <sstream>

#include "gyrofuse/core/identify.hpp"
#include "gyrofuse/core/simulator.hpp"
#include "gyrofuse/formats/kalibr.hpp"
#include "process.hpp"

namespace fs = std::filesystem;
using namespace gyrofuse;

namespace {

constexpr double kArwDegPerSqrtH = 3.0, kRrwDegPerHPerSqrtH = 3000.0;

/// One gyro, white rate noise and a bias random walk only, at rest, 4000 s at 100 Hz: the
/// Allan deviation crosses from its -1/2 to its +1/2 line near tau = sqrt(3) N / K = 19 s.
std::vector<std::vector<double>> one_gyro(std::uint64_t seed) {
  core::SimulationSpec s;
  s.rate_hz = 100.0;
  s.duration_s = 4000.0;
  s.seed = seed;
  core::GyroNoiseSpec g;
  g.arw_deg_per_sqrt_h.fill(kArwDegPerSqrtH);
  g.rrw_deg_per_h_per_sqrt_h.fill(kRrwDegPerHPerSqrtH);
  s.gyros.push_back(g);
  core::ArraySimulator sim(s);
  std::vector<std::vector<double>> axes(3);
  std::vector<double> m(3);
  std::array<double, 3> truth{};
  double t = 0.0;
  while (sim.next(t, truth, m))
    for (std::size_t a = 0; a < 3; ++a) axes[a].push_back(m[a]);
  return axes;
}

/// The number after "key:" in a YAML file.
double yaml_number(const fs::path& file, const std::string& key) {
  std::ifstream in(file);
  for (std::string line; std::getline(in, line);)
    if (line.rfind(key + ":", 0) == 0) return std::stod(line.substr(key.size() + 1));
  return NAN;
}

}  // namespace

TEST(Kalibr, DensitiesAreTheIeeeTermsInSiUnits) {
  // 1 rad/s/sqrt(Hz) = (180/pi) deg * 60 / sqrt(h); 1 rad/s^2/sqrt(Hz) = (180/pi) deg * 216000 / h^(3/2).
  EXPECT_NEAR(core::arw_rad_per_s_per_sqrt_hz(60.0 * 180.0 / std::numbers::pi), 1.0, 1e-15);
  EXPECT_NEAR(core::rrw_rad_per_s2_per_sqrt_hz(216000.0 * 180.0 / std::numbers::pi), 1.0, 1e-15);
}

// GIVEN a simulated gyro with known N and K WHEN it is identified THEN Kalibr's two densities
// are the known ones in SI units within 2 sigma of the identification's own uncertainty (the
// relative 1 sigma of the reading times the true value: the estimator's spread), on every axis
// that shows the +1/2 line (all 60 channels of seeds 11-30 did, and 2 sigma held on all 60; the
// normalised errors' RMS was 0.73 for K and 0.35 for N), and the file holds the largest axis.
TEST(Kalibr, AKnownGyroGivesItsDensitiesWithinTheStatedUncertainty) {
  const double n_true = kArwDegPerSqrtH * std::numbers::pi / 180.0 / 60.0;
  const double k_true = kRrwDegPerHPerSqrtH * std::numbers::pi / 180.0 / 216000.0;
  for (std::uint64_t seed : {11u, 12u, 13u}) {
    SCOPED_TRACE(seed);
    const core::IdentifiedModel id = core::identify_model(one_gyro(seed), 1, 0.01, {});
    const formats::KalibrSet set = formats::kalibr_set(id);
    ASSERT_EQ(set.gyros.size(), 1u);
    int k_seen = 0;
    for (const auto& r : set.gyros[0].axes) {
      ASSERT_TRUE(r.arw_deg_per_sqrt_h);
      const double n = core::arw_rad_per_s_per_sqrt_hz(r.arw_deg_per_sqrt_h->value);
      EXPECT_NEAR(n, n_true, 2.0 * r.arw_deg_per_sqrt_h->rel_uncertainty * n_true);
      if (!r.rrw_deg_per_h_per_sqrt_h || r.rrw_deg_per_h_per_sqrt_h->upper_bound) continue;
      ++k_seen;
      const double k = core::rrw_rad_per_s2_per_sqrt_hz(r.rrw_deg_per_h_per_sqrt_h->value);
      EXPECT_NEAR(k, k_true, 2.0 * r.rrw_deg_per_h_per_sqrt_h->rel_uncertainty * k_true);
    }
    EXPECT_GE(k_seen, 2);
    const formats::KalibrDensities d = formats::kalibr_densities(set.gyros[0]);
    EXPECT_FALSE(d.random_walk_from_model);
    EXPECT_NEAR(d.noise_density_rad_s_sqrt_hz, n_true, 2.0 * d.noise_density_rel_1sigma * n_true);
    EXPECT_NEAR(d.random_walk_rad_s2_sqrt_hz, k_true, 2.0 * d.random_walk_rel_1sigma * k_true);
    // One gyro: the BLUE is the gyro itself.
    EXPECT_DOUBLE_EQ(formats::kalibr_densities(set.fused).noise_density_rad_s_sqrt_hz, d.noise_density_rad_s_sqrt_hz);
  }
}

// GIVEN a short six-gyro capture WHEN identify writes Kalibr files THEN there is one for the
// fused output and one per gyro, with the fused density below every gyro's, the model's random
// walk said to stand in for K, and the accelerometer keys left for the user.
TEST(Kalibr, IdentifyWritesTheFusedOutputAndEveryGyro) {
  const fs::path dir = fs::temp_directory_path() / ("gyrofuse_kalibr_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  fs::create_directories(dir);
  const std::string exe = GYROFUSE_EXE;
  ASSERT_EQ(test::shell(exe + " simulate --preset l3g4200d-array --duration 120 --out " + (dir / "d.csv").string()).code, 0);
  const auto r = test::shell(exe + " identify " + (dir / "d.csv").string() + " --out " + (dir / "m.json").string() + " --kalibr " +
                             (dir / "imu.yaml").string());
  ASSERT_EQ(r.code, 0) << r.out;
  const double fused = yaml_number(dir / "imu.yaml", "gyroscope_noise_density");
  EXPECT_TRUE(std::isfinite(fused));
  for (int i = 1; i <= 6; ++i) {
    const fs::path g = dir / ("imu_gyro" + std::to_string(i) + ".yaml");
    EXPECT_GT(yaml_number(g, "gyroscope_noise_density"), 1.5 * fused) << g;  // six gyros: ~sqrt(6 / 1.5) lower
    EXPECT_EQ(yaml_number(g, "update_rate"), 100.0);
    EXPECT_GT(yaml_number(g, "gyroscope_random_walk"), 0.0);
  }
  std::ifstream in(dir / "imu.yaml");
  std::stringstream text;
  text << in.rdbuf();
  EXPECT_NE(text.str().find("rostopic: /imu0"), std::string::npos);
  EXPECT_NE(text.str().find("# accelerometer_noise_density:"), std::string::npos);
  EXPECT_NE(text.str().find("fusion model's bias random walk"), std::string::npos);
  EXPECT_TRUE(std::isnan(yaml_number(dir / "imu.yaml", "accelerometer_noise_density")));
  fs::remove_all(dir);
}

// GIVEN the golden capture WHEN it is reported THEN imu.yaml holds the BLUE row's largest ARW of
// summary.json's Table 2 in rad/s/sqrt(Hz), and each imu_gyro<i>.yaml gyro i's.
TEST(Kalibr, EveryReportWritesTheNoiseModelsOfItsTable2) {
  const fs::path out = fs::temp_directory_path() / ("gyrofuse_kalibr_report_" + std::to_string(::getpid()));
  fs::remove_all(out);
  const auto r = test::shell(std::string(GYROFUSE_EXE) + " report " GYROFUSE_SOURCE_DIR "/tests/golden/capture --out " + out.string());
  ASSERT_EQ(r.code, 0) << r.out;
  std::ifstream in(out / "summary.json");
  const auto summary = nlohmann::json::parse(in);
  std::map<std::string, double> largest_arw;
  for (const auto& row : summary["table2"])
    if (row["arw"]["value"].is_number())
      largest_arw[row["source"].get<std::string>()] =
          std::max(largest_arw[row["source"].get<std::string>()], row["arw"]["value"].get<double>());
  ASSERT_TRUE(largest_arw.count("blue"));
  const auto density = [](double arw) { return std::stod(fmt::format("{:.6e}", core::arw_rad_per_s_per_sqrt_hz(arw))); };
  EXPECT_EQ(yaml_number(out / "imu.yaml", "gyroscope_noise_density"), density(largest_arw["blue"]));
  for (int i = 1; i <= 6; ++i)
    EXPECT_EQ(yaml_number(out / ("imu_gyro" + std::to_string(i) + ".yaml"), "gyroscope_noise_density"),
              density(largest_arw["gyro " + std::to_string(i)]))
        << i;
  fs::remove_all(out);
}
