#pragma once
// The `calibration` key of model.json (what `gyrofuse calibrate` fitted, informational: the
// mounting carries the correction) and the true transfer matrices `simulate --calibration-out`
// writes (docs/calibration.md, docs/model-json.md).
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "gyrofuse/core/board.hpp"
#include "gyrofuse/core/calibration.hpp"
#include "gyrofuse/core/simulator.hpp"

namespace gyrofuse::formats {

/// The fit's figures per gyro and chip axis with their 1 sigma; NaN (not determined) as null.
[[nodiscard]] nlohmann::json calibration_json(const core::ArrayCalibration& calibration);

/// Writes model.json: the model (its mounting the calibration's K^-1) and the `calibration` key.
void write_calibrated_model(const std::filesystem::path& path, const core::BoardModel& model,
                            const core::ArrayCalibration& calibration, const std::string& source);

/// The `calibration` key of a model.json, read back as calibrate wrote it (NaN for null);
/// nullopt when the model has none. Error(kBadInput) naming the file and the key.
[[nodiscard]] std::optional<core::ArrayCalibration> read_model_calibration(const std::filesystem::path& path);

/// Writes each gyro's true transfer matrix (chip output per board rate) and its chip axes'
/// nonlinearity terms as {"gyros": [{"transfer": [[...], [...], [...]],
/// "scale_quadratic_ppm_per_dps": [x, y, z], "scale_asymmetry_ppm": [x, y, z]}, ...]}.
void write_transfer_truth(const std::filesystem::path& path, const std::vector<Eigen::Matrix3d>& transfer,
                          const std::vector<core::GyroNoiseSpec>& gyros);

}  // namespace gyrofuse::formats
