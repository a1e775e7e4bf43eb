#include "gyrofuse/core/board.hpp"

#include <Eigen/LU>
#include <cmath>

namespace gyrofuse::core {

namespace {
constexpr char kAxisNames[] = "xyz";
constexpr int kPermutations[6][3] = {{0, 1, 2}, {0, 2, 1}, {1, 0, 2}, {1, 2, 0}, {2, 0, 1}, {2, 1, 0}};
}  // namespace

std::optional<std::uint8_t> mounting_code(const Mounting& m) {
  if (!is_signed_permutation(m)) return std::nullopt;
  for (std::uint8_t p = 0; p < 6; ++p) {
    unsigned signs = 0;
    bool match = true;
    for (int r = 0; r < 3 && match; ++r) {
      const double v = m(r, kPermutations[p][r]);
      match = v != 0.0;
      signs |= v < 0.0 ? 1u << r : 0u;
    }
    if (match) return static_cast<std::uint8_t>((p << 3) | signs);
  }
  return std::nullopt;
}

std::optional<Mounting> mounting_from_code(std::uint8_t code) {
  const int p = code >> 3;
  if (p > 5) return std::nullopt;
  Mounting m = Mounting::Zero();
  for (int r = 0; r < 3; ++r) m(r, kPermutations[p][r]) = (code >> r) & 1u ? -1.0 : 1.0;
  return m;
}

BoardModel BoardModel::uniform(const ArrayModel& model) {
  BoardModel b;
  b.axis.fill(model);
  return b;
}

bool BoardModel::axes_share_model() const { return axis[kAxisX] == axis[kAxisY] && axis[kAxisX] == axis[kAxisZ]; }

bool BoardModel::aligned() const {
  for (const Mounting& m : mounting)
    if (m != Mounting::Identity()) return false;
  return true;
}

std::string validate(const BoardModel& b) {
  for (int a = 0; a < kBoardAxes; ++a) {
    const ArrayModel& m = b.axis[static_cast<size_t>(a)];
    if (std::string err = validate(m); !err.empty()) return std::string("axis ") + kAxisNames[a] + ": " + err;
    if (m.gyro_count() != b.gyro_count())
      return std::string("axis ") + kAxisNames[a] + " has " + std::to_string(m.gyro_count()) + " gyros, axis x has " +
             std::to_string(b.gyro_count());
    if (m.dt_s != b.dt_s()) return std::string("axis ") + kAxisNames[a] + ": dt_s differs from axis x";
  }
  if (!b.mounting.empty() && static_cast<int>(b.mounting.size()) != b.gyro_count())
    return "mounting has " + std::to_string(b.mounting.size()) + " entries, the model has " +
           std::to_string(b.gyro_count()) + " gyros";
  for (size_t i = 0; i < b.mounting.size(); ++i) {
    const Mounting& m = b.mounting[i];
    if (!m.allFinite()) return "mounting[" + std::to_string(i) + "] is not finite";
    // A singular or near-singular map would turn one chip's noise into an unbounded board error.
    if (std::abs(m.determinant()) < 0.5) return "mounting[" + std::to_string(i) + "] is singular or nearly so (|det| < 0.5)";
  }
  if (!b.thermal.empty()) return validate(b.thermal, b.gyro_count());
  return {};
}

std::optional<Mounting> nearest_signed_permutation(const Eigen::Matrix3d& transfer) {
  Mounting m = Mounting::Zero();
  for (int r = 0; r < 3; ++r) {
    Eigen::Index c = 0;
    transfer.row(r).cwiseAbs().maxCoeff(&c);
    m(c, r) = transfer(r, c) < 0.0 ? -1.0 : 1.0;
  }
  if (!is_signed_permutation(m)) return std::nullopt;
  return m;
}

bool is_signed_permutation(const Mounting& m) {
  for (int r = 0; r < 3; ++r) {
    int nonzero_row = 0, nonzero_col = 0;
    for (int c = 0; c < 3; ++c) {
      if (m(r, c) != 0.0 && std::abs(m(r, c)) != 1.0) return false;
      nonzero_row += m(r, c) != 0.0;
      nonzero_col += m(c, r) != 0.0;
    }
    if (nonzero_row != 1 || nonzero_col != 1) return false;
  }
  return true;
}

std::string mounting_name(const Mounting& m) {
  if (!is_signed_permutation(m)) return "matrix";
  std::string name;
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c)
      if (m(r, c) != 0.0) {
        name.push_back(m(r, c) > 0 ? '+' : '-');
        name.push_back(kAxisNames[c]);
      }
  return name;
}

std::optional<Mounting> parse_mounting(std::string_view name) {
  if (name.size() != 6) return std::nullopt;
  Mounting m = Mounting::Zero();
  for (int r = 0; r < 3; ++r) {
    const char sign = name[static_cast<size_t>(2 * r)], axis = name[static_cast<size_t>(2 * r + 1)];
    if ((sign != '+' && sign != '-') || axis < 'x' || axis > 'z') return std::nullopt;
    m(r, axis - 'x') = sign == '+' ? 1.0 : -1.0;
  }
  if (!is_signed_permutation(m)) return std::nullopt;
  return m;
}

void to_board_frame(std::span<const Mounting> mounting, int gyros, std::span<double> row) {
  const auto n = static_cast<size_t>(gyros);
  for (size_t i = 0; i < mounting.size(); ++i) {
    const double chip[3] = {row[i], row[n + i], row[2 * n + i]};
    for (size_t a = 0; a < 3; ++a)
      row[a * n + i] = board_axis(mounting[i], static_cast<int>(a), [&chip](int c) { return chip[c]; });
  }
}

}  // namespace gyrofuse::core
