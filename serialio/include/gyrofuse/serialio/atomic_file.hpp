#pragma once
// Output files that are whole or absent: written under a temporary name beside the target,
// synced, then renamed over it, so a failed or killed command never leaves a half-written file.
#include <filesystem>
#include <string_view>

namespace gyrofuse::io {

/// Writes `text` to `path` atomically. Throws Error(kBadInput) naming the file and the cause
/// (a missing directory, a full disk) and removes the temporary file.
void write_file_atomically(const std::filesystem::path& path, std::string_view text);

}  // namespace gyrofuse::io
