#pragma once
// Gyroscope noise for Kalibr and ROS users: imu.yaml in Kalibr's IMU noise model
// (continuous-time densities in SI units), from gyrofuse's Allan readings (docs/allan.md,
// "Noise models for Kalibr").
#include <array>
#include <cmath>
#include <filesystem>
#include <string>
#include <vector>

#include "gyrofuse/core/allan.hpp"
#include "gyrofuse/core/board.hpp"
#include "gyrofuse/core/identify.hpp"

namespace gyrofuse::formats {

/// One gyroscope, a chip or the fused output, per board axis.
struct KalibrGyro {
  std::string name;                          ///< "fused output (BLUE)", "gyro 3"
  std::array<core::NoiseReadings, 3> axes;   ///< Allan readings of x, y, z
  /// The bias random walk the fusion model uses, deg/h/sqrt(h): sqrt(q_bias_dps2 / dt) 216000.
  /// Written for K when an axis's Allan curve shows no +1/2 slope (K not read, or a bound).
  std::array<double, 3> model_rrw_deg_per_h_per_sqrt_h{NAN, NAN, NAN};
};

/// The fused output (the BLUE) and each chip, with the model's random walks: per gyro
/// sqrt(q_bias_dps2 / dt), for the BLUE sqrt(w^T Q_b w / dt), w its weights.
struct KalibrSet {
  KalibrGyro fused;
  std::vector<KalibrGyro> gyros;
};
/// `fused_dps[a]` the BLUE's readings of axis a, `gyros[i][a]` gyro i's.
[[nodiscard]] KalibrSet kalibr_set(const core::BoardModel& model, const std::array<core::NoiseReadings, 3>& fused,
                                   const std::vector<std::array<core::NoiseReadings, 3>>& gyros);
/// kalibr_set of what identify found.
[[nodiscard]] KalibrSet kalibr_set(const core::IdentifiedModel& id);

/// Kalibr's two gyroscope values: the largest over the axes, since Kalibr takes one for all.
struct KalibrDensities {
  double noise_density_rad_s_sqrt_hz = NAN;   ///< gyroscope_noise_density
  double noise_density_rel_1sigma = NAN;
  int noise_density_axis = 0;
  double random_walk_rad_s2_sqrt_hz = NAN;    ///< gyroscope_random_walk
  double random_walk_rel_1sigma = NAN;        ///< NaN when from the model
  int random_walk_axis = 0;
  bool random_walk_from_model = false;        ///< no axis showed K: the model's random walk
};
/// Throws Error(kBadInput) naming the gyro when no axis has an ARW reading.
[[nodiscard]] KalibrDensities kalibr_densities(const KalibrGyro& gyro);

/// imu.yaml: the two densities, update_rate and a rostopic placeholder, with the conversion from
/// N and K, the per-axis readings and their uncertainties as comments; the accelerometer keys are
/// left for the user (a gyroscope array has no accelerometer).
[[nodiscard]] std::string kalibr_imu_yaml(const KalibrGyro& gyro, double update_rate_hz, const std::string& source);

/// Writes `path` for the fused output and <stem>_gyro<i><ext> beside it for each chip, each
/// atomically; returns the files written, fused first.
std::vector<std::filesystem::path> write_kalibr_imus(const std::filesystem::path& path, const KalibrGyro& fused,
                                                     const std::vector<KalibrGyro>& gyros, double update_rate_hz,
                                                     const std::string& source);

}  // namespace gyrofuse::formats
