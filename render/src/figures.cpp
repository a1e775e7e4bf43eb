#include "gyrofuse/render/figures.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>

namespace gyrofuse::render {

namespace {
constexpr Rgb kRawShades[] = {{120, 120, 120}, {150, 150, 150}, {170, 170, 170}, {135, 135, 135}, {185, 185, 185}, {160, 160, 160}};
}

Figure time_series_figure(const TimeSeriesInput& in) {
  Figure f;
  f.title = fmt::format("Rate, axis {}: raw gyros, mean and fused outputs", in.axis_name);
  f.x_label = "time";
  f.y_label = fmt::format("rate {} (deg/s)", in.axis_name);
  f.time_axis = true;
  for (size_t i = 0; i < in.raw_dps.size(); ++i) {
    Line l{i == 0 ? "raw gyros" : "", in.t_s, in.raw_dps[i], kRawShades[i % std::size(kRawShades)], 1.0f, 110};
    f.lines.push_back(std::move(l));
  }
  if (!in.mean_dps.empty()) f.lines.push_back({"mean", in.t_s, in.mean_dps, palette::kOrange, 2.0f, 255});
  if (!in.truth_dps.empty()) f.lines.push_back({"truth", in.t_s, in.truth_dps, palette::kBlack, 2.0f, 255});
  if (!in.reference_dps.empty()) f.lines.push_back({in.reference_label, in.t_s, in.reference_dps, palette::kBlue, 2.5f, 255});
  if (!in.onboard_dps.empty()) {
    f.lines.push_back({"on-board fused (1 s)", in.onboard_t_s, in.onboard_dps, palette::kVermillion, 2.0f, 255});
    f.markers.push_back({"", in.onboard_t_s, in.onboard_dps, palette::kVermillion, 6.0f});
  }
  return f;
}

Figure residual_figure(const std::vector<double>& t_s, const std::vector<double>& r, double tol,
                       const std::string& axis_name) {
  Figure f;
  f.title = fmt::format("On-board minus reference fusion, axis {} (tolerance +-{:.3g} deg/s)", axis_name, tol);
  f.x_label = "time";
  f.y_label = "residual (deg/s)";
  f.time_axis = true;
  if (!t_s.empty()) f.bands.push_back({"tolerance", {t_s.front(), t_s.back()}, {-tol, -tol}, {tol, tol}, palette::kSkyBlue, 70});
  f.lines.push_back({"residual", t_s, r, palette::kBlue, 1.5f, 255});
  Markers out{"outside tolerance", {}, {}, palette::kVermillion, 8.0f};
  double peak = tol;
  for (size_t k = 0; k < r.size(); ++k) {
    if (std::isfinite(r[k])) peak = std::max(peak, std::abs(r[k]));
    if (std::abs(r[k]) > tol) {
      out.x.push_back(t_s[k]);
      out.y.push_back(r[k]);
    }
  }
  if (!out.x.empty()) f.markers.push_back(std::move(out));
  f.y_range = std::make_pair(-1.15 * peak, 1.15 * peak);
  return f;
}

Figure allan_figure(const std::vector<AllanSeries>& series, const AllanFit& fit, const std::string& title) {
  Figure f;
  f.title = title;
  f.x_label = "averaging time tau (s)";
  f.y_label = "Allan deviation (deg/s)";
  f.log_x = f.log_y = true;
  double tau_lo = std::numeric_limits<double>::infinity(), tau_hi = 0.0;
  for (const auto& s : series) {
    f.lines.push_back({s.label, s.tau_s, s.adev_dps, s.color, s.emphasise ? 3.0f : 1.2f, static_cast<std::uint8_t>(s.emphasise ? 255 : 170)});
    if (s.emphasise) f.whiskers.push_back({s.tau_s, s.ci_lo_dps, s.ci_hi_dps, s.color, 1.5f});
    for (double t : s.tau_s) {
      tau_lo = std::min(tau_lo, t);
      tau_hi = std::max(tau_hi, t);
    }
  }
  if (!(tau_hi > 0.0)) return f;
  auto line = [&](const std::string& label, double coef, double slope, double tau_ref, Rgb c) {
    // sigma(tau) = coef * (tau / tau_ref)^slope, drawn across the whole tau range.
    std::vector<double> x, y;
    for (double t = tau_lo; t <= tau_hi * 1.0001; t *= 1.25) {
      x.push_back(t);
      y.push_back(coef * std::pow(t / tau_ref, slope));
    }
    f.lines.push_back({label, x, y, c, 1.5f, 200});
  };
  if (fit.arw_deg_per_sqrt_h)
    line(fmt::format("-1/2 fit: N = {:.3g} deg/sqrt(h)", *fit.arw_deg_per_sqrt_h), *fit.arw_deg_per_sqrt_h / 60.0, -0.5, 1.0, palette::kBlack);
  if (fit.bias_instability_deg_per_h)
    line(fmt::format("0 fit: B {} {:.3g} deg/h", fit.bias_instability_is_bound ? "<=" : "=", *fit.bias_instability_deg_per_h),
         0.664 * *fit.bias_instability_deg_per_h / 3600.0, 0.0, 1.0, palette::kPurple);
  if (fit.rrw_deg_per_h_per_sqrt_h)
    line(fmt::format("+1/2 fit: K = {:.3g} deg/h/sqrt(h)", *fit.rrw_deg_per_h_per_sqrt_h), *fit.rrw_deg_per_h_per_sqrt_h / 216000.0, 0.5, 3.0, palette::kYellow);
  if (fit.spec_arw_deg_per_sqrt_h)
    line(fmt::format("spec ARW {:.3g} deg/sqrt(h)", *fit.spec_arw_deg_per_sqrt_h), *fit.spec_arw_deg_per_sqrt_h / 60.0, -0.5, 1.0, palette::kVermillion);
  if (fit.spec_bias_instability_deg_per_h)
    line(fmt::format("spec B {:.3g} deg/h", *fit.spec_bias_instability_deg_per_h), 0.664 * *fit.spec_bias_instability_deg_per_h / 3600.0, 0.0, 1.0, palette::kVermillion);
  return f;
}

Figure histogram_figure(const std::vector<double>& values, const std::string& what, const std::string& unit, int bins) {
  Figure f;
  f.x_label = fmt::format("{} ({})", what, unit);
  f.y_label = "count";
  std::vector<double> v;
  for (double x : values)
    if (std::isfinite(x)) v.push_back(x);
  f.title = fmt::format("Histogram of {} with the fitted normal", what);
  if (v.size() < 2 || bins < 1) return f;
  double mean = 0.0;
  for (double x : v) mean += x;
  mean /= static_cast<double>(v.size());
  double var = 0.0;
  for (double x : v) var += (x - mean) * (x - mean);
  const double sd = std::sqrt(var / static_cast<double>(v.size() - 1));
  // The bins span the 0.1 .. 99.9 percentiles, so a few outliers do not squash the shape;
  // the legend says how many fell outside.
  std::vector<double> sorted = v;
  std::sort(sorted.begin(), sorted.end());
  const double lo = sorted[sorted.size() / 1000];
  double hi = sorted[sorted.size() - 1 - sorted.size() / 1000];
  if (!(hi > lo)) hi = lo + 1.0;
  const size_t outside = static_cast<size_t>(std::count_if(v.begin(), v.end(), [&](double x) { return x < lo || x > hi; }));
  const double width = (hi - lo) / bins;
  std::vector<double> counts(static_cast<size_t>(bins), 0.0);
  for (double x : v)
    if (x >= lo && x <= hi) counts[static_cast<size_t>(std::min(bins - 1, static_cast<int>((x - lo) / width)))] += 1.0;
  Bars b{fmt::format("counts ({} of {} outside the range shown)", outside, v.size()), {}, counts, palette::kSkyBlue};
  for (int i = 0; i < bins; ++i) b.x.push_back(lo + (i + 0.5) * width);
  f.bars.push_back(std::move(b));
  f.bar_width_fraction = 0.95;
  std::vector<double> x, y;
  for (int i = 0; i <= 200; ++i) {
    const double t = lo + (hi - lo) * i / 200.0;
    x.push_back(t);
    const double z = sd > 0 ? (t - mean) / sd : 0.0;
    y.push_back(static_cast<double>(v.size()) * width * std::exp(-0.5 * z * z) / (sd * std::sqrt(2.0 * std::numbers::pi)));
  }
  f.lines.push_back({fmt::format("normal: mean {:.3g}, sd {:.3g} {}", mean, sd, unit), x, y, palette::kVermillion, 2.5f, 255});
  return f;
}

Figure comparison_figure(const std::vector<MethodRms>& rows) {
  Figure f;
  f.title = "RMS error of each method, % of the raw gyro RMS (paper Table 1)";
  f.x_label = "method";
  f.y_label = "RMS error (% of raw)";
  Bars st{"static", {}, {}, palette::kBlue}, dy{"dynamic", {}, {}, palette::kOrange};
  for (size_t i = 0; i < rows.size(); ++i) {
    f.x_categories.push_back(rows[i].method);
    const double base = static_cast<double>(i);
    st.x.push_back(base);  // VTK sets the bar series of one x side by side
    st.height.push_back(std::isfinite(rows[i].static_pct_of_raw) ? rows[i].static_pct_of_raw : 0.0);
    dy.x.push_back(base);
    dy.height.push_back(std::isfinite(rows[i].dynamic_pct_of_raw) ? rows[i].dynamic_pct_of_raw : 0.0);
  }
  f.bars = {st, dy};
  f.bar_width_fraction = 0.7;
  f.x_range = std::make_pair(-0.6, static_cast<double>(rows.size()) - 0.4);
  return f;
}

Figure frontier_figure(const std::vector<FrontierCurve>& curves, const std::vector<FrontierPoint>& points) {
  Figure f;
  f.title = "Noise against lag: static and dynamic error of each method (% of raw)";
  f.x_label = "static RMS error (% of raw)";
  f.y_label = "dynamic RMS error (% of raw)";
  f.log_x = f.log_y = true;
  for (const FrontierCurve& c : curves) {
    f.lines.push_back({c.label, c.static_pct, c.dynamic_pct, c.color, 2.0f, 220});
    f.markers.push_back({"", c.static_pct, c.dynamic_pct, c.color, 5.0f});
  }
  for (const FrontierPoint& p : points) f.markers.push_back({p.label, {p.static_pct}, {p.dynamic_pct}, p.color, 11.0f});
  return f;
}

Figure link_health_figure(const LinkHealthInput& in) {
  Figure f;
  f.title = "Link health: frames per second, rejected frames, gaps and link events";
  f.x_label = "receive time";
  f.y_label = "frames per second (1/s)";
  f.time_axis = true;
  if (in.t_s.empty()) return f;
  const bool binned = in.bin_width_s > 1.0;
  if (binned)
    f.bands.push_back({"good frames in one second, fewest to most", in.t_s, in.fewest_good_per_s, in.most_good_per_s,
                       palette::kSkyBlue, 90});
  f.lines.push_back({binned ? fmt::format("good frames / s, mean over {:.0f} s", in.bin_width_s) : "good frames / s", in.t_s,
                     in.good_per_s, palette::kBlue, 2.0f, 255});
  f.lines.push_back({binned ? "rejected frames / s, most in one second" : "rejected frames / s", in.t_s, in.most_rejected_per_s,
                     palette::kVermillion, 2.0f, 255});
  if (!in.gap_t_s.empty()) f.markers.push_back({"sequence gap", in.gap_t_s, std::vector<double>(in.gap_t_s.size(), 0.0), palette::kOrange, 9.0f});
  const Rgb event_colors[] = {palette::kGreen, palette::kPurple, palette::kBlack, palette::kSkyBlue, palette::kYellow};
  std::vector<std::string> kinds;
  for (const auto& [when, name] : in.events)
    if (std::find(kinds.begin(), kinds.end(), name) == kinds.end()) kinds.push_back(name);
  double peak = 1.0;
  for (double g : in.most_good_per_s) peak = std::max(peak, g);
  for (double g : in.good_per_s) peak = std::max(peak, g);
  for (size_t i = 0; i < kinds.size(); ++i) {
    Markers m{"event: " + kinds[i], {}, {}, event_colors[i % std::size(event_colors)], 8.0f};
    for (const auto& [when, name] : in.events)
      if (name == kinds[i]) {
        m.x.push_back(when);
        m.y.push_back(peak * (1.1 + 0.05 * static_cast<double>(i)));
      }
    f.markers.push_back(std::move(m));
  }
  f.y_range = std::make_pair(-0.1 * peak, peak * (1.25 + 0.05 * static_cast<double>(kinds.size())));
  return f;
}

namespace {
constexpr Rgb kGyroColours[] = {palette::kBlue, palette::kOrange, palette::kGreen, palette::kVermillion, palette::kPurple,
                                palette::kSkyBlue, palette::kBlack, palette::kYellow};
}

Figure temperature_figure(const std::vector<double>& t_s, const std::vector<std::vector<double>>& temp_c) {
  Figure f;
  f.title = "Chip temperatures";
  f.x_label = "time";
  f.y_label = "temperature (degC)";
  f.time_axis = true;
  for (size_t i = 0; i < temp_c.size(); ++i)
    f.lines.push_back({fmt::format("gyro {}", i + 1), t_s, temp_c[i], kGyroColours[i % std::size(kGyroColours)], 2.0f, 255});
  return f;
}

Figure thermal_bias_figure(const std::vector<ThermalBiasGyro>& gyros, const std::string& axis_name) {
  Figure f;
  f.title = fmt::format("Bias against temperature, axis {}: rest averages and the fit with its 2-sigma band", axis_name);
  f.x_label = "element temperature (degC)";
  f.y_label = fmt::format("bias {} (deg/s)", axis_name);
  for (size_t i = 0; i < gyros.size(); ++i) {
    const Rgb c = kGyroColours[i % std::size(kGyroColours)];
    const ThermalBiasGyro& g = gyros[i];
    f.bands.push_back({"", g.fit_temp_c, g.fit_lo_dps, g.fit_hi_dps, c, 60});
    f.lines.push_back({fmt::format("gyro {}", i + 1), g.fit_temp_c, g.fit_dps, c, 2.0f, 255});
    f.markers.push_back({"", g.temp_c, g.bias_dps, c, 6.0f});
  }
  return f;
}

Figure compensation_figure(const std::vector<double>& t_s, const std::vector<double>& before_dps, const std::vector<double>& after_dps,
                           const std::string& axis_name) {
  Figure f;
  f.title = fmt::format("Fused rate (BLUE), axis {}, before and after the thermal compensation", axis_name);
  f.x_label = "time";
  f.y_label = fmt::format("rate {} (deg/s)", axis_name);
  f.time_axis = true;
  f.lines.push_back({"before", t_s, before_dps, palette::kVermillion, 2.0f, 255});
  f.lines.push_back({"after", t_s, after_dps, palette::kBlue, 2.0f, 255});
  return f;
}

Figure calibration_residual_figure(const std::vector<CalibrationResidualGyro>& gyros, const std::string& axis_name) {
  Figure f;
  f.title = fmt::format("Rate transfer, board axis {}: each gyro's plateau mean less its fitted line", axis_name);
  f.x_label = fmt::format("input rate {} (deg/s)", axis_name);
  f.y_label = "plateau residual (deg/s)";
  for (size_t i = 0; i < gyros.size(); ++i) {
    const Rgb c = kGyroColours[i % std::size(kGyroColours)];
    f.lines.push_back({fmt::format("gyro {}", i + 1), gyros[i].rate_dps, gyros[i].residual_dps, c, 2.0f, 255});
    f.markers.push_back({"", gyros[i].rate_dps, gyros[i].residual_dps, c, 6.0f});
  }
  return f;
}

}  // namespace gyrofuse::render
