#include "gyrofuse/core/segments.hpp"

#include <algorithm>
#include <cmath>
#include <optional>

#include "gyrofuse/core/select_rank.hpp"

namespace gyrofuse::core {

namespace {

/// fn(|y_k - y_{k-1}|) for every pair of finite neighbours.
template <typename Fn>
void for_each_abs_difference(const StepReader<double>& y, Fn fn) {
  fold_steps(y, double{NAN}, [&](double previous, std::size_t, double v) {
    if (std::isfinite(v) && std::isfinite(previous)) fn(std::abs(v - previous));
    return v;
  });
}

}  // namespace

double white_sigma(const StepReader<double>& y) {
  std::size_t n = 0;
  for_each_abs_difference(y, [&](double) { ++n; });
  if (n == 0) return NAN;
  const double median = select_rank([&](const auto& fn) { for_each_abs_difference(y, fn); }, n / 2);
  return 1.4826 * median / std::sqrt(2.0);
}

namespace {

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

/// The segment being grown: its first sample and the running sum of its finite samples, in
/// sample order (its mean when it closes).
struct OpenSegment {
  std::size_t first = 0, finite = 0;
  double sum = 0.0;
  void add(std::span<const double> window) {
    for (double v : window)
      if (std::isfinite(v)) {
        sum += v;
        ++finite;
      }
  }
};

}  // namespace

std::vector<StaticSegment> find_static_segments(std::span<const double> y, double dt_s, const SegmentOptions& o) {
  return find_static_segments(SpanReader<double>(y), dt_s, o);
}

std::vector<StaticSegment> find_static_segments(const StepReader<double>& y, double dt_s, const SegmentOptions& o) {
  const double noise = white_sigma(y);
  // At least 50 samples a window: a 1-sigma of n white samples scatters by 1/sqrt(2(n - 1)), so
  // at 50 the sigma_ratio of 1.5 is 5 of its own sigmas away and a still window fails it about
  // once in 3 million; at 10 samples it would fail 2 % of them.
  const std::size_t w = std::max<std::size_t>(50, static_cast<std::size_t>(std::lround(o.window_s / dt_s)));
  const auto min_samples = static_cast<std::size_t>(std::ceil(o.min_length_s / dt_s));
  std::vector<StaticSegment> out;
  if (!(noise > 0.0)) return out;
  const double step_limit = o.mean_step_sigmas * noise * std::sqrt(2.0 / static_cast<double>(w));
  std::optional<OpenSegment> open;
  double previous_mean = NAN;
  auto close = [&](std::size_t end) {
    if (open && end - open->first >= min_samples)
      out.push_back({open->first, end, open->finite ? open->sum / static_cast<double>(open->finite) : NAN});
    open.reset();
  };
  std::vector<double> buffer;
  for (std::size_t k = 0; k + 1 < y.size(); k += w) {
    const std::size_t len = std::min(w, y.size() - k);  // the last window may be short
    const std::span<const double> window = y.view(k, len, buffer);
    const Window win = window_at(window);
    const bool still = win.finite * 2 >= len && win.sigma <= o.sigma_ratio * noise;
    if (!still) {
      close(k);
      continue;
    }
    if (open && std::abs(win.mean - previous_mean) > step_limit) close(k);
    if (!open) open = OpenSegment{k, 0, 0.0};
    open->add(window);
    previous_mean = win.mean;
  }
  if (open && y.size() > 0 && (y.size() - 1) % w == 0) open->add(y.view(y.size() - 1, 1, buffer));  // a last sample no window read
  close(y.size());
  return out;
}

}  // namespace gyrofuse::core
