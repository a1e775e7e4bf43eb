#include "gyrofuse/core/running_allan.hpp"

#include <cmath>

namespace gyrofuse::core {

void RunningAllan::push(double rate) {
  if (!std::isfinite(rate)) return restart();
  ++samples_;
  // Each sample is a complete block of level 0; every second complete block of level j closes
  // one of level j + 1. Amortised, a sample touches two levels.
  double block_sum = rate;
  for (std::size_t j = 0;; ++j) {
    if (j == levels_.size()) levels_.emplace_back();
    Level& l = levels_[j];
    const double mean = block_sum / std::ldexp(1.0, static_cast<int>(j));
    if (l.has_previous) {
      l.sum_sq += (mean - l.previous_mean) * (mean - l.previous_mean);
      ++l.differences;
    }
    l.previous_mean = mean;
    l.has_previous = true;
    if (!l.has_half) {
      l.half_sum = block_sum;
      l.has_half = true;
      return;
    }
    block_sum += l.half_sum;
    l.has_half = false;
  }
}

void RunningAllan::restart() {
  for (Level& l : levels_) {
    l.has_previous = false;
    l.has_half = false;
  }
}

std::vector<RunningAllan::Point> RunningAllan::curve() const {
  std::vector<Point> out;
  for (std::size_t j = 0; j < levels_.size(); ++j) {
    const Level& l = levels_[j];
    if (l.differences == 0) continue;
    // IEEE Std 952 Annex C eq. (C.2): sigma^2(tau) = < (mean_{k+1} - mean_k)^2 > / 2.
    out.push_back({tau0_s_ * std::ldexp(1.0, static_cast<int>(j)), std::sqrt(l.sum_sq / (2.0 * static_cast<double>(l.differences))),
                   l.differences});
  }
  return out;
}

}  // namespace gyrofuse::core
