// summary.json: the machine-readable view of a ReportData (docs/reports.md, "summary.json").
#include <fmt/format.h>

#include <cmath>

#include "gyrofuse/formats/calibration_json.hpp"
#include "gyrofuse/reports/metrics.hpp"
#include "gyrofuse/reports/report.hpp"

namespace gyrofuse::reports {

namespace {

using nlohmann::json;
constexpr const char* kAxisNames[3] = {"x", "y", "z"};

json metric(double value, std::string_view unit) {
  return {{"value", std::isfinite(value) ? json(value) : json(nullptr)}, {"unit", unit}};
}

double value_or_nan(const std::optional<core::SlopeReading>& r) { return r ? r->value : NAN; }

json input_json(const InputSummary& in) {
  json window = nullptr;
  if (std::isfinite(in.window_from_s))
    window = {{"from_s", in.window_from_s}, {"to_s", std::isfinite(in.window_to_s) ? json(in.window_to_s) : json(nullptr)}};
  return {{"path", in.path},
          {"window", window},
          {"sha256", in.sha256},
          {"samples", in.samples},
          {"gyros", in.gyros},
          {"axes", in.axes},
          {"duration", metric(in.duration_s(), "s")},
          {"gaps_samples", in.slots - in.samples},
          {"samples_off_grid", in.samples_off_grid},
          {"period", metric(in.dt_s, "s")},
          {"interval_mean", metric(in.interval_mean_s, "s")},
          {"interval_std", metric(in.interval_std_s, "s")},
          {"interval_max", metric(in.interval_max_s, "s")},
          {"interval_gaps", in.interval_gaps}};
}

json axis_model_json(const core::ArrayModel& m) {
  json j = {{"sigma_dps", m.sigma_dps},   {"q_bias_dps2", m.q_bias_dps2},
            {"rho_white", m.rho_white},   {"rho_bias", m.rho_bias},
            {"rate_ar_coeff", m.rate_ar_coeff}, {"q_rate_dps2", m.q_rate_dps2},
            {"p0_rate_dps2", m.p0_rate_dps2},   {"p0_bias_dps2", m.p0_bias_dps2}};
  if (m.coloured()) {
    j["ar_sigma_dps"] = m.ar_sigma_dps;
    j["ar_coeff"] = m.ar_coeff;
  }
  return j;
}

/// The model of each board axis, and each gyro's mounting by name ("+x+y+z", or "matrix").
json model_json(const core::BoardModel& m, const std::string& source) {
  json j = {{"source", source}, {"dt_s", m.dt_s()}};
  constexpr const char* kAxes[] = {"x", "y", "z"};
  for (int a = 0; a < core::kBoardAxes; ++a) j["axes"][kAxes[a]] = axis_model_json(m.axis[static_cast<size_t>(a)]);
  j["mounting"] = json::array();
  for (int i = 0; i < m.gyro_count(); ++i)
    j["mounting"].push_back(m.mounting.empty() ? "+x+y+z" : core::mounting_name(m.mounting[static_cast<size_t>(i)]));
  return j;
}

/// Per gyro: the signed permutation that maps its board-frame axes onto gyro 1's, with the
/// correlations that show it; `disagrees` when the motion determines one other than +x+y+z.
json mounting_checks_json(const std::vector<core::MountingCheck>& checks) {
  json out = json::array();
  for (const core::MountingCheck& m : checks)
    out.push_back({{"gyro", m.gyro + 1},
                   {"axes_against_gyro_1", core::mounting_name(m.detected)},
                   {"correlation", m.correlation},
                   {"determined", m.determined},
                   {"disagrees", m.determined && m.detected != core::Mounting::Identity()}});
  return out;
}

json blue_bounds_json(const std::vector<double>& bound_dps) {
  json out = json::object();
  constexpr const char* kAxes[] = {"x", "y", "z"};
  for (std::size_t a = 0; a < bound_dps.size(); ++a) out[kAxes[a]] = metric(bound_dps[a], "deg/s");
  return out;
}

json onboard_json(const std::optional<OnboardComparison>& o) {
  if (!o) return nullptr;
  if (!o->note.empty()) return {{"reference", o->reference}, {"samples", 0}, {"note", o->note}};
  return {{"reference", o->reference},
          {"samples", o->samples},
          {"rms", metric(o->rms_dps, "deg/s")},
          {"max", metric(o->max_dps, "deg/s")},
          {"p99", metric(o->p99_dps, "deg/s")},
          {"link_losses", o->losses},
          {"time_left_out", metric(o->time_left_out_s, "s")}};
}

json link_json(const LinkHealth& l) {
  const link::LinkStats& s = l.stats;
  return {{"start_utc", l.start_utc},
          {"bytes_total", s.bytes_total},
          {"frames_good", s.frames_good},
          {"frames_rejected_crc", s.frames_rejected_crc},
          {"frames_rejected_header", s.frames_rejected_header},
          {"frames_rejected_length", s.frames_rejected_length},
          {"sequence_gaps", s.sequence_gaps},
          {"frames_missing", s.frames_missing},
          {"unplugs", l.unplugs},
          {"crc_failure_rate", metric(l.crc_failure_rate(), "fraction")}};
}

std::string_view unit_of(const std::string& id) {
  const MetricDef* m = find_metric(id);
  return m ? m->unit : std::string_view();
}

void add_spec_and_verdict(json& summary, const ReportData& d) {
  if (!d.spec) {
    summary["spec"] = nullptr;
    summary["verdict"] = {{"result", "NO SPEC"}, {"reasons", json::array({"no spec was given, so no limits were checked"})}};
    return;
  }
  json limits = json::array();
  for (const Limit& l : d.spec->limits)
    limits.push_back({{"metric", l.metric}, {"min", l.min ? json(*l.min) : json(nullptr)}, {"max", l.max ? json(*l.max) : json(nullptr)},
                      {"unit", unit_of(l.metric)}, {"line", l.line}});
  summary["spec"] = {{"path", d.spec->path.string()}, {"name", d.spec->name}, {"limits", limits}};
  json reasons = json::array(), checks = json::array();
  for (const Check& c : d.verdict->checks) {
    if (!c.pass) reasons.push_back(c.text);
    json check = {{"metric", c.limit.metric}, {"pass", c.pass}, {"value", metric(c.value, c.unit)},
                  {"limit", {{"min", c.limit.min ? json(*c.limit.min) : json(nullptr)},
                             {"max", c.limit.max ? json(*c.limit.max) : json(nullptr)}, {"line", c.limit.line}}},
                  {"margin", std::isfinite(c.margin) ? json(c.margin) : json(nullptr)}, {"text", c.text}};
    if (!c.judged) check["judged"] = false;
    checks.push_back(std::move(check));
  }
  if (reasons.empty())
    reasons.push_back(d.verdict->not_judged() == 0
                          ? std::string("every limit holds")
                          : fmt::format("every limit checked holds; {} out of reach of this capture not checked", d.verdict->not_judged()));
  summary["verdict"] = {{"result", d.verdict->pass ? "PASS" : "FAIL"}, {"reasons", reasons}, {"checks", checks}};
}

/// Without a truth: per axis, the static segments found and the seconds they give.
json static_segments_json(const ReportData& d) {
  if (d.has_truth) return nullptr;
  json out = json::array();
  for (std::size_t a = 0; a < d.references.size(); ++a)
    out.push_back({{"axis", kAxisNames[a]}, {"segments", d.references[a].segments},
                   {"static", metric(static_cast<double>(d.references[a].static_slots()) * d.input.dt_s, "s")}});
  return out;
}

json methods_json(const ReportData& d) {
  json methods = json::array();
  const MethodOutcome& mean = d.method(VariantId::kMean);
  for (const MethodOutcome& o : d.methods) {
    if (!o.ran) continue;
    methods.push_back({{"method", variant(o.id).name},
                       {"complexity", variant(o.id).complexity},
                       {"time_per_step_ns", metric(o.ns_per_step, "ns")},
                       {"static_rms_error", metric(o.static_rms_dps, "deg/s")},
                       {"dynamic_rms_error", metric(o.dynamic_rms_dps, "deg/s")},
                       {"static_pct_of_raw", metric(100.0 * o.static_rms_dps / d.raw_static_rms_dps, "%")},
                       {"dynamic_pct_of_raw", metric(100.0 * o.dynamic_rms_dps / d.raw_dynamic_rms_dps, "%")},
                       {"static_pct_of_mean", metric(100.0 * o.static_rms_dps / mean.static_rms_dps, "%")},
                       {"dynamic_pct_of_mean", metric(100.0 * o.dynamic_rms_dps / mean.dynamic_rms_dps, "%")}});
  }
  return methods;
}

json fit_json(const core::ProcessNoiseFit& f, const char* unit) {
  return {{"value", metric(f.value, unit)}, {"ln_sigma", f.ln_sigma}, {"log_likelihood", f.log_likelihood}, {"at_bound", f.at_bound}};
}

json rate_fits_json(const ReportData& d) {
  json out = json::array();
  const RateModelFits& f = d.rate_fits;
  for (std::size_t a = 0; a < std::max(f.jerk.size(), f.rate_walk.size()); ++a) {
    json axis = {{"axis", kAxisNames[a]}};
    if (a < f.jerk.size()) {
      axis["jerk_psd"] = fit_json(f.jerk[a].single, "deg^2/s^5");
      axis["adaptive_floor"] = metric(f.jerk[a].floor_deg2_per_s5, "deg^2/s^5");
      axis["manoeuvre_fraction"] = metric(f.jerk[a].manoeuvre_fraction, "fraction");
    }
    if (a < f.rate_walk.size()) axis["q_rate"] = fit_json(f.rate_walk[a], "deg^2/s^2 per step");
    out.push_back(axis);
  }
  return out;
}

json frontier_json(const Frontier& f) {
  auto sweep = [](const std::vector<Frontier::Point>& points) {
    json out = json::array();
    for (const Frontier::Point& p : points)
      out.push_back({{"factor", p.factor}, {"static_pct_of_raw", metric(p.static_pct, "%")}, {"dynamic_pct_of_raw", metric(p.dynamic_pct, "%")}});
    return out;
  };
  json out = {{"kf_sequential", sweep(f.kf_sequential)}, {"smoother_fixed", sweep(f.smoother_fixed)}};
  if (!f.note.empty()) out["note"] = f.note;
  return out;
}

json methods_not_run_json(const ReportData& d) {
  json out = json::array();
  for (const MethodOutcome& o : d.methods)
    if (!o.not_run.empty()) out.push_back({{"method", variant(o.id).name}, {"reason", o.not_run}});
  return out;
}

json table2_json(const ReportData& d) {
  json table2 = json::array();
  for (std::size_t a = 0; a < d.table2.size(); ++a)
    for (const Table2Row& r : d.table2[a]) {
      const core::NoiseReadings& n = r.stats.noise;
      table2.push_back({{"axis", kAxisNames[a]},
                        {"source", r.source},
                        {"bias", metric(r.stats.bias_dps, "deg/s")},
                        {"rate_precision_1sigma", metric(r.stats.sigma_dps, "deg/s")},
                        {"bias_instability", metric(value_or_nan(n.bias_instability_deg_per_h), "deg/h")},
                        {"bias_instability_upper_bound", n.bias_instability_deg_per_h && n.bias_instability_deg_per_h->upper_bound},
                        {"arw", metric(value_or_nan(n.arw_deg_per_sqrt_h), "deg/sqrt(h)")},
                        {"rrw", metric(value_or_nan(n.rrw_deg_per_h_per_sqrt_h), "deg/h/sqrt(h)")},
                        {"precision_improvement_vs_median_gyro", metric(r.precision_gain, "x")},
                        {"bias_instability_improvement_vs_median_gyro", metric(r.bias_instability_gain, "x")},
                        {"arw_improvement_vs_median_gyro", metric(r.arw_gain, "x")}});
    }
  return table2;
}

}  // namespace

/// The thermal section: the fit per gyro and axis and where the compensation came from.
json thermal_json(const ThermalSection& t) {
  json gyros = json::array();
  for (const core::ThermalGyroFit& g : t.fit.gyro) {
    json e = {{"fitted", g.fitted}, {"lag_s", g.lag_s}, {"range_c", {g.min_c, g.max_c}}, {"windows", g.windows.size()}};
    for (std::size_t a = 0; a < 3 && g.fitted; ++a) {
      const core::ThermalChannelFit& c = g.axis[a];
      e[std::string(1, "xyz"[a])] = {{"degree", c.degree},
                                     {"coeff_dps_per_c_k", c.coeff},
                                     {"c1_1sigma_dps_per_c", c.coeff_1sigma(1)},
                                     {"sensitivity", metric(c.sensitivity_dps_per_c, "deg/s/degC")},
                                     {"hysteresis", metric(c.hysteresis_dps, "deg/s")},
                                     {"hysteresis_1sigma", metric(c.hysteresis_1sigma_dps, "deg/s")},
                                     {"raw_rms", metric(c.raw_rms_dps, "deg/s")},
                                     {"residual_rms", metric(c.residual_rms_dps, "deg/s")}};
    }
    gyros.push_back(std::move(e));
  }
  return {{"compensation", t.compensation_source},
          {"reference_c", t.fit.model.reference_c},
          {"window", metric(t.fit.window_s, "s")},
          {"compensated_residual", metric(t.compensated_residual_dps, "deg/s")},
          {"gyros", gyros},
          {"warnings", t.fit.warnings}};
}

/// The calibration section: calibrate's own `calibration` key (docs/model-json.md), with where it
/// came from and why the capture's truth was not fitted.
json calibration_summary_json(const CalibrationSection& c) {
  json out = c.has_fit() ? formats::calibration_json(c.fit) : json::object();
  out["fitted"] = c.has_fit();
  out["disagreement_in_motion"] = {{"nominal_mounting", metric(c.disagreement_nominal_dps, "deg/s")},
                                   {"model_mounting", metric(c.disagreement_calibrated_dps, "deg/s")},
                                   {"at_rest", metric(c.disagreement_at_rest_dps, "deg/s")}};
  if (!c.source.empty()) out["source"] = c.source;
  if (!c.note.empty()) out["note"] = c.note;
  return out;
}

json summary_json(const ReportData& d) {
  json summary;
  summary["tool"] = {{"name", "gyrofuse"}, {"version", d.tool_version}};
  summary["input"] = input_json(d.input);
  summary["model"] = model_json(d.model, d.model_source);
  summary["mounting_checks"] = mounting_checks_json(d.mounting_checks);
  summary["error_reference"] = d.has_truth ? "truth" : "static segments";
  summary["static_segments"] = static_segments_json(d);
  if (d.has_truth) summary["truth_source"] = d.truth_source;
  summary["onboard_vs_reference"] = onboard_json(d.onboard);
  if (d.board)
    summary["board"] = {{"serial", d.board->serial}, {"firmware", d.board->firmware}, {"gyro_part", d.board->gyro_part},
                        {"onboard_arith", d.board->float32 ? "float32" : "double"}};
  if (d.link) summary["link"] = link_json(*d.link);
  if (d.thermal) summary["thermal"] = thermal_json(*d.thermal);
  if (d.calibration) summary["calibration"] = calibration_summary_json(*d.calibration);
  json metrics = json::object();
  for (const auto& [id, value] : d.metrics) metrics[id] = metric(value, unit_of(id));
  summary["metrics"] = metrics;
  add_spec_and_verdict(summary, d);
  summary["raw_rms_error"] = {{"static", metric(d.raw_static_rms_dps, "deg/s")}, {"dynamic", metric(d.raw_dynamic_rms_dps, "deg/s")}};
  summary["static_duration"] = metric(d.static_s, "s");
  summary["methods"] = methods_json(d);
  summary["methods_not_run"] = methods_not_run_json(d);
  if (const auto best = best_ground_reference(d))
    summary["best_ground_reference"] = {{"method", variant(best->id).name}, {"worst_pct_of_raw", metric(best->worst_pct_of_raw, "%")}};
  summary["rate_model_fits"] = rate_fits_json(d);
  summary["frontier"] = frontier_json(d.frontier);
  summary["table2"] = table2_json(d);
  summary["theory"] = {{"rho_white_estimated", d.theory.rho_white_estimated},
                       {"blue_bound_sigma_improvement", metric(d.theory.blue_bound_ratio, "x")},
                       {"median_gyro_sigma", metric(d.theory.median_gyro_sigma_dps, "deg/s")},
                       {"blue_bound_per_axis", blue_bounds_json(d.theory.blue_bound_dps)},
                       {"blue_bound_1s_mean_per_axis", blue_bounds_json(d.theory.blue_bound_1s_mean_dps)}};
  return summary;
}

}  // namespace gyrofuse::reports
