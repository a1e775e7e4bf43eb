#pragma once
// The generic CSV of gyro samples (docs/formats.md):
//   t_s,g1,g2,...              one axis, rates in dps
//   t_s,g1_x,g1_y,g1_z,g2_x,...  three axes
// optionally followed by onboard_x,onboard_y,onboard_z (the board's fused rate) and
// temp_c_1..temp_c_N (each chip's temperature in degC), in either order; their cells may be empty.
#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <memory>
#include <span>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "gyrofuse/base/tables.hpp"

namespace gyrofuse::formats {


/// How to read a generic CSV. The separator is detected from the header unless given:
/// ',' when the header has one, else ';', else a tab. With ';' or a tab, a decimal comma
/// (as spreadsheets in many locales write) is read as a decimal point.
struct CsvReadOptions {
  char delimiter = 0;  ///< 0: detect; otherwise ',', ';' or '\t'
  /// Rates in counts: deg/s per count (the gyro's LSB); 1 for rates already in deg/s. The
  /// on-board columns are not scaled.
  double lsb_dps = 1.0;
  /// Seconds per unit of the time column: 1e-9 for ns, 1e-6 for us, 1e-3 for ms. Unset: the
  /// column's name says it (t_s, t_ms, t_us or t_ns); a name that says otherwise is an error.
  std::optional<double> time_unit_s;
  /// Further files (several EuRoC imu0.csv of one rig, or generic CSVs) whose gyros join the
  /// input's as one array, rows aligned by time (inputs.hpp, load_gyro_input).
  std::vector<std::filesystem::path> joined_inputs;
};

/// Streams the rows of a generic CSV (docs/formats.md) through a fixed read buffer, so a file
/// of any length is read in bounded memory; a UTF-8 byte-order mark is skipped. Throws
/// Error(kBadInput) naming the file, line and column for a bad header, a ragged row, text in
/// a number, NaN/Inf, or non-increasing time.
class GyroCsvReader {
 public:
  explicit GyroCsvReader(const std::filesystem::path& path, CsvReadOptions options = {});
  ~GyroCsvReader();
  GyroCsvReader(const GyroCsvReader&) = delete;
  GyroCsvReader& operator=(const GyroCsvReader&) = delete;

  /// An empty table with the header's layout (gyros, axes, onboard columns).
  [[nodiscard]] const GyroTable& layout() const { return layout_; }
  /// Rows expected from the file's size and its first row, for reserving.
  [[nodiscard]] size_t estimated_rows() const;
  /// Appends up to max_rows rows to `table` (which must have this reader's layout); returns how
  /// many were appended, 0 at the end of the file.
  size_t read(GyroTable& table, size_t max_rows);

  /// Splits off the rest of the file from the first line start at or after byte `offset`: this
  /// reader then stops there, and the returned one reads from there to the end, with this
  /// header, counting its lines from 1 (its messages name lines relative to the split). Null
  /// when the file is too short to split there.
  [[nodiscard]] std::unique_ptr<GyroCsvReader> split_at(size_t offset);
  /// split_at the middle of a file of at least kSplitBytes, for a second core; null for a
  /// smaller file, or when this process may run on one processor only (a taskset or cgroup may
  /// allow fewer than the machine has).
  [[nodiscard]] std::unique_ptr<GyroCsvReader> split_in_half();
  static constexpr size_t kSplitBytes = size_t{16} << 20;

 private:
  /// read() before the unit scaling.
  size_t read_rows(GyroTable& table, size_t max_rows);
  GyroCsvReader(const GyroCsvReader& header, size_t from);
  void fill();
  /// Bytes to read at a time: 1 MiB, or what is left of a smaller file.
  [[nodiscard]] size_t read_block_bytes() const;
  /// Makes complete_ one past the last newline in the buffer (reading more as needed, and ending
  /// a last line that has none); false at the end of the file.
  bool refill_lines();
  void parse_header();
  bool next_line(std::string_view& line);
  /// A plain row at p, parsed where it lies (the buffer holds its newline): returns one past its
  /// newline, or null, leaving the table as it was, when the row needs the careful path.
  const char* parse_row_in_place(const char* p, GyroTable& table);
  /// Reads a row that the in-place path could not (a decimal comma), or names what is wrong.
  void parse_row_cell_by_cell(std::string_view line, GyroTable& table);
  /// Columns after the rates: onboard_x..z are extras 0..2, temp_c_i is extra 2 + i.
  static constexpr size_t kMaxExtras = 3 + 16;
  void accept_row(double t_s, const double* extras, GyroTable& table);
  void parse_extra_columns(size_t first, const std::string& separated);

  std::filesystem::path path_;
  std::string file_;
  int fd_ = -1;
  size_t file_bytes_ = 0;
  std::vector<char> buffer_;
  size_t begin_ = 0, end_ = 0;   ///< unparsed bytes in buffer_
  size_t complete_ = 0;           ///< one past the last newline in buffer_ (lines to parse)
  size_t file_offset_ = 0;        ///< bytes read from the file so far (from the start)
  size_t stop_offset_ = static_cast<size_t>(-1);  ///< reading ends here (a split)
  bool eof_ = false;
  long line_no_ = 0;
  char delimiter_ = ',';
  double lsb_dps_ = 1.0, time_unit_s_ = 1.0;
  std::optional<double> asked_time_unit_s_;
  [[nodiscard]] double header_time_unit(const std::string& separated) const;
  GyroTable layout_;
  std::vector<std::string> header_;
  std::vector<size_t> destination_;  ///< rate column c -> index within a row of rate_dps
  std::vector<size_t> extra_slot_;   ///< extra column e -> its extra (see kMaxExtras)
  std::vector<std::uint8_t> plain_columns_;  ///< columns still tried on the plain-decimal path
  size_t header_bytes_ = 0;     ///< through the header's newline
  size_t first_row_bytes_ = 0;
  double last_t_s_ = 0.0;
  bool any_row_ = false;
};

/// Reads a whole generic CSV, capacity reserved from the file size; over 16 MiB, as two halves on
/// two threads when two processors are usable (any error: read again in one pass, so that the
/// message names the exact line).
[[nodiscard]] GyroTable read_gyro_csv(const std::filesystem::path& path, CsvReadOptions options = {});

/// A truth CSV t_s,rate_dps_x,rate_dps_y,rate_dps_z (as written by simulate --truth).
[[nodiscard]] TruthTable read_truth_csv(const std::filesystem::path& path);

}  // namespace gyrofuse::formats

#include <cstdint>
#include <cstdio>
#include <span>

namespace gyrofuse::formats {

/// Streaming CSV writer: numbers in the shortest form that round-trips a double
/// (equivalent to %.17g); NaN is written as an empty cell. Rows are formatted into a fixed
/// buffer written out in 1 MiB blocks. Values seen recently (a converged sigma; the few
/// thousand distinct values of quantised samples, counts times the LSB) are kept with their
/// text in a small direct-mapped cache and copied instead of formatted again.
/// Writes PATH.partial and renames it to PATH on close(), so a command that fails midway leaves
/// no half-written CSV behind: a writer destroyed without close() removes its partial file.
class CsvWriter {
 public:
  CsvWriter(const std::filesystem::path& path, const std::vector<std::string>& header);
  ~CsvWriter();
  CsvWriter(const CsvWriter&) = delete;
  CsvWriter& operator=(const CsvWriter&) = delete;
  void row(std::span<const double> values);
  /// Flushes, syncs and renames into place; a write error (a full disk) is Error(kEnvironment)
  /// naming the file, and leaves neither file.
  void close();

 private:
  /// A value written and its text.
  struct CachedCell {
    std::uint64_t bits = 0;
    std::uint8_t length = 0;
    bool valid = false;
    char text[32];
  };
  static constexpr size_t kCacheSlots = 4096;
  void flush();
  void cell(double value);

  std::filesystem::path path_, partial_;
  std::FILE* file_ = nullptr;
  std::vector<char> buffer_;
  size_t used_ = 0;
  std::vector<CachedCell> cache_;  ///< kCacheSlots, indexed by a hash of the value's bits
};

}  // namespace gyrofuse::formats
