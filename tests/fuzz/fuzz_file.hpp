#pragma once
// What every parser target shares: the input as a file (the parsers read files users write by
// hand), and the contract each checks: a parse succeeds, or it raises Error(kBadInput)
// whose message names the file. Any other exception escapes to libFuzzer and counts as a crash.
#include <unistd.h>

#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <string>

#include "gyrofuse/base/error.hpp"

namespace gyrofuse::fuzz {

/// The input written to this process's file with the given suffix; returns its path.
inline const std::filesystem::path& as_file(const std::uint8_t* data, std::size_t size, const char* suffix) {
  static const std::filesystem::path path =
      std::filesystem::temp_directory_path() / ("gyrofuse_fuzz_" + std::to_string(::getpid()) + suffix);
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out.write(reinterpret_cast<const char*>(data), static_cast<std::streamsize>(size));
  return path;
}

/// Runs `parse`; a bad-input error must name the file, and must be a bad-input error.
template <typename Parse>
void expect_parse_or_named_error(const std::filesystem::path& path, Parse parse) {
  try {
    parse();
  } catch (const Error& e) {
    if (e.kind() != ErrorKind::kBadInput || std::string(e.what()).find(path.string()) == std::string::npos) std::abort();
  }
}

inline void require_finite(double v) {
  if (!std::isfinite(v)) std::abort();
}

}  // namespace gyrofuse::fuzz
