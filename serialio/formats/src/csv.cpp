#include "gyrofuse/formats/csv.hpp"

#include <fcntl.h>
#include <sched.h>
#include <fast_float/fast_float.h>
#include <fmt/format.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <bit>
#include <cerrno>
#include <charconv>
#include <cmath>
#include <cstring>
#include <fstream>
#include <future>
#include <limits>
#include <numeric>
#include <optional>
#include <string_view>

#include "gyrofuse/core/model.hpp"
#include "gyrofuse/base/error.hpp"

namespace gyrofuse::formats {

namespace {

constexpr size_t kReadBlockBytes = size_t{1} << 20;

bool is_blank(char c, char delimiter) { return c == ' ' || c == '\r' || (c == '\t' && delimiter != '\t'); }

std::string_view trim(std::string_view s, char delimiter = ',') {
  while (!s.empty() && is_blank(s.front(), delimiter)) s.remove_prefix(1);
  while (!s.empty() && is_blank(s.back(), delimiter)) s.remove_suffix(1);
  return s;
}

std::vector<std::string_view> split(std::string_view line, char delimiter = ',') {
  std::vector<std::string_view> cells;
  size_t start = 0;
  while (true) {
    const size_t at = line.find(delimiter, start);
    cells.push_back(line.substr(start, at == std::string_view::npos ? std::string_view::npos : at - start));
    if (at == std::string_view::npos) break;
    start = at + 1;
  }
  return cells;
}

std::string delimiter_name(char delimiter) {
  return delimiter == '\t' ? "a tab" : fmt::format("'{}'", delimiter);
}

char detect_delimiter(std::string_view header) {
  for (char c : {',', ';', '\t'})
    if (header.find(c) != std::string_view::npos) return c;
  return ',';
}

/// Clinger's fast path for the plain decimals loggers write ([-]digits[.digits], at most 15
/// significant digits): the digits form an integer m < 2^53 and the value is m / 10^f with
/// 10^f exact (f <= 22), so one IEEE division gives the correctly rounded double, the same as
/// any correct parser. kNotPlain leaves the number to fast_float (exponents, anything else);
/// kTooLong says the column writes more digits than the fast path takes.
enum class Plain { kRead, kNotPlain, kTooLong };

Plain parse_plain_decimal(const char*& p, const char* end, double& value) {
  static constexpr double kPow10[] = {1e0, 1e1, 1e2, 1e3, 1e4, 1e5, 1e6, 1e7, 1e8, 1e9, 1e10, 1e11, 1e12, 1e13, 1e14, 1e15};
  constexpr int kMaxDigits = 15;
  const bool negative = p < end && *p == '-';
  const char* q = p + (negative ? 1 : 0);
  std::uint64_t m = 0;  // may wrap on a long number, which is then not used
  auto read_digits = [&] {
    const char* start = q;
    for (; q < end && static_cast<unsigned char>(*q - '0') <= 9; ++q) m = m * 10 + static_cast<std::uint64_t>(*q - '0');
    return static_cast<int>(q - start);
  };
  const int whole = read_digits();
  if (whole == 0) return Plain::kNotPlain;
  int fraction = 0;
  if (q < end && *q == '.') {
    ++q;
    fraction = read_digits();
    if (fraction == 0) return Plain::kNotPlain;
  }
  if (whole + fraction > kMaxDigits) return Plain::kTooLong;
  if (q < end && (*q == 'e' || *q == 'E')) return Plain::kNotPlain;
  const double magnitude = static_cast<double>(m) / kPow10[fraction];
  value = negative ? -magnitude : magnitude;
  p = q;
  return Plain::kRead;
}

/// Parses a whole cell as a number; a decimal comma is accepted where ',' is not the separator.
bool parse_number(std::string_view cell, char delimiter, double& value) {
  const auto whole = fast_float::from_chars(cell.data(), cell.data() + cell.size(), value);
  if (whole.ec == std::errc() && whole.ptr == cell.data() + cell.size()) return true;
  if (delimiter == ',' || cell.size() >= 64 || cell.find(',') == std::string_view::npos) return false;
  char copy[64];
  std::replace_copy(cell.begin(), cell.end(), copy, ',', '.');
  const auto comma = fast_float::from_chars(copy, copy + cell.size(), value);
  return comma.ec == std::errc() && comma.ptr == copy + cell.size();
}

}  // namespace

GyroCsvReader::GyroCsvReader(const std::filesystem::path& path, CsvReadOptions options)
    : path_(path), file_(path.string()), delimiter_(options.delimiter), lsb_dps_(options.lsb_dps),
      asked_time_unit_s_(options.time_unit_s) {
  if (!(std::isfinite(lsb_dps_) && lsb_dps_ > 0.0) || !(asked_time_unit_s_.value_or(1.0) > 0.0))
    throw_bad_input(fmt::format("{}: the LSB ({} deg/s) and the time unit ({} s) must be positive", file_, lsb_dps_,
                                asked_time_unit_s_.value_or(1.0)));
  fd_ = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd_ < 0) throw_bad_input(fmt::format("{}: cannot open for reading", file_));
  struct stat st {};
  if (::fstat(fd_, &st) == 0 && S_ISREG(st.st_mode)) file_bytes_ = static_cast<size_t>(st.st_size);
  ::posix_fadvise(fd_, 0, 0, POSIX_FADV_SEQUENTIAL);
  try {
    buffer_.resize(2 * read_block_bytes());
    parse_header();
  } catch (...) {
    // A constructor that throws runs no destructor: without this every file with a bad header
    // kept its descriptor open (found by fuzzing: the process ran out of descriptors).
    ::close(fd_);
    throw;
  }
}

GyroCsvReader::GyroCsvReader(const GyroCsvReader& header, size_t from)
    : path_(header.path_),
      file_(header.file_),
      file_bytes_(header.file_bytes_),
      file_offset_(from),
      delimiter_(header.delimiter_),
      lsb_dps_(header.lsb_dps_),
      time_unit_s_(header.time_unit_s_),
      asked_time_unit_s_(header.asked_time_unit_s_),
      layout_(header.layout_),
      header_(header.header_),
      destination_(header.destination_),
      extra_slot_(header.extra_slot_),
      plain_columns_(header.plain_columns_),
      header_bytes_(from),
      first_row_bytes_(header.first_row_bytes_) {
  fd_ = ::open(path_.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd_ >= 0 && ::lseek(fd_, static_cast<off_t>(from), SEEK_SET) < 0) {
    ::close(fd_);
    fd_ = -1;
  }
  if (fd_ < 0) throw_bad_input(fmt::format("{}: cannot open for reading", file_));
  ::posix_fadvise(fd_, 0, 0, POSIX_FADV_SEQUENTIAL);
  buffer_.resize(2 * read_block_bytes());
}

std::unique_ptr<GyroCsvReader> GyroCsvReader::split_at(size_t offset) {
  if (offset < file_offset_ || offset >= file_bytes_) return nullptr;
  // The first line start at or after offset.
  char probe[4096];
  for (size_t at = offset - 1;;) {
    const ssize_t got = ::pread(fd_, probe, sizeof probe, static_cast<off_t>(at));
    if (got <= 0) return nullptr;
    if (const void* nl = std::memchr(probe, '\n', static_cast<size_t>(got))) {
      const size_t start = at + static_cast<size_t>(static_cast<const char*>(nl) - probe) + 1;
      if (start >= file_bytes_) return nullptr;
      stop_offset_ = start;
      return std::unique_ptr<GyroCsvReader>(new GyroCsvReader(*this, start));
    }
    at += static_cast<size_t>(got);
  }
}

std::unique_ptr<GyroCsvReader> GyroCsvReader::split_in_half() {
  cpu_set_t cpus;
  CPU_ZERO(&cpus);
  const bool several = ::sched_getaffinity(0, sizeof cpus, &cpus) == 0 && CPU_COUNT(&cpus) > 1;
  return several && file_bytes_ >= kSplitBytes ? split_at(file_bytes_ / 2) : nullptr;
}

GyroCsvReader::~GyroCsvReader() {
  if (fd_ >= 0) ::close(fd_);
}

size_t GyroCsvReader::read_block_bytes() const {
  // A small file gets a small buffer: a 1 MiB block is zero-filled on allocation, which would
  // cost a short CSV more than its parse.
  constexpr size_t kMinBlockBytes = 4096;
  const size_t left = file_offset_ < file_bytes_ ? file_bytes_ - file_offset_ : 0;
  return file_bytes_ == 0 ? kReadBlockBytes : std::clamp(left + 1, kMinBlockBytes, kReadBlockBytes);
}

void GyroCsvReader::fill() {
  complete_ = 0;  // called only when no complete line is left after begin_
  if (begin_ > 0) {
    std::memmove(buffer_.data(), buffer_.data() + begin_, end_ - begin_);
    end_ -= begin_;
    begin_ = 0;
  }
  if (buffer_.size() - end_ < read_block_bytes()) buffer_.resize(end_ + read_block_bytes());  // a line longer than the buffer
  const size_t room = std::min(buffer_.size() - end_, stop_offset_ - file_offset_);
  const ssize_t got = room == 0 ? 0 : ::read(fd_, buffer_.data() + end_, room);
  if (got < 0) {
    if (errno == EINTR) return;
    throw_bad_input(fmt::format("{}: read failed after line {}: {}", file_, line_no_, std::strerror(errno)));
  }
  if (got == 0) eof_ = true;
  end_ += static_cast<size_t>(got);
  file_offset_ += static_cast<size_t>(got);
}

bool GyroCsvReader::next_line(std::string_view& line) {
  size_t searched = begin_;
  while (true) {
    const char* data = buffer_.data();
    const void* newline = std::memchr(data + searched, '\n', end_ - searched);
    if (newline) {
      const size_t at = static_cast<size_t>(static_cast<const char*>(newline) - data);
      line = std::string_view(data + begin_, at - begin_);
      begin_ = at + 1;
      ++line_no_;
      return true;
    }
    if (eof_) {
      if (begin_ == end_) return false;
      line = std::string_view(data + begin_, end_ - begin_);
      begin_ = end_;
      ++line_no_;
      return true;
    }
    searched = end_ - begin_;
    fill();
    searched += begin_;
  }
}

double GyroCsvReader::header_time_unit(const std::string& separated) const {
  static constexpr std::pair<std::string_view, double> kUnits[] = {{"t_s", 1.0}, {"t_ms", 1e-3}, {"t_us", 1e-6}, {"t_ns", 1e-9}};
  const auto it = std::find_if(std::begin(kUnits), std::end(kUnits), [&](const auto& u) { return u.first == header_.front(); });
  if (it == std::end(kUnits))
    throw_bad_input(fmt::format("{}:{}: column 1 must be t_s (or t_ms, t_us, t_ns), found '{}'{}", file_, line_no_, header_.front(),
                                separated));
  // A column named in seconds may hold another unit when the user says so; a column that names
  // its unit must agree with what the user says.
  if (asked_time_unit_s_ && it->second != 1.0 && *asked_time_unit_s_ != it->second)
    throw_bad_input(fmt::format("{}:{}: column 1 is {}, but --time-unit says {} s", file_, line_no_, it->first, *asked_time_unit_s_));
  return it->first == "t_s" ? asked_time_unit_s_.value_or(1.0) : it->second;
}

void GyroCsvReader::parse_header() {
  std::string_view line;
  bool first = true;
  while (true) {
    if (!next_line(line)) throw_bad_input(fmt::format("{}: empty file, expected a t_s,... header", file_));
    if (first && line.starts_with("\xEF\xBB\xBF")) line.remove_prefix(3);  // UTF-8 byte-order mark
    first = false;
    if (!trim(line, '\t').empty()) break;
  }
  if (delimiter_ == 0) delimiter_ = detect_delimiter(line);
  const std::string separated = fmt::format(" (columns separated by {})", delimiter_name(delimiter_));
  for (std::string_view h : split(trim(line, delimiter_), delimiter_)) header_.emplace_back(trim(h, delimiter_));
  time_unit_s_ = header_time_unit(separated);
  GyroTable& t = layout_;
  size_t rates = 0;
  while (1 + rates < header_.size() && header_[1 + rates] != "onboard_x" && !header_[1 + rates].starts_with("temp_c_")) ++rates;
  t.axes = rates > 0 && header_[1].ends_with("_x") ? 3 : 1;
  if (rates == 0 || rates % static_cast<size_t>(t.axes) != 0)
    throw_bad_input(fmt::format("{}:{}: expected gyro columns g1,g2,... or g1_x,g1_y,g1_z,...{}", file_, line_no_, separated));
  t.gyros = static_cast<int>(rates) / t.axes;
  if (t.gyros > core::kMaxGyros)
    throw_bad_input(fmt::format("{}:{}: {} gyros; at most {} are supported", file_, line_no_, t.gyros, core::kMaxGyros));
  const auto expected = channel_names(t.gyros, t.axes);
  for (size_t c = 0; c < expected.size(); ++c) {
    if (header_[c + 1] != expected[c])
      throw_bad_input(fmt::format("{}:{}: column {} is '{}', expected '{}'{}", file_, line_no_, c + 2, header_[c + 1],
                                  expected[c], separated));
    // header order g1_x,g1_y,g1_z,g2_x,...; a row of rate_dps is [axis][gyro]
    destination_.push_back(t.axes == 1 ? c : (c % 3) * static_cast<size_t>(t.gyros) + c / 3);
  }
  parse_extra_columns(1 + rates, separated);
  plain_columns_.assign(header_.size(), 1);
  const size_t header_end = begin_;
  const void* newline = std::memchr(buffer_.data() + begin_, '\n', end_ - begin_);
  first_row_bytes_ = newline ? static_cast<size_t>(static_cast<const char*>(newline) - buffer_.data()) + 1 - begin_ : 0;
  header_bytes_ = header_end;
}

void GyroCsvReader::parse_extra_columns(size_t first, const std::string& separated) {
  GyroTable& t = layout_;
  for (size_t c = first; c < header_.size();) {
    const std::string_view name = header_[c];
    if (name == "onboard_x" && !t.has_onboard && c + 2 < header_.size() && header_[c + 1] == "onboard_y" && header_[c + 2] == "onboard_z") {
      t.has_onboard = true;
      for (size_t a = 0; a < 3; ++a) extra_slot_.push_back(a);
      c += 3;
      continue;
    }
    if (name == "temp_c_1" && !t.has_temperature) {
      for (int i = 0; i < t.gyros; ++i, ++c) {
        if (c >= header_.size() || header_[c] != fmt::format("temp_c_{}", i + 1))
          throw_bad_input(fmt::format("{}:{}: column {} must be temp_c_{}: a temperature column per gyro, temp_c_1..temp_c_{}{}", file_,
                                      line_no_, c + 1, i + 1, t.gyros, separated));
        extra_slot_.push_back(3 + static_cast<size_t>(i));
      }
      t.has_temperature = true;
      continue;
    }
    throw_bad_input(fmt::format("{}:{}: column {} is '{}'; after the gyros come only onboard_x,onboard_y,onboard_z and "
                                "temp_c_1..temp_c_{}{}",
                                file_, line_no_, c + 1, name, t.gyros, separated));
  }
}

size_t GyroCsvReader::estimated_rows() const {
  if (first_row_bytes_ == 0 || file_bytes_ <= header_bytes_) return 0;
  // Rows differ in length by a few digits; 5 % extra spares most files a reallocation.
  return (file_bytes_ - header_bytes_) / first_row_bytes_ * 21 / 20 + 16;
}

bool GyroCsvReader::refill_lines() {
  while (true) {
    const char* data = buffer_.data();
    const void* last = ::memrchr(data + begin_, '\n', end_ - begin_);
    if (last) {
      complete_ = static_cast<size_t>(static_cast<const char*>(last) - data) + 1;
      return true;
    }
    if (eof_) {
      if (begin_ == end_) return false;
      if (end_ == buffer_.size()) buffer_.push_back('\n');  // the last line lacks its newline
      else buffer_[end_] = '\n';
      complete_ = ++end_;
      return true;
    }
    fill();
  }
}

size_t GyroCsvReader::read(GyroTable& table, size_t max_rows) {
  const size_t first_time = table.t_s.size(), first_rate = table.rate_dps.size();
  const size_t rows = read_rows(table, max_rows);
  if (time_unit_s_ != 1.0)
    for (size_t k = first_time; k < table.t_s.size(); ++k) table.t_s[k] *= time_unit_s_;
  if (lsb_dps_ != 1.0)
    for (size_t k = first_rate; k < table.rate_dps.size(); ++k) table.rate_dps[k] *= lsb_dps_;
  return rows;
}

size_t GyroCsvReader::read_rows(GyroTable& table, size_t max_rows) {
  size_t rows = 0;
  while (rows < max_rows && (begin_ < complete_ || refill_lines())) {
    const char* data = buffer_.data();
    const char* line = data + begin_;
    ++line_no_;
    // Lines that end inside the buffer are parsed where they lie, the parser finding their end;
    // a line of any other shape (blank, a decimal comma, an error) is cut out and read as before.
    if (const char* next = parse_row_in_place(line, table)) {
      begin_ = static_cast<size_t>(next - data);
      ++rows;
      continue;
    }
    const char* newline = static_cast<const char*>(std::memchr(line, '\n', complete_ - begin_));
    begin_ = static_cast<size_t>(newline - data) + 1;
    const std::string_view text = trim(std::string_view(line, static_cast<size_t>(newline - line)), delimiter_);
    if (text.empty()) continue;
    parse_row_cell_by_cell(text, table);
    ++rows;
  }
  return rows;
}

const char* GyroCsvReader::parse_row_in_place(const char* p, GyroTable& table) {
  // Locals, not members: the byte flags written below may alias any member for the compiler.
  const char delimiter = delimiter_;
  const size_t rate_columns = destination_.size();
  const size_t* const destination = destination_.data();
  std::uint8_t* const plain_columns = plain_columns_.data();
  const size_t columns = header_.size();
  const size_t rate_at = table.rate_dps.size();
  table.rate_dps.resize(rate_at + table.row_width());
  double* const rates = table.rate_dps.data() + rate_at;
  const char* const limit = buffer_.data() + complete_;  // one past a newline: no cell runs over it
  auto fail = [&] {
    table.rate_dps.resize(rate_at);
    return nullptr;
  };
  double extras[kMaxExtras];
  const size_t* const extra_slot = extra_slot_.data();
  double t_s = 0.0;
  for (size_t c = 0; c < columns; ++c) {
    const bool last = c + 1 == columns;
    while (*p == ' ' || (*p == '\t' && delimiter != '\t')) ++p;
    double value = std::numeric_limits<double>::quiet_NaN();
    const bool empty = *p == delimiter || *p == '\n' || *p == '\r';
    if (empty && c <= rate_columns) return fail();
    if (!empty) {
      // A column that once wrote more digits than the fast path takes goes straight to
      // fast_float: trying it first would read those digits twice.
      const Plain plain = plain_columns[c] ? parse_plain_decimal(p, limit, value) : Plain::kTooLong;
      if (plain == Plain::kTooLong) plain_columns[c] = 0;
      if (plain != Plain::kRead) {
        const auto parsed = fast_float::from_chars(p, limit, value);
        if (parsed.ec != std::errc() || !std::isfinite(value)) return fail();
        p = parsed.ptr;
      }
      while (*p == ' ' || (*p == '\t' && delimiter != '\t')) ++p;
    }
    if (!last) {
      if (*p != delimiter) return fail();
      ++p;
    }
    if (c == 0) t_s = value;
    else if (c <= rate_columns) rates[destination[c - 1]] = value;
    else extras[extra_slot[c - 1 - rate_columns]] = value;
  }
  if (*p == '\r') ++p;
  if (*p != '\n') return fail();
  accept_row(t_s, extras, table);
  return p + 1;
}

void GyroCsvReader::accept_row(double t_s, const double* extras, GyroTable& table) {
  if (any_row_ && !(t_s > last_t_s_))
    throw_bad_input(fmt::format("{}:{}: column 1 (t_s): time {} does not increase (previous {})", file_, line_no_, t_s,
                                last_t_s_));
  any_row_ = true;
  last_t_s_ = t_s;
  table.t_s.push_back(t_s);
  if (table.has_onboard) table.onboard_dps.insert(table.onboard_dps.end(), extras, extras + 3);
  if (table.has_temperature) table.temperature_c.insert(table.temperature_c.end(), extras + 3, extras + 3 + table.gyros);
}

void GyroCsvReader::parse_row_cell_by_cell(std::string_view line, GyroTable& table) {
  const auto cells = split(line, delimiter_);
  if (cells.size() != header_.size())
    throw_bad_input(fmt::format("{}:{}: ragged row: {} columns, the header has {}", file_, line_no_, cells.size(),
                                header_.size()));
  const size_t rate_at = table.rate_dps.size();
  table.rate_dps.resize(rate_at + table.row_width());
  double* const rates = table.rate_dps.data() + rate_at;
  const size_t rate_columns = destination_.size();
  double t_s = 0.0;
  double extras[kMaxExtras];
  for (size_t c = 0; c < cells.size(); ++c) {
    const std::string_view cell = trim(cells[c], delimiter_);
    double value = std::numeric_limits<double>::quiet_NaN();
    if (!(cell.empty() && c > rate_columns)) {
      if (!parse_number(cell, delimiter_, value))
        throw_bad_input(fmt::format("{}:{}: column {} ({}): '{}' is not a number", file_, line_no_, c + 1, header_[c], cell));
      if (!std::isfinite(value))
        throw_bad_input(fmt::format("{}:{}: column {} ({}): '{}' is not finite", file_, line_no_, c + 1, header_[c], cell));
    }
    if (c == 0) t_s = value;
    else if (c <= rate_columns) rates[destination_[c - 1]] = value;
    else extras[extra_slot_[c - 1 - rate_columns]] = value;
  }
  accept_row(t_s, extras, table);
}

namespace {

/// Asks for transparent huge pages over a large reserved vector: filling 100 MB then costs 50
/// page faults instead of 25,000 (a hint; where the kernel declines, nothing changes).
void prefer_huge_pages(std::vector<double>& v) {
  constexpr size_t kHuge = size_t{2} << 20;
  const size_t bytes = v.capacity() * sizeof(double);
  if (bytes < 4 * kHuge) return;
  const auto begin = reinterpret_cast<std::uintptr_t>(v.data());
  const std::uintptr_t first = (begin + kHuge - 1) / kHuge * kHuge, last = (begin + bytes) / kHuge * kHuge;
  if (last > first) ::madvise(reinterpret_cast<void*>(first), last - first, MADV_HUGEPAGE);
}

/// Every row a reader yields, capacity reserved for `rows`.
GyroTable read_all(GyroCsvReader& reader, size_t rows) {
  GyroTable table = reader.layout();
  table.t_s.reserve(rows);
  table.rate_dps.reserve(rows * table.row_width());
  if (table.has_onboard) table.onboard_dps.reserve(rows * 3);
  if (table.has_temperature) table.temperature_c.reserve(rows * static_cast<size_t>(table.gyros));
  prefer_huge_pages(table.t_s);
  prefer_huge_pages(table.rate_dps);
  while (reader.read(table, std::numeric_limits<size_t>::max()) > 0) {
  }
  return table;
}

/// The two halves of a large file, parsed at once; nullopt when anything in them is wrong, so
/// that a sequential read can name the line exactly.
std::optional<GyroTable> read_halves(GyroCsvReader& first, GyroCsvReader& second) {
  const size_t rows = first.estimated_rows();
  try {
    auto tail = std::async(std::launch::async, [&] { return read_all(second, rows / 2 + 16); });
    GyroTable table = read_all(first, rows);
    GyroTable rest = tail.get();
    if (!table.t_s.empty() && !rest.t_s.empty() && !(rest.t_s.front() > table.t_s.back())) return std::nullopt;
    table.t_s.insert(table.t_s.end(), rest.t_s.begin(), rest.t_s.end());
    table.rate_dps.insert(table.rate_dps.end(), rest.rate_dps.begin(), rest.rate_dps.end());
    table.onboard_dps.insert(table.onboard_dps.end(), rest.onboard_dps.begin(), rest.onboard_dps.end());
    table.temperature_c.insert(table.temperature_c.end(), rest.temperature_c.begin(), rest.temperature_c.end());
    return table;
  } catch (const Error&) {
    return std::nullopt;
  }
}

}  // namespace

GyroTable read_gyro_csv(const std::filesystem::path& path, CsvReadOptions options) {
  std::optional<GyroTable> table;
  {
    GyroCsvReader first(path, options);
    if (const std::unique_ptr<GyroCsvReader> second = first.split_in_half()) table = read_halves(first, *second);
  }
  if (!table) {
    GyroCsvReader reader(path, options);
    table = read_all(reader, reader.estimated_rows());
  }
  if (table->t_s.empty()) throw_bad_input(fmt::format("{}: header only, no samples", path.string()));
  return std::move(*table);
}

TruthTable read_truth_csv(const std::filesystem::path& path) {
  std::ifstream in(path);
  if (!in) throw_bad_input(fmt::format("{}: cannot open for reading", path.string()));
  TruthTable t;
  std::string line;
  long line_no = 0;
  while (std::getline(in, line)) {
    ++line_no;
    const std::string_view l = trim(line);
    if (l.empty()) continue;
    if (line_no == 1) {
      if (l != "t_s,rate_dps_x,rate_dps_y,rate_dps_z")
        throw_bad_input(fmt::format("{}:1: the truth header must be t_s,rate_dps_x,rate_dps_y,rate_dps_z", path.string()));
      continue;
    }
    const auto cells = split(l);
    if (cells.size() != 4) throw_bad_input(fmt::format("{}:{}: ragged row: {} columns, expected 4", path.string(), line_no, cells.size()));
    for (size_t c = 0; c < 4; ++c) {
      const std::string_view cell = trim(cells[c]);
      double v = 0.0;
      const auto [ptr, ec] = std::from_chars(cell.data(), cell.data() + cell.size(), v);
      if (ec != std::errc() || ptr != cell.data() + cell.size() || !std::isfinite(v))
        throw_bad_input(fmt::format("{}:{}: column {}: '{}' is not a finite number", path.string(), line_no, c + 1, cell));
      if (c == 0 && !t.t_s.empty() && !(v > t.t_s.back()))
        throw_bad_input(fmt::format("{}:{}: t_s {} does not increase (the row before has {})", path.string(), line_no, v, t.t_s.back()));
      if (c == 0) t.t_s.push_back(v);
      else t.rate_dps.push_back(v);
    }
  }
  if (t.t_s.empty()) throw_bad_input(fmt::format("{}: no truth samples", path.string()));
  return t;
}

}  // namespace gyrofuse::formats

namespace gyrofuse::formats {

namespace {

constexpr size_t kWriteBlockBytes = size_t{1} << 20;

// The shortest round-trip digits come from fmt's Dragonbox (Jeon 2020); the layout around them is
// fmt's "{}" for a double, byte for byte (Csv.WriterFormatsAsFmt checks it on a million values),
// without fmt's general formatting machinery, which cost as much again as the digits here.
static_assert(FMT_VERSION >= 90000 && FMT_VERSION < 100000, "fmt::detail::dragonbox::to_decimal is fmt 9's");

constexpr char kDigitPairs[] =
    "0001020304050607080910111213141516171819202122232425262728293031323334353637383940414243444546474849"
    "5051525354555657585960616263646566676869707172737475767778798081828384858687888990919293949596979899";

/// Number of decimal digits of v >= 1.
int digit_count(std::uint64_t v) {
  int n = 1;
  for (; v >= 100; v /= 100) n += 2;
  return n + (v >= 10 ? 1 : 0);
}

/// Exactly `count` digits of v < 10^8 (zero-padded on the left) ending just before `end`, in
/// 32-bit arithmetic.
void write_small_digits_before(std::uint32_t v, char* end, int count) {
  for (; count >= 2; count -= 2, v /= 100) {
    end -= 2;
    std::memcpy(end, kDigitPairs + 2 * (v % 100), 2);
  }
  if (count == 1) end[-1] = static_cast<char>('0' + v % 10);
}

/// Exactly `count` digits of v (zero-padded on the left) ending just before `end`: eight at a
/// time split off in 64 bits, each eight in 32.
void write_digits_before(std::uint64_t v, char* end, int count) {
  for (; count > 8; count -= 8, end -= 8, v /= 100000000)
    write_small_digits_before(static_cast<std::uint32_t>(v % 100000000), end, 8);
  write_small_digits_before(static_cast<std::uint32_t>(v), end, count);
}

/// A non-NaN double as fmt's "{}" writes it: the shortest digits that read back to it, in fixed
/// notation when the decimal exponent is in [-4, 16), else d[.ddd]e+XX. The digits are written in
/// place, around the point, with no intermediate copy.
char* write_shortest(double v, char* out) {
  if (std::signbit(v)) *out++ = '-';
  v = std::abs(v);
  if (v == 0.0) {
    *out++ = '0';
    return out;
  }
  if (std::isinf(v)) return std::copy_n("inf", 3, out);
  const auto decimal = fmt::detail::dragonbox::to_decimal(v);
  const std::uint64_t digits = decimal.significand;
  const int n = digit_count(digits);
  const int exponent = decimal.exponent + n - 1;  // of the first digit
  if (exponent < -4 || exponent >= 16) {
    write_digits_before(digits, out + n + 1, n);  // digits at out+1 .. out+n
    out[0] = out[1];
    out[1] = '.';
    out += n > 1 ? n + 1 : 1;
    *out++ = 'e';
    *out++ = exponent < 0 ? '-' : '+';
    int e = std::abs(exponent);
    if (e >= 100) {
      *out++ = static_cast<char>('0' + e / 100);
      e %= 100;
    }
    std::memcpy(out, kDigitPairs + 2 * e, 2);
    return out + 2;
  }
  if (decimal.exponent >= 0) {  // an integer: digits, then zeros
    write_digits_before(digits, out + n, n);
    return std::fill_n(out + n, decimal.exponent, '0');
  }
  const int after_point = -decimal.exponent, before_point = n - after_point;
  if (before_point > 0) {
    std::uint64_t scale = 1;
    for (int k = 0; k < after_point; ++k) scale *= 10;
    write_digits_before(digits / scale, out + before_point, before_point);
    out[before_point] = '.';
    write_digits_before(digits % scale, out + n + 1, after_point);
    return out + n + 1;
  }
  *out++ = '0';
  *out++ = '.';
  out = std::fill_n(out, -before_point, '0');
  write_digits_before(digits, out + n, n);
  return out + n;
}

}  // namespace

CsvWriter::CsvWriter(const std::filesystem::path& path, const std::vector<std::string>& header)
    : path_(path), partial_(path.string() + ".partial"), buffer_(2 * kWriteBlockBytes), cache_(kCacheSlots) {
  file_ = std::fopen(partial_.c_str(), "wb");
  if (!file_) throw_environment(fmt::format("{}: cannot open for writing: {}", partial_.string(), std::strerror(errno)));
  std::string line;
  for (size_t i = 0; i < header.size(); ++i) line += (i ? "," : "") + header[i];
  line += '\n';
  if (std::fwrite(line.data(), 1, line.size(), file_) != line.size())
    throw_environment(fmt::format("{}: write failed", path_.string()));
}

CsvWriter::~CsvWriter() {
  if (!file_) return;
  std::fclose(file_);
  std::remove(partial_.c_str());
}

void CsvWriter::flush() {
  if (used_ > 0 && std::fwrite(buffer_.data(), 1, used_, file_) != used_)
    throw_environment(fmt::format("{}: write failed: {}", path_.string(), std::strerror(errno)));
  used_ = 0;
}

void CsvWriter::cell(double value) {
  if (std::isnan(value)) return;
  const auto bits = std::bit_cast<std::uint64_t>(value);
  CachedCell& cached = cache_[(bits * 0x9E3779B97F4A7C15ULL) >> 52];  // Fibonacci hashing: 12 bits
  char* const at = buffer_.data() + used_;
  if (cached.valid && cached.bits == bits) {
    std::memcpy(at, cached.text, cached.length);
  } else {
    cached.length = static_cast<std::uint8_t>(write_shortest(value, at) - at);
    std::memcpy(cached.text, at, sizeof cached.text);  // row() leaves that much room
    cached.bits = bits;
    cached.valid = true;
  }
  used_ += cached.length;
}

void CsvWriter::row(std::span<const double> values) {
  const size_t worst = values.size() * (sizeof(CachedCell::text) + 1) + 1;
  if (used_ + worst > buffer_.size()) {
    flush();
    if (worst > buffer_.size()) buffer_.resize(worst);
  }
  for (size_t i = 0; i < values.size(); ++i) {
    if (i) buffer_[used_++] = ',';
    cell(values[i]);
  }
  buffer_[used_++] = '\n';
  if (used_ >= kWriteBlockBytes) flush();
}

void CsvWriter::close() {
  if (!file_) return;
  bool ok = true;
  try {
    flush();
  } catch (const Error&) {
    ok = false;
  }
  ok = ok && std::fflush(file_) == 0 && ::fsync(::fileno(file_)) == 0;
  const int err = errno;
  ok = std::fclose(file_) == 0 && ok;
  file_ = nullptr;
  if (ok && std::rename(partial_.c_str(), path_.c_str()) == 0) return;
  std::remove(partial_.c_str());
  throw_environment(fmt::format("{}: write failed: {}", path_.string(), std::strerror(err ? err : errno)));
}

}  // namespace gyrofuse::formats
