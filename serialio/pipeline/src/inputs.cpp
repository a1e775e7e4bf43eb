#include "gyrofuse/pipeline/inputs.hpp"

#include <fmt/format.h>

#include <Eigen/LU>
#include <array>
#include <fstream>
#include <memory>
#include <optional>
#include <nlohmann/json.hpp>

#include "gyrofuse/core/segments.hpp"
#include "gyrofuse/link/capture.hpp"
#include "gyrofuse/pipeline/sample_grid.hpp"
#include "gyrofuse/base/error.hpp"
#include "gyrofuse/formats/euroc.hpp"
#include "gyrofuse/formats/calibration_json.hpp"
#include "gyrofuse/formats/model_json.hpp"

namespace gyrofuse::pipeline {

bool input_is_directory(const std::filesystem::path& input) {
  std::error_code ec;
  if (!std::filesystem::exists(input, ec)) throw_bad_input(fmt::format("{}: no such file or capture directory", input.string()));
  return std::filesystem::is_directory(input, ec);
}

namespace {

GyroTable load_one(const std::filesystem::path& input, const formats::CsvReadOptions& csv) {
  if (input_is_directory(input)) return link::decode_capture(input).table;
  if (formats::is_euroc_imu(input)) return formats::read_euroc_imu(input);
  return formats::read_gyro_csv(input, csv);
}

/// The row of b nearest t within half a period, from `from` on (b's times increase).
std::optional<size_t> partner(const GyroTable& b, double t, double half_s, size_t& from) {
  while (from < b.samples() && b.t_s[from] < t - half_s) ++from;
  std::optional<size_t> best;
  for (size_t j = from; j < b.samples() && b.t_s[j] <= t + half_s; ++j)
    if (!best || std::abs(b.t_s[j] - t) < std::abs(b.t_s[*best] - t)) best = j;
  return best;
}

/// a's gyros, then b's, on the rows of a that have a row of b within half of a's period.
GyroTable joined_by_time(const GyroTable& a, const GyroTable& b, const std::string& a_name, const std::string& b_name) {
  if (a.axes != b.axes) throw_bad_input(fmt::format("{}: {} axes, but {} has {}", b_name, b.axes, a_name, a.axes));
  if (a.gyros + b.gyros > core::kMaxGyros)
    throw_bad_input(fmt::format("{}: joining it makes {} gyros, more than {}", b_name, a.gyros + b.gyros, core::kMaxGyros));
  GyroTable out;
  out.gyros = a.gyros + b.gyros;
  out.axes = a.axes;
  out.has_onboard = a.has_onboard;
  out.has_temperature = a.has_temperature && b.has_temperature;
  const double half_s = 0.5 * a.period_s();
  const auto na = static_cast<size_t>(a.gyros), nb = static_cast<size_t>(b.gyros), axes = static_cast<size_t>(a.axes);
  size_t from = 0;
  for (size_t k = 0; k < a.samples(); ++k) {
    const std::optional<size_t> j = partner(b, a.t_s[k], half_s, from);
    if (!j) continue;
    out.t_s.push_back(a.t_s[k]);
    for (size_t ax = 0; ax < axes; ++ax) {
      const auto ra = a.rate_dps.begin() + static_cast<std::ptrdiff_t>((k * axes + ax) * na);
      const auto rb = b.rate_dps.begin() + static_cast<std::ptrdiff_t>((*j * axes + ax) * nb);
      out.rate_dps.insert(out.rate_dps.end(), ra, ra + static_cast<std::ptrdiff_t>(na));
      out.rate_dps.insert(out.rate_dps.end(), rb, rb + static_cast<std::ptrdiff_t>(nb));
    }
    if (a.has_onboard)
      out.onboard_dps.insert(out.onboard_dps.end(), a.onboard_dps.begin() + static_cast<std::ptrdiff_t>(3 * k),
                             a.onboard_dps.begin() + static_cast<std::ptrdiff_t>(3 * k + 3));
    if (out.has_temperature) {
      const auto ta = a.temperature_c.begin() + static_cast<std::ptrdiff_t>(k * na);
      const auto tb = b.temperature_c.begin() + static_cast<std::ptrdiff_t>(*j * nb);
      out.temperature_c.insert(out.temperature_c.end(), ta, ta + static_cast<std::ptrdiff_t>(na));
      out.temperature_c.insert(out.temperature_c.end(), tb, tb + static_cast<std::ptrdiff_t>(nb));
    }
  }
  if (2 * out.samples() < a.samples())
    throw_bad_input(fmt::format("{}: only {} of the {} rows of {} have a row within half a period ({} s); do the files share a clock?",
                                b_name, out.samples(), a.samples(), a_name, half_s));
  return out;
}

}  // namespace

GyroTable load_gyro_input(const std::filesystem::path& input, const formats::CsvReadOptions& csv) {
  GyroTable table = load_one(input, csv);
  for (const std::filesystem::path& more : csv.joined_inputs)
    table = joined_by_time(table, load_one(more, csv), input.string(), more.string());
  return table;
}

namespace {

/// The rows of a table whose time from its first row lies in the window; `name` names the input.
GyroTable table_window(const GyroTable& t, const link::CaptureWindow& w, const std::string& name) {
  GyroTable out = t;
  out.t_s.clear();
  out.rate_dps.clear();
  out.onboard_dps.clear();
  out.temperature_c.clear();
  const std::size_t width = t.row_width(), n = static_cast<std::size_t>(t.gyros);
  for (std::size_t k = 0; k < t.samples(); ++k) {
    if (!w.holds(t.t_s[k] - t.t_s.front())) continue;
    out.t_s.push_back(t.t_s[k]);
    out.rate_dps.insert(out.rate_dps.end(), t.rate_dps.begin() + static_cast<std::ptrdiff_t>(k * width),
                        t.rate_dps.begin() + static_cast<std::ptrdiff_t>((k + 1) * width));
    if (t.has_onboard) out.onboard_dps.insert(out.onboard_dps.end(), t.onboard_dps.begin() + static_cast<std::ptrdiff_t>(k * 3),
                                              t.onboard_dps.begin() + static_cast<std::ptrdiff_t>(k * 3 + 3));
    if (t.has_temperature) out.temperature_c.insert(out.temperature_c.end(), t.temperature_c.begin() + static_cast<std::ptrdiff_t>(k * n),
                                                    t.temperature_c.begin() + static_cast<std::ptrdiff_t>((k + 1) * n));
  }
  if (out.t_s.size() < 2) throw_bad_input(fmt::format("{}: the window [{}, {}) s holds {} rows of the input", name, w.from_s, w.to_s, out.t_s.size()));
  return out;
}

}  // namespace

InputKind input_kind(const std::filesystem::path& input, const formats::CsvReadOptions& csv) {
  const bool directory = input_is_directory(input);
  if (!csv.joined_inputs.empty() || (!directory && formats::is_euroc_imu(input))) return InputKind::kTable;
  return directory ? InputKind::kCapture : InputKind::kCsv;
}

InputGrid input_grid(const std::filesystem::path& input, const formats::CsvReadOptions& csv, const link::CaptureWindow& window) {
  InputGrid out;
  const InputKind kind = input_kind(input, csv);
  if (kind == InputKind::kCapture) {
    out.capture.emplace();
    out.grid = SampleGrid::from_capture(input, *out.capture, window);
    return out;
  }
  if (kind == InputKind::kCsv) {
    out.grid = SampleGrid::from_csv(input, csv, window, out.t_s);
    return out;
  }
  GyroTable table = load_gyro_input(input, csv);
  if (!window.whole()) table = table_window(table, window, input.string());
  const double period = table.period_s();
  if (period <= 0.0) throw_bad_input(fmt::format("{}: at least 2 samples are needed", input.string()));
  out.grid = SampleGrid::from_table(table, period);
  out.t_s = std::move(table.t_s);
  return out;
}

std::string capture_start_utc(const std::filesystem::path& dir) {
  std::ifstream meta(dir / link::kMetaName);
  if (!meta) return "";
  const auto j = nlohmann::json::parse(meta, nullptr, false);
  if (j.is_object() && j.contains("start_utc") && j["start_utc"].is_string()) return j["start_utc"].get<std::string>();
  return "";
}

namespace {

/// Each gyro's mounting, the identity for an aligned array.
std::vector<Eigen::Matrix3d> mounting_or_identity(const std::vector<core::Mounting>& mounting, int gyros) {
  return mounting.empty() ? std::vector<Eigen::Matrix3d>(static_cast<size_t>(gyros), Eigen::Matrix3d::Identity()) : mounting;
}

/// Fits the thermal model on the rests of the grid in the board frame of the given mounting,
/// then leaves the grid in the chips' frame compensated with it (identify_model turns the
/// readings itself). Returns the fit; `chip_model` receives the model in chip axes.
core::ThermalFit fit_and_compensate(SampleGrid& g, const core::ThermalFitOptions& options, const std::vector<core::Mounting>& given,
                                    core::ThermalModel& chip_model) {
  if (!g.has_temperature())
    throw_bad_input(fmt::format("no temperature columns (temp_c_1..temp_c_{}) to fit a thermal model to", g.gyros()));
  if (g.axes() == 1 && !given.empty()) throw_bad_input("a mounting needs 3 axes per gyro; single-axis gyros have none");
  const std::vector<Eigen::Matrix3d> mounting = mounting_or_identity(given, g.gyros());
  if (g.axes() == 3) g.set_mounting(mounting);  // single-axis gyros: no mounting, the fit on axis x
  core::ThermalFit fit = core::fit_thermal(g.thermal_samples(), core::rests_of_all_axes(g.static_samples(), g.dt_s()), g.dt_s(), options);
  chip_model = fit.model;
  if (g.axes() == 3) {
    std::vector<Eigen::Matrix3d> to_chip;
    for (const Eigen::Matrix3d& m : mounting) {
      const Eigen::FullPivLU<Eigen::Matrix3d> lu(m);
      if (!lu.isInvertible()) throw_bad_input("a gyro's mounting is singular");
      to_chip.push_back(lu.inverse());
    }
    chip_model = core::transformed(fit.model, to_chip);
  }
  g.set_mounting({});
  g.set_thermal(chip_model);
  return fit;
}

/// The table on its grid as identify reads it, one axis or channel at a time, NaN in the gaps:
/// no gridded copy of the whole table.
core::StaticSamples gridded_samples(const GyroTable& table, const GyroTable::Grid& grid) {
  core::StaticSamples s;
  s.axes = table.axes;
  s.gyros = table.gyros;
  s.count = grid.slots;
  s.channel = [&table, &grid](int a, int i, size_t first, size_t count, std::vector<double>& out) {
    thread_local std::vector<double> rows;
    const auto n = static_cast<size_t>(table.gyros);
    table.gridded_block(a, grid, first, count, rows);
    out.resize(count);
    for (size_t k = 0; k < count; ++k) out[k] = rows[k * n + static_cast<size_t>(i)];
  };
  s.block = [&table, &grid](int a, size_t first, size_t count, std::vector<double>& out) { table.gridded_block(a, grid, first, count, out); };
  return s;
}

/// INPUT on its grid (input_grid): a capture's counts as int16, a CSV's values in a disk
/// temporary, no table of doubles.
core::IdentifiedModel identify_grid(const std::filesystem::path& input, const formats::CsvReadOptions& csv, const core::IdentifyOptions& options) {
  const InputGrid in = input_grid(input, csv);
  try {
    return core::identify_model(in.grid.static_samples(), in.grid.dt_s(), options);
  } catch (const Error& e) {
    rethrow_with_context(e, input.string());
  }
}

}  // namespace

core::IdentifiedModel identify_input(const std::filesystem::path& input, const formats::CsvReadOptions& csv, const core::IdentifyOptions& options,
                                     const core::ThermalFitOptions* thermal) {
  if (!thermal) return identify_grid(input, csv, options);
  InputGrid in = input_grid(input, csv);
  try {
    core::ThermalModel chip_model;
    core::ThermalFit fit = fit_and_compensate(in.grid, *thermal, options.mounting, chip_model);
    core::IdentifiedModel id = core::identify_model(in.grid.static_samples(), in.grid.dt_s(), options);
    // Into the board frame of the mounting identify settled on (--detect-mounting may change it).
    fit.model = core::transformed(chip_model, mounting_or_identity(id.model.mounting, in.grid.gyros()));
    id.model.thermal = fit.model;
    id.thermal_fit = std::move(fit);
    return id;
  } catch (const Error& e) {
    rethrow_with_context(e, input.string());
  }
}

core::IdentifiedModel identify_table(const GyroTable& table, const std::string& input_name, const core::IdentifyOptions& options) {
  const double period = table.period_s();
  if (period <= 0.0) throw_bad_input(fmt::format("{}: at least 2 samples are needed", input_name));
  const GyroTable::Grid grid = table.grid(period);
  try {
    return core::identify_model(gridded_samples(table, grid), period, options);
  } catch (const Error& e) {
    rethrow_with_context(e, input_name);
  }
}

std::size_t write_simulation(const core::SimulationSpec& spec, const SimulationFiles& files) {
  core::ArraySimulator sim(spec);
  const int n = sim.gyro_count();
  const bool thermal = spec.thermal.enabled();
  std::vector<std::string> header = {"t_s"};
  for (const auto& name : channel_names(n, 3)) header.push_back(name);
  if (thermal)
    for (int i = 0; i < n; ++i) header.push_back(fmt::format("temp_c_{}", i + 1));
  formats::CsvWriter out(files.samples_csv, header);
  std::unique_ptr<formats::CsvWriter> truth;
  if (!files.truth_csv.empty())
    truth = std::make_unique<formats::CsvWriter>(files.truth_csv, std::vector<std::string>{"t_s", "rate_dps_x", "rate_dps_y", "rate_dps_z"});
  std::vector<double> measured(static_cast<size_t>(3 * n)), row(static_cast<size_t>(3 * n + 1 + (thermal ? n : 0)));
  std::array<double, 3> truth_dps{};
  double t = 0.0;
  while (sim.next(t, truth_dps, measured)) {
    row[0] = t;
    for (int i = 0; i < n; ++i)
      for (int a = 0; a < 3; ++a) row[static_cast<size_t>(1 + 3 * i + a)] = measured[static_cast<size_t>(a * n + i)];
    if (thermal) std::copy(sim.temperatures_c().begin(), sim.temperatures_c().end(), row.begin() + 1 + 3 * n);
    out.row(row);
    if (truth) {
      const double tr[4] = {t, truth_dps[0], truth_dps[1], truth_dps[2]};
      truth->row(tr);
    }
  }
  out.close();
  if (truth) truth->close();
  if (!files.model_json.empty()) formats::write_model(files.model_json, sim.true_model(), files.model_note);
  if (!files.calibration_json.empty()) {
    std::vector<Eigen::Matrix3d> transfer;
    for (int i = 0; i < n; ++i) transfer.push_back(sim.transfer_matrix(i));
    formats::write_transfer_truth(files.calibration_json, transfer, spec.gyros);
  }
  return sim.sample_count();
}

}  // namespace gyrofuse::pipeline
