#pragma once
#include <filesystem>
#include <memory>
#include <string>

#include "gyrofuse/render/figure.hpp"

namespace gyrofuse::render {

struct RenderOptions {
  int width_px = 1600;
  int height_px = 900;
  int scale = 1;  ///< 2 doubles the pixels, fonts and line widths
  /// Min/max envelope per pixel column for long lines; off only for benchmark baselines.
  bool decimate = true;
};

/// Renders figures to PNG through one reused off-screen OSMesa render window. Needs no
/// DISPLAY. Not thread-safe: use one Renderer per thread. Throws Error(kEnvironment) naming the
/// file when a PNG cannot be written.
class Renderer {
 public:
  explicit Renderer(RenderOptions options = {});
  ~Renderer();
  Renderer(const Renderer&) = delete;
  Renderer& operator=(const Renderer&) = delete;

  Geometry render(const Figure& figure, const std::filesystem::path& png);
  /// The OpenGL renderer string of the window (for example "llvmpipe"), to prove it is OSMesa.
  [[nodiscard]] std::string gl_renderer() const;
  [[nodiscard]] const RenderOptions& options() const { return options_; }

 private:
  /// Draws the scene and writes it to `png`.
  void write_png(const std::filesystem::path& png);
  struct Impl;
  RenderOptions options_;
  std::unique_ptr<Impl> impl_;
};

}  // namespace gyrofuse::render
