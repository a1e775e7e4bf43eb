#pragma once
#include <filesystem>
#include <nlohmann/json.hpp>

namespace gyrofuse::formats {
/// Parses a JSON file; Error(kBadInput) names the file and the byte offset of a syntax error.
[[nodiscard]] nlohmann::json parse_json_file(const std::filesystem::path& path);
}  // namespace gyrofuse::formats
