#include "gyrofuse/link/protocol.hpp"

#include "packet_layout.hpp"

#include <cmath>

#include "gyrofuse/base/error.hpp"

namespace gyrofuse::link {

namespace {

/// Slicing-by-8 tables of CRC-16/IBM-3740 (poly 0x1021, MSB first): t[0][i] is the CRC
/// register after byte i, t[k][i] after byte i and k zero bytes, so that 8 bytes cost 8
/// independent lookups instead of a chain of 8 dependent ones (a day's archive is read twice
/// by a report).
using CrcTables = std::array<std::array<std::uint16_t, 256>, 8>;
constexpr CrcTables make_crc_tables() {
  CrcTables t{};
  for (int i = 0; i < 256; ++i) {
    std::uint16_t c = static_cast<std::uint16_t>(i << 8);
    for (int b = 0; b < 8; ++b) c = static_cast<std::uint16_t>((c & 0x8000) ? (c << 1) ^ 0x1021 : (c << 1));
    t[0][static_cast<size_t>(i)] = c;
  }
  for (size_t k = 1; k < 8; ++k)
    for (size_t i = 0; i < 256; ++i) {
      const std::uint16_t prev = t[k - 1][i];
      t[k][i] = static_cast<std::uint16_t>((prev << 8) ^ t[0][prev >> 8]);
    }
  return t;
}
constexpr CrcTables kCrc = make_crc_tables();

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
  const std::uint8_t* p = bytes.data();
  std::size_t left = bytes.size();
  for (; left >= 8; left -= 8, p += 8) {
    const unsigned x = crc ^ ((static_cast<unsigned>(p[0]) << 8) | p[1]);  // the register meets the first two bytes
    crc = static_cast<std::uint16_t>(kCrc[7][x >> 8] ^ kCrc[6][x & 0xFF] ^ kCrc[5][p[2]] ^ kCrc[4][p[3]] ^ kCrc[3][p[4]] ^
                                     kCrc[2][p[5]] ^ kCrc[1][p[6]] ^ kCrc[0][p[7]]);
  }
  for (; left > 0; --left, ++p) crc = static_cast<std::uint16_t>((crc << 8) ^ kCrc[0][((crc >> 8) ^ *p) & 0xFF]);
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
