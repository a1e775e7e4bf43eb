#pragma once
// Passes over one axis of a capture a block of rows at a time (StaticSamples::block): what
// identify's statistics use instead of the whole axis in memory.
#include <algorithm>
#include <cstddef>
#include <functional>
#include <span>
#include <vector>

#include "gyrofuse/core/identify.hpp"

namespace gyrofuse::core::detail {

inline constexpr std::size_t kRowBlock = 65536;

/// f(row) for every row in order, each a span of N values.
template <typename F>
void for_each_row(const RowBlocks& block, std::size_t rows, std::size_t n, F&& f) {
  std::vector<double> buffer;
  for (std::size_t first = 0; first < rows; first += kRowBlock) {
    const std::size_t count = std::min(kRowBlock, rows - first);
    block(first, count, buffer);
    for (std::size_t j = 0; j < count; ++j) f(std::span<const double>(buffer.data() + j * n, n));
  }
}

/// f(run, pairs) for every two consecutive rows in order: `run` holds pairs + 1 consecutive rows
/// of N values, pairing row k - 1 with row k for k = 1 .. pairs. A block's first row is paired
/// with the previous block's last in a call of its own, so that no block is copied.
template <typename F>
void for_each_row_run(const RowBlocks& block, std::size_t rows, std::size_t n, F&& f) {
  std::vector<double> buffer, edge;
  for (std::size_t first = 0; first < rows; first += kRowBlock) {
    const std::size_t count = std::min(kRowBlock, rows - first);
    block(first, count, buffer);
    if (!edge.empty()) {
      edge.insert(edge.end(), buffer.begin(), buffer.begin() + static_cast<std::ptrdiff_t>(n));
      f(static_cast<const double*>(edge.data()), std::size_t{1});
    }
    if (count > 1) f(static_cast<const double*>(buffer.data()), count - 1);
    const auto last = buffer.begin() + static_cast<std::ptrdiff_t>((count - 1) * n);
    edge.assign(last, last + static_cast<std::ptrdiff_t>(n));
  }
}

/// f(previous, row) for every two consecutive rows in order, across the blocks' edges.
template <typename F>
void for_each_row_pair(const RowBlocks& block, std::size_t rows, std::size_t n, F&& f) {
  for_each_row_run(block, rows, n, [&](const double* run, std::size_t pairs) {
    for (std::size_t k = 1; k <= pairs; ++k) f(std::span<const double>(run + (k - 1) * n, n), std::span<const double>(run + k * n, n));
  });
}

/// A sample-major series in memory as a RowBlocks.
inline RowBlocks rows_of(std::span<const double> samples, std::size_t n) {
  return [samples, n](std::size_t first, std::size_t count, std::vector<double>& out) {
    const auto part = samples.subspan(first * n, count * n);
    out.assign(part.begin(), part.end());
  };
}

/// n_cornered_hat of `rows` rows read a block at a time.
[[nodiscard]] HatEstimate n_cornered_hat(const RowBlocks& block, std::size_t rows, int n);

}  // namespace gyrofuse::core::detail
