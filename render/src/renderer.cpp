#include "gyrofuse/render/renderer.hpp"

#include <fmt/format.h>
#include <vtkAxis.h>
#include <vtkBrush.h>
#include <vtkChartLegend.h>
#include <vtkChartXY.h>
#include <vtkContextScene.h>
#include <vtkContextActor.h>
#include <vtkDoubleArray.h>
#include <vtkFloatArray.h>
#include <vtkNew.h>
#include <vtkOpenGLRenderWindow.h>
#include <vtkPNGWriter.h>
#include <vtkPen.h>
#include <vtkPlot.h>
#include <vtkPlotArea.h>
#include <vtkPlotBar.h>
#include <vtkPlotLine.h>
#include <vtkPlotPoints.h>
#include <vtkRenderWindow.h>
#include <vtkRenderer.h>
#include <vtkSmartPointer.h>
#include <vtkStringArray.h>
#include <vtkTable.h>
#include <vtkTextProperty.h>
#include <vtkUnsignedCharArray.h>
#include <vtkWindowToImageFilter.h>

#include <algorithm>
#include <cmath>
#include <initializer_list>
#include <limits>
#include <tuple>

#include "gyrofuse/render/decimate.hpp"
#include "gyrofuse/base/error.hpp"

namespace gyrofuse::render {

double Geometry::column_of(double x) const {
  double v = (x - x_offset) / x_scale;
  if (log_x) v = std::log10(v);
  return left_px + (v - x_min) / (x_max - x_min) * (right_px - left_px);
}

double Geometry::row_of(double y) const {
  const double v = log_y ? std::log10(y) : y;
  return bottom_px - (v - y_min) / (y_max - y_min) * (bottom_px - top_px);
}

namespace {

constexpr double kNan = std::numeric_limits<double>::quiet_NaN();

struct AxisMap {
  bool log = false;
  double offset = 0.0, scale = 1.0;
  [[nodiscard]] double operator()(double v) const {
    const double s = (v - offset) / scale;
    if (!log) return s;
    return s > 0.0 ? std::log10(s) : kNan;
  }
};

vtkSmartPointer<vtkTable> make_table(const std::vector<std::vector<double>>& columns) {
  auto table = vtkSmartPointer<vtkTable>::New();
  for (size_t c = 0; c < columns.size(); ++c) {
    vtkNew<vtkDoubleArray> a;
    a->SetName(fmt::format("c{}", c).c_str());
    table->AddColumn(a);
  }
  const size_t rows = columns.empty() ? 0 : columns.front().size();
  table->SetNumberOfRows(static_cast<vtkIdType>(rows));
  for (size_t c = 0; c < columns.size(); ++c)
    for (size_t r = 0; r < rows; ++r) table->SetValue(static_cast<vtkIdType>(r), static_cast<vtkIdType>(c), columns[c][r]);
  return table;
}

/// Pairs of points, one pair per segment, so NaN breaks become real gaps (PolyLine off).
std::vector<std::vector<double>> segments(const std::vector<double>& x, const std::vector<double>& y) {
  std::vector<std::vector<double>> xy(2);
  for (size_t k = 0; k + 1 < x.size(); ++k) {
    if (!std::isfinite(x[k]) || !std::isfinite(y[k]) || !std::isfinite(x[k + 1]) || !std::isfinite(y[k + 1])) continue;
    xy[0].push_back(x[k]);
    xy[1].push_back(y[k]);
    xy[0].push_back(x[k + 1]);
    xy[1].push_back(y[k + 1]);
  }
  if (x.size() == 1 && std::isfinite(x[0]) && std::isfinite(y[0])) {
    xy[0] = {x[0], x[0]};
    xy[1] = {y[0], y[0]};
  }
  return xy;
}

std::string decade_label(int k) {
  if (k >= -3 && k <= 4) {
    const double v = std::pow(10.0, k);
    return k < 0 ? fmt::format("{:.{}f}", v, -k) : fmt::format("{:.0f}", v);
  }
  return fmt::format("1e{}", k);
}

void set_decade_ticks(vtkAxis* axis, double lo, double hi) {
  vtkNew<vtkDoubleArray> pos;
  vtkNew<vtkStringArray> labels;
  for (int k = static_cast<int>(std::floor(lo)); k <= static_cast<int>(std::ceil(hi)); ++k) {
    for (int m = 1; m <= 9; ++m) {
      const double v = k + std::log10(static_cast<double>(m));
      if (v < lo - 1e-9 || v > hi + 1e-9) continue;
      pos->InsertNextValue(v);
      labels->InsertNextValue(m == 1 ? decade_label(k) : "");
    }
  }
  axis->SetCustomTickPositions(pos, labels);
}

struct Range {
  double lo = std::numeric_limits<double>::infinity();
  double hi = -std::numeric_limits<double>::infinity();
  void add(double v) {
    if (!std::isfinite(v)) return;
    lo = std::min(lo, v);
    hi = std::max(hi, v);
  }
  [[nodiscard]] bool valid() const { return lo <= hi; }
};

/// Axis range in plotted units: given, or the data padded by 4 % (log: whole decades).
std::pair<double, double> axis_range(const Range& data, const std::optional<std::pair<double, double>>& given,
                                     const AxisMap& map) {
  if (given) return {map(given->first), map(given->second)};
  if (!data.valid()) return {0.0, 1.0};
  double lo = data.lo, hi = data.hi;
  if (map.log) {
    // Snap to whole decades, tolerating values a rounding away from one (a float32 dt of 0.01).
    lo = std::floor(lo + 1e-6);
    hi = std::ceil(hi - 1e-6);
    if (hi <= lo) hi = lo + 1.0;
    return {lo, hi};
  }
  if (hi <= lo) {
    const double pad = lo == 0.0 ? 1.0 : std::abs(lo) * 0.1;
    return {lo - pad, hi + pad};
  }
  const double pad = 0.04 * (hi - lo);
  return {lo - pad, hi + pad};
}

std::string time_unit(double span_s, double& scale) {
  if (span_s >= 3 * 3600.0) {
    scale = 3600.0;
    return "h";
  }
  if (span_s >= 3 * 60.0) {
    scale = 60.0;
    return "min";
  }
  scale = 1.0;
  return "s";
}

/// The plotted extent of a figure's items, in plotted units.
struct Extent {
  Range x, y;
  /// Each point's mapped x and ys, every value counted where it is finite; `jointly`: only the
  /// points whose x and ys are all finite (a line, which NaN breaks).
  void add(const AxisMap& xmap, const AxisMap& ymap, const std::vector<double>& x,
           std::initializer_list<const std::vector<double>*> ys, bool jointly = false) {
    for (size_t k = 0; k < x.size(); ++k) {
      const double px = xmap(x[k]);
      const bool all_finite =
          std::isfinite(px) && std::all_of(ys.begin(), ys.end(), [&](const auto* y) { return std::isfinite(ymap((*y)[k])); });
      if (jointly && !all_finite) continue;
      this->x.add(px);
      for (const auto* y : ys) this->y.add(ymap((*y)[k]));
    }
  }
};

/// The figure's axes as plotted: maps, labels and ranges.
struct PlotAxes {
  AxisMap xmap, ymap;
  std::string x_label;
  double x0 = 0, x1 = 1, y0 = 0, y1 = 1;
};

/// A time axis starts at the first time and reads in s, min or h by the span.
void set_time_axis(const Figure& fig, PlotAxes& axes) {
  Range t;
  for (const auto& l : fig.lines) std::for_each(l.x.begin(), l.x.end(), [&](double v) { t.add(v); });
  for (const auto& m : fig.markers) std::for_each(m.x.begin(), m.x.end(), [&](double v) { t.add(v); });
  for (const auto& b : fig.bands) std::for_each(b.x.begin(), b.x.end(), [&](double v) { t.add(v); });
  axes.xmap.offset = t.valid() ? t.lo : 0.0;
  axes.x_label += " (" + time_unit(t.valid() ? t.hi - t.lo : 0.0, axes.xmap.scale) + ")";
}

PlotAxes plot_axes(const Figure& fig) {
  PlotAxes axes{{fig.log_x}, {fig.log_y}, fig.x_label};
  if (fig.time_axis) set_time_axis(fig, axes);
  const AxisMap &xm = axes.xmap, &ym = axes.ymap;
  Extent e;
  for (const auto& l : fig.lines) e.add(xm, ym, l.x, {&l.y}, true);
  for (const auto& b : fig.bands) e.add(xm, ym, b.x, {&b.lo, &b.hi});
  for (const auto& w : fig.whiskers) e.add(xm, ym, w.x, {&w.lo, &w.hi});
  for (const auto& m : fig.markers) e.add(xm, ym, m.x, {&m.y});
  for (const auto& b : fig.bars)
    for (size_t k = 0; k < b.x.size(); ++k) {  // a bar spans its category and rises from 0
      e.x.add(xm(b.x[k]) - 0.5);
      e.x.add(xm(b.x[k]) + 0.5);
      e.y.add(0.0);
      e.y.add(ym(b.height[k]));
    }
  std::tie(axes.x0, axes.x1) = axis_range(e.x, fig.x_range, xm);
  std::tie(axes.y0, axes.y1) = axis_range(e.y, fig.y_range, ym);
  return axes;
}

std::vector<double> mapped(const AxisMap& map, const std::vector<double>& v) {
  std::vector<double> out(v.size());
  std::transform(v.begin(), v.end(), out.begin(), map);
  return out;
}

void set_legend_entry(vtkPlot* plot, const std::string& label) {
  plot->SetLabel(label);
  plot->SetLegendVisibility(!label.empty());
}

/// The plotted points, for the legend's placement.
using Ink = std::vector<std::pair<double, double>>;

/// The series of a figure added to one chart, in drawing order: bands, bars, lines, whiskers,
/// markers.
class SeriesPlotter {
 public:
  SeriesPlotter(vtkChartXY* chart, const PlotAxes& axes, const RenderOptions& options)
      : chart_(chart), axes_(axes), options_(options), scale_(static_cast<float>(options.scale)) {}

  void band(const Band& b) {
    auto* area = vtkPlotArea::SafeDownCast(chart_->AddPlot(vtkChart::AREA));
    area->SetInputData(make_table({mapped(axes_.xmap, b.x), mapped(axes_.ymap, b.lo), mapped(axes_.ymap, b.hi)}));
    area->SetInputArray(0, "c0");
    area->SetInputArray(1, "c1");
    area->SetInputArray(2, "c2");
    area->GetBrush()->SetColor(b.color.r, b.color.g, b.color.b, b.alpha);
    area->GetPen()->SetLineType(vtkPen::NO_PEN);
    set_legend_entry(area, b.label);
  }

  void bars(const Bars& b) {
    const std::vector<double> bx = mapped(axes_.xmap, b.x), bh = mapped(axes_.ymap, b.height);
    for (size_t k = 0; k < bx.size(); ++k)
      for (double frac : {0.0, 0.5, 1.0}) ink_.emplace_back(bx[k], bh[k] * frac);
    vtkPlot* bar = chart_->AddPlot(vtkChart::BAR);
    bar->SetInputData(make_table({bx, bh}), 0, 1);
    bar->SetColor(b.color.r, b.color.g, b.color.b, 255);
    set_legend_entry(bar, b.label);
  }

  void line(const Line& l) {
    const int columns = options_.width_px * options_.scale;
    const Decimated d = minmax_envelope(mapped(axes_.xmap, l.x), mapped(axes_.ymap, l.y), axes_.x0, axes_.x1,
                                        options_.decimate ? columns : 0);
    const size_t stride = std::max<size_t>(1, d.x.size() / 4000);
    for (size_t k = 0; k < d.x.size(); k += stride) ink_.emplace_back(d.x[k], d.y[k]);
    add_segments(d.x, d.y, l.color, l.alpha, l.width_px, l.label);
  }

  void whiskers(const Whiskers& w) {
    std::vector<double> wx, wy;
    for (size_t k = 0; k < w.x.size(); ++k) {
      wx.insert(wx.end(), {axes_.xmap(w.x[k]), axes_.xmap(w.x[k]), kNan});
      wy.insert(wy.end(), {axes_.ymap(w.lo[k]), axes_.ymap(w.hi[k]), kNan});
    }
    add_segments(wx, wy, w.color, 255, w.width_px, "");
  }

  void markers(const Markers& m) {
    if (m.x.empty()) return;
    auto* pts = vtkPlotPoints::SafeDownCast(chart_->AddPlot(vtkChart::POINTS));
    pts->SetInputData(make_table({mapped(axes_.xmap, m.x), mapped(axes_.ymap, m.y)}), 0, 1);
    pts->SetColor(m.color.r, m.color.g, m.color.b, 255);
    pts->SetMarkerStyle(vtkPlotPoints::CIRCLE);
    pts->SetMarkerSize(m.size_px * scale_);
    set_legend_entry(pts, m.label);
  }

  [[nodiscard]] const Ink& ink() const { return ink_; }

 private:
  /// Line segments of a NaN-broken polyline.
  void add_segments(const std::vector<double>& x, const std::vector<double>& y, Rgb c, std::uint8_t alpha, float width,
                    const std::string& label) {
    const auto xy = segments(x, y);
    if (xy[0].empty()) return;
    auto* line = vtkPlotLine::SafeDownCast(chart_->AddPlot(vtkChart::LINE));
    line->SetPolyLine(false);
    line->SetInputData(make_table(xy), 0, 1);
    line->SetColor(c.r, c.g, c.b, alpha);
    line->SetWidth(width * scale_);
    line->SetMarkerStyle(vtkPlotPoints::NONE);
    set_legend_entry(line, label);
  }

  vtkChartXY* chart_;
  const PlotAxes& axes_;
  const RenderOptions& options_;
  float scale_;
  Ink ink_;
};

Ink plot_series(vtkChartXY* chart, const Figure& fig, const PlotAxes& axes, const RenderOptions& options) {
  SeriesPlotter plot(chart, axes, options);
  for (const auto& b : fig.bands) plot.band(b);
  for (const auto& b : fig.bars) plot.bars(b);
  for (const auto& l : fig.lines) plot.line(l);
  for (const auto& w : fig.whiskers) plot.whiskers(w);
  for (const auto& m : fig.markers) plot.markers(m);
  return plot.ink();
}

void style_axis(vtkAxis* axis, const std::string& label, double lo, double hi, bool log, int s) {
  axis->SetTitle(label);
  axis->SetBehavior(vtkAxis::FIXED);
  axis->SetRange(lo, hi);
  axis->GetTitleProperties()->SetFontSize(18 * s);
  axis->GetTitleProperties()->SetColor(0.1, 0.1, 0.1);
  axis->GetLabelProperties()->SetFontSize(15 * s);
  axis->GetLabelProperties()->SetColor(0.15, 0.15, 0.15);
  axis->GetGridPen()->SetColor(220, 220, 220, 255);
  axis->GetPen()->SetColor(60, 60, 60, 255);
  axis->SetMinimum(lo);
  axis->SetMaximum(hi);
  if (log) set_decade_ticks(axis, lo, hi);
}

/// Title, axes and the category ticks of a bar chart.
void style_chart(vtkChartXY* chart, const Figure& fig, const PlotAxes& axes, int s) {
  chart->SetBarWidthFraction(static_cast<float>(fig.bar_width_fraction));
  chart->SetTitle(fig.title);
  chart->GetTitleProperties()->SetFontSize(22 * s);
  chart->GetTitleProperties()->SetBold(true);
  chart->GetTitleProperties()->SetColor(0.1, 0.1, 0.1);
  style_axis(chart->GetAxis(vtkAxis::BOTTOM), axes.x_label, axes.x0, axes.x1, fig.log_x, s);
  style_axis(chart->GetAxis(vtkAxis::LEFT), fig.y_label, axes.y0, axes.y1, fig.log_y, s);
  if (fig.x_categories.empty()) return;
  vtkNew<vtkDoubleArray> pos;
  vtkNew<vtkStringArray> labels;
  for (size_t i = 0; i < fig.x_categories.size(); ++i) {
    pos->InsertNextValue(static_cast<double>(i));
    labels->InsertNextValue(fig.x_categories[i]);
  }
  chart->GetAxis(vtkAxis::BOTTOM)->SetCustomTickPositions(pos, labels);
  chart->GetAxis(vtkAxis::BOTTOM)->SetGridVisible(false);
}

/// The legend, when any series has a label, in the corner of the plot with the least ink under
/// it, so that it hides nothing.
void place_legend(vtkChartXY* chart, const PlotAxes& axes, const Ink& ink, int s) {
  bool any_label = false;
  for (vtkIdType i = 0; i < chart->GetNumberOfPlots(); ++i) any_label = any_label || chart->GetPlot(i)->GetLegendVisibility();
  chart->SetShowLegend(any_label);
  if (!any_label) return;
  struct Corner {
    int h, v;
    double x_lo, x_hi, y_lo, y_hi;
  };
  const double x0 = axes.x0, x1 = axes.x1, y0 = axes.y0, y1 = axes.y1;
  const double wx = 0.32 * (x1 - x0), wy = 0.30 * (y1 - y0);
  const Corner corners[4] = {{vtkChartLegend::RIGHT, vtkChartLegend::TOP, x1 - wx, x1, y1 - wy, y1},
                             {vtkChartLegend::LEFT, vtkChartLegend::TOP, x0, x0 + wx, y1 - wy, y1},
                             {vtkChartLegend::RIGHT, vtkChartLegend::BOTTOM, x1 - wx, x1, y0, y0 + wy},
                             {vtkChartLegend::LEFT, vtkChartLegend::BOTTOM, x0, x0 + wx, y0, y0 + wy}};
  auto under = [&](const Corner& c) {
    return std::count_if(ink.begin(), ink.end(),
                         [&](const auto& p) { return p.first >= c.x_lo && p.first <= c.x_hi && p.second >= c.y_lo && p.second <= c.y_hi; });
  };
  size_t best = 0;
  for (size_t c = 1; c < 4; ++c)
    if (under(corners[c]) < under(corners[best])) best = c;
  vtkChartLegend* legend = chart->GetLegend();
  legend->SetLabelSize(15 * s);
  legend->SetHorizontalAlignment(corners[best].h);
  legend->SetVerticalAlignment(corners[best].v);
  legend->GetBrush()->SetColor(255, 255, 255, 235);
}

/// Where the plot area and its ranges landed in the PNG.
Geometry geometry_of(vtkChartXY* chart, const Figure& fig, const PlotAxes& axes, int width_px, int height_px) {
  Geometry g;
  g.width_px = width_px;
  g.height_px = height_px;
  const float* bp1 = chart->GetAxis(vtkAxis::BOTTOM)->GetPoint1();
  const float* bp2 = chart->GetAxis(vtkAxis::BOTTOM)->GetPoint2();
  const float* lp1 = chart->GetAxis(vtkAxis::LEFT)->GetPoint1();
  const float* lp2 = chart->GetAxis(vtkAxis::LEFT)->GetPoint2();
  // Scene coordinates have y up from the bottom; PNG rows run down from the top.
  g.left_px = bp1[0];
  g.right_px = bp2[0];
  g.bottom_px = g.height_px - lp1[1];
  g.top_px = g.height_px - lp2[1];
  g.x_min = axes.x0;
  g.x_max = axes.x1;
  g.y_min = axes.y0;
  g.y_max = axes.y1;
  g.log_x = fig.log_x;
  g.log_y = fig.log_y;
  g.x_offset = axes.xmap.offset;
  g.x_scale = axes.xmap.scale;
  return g;
}

}  // namespace

/// What vtkContextView does, without the Views module: a context scene drawn by a 2D actor
/// into an (OSMesa, off-screen) render window.
struct Renderer::Impl {
  vtkNew<vtkRenderWindow> window;
  vtkNew<vtkRenderer> renderer;
  vtkNew<vtkContextActor> actor;
  vtkNew<vtkContextScene> scene;
  vtkNew<vtkWindowToImageFilter> grab;
  vtkNew<vtkPNGWriter> writer;
};

Renderer::Renderer(RenderOptions options) : options_(options), impl_(std::make_unique<Impl>()) {
  if (options_.width_px < 100 || options_.height_px < 100 || options_.width_px > 8000 || options_.height_px > 8000 ||
      options_.scale < 1 || options_.scale > 4)
    throw_bad_input(fmt::format("render: size {}x{} x{} is outside 100..8000 px, scale 1..4",
                                            options_.width_px, options_.height_px, options_.scale));
  vtkRenderWindow* window = impl_->window;
  window->AddRenderer(impl_->renderer);
  impl_->actor->SetScene(impl_->scene);
  impl_->renderer->AddActor(impl_->actor);
  impl_->scene->SetRenderer(impl_->renderer);
  window->SetOffScreenRendering(1);
  window->SetMultiSamples(0);  // no MSAA: identical pixels on every run
  window->SetSize(options_.width_px * options_.scale, options_.height_px * options_.scale);
  impl_->renderer->SetBackground(1.0, 1.0, 1.0);
  impl_->grab->SetInput(window);
  impl_->grab->SetInputBufferTypeToRGB();
  impl_->grab->ReadFrontBufferOff();
  impl_->writer->SetInputConnection(impl_->grab->GetOutputPort());
}

Renderer::~Renderer() = default;

std::string Renderer::gl_renderer() const {
  vtkRenderWindow* window = impl_->window;
  window->Render();
  auto* gl = vtkOpenGLRenderWindow::SafeDownCast(window);
  return gl ? gl->ReportCapabilities() : std::string("unknown");
}

Geometry Renderer::render(const Figure& fig, const std::filesystem::path& png) {
  const int s = options_.scale;
  vtkContextScene* scene = impl_->scene;
  scene->ClearItems();
  vtkNew<vtkChartXY> chart;
  scene->AddItem(chart);
  const PlotAxes axes = plot_axes(fig);
  const Ink ink = plot_series(chart, fig, axes, options_);
  style_chart(chart, fig, axes, s);
  place_legend(chart, axes, ink, s);
  write_png(png);
  return geometry_of(chart, fig, axes, options_.width_px * s, options_.height_px * s);
}

void Renderer::write_png(const std::filesystem::path& png) {
  vtkRenderWindow* window = impl_->window;
  window->Render();
  impl_->grab->Modified();
  impl_->writer->SetFileName(png.c_str());
  impl_->writer->Write();
  if (impl_->writer->GetErrorCode() != 0)
    throw_environment(fmt::format("{}: cannot write PNG (VTK error code {})", png.string(), impl_->writer->GetErrorCode()));
}

}  // namespace gyrofuse::render
