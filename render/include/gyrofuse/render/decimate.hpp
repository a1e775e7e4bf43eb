#pragma once
#include <span>
#include <vector>

namespace gyrofuse::render {

/// Min/max envelope per pixel column: the points of each of `columns` equal-width buckets
/// over [x_min, x_max] are replaced by their minimum and maximum, in the order they occur,
/// so every spike survives. NaN samples become a NaN break. With at most 2 * columns points
/// the input is returned unchanged (exact). x must be non-decreasing.
struct Decimated {
  std::vector<double> x, y;
};
[[nodiscard]] Decimated minmax_envelope(std::span<const double> x, std::span<const double> y, double x_min,
                                        double x_max, int columns);

}  // namespace gyrofuse::render
