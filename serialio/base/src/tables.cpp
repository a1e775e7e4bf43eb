#include "gyrofuse/base/tables.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>
#include <string>

namespace gyrofuse {

std::vector<std::string> channel_names(int gyros, int axes) {
  std::vector<std::string> names;
  for (int i = 1; i <= gyros; ++i) {
    std::string gyro(1, 'g');
    gyro += std::to_string(i);
    if (axes == 1) {
      names.push_back(gyro);
    } else {
      for (const char* axis : {"_x", "_y", "_z"}) names.push_back(gyro + axis);
    }
  }
  return names;
}

std::vector<double> GyroTable::axis_samples(int axis) const {
  const size_t n = static_cast<size_t>(gyros);
  std::vector<double> out(samples() * n);
  for (size_t k = 0; k < samples(); ++k)
    std::copy_n(rate_dps.begin() + static_cast<std::ptrdiff_t>(k * row_width() + static_cast<size_t>(axis) * n), n,
                out.begin() + static_cast<std::ptrdiff_t>(k * n));
  return out;
}

double median_period_s(std::span<const double> t_s) {
  if (t_s.size() < 2) return 0.0;
  constexpr size_t kMaxIntervals = size_t{1} << 20;
  const size_t intervals = t_s.size() - 1, stride = (intervals + kMaxIntervals - 1) / kMaxIntervals;
  std::vector<double> d;
  d.reserve(intervals / stride + 1);
  for (size_t k = 1; k < t_s.size(); k += stride) d.push_back(t_s[k] - t_s[k - 1]);
  std::nth_element(d.begin(), d.begin() + static_cast<long>(d.size() / 2), d.end());
  return d[d.size() / 2];
}

namespace {

/// The intervals' interquartile range over their median (of at most 2^20, evenly spread).
double relative_spread(std::span<const double> t_s, double median) {
  constexpr size_t kMaxIntervals = size_t{1} << 20;
  const size_t intervals = t_s.size() - 1, stride = (intervals + kMaxIntervals - 1) / kMaxIntervals;
  std::vector<double> d;
  for (size_t k = 1; k < t_s.size(); k += stride) d.push_back(t_s[k] - t_s[k - 1]);
  std::nth_element(d.begin(), d.begin() + static_cast<long>(d.size() / 4), d.end());
  const double q1 = d[d.size() / 4];
  std::nth_element(d.begin(), d.begin() + static_cast<long>(3 * d.size() / 4), d.end());
  return (d[3 * d.size() / 4] - q1) / median;
}

/// The least-squares slope of t_k against round((t_k - t_0) / period) over the first m times.
double slope_on_grid(std::span<const double> t_s, size_t m, double period) {
  double sn = 0.0, st = 0.0, snn = 0.0, snt = 0.0;
  for (size_t k = 0; k < m; ++k) {
    const double n = std::round((t_s[k] - t_s[0]) / period), t = t_s[k] - t_s[0];
    sn += n, st += t, snn += n * n, snt += n * t;
  }
  const double count = static_cast<double>(m), den = snn - sn * sn / count;
  return den > 0.0 ? (snt - sn * st / count) / den : period;
}

}  // namespace

double sample_period_s(std::span<const double> t_s) {
  const double median = median_period_s(t_s);
  if (t_s.size() < 16 || !(median > 0.0) || relative_spread(t_s, median) < 1e-7) return median;
  double period = median;
  for (size_t m = 16;; m = std::min(4 * m, t_s.size())) {
    period = slope_on_grid(t_s, m, period);
    if (m == t_s.size()) return period;
  }
}

double GyroTable::period_s() const { return sample_period_s(t_s); }

GyroTable::Grid GyroTable::grid(double period_s) const {
  Grid g;
  const double per_period = 1.0 / period_s;
  for (size_t k = 0; k < samples(); ++k) {
    const auto slot = static_cast<size_t>((t_s[k] - t_s[0]) * per_period + 0.5);  // times increase: >= 0
    if (g.slot.empty() && slot == k) continue;
    if (g.slot.empty()) {  // the first gap: from here on, every row's slot is kept
      g.slot.resize(samples());
      std::iota(g.slot.begin(), g.slot.begin() + static_cast<std::ptrdiff_t>(k), size_t{0});
    }
    g.slot[k] = slot;
  }
  g.slots = samples() == 0 ? 0 : g.slot_of(samples() - 1) + 1;
  return g;
}

std::vector<double> GyroTable::gridded_axis(int axis, const Grid& grid) const {
  std::vector<double> out;
  gridded_block(axis, grid, 0, grid.slots, out);
  return out;
}

void GyroTable::gridded_block(int axis, const Grid& grid, size_t first, size_t count, std::vector<double>& out) const {
  const size_t n = static_cast<size_t>(gyros);
  out.assign(count * n, std::numeric_limits<double>::quiet_NaN());
  // Rows are in slot order: the first row at or after `first`.
  size_t k = grid.contiguous() ? first : static_cast<size_t>(std::lower_bound(grid.slot.begin(), grid.slot.end(), first) - grid.slot.begin());
  for (; k < samples() && grid.slot_of(k) < first + count; ++k)
    std::copy_n(rate_dps.begin() + static_cast<std::ptrdiff_t>(k * row_width() + static_cast<size_t>(axis) * n), n,
                out.begin() + static_cast<std::ptrdiff_t>((grid.slot_of(k) - first) * n));
}

std::vector<std::vector<double>> GyroTable::gridded_axes(const Grid& grid) const {
  std::vector<std::vector<double>> out;
  for (int a = 0; a < axes; ++a) out.push_back(gridded_axis(a, grid));
  return out;
}

void GyroTable::clear_rows() {
  t_s.clear();
  rate_dps.clear();
  onboard_dps.clear();
  temperature_c.clear();
}

std::vector<double> GyroTable::gridded_temperatures(const Grid& grid) const {
  if (!has_temperature) return {};
  const size_t n = static_cast<size_t>(gyros);
  std::vector<double> out(grid.slots * n, std::numeric_limits<double>::quiet_NaN());
  for (size_t k = 0; k < samples(); ++k) std::copy_n(temperature_c.begin() + static_cast<std::ptrdiff_t>(k * n), n, out.begin() + static_cast<std::ptrdiff_t>(grid.slot_of(k) * n));
  return out;
}

void GyroTable::gridded_channel(int gyro, int axis, const Grid& grid, std::vector<double>& out) const {
  out.assign(grid.slots, std::numeric_limits<double>::quiet_NaN());
  const size_t width = row_width();
  const size_t at = static_cast<size_t>(axis) * static_cast<size_t>(gyros) + static_cast<size_t>(gyro);
  for (size_t k = 0; k < samples(); ++k) out[grid.slot_of(k)] = rate_dps[k * width + at];
}

}  // namespace gyrofuse
