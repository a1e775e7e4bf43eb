#pragma once
// The generic CSV of gyro samples (docs/formats.md):
//   t_s,g1,g2,...              one axis, rates in dps
//   t_s,g1_x,g1_y,g1_z,g2_x,...  three axes
// optionally followed by onboard_x,onboard_y,onboard_z (the board's fused rate; may be empty).
#include <cstddef>
#include <filesystem>
#include <string>
#include <vector>

namespace gyrofuse::io {

struct GyroTable {
  int gyros = 0;
  int axes = 1;                       ///< 1 or 3
  std::vector<double> t_s;
  /// rate_dps[(k * axes + a) * gyros + i]: sample k, axis a, gyro i.
  std::vector<double> rate_dps;
  bool has_onboard = false;
  std::vector<double> onboard_dps;    ///< [k * 3 + a]; NaN where empty

  [[nodiscard]] size_t samples() const { return t_s.size(); }
  /// Sample-major samples of one axis, [k * gyros + i], as the fusion engine takes them.
  [[nodiscard]] std::vector<double> axis_samples(int axis) const;
  /// Median sample period in s.
  [[nodiscard]] double period_s() const;

  /// Places each row on the regular grid of the period: slot[k] = round((t_k - t_0) / period).
  /// Slots without a row are telemetry gaps.
  struct Grid {
    std::vector<size_t> slot;
    size_t slots = 0;
  };
  [[nodiscard]] Grid grid(double period_s) const;
  /// One axis on the grid, sample-major [slot * gyros + i], NaN in the gaps.
  [[nodiscard]] std::vector<double> gridded_axis(int axis, const Grid& grid) const;
};

/// A truth CSV t_s,rate_dps_x,rate_dps_y,rate_dps_z (as written by simulate --truth).
struct TruthTable {
  std::vector<double> t_s;
  std::vector<double> rate_dps;  ///< [k * 3 + axis]
};
[[nodiscard]] TruthTable read_truth_csv(const std::filesystem::path& path);

/// Reads the generic CSV. Throws Error(kBadInput) naming the file, line and column for a
/// bad header, a ragged row, text in a number, NaN/Inf, or non-increasing time.
[[nodiscard]] GyroTable read_gyro_csv(const std::filesystem::path& path);

/// Channel names for a table: g1..gN or g1_x..gN_z.
[[nodiscard]] std::vector<std::string> channel_names(int gyros, int axes);

}  // namespace gyrofuse::io

#include <cstdio>
#include <span>

namespace gyrofuse::io {

/// Streaming CSV writer: numbers in the shortest form that round-trips a double
/// (equivalent to %.17g); NaN is written as an empty cell.
class CsvWriter {
 public:
  CsvWriter(const std::filesystem::path& path, const std::vector<std::string>& header);
  ~CsvWriter();
  CsvWriter(const CsvWriter&) = delete;
  CsvWriter& operator=(const CsvWriter&) = delete;
  void row(std::span<const double> values);
  /// Flushes and reports a write error (disk full) as Error(kBadInput) naming the file.
  void close();

 private:
  std::filesystem::path path_;
  std::FILE* file_ = nullptr;
  std::string buffer_;
};

}  // namespace gyrofuse::io
