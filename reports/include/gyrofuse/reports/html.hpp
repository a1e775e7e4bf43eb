#pragma once
#include <filesystem>
#include <string>
#include <vector>
#include <string_view>

namespace gyrofuse::reports {

/// Escapes text for HTML element content and attribute values (& < > " ').
[[nodiscard]] std::string html_escape(std::string_view text);

/// SHA-256 of a file, lower-case hex; throws Error(kBadInput) naming the file.
[[nodiscard]] std::string sha256_file(const std::filesystem::path& path);
/// SHA-256 of the files' bytes one after the other, hex.
[[nodiscard]] std::string sha256_files(const std::vector<std::filesystem::path>& paths);
/// A report input's identity: a capture's raw.gfa hashed with all its volumes in order (the
/// same digest as the file alone for a capture of one volume), any other file alone.
[[nodiscard]] std::string input_sha256(const std::filesystem::path& input);

}  // namespace gyrofuse::reports
