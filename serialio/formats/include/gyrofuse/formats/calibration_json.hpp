#pragma once
// The `calibration` key of model.json (what `gyrofuse calibrate` fitted, informational: the
// mounting carries the correction) and the true transfer matrices `simulate --calibration-out`
// writes (docs/calibration.md, docs/model-json.md).
#include <filesystem>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "gyrofuse/core/board.hpp"
#include "gyrofuse/core/calibration.hpp"

namespace gyrofuse::formats {

/// The fit's figures per gyro and chip axis with their 1 sigma; NaN (not determined) as null.
[[nodiscard]] nlohmann::json calibration_json(const core::ArrayCalibration& calibration);

/// Writes model.json: the model (its mounting the calibration's K^-1) and the `calibration` key.
void write_calibrated_model(const std::filesystem::path& path, const core::BoardModel& model,
                            const core::ArrayCalibration& calibration, const std::string& source);

/// Writes each gyro's true transfer matrix (chip output per board rate) as
/// {"gyros": [{"transfer": [[...], [...], [...]]}, ...]}.
void write_transfer_truth(const std::filesystem::path& path, const std::vector<Eigen::Matrix3d>& transfer);

}  // namespace gyrofuse::formats
