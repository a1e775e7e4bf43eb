#pragma once
// An array's samples on the regular grid of its sample period, in the smallest exact form: a
// capture keeps the wire's int16 counts with the board's LSB, so 24 h of six 3-axis gyros at
// 100 Hz take 311 MB instead of 1.2 GB of doubles; a CSV keeps doubles. Slots without a sample
// are telemetry gaps. Values read back equal ScienceFrame::rate_dps bit for bit.
#include <array>
#include <cstdint>
#include <filesystem>
#include <functional>
#include <memory>
#include <optional>
#include <span>
#include <vector>

#include "gyrofuse/core/board.hpp"
#include "gyrofuse/core/identify.hpp"
#include "gyrofuse/link/capture.hpp"
#include "gyrofuse/formats/csv.hpp"

namespace gyrofuse::pipeline {

/// The board's own fused rate, sent with each frame's last sample.
struct OnboardOutput {
  size_t slot = 0;
  std::array<double, 3> rate_dps{};
};

template <typename T>
class SlotStore;

class SampleGrid {
 public:
  SampleGrid() = default;
  /// The table's rows on the grid of dt_s: slot = round((t - t0) / dt). A row that lands on a
  /// slot already taken is counted in samples_off_grid() and dropped.
  static SampleGrid from_table(const GyroTable& table, double dt_s);
  /// A generic CSV's rows on the grid of their period (sample_period_s of the rows' times),
  /// read a block at a time: once, each row placed as it is read by the first block's period
  /// (checked at the end against the period of them all), or where that fails through a disk
  /// temporary of its rows; no table of it is held. A CSV whose rates are all whole counts of one LSB (a board's counts times its LSB)
  /// is kept as int16 counts, as a capture is, and reads back the same values.
  /// `window`: only the rows whose time from the file's first row it holds. `t_s`
  /// receives the kept rows' times (8 bytes a row), for the clock statistics. Error(kBadInput)
  /// naming the file for a malformed CSV (the reader's line and column), no rows, or fewer
  /// than two in the window.
  static SampleGrid from_csv(const std::filesystem::path& csv, const formats::CsvReadOptions& options, const link::CaptureWindow& window,
                             std::vector<double>& t_s);
  /// The counts straight into the grid at the frames' period, the grid growing as they come;
  /// a capture whose LSB changes, or whose board time jumps further ahead than its samples so
  /// far would fill, is read in two passes instead: the frames' layout, then the samples. `info` receives everything but the table (link statistics,
  /// housekeeping, events). Throws Error(kBadInput) when no science frame decodes or the board
  /// time jumps so far that the grid would be mostly empty. `window`: only the records it
  /// holds (link::CaptureWindow).
  static SampleGrid from_capture(const std::filesystem::path& dir, link::DecodedCapture& info, const link::CaptureWindow& window = {});

  [[nodiscard]] int gyros() const { return gyros_; }
  [[nodiscard]] int axes() const { return axes_; }
  [[nodiscard]] size_t slots() const { return present_.size(); }
  [[nodiscard]] size_t samples() const { return samples_; }  ///< slots that hold a sample
  [[nodiscard]] double t0_s() const { return t0_s_; }
  [[nodiscard]] double dt_s() const { return dt_s_; }
  [[nodiscard]] double time_s(size_t slot) const { return t0_s_ + static_cast<double>(slot) * dt_s_; }
  [[nodiscard]] bool present(size_t slot) const { return present_[slot] != 0; }
  /// The LSB in deg/s of the int16 counts the grid keeps (a capture's, or a CSV's of whole
  /// counts), or nullopt where it keeps the values themselves.
  [[nodiscard]] std::optional<double> counts_lsb_dps() const {
    return counts_ ? std::optional<double>(lsb_dps_) : std::nullopt;
  }
  /// From now on every reading is in the board frame: board axis a of gyro i is row a of its
  /// mounting times the chip's three axes (core::BoardModel::mounting). Empty: as recorded.
  /// Error(kBadInput) when the data does not have 3 axes of that many gyros.
  void set_mounting(std::vector<core::Mounting> mounting);
  [[nodiscard]] const std::vector<core::Mounting>& mounting() const { return mounting_; }
  /// Each chip's temperature reading, kept to the protocol's 0.01 degC (a capture: its frame's
  /// reading on each of the frame's samples). NaN in a gap or without temperatures.
  [[nodiscard]] bool has_temperature() const { return has_temperature_; }
  [[nodiscard]] double temperature_c(size_t slot, int gyro) const;
  /// temperature_c of gyro i's slots first .. first + count - 1, into `out` (resized).
  void temperatures_c(int gyro, size_t first, size_t count, std::vector<double>& out) const;
  /// The grid as core::fit_thermal reads it, in passes: the readings in the grid's current
  /// frame without the thermal compensation, and the temperatures; valid while the grid lives.
  [[nodiscard]] core::ThermalSamples thermal_samples() const;
  /// From now on every reading has b(T_e) subtracted (core::compensate_thermal, the same
  /// arithmetic), after the mounting; an empty model stops compensating. Error(kBadInput) when
  /// the data carries no temperatures or the model's gyros differ.
  void set_thermal(const core::ThermalModel& model);
  [[nodiscard]] const core::ThermalModel& thermal() const { return thermal_; }
  /// The N readings of one axis at a slot in deg/s, NaN in a gap; `compensated` false leaves
  /// the thermal compensation out (what a firmware that does not compensate fuses).
  void read(size_t slot, int axis, double* out_dps, bool compensated = true) const;
  /// read() of slots first .. first + count - 1, sample-major [j * N + i]: a block of the store
  /// at a time where the readings are the stored values as they are.
  void read_rows(size_t first, size_t count, int axis, double* out_dps, bool compensated = true) const;
  /// A reading other than the grid's own: in the board frame of `mounting` (empty: the chips'
  /// own axes, as recorded) and compensated with `thermal` (nullptr: not compensated), whose lags
  /// must be the grid's, for the element temperatures are the grid's. The on-board rerun reads as
  /// the board announces, the rate transfer fit the chips' outputs.
  struct Reading {
    const std::vector<core::Mounting>& mounting;
    const core::ThermalModel* thermal = nullptr;
  };
  /// As read(), the Reading's way. Error(kBadInput) for a mounting of another array.
  void read_in(const Reading& how, size_t slot, int axis, double* out_dps) const;
  [[nodiscard]] double value_dps(size_t slot, int axis, int gyro, bool compensated = true) const;
  /// One axis, sample-major [slot * N + i], as core's fusion and identification take it.
  [[nodiscard]] std::vector<double> axis_samples(int axis) const;
  /// One channel, [slot], NaN in the gaps, into `out` (resized): value_dps of every slot.
  void channel_samples(int axis, int gyro, size_t first, size_t count, std::vector<double>& out) const;
  /// The grid as identify reads it, one channel or a block of rows at a time, in the grid's current
  /// frame and compensation; valid while the grid lives.
  [[nodiscard]] core::StaticSamples static_samples() const;
  [[nodiscard]] bool has_onboard() const { return has_onboard_; }
  [[nodiscard]] const std::vector<OnboardOutput>& onboard() const { return onboard_; }
  /// Rows dropped because they were out of order or fell on a slot already taken.
  [[nodiscard]] std::uint64_t samples_off_grid() const { return off_grid_; }
  /// How many times the input was read to build the grid: 1, or 2 where one pass could not
  /// place its samples (docs/reports.md, "What each step keeps").
  [[nodiscard]] int input_passes() const { return input_passes_; }
  /// The longest run of empty slots, in s.
  [[nodiscard]] double max_gap_s() const;

 private:
  /// Rows first .. first + count - 1 as records [rates][temperatures (degC)][on-board rates].
  using RowRecords = std::function<void(size_t first, size_t count, std::vector<double>& out)>;
  /// The rows of times t_s on the grid of dt_s (a row on a slot already taken is counted in
  /// samples_off_grid and dropped); `layout` gives gyros, axes and which columns exist.
  /// `counts_lsb_dps`: every rate is a whole int16 count of it, and the grid keeps counts.
  static SampleGrid from_rows(const GyroTable& layout, std::span<const double> t_s, double dt_s, const RowRecords& read,
                              std::optional<double> counts_lsb_dps = std::nullopt);
  /// The gyros, axes and columns the grid holds (a table's header; a capture's frames carry the
  /// on-board rate and the temperatures).
  void set_layout(int gyros, int axes, bool onboard, bool temperature);
  void allocate(size_t slots, bool counts);
  /// Record r (row_record_width) into `slot` through the scratch vectors: its rates (as counts
  /// when the grid keeps counts), its temperatures in 0.01 degC, its on-board rate if any.
  void put_row(const GyroTable& layout, const double* r, size_t slot, std::vector<double>& record, std::vector<std::int16_t>& counts);
  /// Presence bits and store up to `slot` at least, a store block at a time (a grid that grows).
  void make_room(size_t slot);
  /// from_csv in one pass, the rows placed by the first block's period as they are read, or
  /// nullopt where it needs two: a time that jumps too far, rates that stop being whole counts,
  /// or a row the whole file's period would place elsewhere.
  static std::optional<SampleGrid> csv_in_one_pass(const std::filesystem::path& csv, const formats::CsvReadOptions& options,
                                                   const link::CaptureWindow& window, std::vector<double>& t_s);
  /// A one-pass reader's state: the period and origin it places rows by, the rows it kept.
  struct CsvPass;
  /// The second half of a large file, read on a second core onto a grid of its own.
  struct CsvTail;
  /// The origin, the period and the store from the first block with `rows` in the window;
  /// false where their period is not positive.
  bool start_csv(const GyroTable& block, const std::vector<size_t>& rows, CsvPass& pass);
  /// Places a block's `rows`, checking that they are whole counts unless start_csv has; false
  /// where the file needs two passes.
  bool place_csv_rows(const GyroTable& block, const std::vector<size_t>& rows, CsvPass& pass, bool counts_checked);
  /// The tail's rows onto its grid; nullopt where it needs the two passes or holds an error
  /// (which a sequential read names by its line).
  static std::optional<CsvTail> read_csv_tail(formats::GyroCsvReader& reader, const link::CaptureWindow& window, CsvTail tail);
  /// Appends a tail's slots after this grid's; false where its rows do not follow this grid's.
  bool join_csv_tail(CsvTail&& tail, CsvPass& pass);
  /// An empty grid of this one's layout, origin and kind of store.
  [[nodiscard]] SampleGrid empty_like() const;
  /// Through a disk temporary of the rows, then placed by the period of them all.
  static SampleGrid csv_in_two_passes(const std::filesystem::path& csv, const formats::CsvReadOptions& options,
                                      const link::CaptureWindow& window, std::vector<double>& t_s);
  /// from_capture in one pass, or nullopt (nothing kept) where it needs two.
  static std::optional<SampleGrid> capture_in_one_pass(const std::filesystem::path& dir, link::DecodedCapture& info,
                                                       const link::CaptureWindow& window);
  static SampleGrid capture_in_two_passes(const std::filesystem::path& dir, link::DecodedCapture& info, const link::CaptureWindow& window);
  /// Frame f's sample j into `slot` through `record`: its counts (T int16) or its values in
  /// deg/s (T double, frames without one LSB), its temperatures, and the board's fused rate at
  /// the frame's last sample.
  template <typename T>
  void put_frame_sample(const link::ScienceFrame& f, int j, size_t slot, std::vector<T>& record);
  /// Writes slot s's record: its samples, then its temperatures in 0.01 degC.
  template <typename T>
  void put(size_t s, const std::vector<T>& record);
  /// Makes what was put readable.
  void finish_store();
  /// read_rows of the stored values of chip axis `axis`, as recorded.
  void stored_rows(size_t first, size_t count, int axis, double* out) const;
  /// read_rows through the mounting, uncompensated.
  void board_rows(size_t first, size_t count, int axis, double* out) const;
  /// b(T_e) subtracted in place from board axis `axis` of the gyros [gyro, gyro + width) of
  /// slots first .. first + count - 1, values [j * width + i - gyro] (NaN in the gaps): every
  /// gyro of a block of rows, or one gyro's channel.
  void compensate(size_t first, size_t count, int axis, int gyro, int width, double* values) const;
  /// channel_samples of the stored values of chip axis `axis`, as recorded, into out.
  void stored_column(int axis, int gyro, size_t first, std::span<double> out) const;
  /// channel_samples through the mounting, uncompensated, into out.
  void board_column(int axis, int gyro, size_t first, std::span<double> out) const;
  /// read_rows of the stored values of `axis`, times `scale`.
  template <typename T>
  void stored_rows(const SlotStore<T>& store, double scale, size_t first, size_t count, int axis, double* out) const;
  /// Value v of the records, as `value` gives it, NaN in the gaps, into out.
  template <typename T, typename Value>
  void column(const SlotStore<T>& store, size_t v, size_t first, std::span<double> out, Value value) const;
  [[nodiscard]] bool compensating() const { return element_c_ != nullptr; }
  /// Gyro i's sense element temperature at `slot` (core::ThermalLag), in degC.
  [[nodiscard]] double element_c(size_t slot, int gyro) const;
  [[nodiscard]] double raw_dps(size_t slot, int axis, int gyro) const;
  [[nodiscard]] double value_in(const Reading& how, size_t slot, int axis, int gyro) const;
  int gyros_ = 0, axes_ = 0;
  double t0_s_ = 0.0, dt_s_ = 0.0;
  size_t samples_ = 0;
  std::uint64_t off_grid_ = 0;
  int input_passes_ = 1;
  std::vector<bool> present_;  // packed: a week of 100 Hz slots is 7.6 MB
  // Exactly one of the two holds the samples, in a disk temporary, record [a * N + i] and then
  // each chip's temperature in 0.01 degC at [axes * N + i]: a capture's counts (int16), or values
  // in deg/s (a table, or frames whose LSB changes).
  std::shared_ptr<SlotStore<std::int16_t>> counts_;
  double lsb_dps_ = 0.0;
  std::shared_ptr<SlotStore<double>> values_;
  bool has_temperature_ = false;
  bool has_onboard_ = false;
  std::vector<OnboardOutput> onboard_;
  std::vector<core::Mounting> mounting_;
  static constexpr std::int16_t kNoTemperature = -32768;
  core::ThermalModel thermal_;
  /// While compensating, each slot's element temperatures [slot * N + i], rounded to float as
  /// compensation takes them: in memory up to pipeline::kIntegralMemorySteps of them, in a disk
  /// temporary beyond (a week's are 1.4 GB). Each thread keeps the chunk of kElementChunk slots
  /// it read last, named by element_id_.
  static constexpr size_t kElementChunk = 16384;
  std::shared_ptr<core::StepTape<float>> element_c_;
  std::uint64_t element_id_ = 0;
};

}  // namespace gyrofuse::pipeline
