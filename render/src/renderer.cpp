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
#include <limits>
#include <stdexcept>

#include "gyrofuse/render/decimate.hpp"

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
    throw std::invalid_argument(fmt::format("render: size {}x{} x{} is outside 100..8000 px, scale 1..4",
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

  AxisMap xmap{fig.log_x}, ymap{fig.log_y};
  std::string x_label = fig.x_label;
  if (fig.time_axis) {
    Range t;
    for (const auto& l : fig.lines)
      for (double v : l.x) t.add(v);
    for (const auto& m : fig.markers)
      for (double v : m.x) t.add(v);
    for (const auto& b : fig.bands)
      for (double v : b.x) t.add(v);
    xmap.offset = t.valid() ? t.lo : 0.0;
    const std::string unit = time_unit(t.valid() ? t.hi - t.lo : 0.0, xmap.scale);
    x_label += " (" + unit + ")";
  }

  Range xr, yr;
  for (const auto& l : fig.lines)
    for (size_t k = 0; k < l.x.size(); ++k)
      if (std::isfinite(xmap(l.x[k])) && std::isfinite(ymap(l.y[k]))) {
        xr.add(xmap(l.x[k]));
        yr.add(ymap(l.y[k]));
      }
  for (const auto& b : fig.bands)
    for (size_t k = 0; k < b.x.size(); ++k) {
      xr.add(xmap(b.x[k]));
      yr.add(ymap(b.lo[k]));
      yr.add(ymap(b.hi[k]));
    }
  for (const auto& w : fig.whiskers)
    for (size_t k = 0; k < w.x.size(); ++k) {
      xr.add(xmap(w.x[k]));
      yr.add(ymap(w.lo[k]));
      yr.add(ymap(w.hi[k]));
    }
  for (const auto& m : fig.markers)
    for (size_t k = 0; k < m.x.size(); ++k) {
      xr.add(xmap(m.x[k]));
      yr.add(ymap(m.y[k]));
    }
  for (const auto& b : fig.bars)
    for (size_t k = 0; k < b.x.size(); ++k) {
      xr.add(xmap(b.x[k]) - 0.5);
      xr.add(xmap(b.x[k]) + 0.5);
      yr.add(0.0);
      yr.add(ymap(b.height[k]));
    }
  const auto [x0, x1] = axis_range(xr, fig.x_range, xmap);
  const auto [y0, y1] = axis_range(yr, fig.y_range, ymap);

  const int columns = options_.width_px * s;
  std::vector<std::pair<double, double>> ink;  // plotted points, for the legend's placement
  for (const auto& b : fig.bands) {
    std::vector<double> bx, blo, bhi;
    for (size_t k = 0; k < b.x.size(); ++k) {
      bx.push_back(xmap(b.x[k]));
      blo.push_back(ymap(b.lo[k]));
      bhi.push_back(ymap(b.hi[k]));
    }
    auto* area = vtkPlotArea::SafeDownCast(chart->AddPlot(vtkChart::AREA));
    area->SetInputData(make_table({bx, blo, bhi}));
    area->SetInputArray(0, "c0");
    area->SetInputArray(1, "c1");
    area->SetInputArray(2, "c2");
    area->GetBrush()->SetColor(b.color.r, b.color.g, b.color.b, b.alpha);
    area->GetPen()->SetLineType(vtkPen::NO_PEN);
    area->SetLabel(b.label);
    area->SetLegendVisibility(!b.label.empty());
  }
  for (const auto& b : fig.bars) {
    std::vector<double> bx, bh;
    for (size_t k = 0; k < b.x.size(); ++k) {
      bx.push_back(xmap(b.x[k]));
      bh.push_back(ymap(b.height[k]));
    }
    for (size_t k = 0; k < bx.size(); ++k)
      for (double frac : {0.0, 0.5, 1.0}) ink.emplace_back(bx[k], bh[k] * frac);
    vtkPlot* bar = chart->AddPlot(vtkChart::BAR);
    bar->SetInputData(make_table({bx, bh}), 0, 1);
    bar->SetColor(b.color.r, b.color.g, b.color.b, 255);
    bar->SetLabel(b.label);
    bar->SetLegendVisibility(!b.label.empty());
  }
  auto add_segments = [&](const std::vector<double>& x, const std::vector<double>& y, Rgb c, std::uint8_t alpha,
                          float width, const std::string& label) {
    const auto xy = segments(x, y);
    if (xy[0].empty()) return;
    auto* line = vtkPlotLine::SafeDownCast(chart->AddPlot(vtkChart::LINE));
    line->SetPolyLine(false);
    line->SetInputData(make_table(xy), 0, 1);
    line->SetColor(c.r, c.g, c.b, alpha);
    line->SetWidth(width * static_cast<float>(s));
    line->SetMarkerStyle(vtkPlotPoints::NONE);
    line->SetLabel(label);
    line->SetLegendVisibility(!label.empty());
  };
  for (const auto& l : fig.lines) {
    std::vector<double> px(l.x.size()), py(l.y.size());
    for (size_t k = 0; k < l.x.size(); ++k) {
      px[k] = xmap(l.x[k]);
      py[k] = ymap(l.y[k]);
    }
    const Decimated d = minmax_envelope(px, py, x0, x1, options_.decimate ? columns : 0);
    const size_t stride = std::max<size_t>(1, d.x.size() / 4000);
    for (size_t k = 0; k < d.x.size(); k += stride) ink.emplace_back(d.x[k], d.y[k]);
    add_segments(d.x, d.y, l.color, l.alpha, l.width_px, l.label);
  }
  for (const auto& w : fig.whiskers) {
    std::vector<double> wx, wy;
    for (size_t k = 0; k < w.x.size(); ++k) {
      wx.insert(wx.end(), {xmap(w.x[k]), xmap(w.x[k]), kNan});
      wy.insert(wy.end(), {ymap(w.lo[k]), ymap(w.hi[k]), kNan});
    }
    add_segments(wx, wy, w.color, 255, w.width_px, "");
  }
  for (const auto& m : fig.markers) {
    std::vector<double> mx, my;
    for (size_t k = 0; k < m.x.size(); ++k) {
      mx.push_back(xmap(m.x[k]));
      my.push_back(ymap(m.y[k]));
    }
    if (mx.empty()) continue;
    auto* pts = vtkPlotPoints::SafeDownCast(chart->AddPlot(vtkChart::POINTS));
    pts->SetInputData(make_table({mx, my}), 0, 1);
    pts->SetColor(m.color.r, m.color.g, m.color.b, 255);
    pts->SetMarkerStyle(vtkPlotPoints::CIRCLE);
    pts->SetMarkerSize(m.size_px * static_cast<float>(s));
    pts->SetLabel(m.label);
    pts->SetLegendVisibility(!m.label.empty());
  }

  chart->SetBarWidthFraction(static_cast<float>(fig.bar_width_fraction));
  chart->SetTitle(fig.title);
  chart->GetTitleProperties()->SetFontSize(22 * s);
  chart->GetTitleProperties()->SetBold(true);
  chart->GetTitleProperties()->SetColor(0.1, 0.1, 0.1);
  struct AxisSpec {
    int id;
    const std::string& label;
    double lo, hi;
    bool log;
  };
  const AxisSpec specs[2] = {{vtkAxis::BOTTOM, x_label, x0, x1, fig.log_x}, {vtkAxis::LEFT, fig.y_label, y0, y1, fig.log_y}};
  for (const AxisSpec& a : specs) {
    vtkAxis* axis = chart->GetAxis(a.id);
    axis->SetTitle(a.label);
    axis->SetBehavior(vtkAxis::FIXED);
    axis->SetRange(a.lo, a.hi);
    axis->GetTitleProperties()->SetFontSize(18 * s);
    axis->GetTitleProperties()->SetColor(0.1, 0.1, 0.1);
    axis->GetLabelProperties()->SetFontSize(15 * s);
    axis->GetLabelProperties()->SetColor(0.15, 0.15, 0.15);
    axis->GetGridPen()->SetColor(220, 220, 220, 255);
    axis->GetPen()->SetColor(60, 60, 60, 255);
    axis->SetMinimum(a.lo);
    axis->SetMaximum(a.hi);
    if (a.log) set_decade_ticks(axis, a.lo, a.hi);
  }
  if (!fig.x_categories.empty()) {
    vtkNew<vtkDoubleArray> pos;
    vtkNew<vtkStringArray> labels;
    for (size_t i = 0; i < fig.x_categories.size(); ++i) {
      pos->InsertNextValue(static_cast<double>(i));
      labels->InsertNextValue(fig.x_categories[i]);
    }
    chart->GetAxis(vtkAxis::BOTTOM)->SetCustomTickPositions(pos, labels);
    chart->GetAxis(vtkAxis::BOTTOM)->SetGridVisible(false);
  }
  bool any_label = false;
  for (vtkIdType i = 0; i < chart->GetNumberOfPlots(); ++i) any_label = any_label || chart->GetPlot(i)->GetLegendVisibility();
  chart->SetShowLegend(any_label);
  if (any_label) {
    vtkChartLegend* legend = chart->GetLegend();
    legend->SetLabelSize(15 * s);
    // The corner of the plot with the least data under it, so the legend hides nothing.
    struct Corner {
      int h, v;
      double x_lo, x_hi, y_lo, y_hi;
    };
    const double wx = 0.32 * (x1 - x0), wy = 0.30 * (y1 - y0);
    const Corner corners[4] = {{vtkChartLegend::RIGHT, vtkChartLegend::TOP, x1 - wx, x1, y1 - wy, y1},
                               {vtkChartLegend::LEFT, vtkChartLegend::TOP, x0, x0 + wx, y1 - wy, y1},
                               {vtkChartLegend::RIGHT, vtkChartLegend::BOTTOM, x1 - wx, x1, y0, y0 + wy},
                               {vtkChartLegend::LEFT, vtkChartLegend::BOTTOM, x0, x0 + wx, y0, y0 + wy}};
    size_t best = 0, best_count = std::numeric_limits<size_t>::max();
    for (size_t c = 0; c < 4; ++c) {
      size_t count = 0;
      for (const auto& [px, py] : ink)
        if (px >= corners[c].x_lo && px <= corners[c].x_hi && py >= corners[c].y_lo && py <= corners[c].y_hi) ++count;
      if (count < best_count) {
        best = c;
        best_count = count;
      }
    }
    legend->SetHorizontalAlignment(corners[best].h);
    legend->SetVerticalAlignment(corners[best].v);
    legend->GetBrush()->SetColor(255, 255, 255, 235);
  }

  vtkRenderWindow* window = impl_->window;
  window->Render();
  impl_->grab->Modified();
  impl_->writer->SetFileName(png.c_str());
  impl_->writer->Write();
  if (impl_->writer->GetErrorCode() != 0)
    throw std::runtime_error(fmt::format("{}: cannot write PNG (VTK error code {})", png.string(),
                                         impl_->writer->GetErrorCode()));

  Geometry g;
  g.width_px = options_.width_px * s;
  g.height_px = options_.height_px * s;
  vtkAxis* bottom = chart->GetAxis(vtkAxis::BOTTOM);
  vtkAxis* left = chart->GetAxis(vtkAxis::LEFT);
  const float* bp1 = bottom->GetPoint1();
  const float* bp2 = bottom->GetPoint2();
  const float* lp1 = left->GetPoint1();
  const float* lp2 = left->GetPoint2();
  // Scene coordinates have y up from the bottom; PNG rows run down from the top.
  g.left_px = bp1[0];
  g.right_px = bp2[0];
  g.bottom_px = g.height_px - lp1[1];
  g.top_px = g.height_px - lp2[1];
  g.x_min = x0;
  g.x_max = x1;
  g.y_min = y0;
  g.y_max = y1;
  g.log_x = fig.log_x;
  g.log_y = fig.log_y;
  g.x_offset = xmap.offset;
  g.x_scale = xmap.scale;
  return g;
}

}  // namespace gyrofuse::render
