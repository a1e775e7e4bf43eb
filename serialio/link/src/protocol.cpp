#include "gyrofuse/link/protocol.hpp"

#include "packet_layout.hpp"

#include <cmath>

#include "gyrofuse/base/error.hpp"

namespace gyrofuse::link {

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

/// Wraps user data into marker + primary header + CUC + data + CRC.
std::vector<std::uint8_t> packet(std::uint16_t apid, std::uint16_t sequence, double time_s,
                                 const std::vector<std::uint8_t>& user) {
  const size_t data_field = kSecondaryHeaderBytes + user.size() + kCrcBytes;
  if (kPrimaryHeaderBytes + data_field > kMaxPacketBytes) throw_bad_input("packet exceeds 64 KiB");
  std::vector<std::uint8_t> out(kSyncMarker.begin(), kSyncMarker.end());
  out.reserve(4 + kPrimaryHeaderBytes + data_field);
  detail::FieldWriter w(out);
  detail::PrimaryHeader header;
  header.apid = apid;
  header.sequence = sequence;
  header.data_length = static_cast<std::uint16_t>(data_field - 1);
  detail::primary_header_layout(w, header);
  const double whole = std::floor(time_s);
  const detail::TimeCode time{static_cast<std::uint32_t>(whole),
                              static_cast<std::uint16_t>(std::lround((time_s - whole) * 65536.0) & 0xFFFF)};
  detail::time_code_layout(w, time);
  out.insert(out.end(), user.begin(), user.end());
  w.u16({"packet_error_control"}, crc16_ibm3740(std::span<const std::uint8_t>(out).subspan(4)));
  return out;
}

}  // namespace

std::uint16_t crc16_ibm3740(std::span<const std::uint8_t> bytes, std::uint16_t crc) {
  for (std::uint8_t b : bytes) crc = static_cast<std::uint16_t>((crc << 8) ^ kCrcTable[((crc >> 8) ^ b) & 0xFF]);
  return crc;
}

std::vector<std::uint8_t> encode(const ScienceFrame& f) {
  std::vector<std::uint8_t> user;
  user.reserve(science_user_bytes(f.n_gyros, f.m_samples));
  detail::FieldWriter w(user);
  detail::science_layout(w, f);
  if (!w.ok()) throw_bad_input("science frame: inconsistent N, M or array sizes");
  return packet(kApidScience, f.sequence, f.board_time_s, user);
}

std::vector<std::uint8_t> encode(const Housekeeping& h) {
  std::vector<std::uint8_t> user;
  user.reserve(housekeeping_user_bytes(h.n_gyros));
  detail::FieldWriter w(user);
  detail::housekeeping_layout(w, h);
  if (!w.ok()) throw_bad_input("housekeeping: inconsistent N or model sizes");
  return packet(kApidHousekeeping, h.sequence, h.board_time_s, user);
}

}  // namespace gyrofuse::link
