#pragma once
// Rate-transfer calibration of each gyro of an array against a reference rate (a rate table with
// its truth): the transfer matrix, bias, scale-factor error, misalignment, nonlinearity and
// asymmetry of every chip axis, with uncertainties (IEEE Std 952-1997 Annex B, rate transfer
// test; IEEE Std 1431-2004 §3 for the definitions). docs/calibration.md.
#include <Eigen/Core>
#include <array>
#include <cstdint>
#include <span>
#include <string>
#include <vector>

#include "gyrofuse/core/board.hpp"
#include "gyrofuse/core/segments.hpp"

namespace gyrofuse::core {

/// A plateau of the reference on a chip axis's nominal board axis: the plateau's mean output,
/// bias removed, less the fitted line (what the nonlinearity and asymmetry are read from).
struct PlateauResidual {
  double rate_dps = 0.0;      ///< the reference rate of the plateau
  double residual_dps = 0.0;  ///< mean output - K row . rate
  double samples = 0.0;       ///< its length in samples, the weight of its mean
};

/// One chip axis (a row of K): its figures against its nominal board axis.
struct ChipAxisCalibration {
  int board_axis = 0;         ///< the nominal board axis it reads (0 x, 1 y, 2 z)
  double sign = 1.0;          ///< +1 or -1: how it reads it nominally
  bool determined = false;    ///< its nominal board axis was turned
  double scale_factor_error_ppm = 0.0, scale_factor_error_1sigma_ppm = 0.0;
  /// Tilt of the input axis towards the two other board axes (in increasing order), mrad:
  /// K(r, c) / scale for c != board_axis; NaN where board axis c was not turned.
  std::array<double, 2> misalignment_mrad{0.0, 0.0}, misalignment_1sigma_mrad{0.0, 0.0};
  std::array<int, 2> misalignment_towards{0, 0};  ///< the board axis of each angle
  /// Largest plateau-mean deviation from the fitted line, ppm of full scale (IEEE 1431); NaN
  /// without plateaus on its axis.
  double nonlinearity_ppm_fs = 0.0;
  /// (k+ - k-) / k for the scales of positive and of negative input on the chip axis, ppm: on a
  /// rate table fitted with the quadratic term to the plateau deviations, from turns the scales
  /// of the two directions apart; NaN without both.
  double asymmetry_ppm = 0.0, asymmetry_1sigma_ppm = 0.0;
  /// The quadratic term q of the deviations, d = q k^2 r^2 1e-6 + a |k r| / 2 1e-6 (the
  /// simulator's scale_quadratic_ppm_per_dps: q F ppm of full scale F on plateaus up to F), ppm
  /// per deg/s; NaN with fewer than 3 plateaus on its axis or none on one side.
  double scale_quadratic_ppm_per_dps = 0.0, scale_quadratic_1sigma_ppm_per_dps = 0.0;
  /// The scale factor's temperature coefficient, ppm/degC, fitted with K when the run carries
  /// the chips' temperatures over at least RateTableOptions::min_temperature_range_c; NaN
  /// otherwise.
  double scale_ppm_per_c = 0.0, scale_ppm_per_c_1sigma = 0.0;
  std::vector<PlateauResidual> plateau_residuals;  ///< in the order of the run; empty for turns
  double bias_dps = 0.0, bias_1sigma_dps = 0.0;  ///< from the rests
  double residual_rms_dps = 0.0;                 ///< of the fit over the moving samples
};

struct GyroCalibration {
  /// Chip output per board rate: y_chip = K omega_board + b. Columns of board axes that were not
  /// turned keep the base model's (the inverse of its mounting).
  Eigen::Matrix3d transfer = Eigen::Matrix3d::Identity();
  Eigen::Matrix3d transfer_1sigma = Eigen::Matrix3d::Zero();  ///< 0 where not determined
  std::array<ChipAxisCalibration, 3> axis;
  /// The mounting that undoes K, rate_board = M rate_chip (model.json `mounting`): K^-1 by a
  /// checked LU solve.
  Mounting mounting = Mounting::Identity();
};

struct RateTableOptions {
  /// Full scale for the nonlinearity, deg/s; 0: the largest reference rate.
  double full_scale_dps = 0.0;
  /// A sample is at rest when every reference axis is within this of 0 (the Earth rate a table
  /// truth may carry is 0.004 deg/s).
  double rest_threshold_dps = 0.05;
  /// A board axis counts as turned when its reference RMS over the moving samples exceeds this.
  double min_excitation_dps = 1.0;
  /// Samples left out at both ends of each rest (the table settles), s.
  double settle_s = 0.5;
  /// T0 of the scale factor's temperature coefficient, degC (the model's thermal reference).
  double reference_c = 25.0;
  /// A gyro whose temperature spans less than this over the moving samples gets no
  /// temperature coefficient, degC.
  double min_temperature_range_c = 5.0;
};

/// How a calibration was made: against a rate table's reference, from known turns, or relative to
/// the array in motion.
enum class CalibrationMethod : std::uint8_t { kRateTable, kTurns, kRelative };

struct ArrayCalibration {
  CalibrationMethod method = CalibrationMethod::kRateTable;
  std::vector<GyroCalibration> gyro;
  std::array<bool, 3> board_axis_turned{false, false, false};
  bool scale_thermal_fitted = false;  ///< some gyro's scale got a temperature coefficient
  double reference_c = 25.0;          ///< its T0
  double full_scale_dps = 0.0;
  int rests = 0, moving_segments = 0, plateaus = 0;
  /// Samples used: at rest (for the bias) and moving (for K).
  long long rest_samples = 0, moving_samples = 0;
  std::vector<std::string> warnings;
};

/// Fits every gyro's transfer matrix and bias to a rate-table run (the ground calibration the
/// paper assumes done). `samples` is the generic table layout, one row every dt_s,
/// [(k * 3 + a) * gyros + i]: sample k, chip axis a, gyro i, deg/s; `reference_dps` the board
/// rate at each sample, [k * 3 + a]; `base` the mounting of each gyro before calibration, whose
/// signed permutation gives each chip axis's nominal board axis (empty: the signed permutation
/// nearest each gyro's fit, so that a chip on the underside is nominally turned, not 200 % off).
///
/// Error model: y = K omega + b(t) + e, with b(t) the bias interpolated linearly between the
/// means of the rests on either side (a drifting bias, as IEEE 952's rate transfer test takes
/// it from the rests), and e correlated within a moving segment and independent across
/// segments; K's covariance is therefore the cluster-robust sandwich over the moving segments in
/// its jackknife form (CR3, with (J - 1) / J for J segments), or the white one with J <= p + 1 for
/// p turned axes. One rest gives a constant bias, with a warning. `element_temp_c` [k * gyros + i]
/// (empty: none; NaN where absent) adds, per chip axis, the scale's temperature term
/// K(r, n) s x omega_n (x = T - T0, n its nominal board axis) to the same least squares, solved
/// exactly by partialling it out of the shared design (Frisch-Waugh-Lovell), with a
/// cluster-robust 1 sigma over the moving segments. Throws Error(kBadInput) when the reference
/// never rests or never moves, or the design is singular.
[[nodiscard]] ArrayCalibration calibrate_rate_table(std::span<const double> samples, int gyros, double dt_s,
                                                    std::span<const double> reference_dps,
                                                    const std::vector<Mounting>& base, const RateTableOptions& options = {},
                                                    std::span<const double> element_temp_c = {});

struct TurnOptions {
  double turn_angle_deg = 90.0;  ///< every turn's angle, as a cube turned against a stop gives it
  /// The rests between turns, found on the array's mean rate magnitude (frame-free, so chips on
  /// the underside need no mounting to be found at rest).
  SegmentOptions rests{1.0, 5.0, 1.5, 4.0};
  /// A turn's angle in the board frame must be within this fraction of turn_angle_deg about one
  /// axis, and its other components below it, or the input is refused.
  double angle_tolerance = 0.2;
};

/// Fits every gyro's transfer matrix to known turns between rests, with no rate table (turns of a
/// known angle, as a cube turned by hand against a stop gives them): the samples of each turn,
/// less the bias interpolated between the rests on either side, sum to K (theta e), e the
/// turn's board axis and sign as the array reads it. Each column of K is the mean over the
/// turns about its axis; its 1 sigma the turns' scatter over sqrt(turns), the turns being
/// independent (their noise and their bias interpolation are). A board axis turned fewer than
/// twice is not determined. Asymmetry is the scale of the positive turns against the negative;
/// nonlinearity needs a rate table and is NaN. Layout and `base` as calibrate_rate_table.
/// Error(kBadInput) naming the time: a turn that does not come to rest, or one that is not
/// turn_angle_deg about one axis.
[[nodiscard]] ArrayCalibration calibrate_turns(std::span<const double> samples, int gyros, double dt_s,
                                               const std::vector<Mounting>& base, const TurnOptions& options = {});

struct RelativeOptions {
  /// A board axis counts as moved when the array mean's RMS about its mean exceeds this, deg/s.
  double min_excitation_dps = 1.0;
  /// Blocks of this length are the clusters of the 1 sigma (the residuals correlate within one
  /// through the chips' filtering and the slow bias), s.
  double block_s = 10.0;
};

/// Fits each gyro's transfer matrix relative to the array, with no reference at all: every gyro
/// sees the same rotation, so gyro i's chip output is regressed, with a constant bias, on the
/// mean of the other gyros' nominally mounted readings, omega_-i = mean_{j != i} M_j y_j (leave one
/// out, so that its own noise is not in its regressor). The array's common-mode transfer is not
/// observable: the gauge is the array mean of the nominal mountings, so a scale error that every
/// gyro shares reads as 0. The bias is relative too and is not given (NaN). 1 sigma: the
/// cluster-robust sandwich over blocks of block_s (CR1, J / (J - 1)). Board axes the array did not
/// move are not determined. Without `base`, each chip's nominal mounting is the signed permutation
/// nearest its fit against gyro 1. Error(kBadInput) for fewer than 2 gyros or no motion.
[[nodiscard]] ArrayCalibration calibrate_relative(std::span<const double> samples, int gyros, double dt_s,
                                                  const std::vector<Mounting>& base, const RelativeOptions& options = {});

}  // namespace gyrofuse::core
