// The report's figures: a view of ReportData drawn with render/ (VTK through OSMesa).
#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <map>

#include "gyrofuse/render/figures.hpp"
#include "gyrofuse/render/renderer.hpp"
#include "gyrofuse/reports/report.hpp"

namespace gyrofuse::reports {

namespace {

namespace fs = std::filesystem;

Figure time_series(const ReportData& d, render::Renderer& renderer, const fs::path& dir) {
  render::TimeSeriesInput ts;
  ts.axis_name.push_back('x');  // not = "x": GCC 12 warns a false -Wrestrict there (bug 105329)
  ts.t_s = d.traces.t_s;
  ts.raw_dps = d.traces.raw_dps;
  ts.mean_dps = d.traces.mean_dps;
  ts.reference_dps = d.traces.reference_dps;
  ts.truth_dps = d.traces.truth_dps;
  ts.onboard_t_s = d.traces.onboard_t_s;
  ts.onboard_dps = d.traces.onboard_dps;
  renderer.render(render::time_series_figure(ts), dir / "timeseries_x.png.partial");
  return {"timeseries_x.png", "Raw gyros (grey), their mean and the reference fusion on axis x: the fused trace should "
                              "follow the truth or the motion with far less scatter than any single gyro."};
}

render::AllanSeries allan_series(const ErrorStats& s) {
  render::AllanSeries out;
  for (const auto& p : s.curve.points) {
    out.tau_s.push_back(p.tau_s);
    out.adev_dps.push_back(p.adev);
    out.ci_lo_dps.push_back(p.ci_lo);
    out.ci_hi_dps.push_back(p.ci_hi);
  }
  return out;
}

/// IEEE 952 lines of the BLUE output: an instantaneous combination keeps the meaning of a
/// sensor's Allan curve, while a Kalman output is low-pass filtered and its curve below the
/// filter's time constant is no noise term (it would read as a spurious rate random walk).
render::AllanFit blue_fit(const ErrorStats& blue) {
  render::AllanFit fit;
  const core::NoiseReadings& n = blue.noise;
  if (n.arw_deg_per_sqrt_h) fit.arw_deg_per_sqrt_h = n.arw_deg_per_sqrt_h->value;
  if (n.bias_instability_deg_per_h) {
    fit.bias_instability_deg_per_h = n.bias_instability_deg_per_h->value;
    fit.bias_instability_is_bound = n.bias_instability_deg_per_h->upper_bound;
  }
  if (n.rrw_deg_per_h_per_sqrt_h) fit.rrw_deg_per_h_per_sqrt_h = n.rrw_deg_per_h_per_sqrt_h->value;
  return fit;
}

Figure allan(const ReportData& d, render::Renderer& renderer, const fs::path& dir) {
  std::vector<render::AllanSeries> series;
  const render::Rgb colors[] = {render::palette::kOrange, render::palette::kSkyBlue, render::palette::kBlue, render::palette::kGreen};
  std::size_t color = 0;
  for (const Table2Row& row : d.table2[0]) {
    if (row.stats.curve.points.empty()) continue;  // no curve (the board's 1 Hz output)
    render::AllanSeries s = allan_series(row.stats);
    const bool gyro = row.kind == RowSource::kGyro;
    s.label = gyro ? (row.gyro == 0 ? "single gyros" : "") : row.source;
    s.color = gyro ? render::palette::kGrey : colors[color++ % std::size(colors)];
    s.emphasise = !gyro;
    series.push_back(std::move(s));
  }
  const ErrorStats& blue = d.row(0, VariantId::kBlue)->stats;
  const bool with_hadamard = hadamard_differs(blue);
  if (with_hadamard) {
    render::AllanSeries h;
    h.label = "blue, Hadamard deviation";
    h.color = render::palette::kVermillion;
    h.tau_s = blue.hadamard.tau_s;
    h.adev_dps = blue.hadamard.dev;
    h.ci_lo_dps = blue.hadamard.ci_lo;
    h.ci_hi_dps = blue.hadamard.ci_hi;
    series.push_back(std::move(h));
  }
  renderer.render(render::allan_figure(series, blue_fit(blue), "Allan deviation of the static error, axis x (68 % intervals on fused outputs)"),
                  dir / "allan_x.png.partial");
  std::string caption =
      "Allan deviation of each gyro and of the fused outputs: fused curves should sit well below the grey single-gyro "
      "curves; the fitted lines give N, B and K of the BLUE output (a Kalman output is low-pass filtered, so its short-tau "
      "curve is no noise term).";
  if (with_hadamard)
    caption.append(" The BLUE's Hadamard deviation leaves its Allan deviation's interval: a rate ramp (a bias drifting with "
                   "temperature, say) lifts the Allan curve, and the Hadamard curve, blind to it, shows the noise beneath.");
  return {"allan_x.png", std::move(caption)};
}

Figure residual(const OnboardComparison& o, render::Renderer& renderer, const fs::path& dir) {
  double peak = 0.0;
  for (double r : o.residual_x_dps) peak = std::max(peak, std::abs(r));
  constexpr double kBandDps = 1e-4;  // shown until a spec gives the limit; float32 rounding is far below
  renderer.render(render::residual_figure(o.residual_t_s, o.residual_x_dps, kBandDps, "x"), dir / "residual_x.png.partial");
  return {"residual_x.png", fmt::format("On-board minus reference fusion on axis x at the board's 1 s outputs (largest "
                                        "{:.2g} deg/s): a correct firmware stays inside the band, near float rounding.",
                                        peak)};
}

Figure link_health(const link::LinkTimeline& tl, render::Renderer& renderer, const fs::path& dir) {
  render::LinkHealthInput lh;
  const double w = tl.bin_width_s();
  lh.bin_width_s = w;
  for (std::size_t k = 0; k < tl.bins().size(); ++k) {
    const link::LinkTimeline::Bin& b = tl.bins()[k];
    const double start_s = w * static_cast<double>(k);
    // The last bin's rate over the seconds it covers, not its whole width.
    const double covered_s = std::clamp(std::floor(tl.last_s()) + 1.0 - start_s, 1.0, w);
    const double mean = static_cast<double>(b.frames_good) / covered_s;
    const bool whole_second = b.fewest_good_per_s != link::LinkTimeline::kNoSecond;
    lh.t_s.push_back(start_s + 0.5 * w);
    lh.good_per_s.push_back(mean);
    lh.fewest_good_per_s.push_back(whole_second ? static_cast<double>(b.fewest_good_per_s) : mean);
    lh.most_good_per_s.push_back(whole_second ? static_cast<double>(b.most_good_per_s) : mean);
    lh.most_rejected_per_s.push_back(std::max(static_cast<double>(b.most_rejected_per_s), static_cast<double>(b.frames_rejected) / covered_s));
    if (b.sequence_gaps > 0) lh.gap_t_s.push_back(start_s + 0.5 * w);
  }
  lh.events = tl.events;
  renderer.render(render::link_health_figure(lh), dir / "link_health.png.partial");
  return {"link_health.png", "Frames per second along the capture, with rejected frames, sequence gaps and link events: "
                             "a healthy link is a flat line with no red, no gaps and a single open."};
}

Figure comparison(const ReportData& d, render::Renderer& renderer, const fs::path& dir) {
  std::vector<render::MethodRms> bars;
  for (const MethodOutcome& o : d.methods)
    if (o.ran)
      bars.push_back({std::string(variant(o.id).name), 100.0 * o.static_rms_dps / d.raw_static_rms_dps,
                      100.0 * o.dynamic_rms_dps / d.raw_dynamic_rms_dps});
  renderer.render(render::comparison_figure(bars), dir / "comparison.png.partial");
  return {"comparison.png", "RMS error of each method as % of the raw gyro RMS, static and dynamic side by side "
                            "(the paper's Table 1): lower is better; the Kalman filters lead in the static test."};
}

/// Static against dynamic error of every method, with kf-sequential and smoother-fixed swept
/// over their process noise; the BLUE, the best instantaneous combination, is the reference.
Figure frontier(const ReportData& d, render::Renderer& renderer, const fs::path& dir) {
  auto curve = [&](const std::vector<Frontier::Point>& sweep, const char* label, render::Rgb color) {
    render::FrontierCurve c{label, {}, {}, color};
    for (const Frontier::Point& p : sweep) {
      c.static_pct.push_back(p.static_pct);
      c.dynamic_pct.push_back(p.dynamic_pct);
    }
    return c;
  };
  const std::vector<render::FrontierCurve> curves = {
      curve(d.frontier.kf_sequential, "kf-sequential, q_rate x 1e-3 .. 1e3 of the fit", render::palette::kOrange),
      curve(d.frontier.smoother_fixed, "smoother-fixed, jerk PSD x 1e-3 .. 1e3 of the fit", render::palette::kSkyBlue)};
  const std::pair<VariantId, render::Rgb> shown[] = {{VariantId::kBlue, render::palette::kBlack},
                                                     {VariantId::kKfSequential, render::palette::kVermillion},
                                                     {VariantId::kKfSequentialFitted, render::palette::kPurple},
                                                     {VariantId::kSmootherFixed, render::palette::kBlue},
                                                     {VariantId::kSmoother, render::palette::kGreen}};
  std::vector<render::FrontierPoint> points;
  for (const auto& [id, color] : shown)
    if (const MethodOutcome& o = d.method(id); o.ran)
      points.push_back({std::string(variant(id).name), 100.0 * o.static_rms_dps / d.raw_static_rms_dps,
                        100.0 * o.dynamic_rms_dps / d.raw_dynamic_rms_dps, color});
  renderer.render(render::frontier_figure(curves, points), dir / "frontier.png.partial");
  return {"frontier.png", "Noise against lag: each method's static error (x) against its dynamic error (y), % of the raw gyro. "
                          "A causal filter trades one for the other along its curve as its process noise changes; the BLUE, "
                          "the best instantaneous combination, is the reference point; a smoother that uses both sides of "
                          "every sample can reach below the causal curve. Lower and further left is better."};
}

Figure histogram(const ReportData& d, render::Renderer& renderer, const fs::path& dir) {
  renderer.render(render::histogram_figure(d.traces.reference_static_error_dps, "reference fusion error, axis x", "deg/s"),
                  dir / "histogram_x.png.partial");
  return {"histogram_x.png", "Distribution of the reference fusion's static error on axis x: it should be centred on "
                             "zero and close to the fitted normal curve."};
}

/// One gyro axis's rest averages in 1 degC bins, and its fit with a 2-sigma band.
render::ThermalBiasGyro thermal_bias_points(const core::ThermalGyroFit& g, std::size_t axis, double reference_c) {
  render::ThermalBiasGyro out;
  std::map<long long, std::pair<double, double>> bins;  // bin -> (sum of T, sum of bias); count in a second map
  std::map<long long, int> counts;
  for (const core::ThermalWindow& w : g.windows) {
    const long long bin = std::llround(std::floor(w.element_c));
    bins[bin].first += w.element_c;
    bins[bin].second += w.rate_dps[axis];
    ++counts[bin];
  }
  for (const auto& [bin, sums] : bins) {
    out.temp_c.push_back(sums.first / counts[bin]);
    out.bias_dps.push_back(sums.second / counts[bin]);
  }
  for (int k = 0; k <= 60; ++k) {
    const double t = g.min_c + (g.max_c - g.min_c) * k / 60.0;
    const auto [mean, sigma] = g.axis[axis].predict(t, reference_c);
    out.fit_temp_c.push_back(t);
    out.fit_dps.push_back(mean);
    out.fit_lo_dps.push_back(mean - 2.0 * sigma);
    out.fit_hi_dps.push_back(mean + 2.0 * sigma);
  }
  return out;
}

/// Temperatures, the bias against temperature per axis, and the fused rate and its Allan
/// deviation before and after the compensation.
void thermal_figures(const ThermalSection& t, render::Renderer& renderer, const fs::path& dir, std::vector<Figure>& out) {
  renderer.render(render::temperature_figure(t.t_s, t.temp_c), dir / "thermal_temperature.png.partial");
  out.push_back({"thermal_temperature.png", "Each chip's temperature reading over the capture."});
  for (std::size_t a = 0; a < 3; ++a) {
    std::vector<render::ThermalBiasGyro> gyros;
    for (const core::ThermalGyroFit& g : t.fit.gyro)
      if (g.fitted) gyros.push_back(thermal_bias_points(g, a, t.fit.model.reference_c));
    const std::string axis(1, "xyz"[a]);
    const std::string file = "thermal_bias_" + axis + ".png";
    renderer.render(render::thermal_bias_figure(gyros, axis), dir / (file + ".partial"));
    out.push_back({file, fmt::format("Bias of each gyro on axis {} against its sense element's temperature: rest averages of {:.0f} s "
                                     "in 1 degC bins (points) and the fitted polynomial with its 2-sigma band.",
                                     axis, t.fit.window_s)});
  }
  renderer.render(render::compensation_figure(t.t_s, t.fused_before_dps, t.fused_after_dps, "x"), dir / "thermal_fused_x.png.partial");
  out.push_back({"thermal_fused_x.png", "The BLUE of axis x before and after subtracting " + t.compensation_source +
                                            ": the thermal drift should be gone, leaving the noise."});
  auto series = [](const core::AllanCurve& c, const char* label, render::Rgb color) {
    render::AllanSeries s{label, {}, {}, {}, {}, color, true};
    for (const auto& p : c.points) {
      s.tau_s.push_back(p.tau_s);
      s.adev_dps.push_back(p.adev);
      s.ci_lo_dps.push_back(p.ci_lo);
      s.ci_hi_dps.push_back(p.ci_hi);
    }
    return s;
  };
  renderer.render(render::allan_figure({series(t.adev_before, "BLUE before", render::palette::kVermillion),
                                        series(t.adev_after, "BLUE after", render::palette::kBlue)},
                                       {}, "Allan deviation of the BLUE, axis x, before and after the thermal compensation"),
                  dir / "thermal_allan_x.png.partial");
  out.push_back({"thermal_allan_x.png", "Allan deviation of the BLUE of axis x before and after the compensation: the temperature "
                                        "lifts the long-tau end; after, it should fall to the noise of a constant-temperature array."});
}

/// Per board axis, each gyro's plateau residuals on the chip axis that nominally reads it.
void calibration_figures(const core::ArrayCalibration& fit, render::Renderer& renderer, const fs::path& dir, std::vector<Figure>& out) {
  for (int b = 0; b < 3; ++b) {
    std::vector<render::CalibrationResidualGyro> gyros(fit.gyro.size());
    bool any = false;
    for (std::size_t i = 0; i < fit.gyro.size(); ++i)
      for (const core::ChipAxisCalibration& c : fit.gyro[i].axis) {
        if (c.board_axis != b) continue;
        std::vector<core::PlateauResidual> points = c.plateau_residuals;
        std::sort(points.begin(), points.end(), [](const auto& p, const auto& q) { return p.rate_dps < q.rate_dps; });
        for (const core::PlateauResidual& p : points) {
          gyros[i].rate_dps.push_back(p.rate_dps);
          gyros[i].residual_dps.push_back(p.residual_dps);
        }
        any = any || !points.empty();
      }
    if (!any) continue;
    const std::string axis(1, "xyz"[b]);
    const std::string file = "calibration_residual_" + axis + ".png";
    renderer.render(render::calibration_residual_figure(gyros, axis), dir / (file + ".partial"));
    out.push_back({file, fmt::format("Rate transfer about board axis {}: each gyro's plateau mean output, bias removed, less its fitted "
                                     "line, against the plateau's rate. A curve is the scale-factor nonlinearity, a V the asymmetry; "
                                     "the scatter of a flat line is the plateau means' noise.",
                                     axis)});
  }
}

}  // namespace

std::vector<Figure> render_figures(const ReportData& d, const fs::path& dir, int scale) {
  render::RenderOptions options;
  options.scale = scale;
  render::Renderer renderer(options);
  std::vector<Figure> figures;
  figures.push_back(time_series(d, renderer, dir));
  figures.push_back(allan(d, renderer, dir));
  if (d.onboard && !d.onboard->residual_t_s.empty()) figures.push_back(residual(*d.onboard, renderer, dir));
  if (d.link && d.link->timeline.records() > 0) figures.push_back(link_health(d.link->timeline, renderer, dir));
  figures.push_back(comparison(d, renderer, dir));
  if (!d.frontier.kf_sequential.empty()) figures.push_back(frontier(d, renderer, dir));
  figures.push_back(histogram(d, renderer, dir));
  if (d.thermal) thermal_figures(*d.thermal, renderer, dir, figures);
  if (d.calibration && d.calibration->has_fit()) calibration_figures(d.calibration->fit, renderer, dir, figures);
  return figures;
}

}  // namespace gyrofuse::reports
