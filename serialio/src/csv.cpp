#include "gyrofuse/serialio/csv.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <charconv>
#include <cmath>
#include <fstream>
#include <limits>
#include <sstream>
#include <string_view>

#include "gyrofuse/core/model.hpp"
#include "gyrofuse/serialio/error.hpp"

namespace gyrofuse::io {

std::vector<std::string> channel_names(int gyros, int axes) {
  std::vector<std::string> names;
  for (int i = 1; i <= gyros; ++i) {
    if (axes == 1) {
      names.push_back(fmt::format("g{}", i));
    } else {
      for (char a : {'x', 'y', 'z'}) names.push_back(fmt::format("g{}_{}", i, a));
    }
  }
  return names;
}

std::vector<double> GyroTable::axis_samples(int axis) const {
  std::vector<double> out(samples() * static_cast<size_t>(gyros));
  for (size_t k = 0; k < samples(); ++k)
    for (int i = 0; i < gyros; ++i)
      out[k * static_cast<size_t>(gyros) + static_cast<size_t>(i)] =
          rate_dps[(k * static_cast<size_t>(axes) + static_cast<size_t>(axis)) * static_cast<size_t>(gyros) +
                   static_cast<size_t>(i)];
  return out;
}

double GyroTable::period_s() const {
  if (t_s.size() < 2) return 0.0;
  std::vector<double> d(t_s.size() - 1);
  for (size_t k = 1; k < t_s.size(); ++k) d[k - 1] = t_s[k] - t_s[k - 1];
  std::nth_element(d.begin(), d.begin() + static_cast<long>(d.size() / 2), d.end());
  return d[d.size() / 2];
}

GyroTable::Grid GyroTable::grid(double period_s) const {
  Grid g;
  g.slot.resize(samples());
  for (size_t k = 0; k < samples(); ++k) g.slot[k] = static_cast<size_t>(std::llround((t_s[k] - t_s[0]) / period_s));
  g.slots = g.slot.empty() ? 0 : g.slot.back() + 1;
  return g;
}

std::vector<double> GyroTable::gridded_axis(int axis, const Grid& grid) const {
  const size_t n = static_cast<size_t>(gyros);
  std::vector<double> out(grid.slots * n, std::numeric_limits<double>::quiet_NaN());
  const std::vector<double> samples_of_axis = axis_samples(axis);
  for (size_t k = 0; k < grid.slot.size(); ++k)
    for (size_t i = 0; i < n; ++i) out[grid.slot[k] * n + i] = samples_of_axis[k * n + i];
  return out;
}

namespace {

std::vector<std::string_view> split(std::string_view line) {
  std::vector<std::string_view> cells;
  size_t start = 0;
  while (true) {
    const size_t comma = line.find(',', start);
    cells.push_back(line.substr(start, comma == std::string_view::npos ? std::string_view::npos : comma - start));
    if (comma == std::string_view::npos) break;
    start = comma + 1;
  }
  return cells;
}

std::string_view trim(std::string_view s) {
  while (!s.empty() && (s.front() == ' ' || s.front() == '\t')) s.remove_prefix(1);
  while (!s.empty() && (s.back() == ' ' || s.back() == '\t' || s.back() == '\r')) s.remove_suffix(1);
  return s;
}

}  // namespace

GyroTable read_gyro_csv(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw_bad_input(fmt::format("{}: cannot open for reading", path.string()));
  std::stringstream buffer;
  buffer << in.rdbuf();
  const std::string text = buffer.str();
  const std::string file = path.string();

  GyroTable table;
  size_t pos = 0;
  long line_no = 0;
  std::vector<std::string_view> header;
  size_t columns = 0;
  size_t rate_columns = 0;
  while (pos < text.size()) {
    size_t end = text.find('\n', pos);
    if (end == std::string::npos) end = text.size();
    std::string_view line(text.data() + pos, end - pos);
    pos = end + 1;
    ++line_no;
    line = trim(line);
    if (line.empty()) continue;
    if (header.empty()) {
      header = split(line);
      for (auto& h : header) h = trim(h);
      if (header.front() != "t_s")
        throw_bad_input(fmt::format("{}:{}: column 1 must be t_s, found '{}'", file, line_no, header.front()));
      size_t rates = header.size() - 1;
      if (rates >= 3 && header[header.size() - 3] == "onboard_x" && header[header.size() - 2] == "onboard_y" &&
          header.back() == "onboard_z") {
        table.has_onboard = true;
        rates -= 3;
      }
      const bool three = rates > 0 && header[1].size() > 2 && header[1].substr(header[1].size() - 2) == "_x";
      table.axes = three ? 3 : 1;
      if (rates == 0 || rates % static_cast<size_t>(table.axes) != 0)
        throw_bad_input(fmt::format("{}:{}: expected gyro columns g1,g2,... or g1_x,g1_y,g1_z,...", file, line_no));
      table.gyros = static_cast<int>(rates) / table.axes;
      if (table.gyros > core::kMaxGyros)
        throw_bad_input(fmt::format("{}:{}: {} gyros; at most {} are supported", file, line_no, table.gyros,
                                    core::kMaxGyros));
      const auto expected = channel_names(table.gyros, table.axes);
      for (size_t c = 0; c < expected.size(); ++c)
        if (header[c + 1] != expected[c])
          throw_bad_input(fmt::format("{}:{}: column {} is '{}', expected '{}'", file, line_no, c + 2,
                                      header[c + 1], expected[c]));
      columns = header.size();
      rate_columns = expected.size();
      continue;
    }
    const auto cells = split(line);
    if (cells.size() != columns)
      throw_bad_input(fmt::format("{}:{}: ragged row: {} columns, the header has {}", file, line_no, cells.size(),
                                  columns));
    for (size_t c = 0; c < cells.size(); ++c) {
      const std::string_view cell = trim(cells[c]);
      const bool onboard = c > rate_columns;
      double value = std::numeric_limits<double>::quiet_NaN();
      if (cell.empty() && onboard) {
        // the board's fused value is present on each frame's last sample only
      } else {
        const auto [ptr, ec] = std::from_chars(cell.data(), cell.data() + cell.size(), value);
        if (ec != std::errc() || ptr != cell.data() + cell.size())
          throw_bad_input(fmt::format("{}:{}: column {} ({}): '{}' is not a number", file, line_no, c + 1,
                                      header[c], cell));
        if (!std::isfinite(value))
          throw_bad_input(fmt::format("{}:{}: column {} ({}): '{}' is not finite", file, line_no, c + 1,
                                      header[c], cell));
      }
      if (c == 0) {
        if (!table.t_s.empty() && !(value > table.t_s.back()))
          throw_bad_input(fmt::format("{}:{}: column 1 (t_s): time {} does not increase (previous {})", file,
                                      line_no, value, table.t_s.back()));
        table.t_s.push_back(value);
      } else if (!onboard) {
        table.rate_dps.push_back(value);
      } else {
        table.onboard_dps.push_back(value);
      }
    }
  }
  if (header.empty()) throw_bad_input(fmt::format("{}: empty file, expected a t_s,... header", file));
  if (table.t_s.empty()) throw_bad_input(fmt::format("{}: header only, no samples", file));
  // rate_dps was filled row by row in header order: g1_x,g1_y,g1_z,g2_x...; reorder to
  // [k][axis][gyro].
  if (table.axes == 3) {
    std::vector<double> reordered(table.rate_dps.size());
    const size_t g = static_cast<size_t>(table.gyros);
    for (size_t k = 0; k < table.samples(); ++k)
      for (size_t i = 0; i < g; ++i)
        for (size_t a = 0; a < 3; ++a) reordered[(k * 3 + a) * g + i] = table.rate_dps[k * 3 * g + i * 3 + a];
    table.rate_dps.swap(reordered);
  }
  return table;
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
      if (c == 0) t.t_s.push_back(v);
      else t.rate_dps.push_back(v);
    }
  }
  if (t.t_s.empty()) throw_bad_input(fmt::format("{}: no truth samples", path.string()));
  return t;
}

}  // namespace gyrofuse::io

namespace gyrofuse::io {

CsvWriter::CsvWriter(const std::filesystem::path& path, const std::vector<std::string>& header) : path_(path) {
  file_ = std::fopen(path.c_str(), "wb");
  if (!file_) throw_bad_input(fmt::format("{}: cannot open for writing", path.string()));
  for (size_t i = 0; i < header.size(); ++i) {
    if (i) buffer_ += ',';
    buffer_ += header[i];
  }
  buffer_ += '\n';
}

CsvWriter::~CsvWriter() {
  if (file_) std::fclose(file_);
}

void CsvWriter::row(std::span<const double> values) {
  for (size_t i = 0; i < values.size(); ++i) {
    if (i) buffer_ += ',';
    if (!std::isnan(values[i])) fmt::format_to(std::back_inserter(buffer_), "{}", values[i]);
  }
  buffer_ += '\n';
  if (buffer_.size() > (1u << 20)) {
    if (std::fwrite(buffer_.data(), 1, buffer_.size(), file_) != buffer_.size())
      throw_bad_input(fmt::format("{}: write failed", path_.string()));
    buffer_.clear();
  }
}

void CsvWriter::close() {
  if (!file_) return;
  const bool ok = std::fwrite(buffer_.data(), 1, buffer_.size(), file_) == buffer_.size();
  buffer_.clear();
  const bool closed = std::fclose(file_) == 0;
  file_ = nullptr;
  if (!ok || !closed) throw_bad_input(fmt::format("{}: write failed", path_.string()));
}

}  // namespace gyrofuse::io
