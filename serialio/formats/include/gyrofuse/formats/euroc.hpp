#pragma once
// EuRoC MAV / Kalibr IMU files (imu0.csv): "#timestamp [ns],w_RS_S_x [rad s^-1],w_RS_S_y
// [rad s^-1],w_RS_S_z [rad s^-1],a_RS_S_x [m s^-2],a_RS_S_y [m s^-2],a_RS_S_z [m s^-2]", read as
// one 3-axis gyro in deg/s on a time in s (docs/formats.md).
#include <filesystem>

#include "gyrofuse/formats/csv.hpp"

namespace gyrofuse::formats {

/// Whether the file's first line is a EuRoC IMU header.
[[nodiscard]] bool is_euroc_imu(const std::filesystem::path& path);

/// The gyro columns (rad/s to deg/s) on the time stamps (ns to s); the accelerometer columns
/// are checked as numbers and dropped. Error(kBadInput) naming the file, the line and the
/// column for a ragged row, text in a number, a non-finite value or a time that does not
/// increase.
[[nodiscard]] GyroTable read_euroc_imu(const std::filesystem::path& path);

}  // namespace gyrofuse::formats
