// The metric registry: one entry per metric, read from a ReportData.
#include "gyrofuse/reports/metrics.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>

#include "gyrofuse/reports/report_data.hpp"

namespace gyrofuse::reports {

namespace {

constexpr double kNan = std::numeric_limits<double>::quiet_NaN();

double value_or_nan(const std::optional<core::SlopeReading>& r) { return r ? r->value : kNan; }

/// The worst (largest) axis of a variant's Table 2 value; NaN when any axis lacks it.
template <typename Get>
double worst_axis(const ReportData& d, VariantId id, Get get) {
  double w = -INFINITY;
  for (int a = 0; a < d.input.axes; ++a) {
    const Table2Row* row = d.row(a, id);
    const double v = row ? get(row->stats) : kNan;
    if (!std::isfinite(v)) return kNan;
    w = std::max(w, v);
  }
  return std::isfinite(w) ? w : kNan;
}

/// Noise terms of the fused array are read on the BLUE output (an instantaneous combination
/// keeps the meaning of a sensor's Allan curve; a Kalman output is low-pass filtered).
std::optional<double> fused_arw(const ReportData& d) {
  return worst_axis(d, VariantId::kBlue, [](const ErrorStats& s) { return value_or_nan(s.noise.arw_deg_per_sqrt_h); });
}
std::optional<double> fused_bias_instability(const ReportData& d) {
  return worst_axis(d, VariantId::kBlue, [](const ErrorStats& s) { return value_or_nan(s.noise.bias_instability_deg_per_h); });
}
std::optional<double> fused_rrw(const ReportData& d) {
  return worst_axis(d, VariantId::kBlue, [](const ErrorStats& s) { return value_or_nan(s.noise.rrw_deg_per_h_per_sqrt_h); });
}
/// The precision is the reference kf-sequential's.
std::optional<double> fused_precision(const ReportData& d) {
  return worst_axis(d, VariantId::kKfSequential, [](const ErrorStats& s) { return s.sigma_dps; });
}
/// The median single gyro's 1-sigma, worst axis (axes without one are skipped).
std::optional<double> raw_precision(const ReportData& d) {
  double w = -INFINITY;
  for (const auto& rows : d.table2) {
    std::vector<double> sigma;
    for (const Table2Row& r : rows)
      if (r.kind == RowSource::kGyro) sigma.push_back(r.stats.sigma_dps);
    const double m = median_finite(sigma);
    if (std::isfinite(m)) w = std::max(w, m);
  }
  return std::isfinite(w) ? w : kNan;
}
std::optional<double> residual_rms(const ReportData& d) {
  return d.onboard && d.onboard->samples ? std::optional(d.onboard->rms_dps) : std::nullopt;
}
std::optional<double> residual_max(const ReportData& d) {
  return d.onboard && d.onboard->samples ? std::optional(d.onboard->max_dps) : std::nullopt;
}
std::optional<double> residual_p99(const ReportData& d) {
  return d.onboard && d.onboard->samples ? std::optional(d.onboard->p99_dps) : std::nullopt;
}
std::optional<double> crc_failure_rate(const ReportData& d) {
  return d.link ? std::optional(d.link->crc_failure_rate()) : std::nullopt;
}
std::optional<double> frames_missing(const ReportData& d) {
  return d.link ? std::optional(static_cast<double>(d.link->stats.frames_missing)) : std::nullopt;
}
std::optional<double> max_gap(const ReportData& d) { return d.input.max_gap_s; }
/// The thermal metrics need a fitted gyro (a capture whose temperatures span enough).
bool thermal_fitted(const ReportData& d) {
  return d.thermal && std::any_of(d.thermal->fit.gyro.begin(), d.thermal->fit.gyro.end(), [](const auto& g) { return g.fitted; });
}
std::optional<double> thermal_sensitivity(const ReportData& d) {
  return thermal_fitted(d) ? std::optional(d.thermal->fit.max_sensitivity_dps_per_c()) : std::nullopt;
}
std::optional<double> thermal_hysteresis(const ReportData& d) {
  return thermal_fitted(d) ? std::optional(d.thermal->fit.max_hysteresis_dps()) : std::nullopt;
}
std::optional<double> compensated_residual(const ReportData& d) {
  return thermal_fitted(d) && std::isfinite(d.thermal->compensated_residual_dps) ? std::optional(d.thermal->compensated_residual_dps)
                                                                                  : std::nullopt;
}

/// The largest |figure| over the determined chip axes of the calibration section; nullopt
/// without a fit or where no axis gives the figure.
template <typename Get>
std::optional<double> worst_chip_axis(const ReportData& d, Get get) {
  if (!d.calibration || !d.calibration->has_fit()) return std::nullopt;
  double worst = -1.0;
  for (const core::GyroCalibration& g : d.calibration->fit.gyro)
    for (const core::ChipAxisCalibration& c : g.axis)
      if (c.determined)
        for (double v : get(c))
          if (std::isfinite(v)) worst = std::max(worst, std::abs(v));
  return worst >= 0.0 ? std::optional(worst) : std::nullopt;
}
std::optional<double> scale_factor_error(const ReportData& d) {
  return worst_chip_axis(d, [](const core::ChipAxisCalibration& c) { return std::array{c.scale_factor_error_ppm}; });
}
std::optional<double> scale_factor_nonlinearity(const ReportData& d) {
  return worst_chip_axis(d, [](const core::ChipAxisCalibration& c) { return std::array{c.nonlinearity_ppm_fs}; });
}
std::optional<double> misalignment(const ReportData& d) {
  return worst_chip_axis(d, [](const core::ChipAxisCalibration& c) { return c.misalignment_mrad; });
}

constexpr MetricDef kMetrics[] = {
    {"fused_arw_deg_per_sqrt_h", "deg/sqrt(h)", "fused ARW (deg/sqrt(h))", "angle random walk of the BLUE output, worst axis",
     fused_arw},
    {"fused_bias_instability_deg_per_h", "deg/h", "fused bias instability (deg/h)",
     "bias instability of the BLUE output, worst axis (needs the Allan floor: hours of static data)", fused_bias_instability},
    {"residual_rms_dps", "deg/s", "on-board residual RMS (deg/s)", "RMS of on-board minus reference fusion, every axis",
     residual_rms},
    {"fused_rate_precision_dps", "deg/s", "fused rate precision 1 sigma (deg/s)",
     "1-sigma static error of the reference kf-sequential, worst axis", fused_precision},
    {"fused_rrw_deg_per_h_per_sqrt_h", "deg/h/sqrt(h)", "", "rate random walk of the BLUE output, worst axis", fused_rrw},
    {"raw_rate_precision_dps", "deg/s", "", "1-sigma static error of the median single gyro, worst axis", raw_precision},
    {"residual_max_dps", "deg/s", "", "largest |on-board minus reference fusion|", residual_max},
    {"residual_p99_dps", "deg/s", "", "99th percentile of |on-board minus reference fusion|", residual_p99},
    {"crc_failure_rate", "fraction", "", "CRC failures per frame that reached the check", crc_failure_rate},
    {"max_gap_s", "s", "", "longest stretch without samples", max_gap},
    {"frames_missing", "frames", "", "frames lost in sequence gaps", frames_missing},
    {"thermal_sensitivity_dps_per_c", "deg/s/degC", "thermal sensitivity (deg/s/degC)",
     "largest (max b - min b) / (T_max - T_min) of the fitted bias over a gyro axis's range", thermal_sensitivity},
    {"thermal_hysteresis_dps", "deg/s", "thermal hysteresis (deg/s)",
     "largest |rising minus falling| bias of the thermal fit, after its lag", thermal_hysteresis},
    {"compensated_residual_dps", "deg/s", "compensated thermal residual (deg/s)",
     "largest RMS over gyro axes of the compensated rest-window averages about their mean", compensated_residual},
    {"scale_factor_error_ppm", "ppm", "",
     "largest |scale-factor error| of a chip axis against its nominal board axis (rate transfer fit or the model's calibration)",
     scale_factor_error},
    {"scale_factor_nonlinearity_ppm", "ppm of full scale", "",
     "largest plateau deviation from a chip axis's fitted line, ppm of full-scale output (IEEE Std 1431)", scale_factor_nonlinearity},
    {"misalignment_mrad", "mrad", "", "largest tilt of a chip input axis towards another board axis",
     misalignment},
};

}  // namespace

std::span<const MetricDef> metric_registry() { return kMetrics; }

const MetricDef* find_metric(std::string_view id) {
  for (const MetricDef& m : kMetrics)
    if (m.id == id) return &m;
  return nullptr;
}

std::string metric_ids() {
  std::string out;
  for (const MetricDef& m : kMetrics) out += (out.empty() ? "" : ", ") + std::string(m.id);
  return out;
}

std::map<std::string, double> measure_metrics(const ReportData& d) {
  std::map<std::string, double> out;
  for (const MetricDef& m : kMetrics)
    if (const std::optional<double> v = m.read(d)) out.emplace(std::string(m.id), *v);
  return out;
}

}  // namespace gyrofuse::reports
