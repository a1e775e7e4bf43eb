#include "gyrofuse/serialio/inputs.hpp"

#include <fmt/format.h>

#include <array>
#include <fstream>
#include <memory>
#include <nlohmann/json.hpp>

#include "gyrofuse/serialio/capture.hpp"
#include "gyrofuse/serialio/error.hpp"
#include "gyrofuse/serialio/euroc.hpp"
#include "gyrofuse/serialio/model_json.hpp"

namespace gyrofuse::io {

bool input_is_directory(const std::filesystem::path& input) {
  std::error_code ec;
  if (!std::filesystem::exists(input, ec)) throw_bad_input(fmt::format("{}: no such file or capture directory", input.string()));
  return std::filesystem::is_directory(input, ec);
}

GyroTable load_gyro_input(const std::filesystem::path& input, const CsvReadOptions& csv) {
  if (input_is_directory(input)) return decode_capture(input).table;
  if (is_euroc_imu(input)) return read_euroc_imu(input);
  return read_gyro_csv(input, csv);
}

std::string capture_start_utc(const std::filesystem::path& dir) {
  std::ifstream meta(dir / kMetaName);
  if (!meta) return "";
  const auto j = nlohmann::json::parse(meta, nullptr, false);
  if (j.is_object() && j.contains("start_utc") && j["start_utc"].is_string()) return j["start_utc"].get<std::string>();
  return "";
}

core::IdentifiedModel identify_input(const std::filesystem::path& input, const CsvReadOptions& csv, const core::IdentifyOptions& options) {
  const GyroTable table = load_gyro_input(input, csv);
  const double period = table.period_s();
  if (period <= 0.0) throw_bad_input(fmt::format("{}: at least 2 samples are needed", input.string()));
  const GyroTable::Grid grid = table.grid(period);
  std::vector<std::vector<double>> axes;
  for (int a = 0; a < table.axes; ++a) axes.push_back(table.gridded_axis(a, grid));
  try {
    return core::identify_model(axes, table.gyros, period, options);
  } catch (const std::invalid_argument& e) {
    throw_bad_input(fmt::format("{}: {}", input.string(), e.what()));
  }
}

std::size_t write_simulation(const core::SimulationSpec& spec, const SimulationFiles& files) {
  core::ArraySimulator sim(spec);
  const int n = sim.gyro_count();
  std::vector<std::string> header = {"t_s"};
  for (const auto& name : channel_names(n, 3)) header.push_back(name);
  CsvWriter out(files.samples_csv, header);
  std::unique_ptr<CsvWriter> truth;
  if (!files.truth_csv.empty())
    truth = std::make_unique<CsvWriter>(files.truth_csv, std::vector<std::string>{"t_s", "rate_dps_x", "rate_dps_y", "rate_dps_z"});
  std::vector<double> measured(static_cast<size_t>(3 * n)), row(static_cast<size_t>(3 * n + 1));
  std::array<double, 3> truth_dps{};
  double t = 0.0;
  while (sim.next(t, truth_dps, measured)) {
    row[0] = t;
    for (int i = 0; i < n; ++i)
      for (int a = 0; a < 3; ++a) row[static_cast<size_t>(1 + 3 * i + a)] = measured[static_cast<size_t>(a * n + i)];
    out.row(row);
    if (truth) {
      const double tr[4] = {t, truth_dps[0], truth_dps[1], truth_dps[2]};
      truth->row(tr);
    }
  }
  out.close();
  if (truth) truth->close();
  if (!files.model_json.empty()) write_model(files.model_json, sim.true_model(), files.model_note);
  return sim.sample_count();
}

}  // namespace gyrofuse::io
