#pragma once
// Static segments of a capture without a truth: where the board rests, so that static
// statistics (precision, ARW, bias instability) are read there and not across the turns
// between poses (docs/reports.md, "Static segments").
#include <cstddef>
#include <span>
#include <vector>

#include "gyrofuse/core/step_series.hpp"

namespace gyrofuse::core {

struct StaticSegment {
  std::size_t first = 0, last = 0;  ///< samples [first, last)
  double rate_dps = 0.0;            ///< the segment's mean: the constant rate of that pose
};

struct SegmentOptions {
  double window_s = 1.0;        ///< the test runs on non-overlapping windows of this length, of 50 samples at least
  double min_length_s = 10.0;   ///< shorter still stretches are not segments
  double sigma_ratio = 1.5;     ///< a still window's 1-sigma is at most this times the noise's
  double mean_step_sigmas = 4.0;  ///< neighbouring still windows' means agree within this many sigmas
};

/// 1-sigma of the white noise of a series, in its unit: 1.4826 times the median of the absolute
/// first differences of finite neighbours over sqrt(2) (the one of rank n / 2 of n, exact, in
/// bounded memory); NaN without such a pair.
[[nodiscard]] double white_sigma(const StepReader<double>& y);

/// The static segments of one axis from the array's mean rate (one value per sample, NaN in
/// gaps). The noise scale is the white noise of the series, from the median absolute first
/// difference (MAD, robust to the turns, which are a minority of samples). A window is still
/// when its 1-sigma is within sigma_ratio of that scale and at least half its samples are
/// finite; consecutive still windows belong to one segment when their means differ by less
/// than mean_step_sigmas standard errors of a difference of two window means, so a new pose
/// starts a new segment even without a turn between.
[[nodiscard]] std::vector<StaticSegment> find_static_segments(std::span<const double> rate_dps, double dt_s,
                                                              const SegmentOptions& options = {});
/// The same of a series read in blocks, in three passes (two for the exact median of the first
/// differences, one for the windows) and bounded memory: the same segments to the bit.
[[nodiscard]] std::vector<StaticSegment> find_static_segments(const StepReader<double>& rate_dps, double dt_s,
                                                              const SegmentOptions& options = {});

}  // namespace gyrofuse::core
