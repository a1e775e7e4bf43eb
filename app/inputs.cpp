#include <fmt/format.h>

#include <cmath>
#include <cstdlib>

#include "app.hpp"
#include "gyrofuse/core/fusion.hpp"
#include "gyrofuse/base/error.hpp"

namespace gyrofuse::app {

std::vector<std::string> method_choices() {
  std::vector<std::string> names;
  for (core::Method m : core::kAllMethods) names.emplace_back(core::method_name(m));
  names.emplace_back("smoother");
  names.emplace_back("smoother-fixed");
  return names;
}

std::optional<reports::LiveOptions> live_options(const std::string& dir, double interval_s) {
  if (dir.empty()) return std::nullopt;
  return reports::LiveOptions{dir, interval_s, std::filesystem::read_symlink("/proc/self/exe")};
}

void add_live_options(CLI::App& command, std::string& dir, double& interval_s, const std::string& dir_help) {
  command.add_option("--live", dir, dir_help);
  command.add_option("--live-interval", interval_s, "Seconds between refreshes of the live page")
      ->check(CLI::Range(1.0, 3600.0))
      ->capture_default_str();
}

void add_csv_options(CLI::App& command, formats::CsvReadOptions& options) {
  command
      .add_option_function<std::string>(
          "--delimiter",
          [&options](const std::string& name) {
            options.delimiter = name == "tab" ? '\t' : name.front();
          },
          "Column separator of a CSV input: ',', ';' or tab (default: detected from the header)")
      ->check(CLI::IsMember({",", ";", "tab"}));
  command.add_option("--lsb-dps", options.lsb_dps, "Rates of a CSV input in counts: deg/s per count (the gyro's LSB)")
      ->check(CLI::PositiveNumber);
  command
      .add_option_function<std::string>(
          "--time-unit",
          [&options](const std::string& unit) {
            options.time_unit_s = unit == "ns" ? 1e-9 : unit == "us" ? 1e-6 : unit == "ms" ? 1e-3 : 1.0;
          },
          "Unit of a CSV input's time column: s (default), ms, us or ns")
      ->check(CLI::IsMember({"s", "ms", "us", "ns"}));
  command.add_option("--input", options.joined_inputs,
                     "Another file (several EuRoC imu0.csv of one rig) whose gyros join INPUT's as one array, rows aligned by "
                     "time; repeat for more");
}

double parse_duration_s(const std::string& text, const std::string& option) {
  double scale = 1.0;
  std::string number = text;
  if (!number.empty()) {
    switch (number.back()) {
      case 's': scale = 1.0; number.pop_back(); break;
      case 'm': scale = 60.0; number.pop_back(); break;
      case 'h': scale = 3600.0; number.pop_back(); break;
      default: break;
    }
  }
  size_t used = 0;
  double value = 0.0;
  try {
    value = std::stod(number, &used);
  } catch (const std::exception&) {
    used = 0;
  }
  if (number.empty() || used != number.size() || !std::isfinite(value) || value <= 0.0 || value * scale > 1e8)
    throw CLI::ValidationError(option, fmt::format("'{}' is not a duration: use seconds or a number with s, m or h "
                                                   "(for example 90, 15m, 2h), at most 1e8 s",
                                                   text));
  return value * scale;
}

link::VolumeLimit parse_volume_limit(const std::string& text) {
  if (text == "none") return {};
  constexpr std::pair<const char*, double> kUnits[] = {{"KiB", 1024.0}, {"MiB", 1048576.0}, {"GiB", 1073741824.0}};
  for (const auto& [unit, scale] : kUnits) {
    const std::string suffix = unit;
    if (text.size() <= suffix.size() || text.compare(text.size() - suffix.size(), suffix.size(), suffix) != 0) continue;
    std::size_t used = 0;
    double value = 0.0;
    try {
      value = std::stod(text.substr(0, text.size() - suffix.size()), &used);
    } catch (const std::exception&) {
      used = 0;
    }
    const double bytes = value * scale;
    if (used != text.size() - suffix.size() || !(bytes >= 65536.0 && bytes <= 1099511627776.0))
      throw CLI::ValidationError("--volume", fmt::format("'{}': a volume size must be 64KiB to 1024GiB", text));
    return {0.0, static_cast<std::uint64_t>(bytes)};
  }
  const double seconds = parse_duration_s(text, "--volume");
  if (seconds < 60.0) throw CLI::ValidationError("--volume", fmt::format("'{}': a volume must hold at least 60 s", text));
  return {seconds, 0};
}

std::filesystem::path assets_dir() {
  if (const char* env = std::getenv("GYROFUSE_ASSETS"); env && *env) return env;
  // An installed gyrofuse finds its assets beside itself, whatever the prefix it was unpacked to.
  std::error_code ec;
  const std::filesystem::path exe = std::filesystem::read_symlink("/proc/self/exe", ec);
  if (!ec) {
    const std::filesystem::path installed = exe.parent_path().parent_path() / "share" / "gyrofuse";
    if (std::filesystem::is_directory(installed / "presets", ec)) return installed;
  }
  return GYROFUSE_ASSETS_DIR;
}

std::filesystem::path resolve_preset(const std::string& name_or_path) {
  const std::filesystem::path direct(name_or_path);
  if (std::filesystem::is_regular_file(direct)) return direct;
  const auto preset = assets_dir() / "presets" / (name_or_path + ".json");
  if (std::filesystem::is_regular_file(preset)) return preset;
  throw_bad_input(fmt::format("--preset {}: neither a file nor a preset in {}", name_or_path,
                                  (assets_dir() / "presets").string()));
}

}  // namespace gyrofuse::app
