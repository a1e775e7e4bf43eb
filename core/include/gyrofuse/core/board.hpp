#pragma once
// A board's gyro array: the array model of each board axis, and how each chip is mounted
// (docs/fusion.md, "Mounting"; docs/model-json.md). Every method fuses in the board frame.
#include <Eigen/Core>
#include <array>
#include <cstdint>
#include <optional>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "gyrofuse/core/model.hpp"
#include "gyrofuse/core/thermal.hpp"

namespace gyrofuse::core {

inline constexpr int kBoardAxes = 3;
inline constexpr int kAxisX = 0;
inline constexpr int kAxisY = 1;
inline constexpr int kAxisZ = 2;

/// Maps a chip's axes into the board frame: rate_board_dps = M rate_chip_dps.
using Mounting = Eigen::Matrix3d;

struct BoardModel {
  std::array<ArrayModel, kBoardAxes> axis;  ///< the array model of board axis x, y, z
  std::vector<Mounting> mounting;           ///< one per gyro; empty: every chip aligned with the board
  ThermalModel thermal;                     ///< empty: no temperature compensation

  /// The same array model on every axis, chips aligned.
  [[nodiscard]] static BoardModel uniform(const ArrayModel& model);
  [[nodiscard]] int gyro_count() const { return axis[kAxisX].gyro_count(); }
  [[nodiscard]] double dt_s() const { return axis[kAxisX].dt_s; }
  [[nodiscard]] bool axes_share_model() const;
  /// No mounting, or every gyro's is the identity.
  [[nodiscard]] bool aligned() const;
};

/// Empty when usable, else a message naming the axis and the key.
[[nodiscard]] std::string validate(const BoardModel& model);

/// True when every row and column holds one entry of +-1 and zeros elsewhere.
[[nodiscard]] bool is_signed_permutation(const Mounting& m);
/// The signed permutation nearest a transfer matrix K (chip output per board rate): each chip axis
/// reads the board axis of its row's largest entry, with that entry's sign; returned as the
/// mounting (rate_board = M rate_chip). nullopt when two chip axes claim one board axis. For a
/// mounting M near a rotation, pass M^T.
[[nodiscard]] std::optional<Mounting> nearest_signed_permutation(const Eigen::Matrix3d& transfer);
/// "+x+y+z" style: for board x, y, z in turn, the signed chip axis it reads. A mounting that is
/// not a signed permutation is named "matrix".
[[nodiscard]] std::string mounting_name(const Mounting& m);
/// The inverse of mounting_name for signed permutations ("-y-x-z"); nullopt when malformed.
[[nodiscard]] std::optional<Mounting> parse_mounting(std::string_view name);

/// A signed permutation as one byte, as housekeeping v2 carries it (docs/protocol.md):
/// (p << 3) | signs, where p indexes the permutations xyz, xzy, yxz, yzx, zxy, zyx (board axis r
/// reads chip axis p[r]) and bit r of signs is set when board axis r reads it negated.
/// nullopt for a mounting that is not a signed permutation.
[[nodiscard]] std::optional<std::uint8_t> mounting_code(const Mounting& m);
/// The inverse; nullopt for a byte that is not a code (p > 5).
[[nodiscard]] std::optional<Mounting> mounting_from_code(std::uint8_t code);

/// Board axis `axis` of one chip, row `axis` of m times the chip's three readings. Zero entries
/// are skipped, so a signed permutation moves one value exactly and a gap on one chip axis stays
/// on the board axis that reads it.
template <typename ChipReading>
[[nodiscard]] double board_axis(const Mounting& m, int axis, ChipReading chip_axis) {
  double v = 0.0;
  for (int c = 0; c < 3; ++c)
    if (const double k = m(axis, c); k != 0.0) v += k * chip_axis(c);
  return v;
}

/// Rotates one row of readings, laid out [a * gyros + i] for the chip axes a = x, y, z, into
/// the board frame in place. A signed permutation only moves and negates values (exact).
void to_board_frame(std::span<const Mounting> mounting, int gyros, std::span<double> row);

}  // namespace gyrofuse::core
