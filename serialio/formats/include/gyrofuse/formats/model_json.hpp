#pragma once
// model.json, the array model (schema in docs/model-json.md).
#include <array>
#include <filesystem>
#include <optional>
#include <string>

#include "gyrofuse/core/identify.hpp"
#include "gyrofuse/core/model.hpp"
#include "gyrofuse/core/simulator.hpp"

namespace gyrofuse::formats {

/// Reads and validates model.json: each axis's model (a key is one value for every axis or
/// {"x", "y", "z"}) and the gyros' mounting. Unknown keys, wrong types, wrong list lengths and values
/// out of range are Error(kBadInput) naming the file, the axis and the key.
[[nodiscard]] core::BoardModel read_model(const std::filesystem::path& path);

/// Writes model.json; `source` says where the numbers come from ("simulate", "identify", ...).
/// A key the three axes share is written once at the top level.
void write_model(const std::filesystem::path& path, const core::BoardModel& model, const std::string& source);

/// The same for an identified model, with its per-axis `uncertainty_1sigma` and
/// `noise_at_sample_rate` (the samples' scatter and lag-1 correlation within the rests).
void write_identified_model(const std::filesystem::path& path, const core::IdentifiedModel& id, const std::string& source);

/// Reads a simulation spec (assets/presets/*.json, docs/simulator.md).
[[nodiscard]] core::SimulationSpec read_simulation_spec(const std::filesystem::path& path);

/// A thermal profile: soak:T, ramp:FROM:TO:RATE (degC/min), cycle:LO:HI:RATE:N, or the path of a
/// CSV t_s,temp_c (docs/thermal.md); Error(kBadInput) naming the text or the file and line.
[[nodiscard]] core::ThermalProfile parse_thermal_profile(const std::string& text);
[[nodiscard]] core::ThermalProfile read_thermal_profile_csv(const std::filesystem::path& path);
/// Reads a turntable profile CSV with the header t_s,rate_dps.
void read_turntable_csv(const std::filesystem::path& path, core::MotionSegment& segment);

}  // namespace gyrofuse::formats
