#include "gyrofuse/pipeline/calibrate_file.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <vector>

#include "gyrofuse/base/error.hpp"
#include "gyrofuse/core/identify.hpp"
#include "gyrofuse/core/simulator.hpp"
#include "gyrofuse/core/thermal.hpp"
#include "gyrofuse/formats/model_json.hpp"
#include "gyrofuse/pipeline/inputs.hpp"

namespace gyrofuse::pipeline {

namespace {

/// The rows of `table` within the truth's time span, and the truth interpolated linearly at each
/// of their times, [k * 3 + axis].
struct Aligned {
  std::size_t first = 0, rows = 0;
  std::vector<double> reference_dps;
};

Aligned align_truth(const GyroTable& table, const TruthTable& truth, const CalibrateRequest& rq) {
  if (truth.t_s.size() < 2) throw_bad_input(fmt::format("{}: a truth needs at least 2 rows", rq.truth.string()));
  const auto begin = std::lower_bound(table.t_s.begin(), table.t_s.end(), truth.t_s.front());
  const auto end = std::upper_bound(begin, table.t_s.end(), truth.t_s.back());
  if (end - begin < 2)
    throw_bad_input(fmt::format("{}: its times {:.3f}..{:.3f} s do not overlap those of {} ({:.3f}..{:.3f} s)", rq.truth.string(),
                                truth.t_s.front(), truth.t_s.back(), rq.input.string(), table.t_s.front(), table.t_s.back()));
  Aligned a{static_cast<std::size_t>(begin - table.t_s.begin()), static_cast<std::size_t>(end - begin), {}};
  a.reference_dps.reserve(a.rows * 3);
  std::size_t j = 1;
  for (auto it = begin; it != end; ++it) {
    while (j + 1 < truth.t_s.size() && truth.t_s[j] < *it) ++j;
    const double w = (*it - truth.t_s[j - 1]) / (truth.t_s[j] - truth.t_s[j - 1]);
    for (std::size_t axis = 0; axis < 3; ++axis)
      a.reference_dps.push_back((1.0 - w) * truth.rate_dps[(j - 1) * 3 + axis] + w * truth.rate_dps[j * 3 + axis]);
  }
  return a;
}

/// The reference of a table that turns about one board axis at a profile's rates, at every
/// sample time of `table` (the profile's t_s from the first sample; its last rate held).
TruthTable truth_from_profile(const GyroTable& table, const CalibrateRequest& rq) {
  core::MotionSegment profile;
  formats::read_turntable_csv(rq.table_profile, profile);
  TruthTable truth{table.t_s, std::vector<double>(table.samples() * 3, 0.0)};
  const std::vector<double>& ts = profile.table_t_s;
  const std::vector<double>& rate = profile.table_rate_dps;
  for (std::size_t k = 0; k < table.samples(); ++k) {
    const double t = table.t_s[k] - table.t_s.front();
    const auto hi = static_cast<std::size_t>(std::upper_bound(ts.begin(), ts.end(), t) - ts.begin());
    double r = rate.back();
    if (hi == 0) r = rate.front();
    else if (hi < ts.size()) r = rate[hi - 1] + (rate[hi] - rate[hi - 1]) * (t - ts[hi - 1]) / (ts[hi] - ts[hi - 1]);
    truth.rate_dps[k * 3 + static_cast<std::size_t>(rq.table_axis)] = r;
  }
  return truth;
}

/// The noise terms of the array identified from the rests, in the calibrated board frame.
core::BoardModel identified_model(const GyroTable& table, double period_s, const std::vector<core::Mounting>& mounting,
                                  const CalibrateRequest& rq) {
  core::IdentifyOptions options;
  options.mounting = mounting;
  try {
    return core::identify_model(table.gridded_axes(table.grid(period_s)), table.gyros, period_s, options).model;
  } catch (const Error& e) {
    rethrow_with_context(e, rq.input.string() + ": identifying the noise from the rests (pass --model)");
  }
}

/// The sense elements' temperatures over the aligned rows, [k * gyros + i]: the readings through
/// the base model's thermal lags (none: the readings); empty when INPUT has none.
std::vector<double> element_temperatures(const GyroTable& table, const Aligned& aligned, const std::optional<core::BoardModel>& base) {
  if (!table.has_temperature) return {};
  const std::size_t n = static_cast<std::size_t>(table.gyros);
  const std::vector<double> no_lag(n, 0.0);
  core::ThermalLag lag(base && !base->thermal.empty() ? std::span<const double>(base->thermal.lag_s) : std::span<const double>(no_lag),
                       table.period_s());
  std::vector<double> out;
  out.reserve(aligned.rows * n);
  for (std::size_t k = aligned.first; k < aligned.first + aligned.rows; ++k) {
    const std::span<const double> e = lag.step(std::span<const double>(table.temperature_c).subspan(k * n, n));
    out.insert(out.end(), e.begin(), e.end());
  }
  return out;
}

/// The fitted scale coefficients written into the model's thermal key, in the board frame of
/// the calibrated mounting (the chip axis's nominal board axis), beside any bias terms it has.
void add_scale_coefficients(const core::ArrayCalibration& cal, core::BoardModel& model) {
  if (!cal.scale_thermal_fitted) return;
  const std::size_t n = cal.gyro.size();
  core::ThermalModel& t = model.thermal;
  if (t.empty()) {
    t.reference_c = cal.reference_c;
    t.lag_s.assign(n, 0.0);
    for (auto& c : t.coeff) c.assign(n, {0.0, 0.0, 0.0});
  }
  for (auto& s : t.scale_ppm_per_c) s.assign(n, 0.0);
  for (std::size_t i = 0; i < n; ++i)
    for (const core::ChipAxisCalibration& c : cal.gyro[i].axis)
      if (std::isfinite(c.scale_ppm_per_c)) t.scale_ppm_per_c[static_cast<std::size_t>(c.board_axis)][i] = c.scale_ppm_per_c;
}

}  // namespace

CalibrateResult calibrate_input(const CalibrateRequest& rq) {
  const GyroTable table = load_gyro_input(rq.input, rq.csv);
  if (table.axes != 3) throw_bad_input(fmt::format("{}: calibrate needs 3 axes per gyro (g1_x,g1_y,g1_z,...)", rq.input.string()));
  const Aligned aligned = rq.turn_angle_deg || rq.relative ? Aligned{0, table.samples(), {}}
                          : !rq.table_profile.empty() ? align_truth(table, truth_from_profile(table, rq), rq)
                                                      : align_truth(table, formats::read_truth_csv(rq.truth), rq);
  std::optional<core::BoardModel> base;
  if (!rq.base_model.empty()) {
    base = formats::read_model(rq.base_model);
    if (base->gyro_count() != table.gyros)
      throw_bad_input(fmt::format("{}: describes {} gyros, {} has {}", rq.base_model.string(), base->gyro_count(), rq.input.string(), table.gyros));
  }
  const double period = table.period_s();
  const std::size_t width = table.row_width();
  const std::span<const double> samples(table.rate_dps.data() + aligned.first * width, aligned.rows * width);
  CalibrateResult out;
  try {
    const std::vector<core::Mounting> base_mounting = base ? base->mounting : std::vector<core::Mounting>{};
    if (rq.relative) {
      out.calibration = core::calibrate_relative(samples, table.gyros, period, base_mounting, rq.relative_options);
    } else if (rq.turn_angle_deg) {
      core::TurnOptions turns = rq.turns;
      turns.turn_angle_deg = *rq.turn_angle_deg;
      out.calibration = core::calibrate_turns(samples, table.gyros, period, base_mounting, turns);
    } else {
      core::RateTableOptions options = rq.options;
      if (base && !base->thermal.empty()) options.reference_c = base->thermal.reference_c;
      out.calibration = core::calibrate_rate_table(samples, table.gyros, period, aligned.reference_dps, base_mounting, options,
                                                   element_temperatures(table, aligned, base));
    }
  } catch (const Error& e) {
    rethrow_with_context(e, rq.input.string());
  }
  std::vector<core::Mounting> mounting;
  for (const core::GyroCalibration& g : out.calibration.gyro) mounting.push_back(g.mounting);
  out.model = base ? *base : identified_model(table, period, mounting, rq);
  out.model.mounting = mounting;
  add_scale_coefficients(out.calibration, out.model);
  out.noise_source = base ? rq.base_model.string() : "identified from the rests of " + rq.input.string();
  out.reference_overlap_s = table.t_s[aligned.first + aligned.rows - 1] - table.t_s[aligned.first];
  return out;
}

}  // namespace gyrofuse::pipeline
