#include "gyrofuse/serialio/model_json.hpp"

#include <fmt/format.h>

#include <fstream>
#include <nlohmann/json.hpp>
#include <set>

#include "gyrofuse/serialio/atomic_file.hpp"
#include "gyrofuse/serialio/error.hpp"
#include "json_file.hpp"

namespace gyrofuse::io {

namespace {
using nlohmann::json;

const std::set<std::string> kAxisKeys = {"sigma_dps", "q_bias_dps2",  "rho_white",    "rho_bias",
                                         "rate_ar_coeff", "q_rate_dps2", "p0_rate_dps2", "p0_bias_dps2"};
const std::set<std::string> kBoardKeys = {"dt_s", "axes", "mounting"};
const std::set<std::string> kDocumentedExtras = {"source", "uncertainty_1sigma", "comment"};
constexpr const char* kAxisNames[] = {"x", "y", "z"};

/// The object that holds `key` for one axis: the axis's own entry, else the top level.
const json& holder(const json& top, const json* axis, const std::string& key) {
  return axis && axis->contains(key) ? *axis : top;
}

/// Where a key was read: "file: 'key'" or "file: axes.y.key".
std::string where(const std::string& file, const json* axis, int a, const std::string& key) {
  return axis && axis->contains(key) ? fmt::format("{}: axes.{}.{}", file, kAxisNames[a], key) : fmt::format("{}: '{}'", file, key);
}

[[noreturn]] void missing(const std::string& place) {
  const auto colon = place.rfind(": ");
  throw_bad_input(fmt::format("{}: missing key {}", place.substr(0, colon), place.substr(colon + 2)));
}

double number(const json& j, const std::string& key, const std::string& place) {
  if (!j.contains(key)) missing(place);
  if (!j.at(key).is_number()) throw_bad_input(fmt::format("{} must be a number", place));
  return j.at(key).get<double>();
}

std::vector<double> number_list(const json& j, const std::string& key, const std::string& place) {
  if (!j.contains(key)) missing(place);
  const json& v = j.at(key);
  if (!v.is_array()) throw_bad_input(fmt::format("{} must be a list of numbers", place));
  std::vector<double> out;
  for (size_t i = 0; i < v.size(); ++i) {
    if (!v[i].is_number()) throw_bad_input(fmt::format("{}[{}] must be a number", place, i));
    out.push_back(v[i].get<double>());
  }
  return out;
}

void check_keys(const json& j, const std::set<std::string>& allowed, const std::string& place) {
  for (const auto& [key, value] : j.items())
    if (!allowed.contains(key)) throw_bad_input(fmt::format("{}: unknown key '{}' (docs/model-json.md lists the keys)", place, key));
}

/// Axis a's model: each key from the axis's entry in `axes`, else from the top level.
core::ArrayModel read_axis(const json& top, int a, const std::string& file) {
  const json* axis = nullptr;
  if (top.contains("axes")) {
    const json& axes = top.at("axes");
    if (!axes.is_object()) throw_bad_input(fmt::format("{}: 'axes' must be an object with keys x, y, z", file));
    check_keys(axes, {"x", "y", "z"}, file + ": axes");
    if (axes.contains(kAxisNames[a])) {
      axis = &axes.at(kAxisNames[a]);
      if (!axis->is_object()) throw_bad_input(fmt::format("{}: axes.{} must be an object", file, kAxisNames[a]));
      check_keys(*axis, kAxisKeys, fmt::format("{}: axes.{}", file, kAxisNames[a]));
    }
  }
  auto num = [&](const std::string& key) { return number(holder(top, axis, key), key, where(file, axis, a, key)); };
  auto list = [&](const std::string& key) { return number_list(holder(top, axis, key), key, where(file, axis, a, key)); };
  core::ArrayModel m;
  m.dt_s = number(top, "dt_s", file + ": 'dt_s'");
  m.sigma_dps = list("sigma_dps");
  m.q_bias_dps2 = list("q_bias_dps2");
  m.rho_white = num("rho_white");
  m.rho_bias = num("rho_bias");
  m.rate_ar_coeff = num("rate_ar_coeff");
  m.q_rate_dps2 = num("q_rate_dps2");
  m.p0_rate_dps2 = num("p0_rate_dps2");
  m.p0_bias_dps2 = list("p0_bias_dps2");
  return m;
}

core::Mounting read_one_mounting(const json& v, const std::string& place) {
  if (v.is_string()) {
    if (auto m = core::parse_mounting(v.get<std::string>())) return *m;
    throw_bad_input(fmt::format("{}: '{}' is not a signed permutation such as \"+x+y+z\" or \"-y-x-z\"", place, v.get<std::string>()));
  }
  if (!v.is_array() || v.size() != 3) throw_bad_input(fmt::format("{} must be a string such as \"-y-x-z\" or a 3x3 list of rows", place));
  core::Mounting m;
  for (int r = 0; r < 3; ++r) {
    const json& row = v[static_cast<size_t>(r)];
    if (!row.is_array() || row.size() != 3) throw_bad_input(fmt::format("{}[{}] must be a list of 3 numbers", place, r));
    for (int c = 0; c < 3; ++c) {
      if (!row[static_cast<size_t>(c)].is_number()) throw_bad_input(fmt::format("{}[{}][{}] must be a number", place, r, c));
      m(r, c) = row[static_cast<size_t>(c)].get<double>();
    }
  }
  return m;
}

std::vector<core::Mounting> read_mounting(const json& top, const std::string& file) {
  std::vector<core::Mounting> out;
  if (!top.contains("mounting")) return out;
  const json& v = top.at("mounting");
  if (!v.is_array()) throw_bad_input(fmt::format("{}: 'mounting' must be a list, one entry per gyro", file));
  for (size_t i = 0; i < v.size(); ++i) out.push_back(read_one_mounting(v[i], fmt::format("{}: mounting[{}]", file, i)));
  return out;
}

json mounting_json(const core::Mounting& m) {
  if (core::is_signed_permutation(m)) return core::mounting_name(m);
  json rows = json::array();
  for (int r = 0; r < 3; ++r) rows.push_back({m(r, 0), m(r, 1), m(r, 2)});
  return rows;
}

/// Each key of the axis models: at the top level when the three axes agree, else per axis.
void put_axes(json& j, const core::BoardModel& b) {
  const auto put = [&](const std::string& key, auto get) {
    const auto x = get(b.axis[0]);
    if (x == get(b.axis[1]) && x == get(b.axis[2])) {
      j[key] = x;
      return;
    }
    for (int a = 0; a < 3; ++a) j["axes"][kAxisNames[a]][key] = get(b.axis[static_cast<size_t>(a)]);
  };
  put("sigma_dps", [](const core::ArrayModel& m) { return m.sigma_dps; });
  put("q_bias_dps2", [](const core::ArrayModel& m) { return m.q_bias_dps2; });
  put("rho_white", [](const core::ArrayModel& m) { return m.rho_white; });
  put("rho_bias", [](const core::ArrayModel& m) { return m.rho_bias; });
  put("rate_ar_coeff", [](const core::ArrayModel& m) { return m.rate_ar_coeff; });
  put("q_rate_dps2", [](const core::ArrayModel& m) { return m.q_rate_dps2; });
  put("p0_rate_dps2", [](const core::ArrayModel& m) { return m.p0_rate_dps2; });
  put("p0_bias_dps2", [](const core::ArrayModel& m) { return m.p0_bias_dps2; });
}

json uncertainty_json(const core::IdentifiedModel::Uncertainty& u) {
  return {{"sigma_dps", u.sigma_dps},
          {"q_bias_dps2", u.q_bias_dps2},
          {"rho_white", u.rho_white},
          {"rho_bias", u.rho_bias},
          {"q_bias_dps2_is_upper_bound", u.q_bias_is_upper_bound}};
}
}  // namespace

json parse_json_file(const std::filesystem::path& path) {
  std::ifstream in(path);
  if (!in) throw_bad_input(fmt::format("{}: cannot open for reading", path.string()));
  try {
    return json::parse(in);
  } catch (const json::parse_error& e) {
    throw_bad_input(fmt::format("{}: byte {}: invalid JSON: {}", path.string(), e.byte, e.what()));
  } catch (const json::exception& e) {
    // A number beyond double's range (1e444) is out_of_range, not a parse_error (found by fuzzing).
    throw_bad_input(fmt::format("{}: invalid JSON: {}", path.string(), e.what()));
  }
}

core::BoardModel read_model(const std::filesystem::path& path) {
  const std::string file = path.string();
  const json j = parse_json_file(path);
  if (!j.is_object()) throw_bad_input(fmt::format("{}: the top level must be an object", file));
  for (const auto& [key, value] : j.items())
    if (!kAxisKeys.contains(key) && !kBoardKeys.contains(key) && !kDocumentedExtras.contains(key))
      throw_bad_input(fmt::format("{}: unknown key '{}' (docs/model-json.md lists the keys)", file, key));
  core::BoardModel b;
  for (int a = 0; a < 3; ++a) b.axis[static_cast<size_t>(a)] = read_axis(j, a, file);
  b.mounting = read_mounting(j, file);
  if (const std::string err = core::validate(b); !err.empty()) throw_bad_input(fmt::format("{}: {}", file, err));
  return b;
}

void write_model(const std::filesystem::path& path, const core::BoardModel& b, const std::string& source,
                 const std::optional<std::array<core::IdentifiedModel::Uncertainty, 3>>& u) {
  json j;
  j["source"] = source;
  j["dt_s"] = b.dt_s();
  put_axes(j, b);
  if (!b.mounting.empty()) {
    j["mounting"] = json::array();
    for (const core::Mounting& m : b.mounting) j["mounting"].push_back(mounting_json(m));
  }
  if (u)
    for (int a = 0; a < 3; ++a) j["uncertainty_1sigma"][kAxisNames[a]] = uncertainty_json((*u)[static_cast<size_t>(a)]);
  write_file_atomically(path, j.dump(2) + "\n");
}

}  // namespace gyrofuse::io
