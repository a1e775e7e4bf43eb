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

const std::set<std::string> kModelKeys = {"dt_s",        "sigma_dps",     "q_bias_dps2",  "rho_white",
                                          "rho_bias",    "rate_ar_coeff", "q_rate_dps2",  "p0_rate_dps2",
                                          "p0_bias_dps2"};
const std::set<std::string> kDocumentedExtras = {"source", "uncertainty_1sigma", "comment"};

double number(const json& j, const std::string& key, const std::string& file) {
  if (!j.contains(key)) throw_bad_input(fmt::format("{}: missing key '{}'", file, key));
  if (!j.at(key).is_number()) throw_bad_input(fmt::format("{}: '{}' must be a number", file, key));
  return j.at(key).get<double>();
}

std::vector<double> number_list(const json& j, const std::string& key, const std::string& file) {
  if (!j.contains(key)) throw_bad_input(fmt::format("{}: missing key '{}'", file, key));
  const json& v = j.at(key);
  if (!v.is_array()) throw_bad_input(fmt::format("{}: '{}' must be a list of numbers", file, key));
  std::vector<double> out;
  for (size_t i = 0; i < v.size(); ++i) {
    if (!v[i].is_number()) throw_bad_input(fmt::format("{}: '{}'[{}] must be a number", file, key, i));
    out.push_back(v[i].get<double>());
  }
  return out;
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

core::ArrayModel read_model(const std::filesystem::path& path) {
  const std::string file = path.string();
  const json j = parse_json_file(path);
  if (!j.is_object()) throw_bad_input(fmt::format("{}: the top level must be an object", file));
  for (const auto& [key, value] : j.items())
    if (!kModelKeys.contains(key) && !kDocumentedExtras.contains(key))
      throw_bad_input(fmt::format("{}: unknown key '{}' (docs/model-json.md lists the keys)", file, key));
  core::ArrayModel m;
  m.dt_s = number(j, "dt_s", file);
  m.sigma_dps = number_list(j, "sigma_dps", file);
  m.q_bias_dps2 = number_list(j, "q_bias_dps2", file);
  m.rho_white = number(j, "rho_white", file);
  m.rho_bias = number(j, "rho_bias", file);
  m.rate_ar_coeff = number(j, "rate_ar_coeff", file);
  m.q_rate_dps2 = number(j, "q_rate_dps2", file);
  m.p0_rate_dps2 = number(j, "p0_rate_dps2", file);
  m.p0_bias_dps2 = number_list(j, "p0_bias_dps2", file);
  if (const std::string err = core::validate(m); !err.empty()) throw_bad_input(fmt::format("{}: {}", file, err));
  return m;
}

void write_model(const std::filesystem::path& path, const core::ArrayModel& m, const std::string& source,
                 const std::optional<core::IdentifiedModel::Uncertainty>& u) {
  json j;
  j["source"] = source;
  j["dt_s"] = m.dt_s;
  j["sigma_dps"] = m.sigma_dps;
  j["q_bias_dps2"] = m.q_bias_dps2;
  j["rho_white"] = m.rho_white;
  j["rho_bias"] = m.rho_bias;
  j["rate_ar_coeff"] = m.rate_ar_coeff;
  j["q_rate_dps2"] = m.q_rate_dps2;
  j["p0_rate_dps2"] = m.p0_rate_dps2;
  j["p0_bias_dps2"] = m.p0_bias_dps2;
  if (u) {
    j["uncertainty_1sigma"] = {{"sigma_dps", u->sigma_dps},
                               {"q_bias_dps2", u->q_bias_dps2},
                               {"rho_white", u->rho_white},
                               {"rho_bias", u->rho_bias},
                               {"q_bias_dps2_is_upper_bound", u->q_bias_is_upper_bound}};
  }
  write_file_atomically(path, j.dump(2) + "\n");
}

}  // namespace gyrofuse::io
