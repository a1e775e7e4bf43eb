#include "gyrofuse/serialio/protocol.hpp"

#include <bit>
#include <cmath>
#include <cstring>
#include <stdexcept>

namespace gyrofuse::io {

namespace {

constexpr std::array<std::uint16_t, 256> make_crc_table() {
  std::array<std::uint16_t, 256> t{};
  for (int i = 0; i < 256; ++i) {
    std::uint16_t c = static_cast<std::uint16_t>(i << 8);
    for (int b = 0; b < 8; ++b) c = static_cast<std::uint16_t>((c & 0x8000) ? (c << 1) ^ 0x1021 : (c << 1));
    t[static_cast<size_t>(i)] = c;
  }
  return t;
}
constexpr auto kCrcTable = make_crc_table();

struct Writer {
  std::vector<std::uint8_t>& out;
  void u8(std::uint8_t v) { out.push_back(v); }
  void u16(std::uint16_t v) {
    out.push_back(static_cast<std::uint8_t>(v >> 8));
    out.push_back(static_cast<std::uint8_t>(v));
  }
  void u32(std::uint32_t v) {
    u16(static_cast<std::uint16_t>(v >> 16));
    u16(static_cast<std::uint16_t>(v));
  }
  void i16(std::int16_t v) { u16(static_cast<std::uint16_t>(v)); }
  void f32(float v) { u32(std::bit_cast<std::uint32_t>(v)); }
  void text(const std::string& s, size_t width) {
    for (size_t i = 0; i < width; ++i) out.push_back(i < s.size() ? static_cast<std::uint8_t>(s[i]) : 0);
  }
};

/// Wraps user data into marker + primary header + CUC + data + CRC.
std::vector<std::uint8_t> packet(std::uint16_t apid, std::uint16_t sequence, double time_s,
                                 const std::vector<std::uint8_t>& user) {
  const size_t data_field = kSecondaryHeaderBytes + user.size() + kCrcBytes;
  if (kPrimaryHeaderBytes + data_field > kMaxPacketBytes) throw std::invalid_argument("packet exceeds 64 KiB");
  std::vector<std::uint8_t> out(kSyncMarker.begin(), kSyncMarker.end());
  out.reserve(4 + kPrimaryHeaderBytes + data_field);
  Writer w{out};
  w.u16(static_cast<std::uint16_t>((0u << 13) | (0u << 12) | (1u << 11) | (apid & 0x7FFu)));  // version 0, TM, sec hdr
  w.u16(static_cast<std::uint16_t>((3u << 14) | (sequence & 0x3FFFu)));                      // unsegmented
  w.u16(static_cast<std::uint16_t>(data_field - 1));
  const double whole = std::floor(time_s);
  w.u32(static_cast<std::uint32_t>(whole));
  w.u16(static_cast<std::uint16_t>(std::lround((time_s - whole) * 65536.0) & 0xFFFF));
  out.insert(out.end(), user.begin(), user.end());
  w.u16(crc16_ibm3740(std::span<const std::uint8_t>(out).subspan(4)));
  return out;
}

}  // namespace

std::uint16_t crc16_ibm3740(std::span<const std::uint8_t> bytes, std::uint16_t crc) {
  for (std::uint8_t b : bytes) crc = static_cast<std::uint16_t>((crc << 8) ^ kCrcTable[((crc >> 8) ^ b) & 0xFF]);
  return crc;
}

std::vector<std::uint8_t> encode(const ScienceFrame& f) {
  const size_t n = f.n_gyros, m = f.m_samples;
  if (n < 1 || n > 16 || m < 1 || m > kMaxSamplesPerFrame || f.temperature_centi_c.size() != n ||
      f.raw_counts.size() != m * n * 3)
    throw std::invalid_argument("science frame: inconsistent N, M or array sizes");
  std::vector<std::uint8_t> user;
  user.reserve(science_user_bytes(n, m));
  Writer w{user};
  w.u8(1);
  w.u8(f.n_gyros);
  w.u16(f.m_samples);
  w.u32(f.period_us);
  w.f32(f.lsb_dps);
  w.u16(f.status);
  for (auto t : f.temperature_centi_c) w.i16(t);
  for (float v : f.fused_dps) w.f32(v);
  for (auto c : f.raw_counts) w.i16(c);
  return packet(kApidScience, f.sequence, f.board_time_s, user);
}

std::vector<std::uint8_t> encode(const Housekeeping& h) {
  const size_t n = h.n_gyros;
  if (n < 1 || n > 16 || h.sigma_dps.size() != n || h.q_bias_dps2.size() != n || h.p0_bias_dps2.size() != n)
    throw std::invalid_argument("housekeeping: inconsistent N or model sizes");
  std::vector<std::uint8_t> user;
  Writer w{user};
  w.u8(1);
  w.text(h.serial, 16);
  w.text(h.firmware, 16);
  w.text(h.gyro_part, 16);
  w.u8(h.n_gyros);
  w.u8(static_cast<std::uint8_t>(h.method));
  w.u8(static_cast<std::uint8_t>((h.steady_state ? 1 : 0) | (h.float32 ? 2 : 0)));
  w.u8(0);
  w.u32(h.uptime_s);
  for (float v : {h.dt_s, h.rho_white, h.rho_bias, h.rate_ar_coeff, h.q_rate_dps2, h.p0_rate_dps2}) w.f32(v);
  for (float v : h.sigma_dps) w.f32(v);
  for (float v : h.q_bias_dps2) w.f32(v);
  for (float v : h.p0_bias_dps2) w.f32(v);
  return packet(kApidHousekeeping, h.sequence, h.board_time_s, user);
}

}  // namespace gyrofuse::io
