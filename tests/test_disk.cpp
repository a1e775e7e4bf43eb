// What a capture does when the disk refuses to write (ENOSPC, EFBIG, EIO), tested without root
// through RLIMIT_FSIZE, which fails a write past the limit with EFBIG; and the advisory lock
// that keeps two captures out of one archive.
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/resource.h>
#include <unistd.h>

#include <chrono>
#include <csignal>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <thread>

#include "gyrofuse/link/capture.hpp"
#include "gyrofuse/formats/model_json.hpp"
#include "gyrofuse/emulator/playback.hpp"
#include "process.hpp"

namespace fs = std::filesystem;
using namespace gyrofuse;

namespace {

/// A fresh path in this run's scratch directory: whatever was there is removed.
fs::path scratch(const std::string& name) {
  const fs::path d = fs::temp_directory_path() / ("gyrofuse_disk_" + std::to_string(::getpid())) / name;
  fs::remove_all(d);
  fs::create_directories(d.parent_path());
  return d;
}

std::string read_text(const fs::path& p) {
  std::ifstream in(p);
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

/// gyrofuse with RLIMIT_FSIZE set in the child before exec: no file it writes may pass `bytes`.
pid_t spawn_with_file_limit(std::vector<std::string> args, rlim_t bytes, const fs::path& log) {
  return test::spawn(std::move(args), log, [bytes] {
    const rlimit limit{bytes, bytes};
    ::setrlimit(RLIMIT_FSIZE, &limit);
  });
}

emulator::EmulatorOptions preset_board(double seconds) {
  emulator::EmulatorOptions eo;
  eo.spec = formats::read_simulation_spec(fs::path(GYROFUSE_SOURCE_DIR) / "assets" / "presets" / "l3g4200d-array.json");
  eo.spec.duration_s = seconds;
  eo.lsb_dps = eo.spec.lsb_dps;
  return eo;
}

}  // namespace

// GIVEN a disk that takes only 20,000 bytes of archive WHEN a board is captured THEN the capture
// stops with the link/device code, says why and how many bytes were not stored, and the
// archive decodes to its last whole record, with no torn record at its end.
TEST(FullDisk, TheCaptureStopsAndKeepsEverythingWrittenBefore) {
  const fs::path dir = scratch("stop"), tty = scratch("stop_tty"), log_path = scratch("stop.log");
  constexpr rlim_t kLimit = 20000;
  const pid_t board = test::spawn({"emulate", "--pty", "--link", tty.string(), "--duration", "30", "--speed", "10"});
  const pid_t capture = spawn_with_file_limit({"capture", "--port", tty.string(), "--out", dir.string(), "--duration", "20"}, kLimit,
                                              log_path);
  EXPECT_EQ(test::wait_exit(capture), 4);
  ::kill(board, SIGTERM);
  test::wait_exit(board);
  const std::string log = read_text(log_path);
  EXPECT_NE(log.find("raw.gfa: offset "), std::string::npos) << log;
  EXPECT_NE(log.find("File too large"), std::string::npos) << log;
  EXPECT_NE(log.find("bytes received were not stored"), std::string::npos) << log;
  EXPECT_LE(fs::file_size(dir / link::kArchiveName), kLimit);
  const link::DecodedCapture d = link::decode_capture(dir);
  EXPECT_FALSE(d.archive.truncated) << d.archive.note;
  EXPECT_EQ(d.archive.valid_bytes, fs::file_size(dir / link::kArchiveName));
  EXPECT_GE(d.stats.frames_science, 3u);  // a science frame is 3.7 kB: the first seconds fit
  nlohmann::json meta;
  std::ifstream(dir / link::kMetaName) >> meta;
  EXPECT_GT(meta["bytes_not_stored"].get<std::uint64_t>(), 0u);
}

// GIVEN --keep-going and a disk that refuses writes for about 1.5 s WHEN the refusals end THEN
// the capture resumes storing, logs the stretch it lost as one "gap" event with the bytes not
// stored, and the archive decodes whole, the lost frames counted as a sequence gap.
TEST(FullDisk, KeepGoingResumesAndLogsTheGap) {
  const fs::path dir = scratch("keep"), tty = scratch("keep_tty");
  const auto old_handler = std::signal(SIGXFSZ, SIG_IGN);
  rlimit saved{};
  ::getrlimit(RLIMIT_FSIZE, &saved);
  std::atomic<bool> stop_board{false}, stop_capture{false};
  emulator::PlaybackOptions po;
  po.pty = true;
  po.speed = 5.0;
  po.link = tty.string();
  std::thread player([&] {
    emulator::play_board(po, preset_board(40.0), [](const std::string&) {}, stop_board);
    std::this_thread::sleep_for(std::chrono::milliseconds(500));
    stop_capture = true;
  });
  std::thread disk([&] {
    std::this_thread::sleep_for(std::chrono::milliseconds(1500));
    const rlimit full{12000, saved.rlim_max};
    ::setrlimit(RLIMIT_FSIZE, &full);  // the archive is past 12 kB by now: every write fails
    std::this_thread::sleep_for(std::chrono::milliseconds(1500));
    ::setrlimit(RLIMIT_FSIZE, &saved);
  });
  link::CaptureOptions co;
  co.source = link::serial_source(link::PortSpec{po.link}, {});
  co.out_dir = dir;
  co.stop = &stop_capture;
  co.duration_s = 60.0;
  co.keep_going = true;
  co.retry_interval_s = 0.2;
  const link::CaptureResult r = link::run_capture(co);
  disk.join();
  player.join();
  std::signal(SIGXFSZ, old_handler);
  EXPECT_GT(r.bytes_not_stored, 3000u);  // about a second of frames at 5x speed, or more
  EXPECT_NE(r.write_error.find("File too large"), std::string::npos) << r.write_error;
  const link::DecodedCapture d = link::decode_capture(dir);
  EXPECT_FALSE(d.archive.truncated) << d.archive.note;
  std::uint64_t gap_bytes = 0;
  int gaps = 0;
  for (const std::string& e : d.events) {
    const auto j = nlohmann::json::parse(e);
    if (j["event"] == "gap") {
      ++gaps;
      gap_bytes += j["bytes_not_stored"].get<std::uint64_t>();
    }
  }
  EXPECT_GE(gaps, 1);
  EXPECT_EQ(gap_bytes, r.bytes_not_stored);
  EXPECT_GE(d.stats.sequence_gaps, 1u);
  EXPECT_GE(d.stats.frames_science + d.stats.frames_missing, 38u);  // 40 s played: only the first frames' ends may be lost
  EXPECT_EQ(d.stats.frames_science, r.stats.frames_science);      // the live statistics are the archive's
}

// GIVEN a capture writing into a directory WHEN a second capture is started into it THEN the
// second is refused with a clear message and the first goes on; a lock left by a capture that
// was killed is no obstacle.
TEST(ArchiveLock, ASecondCaptureIntoTheSameArchiveIsRefused) {
  const fs::path dir = scratch("lock"), tty = scratch("lock_tty"), second_log = scratch("second.log");
  const pid_t board = test::spawn({"emulate", "--pty", "--link", tty.string(), "--duration", "40", "--speed", "4"});
  const pid_t first = test::spawn({"capture", "--port", tty.string(), "--out", dir.string(), "--duration", "4"});
  for (int i = 0; i < 100 && !fs::exists(dir / link::kArchiveName); ++i) std::this_thread::sleep_for(std::chrono::milliseconds(20));
  const pid_t second = test::spawn({"capture", "--port", tty.string(), "--out", dir.string(), "--duration", "1"}, second_log);
  EXPECT_EQ(test::wait_exit(second), 3);
  EXPECT_NE(read_text(second_log).find("another capture is writing this archive"), std::string::npos) << read_text(second_log);
  EXPECT_EQ(test::wait_exit(first), 0);
  const auto frames_first = link::decode_capture(dir).stats.frames_science;
  EXPECT_GE(frames_first, 10u);
  // A capture killed with its lock held: the kernel drops the lock, the next capture appends.
  const pid_t killed = test::spawn({"capture", "--port", tty.string(), "--out", dir.string(), "--duration", "30"});
  std::this_thread::sleep_for(std::chrono::milliseconds(1500));
  ::kill(killed, SIGKILL);
  EXPECT_EQ(test::wait_exit(killed), -SIGKILL);
  EXPECT_EQ(test::wait_exit(test::spawn({"capture", "--port", tty.string(), "--out", dir.string(), "--duration", "2"})), 0);
  EXPECT_GT(link::decode_capture(dir).stats.frames_science, frames_first);
  ::kill(board, SIGTERM);
  test::wait_exit(board);
}
