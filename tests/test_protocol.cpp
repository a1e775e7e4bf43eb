// Protocol v1 and the streaming decoder: exact byte accounting under every kind of fault.
#include <gtest/gtest.h>

#include <bit>

#include <nlohmann/json.hpp>

#include <algorithm>
#include <cstdint>
#include <random>
#include <vector>

#include "gyrofuse/base/error.hpp"
#include "gyrofuse/link/decoder.hpp"
#include "gyrofuse/emulator/emulator.hpp"
#include "gyrofuse/formats/housekeeping_model.hpp"
#include "gyrofuse/link/protocol.hpp"

using namespace gyrofuse;
using link::LinkStats;

namespace {

link::ScienceFrame frame(std::uint16_t seq, int n = 6, int m = 100) {
  link::ScienceFrame f;
  f.sequence = seq;
  f.board_time_s = 1000.0 + seq;
  f.n_gyros = static_cast<std::uint8_t>(n);
  f.m_samples = static_cast<std::uint16_t>(m);
  f.period_us = 10000;
  f.lsb_dps = 0.00875f;
  f.temperature_centi_c.assign(static_cast<size_t>(n), 2512);
  f.fused_dps = {0.1f, -0.2f, 0.3f};
  for (int k = 0; k < m * n * 3; ++k) f.raw_counts.push_back(static_cast<std::int16_t>((k * 37 + seq) % 2000 - 1000));
  return f;
}

struct Stream {
  std::vector<std::uint8_t> bytes;
  std::vector<size_t> starts, sizes;  // of each frame
  void add(const std::vector<std::uint8_t>& f) {
    starts.push_back(bytes.size());
    sizes.push_back(f.size());
    bytes.insert(bytes.end(), f.begin(), f.end());
  }
};

Stream clean_stream(int frames) {
  Stream s;
  for (int k = 0; k < frames; ++k) s.add(link::encode(frame(static_cast<std::uint16_t>(k))));
  return s;
}

LinkStats decode(const std::vector<std::uint8_t>& bytes, size_t chunk = 0, std::vector<link::ScienceFrame>* out = nullptr) {
  link::Decoder d({[&](const link::ScienceFrame& f, std::uint64_t) {
                   if (out) out->push_back(f);
                 },
                 {}, {}});
  std::mt19937 rng(5);
  for (size_t pos = 0; pos < bytes.size();) {
    const size_t n = chunk ? std::min(bytes.size() - pos, 1 + rng() % chunk) : bytes.size();
    d.push(std::span<const std::uint8_t>(bytes.data() + pos, n));
    pos += n;
  }
  d.finish();
  const LinkStats s = d.stats();
  EXPECT_EQ(s.bytes_total, s.bytes_in_good_frames + s.bytes_skipped + s.bytes_rejected + s.bytes_truncated);
  return s;
}

}  // namespace

TEST(Protocol, CrcCheckValue) {
  const std::string check = "123456789";
  EXPECT_EQ(link::crc16_ibm3740(std::span<const std::uint8_t>(reinterpret_cast<const std::uint8_t*>(check.data()), check.size())), 0x29B1);
}

// The sliced CRC against the definition, one bit at a time (poly 0x1021, MSB first, init
// 0xFFFF), on every length from 0 to 40 bytes and at every offset within 8: each tail and
// alignment path of the 8-byte loop.
TEST(Protocol, CrcEqualsTheBitwiseDefinitionAtEveryLengthAndOffset) {
  auto bitwise = [](const std::uint8_t* p, std::size_t n) {
    std::uint16_t crc = 0xFFFF;
    for (std::size_t k = 0; k < n; ++k) {
      crc ^= static_cast<std::uint16_t>(p[k] << 8);
      for (int b = 0; b < 8; ++b) crc = static_cast<std::uint16_t>((crc & 0x8000) ? (crc << 1) ^ 0x1021 : (crc << 1));
    }
    return crc;
  };
  std::vector<std::uint8_t> bytes(48);
  std::uint32_t state = 12345;
  for (auto& b : bytes) b = static_cast<std::uint8_t>((state = state * 1664525u + 1013904223u) >> 24);
  for (std::size_t offset = 0; offset < 8; ++offset)
    for (std::size_t n = 0; n + offset <= 40; ++n)
      EXPECT_EQ(link::crc16_ibm3740(std::span<const std::uint8_t>(bytes.data() + offset, n)), bitwise(bytes.data() + offset, n)) << offset << " " << n;
}

TEST(Protocol, ScienceFrameLayoutAndRoundTrip) {
  const auto f = frame(77, 6, 100);
  const auto bytes = link::encode(f);
  // marker 4 + primary 6 + CUC 6 + user 26 + 2N + 6MN + CRC 2
  EXPECT_EQ(bytes.size(), 4u + 6 + 6 + link::science_user_bytes(6, 100) + 2);
  EXPECT_EQ(bytes[4], 0x09);  // version 0, TM, secondary header, APID 0x100 high bits
  EXPECT_EQ(bytes[5], 0x00);
  EXPECT_EQ(bytes[6] >> 6, 3);  // unsegmented
  std::vector<link::ScienceFrame> out;
  const LinkStats s = decode(bytes, 0, &out);
  ASSERT_EQ(out.size(), 1u);
  EXPECT_EQ(out[0].sequence, 77);
  EXPECT_EQ(out[0].raw_counts, f.raw_counts);
  EXPECT_EQ(out[0].fused_dps, f.fused_dps);
  EXPECT_NEAR(out[0].board_time_s, 1077.0, 1.0 / 65536);
  EXPECT_NEAR(out[0].sample_time_s(0), 1077.0 - 0.99, 1e-4);  // T - (M - 1 - j) * period
  EXPECT_EQ(s.bytes_in_good_frames, bytes.size());
}

TEST(Protocol, HousekeepingRoundTrip) {
  link::Housekeeping h;
  h.serial = "FM-042";
  h.firmware = "fw 3.1.4";
  h.gyro_part = "MPU-3300";
  h.n_gyros = 2;
  h.sigma_dps = {0.5f, 0.6f};
  h.q_bias_dps2 = {1e-9f, 2e-9f};
  h.p0_bias_dps2 = {0.01f, 0.02f};
  h.rho_white = 0.1f;
  const auto bytes = link::encode(h);
  std::optional<link::Housekeeping> got;
  link::Decoder d({{}, [&](const link::Housekeeping& x, std::uint64_t) { got = x; }, {}});
  d.push(bytes);
  d.finish();
  ASSERT_TRUE(got);
  EXPECT_EQ(got->serial, "FM-042");
  EXPECT_EQ(got->gyro_part, "MPU-3300");
  EXPECT_EQ(got->sigma_dps, h.sigma_dps);
  EXPECT_EQ(formats::model_from_housekeeping(*got).axis[core::kAxisZ].rho_white, static_cast<double>(0.1f));
}

// The layout is written once and run both ways: every field a board sends comes back, at the
// user-data offsets docs/protocol.md gives (N at 49, method 50, flags 51, uptime 53, dt 57).
TEST(Protocol, EveryHousekeepingFieldRoundTripsAtItsDocumentedOffset) {
  link::Housekeeping h;
  h.version = 1;  // the first 81 + 12 N octets of version 2 are the same
  h.serial = "SN\\7";
  h.firmware = "fw";
  h.gyro_part = "L3G4200D";
  h.n_gyros = 3;
  h.method = link::BoardMethod::kKfDynamic;
  h.steady_state = true;
  h.float32 = false;
  h.uptime_s = 0x01020304;
  h.dt_s = 0.0125f;
  h.rho_white = 0.25f;
  h.rho_bias = -0.125f;
  h.rate_ar_coeff = 0.999f;
  h.q_rate_dps2 = 3e-5f;
  h.p0_rate_dps2 = 2.5f;
  h.sigma_dps = {0.1f, 0.2f, 0.3f};
  h.q_bias_dps2 = {1e-9f, 2e-9f, 3e-9f};
  h.p0_bias_dps2 = {0.4f, 0.5f, 0.6f};
  const auto bytes = link::encode(h);
  const std::span<const std::uint8_t> user(bytes.data() + 16, link::housekeeping_user_bytes(3));
  EXPECT_EQ(user[49], 3);
  EXPECT_EQ(user[50], 4);
  EXPECT_EQ(user[51], 1);  // steady state, not float32
  EXPECT_EQ(user[53], 0x01);
  EXPECT_EQ(user[56], 0x04);
  std::uint32_t dt_bits = 0;
  for (int k = 0; k < 4; ++k) dt_bits = (dt_bits << 8) | user[static_cast<size_t>(57 + k)];
  EXPECT_EQ(std::bit_cast<float>(dt_bits), 0.0125f);
  link::Housekeeping got;
  ASSERT_TRUE(link::parse_housekeeping(user, got));
  EXPECT_EQ(got.serial, "SN\\\\7");  // a backslash is shown doubled
  EXPECT_EQ(got.gyro_part, h.gyro_part);
  EXPECT_EQ(got.method, h.method);
  EXPECT_EQ(got.steady_state, true);
  EXPECT_EQ(got.float32, false);
  EXPECT_EQ(got.uptime_s, h.uptime_s);
  for (auto [a, b] : {std::pair{got.dt_s, h.dt_s}, {got.rho_white, h.rho_white}, {got.rho_bias, h.rho_bias},
                      {got.rate_ar_coeff, h.rate_ar_coeff}, {got.q_rate_dps2, h.q_rate_dps2}, {got.p0_rate_dps2, h.p0_rate_dps2}})
    EXPECT_EQ(a, b);
  EXPECT_EQ(got.sigma_dps, h.sigma_dps);
  EXPECT_EQ(got.q_bias_dps2, h.q_bias_dps2);
  EXPECT_EQ(got.p0_bias_dps2, h.p0_bias_dps2);
  // One byte short, one byte long, or an unknown method code: not a housekeeping packet.
  EXPECT_FALSE(link::parse_housekeeping(user.first(user.size() - 1), got));
  std::vector<std::uint8_t> longer(user.begin(), user.end());
  longer.push_back(0);
  EXPECT_FALSE(link::parse_housekeeping(longer, got));
  std::vector<std::uint8_t> bad_method(user.begin(), user.end());
  bad_method[50] = 5;
  EXPECT_FALSE(link::parse_housekeeping(bad_method, got));
  // The encoder runs the same checks: a model of the wrong size is refused.
  h.sigma_dps.pop_back();
  EXPECT_THROW((void)link::encode(h), gyrofuse::Error);
}

// GIVEN a board with per-axis noise and two chips on the underside WHEN it announces its model
// in housekeeping version 2 THEN every axis's model and every mounting come back, at the
// documented offsets after version 1's fields; version 1 packets still decode, as one model for
// every axis and aligned chips; a mounting code that is not one (p > 5) is refused.
TEST(Protocol, HousekeepingVersionTwoCarriesPerAxisModelsAndMounting) {
  link::Housekeeping h;
  h.n_gyros = 3;
  h.sigma_dps = {0.1f, 0.2f, 0.3f};
  h.q_bias_dps2 = {1e-9f, 2e-9f, 3e-9f};
  h.p0_bias_dps2 = {0.4f, 0.5f, 0.6f};
  h.axes_yz = std::array<link::Housekeeping::AxisModel, 2>{
      link::Housekeeping::AxisModel{0.04f, 0.1f, {0.12f, 0.53f, 0.3f}, {1e-9f, 1e-9f, 1e-9f}, {0.1f, 0.1f, 0.1f}},
      link::Housekeeping::AxisModel{0.0f, 0.2f, {0.4f, 0.41f, 0.42f}, {2e-9f, 2e-9f, 2e-9f}, {0.2f, 0.2f, 0.2f}}};
  const core::Mounting underside = *core::parse_mounting("-y-x-z");
  h.mounting = {*core::mounting_code(core::Mounting::Identity()), *core::mounting_code(underside), *core::mounting_code(underside)};
  EXPECT_EQ(h.mounting[1], (2 << 3) | 7);  // yxz, all three negated
  const auto bytes = link::encode(h);
  const std::span<const std::uint8_t> user(bytes.data() + 16, link::housekeeping_v2_user_bytes(3, true, true));
  EXPECT_EQ(user[0], 2);
  const size_t v1 = link::housekeeping_user_bytes(3);
  EXPECT_EQ(user[v1], 3);                    // the model gives 3 axes
  EXPECT_EQ(user[v1 + 1 + 2 * (8 + 36)], 1);  // the mounting follows
  EXPECT_EQ(user[v1 + 1 + 2 * (8 + 36) + 2], (2 << 3) | 7);
  link::Housekeeping got;
  ASSERT_TRUE(link::parse_housekeeping(user, got));
  const core::BoardModel m = formats::model_from_housekeeping(got);
  EXPECT_EQ(m.axis[core::kAxisX].sigma_dps, (std::vector<double>{0.1f, 0.2f, 0.3f}));
  EXPECT_EQ(m.axis[core::kAxisY].sigma_dps, (std::vector<double>{0.12f, 0.53f, 0.3f}));
  EXPECT_EQ(m.axis[core::kAxisY].rho_white, static_cast<double>(0.04f));
  EXPECT_EQ(m.axis[core::kAxisZ].q_bias_dps2, (std::vector<double>{2e-9f, 2e-9f, 2e-9f}));
  ASSERT_EQ(m.mounting.size(), 3u);
  EXPECT_EQ(m.mounting[0], core::Mounting::Identity());
  EXPECT_EQ(m.mounting[2], underside);
  for (std::uint8_t code = 0; code < 48; ++code) EXPECT_EQ(core::mounting_code(*core::mounting_from_code(code)), code);
  EXPECT_FALSE(core::mounting_from_code(48));

  std::vector<std::uint8_t> bad_code(user.begin(), user.end());
  bad_code.back() = 6 << 3;
  EXPECT_FALSE(link::parse_housekeeping(bad_code, got));
  EXPECT_FALSE(link::parse_housekeeping(user.first(user.size() - 1), got));

  h.version = 1;
  const auto old = link::encode(h);
  ASSERT_TRUE(link::parse_housekeeping(std::span(old).subspan(16, link::housekeeping_user_bytes(3)), got));
  const core::BoardModel from_v1 = formats::model_from_housekeeping(got);
  EXPECT_TRUE(from_v1.axes_share_model());
  EXPECT_TRUE(from_v1.mounting.empty());
}

// GIVEN a housekeeping packet with a valid CRC whose strings hold bytes that are not UTF-8
// (an odd byte in a serial number, a control character, a truncated sequence), WHEN it is
// decoded, THEN the strings show those bytes escaped, keep valid UTF-8 as it is, and serialise
// to JSON, which rejects invalid UTF-8.
TEST(Protocol, HousekeepingStringsThatAreNotUtf8AreShownEscaped) {
  link::Housekeeping h;
  h.serial = "FM\x94-1\\";
  h.firmware = "fw \xC2\xB0 \x01\xE2\x82";  // a degree sign, a control byte, a cut 3-byte sequence
  h.gyro_part = "MPU\xED\xA0\x80";        // an encoded surrogate is not UTF-8
  h.n_gyros = 1;
  h.sigma_dps = {0.5f};
  h.q_bias_dps2 = {1e-9f};
  h.p0_bias_dps2 = {0.01f};
  std::optional<link::Housekeeping> got;
  link::Decoder d({{}, [&](const link::Housekeeping& x, std::uint64_t) { got = x; }, {}});
  d.push(link::encode(h));
  d.finish();
  ASSERT_TRUE(got);
  EXPECT_EQ(got->serial, "FM\\x94-1\\\\");
  EXPECT_EQ(got->firmware, "fw \xC2\xB0 \\x01\\xE2\\x82");
  EXPECT_EQ(got->gyro_part, "MPU\\xED\\xA0\\x80");
  const nlohmann::json j = {{"serial", got->serial}, {"firmware", got->firmware}, {"part", got->gyro_part}};
  EXPECT_NO_THROW((void)j.dump());
}

TEST(Protocol, ChunkingDoesNotChangeTheResult) {
  const Stream s = clean_stream(30);
  const LinkStats whole = decode(s.bytes);
  for (size_t chunk : {1u, 3u, 17u, 1000u}) {
    const LinkStats split = decode(s.bytes, chunk);
    EXPECT_EQ(split.frames_good, whole.frames_good);
    EXPECT_EQ(split.bytes_in_good_frames, whole.bytes_in_good_frames);
  }
  EXPECT_EQ(whole.frames_good, 30u);
}

// GIVEN frame 3 with one flipped bit WHEN decoded THEN exactly that frame is rejected (CRC),
// its bytes up to frame 4's marker are rejected, the neighbours are intact, and one gap of one
// frame is counted.
TEST(Protocol, BitFlipCostsOneFrame) {
  Stream s = clean_stream(8);
  s.bytes[s.starts[3] + 100] ^= 0x10;
  const LinkStats r = decode(s.bytes, 7);
  EXPECT_EQ(r.frames_good, 7u);
  EXPECT_EQ(r.frames_rejected_crc, 1u);
  EXPECT_EQ(r.bytes_rejected, s.sizes[3]);
  EXPECT_EQ(r.bytes_skipped, 0u);
  EXPECT_EQ(r.sequence_gaps, 1u);
  EXPECT_EQ(r.frames_missing, 1u);
}

TEST(Protocol, DroppedByteCostsOneFrame) {
  Stream s = clean_stream(8);
  s.bytes.erase(s.bytes.begin() + static_cast<long>(s.starts[5] + 500));
  const LinkStats r = decode(s.bytes, 11);
  EXPECT_EQ(r.frames_good, 7u);
  EXPECT_EQ(r.bytes_rejected, s.sizes[5] - 1);
  EXPECT_EQ(r.frames_missing, 1u);
}

TEST(Protocol, InsertedBytesBetweenFramesAreSkipped) {
  Stream s = clean_stream(6);
  const std::vector<std::uint8_t> junk = {0x00, 0x1A, 0xCF, 0x55, 0xFF};
  s.bytes.insert(s.bytes.begin() + static_cast<long>(s.starts[2]), junk.begin(), junk.end());
  const LinkStats r = decode(s.bytes, 5);
  EXPECT_EQ(r.frames_good, 6u);
  EXPECT_EQ(r.bytes_skipped, junk.size());
  EXPECT_EQ(r.bytes_rejected, 0u);
  EXPECT_EQ(r.sequence_gaps, 0u);
}

TEST(Protocol, InsertedByteInsideAFrameCostsThatFrame) {
  Stream s = clean_stream(6);
  s.bytes.insert(s.bytes.begin() + static_cast<long>(s.starts[4] + 40), 0x42);
  const LinkStats r = decode(s.bytes, 13);
  EXPECT_EQ(r.frames_good, 5u);
  EXPECT_EQ(r.bytes_rejected, s.sizes[4] + 1);
}

TEST(Protocol, CorruptHeaderAndInconsistentLengthAreRejectedByKind) {
  Stream s = clean_stream(6);
  s.bytes[s.starts[1] + 4] |= 0x20;  // version 1
  s.bytes[s.starts[3] + 4 + 6 + 6 + 1] = 7;  // N = 7 does not match the length
  const LinkStats r = decode(s.bytes);
  EXPECT_EQ(r.frames_good, 4u);
  EXPECT_EQ(r.frames_rejected_header, 1u);
  EXPECT_EQ(r.frames_rejected_length, 1u);
  EXPECT_EQ(r.bytes_rejected, s.sizes[1] + s.sizes[3]);
}

TEST(Protocol, TruncatedTailIsCountedAsTruncated) {
  Stream s = clean_stream(4);
  s.bytes.resize(s.starts[3] + 250);
  const LinkStats r = decode(s.bytes, 9);
  EXPECT_EQ(r.frames_good, 3u);
  EXPECT_EQ(r.bytes_truncated, 250u);
}

TEST(Protocol, SequenceCountWrapsAt14Bits) {
  std::vector<std::uint8_t> bytes;
  for (std::uint16_t seq : {16381, 16382, 16383, 0, 1, 3}) {
    const auto f = link::encode(frame(seq));
    bytes.insert(bytes.end(), f.begin(), f.end());
  }
  const LinkStats r = decode(bytes);
  EXPECT_EQ(r.frames_good, 6u);
  EXPECT_EQ(r.sequence_gaps, 1u);  // only 1 -> 3
  EXPECT_EQ(r.frames_missing, 1u);
}

// Random bit flips, drops and inserts (seeded) into frames other than the last: every touched
// frame is lost and counted as missing, every untouched one decodes.
TEST(Protocol, RandomFaultsKeepTheAccountingExact) {
  for (std::uint64_t seed : {1u, 2u, 3u}) {
    const Stream s = clean_stream(40);
    std::mt19937_64 rng(seed);
    std::vector<bool> touched(40, false);
    std::vector<std::uint8_t> wire;
    for (size_t f = 0; f < 40; ++f) {
      std::vector<std::uint8_t> bytes(s.bytes.begin() + static_cast<long>(s.starts[f]),
                                      s.bytes.begin() + static_cast<long>(s.starts[f] + s.sizes[f]));
      if (f + 1 < 40 && rng() % 3 == 0) {
        touched[f] = true;
        const size_t at = rng() % bytes.size();
        switch (rng() % 3) {
          case 0: bytes[at] ^= static_cast<std::uint8_t>(1u << (rng() % 8)); break;
          case 1: bytes.erase(bytes.begin() + static_cast<long>(at)); break;
          default: bytes.insert(bytes.begin() + static_cast<long>(at), static_cast<std::uint8_t>(rng())); break;
        }
      }
      wire.insert(wire.end(), bytes.begin(), bytes.end());
    }
    const auto lost = static_cast<std::uint64_t>(std::count(touched.begin(), touched.end(), true));
    ASSERT_GT(lost, 3u);
    // Frames lost before the first good one leave no sequence gap to see.
    std::uint64_t leading = 0;
    while (touched[leading]) ++leading;
    const LinkStats r = decode(wire, 777);
    EXPECT_EQ(r.frames_good, 40u - lost) << "seed " << seed;
    EXPECT_EQ(r.frames_missing, lost - leading) << "seed " << seed;
    EXPECT_EQ(r.bytes_truncated, 0u);
  }
}
