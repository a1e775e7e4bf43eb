// The report's thermal section: the fit to the rests of the uncompensated readings, the
// compensation the grid then applies, and what it changed (docs/thermal.md).
#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <limits>

#include "analysis.hpp"
#include "gyrofuse/core/fusion.hpp"
#include "gyrofuse/core/segments.hpp"

namespace gyrofuse::reports::detail {

namespace {

constexpr double kNan = std::numeric_limits<double>::quiet_NaN();
constexpr std::size_t kTracePoints = 600;  ///< decimated points of the thermal traces

/// The widest range of any gyro's readings, in degC.
double widest_range_c(const pipeline::SampleGrid& g) {
  double widest = 0.0;
  for (int i = 0; i < g.gyros(); ++i) {
    double lo = INFINITY, hi = -INFINITY;
    for (std::size_t s = 0; s < g.slots(); ++s)
      if (const double t = g.temperature_c(s, i); std::isfinite(t)) lo = std::min(lo, t), hi = std::max(hi, t);
    if (hi >= lo) widest = std::max(widest, hi - lo);
  }
  return widest;
}

/// The BLUE weights of axis x, from the model's white-noise covariance.
Eigen::VectorXd blue_weights_x(const core::BoardModel& model) {
  return core::FuserFactory(model.axis[core::kAxisX], {core::Method::kBlue, false}).blue_weights();
}

}  // namespace

void prepare_thermal(ReportRequest& rq) {
  pipeline::SampleGrid& g = rq.samples;
  const core::ThermalFitOptions options;
  if (!g.has_temperature() || g.axes() != 3 || widest_range_c(g) < options.min_range_c) return;
  const core::ThermalModel given = g.thermal();
  g.set_thermal({});
  std::vector<std::vector<double>> axes;
  for (int a = 0; a < 3; ++a) axes.push_back(g.axis_samples(a));
  const std::vector<double> temps = g.temperatures_c();
  const std::vector<std::uint8_t> rests = core::rests_of_all_axes(axes, g.gyros(), g.dt_s());
  rq.thermal_fit = core::fit_thermal(temps, {axes[0], axes[1], axes[2]}, rests, g.dt_s(), g.gyros(), options);
  if (!given.empty()) {
    g.set_thermal(given);
    rq.thermal_source = "the thermal coefficients of " + (rq.model_source.empty() ? std::string("the model") : rq.model_source);
  } else {
    g.set_thermal(rq.thermal_fit->model);
    rq.thermal_source = "the thermal fit to this capture's rests";
  }
}

namespace {

/// Decimated temperatures and the BLUE of axis x before and after compensation; the full-rate
/// BLUE series land in `before` and `after` for the Allan deviations.
void thermal_traces(const pipeline::SampleGrid& g, const Eigen::VectorXd& w, ThermalSection& t, std::vector<double>& before,
                    std::vector<double>& after) {
  const std::size_t n = static_cast<std::size_t>(g.gyros()), stride = std::max<std::size_t>(1, g.slots() / kTracePoints);
  before.assign(g.slots(), kNan);
  after.assign(g.slots(), kNan);
  for (std::size_t s = 0; s < g.slots(); ++s) {
    if (!g.present(s)) continue;
    double b = 0.0, a = 0.0;
    for (std::size_t i = 0; i < n; ++i) {
      a += w(static_cast<Eigen::Index>(i)) * g.value_dps(s, 0, static_cast<int>(i));
      b += w(static_cast<Eigen::Index>(i)) * g.value_dps(s, 0, static_cast<int>(i), false);
    }
    before[s] = b;
    after[s] = a;
  }
  t.temp_c.assign(n, {});
  for (std::size_t first = 0; first + stride <= g.slots(); first += stride) {
    double sb = 0.0, sa = 0.0;
    std::size_t count = 0;
    for (std::size_t s = first; s < first + stride; ++s)
      if (std::isfinite(after[s])) sb += before[s], sa += after[s], ++count;
    t.t_s.push_back(g.time_s(first + stride / 2));
    t.fused_before_dps.push_back(count ? sb / static_cast<double>(count) : kNan);
    t.fused_after_dps.push_back(count ? sa / static_cast<double>(count) : kNan);
    for (std::size_t i = 0; i < n; ++i) t.temp_c[i].push_back(g.temperature_c(first + stride / 2, static_cast<int>(i)));
  }
}

/// The largest RMS over gyro axes of the compensated window averages of the rests about their mean.
double compensated_residual(const pipeline::SampleGrid& g, const core::ThermalFit& fit) {
  double worst = kNan;
  const std::size_t width = static_cast<std::size_t>(std::llround(fit.window_s / g.dt_s()));
  for (std::size_t i = 0; i < fit.gyro.size(); ++i) {
    if (!fit.gyro[i].fitted) continue;
    for (int a = 0; a < 3; ++a) {
      std::vector<double> means;
      for (const core::ThermalWindow& win : fit.gyro[i].windows) {
        const std::size_t mid = static_cast<std::size_t>(std::llround(win.t_s / g.dt_s()));
        double sum = 0.0;
        std::size_t count = 0;
        for (std::size_t s = mid - std::min(mid, width / 2); s < std::min(g.slots(), mid + width / 2); ++s)
          if (const double v = g.value_dps(s, a, static_cast<int>(i)); std::isfinite(v)) sum += v, ++count;
        if (count) means.push_back(sum / static_cast<double>(count));
      }
      if (means.size() < 2) continue;
      double mean = 0.0, ss = 0.0;
      for (double m : means) mean += m / static_cast<double>(means.size());
      for (double m : means) ss += (m - mean) * (m - mean);
      const double rms = std::sqrt(ss / static_cast<double>(means.size()));
      worst = std::isfinite(worst) ? std::max(worst, rms) : rms;
    }
  }
  return worst;
}

}  // namespace

std::optional<ThermalSection> thermal_section(const ReportRequest& rq, const core::BoardModel& model) {
  if (!rq.thermal_fit) return std::nullopt;
  const pipeline::SampleGrid& g = rq.samples;
  ThermalSection t;
  t.fit = *rq.thermal_fit;
  t.compensation_source = rq.thermal_source;
  std::vector<double> before, after;
  thermal_traces(g, blue_weights_x(model), t, before, after);
  t.adev_before = core::overlapping_adev(before, g.dt_s());
  t.adev_after = core::overlapping_adev(after, g.dt_s());
  t.compensated_residual_dps = compensated_residual(g, t.fit);
  return t;
}

}  // namespace gyrofuse::reports::detail
