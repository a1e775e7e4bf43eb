#include "gyrofuse/formats/calibration_json.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <limits>

#include "gyrofuse/base/atomic_file.hpp"
#include "gyrofuse/base/error.hpp"
#include "json_file.hpp"
#include "model_document.hpp"

namespace gyrofuse::formats {

namespace {

using nlohmann::json;

/// A number, or null where it is not determined (NaN).
json number_or_null(double v) { return std::isfinite(v) ? json(v) : json(nullptr); }

json matrix_json(const Eigen::Matrix3d& m) {
  json rows = json::array();
  for (int r = 0; r < 3; ++r) rows.push_back({m(r, 0), m(r, 1), m(r, 2)});
  return rows;
}

constexpr std::pair<core::CalibrationMethod, const char*> kMethods[] = {
    {core::CalibrationMethod::kRateTable, "rate table (IEEE Std 952 rate transfer test)"},
    {core::CalibrationMethod::kTurns, "known turns between rests"},
    {core::CalibrationMethod::kRelative, "relative to the array in motion"}};

const char* method_name(core::CalibrationMethod m) {
  for (const auto& [method, name] : kMethods)
    if (method == m) return name;
  return "unknown";
}

/// [[rate_dps, residual_dps, samples], ...]
json plateau_residuals_json(const std::vector<core::PlateauResidual>& points) {
  json out = json::array();
  for (const core::PlateauResidual& p : points) out.push_back({p.rate_dps, p.residual_dps, p.samples});
  return out;
}

json chip_axis_json(const core::ChipAxisCalibration& c) {
  constexpr const char* kAxis[] = {"x", "y", "z"};
  json tilt = json::object();
  for (std::size_t s = 0; s < 2; ++s)
    tilt[kAxis[c.misalignment_towards[s]]] = {{"value_mrad", number_or_null(c.misalignment_mrad[s])},
                                              {"one_sigma_mrad", number_or_null(c.misalignment_1sigma_mrad[s])}};
  return {{"board_axis", std::string(c.sign < 0 ? "-" : "+") + kAxis[c.board_axis]},
          {"determined", c.determined},
          {"scale_factor_error_ppm", number_or_null(c.scale_factor_error_ppm)},
          {"scale_factor_error_1sigma_ppm", number_or_null(c.scale_factor_error_1sigma_ppm)},
          {"misalignment_towards", tilt},
          {"nonlinearity_ppm_fs", number_or_null(c.nonlinearity_ppm_fs)},
          {"asymmetry_ppm", number_or_null(c.asymmetry_ppm)},
          {"asymmetry_1sigma_ppm", number_or_null(c.asymmetry_1sigma_ppm)},
          {"scale_quadratic_ppm_per_dps", number_or_null(c.scale_quadratic_ppm_per_dps)},
          {"scale_quadratic_1sigma_ppm_per_dps", number_or_null(c.scale_quadratic_1sigma_ppm_per_dps)},
          {"scale_ppm_per_c", number_or_null(c.scale_ppm_per_c)},
          {"scale_ppm_per_c_1sigma", number_or_null(c.scale_ppm_per_c_1sigma)},
          {"plateau_residuals", plateau_residuals_json(c.plateau_residuals)},
          {"bias_dps", number_or_null(c.bias_dps)},
          {"bias_1sigma_dps", number_or_null(c.bias_1sigma_dps)},
          {"residual_rms_dps", c.residual_rms_dps}};
}

/// Reads calibration JSON back; `at` names the place in errors.
class CalibrationReader {
 public:
  explicit CalibrationReader(std::string file) : file_(std::move(file)) {}

  core::ArrayCalibration array(const json& j) {
    core::ArrayCalibration cal;
    const std::string at = "calibration";
    const json& method = field(j, "method", at);
    const auto known = std::find_if(std::begin(kMethods), std::end(kMethods), [&](const auto& m) { return method == m.second; });
    if (known == std::end(kMethods)) fail(at + ".method", "is not a method calibrate writes");
    cal.method = known->first;
    cal.full_scale_dps = number(field(j, "full_scale_dps", at), at + ".full_scale_dps");
    cal.scale_thermal_fitted = flag(field(j, "scale_thermal_fitted", at), at + ".scale_thermal_fitted");
    cal.reference_c = number(field(j, "reference_c", at), at + ".reference_c");
    cal.rests = whole(field(j, "rests", at), at + ".rests");
    cal.moving_segments = whole(field(j, "moving_segments", at), at + ".moving_segments");
    cal.plateaus = whole(field(j, "plateaus", at), at + ".plateaus");
    cal.rest_samples = whole(field(j, "rest_samples", at), at + ".rest_samples");
    cal.moving_samples = whole(field(j, "moving_samples", at), at + ".moving_samples");
    const json& turned = field(j, "board_axes_turned", at);
    for (std::size_t a = 0; a < 3; ++a) cal.board_axis_turned[a] = flag(field(turned, kAxis[a], at + ".board_axes_turned"), at);
    if (const json& w = field(j, "warnings", at); w.is_array())
      for (const json& line : w) cal.warnings.push_back(line.is_string() ? line.get<std::string>() : line.dump());
    const json& gyros = field(j, "gyros", at);
    if (!gyros.is_array() || gyros.empty()) fail(at + ".gyros", "must be a non-empty list");
    for (std::size_t i = 0; i < gyros.size(); ++i) cal.gyro.push_back(gyro(gyros[i], fmt::format("{}.gyros[{}]", at, i)));
    return cal;
  }

 private:
  static constexpr const char* kAxis[] = {"x", "y", "z"};

  [[noreturn]] void fail(const std::string& at, const std::string& why) const {
    throw_bad_input(fmt::format("{}: '{}' {}", file_, at, why));
  }
  const json& field(const json& j, const char* key, const std::string& at) const {
    if (!j.is_object() || !j.contains(key)) fail(at, fmt::format("has no key '{}'", key));
    return j.at(key);
  }
  /// A number, or NaN for null (not determined).
  double number(const json& v, const std::string& at) const {
    if (v.is_null()) return std::numeric_limits<double>::quiet_NaN();
    if (!v.is_number()) fail(at, "must be a number or null");
    return v.get<double>();
  }
  long long whole(const json& v, const std::string& at) const {
    if (!v.is_number_integer() || v.get<long long>() < 0) fail(at, "must be a whole number >= 0");
    return v.get<long long>();
  }
  bool flag(const json& v, const std::string& at) const {
    if (!v.is_boolean()) fail(at, "must be true or false");
    return v.get<bool>();
  }
  Eigen::Matrix3d matrix(const json& v, const std::string& at) const {
    if (!v.is_array() || v.size() != 3) fail(at, "must be 3 rows of 3 numbers");
    Eigen::Matrix3d m;
    for (std::size_t r = 0; r < 3; ++r) {
      if (!v[r].is_array() || v[r].size() != 3) fail(at, "must be 3 rows of 3 numbers");
      for (std::size_t c = 0; c < 3; ++c) m(static_cast<Eigen::Index>(r), static_cast<Eigen::Index>(c)) = number(v[r][c], at);
    }
    return m;
  }

  core::GyroCalibration gyro(const json& g, const std::string& at) const {
    core::GyroCalibration out;
    out.transfer = matrix(field(g, "transfer", at), at + ".transfer");
    out.transfer_1sigma = matrix(field(g, "transfer_1sigma", at), at + ".transfer_1sigma");
    const json& axes = field(g, "axes", at);
    constexpr const char* kChipAxis[] = {"chip_x", "chip_y", "chip_z"};
    for (std::size_t a = 0; a < 3; ++a) out.axis[a] = chip_axis(field(axes, kChipAxis[a], at + ".axes"), at + ".axes." + kChipAxis[a]);
    return out;
  }

  core::ChipAxisCalibration chip_axis(const json& c, const std::string& at) const {
    core::ChipAxisCalibration out;
    const json& axis = field(c, "board_axis", at);
    const std::string name = axis.is_string() ? axis.get<std::string>() : "";
    if (name.size() != 2 || (name[0] != '+' && name[0] != '-') || name[1] < 'x' || name[1] > 'z')
      fail(at + ".board_axis", "must be one of +x, -x, +y, -y, +z, -z");
    out.sign = name[0] == '-' ? -1.0 : 1.0;
    out.board_axis = name[1] - 'x';
    out.determined = flag(field(c, "determined", at), at + ".determined");
    auto num = [&](const char* key) { return number(field(c, key, at), at + "." + key); };
    out.scale_factor_error_ppm = num("scale_factor_error_ppm");
    out.scale_factor_error_1sigma_ppm = num("scale_factor_error_1sigma_ppm");
    out.nonlinearity_ppm_fs = num("nonlinearity_ppm_fs");
    out.asymmetry_ppm = num("asymmetry_ppm");
    out.asymmetry_1sigma_ppm = num("asymmetry_1sigma_ppm");
    out.scale_quadratic_ppm_per_dps = num("scale_quadratic_ppm_per_dps");
    out.scale_quadratic_1sigma_ppm_per_dps = num("scale_quadratic_1sigma_ppm_per_dps");
    out.scale_ppm_per_c = num("scale_ppm_per_c");
    out.scale_ppm_per_c_1sigma = num("scale_ppm_per_c_1sigma");
    out.bias_dps = num("bias_dps");
    out.bias_1sigma_dps = num("bias_1sigma_dps");
    out.residual_rms_dps = num("residual_rms_dps");
    read_tilts(field(c, "misalignment_towards", at), at + ".misalignment_towards", out);
    if (c.contains("plateau_residuals")) read_plateaus(c.at("plateau_residuals"), at + ".plateau_residuals", out);
    return out;
  }

  void read_tilts(const json& t, const std::string& at, core::ChipAxisCalibration& out) const {
    std::size_t s = 0;
    for (int b = 0; b < 3; ++b) {
      if (b == out.board_axis) continue;
      const json& tilt = field(t, kAxis[b], at);
      out.misalignment_towards[s] = b;
      out.misalignment_mrad[s] = number(field(tilt, "value_mrad", at + "." + kAxis[b]), at + "." + kAxis[b] + ".value_mrad");
      out.misalignment_1sigma_mrad[s] = number(field(tilt, "one_sigma_mrad", at + "." + kAxis[b]), at + "." + kAxis[b] + ".one_sigma_mrad");
      ++s;
    }
  }

  void read_plateaus(const json& v, const std::string& at, core::ChipAxisCalibration& out) const {
    if (!v.is_array()) fail(at, "must be a list of [rate_dps, residual_dps, samples]");
    for (const json& p : v) {
      if (!p.is_array() || p.size() != 3) fail(at, "must be a list of [rate_dps, residual_dps, samples]");
      out.plateau_residuals.push_back({number(p[0], at), number(p[1], at), number(p[2], at)});
    }
  }

  std::string file_;
};

}  // namespace

std::optional<core::ArrayCalibration> read_model_calibration(const std::filesystem::path& path) {
  const json j = parse_json_file(path);
  if (!j.is_object() || !j.contains("calibration")) return std::nullopt;
  return CalibrationReader(path.string()).array(j.at("calibration"));
}

json calibration_json(const core::ArrayCalibration& cal) {
  json gyros = json::array();
  for (const core::GyroCalibration& g : cal.gyro) {
    json axes = json::object();
    constexpr const char* kChipAxis[] = {"chip_x", "chip_y", "chip_z"};
    for (std::size_t a = 0; a < 3; ++a) axes[kChipAxis[a]] = chip_axis_json(g.axis[a]);
    gyros.push_back({{"transfer", matrix_json(g.transfer)}, {"transfer_1sigma", matrix_json(g.transfer_1sigma)}, {"axes", axes}});
  }
  return {{"method", method_name(cal.method)},
          {"board_axes_turned", {{"x", cal.board_axis_turned[0]}, {"y", cal.board_axis_turned[1]}, {"z", cal.board_axis_turned[2]}}},
          {"full_scale_dps", cal.full_scale_dps},
          {"scale_thermal_fitted", cal.scale_thermal_fitted},
          {"reference_c", cal.reference_c},
          {"rests", cal.rests},
          {"moving_segments", cal.moving_segments},
          {"plateaus", cal.plateaus},
          {"rest_samples", cal.rest_samples},
          {"moving_samples", cal.moving_samples},
          {"warnings", cal.warnings},
          {"gyros", gyros}};
}

void write_calibrated_model(const std::filesystem::path& path, const core::BoardModel& model, const core::ArrayCalibration& calibration,
                            const std::string& source) {
  json j = model_document(model, source);
  j["calibration"] = calibration_json(calibration);
  write_file_atomically(path, j.dump(2) + "\n");
}

void write_transfer_truth(const std::filesystem::path& path, const std::vector<Eigen::Matrix3d>& transfer,
                          const std::vector<core::GyroNoiseSpec>& spec) {
  json gyros = json::array();
  for (std::size_t i = 0; i < transfer.size(); ++i)
    gyros.push_back({{"transfer", matrix_json(transfer[i])},
                     {"scale_quadratic_ppm_per_dps", spec.at(i).scale_quadratic_ppm_per_dps},
                     {"scale_asymmetry_ppm", spec.at(i).scale_asymmetry_ppm}});
  write_file_atomically(path, json{{"gyros", gyros}}.dump(2) + "\n");
}

}  // namespace gyrofuse::formats
