#pragma once
// Independent PNG decoding for pixel checks (libpng's simplified API), not through VTK.
#include <png.h>

#include <cstdint>
#include <filesystem>
#include <stdexcept>
#include <string>
#include <vector>

namespace gyrofuse::test {

struct RgbImage {
  int width = 0, height = 0;
  std::vector<std::uint8_t> rgb;
  [[nodiscard]] const std::uint8_t* at(int col, int row) const {
    return &rgb[(static_cast<size_t>(row) * static_cast<size_t>(width) + static_cast<size_t>(col)) * 3];
  }
  /// Darkest channel sum in a (2r+1)^2 neighbourhood.
  [[nodiscard]] int darkest_near(double col, double row, int r = 2) const {
    int best = 3 * 255;
    for (int dr = -r; dr <= r; ++dr)
      for (int dc = -r; dc <= r; ++dc) {
        const int c = static_cast<int>(col + 0.5) + dc, w = static_cast<int>(row + 0.5) + dr;
        if (c < 0 || w < 0 || c >= width || w >= height) continue;
        const auto* p = at(c, w);
        best = std::min(best, p[0] + p[1] + p[2]);
      }
    return best;
  }
};

inline RgbImage read_png(const std::filesystem::path& path) {
  png_image image{};
  image.version = PNG_IMAGE_VERSION;
  if (!png_image_begin_read_from_file(&image, path.c_str())) throw std::runtime_error("cannot read " + path.string());
  image.format = PNG_FORMAT_RGB;
  RgbImage out;
  out.width = static_cast<int>(image.width);
  out.height = static_cast<int>(image.height);
  out.rgb.resize(PNG_IMAGE_SIZE(image));
  if (!png_image_finish_read(&image, nullptr, out.rgb.data(), 0, nullptr)) throw std::runtime_error("cannot decode " + path.string());
  return out;
}

}  // namespace gyrofuse::test
