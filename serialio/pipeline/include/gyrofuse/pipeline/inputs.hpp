#pragma once
// What the commands accept as INPUT: a capture directory or a generic CSV.
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include "gyrofuse/core/identify.hpp"
#include "gyrofuse/core/simulator.hpp"
#include "gyrofuse/formats/csv.hpp"
#include "gyrofuse/link/capture.hpp"
#include "gyrofuse/pipeline/sample_grid.hpp"

namespace gyrofuse::pipeline {

/// Whether INPUT is a directory (a capture) rather than a file; Error(kBadInput) when it does
/// not exist.
[[nodiscard]] bool input_is_directory(const std::filesystem::path& input);

/// The samples of a capture directory (decoded from its archive), a EuRoC imu0.csv or a generic
/// CSV; the files of csv.joined_inputs join it as more gyros, on the rows of INPUT that have a
/// row of each within half of INPUT's period (the others are dropped). Error(kBadInput) when
/// the axes differ, the array would exceed 16 gyros, or under half the rows find a partner.
[[nodiscard]] GyroTable load_gyro_input(const std::filesystem::path& input, const formats::CsvReadOptions& csv = {});

/// How every reader of a whole input takes INPUT: a capture directory from its archive, a generic
/// CSV as it is parsed, EuRoC and joined inputs (a capture's too) through a table in memory
/// (load_gyro_input). Error(kBadInput) when INPUT does not exist.
enum class InputKind { kCapture, kCsv, kTable };
[[nodiscard]] InputKind input_kind(const std::filesystem::path& input, const formats::CsvReadOptions& csv);

/// INPUT on its grid, by its kind: a capture through SampleGrid::from_capture, a generic CSV
/// streamed through a disk temporary (SampleGrid::from_csv), a table on its median period.
/// Only the samples whose time from the first lies in `window`; Error(kBadInput) naming the
/// input when fewer than two are left.
struct InputGrid {
  SampleGrid grid;
  std::optional<link::DecodedCapture> capture;  ///< read from an archive: its decode, without the table
  std::vector<double> t_s;                      ///< read from a file: the kept rows' times (clock statistics)
};
[[nodiscard]] InputGrid input_grid(const std::filesystem::path& input, const formats::CsvReadOptions& csv = {},
                                   const link::CaptureWindow& window = {});

/// start_utc from a capture's meta.json; empty when the file or the field is missing.
[[nodiscard]] std::string capture_start_utc(const std::filesystem::path& capture_dir);

/// Identifies model.json from the static segments of INPUT, on its median period;
/// Error(kBadInput) naming the input when it has under 2 samples or the identification fails.
/// With `thermal`, the bias against each chip's temperature is fitted first on the rests of all
/// three axes (core::fit_thermal, in passes over the grid) and subtracted before the noise is
/// identified; INPUT must then carry temp_c_1..temp_c_N, whose readings the grid keeps to 0.01 degC.
[[nodiscard]] core::IdentifiedModel identify_input(const std::filesystem::path& input, const formats::CsvReadOptions& csv,
                                                   const core::IdentifyOptions& options,
                                                   const core::ThermalFitOptions* thermal = nullptr);
/// The same for a table in memory, without the thermal fit; `input_name` names it in errors.
[[nodiscard]] core::IdentifiedModel identify_table(const GyroTable& table, const std::string& input_name,
                                                   const core::IdentifyOptions& options);

struct SimulationFiles {
  std::filesystem::path samples_csv;  ///< generic CSV t_s,g1_x,...,gN_z in deg/s
  std::filesystem::path truth_csv;    ///< empty: none; t_s,rate_dps_x,rate_dps_y,rate_dps_z
  std::filesystem::path model_json;   ///< empty: none; the true model
  std::string model_note;             ///< "source" written into model.json
  std::filesystem::path calibration_json;  ///< empty: none; each gyro's true transfer matrix
};
/// Runs the simulator to its end into the files; returns the number of samples.
std::size_t write_simulation(const core::SimulationSpec& spec, const SimulationFiles& files);

}  // namespace gyrofuse::pipeline
