#pragma once
// `gyrofuse calibrate`: a rate-table run and its reference, fitted (core/calibration.hpp) and
// turned into a model whose mounting undoes each gyro's transfer matrix (docs/calibration.md).
#include <filesystem>
#include <optional>
#include <string>

#include "gyrofuse/core/board.hpp"
#include "gyrofuse/core/calibration.hpp"
#include "gyrofuse/formats/csv.hpp"

namespace gyrofuse::pipeline {

struct CalibrateRequest {
  std::filesystem::path input;       ///< capture directory or generic CSV, 3 axes per gyro
  std::filesystem::path truth;       ///< the board-frame reference, t_s,rate_dps_x,rate_dps_y,rate_dps_z; or
  /// or a turntable profile t_s,rate_dps about one board axis (0 x, 1 y, 2 z), its t_s counted
  /// from INPUT's first sample; or
  std::filesystem::path table_profile;
  int table_axis = 0;
  std::optional<double> turn_angle_deg;  ///< hand turns of this angle between rests, no reference
  bool relative = false;  ///< no reference: each gyro against the others in motion
  std::filesystem::path base_model;  ///< empty: the noise terms are identified from the rests of INPUT
  formats::CsvReadOptions csv;
  core::RateTableOptions options;
  core::TurnOptions turns;
  core::RelativeOptions relative_options;
};

struct CalibrateResult {
  core::ArrayCalibration calibration;
  core::BoardModel model;       ///< the base or identified model with the calibrated mounting
  std::string noise_source;     ///< where the noise terms come from
  double reference_overlap_s = 0.0;
};

/// Reads INPUT and the truth, interpolates the truth linearly at each sample time over their
/// overlap, and fits; or, with turn_angle_deg, fits the turns between the rests of INPUT; or,
/// relative, fits each gyro against the others over the whole of INPUT.
/// Error(kBadInput) naming the file: a truth that does not overlap the input, an input without 3
/// axes per gyro, a base model of another array, a fit that fails (with the time of the turn).
[[nodiscard]] CalibrateResult calibrate_input(const CalibrateRequest& request);

}  // namespace gyrofuse::pipeline
