#pragma once
// Board protocol v1 (docs/protocol.md): attached sync marker 1A CF FC 1D, then a CCSDS Space
// Packet (CCSDS 133.0-B-2) with a CUC time secondary header and a CRC-16/IBM-3740 packet error
// control. All fields big-endian.
#include <array>
#include <cstdint>
#include <optional>
#include <span>
#include <string>
#include <vector>

namespace gyrofuse::link {

inline constexpr std::array<std::uint8_t, 4> kSyncMarker = {0x1A, 0xCF, 0xFC, 0x1D};
inline constexpr std::uint16_t kApidScience = 0x100;
inline constexpr std::uint16_t kApidHousekeeping = 0x101;
inline constexpr size_t kPrimaryHeaderBytes = 6;
inline constexpr size_t kSecondaryHeaderBytes = 6;  ///< CUC: 4 octets of s, 2 of 1/65536 s
inline constexpr size_t kCrcBytes = 2;
inline constexpr size_t kMaxPacketBytes = 65536;    ///< primary header + data field
inline constexpr int kMaxSamplesPerFrame = 1000;
inline constexpr size_t kHousekeepingTextBytes = 16;  ///< serial, firmware and gyro part, NUL-padded

/// CRC-16/IBM-3740 (CCITT-FALSE): poly 0x1021, init 0xFFFF, no reflection, xorout 0.
/// Check value of "123456789" is 0x29B1.
[[nodiscard]] std::uint16_t crc16_ibm3740(std::span<const std::uint8_t> bytes, std::uint16_t crc = 0xFFFF);

/// APID 0x100, sent once a second.
struct ScienceFrame {
  std::uint16_t sequence = 0;        ///< 14-bit CCSDS sequence count
  double board_time_s = 0.0;         ///< CUC time of the frame's last sample
  std::uint8_t n_gyros = 0;
  std::uint16_t m_samples = 0;
  std::uint32_t period_us = 0;
  float lsb_dps = 0.0f;              ///< deg/s per count
  std::uint16_t status = 0;
  std::vector<std::int16_t> temperature_centi_c;  ///< [N], 0.01 degC
  std::array<float, 3> fused_dps{};               ///< the board's fused rate at the frame time
  std::vector<std::int16_t> raw_counts;           ///< [M][N][3]

  /// Sample j was taken at T - (M - 1 - j) * period.
  [[nodiscard]] double sample_time_s(int j) const {
    return board_time_s - static_cast<double>(m_samples - 1 - j) * period_us * 1e-6;
  }
  /// Gyro i's temperature in degC; the frame's one reading applies to all of its samples.
  [[nodiscard]] double temperature_c(int gyro) const { return temperature_centi_c[static_cast<size_t>(gyro)] / 100.0; }
  [[nodiscard]] double rate_dps(int j, int gyro, int axis) const {
    return raw_counts[(static_cast<size_t>(j) * n_gyros + static_cast<size_t>(gyro)) * 3 + static_cast<size_t>(axis)] *
           static_cast<double>(lsb_dps);
  }
};

/// On-board fusion method codes carried by housekeeping.
enum class BoardMethod : std::uint8_t { kMean = 0, kBlue = 1, kKfSequential = 2, kKfBatch = 3, kKfDynamic = 4 };

/// APID 0x101, every 10 s and at start-up: identity and the on-board fusion's own model.
/// One board axis's part of the model in housekeeping version 2. At namespace scope: inside
/// Housekeeping, std::optional would test it for default construction before its default
/// member initializers are complete (clang refuses the emplace).
struct HousekeepingAxisModel {
  float rho_white = 0.0f, rho_bias = 0.0f;
  std::vector<float> sigma_dps, q_bias_dps2, p0_bias_dps2;  ///< [N]
};

/// Housekeeping version 3: the thermal compensation the firmware applies (core::ThermalModel).
struct HousekeepingThermal {
  float reference_c = 25.0f;
  std::vector<float> lag_s;   ///< [N]
  std::vector<float> coeff;   ///< [(axis * N + gyro) * 3 + k], c1..c3 in dps/degC^k
};

struct Housekeeping {
  std::uint16_t sequence = 0;
  double board_time_s = 0.0;
  std::string serial, firmware, gyro_part;  ///< at most 16 bytes each
  std::uint8_t n_gyros = 0;
  BoardMethod method = BoardMethod::kKfSequential;
  bool steady_state = false;
  bool float32 = true;
  std::uint32_t uptime_s = 0;
  float dt_s = 0.01f, rho_white = 0.0f, rho_bias = 0.0f, rate_ar_coeff = 1.0f, q_rate_dps2 = 0.0f, p0_rate_dps2 = 1.0f;
  std::vector<float> sigma_dps, q_bias_dps2, p0_bias_dps2;  ///< [N]; board axis x's in v2
  /// Format version: 2 adds the fields below, 3 the thermal block; 1 and 2 are still decoded.
  std::uint8_t version = 2;
  /// v2: the model of board axes y and z, where it differs from x's.
  using AxisModel = HousekeepingAxisModel;
  std::optional<std::array<AxisModel, 2>> axes_yz;
  /// v2: each gyro's mounting as a core::mounting_code; empty: every chip aligned.
  std::vector<std::uint8_t> mounting;
  /// v3: the firmware subtracts this thermal model before fusing; empty: it does not.
  std::optional<HousekeepingThermal> thermal;
};

/// User-data sizes implied by the counts.
[[nodiscard]] constexpr size_t science_user_bytes(size_t n, size_t m) { return 26 + 2 * n + 6 * m * n; }
[[nodiscard]] constexpr size_t housekeeping_user_bytes(size_t n) { return 81 + 12 * n; }  ///< version 1
/// Version 2: version 1's fields, then the y and z models (if given) and the mounting (if given).
[[nodiscard]] constexpr size_t housekeeping_v2_user_bytes(size_t n, bool axes_yz, bool mounted) {
  return housekeeping_user_bytes(n) + 1 + (axes_yz ? 2 * (8 + 12 * n) : 0) + 1 + (mounted ? n : 0);
}

/// Version 3: version 2's fields, a flag, then the thermal block when present.
[[nodiscard]] constexpr size_t housekeeping_v3_user_bytes(size_t n, bool axes_yz, bool mounted, bool thermal) {
  return housekeeping_v2_user_bytes(n, axes_yz, mounted) + 1 + (thermal ? 4 + 4 * n + 36 * n : 0);
}

/// Encodes a complete frame: marker, primary header, CUC time, user data and CRC.
[[nodiscard]] std::vector<std::uint8_t> encode(const ScienceFrame& frame);
[[nodiscard]] std::vector<std::uint8_t> encode(const Housekeeping& hk);

}  // namespace gyrofuse::link
