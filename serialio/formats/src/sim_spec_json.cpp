#include <fmt/format.h>

#include <charconv>
#include <cmath>
#include <cstdint>
#include <fstream>
#include <limits>
#include <map>
#include <nlohmann/json.hpp>
#include <set>
#include <type_traits>

#include "gyrofuse/formats/csv.hpp"
#include "gyrofuse/base/error.hpp"
#include "json_file.hpp"
#include "gyrofuse/formats/model_json.hpp"
#include "gyrofuse/link/protocol.hpp"

namespace gyrofuse::formats {


namespace {
using nlohmann::json;

void check_keys(const json& j, const std::set<std::string>& allowed, const std::string& where) {
  if (!j.is_object()) throw_bad_input(fmt::format("{}: must be an object", where));
  for (const auto& [key, value] : j.items())
    if (!allowed.contains(key)) throw_bad_input(fmt::format("{}: unknown key '{}'", where, key));
}

/// Whether `v` is a JSON integer within T's range (a float such as 3e122 would convert with
/// undefined behaviour).
template <typename T>
bool integer_fits(const json& v) {
  if (v.is_number_unsigned()) return v.get<std::uint64_t>() <= static_cast<std::uint64_t>(std::numeric_limits<T>::max());
  if (v.is_number_integer()) return std::is_signed_v<T> && v.get<std::int64_t>() >= static_cast<std::int64_t>(std::numeric_limits<T>::min());
  return false;
}

template <typename T>
void get(const json& j, const char* key, T& out, const std::string& where) {
  if (!j.contains(key)) return;
  if constexpr (std::is_integral_v<T> && !std::is_same_v<T, bool>) {
    if (!integer_fits<T>(j.at(key)))
      throw_bad_input(fmt::format("{}: '{}' must be a whole number in {}..{}", where, key, std::numeric_limits<T>::min(),
                                  std::numeric_limits<T>::max()));
  }
  try {
    out = j.at(key).get<T>();
  } catch (const json::exception&) {
    throw_bad_input(fmt::format("{}: '{}' has the wrong type", where, key));
  }
}

/// A number for all three axes, or a list of x, y, z.
void get_per_axis(const json& j, const char* key, std::array<double, 3>& out, const std::string& where) {
  if (!j.contains(key)) return;
  const json& v = j.at(key);
  if (v.is_number()) {
    out.fill(v.get<double>());
    return;
  }
  if (!v.is_array() || v.size() != 3 || !v[0].is_number() || !v[1].is_number() || !v[2].is_number())
    throw_bad_input(fmt::format("{}: '{}' must be a number or a list of 3 numbers (x, y, z)", where, key));
  for (size_t a = 0; a < 3; ++a) out[a] = v[a].get<double>();
}

core::MotionKind parse_kind(const std::string& s, const std::string& where) {
  static const std::map<std::string, core::MotionKind> kinds = {{"static", core::MotionKind::kStatic},
                                                                {"steps", core::MotionKind::kSteps},
                                                                {"sine", core::MotionKind::kSine},
                                                                {"chirp", core::MotionKind::kChirp},
                                                                {"table", core::MotionKind::kTable},
                                                                {"positions", core::MotionKind::kPositions},
                                                                {"turns", core::MotionKind::kTurns}};
  const auto it = kinds.find(s);
  if (it == kinds.end())
    throw_bad_input(fmt::format("{}: kind '{}' is not one of static, steps, sine, chirp, table, positions, turns", where, s));
  return it->second;
}

unsigned parse_axes(const std::string& s, const std::string& where) {
  unsigned mask = 0;
  for (char c : s) {
    if (c == 'x') mask |= 1u;
    else if (c == 'y') mask |= 2u;
    else if (c == 'z') mask |= 4u;
    else throw_bad_input(fmt::format("{}: axes '{}' must use the letters x, y, z", where, s));
  }
  return mask;
}
}  // namespace

namespace {

/// A whole field as one finite number.
bool strict_number(std::string_view field, double& v) {
  const auto [end, ec] = std::from_chars(field.data(), field.data() + field.size(), v);
  return ec == std::errc() && end == field.data() + field.size() && std::isfinite(v);
}

/// A CSV of two columns under `header`, time increasing (the turntable and thermal profiles);
/// errors name the file and the line, and `what` the profile.
void read_time_table(const std::filesystem::path& path, const std::string& header, const char* what, std::vector<double>& t_s,
                     std::vector<double>& values) {
  std::ifstream in(path);
  if (!in) throw_bad_input(fmt::format("{}: cannot open for reading", path.string()));
  std::string line;
  long line_no = 0;
  bool seen_header = false;
  while (std::getline(in, line)) {
    ++line_no;
    if (!line.empty() && line.back() == '\r') line.pop_back();
    if (line.empty()) continue;
    if (!seen_header) {
      if (line != header) throw_bad_input(fmt::format("{}:{}: the {} header must be {}", path.string(), line_no, what, header));
      seen_header = true;
      continue;
    }
    const size_t comma = line.find(',');
    double t = 0.0, v = 0.0;
    if (comma == std::string::npos || !strict_number(std::string_view(line).substr(0, comma), t) ||
        !strict_number(std::string_view(line).substr(comma + 1), v))
      throw_bad_input(fmt::format("{}:{}: expected two numbers {}", path.string(), line_no, header));
    if (!t_s.empty() && !(t > t_s.back())) throw_bad_input(fmt::format("{}:{}: t_s must increase", path.string(), line_no));
    t_s.push_back(t);
    values.push_back(v);
  }
  if (t_s.size() < 2) throw_bad_input(fmt::format("{}: a {} needs at least 2 rows", path.string(), what));
}

}  // namespace

void read_turntable_csv(const std::filesystem::path& path, core::MotionSegment& segment) {
  read_time_table(path, "t_s,rate_dps", "turntable profile", segment.table_t_s, segment.table_rate_dps);
}

namespace {

/// Runs `read` on something the spec names (a profile, a CSV beside it); an error in it is
/// put after `where`, the spec file and key, so that the message names both.
template <typename Read>
void named_by_spec(const std::string& where, Read read) {
  try {
    read();
  } catch (const Error& e) {
    throw Error(e.kind(), fmt::format("{}: {}", where, e.what()));
  }
}

/// A number of a thermal programme.
double programme_number(std::string_view field, std::string_view text) {
  double v = 0.0;
  if (!strict_number(field, v)) throw_bad_input(fmt::format("thermal profile '{}': '{}' is not a number", text, field));
  return v;
}

std::vector<std::string_view> split_fields(std::string_view text) {
  std::vector<std::string_view> out;
  for (size_t start = 0;;) {
    const size_t colon = text.find(':', start);
    out.push_back(text.substr(start, colon == std::string_view::npos ? std::string_view::npos : colon - start));
    if (colon == std::string_view::npos) return out;
    start = colon + 1;
  }
}

/// One chip's thermal terms; `where` names it in errors.
void read_gyro_thermal(const json& t, const std::string& where, core::GyroThermalSpec& out) {
  check_keys(t, {"bias_dps_per_c", "bias_dps_per_c2", "scale_ppm_per_c", "hysteresis_dps", "lag_s", "self_heating_c", "element_lag_s"},
             where);
  get_per_axis(t, "bias_dps_per_c", out.bias_dps_per_c, where);
  get_per_axis(t, "bias_dps_per_c2", out.bias_dps_per_c2, where);
  get_per_axis(t, "scale_ppm_per_c", out.scale_ppm_per_c, where);
  get_per_axis(t, "hysteresis_dps", out.hysteresis_dps, where);
  get(t, "lag_s", out.lag_s, where);
  get(t, "self_heating_c", out.self_heating_c, where);
  get(t, "element_lag_s", out.element_lag_s, where);
}

/// The spec's top-level `thermal`: the profile and the reading's reference and noise.
/// "lowpass": {"kind": "first-order", "cutoff_hz": F} or {"kind": "bartlett", "taps": N}.
core::LowPassSpec read_lowpass(const json& j, const std::string& where) {
  check_keys(j, {"kind", "cutoff_hz", "taps"}, where);
  core::LowPassSpec l;
  std::string kind;
  get(j, "kind", kind, where);
  if (kind == "first-order") {
    l.kind = core::LowPassSpec::Kind::kFirstOrder;
    if (!j.contains("cutoff_hz")) throw_bad_input(fmt::format("{}: a first-order filter needs 'cutoff_hz'", where));
    get(j, "cutoff_hz", l.cutoff_hz, where);
  } else if (kind == "bartlett") {
    l.kind = core::LowPassSpec::Kind::kBartlett;
    if (!j.contains("taps")) throw_bad_input(fmt::format("{}: a Bartlett filter needs 'taps'", where));
    get(j, "taps", l.taps, where);
  } else {
    throw_bad_input(fmt::format("{}: 'kind' must be \"first-order\" or \"bartlett\", got '{}'", where, kind));
  }
  return l;
}

void read_spec_thermal(const json& t, const std::string& where, const std::filesystem::path& spec_path, core::SimulationSpec& s) {
  check_keys(t, {"profile", "reference_c", "temperature_noise_c"}, where);
  std::string profile;
  get(t, "profile", profile, where);
  if (!profile.empty()) {
    std::filesystem::path csv(profile);
    if (profile.find(':') == std::string::npos && csv.is_relative()) profile = (spec_path.parent_path() / csv).string();
    named_by_spec(where + ".profile", [&] { s.thermal = parse_thermal_profile(profile); });
  }
  get(t, "reference_c", s.thermal_reference_c, where);
  get(t, "temperature_noise_c", s.temperature_noise_c, where);
}

/// One chip of the spec's `gyros` list; `where` names it in errors.
core::GyroNoiseSpec read_gyro(const json& g, const std::string& where) {
  check_keys(g, {"arw_deg_per_sqrt_h", "bias_instability_deg_per_h", "rrw_deg_per_h_per_sqrt_h", "bias_dps", "scale_factor_ppm",
                 "scale_quadratic_ppm_per_dps", "scale_asymmetry_ppm", "misalignment_deg", "mounting", "thermal"},
             where);
  core::GyroNoiseSpec spec;
  if (g.contains("thermal")) read_gyro_thermal(g["thermal"], where + ".thermal", spec.thermal);
  get_per_axis(g, "arw_deg_per_sqrt_h", spec.arw_deg_per_sqrt_h, where);
  get_per_axis(g, "bias_instability_deg_per_h", spec.bias_instability_deg_per_h, where);
  get_per_axis(g, "rrw_deg_per_h_per_sqrt_h", spec.rrw_deg_per_h_per_sqrt_h, where);
  get_per_axis(g, "scale_factor_ppm", spec.scale_factor_ppm, where);
  get_per_axis(g, "scale_quadratic_ppm_per_dps", spec.scale_quadratic_ppm_per_dps, where);
  get_per_axis(g, "scale_asymmetry_ppm", spec.scale_asymmetry_ppm, where);
  get_per_axis(g, "misalignment_deg", spec.misalignment_deg, where);
  if (g.contains("bias_dps")) {
    if (!g["bias_dps"].is_array()) throw_bad_input(fmt::format("{}: bias_dps must list x, y, z", where));
    get_per_axis(g, "bias_dps", spec.bias_dps, where);
  }
  if (g.contains("mounting")) {
    std::string name;
    get(g, "mounting", name, where);
    const auto m = core::parse_mounting(name);
    if (!m) throw_bad_input(fmt::format("{}: mounting '{}' is not a signed permutation such as \"+x+y+z\" or \"-y-x-z\"", where, name));
    spec.mounting = *m;
  }
  return spec;
}

/// The positions keys; poses is read as a number first, so a huge value cannot overflow an int.
void read_positions(const json& m, const std::string& where, core::MotionSegment& seg) {
  double poses = seg.poses;
  get(m, "poses", poses, where);
  if (!(poses >= 1.0 && poses <= 100000.0 && poses == std::floor(poses)))
    throw_bad_input(fmt::format("{}: poses must be a whole number in 1..100000", where));
  seg.poses = static_cast<int>(poses);
  get(m, "dwell_s", seg.dwell_s, where);
  get(m, "turn_s", seg.turn_s, where);
  get(m, "turn_deg", seg.turn_deg, where);
}

/// One segment of the spec's `motion` list; a table's CSV is relative to the spec file.
core::MotionSegment read_motion(const json& m, const std::string& where, const std::filesystem::path& spec_path) {
  check_keys(m, {"kind", "duration_s", "amplitude_dps", "frequency_hz", "end_frequency_hz", "step_period_s", "table_csv", "axes",
                 "poses", "dwell_s", "turn_s", "turn_deg"},
             where);
  core::MotionSegment seg;
  std::string kind = "static", table;
  get(m, "kind", kind, where);
  seg.kind = parse_kind(kind, where);
  get(m, "duration_s", seg.duration_s, where);
  get(m, "amplitude_dps", seg.amplitude_dps, where);
  get(m, "frequency_hz", seg.frequency_hz, where);
  get(m, "end_frequency_hz", seg.end_frequency_hz, where);
  get(m, "step_period_s", seg.step_period_s, where);
  read_positions(m, where, seg);
  std::string axes = core::is_posed(seg.kind) ? "xyz" : "x";
  get(m, "axes", axes, where);
  seg.axes_mask = parse_axes(axes, where);
  get(m, "table_csv", table, where);
  if (seg.kind == core::MotionKind::kTable) {
    if (table.empty()) throw_bad_input(fmt::format("{}: kind table needs table_csv", where));
    std::filesystem::path tp(table);
    if (tp.is_relative()) tp = spec_path.parent_path() / tp;
    named_by_spec(where + ".table_csv", [&] { read_turntable_csv(tp, seg); });
  }
  return seg;
}

}  // namespace

core::SimulationSpec read_simulation_spec(const std::filesystem::path& path) {
  const std::string file = path.string();
  const json j = parse_json_file(path);
  check_keys(j, {"description", "sources", "gyro_part", "rate_hz", "duration_s", "seed", "rho_white", "rho_bias", "lsb_dps",
                 "bias_corr_time_min_s", "bias_corr_time_max_s", "earth_rate", "latitude_deg", "clock_jitter_s", "gyros", "motion", "thermal", "lowpass"},
             file);
  core::SimulationSpec s;
  get(j, "rate_hz", s.rate_hz, file);
  get(j, "duration_s", s.duration_s, file);
  get(j, "seed", s.seed, file);
  get(j, "rho_white", s.rho_white, file);
  get(j, "rho_bias", s.rho_bias, file);
  get(j, "lsb_dps", s.lsb_dps, file);
  get(j, "gyro_part", s.gyro_part, file);
  if (s.gyro_part.size() > link::kHousekeepingTextBytes)
    throw_bad_input(fmt::format("{}: 'gyro_part' must be at most {} bytes (housekeeping's field)", file, link::kHousekeepingTextBytes));
  get(j, "bias_corr_time_min_s", s.bias_corr_time_min_s, file);
  get(j, "bias_corr_time_max_s", s.bias_corr_time_max_s, file);
  get(j, "earth_rate", s.earth_rate, file);
  get(j, "latitude_deg", s.latitude_deg, file);
  get(j, "clock_jitter_s", s.clock_jitter_s, file);
  if (!j.contains("gyros") || !j["gyros"].is_array()) throw_bad_input(fmt::format("{}: 'gyros' must be a list", file));
  for (size_t i = 0; i < j["gyros"].size(); ++i) s.gyros.push_back(read_gyro(j["gyros"][i], fmt::format("{}: gyros[{}]", file, i)));
  if (j.contains("motion")) {
    if (!j["motion"].is_array()) throw_bad_input(fmt::format("{}: 'motion' must be a list", file));
    for (size_t i = 0; i < j["motion"].size(); ++i)
      s.motion.push_back(read_motion(j["motion"][i], fmt::format("{}: motion[{}]", file, i), path));
  }
  if (j.contains("thermal")) read_spec_thermal(j["thermal"], file + ": thermal", path, s);
  if (j.contains("lowpass")) s.lowpass = read_lowpass(j["lowpass"], file + ": lowpass");
  if (const std::string err = core::validate(s); !err.empty()) throw_bad_input(fmt::format("{}: {}", file, err));
  return s;
}

core::ThermalProfile read_thermal_profile_csv(const std::filesystem::path& path) {
  core::ThermalProfile p;
  p.kind = core::ThermalProfile::Kind::kTable;
  read_time_table(path, "t_s,temp_c", "thermal profile", p.table_t_s, p.table_temp_c);
  return p;
}

core::ThermalProfile parse_thermal_profile(const std::string& text) {
  const auto fields = split_fields(text);
  using Kind = core::ThermalProfile::Kind;
  static const std::map<std::string_view, std::pair<Kind, size_t>> kProgrammes = {
      {"soak", {Kind::kSoak, 2}}, {"ramp", {Kind::kRamp, 4}}, {"cycle", {Kind::kCycle, 5}}};
  const auto it = kProgrammes.find(fields.front());
  if (it == kProgrammes.end()) {
    if (fields.size() == 1) return read_thermal_profile_csv(text);
    throw_bad_input(fmt::format("thermal profile '{}': expected soak:T, ramp:FROM:TO:RATE, cycle:LO:HI:RATE:N or a t_s,temp_c CSV", text));
  }
  if (fields.size() != it->second.second)
    throw_bad_input(fmt::format("thermal profile '{}': {} takes {} numbers", text, fields.front(), it->second.second - 1));
  core::ThermalProfile p;
  p.kind = it->second.first;
  p.from_c = p.to_c = programme_number(fields[1], text);
  if (fields.size() >= 4) {
    p.to_c = programme_number(fields[2], text);
    p.rate_c_per_min = programme_number(fields[3], text);
  }
  if (fields.size() == 5) {
    const double n = programme_number(fields[4], text);
    if (!(n >= 1.0 && n <= 10000.0 && n == std::floor(n))) throw_bad_input(fmt::format("thermal profile '{}': N must be a whole number in 1..10000", text));
    p.cycles = static_cast<int>(n);
  }
  core::SimulationSpec check;
  check.gyros.resize(1);
  check.gyros[0].arw_deg_per_sqrt_h.fill(1.0);
  check.thermal = p;
  if (const std::string err = core::validate(check); !err.empty()) throw_bad_input(fmt::format("thermal profile '{}': {}", text, err));
  return p;
}

}  // namespace gyrofuse::formats
