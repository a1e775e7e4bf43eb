#pragma once
// The report's figures, built from plain arrays (docs/render.md).
#include <optional>
#include <string>
#include <vector>

#include "gyrofuse/render/figure.hpp"

namespace gyrofuse::render {

struct TimeSeriesInput {
  std::string axis_name;                   ///< "x", "y" or "z"
  std::vector<double> t_s;                 ///< sample times; NaN rates mark gaps
  std::vector<std::vector<double>> raw_dps;///< one series per gyro
  std::vector<double> mean_dps;
  std::vector<double> reference_dps;
  std::string reference_label = "reference kf-sequential";
  std::vector<double> onboard_t_s, onboard_dps;  ///< the board's 1 s fused output
  std::vector<double> truth_dps;           ///< empty when unknown
};
[[nodiscard]] Figure time_series_figure(const TimeSeriesInput& in);

/// On-board minus reference with the tolerance band; points outside it are marked.
[[nodiscard]] Figure residual_figure(const std::vector<double>& t_s, const std::vector<double>& residual_dps,
                                     double tolerance_dps, const std::string& axis_name);

struct AllanSeries {
  std::string label;
  std::vector<double> tau_s, adev_dps, ci_lo_dps, ci_hi_dps;
  Rgb color = palette::kBlack;
  bool emphasise = false;  ///< fused outputs: thick with whiskers; single gyros thin
};
/// IEEE 952 lines of the emphasised series: N (deg/sqrt(h)), B (deg/h), K (deg/h/sqrt(h)).
struct AllanFit {
  std::optional<double> arw_deg_per_sqrt_h, bias_instability_deg_per_h, rrw_deg_per_h_per_sqrt_h;
  std::optional<double> spec_arw_deg_per_sqrt_h, spec_bias_instability_deg_per_h;
  bool bias_instability_is_bound = false;  ///< B is only an upper bound (no flat region)
};
[[nodiscard]] Figure allan_figure(const std::vector<AllanSeries>& series, const AllanFit& fit, const std::string& title);

/// Histogram with the fitted normal density scaled to the counts.
[[nodiscard]] Figure histogram_figure(const std::vector<double>& values, const std::string& what, const std::string& unit,
                                      int bins = 60);

/// RMS error per method as % of the raw gyro RMS, static and dynamic side by side (paper Table 1).
struct MethodRms {
  std::string method;
  double static_pct_of_raw = 0.0;   ///< NaN when not measured
  double dynamic_pct_of_raw = 0.0;
};
[[nodiscard]] Figure comparison_figure(const std::vector<MethodRms>& rows);

/// The noise-lag frontier: static (x) against dynamic (y) error, both % of the raw gyro RMS,
/// log-log. One marker per method, a curve per swept method (its process noise over the
/// fitted value, one point per factor), and the BLUE as the reference point.
struct FrontierCurve {
  std::string label;
  std::vector<double> static_pct, dynamic_pct;
  Rgb color = palette::kBlue;
};
struct FrontierPoint {
  std::string label;
  double static_pct = 0.0, dynamic_pct = 0.0;
  Rgb color = palette::kBlack;
};
[[nodiscard]] Figure frontier_figure(const std::vector<FrontierCurve>& curves, const std::vector<FrontierPoint>& points);

/// Link health along the capture in bins of bin_width_s: good frames per second (the bin's mean,
/// and the fewest and most of its seconds as a band when a bin holds several), the most rejected
/// frames of a second, the bins with a sequence gap and link events (open, unplug, replug, ...)
/// at their receive times.
struct LinkHealthInput {
  double bin_width_s = 1.0;
  std::vector<double> t_s;  ///< each bin's middle, receive time
  std::vector<double> good_per_s, fewest_good_per_s, most_good_per_s, most_rejected_per_s;
  std::vector<double> gap_t_s;  ///< middles of the bins with a sequence gap
  std::vector<std::pair<double, std::string>> events;
};
[[nodiscard]] Figure link_health_figure(const LinkHealthInput& in);

/// Each chip's temperature reading against time.
[[nodiscard]] Figure temperature_figure(const std::vector<double>& t_s, const std::vector<std::vector<double>>& temp_c);

/// One board axis's bias against temperature: per gyro its binned rest averages as markers and
/// the fitted polynomial with its 2-sigma band.
struct ThermalBiasGyro {
  std::vector<double> temp_c, bias_dps;                       ///< binned points
  std::vector<double> fit_temp_c, fit_dps, fit_lo_dps, fit_hi_dps;
};
[[nodiscard]] Figure thermal_bias_figure(const std::vector<ThermalBiasGyro>& gyros, const std::string& axis_name);

/// The fused rate before and after the thermal compensation, against time.
[[nodiscard]] Figure compensation_figure(const std::vector<double>& t_s, const std::vector<double>& before_dps,
                                         const std::vector<double>& after_dps, const std::string& axis_name);

/// One gyro's plateau residuals on one board axis (the chip axis that nominally reads it): the
/// plateau's mean output less the fitted line, against the plateau's rate.
struct CalibrationResidualGyro {
  std::vector<double> rate_dps, residual_dps;  ///< in increasing rate
};
/// Each gyro's plateau residuals against input rate, one board axis: the nonlinearity and the
/// asymmetry as calibrate reads them (a straight line would be a scale-factor error).
[[nodiscard]] Figure calibration_residual_figure(const std::vector<CalibrationResidualGyro>& gyros, const std::string& axis_name);

}  // namespace gyrofuse::render
