#pragma once
#include <filesystem>
#include <string>
#include <string_view>

namespace gyrofuse::reports {

/// Escapes text for HTML element content and attribute values (& < > " ').
[[nodiscard]] std::string html_escape(std::string_view text);

/// SHA-256 of a file, lower-case hex; throws Error(kBadInput) naming the file.
[[nodiscard]] std::string sha256_file(const std::filesystem::path& path);

}  // namespace gyrofuse::reports
