#include "gyrofuse/reports/allan_report.hpp"

#include <fmt/format.h>

#include <cmath>
#include <fstream>
#include <memory>
#include <nlohmann/json.hpp>

#include "gyrofuse/base/atomic_file.hpp"
#include "gyrofuse/base/error.hpp"
#include "gyrofuse/formats/euroc.hpp"
#include "gyrofuse/link/capture.hpp"
#include "gyrofuse/pipeline/disk_tape.hpp"
#include "gyrofuse/pipeline/inputs.hpp"
#include "gyrofuse/pipeline/sample_grid.hpp"

namespace gyrofuse::reports {

namespace {

nlohmann::json reading_json(const std::optional<core::SlopeReading>& r) {
  if (!r) return nullptr;
  return {{"value", r->value},
          {"tau_lo_s", r->tau_lo_s},
          {"tau_hi_s", r->tau_hi_s},
          {"points", r->points},
          {"rel_uncertainty_1sigma", r->rel_uncertainty},
          {"upper_bound", r->upper_bound},
          {"from_total_deviation", r->from_total_deviation}};
}

nlohmann::json number_or_null(double v) { return std::isfinite(v) ? nlohmann::json(v) : nlohmann::json(nullptr); }

nlohmann::json value_or_null(const std::optional<core::SlopeReading>& s) {
  return s ? nlohmann::json(s->value) : nlohmann::json(nullptr);
}

/// One channel of the allan JSON (docs/allan.md, "JSON of gyrofuse allan").
nlohmann::json allan_channel_json(const std::string& name, const core::AllanCurve& curve) {
  const core::NoiseReadings r = core::read_noise_terms(curve);
  nlohmann::json ch;
  ch["name"] = name;
  for (const char* key : {"taus_s", "adev", "ci_lo", "ci_hi", "n_windows", "edf", "alpha", "totdev", "totdev_ci_lo",
                          "totdev_ci_hi", "totdev_edf"})
    ch[key] = nlohmann::json::array();
  for (const auto& p : curve.points) {
    ch["taus_s"].push_back(p.tau_s);
    ch["adev"].push_back(p.adev);
    ch["ci_lo"].push_back(p.ci_lo);
    ch["ci_hi"].push_back(p.ci_hi);
    ch["n_windows"].push_back(p.n_windows);
    ch["edf"].push_back(p.edf);
    ch["alpha"].push_back(p.alpha);
    ch["totdev"].push_back(number_or_null(p.totdev));
    ch["totdev_ci_lo"].push_back(number_or_null(p.totdev_ci_lo));
    ch["totdev_ci_hi"].push_back(number_or_null(p.totdev_ci_hi));
    ch["totdev_edf"].push_back(number_or_null(p.totdev_edf));
  }
  ch["confidence"] = curve.confidence;
  ch["arw_deg_per_sqrt_h"] = value_or_null(r.arw_deg_per_sqrt_h);
  ch["arw_dps_per_sqrt_hz"] = r.arw_deg_per_sqrt_h
                                  ? nlohmann::json(core::arw_to_density_dps_per_sqrt_hz(r.arw_deg_per_sqrt_h->value))
                                  : nlohmann::json(nullptr);
  ch["bias_instability_deg_per_h"] = value_or_null(r.bias_instability_deg_per_h);
  ch["bias_instability_tau_s"] = r.bias_instability_deg_per_h ? nlohmann::json(r.bias_instability_tau_s) : nlohmann::json(nullptr);
  ch["rrw_deg_per_h_per_sqrt_h"] = value_or_null(r.rrw_deg_per_h_per_sqrt_h);
  ch["quantization_deg"] = value_or_null(r.quantization_deg);
  ch["fits"] = {{"arw", reading_json(r.arw_deg_per_sqrt_h)},
                {"bias_instability", reading_json(r.bias_instability_deg_per_h)},
                {"rrw", reading_json(r.rrw_deg_per_h_per_sqrt_h)},
                {"quantization", reading_json(r.quantization_deg)}};
  if (!r.bias_instability_note.empty()) ch["bias_instability_note"] = r.bias_instability_note;
  ch["combined_fit"] = {{"quantization_deg", r.combined.quantization_deg},
                        {"arw_deg_per_sqrt_h", r.combined.arw_deg_per_sqrt_h},
                        {"bias_instability_deg_per_h", r.combined.bias_instability_deg_per_h},
                        {"rrw_deg_per_h_per_sqrt_h", r.combined.rrw_deg_per_h_per_sqrt_h}};
  return ch;
}

/// A deviation curve under its prefix: "mdev", "mdev_taus_s", "mdev_ci_lo", ...
void add_deviation_json(nlohmann::json& ch, const std::string& prefix, const core::DeviationCurve& c) {
  ch[prefix + "_taus_s"] = c.tau_s;
  ch[prefix] = c.dev;
  ch[prefix + "_ci_lo"] = c.ci_lo;
  ch[prefix + "_ci_hi"] = c.ci_hi;
  ch[prefix + "_edf"] = c.edf;
  ch[prefix + "_alpha"] = c.alpha;
  ch[prefix + "_n_windows"] = c.n_windows;
}

nlohmann::json allan_header(const AllanRequest& rq, double period_s) {
  nlohmann::json doc;
  doc["input"] = rq.input.string();
  doc["tau0_s"] = period_s;
  doc["ci_method"] = core::kAllanCiMethod;
  doc["mdev_computed"] = rq.mdev;
  doc["hdev_computed"] = rq.hdev;
  doc["units"] = {{"adev", "deg/s"}, {"arw", "deg/sqrt(h)"}, {"arw_density", "deg/s/sqrt(Hz)"},
                  {"bias_instability", "deg/h"}, {"rrw", "deg/h/sqrt(h)"}, {"quantization", "deg"}};
  return doc;
}

void add_curve_rows(formats::CsvWriter& csv, std::size_t channel, const core::AllanCurve& curve) {
  for (const auto& p : curve.points) {
    const double row[] = {static_cast<double>(channel), p.tau_s, p.adev, p.ci_lo, p.ci_hi, static_cast<double>(p.n_windows), p.edf};
    csv.row(row);
  }
}

}  // namespace

void write_allan(const AllanRequest& rq) {
  const pipeline::SampleGrid grid = pipeline::input_grid(rq.input, rq.csv).grid;
  const double period = grid.dt_s();
  const core::StaticSamples samples = grid.static_samples();
  const auto names = channel_names(grid.gyros(), grid.axes());
  nlohmann::json doc = allan_header(rq, period);
  std::unique_ptr<formats::CsvWriter> csv;
  if (!rq.csv_out.empty())
    csv = std::make_unique<formats::CsvWriter>(
        rq.csv_out, std::vector<std::string>{"channel", "tau_s", "adev_dps", "ci_lo_dps", "ci_hi_dps", "n_windows", "edf"});
  nlohmann::json channels = nlohmann::json::array();
  const core::DoubleTapes tapes = pipeline::bounded_tapes<double>(pipeline::kIntegralMemorySteps);
  for (int a = 0; a < grid.axes(); ++a)
    for (int i = 0; i < grid.gyros(); ++i) {
      // One read of the grid per channel; the deviations read the copy.
      const std::unique_ptr<core::StepTape<double>> series = core::copy_to_tape(core::ChannelSeries(samples, a, i), tapes);
      const core::AllanCurve curve = core::overlapping_adev(*series, period, rq.taus, tapes);
      if (csv) add_curve_rows(*csv, channels.size(), curve);
      nlohmann::json ch = allan_channel_json(names[static_cast<size_t>(grid.axes() == 3 ? i * 3 + a : i)], curve);
      if (rq.mdev) add_deviation_json(ch, "mdev", core::modified_adev(*series, period, rq.taus, tapes));
      if (rq.hdev) add_deviation_json(ch, "hdev", core::overlapping_hdev(*series, period, rq.taus, tapes));
      channels.push_back(std::move(ch));
    }
  doc["channels"] = std::move(channels);
  write_file_atomically(rq.json_out, doc.dump(2) + "\n");
  if (csv) csv->close();
}

}  // namespace gyrofuse::reports
