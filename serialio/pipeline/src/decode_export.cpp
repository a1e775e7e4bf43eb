#include "gyrofuse/pipeline/decode_export.hpp"

#include <fmt/format.h>

#include <cmath>
#include <memory>
#include <nlohmann/json.hpp>

#include "gyrofuse/base/atomic_file.hpp"
#include "gyrofuse/formats/csv.hpp"

namespace gyrofuse::pipeline {

namespace {

std::vector<std::string> decode_header(int gyros) {
  std::vector<std::string> header = {"t_s"};
  for (const auto& n : channel_names(gyros, 3)) header.push_back(n);
  for (const char* n : {"onboard_x", "onboard_y", "onboard_z"}) header.push_back(n);
  for (int i = 0; i < gyros; ++i) header.push_back(fmt::format("temp_c_{}", i + 1));
  return header;
}

/// The last housekeeping packet, every field as the board sent it (docs/protocol.md).
nlohmann::json housekeeping_json(const link::Housekeeping& h) {
  nlohmann::json j = {{"version", h.version}, {"serial", h.serial}, {"firmware", h.firmware}, {"gyro_part", h.gyro_part},
                      {"n_gyros", h.n_gyros}, {"method", static_cast<int>(h.method)}, {"steady_state", h.steady_state},
                      {"float32", h.float32}, {"uptime_s", h.uptime_s}, {"dt_s", h.dt_s}, {"rho_white", h.rho_white},
                      {"rho_bias", h.rho_bias}, {"rate_ar_coeff", h.rate_ar_coeff}, {"q_rate_dps2", h.q_rate_dps2},
                      {"p0_rate_dps2", h.p0_rate_dps2}, {"sigma_dps", h.sigma_dps}, {"q_bias_dps2", h.q_bias_dps2},
                      {"p0_bias_dps2", h.p0_bias_dps2}};
  if (h.axes_yz)
    for (size_t k = 0; k < 2; ++k) {
      const link::HousekeepingAxisModel& a = (*h.axes_yz)[k];
      j[k == 0 ? "axis_y" : "axis_z"] = {{"rho_white", a.rho_white}, {"rho_bias", a.rho_bias}, {"sigma_dps", a.sigma_dps},
                                         {"q_bias_dps2", a.q_bias_dps2}, {"p0_bias_dps2", a.p0_bias_dps2}};
    }
  if (!h.mounting.empty()) j["mounting"] = h.mounting;
  if (h.thermal) j["thermal"] = {{"reference_c", h.thermal->reference_c}, {"lag_s", h.thermal->lag_s}, {"coeff", h.thermal->coeff}};
  return j;
}

nlohmann::json stats_json(const DecodeExport& e) {
  const link::DecodedCapture& d = e.decoded;
  nlohmann::json j = link::to_json(d.stats);
  j.update({{"samples", e.samples},
            {"samples_out_of_order", d.samples_out_of_order},
            {"archive_truncated", d.archive.truncated},
            {"archive_note", d.archive.note}});
  nlohmann::json events = nlohmann::json::array();
  for (const auto& ev : d.events) events.push_back(nlohmann::json::parse(ev, nullptr, false));
  j["link_events"] = events;
  if (d.housekeeping) {
    j["board"] = {{"serial", d.housekeeping->serial}, {"firmware", d.housekeeping->firmware}, {"gyro_part", d.housekeeping->gyro_part}};
    j["housekeeping"] = housekeeping_json(*d.housekeeping);
  }
  if (d.first_refusal)
    j["first_refused"] = {{"offset", d.first_refusal->offset}, {"check", link::reject_reason_name(d.first_refusal->reason)},
                          {"why", d.first_refusal->why}};
  return j;
}

}  // namespace

DecodeExport export_capture(const std::filesystem::path& capture, const std::filesystem::path& csv_path,
                            const std::filesystem::path& json_path) {
  DecodeExport out;
  std::unique_ptr<formats::CsvWriter> csv;
  std::vector<double> row;
  out.decoded = link::scan_samples(capture, [&](const link::ScienceFrame& f, int j, double t_s) {
    ++out.samples;
    if (csv_path.empty()) return;
    const size_t g = f.n_gyros;
    if (!csv) {
      csv = std::make_unique<formats::CsvWriter>(csv_path, decode_header(f.n_gyros));
      row.resize(1 + 3 * g + 3 + g);
    }
    row[0] = t_s;
    for (size_t i = 0; i < g; ++i)
      for (size_t a = 0; a < 3; ++a) row[1 + i * 3 + a] = f.rate_dps(j, static_cast<int>(i), static_cast<int>(a));
    for (size_t a = 0; a < 3; ++a) row[1 + 3 * g + a] = j == f.m_samples - 1 ? static_cast<double>(f.fused_dps[a]) : NAN;
    for (size_t i = 0; i < g; ++i) row[4 + 3 * g + i] = f.temperature_c(static_cast<int>(i));
    csv->row(row);
  });
  // The statistics first, so that a capture without a science frame still says what it held.
  if (!json_path.empty()) write_file_atomically(json_path, stats_json(out).dump(2) + "\n");
  if (out.samples == 0) link::throw_no_frames(capture, out.decoded);
  if (csv) csv->close();
  return out;
}

}  // namespace gyrofuse::pipeline
