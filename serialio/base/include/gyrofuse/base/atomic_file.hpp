#pragma once
// Output files that are whole or absent: written under a temporary name beside the target,
// synced, then renamed over it, so a failed or killed command never leaves a half-written file.
#include <filesystem>
#include <string_view>

namespace gyrofuse {

/// Writes `text` to `path` atomically. Throws Error(kEnvironment) naming the file and the cause
/// (a missing directory, a full disk) and removes the temporary file.
void write_file_atomically(const std::filesystem::path& path, std::string_view text);

/// Creates an output directory and its parents. Throws Error(kEnvironment) naming the directory
/// and the cause (a read-only file system, a path under /proc, a file in the way).
void create_output_directory(const std::filesystem::path& dir);

}  // namespace gyrofuse
