#pragma once
#include <nlohmann/json.hpp>
#include <string>

#include "gyrofuse/core/board.hpp"

namespace gyrofuse::formats {
/// model.json's document of a model: its source, dt_s, each axis's keys, mounting and thermal.
[[nodiscard]] nlohmann::json model_document(const core::BoardModel& model, const std::string& source);
}  // namespace gyrofuse::formats
