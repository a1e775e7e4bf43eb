// index.html: the view of a ReportData for people (docs/reports.md, "index.html").
#include <fmt/format.h>

#include <cmath>

#include "gyrofuse/reports/html.hpp"
#include "gyrofuse/reports/report.hpp"

namespace gyrofuse::reports {

namespace {

constexpr const char* kAxisNames[3] = {"x", "y", "z"};

std::string num(double v, int digits = 4) {
  if (!std::isfinite(v)) return "&ndash;";
  return fmt::format("{:.{}g}", v, digits);
}

double value_or_nan(const std::optional<core::SlopeReading>& r) { return r ? r->value : NAN; }

constexpr const char* kStyle =
    "<style>body{font-family:sans-serif;margin:2em;max-width:1700px;color:#222}table{border-collapse:collapse;"
    "margin:1em 0}td,th{border:1px solid #bbb;padding:3px 8px;text-align:right}th{background:#eee}td:first-child,"
    "th:first-child{text-align:left}.verdict{font-size:1.4em;font-weight:bold;padding:.4em;display:inline-block}"
    ".NOSPEC{background:#eee}.PASS{background:#c8f0c8}.FAIL{background:#f6c6c6}figure{margin:1em 0}img{max-width:100%;"
    "border:1px solid #ddd}figcaption{color:#444}</style>";

std::string header(const ReportData& d) {
  const InputSummary& in = d.input;
  std::string h = "<h1>gyrofuse report</h1>\n<p>Input <code>" + html_escape(in.path) + "</code>, SHA-256 <code>" +
                  html_escape(in.sha256) + "</code><br>" +
                  fmt::format("{} gyros &times; {} axes, {} samples at {} Hz, duration {:.1f} s, {} missing samples", in.gyros,
                              in.axes, in.samples, num(1.0 / d.model.dt_s()), in.duration_s(), in.slots - in.samples);
  if (std::isfinite(in.window_from_s))
    h += fmt::format("<br>Window: from {} s to {} after the input's start (--from/--to); the link health is the window's",
                     num(in.window_from_s), std::isfinite(in.window_to_s) ? num(in.window_to_s) + " s" : std::string("what had been written"));
  if (std::isfinite(in.interval_mean_s))
    h += fmt::format("<br>Clock: fused on the median period {} ms; intervals as they arrived: mean {} ms, 1&sigma; {} ms, "
                     "largest {} ms, {} gap(s) over 1.5 periods",
                     num(1e3 * in.dt_s), num(1e3 * in.interval_mean_s), num(1e3 * in.interval_std_s), num(1e3 * in.interval_max_s),
                     in.interval_gaps);
  if (d.board)
    h += "<br>Board: serial <b>" + html_escape(d.board->serial) + "</b>, firmware " + html_escape(d.board->firmware) + ", gyros " +
         html_escape(d.board->gyro_part);
  if (d.link) {
    const link::LinkStats& s = d.link->stats;
    h += fmt::format("<br>Capture started {} UTC. Link: {} good frames, {} CRC failures, {} sequence gaps ({} frames missing), "
                     "{} unplugs, {} bytes",
                     html_escape(d.link->start_utc), s.frames_good, s.frames_rejected_crc, s.sequence_gaps, s.frames_missing,
                     d.link->unplugs, s.bytes_total);
  }
  h += "<br>Model: " + html_escape(d.model_source) + "<br>Errors against: " +
       html_escape(error_reference_text(d.references, d.has_truth, d.input.dt_s) + (d.truth_source.empty() ? "" : " (" + d.truth_source + ")")) +
       "<br>gyrofuse " + html_escape(d.tool_version) + "</p>\n";
  return h;
}

std::string verdict(const ReportData& d) {
  if (!d.verdict) return "<p class=\"verdict NOSPEC\">Verdict: NO SPEC</p><p>No spec was given, so no limits were checked.</p>\n";
  const char* result = d.verdict->pass ? "PASS" : "FAIL";
  std::string h = fmt::format("<p class=\"verdict {0}\">Verdict: {0}</p><p>Spec {1} ({2})</p>\n<table><tr><th>check</th><th>result</th></tr>\n",
                              result, html_escape(d.spec->name), html_escape(d.spec->path.string()));
  for (const Check& c : d.verdict->checks)
    h += fmt::format("<tr><td>{}</td><td>{}</td></tr>\n", html_escape(c.text), !c.judged ? "not checked" : c.pass ? "pass" : "<b>FAIL</b>");
  return h + "</table>\n";
}

std::string methods_table(const ReportData& d) {
  std::string h =
      "<h2>Methods (the paper's Table 1, for this data)</h2>\n<table><tr><th>method</th><th>complexity</th><th>time per step (ns)</th>"
      "<th>static RMS error (deg/s)</th><th>dynamic RMS error (deg/s)</th><th>static % of raw</th><th>dynamic % of raw</th>"
      "<th>static % of mean</th><th>dynamic % of mean</th></tr>\n";
  h += fmt::format("<tr><td>raw gyros</td><td></td><td></td><td>{}</td><td>{}</td><td>100</td><td>100</td><td></td><td></td></tr>\n",
                   num(d.raw_static_rms_dps), num(d.raw_dynamic_rms_dps));
  const MethodOutcome& mean = d.method(VariantId::kMean);
  for (const MethodOutcome& o : d.methods) {
    if (!o.ran) continue;
    const Variant& v = variant(o.id);
    h += fmt::format("<tr><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>\n",
                     html_escape(std::string(v.name)), html_escape(std::string(v.complexity)), num(o.ns_per_step, 3),
                     num(o.static_rms_dps), num(o.dynamic_rms_dps), num(100.0 * o.static_rms_dps / d.raw_static_rms_dps, 3),
                     num(100.0 * o.dynamic_rms_dps / d.raw_dynamic_rms_dps, 3), num(100.0 * o.static_rms_dps / mean.static_rms_dps, 3),
                     num(100.0 * o.dynamic_rms_dps / mean.dynamic_rms_dps, 3));
  }
  h += "</table>\n";
  if (const auto best = best_ground_reference(d))
    h += fmt::format("<p class=\"best\">Best ground reference for this capture: <b>{}</b> (its worse class, static or "
                     "dynamic, is {} % of raw).</p>\n",
                     html_escape(std::string(variant(best->id).name)), num(best->worst_pct_of_raw, 3));
  for (const MethodOutcome& o : d.methods)
    if (!o.not_run.empty()) h += "<p>Not run: " + html_escape(std::string(variant(o.id).name)) + ": " + html_escape(o.not_run) + "</p>\n";
  h += fmt::format("<p>Estimated white-noise correlation &rho; = {:.3f}; the BLUE bound on the precision gain over one gyro is "
                   "&radic;(N / (1 + (N&minus;1)&rho;)) = {:.2f}&times;.</p>\n",
                   d.theory.rho_white_estimated, d.theory.blue_bound_ratio);
  if (!d.theory.blue_bound_dps.empty()) {
    h += "<p>The model's BLUE bound, 1&sigma; at the sample rate (deg/s):";
    for (std::size_t a = 0; a < d.theory.blue_bound_dps.size(); ++a)
      h += fmt::format(" {} {}{}", kAxisNames[a], num(d.theory.blue_bound_dps[a]), a + 1 < d.theory.blue_bound_dps.size() ? "," : ";");
    h += " 1&sigma; of its 1 s means (deg/s):";
    for (std::size_t a = 0; a < d.theory.blue_bound_1s_mean_dps.size(); ++a)
      h += fmt::format(" {} {}{}", kAxisNames[a], num(d.theory.blue_bound_1s_mean_dps[a]),
                       a + 1 < d.theory.blue_bound_1s_mean_dps.size() ? "," : ".");
    h += "</p>\n";
  }
  return h;
}

/// The rate models fitted to this capture, per axis, with their 1-sigma (docs/fusion.md).
std::string rate_fits(const ReportData& d) {
  const RateModelFits& f = d.rate_fits;
  if (f.jerk.empty() && f.rate_walk.empty()) return "";
  std::string h = "<h2>Rate models fitted to this capture</h2>\n<table><tr><th>axis</th><th>jerk PSD (deg&sup2;/s&#8309;)</th>"
                  "<th>1&sigma; (&times;/&divide;)</th><th>adaptive floor (deg&sup2;/s&#8309;)</th><th>steps in manoeuvre (%)</th>"
                  "<th>q_rate fitted (deg&sup2;/s&sup2; per step)</th><th>1&sigma; (&times;/&divide;)</th><th>q_rate of the model (deg&sup2;/s&sup2; per step)</th></tr>\n";
  for (std::size_t a = 0; a < std::max(f.jerk.size(), f.rate_walk.size()); ++a) {
    const bool j = a < f.jerk.size(), r = a < f.rate_walk.size();
    h += fmt::format("<tr><td>{}</td><td>{}{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}{}</td><td>{}</td><td>{}</td></tr>\n", kAxisNames[a],
                     j ? num(f.jerk[a].single.value) : "", j && f.jerk[a].single.at_bound ? " (at the search bound)" : "",
                     j ? num(std::exp(f.jerk[a].single.ln_sigma), 3) : "", j ? num(f.jerk[a].floor_deg2_per_s5) : "",
                     j ? num(100.0 * f.jerk[a].manoeuvre_fraction, 3) : "", r ? num(f.rate_walk[a].value) : "",
                     r && f.rate_walk[a].at_bound ? " (at the search bound)" : "", r ? num(std::exp(f.rate_walk[a].ln_sigma), 3) : "",
                     num(d.model.axis[a].q_rate_dps2));
  }
  h += "</table>\n<p>Maximum likelihood of the innovations of the BLUE series. The smoother starts from the fitted jerk PSD "
       "and refits it at every step; kf-sequential fitted runs the board's filter with the fitted q_rate, which is what "
       "the best causal filter of the board's form would do on this capture.</p>\n";
  if (!d.frontier.note.empty()) h += "<p>No noise-lag frontier: " + html_escape(d.frontier.note) + ".</p>\n";
  return h;
}

std::string table2(const ReportData& d, std::size_t axis) {
  std::string h = fmt::format("<h2>Noise terms, axis {} (the paper's Table 2, for this board)</h2>\n", kAxisNames[axis]);
  if (d.references[axis].static_slots() < 3)
    h += d.has_truth ? "<p>No static segment on this axis (the truth never stays constant for 10 s), so the noise terms "
                       "cannot be read; see the methods table for the dynamic errors.</p>\n"
                     : "<p>No static segment on this axis (the board never rests for 10 s after settling), so the noise "
                       "terms cannot be read; a truth file (--truth) would give the errors in motion.</p>\n";
  h += "<table><tr><th>source</th><th>bias (deg/s)</th><th>rate precision 1&sigma; (deg/s)</th><th>bias instability (deg/h)</th>"
       "<th>ARW (deg/&radic;h)</th><th>RRW (deg/h/&radic;h)</th><th>precision gain (&times;)</th><th>bias-instability gain (&times;)</th></tr>\n";
  for (const Table2Row& r : d.table2[axis]) {
    const core::NoiseReadings& n = r.stats.noise;
    const bool bound = n.bias_instability_deg_per_h && n.bias_instability_deg_per_h->upper_bound;
    h += fmt::format("<tr><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>\n",
                     html_escape(r.source), num(r.stats.bias_dps), num(r.stats.sigma_dps),
                     (bound ? "&le; " : "") + num(value_or_nan(n.bias_instability_deg_per_h)), num(value_or_nan(n.arw_deg_per_sqrt_h)),
                     num(value_or_nan(n.rrw_deg_per_h_per_sqrt_h)), num(r.precision_gain, 3), num(r.bias_instability_gain, 3));
  }
  return h + "</table>\n";
}

std::string onboard(const ReportData& d) {
  std::string h;
  if (d.has_onboard_stream)
    h += "<p>The on-board row is the board's own fused output, sent once per frame: its bias and 1&sigma; are "
         "comparable with the other rows; it has no Allan terms, since samples once per frame of a filtered output "
         "alias its noise.</p>\n";
  if (!d.onboard) return h;
  if (!d.onboard->note.empty())
    return h + fmt::format("<h2>On-board against reference</h2>\n<p>Reference: {}. {}.</p>\n", html_escape(d.onboard->reference),
                           html_escape(d.onboard->note));
  const OnboardComparison& o = *d.onboard;
  const std::string losses =
      o.losses == 0 ? std::string()
                    : fmt::format(" The link lost frames {} times: the firmware filtered samples the reference never received, so "
                                  "after each loss the outputs are left out until the two filters agree again ({:.1f} s in all).",
                                  o.losses, o.time_left_out_s);
  return h + fmt::format("<h2>On-board against reference</h2>\n<p>Reference: {}. Over {} board outputs: residual RMS {} deg/s, "
                         "99th percentile {} deg/s, maximum {} deg/s.{}</p>\n",
                         html_escape(o.reference), o.samples, num(o.rms_dps, 3), num(o.p99_dps, 3), num(o.max_dps, 3), losses);
}

/// Each gyro's mounting as the model gives it and as its motion reads against gyro 1's, with a
/// warning naming the gyros that disagree.
std::string mounting(const ReportData& d) {
  if (d.mounting_checks.empty()) return "";
  std::string h = "<h2>Mounting</h2>\n<table><tr><th>gyro</th><th>model mounting</th><th>axes against gyro 1</th>"
                  "<th>correlation x</th><th>correlation y</th><th>correlation z</th></tr>\n";
  std::string disagree;
  for (const core::MountingCheck& m : d.mounting_checks) {
    const auto i = static_cast<std::size_t>(m.gyro);
    const std::string given = d.model.mounting.empty() ? "+x+y+z" : core::mounting_name(d.model.mounting[i]);
    const bool odd = m.determined && m.detected != core::Mounting::Identity();
    if (odd) disagree += (disagree.empty() ? "" : ", ") + std::to_string(m.gyro + 1);
    h += fmt::format("<tr><td>{}</td><td>{}</td><td>{}{}</td><td>{}</td><td>{}</td><td>{}</td></tr>\n", m.gyro + 1, given,
                     odd ? "<b>" + core::mounting_name(m.detected) + "</b>" : core::mounting_name(m.detected),
                     m.determined ? "" : " (not determined: too little motion)", num(m.correlation[0], 3), num(m.correlation[1], 3),
                     num(m.correlation[2], 3));
  }
  h += "</table>\n";
  if (!disagree.empty())
    h += "<p class=\"warning\"><b>Warning:</b> gyro(s) " + disagree +
         " move otherwise than gyro 1 in the model's board frame (the bold permutation maps their axes onto gyro 1's, "
         "correlations in the table); the fusion averages them as if aligned. Give their mounting in model.json, or run "
         "<code>gyrofuse identify --detect-mounting</code>.</p>\n";
  return h;
}

}  // namespace

/// The thermal fit per gyro: sensitivity, hysteresis and residual of its worst axis, and warnings.
std::string thermal(const ReportData& d) {
  if (!d.thermal) return "";
  const ThermalSection& t = *d.thermal;
  std::string html = fmt::format("<h2>Temperature</h2>\n<p>Bias against each chip's temperature, fitted on {:.0f} s averages of "
                                 "the rests (docs/thermal.md); every method fused the readings with {} subtracted.</p>\n"
                                 "<table><tr><th>gyro</th><th>range (degC)</th><th>lag (s)</th><th>degree x/y/z</th>"
                                 "<th>sensitivity, worst axis (deg/s/degC)</th><th>hysteresis, worst axis (deg/s)</th>"
                                 "<th>residual, worst axis (deg/s)</th></tr>\n",
                                 t.fit.window_s, html_escape(t.compensation_source));
  for (std::size_t i = 0; i < t.fit.gyro.size(); ++i) {
    const core::ThermalGyroFit& g = t.fit.gyro[i];
    if (!g.fitted) {
      html += fmt::format("<tr><td>{}</td><td>{:.1f} .. {:.1f}</td><td colspan=\"5\">not fitted</td></tr>\n", i + 1, g.min_c, g.max_c);
      continue;
    }
    double sens = 0.0, hyst = 0.0, resid = 0.0;
    for (const auto& c : g.axis) {
      sens = std::max(sens, c.sensitivity_dps_per_c);
      hyst = std::max(hyst, std::abs(c.hysteresis_dps));
      resid = std::max(resid, c.residual_rms_dps);
    }
    html += fmt::format("<tr><td>{}</td><td>{:.1f} .. {:.1f}</td><td>{:.0f}</td><td>{}/{}/{}</td><td>{:.4g}</td><td>{:.3g}</td>"
                        "<td>{:.3g}</td></tr>\n",
                        i + 1, g.min_c, g.max_c, g.lag_s, g.axis[0].degree, g.axis[1].degree, g.axis[2].degree, sens, hyst, resid);
  }
  html += "</table>\n";
  for (const std::string& w : t.fit.warnings) html += "<p class=\"warning\"><b>Warning:</b> " + html_escape(w) + "</p>\n";
  return html;
}

namespace {

/// A figure with its 1 sigma, or "not determined".
std::string with_sigma(double value, double sigma, int digits) {
  if (!std::isfinite(value)) return "not determined";
  return fmt::format("{:.{}f} &plusmn; {:.{}f}", value, digits, sigma, digits);
}

std::string calibration_row(std::size_t gyro, std::size_t chip_axis, const core::ChipAxisCalibration& c) {
  constexpr const char* kAxis[] = {"x", "y", "z"};
  std::string tilt;
  for (std::size_t s = 0; s < 2; ++s)
    tilt += fmt::format("<td>{}: {}</td>", kAxis[c.misalignment_towards[s]],
                        with_sigma(c.misalignment_mrad[s], c.misalignment_1sigma_mrad[s], 3));
  if (!c.determined) tilt = "<td colspan=\"2\">not determined</td>";
  const auto or_dash = [](double v) { return std::isfinite(v) ? fmt::format("{:.0f}", v) : std::string("&ndash;"); };
  return fmt::format("<tr><td>{}</td><td>{}</td><td>{}{}</td><td>{}</td>{}<td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>\n",
                     gyro + 1, kAxis[chip_axis], c.sign < 0 ? "-" : "+", kAxis[c.board_axis],
                     c.determined ? with_sigma(c.scale_factor_error_ppm, c.scale_factor_error_1sigma_ppm, 0) : "not determined", tilt,
                     or_dash(c.nonlinearity_ppm_fs),
                     std::isfinite(c.asymmetry_ppm) ? with_sigma(c.asymmetry_ppm, c.asymmetry_1sigma_ppm, 0) : "&ndash;",
                     std::isfinite(c.scale_ppm_per_c) ? with_sigma(c.scale_ppm_per_c, c.scale_ppm_per_c_1sigma, 1) : "&ndash;",
                     with_sigma(c.bias_dps, c.bias_1sigma_dps, 4));
}

/// Each chip axis's rate transfer: scale-factor error, misalignment, nonlinearity, asymmetry and
/// bias with their 1 sigma (docs/calibration.md).
std::string calibration(const ReportData& d) {
  if (!d.calibration) return "";
  const CalibrationSection& c = *d.calibration;
  std::string html = "<h2>Calibration</h2>\n";
  if (!c.note.empty()) html += "<p>" + html_escape(c.note) + ".</p>\n";
  if (!c.has_fit()) return html;
  html += fmt::format("<p>The gyros' rate transfer from {} (docs/calibration.md): {} rests, {} moving segments, {} plateaus; "
                      "full scale {:g} deg/s.</p>\n<table><tr><th>gyro</th><th>chip axis</th><th>board axis</th>"
                      "<th>scale-factor error (ppm)</th><th colspan=\"2\">misalignment towards (mrad)</th>"
                      "<th>nonlinearity (ppm FS)</th><th>asymmetry (ppm)</th><th>scale against temperature (ppm/degC)</th>"
                      "<th>bias (deg/s)</th></tr>\n",
                      html_escape(c.source), c.fit.rests, c.fit.moving_segments, c.fit.plateaus, c.fit.full_scale_dps);
  for (std::size_t i = 0; i < c.fit.gyro.size(); ++i)
    for (std::size_t a = 0; a < 3; ++a) html += calibration_row(i, a, c.fit.gyro[i].axis[a]);
  html += "</table>\n";
  if (std::isfinite(c.disagreement_nominal_dps))
    html += fmt::format("<p>The gyros' disagreement in motion (each gyro less the mean of the others, RMS over the board axes): "
                        "{} deg/s through the nominal mounting, {} deg/s through the model's; at rest, where only their noise "
                        "disagrees, {} deg/s.</p>\n",
                        num(c.disagreement_nominal_dps, 3), num(c.disagreement_calibrated_dps, 3), num(c.disagreement_at_rest_dps, 3));
  for (const std::string& w : c.fit.warnings) html += "<p class=\"warning\"><b>Warning:</b> " + html_escape(w) + "</p>\n";
  return html;
}

}  // namespace

std::string report_html(const ReportData& d, std::span<const Figure> figures) {
  std::string html = "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>gyrofuse report: " +
                     html_escape(d.input.path) + "</title>\n" + kStyle + "</head><body>\n";
  html += header(d) + verdict(d) + mounting(d) + methods_table(d) + rate_fits(d);
  for (std::size_t a = 0; a < d.table2.size(); ++a) html += table2(d, a);
  html += onboard(d);
  html += thermal(d);
  html += calibration(d);
  if (kalibr_set(d))
    html += fmt::format("<p>Noise models for Kalibr (continuous-time densities in SI units, conversions in each file): "
                        "<a href=\"imu.yaml\">imu.yaml</a> for the BLUE as one virtual IMU, imu_gyro1.yaml to imu_gyro{}.yaml "
                        "for each gyro.</p>\n",
                        d.model.gyro_count());
  html += "<h2>Figures</h2>\n";
  for (const Figure& f : figures)
    html += "<figure><img src=\"" + html_escape(f.file) + "\" alt=\"" + html_escape(f.file) + "\"><figcaption>" +
            html_escape(f.caption) + "</figcaption></figure>\n";
  return html + "</body></html>\n";
}

}  // namespace gyrofuse::reports
