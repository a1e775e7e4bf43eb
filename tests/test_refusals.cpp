// Refused frames explained: for every check a frame can fail, the decoder keeps the first
// refusal's offset, check and the rule it broke with what the frame says; a capture without a
// science frame still writes its statistics and says why in its error (docs/protocol.md).
#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>

#include "gyrofuse/link/archive.hpp"
#include "gyrofuse/link/capture.hpp"
#include "gyrofuse/link/decoder.hpp"
#include "gyrofuse/link/protocol.hpp"
#include "process.hpp"

using namespace gyrofuse;
namespace fs = std::filesystem;

namespace {

link::ScienceFrame science(int n = 6, int m = 10) {
  link::ScienceFrame f;
  f.n_gyros = static_cast<std::uint8_t>(n);
  f.m_samples = static_cast<std::uint16_t>(m);
  f.period_us = 10000;
  f.lsb_dps = 0.00875f;
  f.temperature_centi_c.assign(static_cast<std::size_t>(n), 2500);
  f.raw_counts.assign(static_cast<std::size_t>(m * n * 3), 1);
  return f;
}

/// A frame's CRC made right again after a field was changed: the frame is CRC-valid, so only
/// the changed field can refuse it.
std::vector<std::uint8_t> with_crc(std::vector<std::uint8_t> frame) {
  const std::uint16_t crc = link::crc16_ibm3740(std::span<const std::uint8_t>(frame.data() + 4, frame.size() - 6));
  frame[frame.size() - 2] = static_cast<std::uint8_t>(crc >> 8);
  frame[frame.size() - 1] = static_cast<std::uint8_t>(crc);
  return frame;
}

constexpr std::size_t kUser = 4 + 6 + 6;  ///< marker, primary header, CUC time

link::Housekeeping housekeeping() {
  link::Housekeeping h;
  h.n_gyros = 2;
  h.sigma_dps = {0.5f, 0.6f};
  h.q_bias_dps2 = {1e-9f, 2e-9f};
  h.p0_bias_dps2 = {0.01f, 0.02f};
  return h;
}

std::optional<link::FirstRefusal> first_refusal(const std::vector<std::uint8_t>& bytes) {
  link::Decoder d;
  d.push(bytes);
  d.finish();
  return d.first_refusal();
}

}  // namespace

// GIVEN a good frame and then a CRC-valid frame broken in one field, for each check WHEN decoded
// THEN the first refusal is at the broken frame's marker, at that check, and names the rule and
// what the frame says.
TEST(Refusals, EachCheckNamesItsRuleAndWhatTheFrameSays) {
  const std::vector<std::uint8_t> good = link::encode(science());
  struct Case {
    const char* name;
    std::vector<std::uint8_t> frame;
    link::RejectReason reason;
    std::vector<std::string> says;
  };
  std::vector<std::uint8_t> gyros17 = good, version = good, crc = good, apid = good, method = link::encode(housekeeping());
  gyros17[kUser + 1] = 17;
  version[4] |= 0x20;
  crc[kUser + 20] ^= 0xFF;
  apid[5] = 0x02;  // APID 0x102
  method[kUser + 50] = 9;  // the fusion method (user-data offset 50, docs/protocol.md)
  const std::vector<Case> cases = {
      {"17 gyros", with_crc(gyros17), link::RejectReason::kLength, {"1..16 gyros", "announces 17 gyros and 10 samples"}},
      {"header version", version, link::RejectReason::kHeader, {"version 0", "it says version 1"}},
      {"crc", crc, link::RejectReason::kCrc, {"CRC-16 0x", "computed"}},
      {"apid", with_crc(apid), link::RejectReason::kUnknownApid, {"APID 0x102"}},
      {"housekeeping method", with_crc(method), link::RejectReason::kLength, {"housekeeping:", "a fusion method code of 0..4"}}};
  for (const Case& c : cases) {
    std::vector<std::uint8_t> bytes = good;
    bytes.insert(bytes.end(), c.frame.begin(), c.frame.end());
    const std::optional<link::FirstRefusal> r = first_refusal(bytes);
    ASSERT_TRUE(r) << c.name;
    EXPECT_EQ(r->offset, good.size()) << c.name;
    EXPECT_EQ(r->reason, c.reason) << c.name << ": " << r->why;
    for (const std::string& s : c.says) EXPECT_NE(r->why.find(s), std::string::npos) << c.name << ": " << r->why;
  }
  EXPECT_FALSE(first_refusal(good));
}

// GIVEN a capture whose board sends only frames of 17 gyros WHEN decoded THEN exit 3, the message
// counts the refusals by cause and explains the first with its byte, and the statistics are
// written with the first refusal's offset, check and rule under `first_refused`.
TEST(Refusals, ACaptureWithoutAScienceFrameWritesItsStatisticsAndSaysWhy) {
  const fs::path dir = fs::temp_directory_path() / ("gyrofuse_refusals_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  fs::create_directories(dir);
  {
    link::ArchiveWriter archive(dir / link::kArchiveName);
    std::vector<std::uint8_t> frame = link::encode(science());
    frame[kUser + 1] = 17;
    frame = with_crc(frame);
    std::vector<std::uint8_t> bytes;
    for (int k = 0; k < 4; ++k) bytes.insert(bytes.end(), frame.begin(), frame.end());
    ASSERT_TRUE(archive.data(bytes) && archive.sync());
  }
  const fs::path stats = dir / "stats.json";
  const test::ShellResult r = test::shell(std::string(GYROFUSE_EXE) + " decode " + dir.string() + " --json " + stats.string());
  EXPECT_EQ(r.code, 3) << r.out;
  EXPECT_NE(r.out.find("no science frame decoded from"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("4 refused at the length check; the first, at byte 0, needs 1..16 gyros"), std::string::npos) << r.out;
  ASSERT_TRUE(fs::exists(stats)) << r.out;
  const nlohmann::json j = nlohmann::json::parse(std::ifstream(stats));
  EXPECT_EQ(j["frames_rejected_length"], 4);
  EXPECT_EQ(j["first_refused"]["check"], "length");
  EXPECT_EQ(j["first_refused"]["offset"], 0);
  EXPECT_NE(j["first_refused"]["why"].get<std::string>().find("announces 17 gyros"), std::string::npos);
}
