#include "gyrofuse/formats/euroc.hpp"

#include <fmt/format.h>

#include <array>
#include <charconv>
#include <cmath>
#include <fstream>
#include <numbers>
#include <string>

#include "gyrofuse/base/error.hpp"

namespace gyrofuse::formats {

namespace {

constexpr std::string_view kTimestamp = "#timestamp";
constexpr std::size_t kColumns = 7;  // time, 3 gyro, 3 accelerometer
constexpr double kDegPerRad = 180.0 / std::numbers::pi;

std::string_view trim(std::string_view s) {
  while (!s.empty() && (s.front() == ' ' || s.front() == '\t')) s.remove_prefix(1);
  while (!s.empty() && (s.back() == ' ' || s.back() == '\t' || s.back() == '\r')) s.remove_suffix(1);
  return s;
}

/// The seven cells of a data row as numbers (the time as an integer count of ns).
std::array<double, kColumns> parse_row(std::string_view line, const std::string& file, long line_no) {
  std::array<double, kColumns> v{};
  std::size_t c = 0;
  for (std::size_t start = 0; start <= line.size(); ++c) {
    const std::size_t comma = std::min(line.find(',', start), line.size());
    if (c >= kColumns) throw_bad_input(fmt::format("{}:{}: ragged row: more than {} columns", file, line_no, kColumns));
    const std::string_view cell = trim(line.substr(start, comma - start));
    const char* end = cell.data() + cell.size();
    std::from_chars_result r{};
    if (c == 0) {
      long long ns = 0;
      r = std::from_chars(cell.data(), end, ns);
      v[0] = static_cast<double>(ns);
    } else {
      r = std::from_chars(cell.data(), end, v[c]);
    }
    if (cell.empty() || r.ec != std::errc() || r.ptr != end || !std::isfinite(v[c]))
      throw_bad_input(fmt::format("{}:{}: column {}: '{}' is not a finite number", file, line_no, c + 1, cell));
    start = comma + 1;
  }
  if (c != kColumns) throw_bad_input(fmt::format("{}:{}: ragged row: {} columns, expected {}", file, line_no, c, kColumns));
  return v;
}

}  // namespace

bool is_euroc_imu(const std::filesystem::path& path) {
  std::ifstream in(path);
  std::string first;
  return in && std::getline(in, first) && trim(first).starts_with(kTimestamp);
}

GyroTable read_euroc_imu(const std::filesystem::path& path) {
  const std::string file = path.string();
  std::ifstream in(path);
  if (!in) throw_bad_input(fmt::format("{}: cannot open for reading", file));
  GyroTable t;
  t.gyros = 1;
  t.axes = 3;
  std::string line;
  long line_no = 0;
  while (std::getline(in, line)) {
    ++line_no;
    const std::string_view text = trim(line);
    if (text.empty() || text.front() == '#') continue;  // the header, and comments
    const auto v = parse_row(text, file, line_no);
    const double t_s = v[0] * 1e-9;
    if (!t.t_s.empty() && !(t_s > t.t_s.back()))
      throw_bad_input(fmt::format("{}:{}: column 1 (timestamp): {} ns does not increase", file, line_no, v[0]));
    t.t_s.push_back(t_s);
    for (std::size_t a = 1; a <= 3; ++a) t.rate_dps.push_back(v[a] * kDegPerRad);
  }
  if (t.t_s.empty()) throw_bad_input(fmt::format("{}: a EuRoC IMU header, but no samples", file));
  return t;
}

}  // namespace gyrofuse::formats
