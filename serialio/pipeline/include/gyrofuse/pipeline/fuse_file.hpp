#pragma once
// `gyrofuse fuse` as a library call: rows of a generic CSV (or of a decoded capture) stepped
// through one reference method and written out as they are fused, so a file of any length is
// fused in bounded memory (docs/formats.md, "fuse output").
#include <cstddef>
#include <filesystem>
#include <span>

#include "gyrofuse/core/fusion.hpp"
#include "gyrofuse/core/smoother.hpp"
#include "gyrofuse/formats/csv.hpp"

namespace gyrofuse::pipeline {

struct FuseFileResult {
  size_t rows = 0;       ///< rows read and written
  size_t gap_slots = 0;  ///< missing samples the filters predicted through
  std::vector<core::ProcessNoiseFit> rate_fits;  ///< per axis, with fit_rate_model
};

/// What a fuse run applies: a factory per board axis, and the gyros' mounting (empty: every
/// chip aligned with the board), which turns each row into the board frame before it is fused.
struct FuseSetup {
  const core::BoardFactory& factory;
  std::span<const core::Mounting> mounting;
  const core::ThermalModel& thermal;  ///< empty: no temperature compensation
};

/// Where fused rows go, one per input row: t_s, then rate_dps per axis, then sigma_dps per axis
/// (fused_header). The command writes them to a CSV; the Python module keeps them in arrays.
class FusedRows {
 public:
  virtual ~FusedRows() = default;
  virtual void row(std::span<const double> values) = 0;
};

/// Fused rows into a CSV with the fused header, renamed into place by close().
class FusedCsv final : public FusedRows {
 public:
  FusedCsv(const std::filesystem::path& path, int axes);
  void row(std::span<const double> values) override { out_.row(values); }
  void close() { out_.close(); }

 private:
  formats::CsvWriter out_;
};

/// Rows per block: the reader parses the next block on a second thread while this one is fused.
inline constexpr size_t kFuseBlockRows = 65536;

/// Fuses every row the reader yields into `output` (t_s, rate_dps[_x|_y|_z], sigma_dps[...]).
/// Each row is one filter step on the model's period; a time jump of k periods adds k - 1
/// predicted steps (a telemetry gap) without output rows. The period of the first block is
/// checked against the model's dt_s. Throws Error(kBadInput) naming `input_name`.
FuseFileResult fuse_csv(formats::GyroCsvReader& reader, const FuseSetup& setup, core::Arith arith,
                        const std::filesystem::path& output, const std::string& input_name,
                        size_t block_rows = kFuseBlockRows);

/// The same for rows already in memory (a decoded capture): same steps, same bytes.
FuseFileResult fuse_table(const GyroTable& table, const FuseSetup& setup, core::Arith arith,
                          const std::filesystem::path& output, const std::string& input_name);
/// The same rows into `out` instead of a file: the values the CSV holds, to the bit.
FuseFileResult fuse_table(const GyroTable& table, const FuseSetup& setup, core::Arith arith, FusedRows& out,
                          const std::string& input_name);
/// The ground smoother (smooth_input) of rows in memory into `out`. Error(kBadInput) naming
/// `input_name`, or `model_name` for the model's own errors.
FuseFileResult smooth_table(const GyroTable& table, const core::BoardModel& model, core::GroundMethod method, FusedRows& out,
                            const std::string& input_name, const std::string& model_name);

/// `gyrofuse fuse`: a capture directory or a CSV through one method of the model in
/// `model_path`; with fit_rate_model, each axis's q_rate is first fitted to the input (which is
/// then read twice). The model's errors and a gyro count that differs from the input's are
/// Error(kBadInput) naming the file.
FuseFileResult fuse_input(const std::filesystem::path& input, const std::filesystem::path& model_path,
                          const core::FuserOptions& options, core::Arith arith, const std::filesystem::path& output,
                          const formats::CsvReadOptions& csv = {}, bool fit_rate_model = false);

/// The checks every fuse run makes on its first block: samples, the period against the model's
/// dt_s (1 %), the gyro count, and three axes when the model gives a mounting.
void check_fuse_block(const GyroTable& block, const FuseSetup& setup, const std::string& input_name);

/// `gyrofuse fuse --method smoother|smoother-fixed`: the input's BLUE per axis on the model's
/// grid (a time jump leaves empty slots, which the smoother estimates but no row reports), the
/// ground smoother of the axes as lanes of one smoother, and one output row per input row, as
/// the causal fuse writes. A capture directory is read as it is decoded and a CSV as it is
/// parsed; the BLUE, the rows' times and the smoothed series go to disk temporaries, so memory
/// does not grow with the input (EuRoC and joined inputs still go through a table in memory).
FuseFileResult smooth_input(const std::filesystem::path& input, const std::filesystem::path& model_path, core::GroundMethod method,
                            const std::filesystem::path& output, const formats::CsvReadOptions& csv = {});

/// `--fit-rate-model`: each axis's q_rate fitted by ML to the input's BLUE (core::fit_rate_walk).
[[nodiscard]] std::vector<core::ProcessNoiseFit> fit_rate_walks(const std::filesystem::path& input, const core::BoardModel& model,
                                                                const std::filesystem::path& model_path, const formats::CsvReadOptions& csv = {});

/// Header of the fuse output for 1 or 3 axes.
[[nodiscard]] std::vector<std::string> fused_header(int axes);

}  // namespace gyrofuse::pipeline
