// Rendering through the real VTK + OSMesa stack; every check decodes the PNG.
#include <gtest/gtest.h>

#include <array>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <memory>

#include "gyrofuse/render/decimate.hpp"
#include "gyrofuse/render/figures.hpp"
#include "gyrofuse/render/renderer.hpp"
#include "png_image.hpp"

using namespace gyrofuse;
using render::Figure;
using render::Line;

namespace {

/// One window for the suite, created and destroyed inside main(): Mesa must still be loaded
/// when the window is released, which a function-local static does not guarantee.
class Render : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    unsetenv("DISPLAY");  // no display, ever: the OSMesa window must not look for one
    window_ = std::make_unique<render::Renderer>();
  }
  static void TearDownTestSuite() { window_.reset(); }
  static render::Renderer& renderer() { return *window_; }

 private:
  static inline std::unique_ptr<render::Renderer> window_;
};

std::filesystem::path out(const std::string& name) { return std::filesystem::temp_directory_path() / ("gyrofuse_render_" + name); }

constexpr int kDark = 250;  // sum of RGB below this is ink, not background or grid

std::string run(const std::string& cmd) {
  std::array<char, 4096> buf{};
  std::string text;
  std::unique_ptr<FILE, int (*)(FILE*)> pipe(popen(cmd.c_str(), "r"), pclose);
  while (pipe && fgets(buf.data(), buf.size(), pipe.get())) text += buf.data();
  return text;
}

}  // namespace

TEST_F(Render, HeadlessLinePassesThroughExpectedPixels) {
  Figure f;
  f.title = "known line";
  f.x_label = "x (s)";
  f.y_label = "y (deg/s)";
  f.x_range = std::make_pair(0.0, 10.0);
  f.y_range = std::make_pair(0.0, 10.0);
  f.lines.push_back({"y = x", {0.0, 10.0}, {0.0, 10.0}, render::palette::kBlack, 3.0f, 255});
  const auto g = renderer().render(f, out("line.png"));
  ASSERT_EQ(std::getenv("DISPLAY"), nullptr);
  const auto img = test::read_png(out("line.png"));
  ASSERT_EQ(img.width, 1600);
  ASSERT_EQ(img.height, 900);
  EXPECT_GT(g.right_px - g.left_px, 1000);
  for (double x = 0.5; x < 10.0; x += 0.5) EXPECT_LT(img.darkest_near(g.column_of(x), g.row_of(x)), kDark) << "x = " << x;
  // Off the line, inside the plot: background, not ink.
  EXPECT_GT(img.darkest_near(g.column_of(2.5), g.row_of(7.5), 1), 600);
  EXPECT_GT(img.darkest_near(g.column_of(7.5), g.row_of(2.5), 1), 600);
  const auto* corner = img.at(3, 3);
  EXPECT_EQ(corner[0] + corner[1] + corner[2], 3 * 255);
}

TEST_F(Render, WindowIsMesaAndTheLibraryLinksNoX) {
  EXPECT_NE(renderer().gl_renderer().find("Mesa"), std::string::npos);
  const std::string libs = run(std::string("ldd ") + GYROFUSE_RENDER_LIB);
  EXPECT_NE(libs.find("libOSMesa"), std::string::npos) << libs;
  EXPECT_EQ(libs.find("libX11"), std::string::npos) << libs;
  EXPECT_EQ(libs.find("libGLX"), std::string::npos) << libs;
  EXPECT_EQ(libs.find("libGLEW.so"), std::string::npos) << libs;  // only the OSMesa GLEW
}

TEST_F(Render, SingleSampleSpikeInTenMillionPointsIsVisible) {
  const size_t n = 10'000'000, spike = 6'543'210;
  Line l{"noise", std::vector<double>(n), std::vector<double>(n, 0.0), render::palette::kBlue, 1.0f, 255};
  for (size_t k = 0; k < n; ++k) l.x[k] = static_cast<double>(k) * 1e-3;
  l.y[spike] = 10.0;
  Figure f;
  f.x_label = "t (s)";
  f.y_label = "rate (deg/s)";
  f.x_range = std::make_pair(0.0, 1e4);
  f.y_range = std::make_pair(-1.0, 11.0);
  f.lines.push_back(std::move(l));
  const auto g = renderer().render(f, out("spike.png"));
  const auto img = test::read_png(out("spike.png"));
  EXPECT_LT(img.darkest_near(g.column_of(spike * 1e-3), g.row_of(9.0)), kDark + 200);
  EXPECT_GT(img.darkest_near(g.column_of(2000.0), g.row_of(9.0)), 600);
}

TEST_F(Render, DecadeTicksOfALogAxisFallOnTheirPixels) {
  Figure f;
  f.x_label = "tau (s)";
  f.y_label = "ADEV (deg/s)";
  f.log_x = f.log_y = true;
  f.x_range = std::make_pair(0.01, 1000.0);
  f.y_range = std::make_pair(1e-4, 1.0);
  f.lines.push_back({"", {0.01, 1000.0}, {1e-4, 1e-4}, render::palette::kBlack, 1.0f, 0});
  const auto g = renderer().render(f, out("log.png"));
  const auto img = test::read_png(out("log.png"));
  const double row = g.row_of(1.4e-2);  // a row with no data and no grid line
  for (double decade : {0.1, 1.0, 10.0, 100.0}) {
    const double col = g.column_of(decade);
    // The decade's 1 px grid line lies within a pixel of its column (rasterisation of a
    // fractional position); the middle of 1..2 of that decade is blank.
    EXPECT_LT(img.darkest_near(col, row, 1), 3 * 245) << "decade " << decade;
    const auto* q = img.at(static_cast<int>(std::lround(g.column_of(decade * 1.4))), static_cast<int>(row));
    EXPECT_EQ(q[0] + q[1] + q[2], 3 * 255) << "between " << decade << " and " << 2 * decade;
  }
  // Decades are equally spaced.
  EXPECT_NEAR(g.column_of(10.0) - g.column_of(1.0), g.column_of(1000.0) - g.column_of(100.0), 1e-9);
}

TEST_F(Render, NanGapLeavesEmptyColumns) {
  Line l{"with gap", {}, {}, render::palette::kBlack, 2.0f, 255};
  for (int k = 0; k <= 1000; ++k) {
    const double x = k * 0.01;
    l.x.push_back(x);
    l.y.push_back(x > 4.0 && x < 6.0 ? NAN : 5.0);
  }
  Figure f;
  f.x_label = "x (s)";
  f.y_label = "y (deg/s)";
  f.x_range = std::make_pair(0.0, 10.0);
  f.y_range = std::make_pair(0.0, 10.0);
  f.lines.push_back(l);
  const auto g = renderer().render(f, out("gap.png"));
  const auto img = test::read_png(out("gap.png"));
  const double row = g.row_of(5.0);
  for (double x = 4.2; x < 5.85; x += 0.1) EXPECT_GT(img.darkest_near(g.column_of(x), row, 1), 600) << "x = " << x;
  for (double x : {1.0, 3.8, 6.2, 9.0}) EXPECT_LT(img.darkest_near(g.column_of(x), row), kDark) << "x = " << x;
}

TEST_F(Render, SameInputSamePixels) {
  Figure f = render::histogram_figure({0.1, -0.2, 0.3, 0.05, -0.1, 0.0, 0.2}, "error", "deg/s", 5);
  renderer().render(f, out("a.png"));
  renderer().render(f, out("b.png"));
  EXPECT_EQ(test::read_png(out("a.png")).rgb, test::read_png(out("b.png")).rgb);
}

TEST(Decimate, EnvelopeKeepsExtremesAndIsExactWhenSmall) {
  std::vector<double> x(100000), y(100000, 0.0);
  for (size_t k = 0; k < x.size(); ++k) x[k] = static_cast<double>(k);
  y[777] = -3.0;
  y[778] = 4.0;
  const auto d = render::minmax_envelope(x, y, 0.0, 100000.0, 100);
  EXPECT_LE(d.x.size(), 200u);
  EXPECT_EQ(*std::min_element(d.y.begin(), d.y.end()), -3.0);
  EXPECT_EQ(*std::max_element(d.y.begin(), d.y.end()), 4.0);
  const std::vector<double> sx = {0, 1, 2}, sy = {5, 6, 7};
  const auto e = render::minmax_envelope(sx, sy, 0.0, 2.0, 100);
  EXPECT_EQ(e.y, sy);
}

// GIVEN a swept curve and two methods WHEN the frontier figure is drawn THEN the methods'
// markers sit at their (static, dynamic) pixels in their colours on log axes, and the curve's
// ink runs through its own points and nowhere near the empty corner.
TEST_F(Render, FrontierPlacesEachMethodAtItsErrors) {
  const render::FrontierCurve curve{"kf sweep", {3.0, 10.0, 30.0}, {300.0, 40.0, 50.0}, render::palette::kOrange};
  const std::vector<render::FrontierPoint> points = {{"blue", 50.0, 50.0, render::palette::kBlack},
                                                     {"smoother", 1.6, 3.7, render::palette::kGreen}};
  Figure f = render::frontier_figure({curve}, points);
  f.x_range = std::make_pair(1.0, 100.0);
  f.y_range = std::make_pair(1.0, 1000.0);
  const auto g = renderer().render(f, out("frontier.png"));
  const auto img = test::read_png(out("frontier.png"));
  EXPECT_TRUE(f.log_x && f.log_y);
  const auto* green = img.at(static_cast<int>(std::lround(g.column_of(1.6))), static_cast<int>(std::lround(g.row_of(3.7))));
  EXPECT_EQ(green[0], render::palette::kGreen.r);
  EXPECT_EQ(green[1], render::palette::kGreen.g);
  EXPECT_EQ(green[2], render::palette::kGreen.b);
  EXPECT_LT(img.darkest_near(g.column_of(50.0), g.row_of(50.0)), kDark);  // the BLUE, black
  EXPECT_LT(img.darkest_near(g.column_of(10.0), g.row_of(40.0)), 3 * 200);  // on the curve
  EXPECT_GT(img.darkest_near(g.column_of(2.0), g.row_of(500.0), 2), 600);  // top-left: empty
}

// GIVEN one gyro's binned rest averages and its fit with a 2-sigma band WHEN drawn THEN the
// points sit at their temperature and bias in the gyro's colour, the fit passes through its
// pixels, the band shades around it, and outside the band the plot is empty.
TEST_F(Render, ThermalBiasPlacesThePointsTheFitAndItsBand) {
  render::ThermalBiasGyro g;
  g.temp_c = {10.0, 30.0};
  g.bias_dps = {0.5, 0.2};
  for (double t = 0.0; t <= 40.0; t += 1.0) {
    g.fit_temp_c.push_back(t);
    g.fit_dps.push_back(0.1 + 0.02 * t);
    g.fit_lo_dps.push_back(0.05 + 0.02 * t);
    g.fit_hi_dps.push_back(0.15 + 0.02 * t);
  }
  Figure f = render::thermal_bias_figure({g}, "x");
  f.x_range = std::make_pair(0.0, 40.0);
  f.y_range = std::make_pair(0.0, 1.0);
  const auto geometry = renderer().render(f, out("thermal_bias.png"));
  const auto img = test::read_png(out("thermal_bias.png"));
  for (std::size_t k = 0; k < g.temp_c.size(); ++k) {
    const auto* p = img.at(static_cast<int>(std::lround(geometry.column_of(g.temp_c[k]))),
                           static_cast<int>(std::lround(geometry.row_of(g.bias_dps[k]))));
    EXPECT_EQ(p[0], render::palette::kBlue.r) << k;
    EXPECT_EQ(p[1], render::palette::kBlue.g) << k;
    EXPECT_EQ(p[2], render::palette::kBlue.b) << k;
  }
  EXPECT_LT(img.darkest_near(geometry.column_of(25.0), geometry.row_of(0.6)), 3 * 200);  // on the fit
  const auto* band = img.at(static_cast<int>(std::lround(geometry.column_of(35.0))), static_cast<int>(std::lround(geometry.row_of(0.84))));
  EXPECT_LT(band[0], 250);  // shaded towards the gyro's blue, between the fit and the band's edge
  EXPECT_GT(band[2], band[0]);
  EXPECT_GT(img.darkest_near(geometry.column_of(5.0), geometry.row_of(0.9), 1), 600);  // far above: empty
}

// GIVEN two gyros' plateau residuals against input rate WHEN drawn THEN each point sits at its
// rate and residual in its gyro's colour, and far from both curves the plot is empty.
TEST_F(Render, CalibrationResidualsPlaceEachGyrosPlateaus) {
  render::CalibrationResidualGyro a, b;
  a.rate_dps = {-300.0, -100.0, 100.0, 300.0};
  a.residual_dps = {0.02, 0.0, 0.0, 0.02};
  b.rate_dps = a.rate_dps;
  b.residual_dps = {-0.03, -0.01, 0.01, 0.03};
  Figure f = render::calibration_residual_figure({a, b}, "x");
  f.x_range = std::make_pair(-320.0, 320.0);
  f.y_range = std::make_pair(-0.05, 0.05);
  const auto geometry = renderer().render(f, out("calibration_residual.png"));
  const auto img = test::read_png(out("calibration_residual.png"));
  const render::Rgb colours[] = {render::palette::kBlue, render::palette::kOrange};
  const render::CalibrationResidualGyro* gyros[] = {&a, &b};
  for (std::size_t g = 0; g < 2; ++g)
    for (std::size_t k = 0; k < a.rate_dps.size(); ++k) {
      const auto* p = img.at(static_cast<int>(std::lround(geometry.column_of(gyros[g]->rate_dps[k]))),
                             static_cast<int>(std::lround(geometry.row_of(gyros[g]->residual_dps[k]))));
      EXPECT_EQ(p[0], colours[g].r) << g << " " << k;
      EXPECT_EQ(p[1], colours[g].g) << g << " " << k;
      EXPECT_EQ(p[2], colours[g].b) << g << " " << k;
    }
  EXPECT_GT(img.darkest_near(geometry.column_of(0.0), geometry.row_of(0.045), 1), 600);  // top middle: empty
  EXPECT_EQ(f.x_label, "input rate x (deg/s)");
}

// GIVEN link-health bins of 60 s at 100 good frames a second, one of which held a second with
// none WHEN drawn THEN the fewest-to-most band shades that bin's column down to zero, the mean
// line passes through its value, and below the line elsewhere the plot is empty.
TEST_F(Render, LinkHealthShadesASecondsDropWithinItsBin) {
  render::LinkHealthInput in;
  in.bin_width_s = 60.0;
  for (int b = 0; b < 100; ++b) {
    in.t_s.push_back(60.0 * b + 30.0);
    const bool drop = b == 50;
    in.good_per_s.push_back(drop ? 98.0 : 100.0);
    in.fewest_good_per_s.push_back(drop ? 0.0 : 100.0);
    in.most_good_per_s.push_back(100.0);
    in.most_rejected_per_s.push_back(0.0);
  }
  Figure f = render::link_health_figure(in);
  f.time_axis = false;  // plain seconds on x, so that column_of takes them as they are
  const auto g = renderer().render(f, out("link_health.png"));
  const auto img = test::read_png(out("link_health.png"));
  const auto* shaded = img.at(static_cast<int>(std::lround(g.column_of(in.t_s[50]))), static_cast<int>(std::lround(g.row_of(30.0))));
  EXPECT_LT(shaded[0], 250);  // towards the band's sky blue
  EXPECT_GT(shaded[2], shaded[0]);
  EXPECT_LT(img.darkest_near(g.column_of(in.t_s[20]), g.row_of(100.0)), 3 * 200);  // on the mean line
  EXPECT_GT(img.darkest_near(g.column_of(in.t_s[20]), g.row_of(30.0), 1), 600);     // below it: empty
}
