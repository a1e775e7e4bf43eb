// The report's thermal section: the fit to the rests of the uncompensated readings, the
// compensation the grid then applies, and what it changed (docs/thermal.md).
#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <memory>

#include "analysis.hpp"
#include "gyrofuse/core/fusion.hpp"
#include "gyrofuse/core/segments.hpp"
#include "gyrofuse/pipeline/disk_tape.hpp"

namespace gyrofuse::reports::detail {

namespace {

constexpr double kNan = std::numeric_limits<double>::quiet_NaN();
constexpr std::size_t kTracePoints = 600;  ///< decimated points of the thermal traces

/// The widest range of any gyro's readings, in degC.
double widest_range_c(const pipeline::SampleGrid& g) {
  constexpr std::size_t kBlock = 65536;
  double widest = 0.0;
  std::vector<double> block;
  for (int i = 0; i < g.gyros(); ++i) {
    double lo = INFINITY, hi = -INFINITY;
    for (std::size_t first = 0; first < g.slots(); first += kBlock) {
      g.temperatures_c(i, first, std::min(kBlock, g.slots() - first), block);
      for (const double t : block)
        if (std::isfinite(t)) lo = std::min(lo, t), hi = std::max(hi, t);
    }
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
  rq.thermal_fit = core::fit_thermal(g.thermal_samples(), core::rests_of_all_axes(g.static_samples(), g.dt_s()), g.dt_s(), options);
  if (!given.empty()) {
    g.set_thermal(given);
    rq.thermal_source = "the thermal coefficients of " + (rq.model_source.empty() ? std::string("the model") : rq.model_source);
  } else {
    g.set_thermal(rq.thermal_fit->model);
    rq.thermal_source = "the thermal fit to this capture's rests";
  }
}

namespace {

/// The BLUE of axis x before and after compensation, a slot at a time, onto tapes (for the Allan
/// deviations), and their decimated traces with the temperatures.
class ThermalTraces {
 public:
  ThermalTraces(const pipeline::SampleGrid& g, ThermalSection& t, const core::DoubleTapes& tapes)
      : g_(g), t_(t), stride_(std::max<std::size_t>(1, g.slots() / kTracePoints)), before_(tapes(g.slots())), after_(tapes(g.slots())) {
    t_.temp_c.assign(static_cast<std::size_t>(g.gyros()), {});
  }
  void run(const Eigen::VectorXd& w) {
    constexpr std::size_t kBlock = 65536;
    const std::size_t n = static_cast<std::size_t>(g_.gyros());
    std::vector<double> compensated, raw, before, after;
    for (std::size_t first = 0; first < g_.slots(); first += kBlock) {
      const std::size_t count = std::min(kBlock, g_.slots() - first);
      compensated.resize(count * n);
      raw.resize(count * n);
      g_.read_rows(first, count, 0, compensated.data());
      g_.read_rows(first, count, 0, raw.data(), false);
      before.assign(count, kNan);
      after.assign(count, kNan);
      for (std::size_t j = 0; j < count; ++j) {
        if (!g_.present(first + j)) continue;
        double b = 0.0, a = 0.0;
        for (std::size_t i = 0; i < n; ++i) {
          a += w(static_cast<Eigen::Index>(i)) * compensated[j * n + i];
          b += w(static_cast<Eigen::Index>(i)) * raw[j * n + i];
        }
        before[j] = b;
        after[j] = a;
      }
      before_->write(first, before);
      after_->write(first, after);
      for (std::size_t j = 0; j < count; ++j) add_to_trace(first + j, before[j], after[j]);
    }
  }
  [[nodiscard]] const core::StepReader<double>& before() const { return *before_; }
  [[nodiscard]] const core::StepReader<double>& after() const { return *after_; }

 private:
  /// Slot s into the trace point of its stride; a whole stride ends a point (a last partial one
  /// is left out).
  void add_to_trace(std::size_t s, double before, double after) {
    if (std::isfinite(after)) sum_before_ += before, sum_after_ += after, ++count_;
    if ((s + 1) % stride_ != 0) return;
    const std::size_t first = s + 1 - stride_;
    t_.t_s.push_back(g_.time_s(first + stride_ / 2));
    t_.fused_before_dps.push_back(count_ ? sum_before_ / static_cast<double>(count_) : kNan);
    t_.fused_after_dps.push_back(count_ ? sum_after_ / static_cast<double>(count_) : kNan);
    for (std::size_t i = 0; i < t_.temp_c.size(); ++i) t_.temp_c[i].push_back(g_.temperature_c(first + stride_ / 2, static_cast<int>(i)));
    sum_before_ = sum_after_ = 0.0;
    count_ = 0;
  }
  const pipeline::SampleGrid& g_;
  ThermalSection& t_;
  std::size_t stride_;
  std::unique_ptr<core::StepTape<double>> before_, after_;
  double sum_before_ = 0.0, sum_after_ = 0.0;
  std::size_t count_ = 0;
};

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
  const core::DoubleTapes tapes = pipeline::bounded_tapes<double>(rq.memory_steps);
  ThermalTraces traces(g, t, tapes);
  traces.run(blue_weights_x(model));
  t.adev_before = core::overlapping_adev(traces.before(), g.dt_s(), core::TauGrid::kOctave, tapes);
  t.adev_after = core::overlapping_adev(traces.after(), g.dt_s(), core::TauGrid::kOctave, tapes);
  t.compensated_residual_dps = compensated_residual(g, t.fit);
  return t;
}

}  // namespace gyrofuse::reports::detail
