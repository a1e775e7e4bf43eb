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
/// A report input's identity: a capture's raw.gfa hashed with all its volumes in order, each as
/// written (a compressed one decompressed), so compressing a volume keeps the identity and a
/// capture of one volume has the file's own digest; any other file alone.
[[nodiscard]] std::string input_sha256(const std::filesystem::path& input);

}  // namespace gyrofuse::reports
