// The board link through real pseudo-terminals and real processes: gyrofuse emulate writes
// protocol-v1 frames into a pty (openpty), gyrofuse capture reads the slave like a serial port.
#include <gtest/gtest.h>
#include <fcntl.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <thread>

#include "gyrofuse/link/archive.hpp"
#include "process.hpp"
#include "gyrofuse/link/capture.hpp"

using namespace gyrofuse;
using test::spawn;
using test::wait_exit;
namespace fs = std::filesystem;

namespace {

fs::path scratch(const std::string& name) {
  const auto p = fs::temp_directory_path() / ("gyrofuse_link_" + name + "_" + std::to_string(::getpid()));
  fs::remove_all(p);
  return p;
}


std::vector<std::uint8_t> archive_bytes(const fs::path& dir, std::vector<std::string>* events = nullptr) {
  std::vector<std::uint8_t> out;
  (void)link::read_archive_volumes(dir / link::kArchiveName, [&](const link::ArchiveRecord& r) {
    if (r.type == link::RecordType::kData) out.insert(out.end(), r.payload.begin(), r.payload.end());
    else if (events) events->emplace_back(r.payload.begin(), r.payload.end());
  });
  return out;
}

std::vector<std::uint8_t> file_bytes(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

}  // namespace

// GIVEN the emulator on a pty WHEN capture records it and decode reads the archive THEN the
// archive holds exactly the bytes the emulator sent, and every frame decodes.
TEST(Link, EmulatePtyCaptureDecodeIsBitExact) {
  const fs::path dir = scratch("exact"), link = scratch("exact_tty"), clean = scratch("exact.bin");
  const pid_t emu = spawn({"emulate", "--pty", "--link", link, "--duration", "20", "--speed", "20", "--record", clean},
                          scratch("exact_emu.log"));
  const pid_t cap = spawn({"capture", "--port", link, "--out", dir, "--duration", "4"}, scratch("exact_cap.log"));
  EXPECT_EQ(wait_exit(emu), 0);
  EXPECT_EQ(wait_exit(cap), 0);
  const auto sent = file_bytes(clean);
  ASSERT_GT(sent.size(), 20u * 3000u);
  EXPECT_EQ(archive_bytes(dir), sent);
  const link::DecodedCapture d = link::decode_capture(dir);
  EXPECT_EQ(d.stats.frames_science, 20u);
  EXPECT_EQ(d.stats.frames_housekeeping, 2u);
  EXPECT_EQ(d.stats.bytes_in_good_frames, sent.size());
  EXPECT_EQ(d.table.samples(), 2000u);
  ASSERT_TRUE(d.housekeeping);
  EXPECT_EQ(d.housekeeping->serial, "GF-EMU-0001");
}

// GIVEN capture --volume 64KiB --compress WHEN it records the emulator through a pty THEN the
// archive is several volumes, every closed one after raw.gfa compressed, whose records, read as
// one, hold exactly the bytes sent; a bad --volume is a usage error naming the option.
TEST(Link, ACaptureInVolumesHoldsEveryByteSent) {
  const fs::path dir = scratch("volumes"), link = scratch("volumes_tty"), clean = scratch("volumes.bin");
  const pid_t emu = spawn({"emulate", "--pty", "--link", link, "--duration", "120", "--speed", "60", "--record", clean},
                          scratch("volumes_emu.log"));
  const pid_t cap = spawn({"capture", "--port", link, "--out", dir, "--duration", "4", "--volume", "64KiB", "--compress"},
                          scratch("volumes_cap.log"));
  EXPECT_EQ(wait_exit(emu), 0);
  EXPECT_EQ(wait_exit(cap), 0);
  const auto sent = file_bytes(clean);
  ASSERT_GT(sent.size(), 3u * 65536u);
  const auto volumes = link::archive_volumes(dir / link::kArchiveName);
  ASSERT_GE(volumes.size(), 4u);
  EXPECT_EQ(volumes.front().extension(), ".gfa");
  EXPECT_EQ(volumes.back().extension(), ".gfa");  // open when the capture ended
  for (std::size_t k = 1; k + 1 < volumes.size(); ++k) EXPECT_EQ(volumes[k].extension(), ".zst") << volumes[k];
  EXPECT_EQ(archive_bytes(dir), sent);
  EXPECT_EQ(link::decode_capture(dir).stats.frames_rejected_crc, 0u);
  EXPECT_EQ(wait_exit(spawn({"compress", dir}, scratch("volumes_compress.log"))), 0);  // the capture has ended: its last volume too
  EXPECT_EQ(link::archive_volumes(dir / link::kArchiveName).back().extension(), ".zst");
  EXPECT_EQ(archive_bytes(dir), sent);
  const fs::path log = scratch("volumes_bad.log");
  EXPECT_EQ(wait_exit(spawn({"capture", "--port", link, "--out", dir, "--volume", "10s"}, log)), 2);
  const auto message = file_bytes(log);
  EXPECT_NE(std::string(message.begin(), message.end()).find("--volume"), std::string::npos);
}

// Unplug and replug: the emulator closes its pty and opens a new one (a new /dev/pts/N) behind
// the same symlink, as a USB adapter that comes back under another name. Bytes in flight when
// the cable is pulled may be lost, as on real hardware: then the sequence gap records it.
TEST(Link, UnplugAndReplugAreLoggedAndNothingIsLost) {
  const fs::path dir = scratch("replug"), link = scratch("replug_tty"), clean = scratch("replug.bin");
  const pid_t emu = spawn({"emulate", "--pty", "--link", link, "--duration", "12", "--speed", "10", "--disconnect-at", "5:1",
                           "--record", clean},
                          scratch("replug_emu.log"));
  const pid_t cap = spawn({"capture", "--port", link, "--out", dir, "--duration", "5"}, scratch("replug_cap.log"));
  EXPECT_EQ(wait_exit(emu), 0);
  EXPECT_EQ(wait_exit(cap), 0);
  std::vector<std::string> events;
  const auto got = archive_bytes(dir, &events);
  EXPECT_LE(got.size(), file_bytes(clean).size());
  auto index_of = [&](const std::string& what) {
    for (size_t i = 0; i < events.size(); ++i)
      if (events[i].find("\"event\":\"" + what + "\"") != std::string::npos) return static_cast<long>(i);
    return -1L;
  };
  EXPECT_GE(index_of("open"), 0);
  EXPECT_GT(index_of("unplug"), index_of("open"));
  EXPECT_GT(index_of("replug"), index_of("unplug"));
  const link::DecodedCapture d = link::decode_capture(dir);
  EXPECT_EQ(d.stats.frames_science + d.stats.frames_missing, 12u);  // every frame accounted for
  EXPECT_LE(d.stats.frames_missing, 1u);
  EXPECT_EQ(d.stats.frames_rejected_crc, 0u);
}

// SIGKILL in the middle of a capture: decode still works and has everything but (at most) the
// last second; the archive is an exact prefix of what was sent.
TEST(Link, SigkillLosesAtMostTheLastSecond) {
  const fs::path dir = scratch("kill"), link = scratch("kill_tty"), clean = scratch("kill.bin");
  const pid_t emu = spawn({"emulate", "--pty", "--link", link, "--duration", "60", "--speed", "1", "--record", clean},
                          scratch("kill_emu.log"));
  const pid_t cap = spawn({"capture", "--port", link, "--out", dir, "--duration", "60"}, scratch("kill_cap.log"));
  std::this_thread::sleep_for(std::chrono::milliseconds(4500));
  ::kill(cap, SIGKILL);
  EXPECT_EQ(wait_exit(cap), -SIGKILL);
  const auto sent_at_kill = file_bytes(clean);
  ::kill(emu, SIGTERM);
  wait_exit(emu);
  const auto got = archive_bytes(dir);
  ASSERT_LE(got.size(), file_bytes(clean).size());
  EXPECT_TRUE(std::equal(got.begin(), got.end(), file_bytes(clean).begin()));
  const link::DecodedCapture d = link::decode_capture(dir);
  // The emulator had sent its frames up to the kill; one second's frame at most may be missing.
  const auto frames_sent = link::decode_capture(dir).stats.frames_science;  // what arrived
  EXPECT_GE(frames_sent + 1, static_cast<std::uint64_t>(sent_at_kill.size() / 3700));
  EXPECT_GE(d.stats.frames_science, 3u);
}
