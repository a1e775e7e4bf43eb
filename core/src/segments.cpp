#include "gyrofuse/core/segments.hpp"

#include <algorithm>
#include <cmath>

namespace gyrofuse::core {

namespace {

/// 1-sigma of the white noise of a series: 1.4826 MAD of its first differences over sqrt(2).
double white_sigma(std::span<const double> y) {
  std::vector<double> d;
  d.reserve(y.size());
  for (std::size_t k = 1; k < y.size(); ++k)
    if (std::isfinite(y[k]) && std::isfinite(y[k - 1])) d.push_back(std::abs(y[k] - y[k - 1]));
  if (d.empty()) return NAN;
  std::nth_element(d.begin(), d.begin() + static_cast<std::ptrdiff_t>(d.size() / 2), d.end());
  return 1.4826 * d[d.size() / 2] / std::sqrt(2.0);
}

struct Window {
  double mean = NAN, sigma = NAN;
  std::size_t finite = 0;
};

Window window_at(std::span<const double> y) {
  Window w;
  double sum = 0.0, ss = 0.0;
  for (double v : y)
    if (std::isfinite(v)) {
      sum += v;
      ++w.finite;
    }
  if (w.finite < 2) return w;
  w.mean = sum / static_cast<double>(w.finite);
  for (double v : y)
    if (std::isfinite(v)) ss += (v - w.mean) * (v - w.mean);
  w.sigma = std::sqrt(ss / static_cast<double>(w.finite - 1));
  return w;
}

StaticSegment close_segment(std::span<const double> y, std::size_t first, std::size_t last) {
  double sum = 0.0;
  std::size_t n = 0;
  for (std::size_t k = first; k < last; ++k)
    if (std::isfinite(y[k])) {
      sum += y[k];
      ++n;
    }
  return {first, last, n ? sum / static_cast<double>(n) : NAN};
}

}  // namespace

std::vector<StaticSegment> find_static_segments(std::span<const double> y, double dt_s, const SegmentOptions& o) {
  const double noise = white_sigma(y);
  // At least 50 samples a window: a 1-sigma of n white samples scatters by 1/sqrt(2(n - 1)), so
  // at 50 the sigma_ratio of 1.5 is 5 of its own sigmas away and a still window fails it about
  // once in 3 million; at 10 samples it would fail 2 % of them.
  const std::size_t w = std::max<std::size_t>(50, static_cast<std::size_t>(std::lround(o.window_s / dt_s)));
  const auto min_samples = static_cast<std::size_t>(std::ceil(o.min_length_s / dt_s));
  std::vector<StaticSegment> out;
  if (!(noise > 0.0)) return out;
  const double step_limit = o.mean_step_sigmas * noise * std::sqrt(2.0 / static_cast<double>(w));
  std::size_t start = 0;
  bool open = false;
  double previous_mean = NAN;
  auto close = [&](std::size_t end) {
    if (open && end - start >= min_samples) out.push_back(close_segment(y, start, end));
    open = false;
  };
  for (std::size_t k = 0; k + 1 < y.size(); k += w) {
    const std::size_t len = std::min(w, y.size() - k);  // the last window may be short
    const Window win = window_at(y.subspan(k, len));
    const bool still = win.finite * 2 >= len && win.sigma <= o.sigma_ratio * noise;
    if (!still) {
      close(k);
      continue;
    }
    if (open && std::abs(win.mean - previous_mean) > step_limit) close(k);
    if (!open) {
      start = k;
      open = true;
    }
    previous_mean = win.mean;
  }
  close(y.size());
  return out;
}

std::vector<std::uint8_t> rests_of_all_axes(const std::vector<std::vector<double>>& axes, int gyros, double dt_s) {
  const size_t n = static_cast<size_t>(gyros), samples = axes.empty() ? 0 : axes.front().size() / n;
  std::vector<std::uint8_t> rest(samples, 1);
  std::vector<double> mean(samples);
  for (const std::vector<double>& axis : axes) {
    for (size_t k = 0; k < samples; ++k) {
      double sum = 0.0;
      for (size_t i = 0; i < n; ++i) sum += axis[k * n + i];
      mean[k] = sum / static_cast<double>(n);
    }
    std::vector<std::uint8_t> axis_rest(samples, 0);
    for (const StaticSegment& s : find_static_segments(mean, dt_s))
      std::fill(axis_rest.begin() + static_cast<std::ptrdiff_t>(s.first), axis_rest.begin() + static_cast<std::ptrdiff_t>(s.last), 1);
    for (size_t k = 0; k < samples; ++k) rest[k] &= axis_rest[k];
  }
  return rest;
}

}  // namespace gyrofuse::core
