#pragma once
// Exact order statistics of a series read in passes, in bounded memory.
#include <algorithm>
#include <bit>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <vector>

namespace gyrofuse::core {

/// The value of rank `rank` (0-based) among the non-negative values `pass` yields (the same
/// values each time it is called), exact and in bounded memory: non-negative doubles order as
/// their bit patterns, so each pass counts the next 16 bits of the patterns that share the
/// prefix found so far, until the bin holding the rank has few enough values to keep and
/// select among (or the prefix is the whole pattern: then every value in it is that value).
template <typename Pass>
double select_rank(const Pass& pass, std::size_t rank) {
  constexpr int kBits = 16;
  constexpr std::size_t kKept = std::size_t{1} << 21;
  std::uint64_t prefix = 0;
  for (int known = 0; known < 64; known += kBits) {
    const auto shares = [&](std::uint64_t b) { return known == 0 || (b >> (64 - known)) == prefix; };
    const auto next = [&](std::uint64_t b) { return (b >> (64 - known - kBits)) & ((std::uint64_t{1} << kBits) - 1); };
    std::vector<std::size_t> counts(std::size_t{1} << kBits, 0);
    pass([&](double v) {
      if (const auto b = std::bit_cast<std::uint64_t>(v); shares(b)) ++counts[next(b)];
    });
    std::size_t bin = 0;
    while (counts[bin] <= rank) rank -= counts[bin++];
    prefix = (prefix << kBits) | bin;
    if (counts[bin] > kKept && known + kBits < 64) continue;
    if (known + kBits == 64) return std::bit_cast<double>(prefix);
    std::vector<double> kept;
    kept.reserve(counts[bin]);
    pass([&](double v) {
      if ((std::bit_cast<std::uint64_t>(v) >> (64 - known - kBits)) == prefix) kept.push_back(v);
    });
    std::nth_element(kept.begin(), kept.begin() + static_cast<std::ptrdiff_t>(rank), kept.end());
    return kept[rank];
  }
  return NAN;
}

}  // namespace gyrofuse::core
