#include "gyrofuse/render/decimate.hpp"

#include <cmath>
#include <limits>

namespace gyrofuse::render {

Decimated minmax_envelope(std::span<const double> x, std::span<const double> y, double x_min, double x_max,
                          int columns) {
  Decimated out;
  const size_t n = std::min(x.size(), y.size());
  if (columns < 1 || n <= 2 * static_cast<size_t>(columns) || !(x_max > x_min)) {
    out.x.assign(x.begin(), x.begin() + static_cast<long>(n));
    out.y.assign(y.begin(), y.begin() + static_cast<long>(n));
    return out;
  }
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const double scale = columns / (x_max - x_min);
  long bucket = -1;
  size_t lo = 0, hi = 0;
  bool open = false, broke = false;
  auto flush = [&] {
    if (!open) return;
    const size_t first = lo < hi ? lo : hi, second = lo < hi ? hi : lo;
    out.x.push_back(x[first]);
    out.y.push_back(y[first]);
    if (second != first) {
      out.x.push_back(x[second]);
      out.y.push_back(y[second]);
    }
    open = false;
  };
  for (size_t k = 0; k < n; ++k) {
    if (std::isnan(y[k]) || std::isnan(x[k])) {
      flush();
      if (!broke && !out.x.empty()) {
        out.x.push_back(nan);
        out.y.push_back(nan);
      }
      broke = true;
      continue;
    }
    const long b = static_cast<long>(std::floor((x[k] - x_min) * scale));
    if (b != bucket || !open) {
      flush();
      bucket = b;
      lo = hi = k;
      open = true;
      broke = false;
    } else {
      if (y[k] < y[lo]) lo = k;
      if (y[k] > y[hi]) hi = k;
    }
  }
  flush();
  return out;
}

}  // namespace gyrofuse::render
