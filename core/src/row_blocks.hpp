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

/// f(previous, row) for every two consecutive rows in order, across the blocks' edges.
template <typename F>
void for_each_row_pair(const RowBlocks& block, std::size_t rows, std::size_t n, F&& f) {
  std::vector<double> previous;
  for_each_row(block, rows, n, [&](std::span<const double> row) {
    if (!previous.empty()) f(std::span<const double>(previous), row);
    previous.assign(row.begin(), row.end());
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
