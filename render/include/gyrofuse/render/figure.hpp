#pragma once
// Plain descriptions of figures; the renderer turns them into PNG files (docs/render.md).
#include <array>
#include <cstdint>
#include <optional>
#include <string>
#include <utility>
#include <vector>

namespace gyrofuse::render {

struct Rgb {
  std::uint8_t r = 0, g = 0, b = 0;
  bool operator==(const Rgb&) const = default;
};

/// Okabe & Ito (2008) colour-blind-safe palette.
namespace palette {
inline constexpr Rgb kBlack{0, 0, 0};
inline constexpr Rgb kOrange{230, 159, 0};
inline constexpr Rgb kSkyBlue{86, 180, 233};
inline constexpr Rgb kGreen{0, 158, 115};
inline constexpr Rgb kYellow{240, 228, 66};
inline constexpr Rgb kBlue{0, 114, 178};
inline constexpr Rgb kVermillion{213, 94, 0};
inline constexpr Rgb kPurple{204, 121, 167};
inline constexpr Rgb kGrey{150, 150, 150};
}  // namespace palette

/// A polyline; NaN in y (or x) breaks it. Long lines are decimated to a min/max envelope.
struct Line {
  std::string label;  ///< empty: not in the legend
  std::vector<double> x, y;
  Rgb color = palette::kBlack;
  float width_px = 2.0f;
  std::uint8_t alpha = 255;
};

/// Shaded band between lo and hi (tolerance bands).
struct Band {
  std::string label;
  std::vector<double> x, lo, hi;
  Rgb color = palette::kSkyBlue;
  std::uint8_t alpha = 70;
};

/// Vertical interval bars (confidence intervals).
struct Whiskers {
  std::vector<double> x, lo, hi;
  Rgb color = palette::kBlack;
  float width_px = 1.0f;
};

/// Individual markers (points outside a tolerance).
struct Markers {
  std::string label;
  std::vector<double> x, y;
  Rgb color = palette::kVermillion;
  float size_px = 7.0f;
};

/// Vertical bars at x with the given heights (histograms, method comparison).
struct Bars {
  std::string label;
  std::vector<double> x, height;
  Rgb color = palette::kBlue;
};

struct Figure {
  std::string title;
  std::string x_label;  ///< with its unit, for example "tau (s)"
  std::string y_label;
  bool log_x = false;   ///< decade ticks; data <= 0 is not drawn
  bool log_y = false;
  /// x is time in seconds: shifted to start at 0 and shown in s, min or h as fits the span
  /// (the unit is appended to x_label).
  bool time_axis = false;
  std::optional<std::pair<double, double>> x_range, y_range;  ///< in data units
  std::vector<Band> bands;
  std::vector<Bars> bars;
  std::vector<Line> lines;
  std::vector<Whiskers> whiskers;
  std::vector<Markers> markers;
  /// Category labels under bars at x = 0, 1, 2, ... (replaces numeric x ticks).
  std::vector<std::string> x_categories;
  /// Bar width as a fraction of the spacing of a bar series' x values.
  double bar_width_fraction = 0.8;
};

/// Where the data landed, in PNG pixel coordinates (row 0 at the top), and how to map data.
struct Geometry {
  int width_px = 0, height_px = 0;
  double left_px = 0, right_px = 0, top_px = 0, bottom_px = 0;  ///< the plot area
  double x_min = 0, x_max = 0, y_min = 0, y_max = 0;            ///< axis ranges (log10 if log)
  bool log_x = false, log_y = false;
  double x_scale = 1.0;   ///< plotted x = (x - x_offset) / x_scale (time axes)
  double x_offset = 0.0;
  [[nodiscard]] double column_of(double x) const;
  [[nodiscard]] double row_of(double y) const;
};

}  // namespace gyrofuse::render
