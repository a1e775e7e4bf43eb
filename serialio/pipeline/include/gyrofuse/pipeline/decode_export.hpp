#pragma once
// `gyrofuse decode`: a capture's archive to the generic CSV and its link statistics as JSON
// (docs/protocol.md, "Commands").
#include <cstdint>
#include <filesystem>

#include "gyrofuse/link/capture.hpp"

namespace gyrofuse::pipeline {

struct DecodeExport {
  std::uint64_t samples = 0;
  link::DecodedCapture decoded;  ///< without the table: rows go straight to the CSV
};

/// Row by row straight from the archive, so a day of data never sits in memory: `csv`
/// (t_s, g1_x ... gN_z in deg/s, onboard_x/y/z at each frame's last sample) and `json` (the
/// link statistics, events and board), either empty for none; the JSON is written whole or
/// not at all. Error(kBadInput) when the capture holds no science frame.
DecodeExport export_capture(const std::filesystem::path& capture, const std::filesystem::path& csv,
                            const std::filesystem::path& json);

}  // namespace gyrofuse::pipeline
