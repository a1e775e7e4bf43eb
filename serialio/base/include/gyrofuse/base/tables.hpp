#pragma once
// The neutral tables every layer passes around: gyro samples with their times, and a reference
// rate. No reader or writer here: the link decodes into them, the file formats read and write
// them (formats/csv.hpp).
#include <cstddef>
#include <span>
#include <string>
#include <vector>

namespace gyrofuse {

struct GyroTable {
  int gyros = 0;
  int axes = 1;                       ///< 1 or 3
  std::vector<double> t_s;
  /// rate_dps[(k * axes + a) * gyros + i]: sample k, axis a, gyro i. Each axis of a row is
  /// the N readings the fusion engine steps on, so a row needs no reordering to be fused.
  std::vector<double> rate_dps;
  bool has_onboard = false;
  std::vector<double> onboard_dps;    ///< [k * 3 + a]; NaN where empty
  bool has_temperature = false;
  std::vector<double> temperature_c;  ///< [k * gyros + i], degC; NaN where empty

  [[nodiscard]] size_t samples() const { return t_s.size(); }
  /// Readings per row: axes * gyros.
  [[nodiscard]] size_t row_width() const { return static_cast<size_t>(axes) * static_cast<size_t>(gyros); }
  /// Sample-major samples of one axis, [k * gyros + i], as the fusion engine takes them.
  [[nodiscard]] std::vector<double> axis_samples(int axis) const;
  /// Median sample period in s.
  [[nodiscard]] double period_s() const;
  /// Drops the rows and keeps the capacity (a streaming reader reuses one block).
  void clear_rows();

  /// Places each row on the regular grid of the period: slot[k] = round((t_k - t_0) / period).
  /// Slots without a row are telemetry gaps.
  struct Grid {
    std::vector<size_t> slot;  ///< slot of each row; empty when every row k is slot k (no gap)
    size_t slots = 0;
    [[nodiscard]] size_t slot_of(size_t row) const { return slot.empty() ? row : slot[row]; }
    [[nodiscard]] bool contiguous() const { return slot.empty(); }
  };
  [[nodiscard]] Grid grid(double period_s) const;
  /// One axis on the grid, sample-major [slot * gyros + i], NaN in the gaps.
  [[nodiscard]] std::vector<double> gridded_axis(int axis, const Grid& grid) const;
  /// Slots first .. first + count - 1 of gridded_axis, into `out` (resized).
  void gridded_block(int axis, const Grid& grid, size_t first, size_t count, std::vector<double>& out) const;
  /// Every axis on the grid, as gridded_axis gives each.
  [[nodiscard]] std::vector<std::vector<double>> gridded_axes(const Grid& grid) const;
  /// The temperatures on the grid, [slot * gyros + i], NaN in the gaps; empty without them.
  [[nodiscard]] std::vector<double> gridded_temperatures(const Grid& grid) const;
  /// One channel (gyro, axis) on the grid, NaN in the gaps, written into `out` (resized).
  void gridded_channel(int gyro, int axis, const Grid& grid, std::vector<double>& out) const;
};

/// A board-frame reference rate, as a truth CSV holds it (t_s,rate_dps_x,rate_dps_y,rate_dps_z).
struct TruthTable {
  std::vector<double> t_s;
  std::vector<double> rate_dps;  ///< [k * 3 + axis]
};
/// Median of the intervals between successive times, in s; 0 with fewer than 2 times. Beyond
/// 2^20 intervals, the median of every k-th interval (evenly spread over the record).
[[nodiscard]] double median_period_s(std::span<const double> t_s);
/// The sample period of a record, in s: the median interval, refined when the stamps jitter by
/// the least-squares slope of the times against their slots on the median's grid, over windows
/// four times longer each from 16 stamps (each window's slope keeps the next one's drift under a
/// quarter slot for a jitter of up to 3 % of the period). A jittered median is off by about sigma / sqrt(n), which over a day
/// moves the grid by whole slots and drops samples as collisions; jitter-free stamps (an
/// interquartile range of the intervals under 1e-7 of the median) keep the median exactly.
[[nodiscard]] double sample_period_s(std::span<const double> t_s);

/// Channel names for a table: g1..gN or g1_x..gN_z.
[[nodiscard]] std::vector<std::string> channel_names(int gyros, int axes);

}  // namespace gyrofuse
