#pragma once
// `gyrofuse fuse` as a library call: rows of a generic CSV (or of a decoded capture) stepped
// through one reference method and written out as they are fused, so a file of any length is
// fused in bounded memory (docs/formats.md, "fuse output").
#include <cstddef>
#include <filesystem>
#include <span>

#include "gyrofuse/core/fusion.hpp"
#include "gyrofuse/serialio/csv.hpp"

namespace gyrofuse::io {

struct FuseFileResult {
  size_t rows = 0;       ///< rows read and written
  size_t gap_slots = 0;  ///< missing samples the filters predicted through
};

/// What a fuse run applies: a factory per board axis, and the gyros' mounting (empty: every
/// chip aligned with the board), which turns each row into the board frame before it is fused.
struct FuseSetup {
  const core::BoardFactory& factory;
  std::span<const core::Mounting> mounting;
};

/// Rows per block: the reader parses the next block on a second thread while this one is fused.
inline constexpr size_t kFuseBlockRows = 65536;

/// Fuses every row the reader yields into `output` (t_s, rate_dps[_x|_y|_z], sigma_dps[...]).
/// Each row is one filter step on the model's period; a time jump of k periods adds k - 1
/// predicted steps (a telemetry gap) without output rows. The period of the first block is
/// checked against the model's dt_s. Throws Error(kBadInput) naming `input_name`.
FuseFileResult fuse_csv(GyroCsvReader& reader, const FuseSetup& setup, core::Arith arith,
                        const std::filesystem::path& output, const std::string& input_name,
                        size_t block_rows = kFuseBlockRows);

/// The same for rows already in memory (a decoded capture): same steps, same bytes.
FuseFileResult fuse_table(const GyroTable& table, const FuseSetup& setup, core::Arith arith,
                          const std::filesystem::path& output, const std::string& input_name);

/// `gyrofuse fuse`: a capture directory or a CSV through one method of the model in
/// `model_path`. The model's errors and a gyro count that differs from the input's are
/// Error(kBadInput) naming the file.
FuseFileResult fuse_input(const std::filesystem::path& input, const std::filesystem::path& model_path,
                          const core::FuserOptions& options, core::Arith arith, const std::filesystem::path& output,
                          const CsvReadOptions& csv = {});

/// Header of the fuse output for 1 or 3 axes.
[[nodiscard]] std::vector<std::string> fused_header(int axes);

}  // namespace gyrofuse::io
