#include "gyrofuse/formats/model_json.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <nlohmann/json.hpp>
#include <set>

#include "gyrofuse/base/atomic_file.hpp"
#include "gyrofuse/base/error.hpp"
#include "json_file.hpp"
#include "model_document.hpp"

namespace gyrofuse::formats {

namespace {
using nlohmann::json;

const std::set<std::string> kAxisKeys = {"sigma_dps", "q_bias_dps2",  "rho_white",    "rho_bias",
                                         "rate_ar_coeff", "q_rate_dps2", "p0_rate_dps2", "p0_bias_dps2",
                                         "ar_sigma_dps",  "ar_coeff"};
const std::set<std::string> kBoardKeys = {"dt_s", "mounting", "thermal"};
const std::set<std::string> kDocumentedExtras = {"source", "uncertainty_1sigma", "noise_at_sample_rate", "comment", "thermal_fit", "calibration"};
const char* const kThermalCoeffKeys[] = {"bias_dps_per_c", "bias_dps_per_c2", "bias_dps_per_c3"};
constexpr const char* kAxisNames[] = {"x", "y", "z"};

/// A key's value for axis a: the value itself, or its entry a of {"x": ..., "y": ..., "z": ...}.
/// `place` receives where it was read, "file: 'key'" or "file: 'key'.y".
const json& axis_value(const json& top, const std::string& key, int a, const std::string& file, std::string& place) {
  place = fmt::format("{}: '{}'", file, key);
  if (!top.contains(key)) throw_bad_input(fmt::format("{}: missing key '{}'", file, key));
  const json& v = top.at(key);
  if (!v.is_object()) return v;
  for (const auto& [name, entry] : v.items())
    if (name != "x" && name != "y" && name != "z")
      throw_bad_input(fmt::format("{}: per-axis keys are x, y and z, not '{}'", place, name));
  if (!v.contains(kAxisNames[a])) throw_bad_input(fmt::format("{}: the per-axis form needs x, y and z; {} is missing", place, kAxisNames[a]));
  place += std::string(".") + kAxisNames[a];
  return v.at(kAxisNames[a]);
}

double number(const json& v, const std::string& place) {
  if (!v.is_number()) throw_bad_input(fmt::format("{} must be a number", place));
  return v.get<double>();
}

std::vector<double> number_list(const json& v, const std::string& place) {
  if (!v.is_array()) throw_bad_input(fmt::format("{} must be a list of numbers", place));
  std::vector<double> out;
  for (size_t i = 0; i < v.size(); ++i) {
    if (!v[i].is_number()) throw_bad_input(fmt::format("{}[{}] must be a number", place, i));
    out.push_back(v[i].get<double>());
  }
  return out;
}

/// Axis a's model: each key as the file gives it for every axis, or its per-axis entry.
core::ArrayModel read_axis(const json& top, int a, const std::string& file) {
  std::string place;
  auto num = [&](const std::string& key) { return number(axis_value(top, key, a, file, place), place); };
  auto list = [&](const std::string& key) { return number_list(axis_value(top, key, a, file, place), place); };
  core::ArrayModel m;
  if (!top.contains("dt_s")) throw_bad_input(fmt::format("{}: missing key 'dt_s'", file));
  m.dt_s = number(top.at("dt_s"), file + ": 'dt_s'");
  m.sigma_dps = list("sigma_dps");
  m.q_bias_dps2 = list("q_bias_dps2");
  m.rho_white = num("rho_white");
  m.rho_bias = num("rho_bias");
  m.rate_ar_coeff = num("rate_ar_coeff");
  m.q_rate_dps2 = num("q_rate_dps2");
  m.p0_rate_dps2 = num("p0_rate_dps2");
  m.p0_bias_dps2 = list("p0_bias_dps2");
  // The coloured part is optional: older files and white models have neither key.
  if (top.contains("ar_sigma_dps") || top.contains("ar_coeff")) {
    m.ar_sigma_dps = list("ar_sigma_dps");
    m.ar_coeff = list("ar_coeff");
    if (std::all_of(m.ar_sigma_dps.begin(), m.ar_sigma_dps.end(), [](double v) { return v == 0.0; }) &&
        m.ar_sigma_dps.size() == m.ar_coeff.size()) {
      m.ar_sigma_dps.clear();
      m.ar_coeff.clear();
    }
  }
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

/// A list of exactly `gyros` numbers; the message names the place.
std::vector<double> gyro_list(const json& v, const std::string& place, int gyros) {
  std::vector<double> out = number_list(v, place);
  if (static_cast<int>(out.size()) != gyros)
    throw_bad_input(fmt::format("{} must list {} gyros (one per gyro), got {}", place, gyros, out.size()));
  return out;
}

/// The `thermal` key: the polynomial of each gyro axis against its element temperature.
core::ThermalModel read_thermal(const json& top, const std::string& file, int gyros) {
  core::ThermalModel t;
  if (!top.contains("thermal")) return t;
  const json& th = top.at("thermal");
  const std::string where = file + ": 'thermal'";
  if (!th.is_object()) throw_bad_input(where + " must be an object");
  for (const auto& [key, value] : th.items())
    if (key != "reference_c" && key != "lag_s" && key != "scale_ppm_per_c" && std::find(std::begin(kThermalCoeffKeys), std::end(kThermalCoeffKeys), key) == std::end(kThermalCoeffKeys))
      throw_bad_input(fmt::format("{}: unknown key '{}'", where, key));
  if (!th.contains("bias_dps_per_c")) throw_bad_input(where + ": missing key 'bias_dps_per_c'");
  if (th.contains("reference_c")) t.reference_c = number(th.at("reference_c"), where + ".'reference_c'");
  t.lag_s = th.contains("lag_s") ? gyro_list(th.at("lag_s"), where + ".'lag_s'", gyros) : std::vector<double>(static_cast<size_t>(gyros), 0.0);
  for (int a = 0; a < 3; ++a) t.coeff[static_cast<size_t>(a)].assign(static_cast<size_t>(gyros), {});
  for (size_t k = 0; k < std::size(kThermalCoeffKeys); ++k) {
    if (!th.contains(kThermalCoeffKeys[k])) continue;
    for (int a = 0; a < 3; ++a) {
      std::string place;
      const json& v = axis_value(th, kThermalCoeffKeys[k], a, where, place);
      const std::vector<double> c = gyro_list(v, place, gyros);
      for (size_t i = 0; i < c.size(); ++i) t.coeff[static_cast<size_t>(a)][i][k] = c[i];
    }
  }
  if (th.contains("scale_ppm_per_c"))
    for (int a = 0; a < 3; ++a) {
      std::string place;
      t.scale_ppm_per_c[static_cast<size_t>(a)] = gyro_list(axis_value(th, "scale_ppm_per_c", a, where, place), place, gyros);
    }
  return t;
}

json thermal_json(const core::ThermalModel& t) {
  json j = {{"reference_c", t.reference_c}, {"lag_s", t.lag_s}};
  for (size_t k = 0; k < std::size(kThermalCoeffKeys); ++k) {
    std::array<std::vector<double>, 3> per_axis;
    for (size_t a = 0; a < 3; ++a)
      for (const auto& c : t.coeff[a]) per_axis[a].push_back(c[k]);
    if (k > 0 && std::all_of(per_axis.begin(), per_axis.end(), [](const auto& v) {
          return std::all_of(v.begin(), v.end(), [](double c) { return c == 0.0; });
        }))
      continue;
    if (per_axis[0] == per_axis[1] && per_axis[0] == per_axis[2]) j[kThermalCoeffKeys[k]] = per_axis[0];
    else
      for (size_t a = 0; a < 3; ++a) j[kThermalCoeffKeys[k]][kAxisNames[a]] = per_axis[a];
  }
  if (t.has_scale()) {
    const auto& s = t.scale_ppm_per_c;
    if (s[0] == s[1] && s[0] == s[2]) j["scale_ppm_per_c"] = s[0];
    else
      for (size_t a = 0; a < 3; ++a) j["scale_ppm_per_c"][kAxisNames[a]] = s[a];
  }
  return j;
}

json mounting_json(const core::Mounting& m) {
  if (core::is_signed_permutation(m)) return core::mounting_name(m);
  json rows = json::array();
  for (int r = 0; r < 3; ++r) rows.push_back({m(r, 0), m(r, 1), m(r, 2)});
  return rows;
}

/// Each key of the axis models: one value when the three axes agree, else {"x", "y", "z"}.
void put_axes(json& j, const core::BoardModel& b) {
  const auto put = [&](const std::string& key, auto get) {
    const auto x = get(b.axis[0]);
    if (x == get(b.axis[1]) && x == get(b.axis[2])) {
      j[key] = x;
      return;
    }
    for (int a = 0; a < 3; ++a) j[key][kAxisNames[a]] = get(b.axis[static_cast<size_t>(a)]);
  };
  put("sigma_dps", [](const core::ArrayModel& m) { return m.sigma_dps; });
  put("q_bias_dps2", [](const core::ArrayModel& m) { return m.q_bias_dps2; });
  put("rho_white", [](const core::ArrayModel& m) { return m.rho_white; });
  put("rho_bias", [](const core::ArrayModel& m) { return m.rho_bias; });
  put("rate_ar_coeff", [](const core::ArrayModel& m) { return m.rate_ar_coeff; });
  put("q_rate_dps2", [](const core::ArrayModel& m) { return m.q_rate_dps2; });
  put("p0_rate_dps2", [](const core::ArrayModel& m) { return m.p0_rate_dps2; });
  put("p0_bias_dps2", [](const core::ArrayModel& m) { return m.p0_bias_dps2; });
  if (std::none_of(b.axis.begin(), b.axis.end(), [](const core::ArrayModel& m) { return m.coloured(); })) return;
  // An axis with white noise among coloured ones writes zeros: ar_sigma_dps 0 is white noise.
  const auto coloured = [](const core::ArrayModel& m, const std::vector<double>& v) {
    return m.coloured() ? v : std::vector<double>(m.sigma_dps.size(), 0.0);
  };
  put("ar_sigma_dps", [&](const core::ArrayModel& m) { return coloured(m, m.ar_sigma_dps); });
  put("ar_coeff", [&](const core::ArrayModel& m) { return coloured(m, m.ar_coeff); });
}

/// What identify --thermal found per gyro and axis; informational (docs/model-json.md).
json thermal_fit_json(const core::ThermalFit& fit) {
  json gyros = json::array();
  for (const core::ThermalGyroFit& g : fit.gyro) {
    json e = {{"fitted", g.fitted}, {"lag_s", g.lag_s}, {"min_c", g.min_c}, {"max_c", g.max_c}, {"windows", g.windows.size()}};
    for (size_t a = 0; a < static_cast<size_t>(fit.axes) && g.fitted; ++a) {
      const core::ThermalChannelFit& c = g.axis[a];
      std::vector<double> sigma;
      for (int k = 0; k <= core::kMaxThermalDegree; ++k) sigma.push_back(c.coeff_1sigma(k));
      e[kAxisNames[a]] = {{"degree", c.degree},
                          {"coeff", c.coeff},
                          {"coeff_1sigma", sigma},
                          {"bic", c.bic},
                          {"sensitivity_dps_per_c", c.sensitivity_dps_per_c},
                          {"hysteresis_dps", c.hysteresis_dps},
                          {"hysteresis_1sigma_dps", c.hysteresis_1sigma_dps},
                          {"raw_rms_dps", c.raw_rms_dps},
                          {"residual_rms_dps", c.residual_rms_dps}};
    }
    gyros.push_back(std::move(e));
  }
  // An infinite BIC (a degree the windows cannot support) is written as null.
  return {{"window_s", fit.window_s}, {"reference_c", fit.model.reference_c}, {"gyros", gyros}, {"warnings", fit.warnings}};
}

json uncertainty_json(const core::IdentifiedModel::Uncertainty& u) {
  json j = {{"sigma_dps", u.sigma_dps},
          {"q_bias_dps2", u.q_bias_dps2},
          {"rho_white", u.rho_white},
          {"rho_bias", u.rho_bias},
          {"q_bias_dps2_is_upper_bound", u.q_bias_is_upper_bound}};
  if (!u.ar_sigma_dps.empty()) {
    j["ar_sigma_dps"] = u.ar_sigma_dps;
    j["ar_coeff"] = u.ar_coeff;
  }
  return j;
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
  b.thermal = read_thermal(j, file, b.gyro_count());
  if (const std::string err = core::validate(b); !err.empty()) throw_bad_input(fmt::format("{}: {}", file, err));
  return b;
}

json model_document(const core::BoardModel& b, const std::string& source) {
  json j;
  j["source"] = source;
  j["dt_s"] = b.dt_s();
  put_axes(j, b);
  if (!b.mounting.empty()) {
    j["mounting"] = json::array();
    for (const core::Mounting& m : b.mounting) j["mounting"].push_back(mounting_json(m));
  }
  if (!b.thermal.empty()) j["thermal"] = thermal_json(b.thermal);
  return j;
}

void write_model(const std::filesystem::path& path, const core::BoardModel& b, const std::string& source) {
  write_file_atomically(path, model_document(b, source).dump(2) + "\n");
}

namespace {
/// One axis's noise_at_sample_rate (docs/model-json.md): the samples' shape and output step,
/// and sigma_dps split into the step's share (step / sqrt(12)) and the rest.
json noise_at_sample_rate_json(const core::SampleNoise& s, const std::vector<double>& sigma_dps) {
  std::vector<double> quantisation, white;
  for (std::size_t i = 0; i < s.output_step_dps.size(); ++i) {
    const double q = s.output_step_dps[i] / std::sqrt(12.0);
    quantisation.push_back(q);
    white.push_back(std::sqrt(std::max(0.0, sigma_dps[i] * sigma_dps[i] - q * q)));
  }
  const auto finite_or_null = [](const std::vector<double>& v) {
    json out = json::array();
    for (double x : v) out.push_back(std::isfinite(x) ? json(x) : json(nullptr));
    return out;
  };
  json j = {{"sigma_sample_dps", s.sigma_sample_dps}, {"lag1_correlation", s.lag1_correlation},
            {"sigma_1s_mean_dps", finite_or_null(s.sigma_1s_mean_dps)}, {"output_step_dps", s.output_step_dps},
            {"quantisation_sigma_dps", quantisation}, {"white_sigma_dps", white}};
  // What the coloured-noise fit states, with the jackknife's 1-sigma (docs/allan.md).
  std::vector<double> sample, sample_1sigma, mean, mean_1sigma;
  std::vector<bool> at_floor;
  for (const core::ColouredNoise& c : s.coloured) {
    sample.push_back(c.sample_sigma_dps), sample_1sigma.push_back(c.sample_sigma_1sigma_dps);
    mean.push_back(c.mean_1s_sigma_dps), mean_1sigma.push_back(c.mean_1s_sigma_1sigma_dps);
    at_floor.push_back(c.at_floor);
  }
  if (std::any_of(s.coloured.begin(), s.coloured.end(), [](const core::ColouredNoise& c) { return c.coloured; }))
    j["coloured_fit"] = {{"sigma_sample_dps", sample}, {"sigma_sample_1sigma_dps", sample_1sigma},
                         {"sigma_1s_mean_dps", mean}, {"sigma_1s_mean_1sigma_dps", mean_1sigma}, {"white_at_floor", at_floor}};
  return j;
}
}  // namespace

void write_identified_model(const std::filesystem::path& path, const core::IdentifiedModel& id, const std::string& source) {
  json j = model_document(id.model, source);
  for (int a = 0; a < 3; ++a) {
    const auto ax = static_cast<size_t>(a);
    j["uncertainty_1sigma"][kAxisNames[a]] = uncertainty_json(id.uncertainty[ax]);
    j["noise_at_sample_rate"][kAxisNames[a]] = noise_at_sample_rate_json(id.sample_noise[ax], id.model.axis[ax].sigma_dps);
  }
  if (id.thermal_fit) j["thermal_fit"] = thermal_fit_json(*id.thermal_fit);
  write_file_atomically(path, j.dump(2) + "\n");
}

}  // namespace gyrofuse::formats
