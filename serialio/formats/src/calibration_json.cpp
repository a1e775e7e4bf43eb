#include "gyrofuse/formats/calibration_json.hpp"

#include <cmath>

#include "gyrofuse/base/atomic_file.hpp"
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
          {"bias_dps", number_or_null(c.bias_dps)},
          {"bias_1sigma_dps", number_or_null(c.bias_1sigma_dps)},
          {"residual_rms_dps", c.residual_rms_dps}};
}

}  // namespace

json calibration_json(const core::ArrayCalibration& cal) {
  json gyros = json::array();
  for (const core::GyroCalibration& g : cal.gyro) {
    json axes = json::object();
    constexpr const char* kChipAxis[] = {"chip_x", "chip_y", "chip_z"};
    for (std::size_t a = 0; a < 3; ++a) axes[kChipAxis[a]] = chip_axis_json(g.axis[a]);
    gyros.push_back({{"transfer", matrix_json(g.transfer)}, {"transfer_1sigma", matrix_json(g.transfer_1sigma)}, {"axes", axes}});
  }
  return {{"method", cal.plateaus > 0 || cal.moving_samples > 0 ? "rate table (IEEE Std 952 rate transfer test)" : "known turns between rests"},
          {"board_axes_turned", {{"x", cal.board_axis_turned[0]}, {"y", cal.board_axis_turned[1]}, {"z", cal.board_axis_turned[2]}}},
          {"full_scale_dps", cal.full_scale_dps},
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

void write_transfer_truth(const std::filesystem::path& path, const std::vector<Eigen::Matrix3d>& transfer) {
  json gyros = json::array();
  for (const Eigen::Matrix3d& k : transfer) gyros.push_back({{"transfer", matrix_json(k)}});
  write_file_atomically(path, json{{"gyros", gyros}}.dump(2) + "\n");
}

}  // namespace gyrofuse::formats
