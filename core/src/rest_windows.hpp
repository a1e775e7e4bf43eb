#pragma once
// A channel's samples within one rest, read a window at a time: what the within-rest statistics
// (sample_noise, fit_coloured_noise) use instead of the whole channel in memory.
#include <algorithm>
#include <cmath>
#include <cstddef>
#include <vector>

#include "gyrofuse/core/identify.hpp"

namespace gyrofuse::core::detail {

/// Samples of a channel held for indices [first, first + size), read by their index in the channel.
struct Window {
  const double* data;
  std::size_t first;
  double operator[](std::size_t k) const { return data[k - first]; }
};

/// Blocks of samples a window holds: windows start at the rest's start plus a multiple of
/// kWindowBlocks blocks, so no block of the rest straddles two windows.
inline constexpr std::size_t kWindowBlocks = 4096;

/// f(window, begin, end) for the windows [begin, end) that tile rest r in order, each window
/// also holding the two samples after `end` that lie within the rest (the lag-1 and lag-2
/// terms).
template <typename F>
void for_each_rest_window(const StepReader<double>& y, const StaticSegment& r, std::size_t block, F&& f) {
  const std::size_t length = block * kWindowBlocks;
  std::vector<double> buffer;
  for (std::size_t begin = r.first; begin < r.last; begin += length) {
    const std::size_t end = std::min(r.last, begin + length), held = std::min(r.last, end + 2);
    f(Window{y.view(begin, held - begin, buffer).data(), begin}, begin, end);
  }
}

/// Sum and count of a rest's finite samples, in order.
struct FiniteSum {
  double sum = 0.0, count = 0.0;
};
/// finite_sum over one window, after s; a function of its own, as fold_steps's blocks are.
[[gnu::noinline]] inline FiniteSum add_finite(const Window& w, std::size_t begin, std::size_t end, FiniteSum s) {
  // An integer count: two doubles GCC packs into one vector, stored and reloaded at every step.
  double sum = s.sum;
  std::size_t count = 0;
  for (std::size_t k = begin; k < end; ++k)
    if (std::isfinite(w[k])) {
      sum += w[k];
      ++count;
    }
  return {sum, s.count + static_cast<double>(count)};
}
inline FiniteSum finite_sum(const StepReader<double>& y, const StaticSegment& r, std::size_t block) {
  FiniteSum s;
  for_each_rest_window(y, r, block, [&](const Window& w, std::size_t begin, std::size_t end) { s = add_finite(w, begin, end, s); });
  return s;
}

}  // namespace gyrofuse::core::detail
