// The libusb capture path under umockdev: enumeration by VID:PID[:SERIAL], data over several
// asynchronous bulk transfers into the raw archive, and an unplug mid-stream with a replug at a
// new address. See virtual_usb_board.hpp for what is mocked (the kernel only).
#include <gtest/gtest.h>
#include <fcntl.h>
#include <sys/wait.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <nlohmann/json.hpp>
#include <thread>

#include "../emulated_capture.hpp"
#include "gyrofuse/link/serial.hpp"
#include "gyrofuse/link/usb.hpp"
#include "gyrofuse/reports/bench.hpp"
#include "virtual_usb_board.hpp"

using namespace gyrofuse;
using test::UsbDescriptor;
using test::VirtualUsbBoard;
namespace fs = std::filesystem;
using namespace std::chrono_literals;

namespace {

fs::path scratch(const std::string& name) {
  const auto p = fs::temp_directory_path() / ("gyrofuse_usb_" + name + "_" + std::to_string(::getpid()));
  fs::remove_all(p);
  return p;
}

/// A test bed per test: umockdev sets $UMOCKDEV_DIR, so libusb contexts made afterwards see it.
struct TestBed {
  UMockdevTestbed* bed = umockdev_testbed_new();
  ~TestBed() { g_object_unref(bed); }
};

/// `seconds` of the L3G4200D preset board as the emulator sends it (housekeeping + science).
std::vector<std::uint8_t> board_bytes(int seconds, const std::string& serial = "GF-EMU-0001") {
  emulator::EmulatorOptions options = test::preset_board("l3g4200d-array", seconds);
  options.serial = serial;
  emulator::BoardEmulator emu(options);
  std::vector<std::uint8_t> all, second;
  while (emu.next_second(second)) {
    all.insert(all.end(), second.begin(), second.end());
    second.clear();
  }
  return all;
}

std::vector<std::uint8_t> archive_bytes(const fs::path& dir, std::vector<std::string>& events) {
  std::vector<std::uint8_t> out;
  (void)link::read_archive(dir / link::kArchiveName, [&](const link::ArchiveRecord& r) {
    if (r.type == link::RecordType::kData) out.insert(out.end(), r.payload.begin(), r.payload.end());
    else events.emplace_back(r.payload.begin(), r.payload.end());
  });
  return out;
}

bool wait_until(const std::function<bool()>& condition, std::chrono::milliseconds limit = 10s) {
  const auto until = std::chrono::steady_clock::now() + limit;
  while (!condition()) {
    if (std::chrono::steady_clock::now() > until) return false;
    std::this_thread::sleep_for(10ms);
  }
  return true;
}

long index_of(const std::vector<std::string>& events, const std::string& name) {
  for (size_t i = 0; i < events.size(); ++i)
    if (events[i].find("\"event\":\"" + name + "\"") != std::string::npos) return static_cast<long>(i);
  return -1;
}

/// A capture running in a thread, with the states it went through.
class BackgroundCapture {
 public:
  BackgroundCapture(const std::string& usb, const fs::path& dir) {
    std::string error;
    link::CaptureOptions o;
    o.source = link::usb_source(*link::parse_usb_id(usb, error));
    o.out_dir = dir;
    o.stop = &stop_;
    o.tool_version = "test";
    o.status = [this](const link::CaptureStatus& s) {
      std::lock_guard lock(mutex_);
      states_.push_back(s.state);
    };
    thread_ = std::thread([this, o] { result_ = link::run_capture(o); });
  }
  link::CaptureResult finish() {
    stop_ = true;
    thread_.join();
    return result_;
  }
  [[nodiscard]] bool saw_state(const std::string& prefix) const {
    std::lock_guard lock(mutex_);
    return std::any_of(states_.begin(), states_.end(), [&](const std::string& s) { return s.rfind(prefix, 0) == 0; });
  }

 private:
  std::atomic<bool> stop_{false};
  mutable std::mutex mutex_;
  std::vector<std::string> states_;
  link::CaptureResult result_;
  std::thread thread_;
};

}  // namespace

TEST(UsbId, ParsesHexAndNamesTheBadPart) {
  std::string error;
  const auto id = link::parse_usb_id("1209:00A1:GF-0042", error);
  ASSERT_TRUE(id);
  EXPECT_EQ(id->vid, 0x1209);
  EXPECT_EQ(id->pid, 0x00a1);
  EXPECT_EQ(id->serial, "GF-0042");
  EXPECT_EQ(id->text(), "1209:00a1:GF-0042");
  EXPECT_FALSE(link::parse_usb_id("1209", error));
  EXPECT_NE(error.find("VID:PID"), std::string::npos);
  EXPECT_FALSE(link::parse_usb_id("12G9:0001", error));
  EXPECT_NE(error.find("vendor ID '12G9'"), std::string::npos) << error;
  EXPECT_FALSE(link::parse_usb_id("1209:10001", error));
  EXPECT_NE(error.find("product ID '10001'"), std::string::npos) << error;
  EXPECT_FALSE(link::parse_usb_id("1209:0001:", error));
}

// GIVEN three devices: our board, a second board with the same VID:PID whose interface is not
// vendor-class, and an unrelated device WHEN they are listed THEN only the two with the VID:PID
// appear, each with its serial number, and the unusable one says why.
TEST(Usb, EnumeratesByVidPidAndSerial) {
  TestBed tb;
  VirtualUsbBoard board(tb.bed, "usb1", 1, UsbDescriptor{});
  VirtualUsbBoard cdc(tb.bed, "usb2", 2, UsbDescriptor{0x1209, 0x0001, 0x02, "GF-0007"});
  VirtualUsbBoard other(tb.bed, "usb3", 3, UsbDescriptor{0x0403, 0x6001, 0xff, "FT-1"});
  board.plug(1);
  cdc.plug(1);
  other.plug(1);

  auto boards = link::list_usb_boards({0x1209, 0x0001, ""});
  ASSERT_EQ(boards.size(), 2u);
  std::sort(boards.begin(), boards.end(), [](const auto& a, const auto& b) { return a.bus < b.bus; });
  EXPECT_EQ(boards[0].bus, 1);
  EXPECT_EQ(boards[0].serial, "GF-0042");
  EXPECT_EQ(boards[0].problem, "");
  EXPECT_EQ(boards[1].serial, "GF-0007");
  EXPECT_NE(boards[1].problem.find("no vendor-class interface"), std::string::npos) << boards[1].problem;

  const auto by_serial = link::list_usb_boards({0x1209, 0x0001, "GF-0007"});
  ASSERT_EQ(by_serial.size(), 2u);
  for (const auto& b : by_serial) EXPECT_EQ(b.problem.empty(), false) << b.serial;  // one is CDC, the other the wrong serial

  // WHEN a source connects by serial THEN it gets our board's interface and claims it.
  auto source = link::usb_source({0x1209, 0x0001, "GF-0042"});
  std::string error;
  auto link = source->connect(error);
  ASSERT_TRUE(link) << error;
  EXPECT_EQ(link->where(), "usb bus 001 address 001 interface 0 endpoint 0x81");
  EXPECT_TRUE(board.claimed());
  EXPECT_FALSE(cdc.claimed());
  link.reset();
  EXPECT_FALSE(board.claimed());  // released on close

  // WHEN the wanted serial is absent THEN the error lists what was found instead.
  auto absent = link::usb_source({0x1209, 0x0001, "GF-9999"});
  EXPECT_FALSE(absent->connect(error));
  EXPECT_NE(error.find("no such device"), std::string::npos) << error;
  EXPECT_NE(error.find("serial number 'GF-0042', not 'GF-9999'"), std::string::npos) << error;
}

// GIVEN two boards of the same VID:PID on the bench WHEN a capture names only the VID:PID THEN
// it records neither (either could be the wrong one) and says which serials to choose from;
// WHEN it names a serial THEN it gets that board.
TEST(Usb, TwoBoardsOfOneVidPidNeedASerial) {
  TestBed tb;
  VirtualUsbBoard a(tb.bed, "usb1", 1, UsbDescriptor{});
  VirtualUsbBoard b(tb.bed, "usb2", 2, UsbDescriptor{0x1209, 0x0001, 0xff, "GF-0043"});
  a.plug(3);
  b.plug(9);
  std::string error;
  EXPECT_FALSE(link::usb_source({0x1209, 0x0001, ""})->connect(error));
  EXPECT_NE(error.find("2 boards match"), std::string::npos) << error;
  EXPECT_NE(error.find("'GF-0042' on bus 001 address 003"), std::string::npos) << error;
  EXPECT_NE(error.find("'GF-0043' on bus 002 address 009"), std::string::npos) << error;
  EXPECT_FALSE(a.claimed());
  EXPECT_FALSE(b.claimed());
  auto link = link::usb_source({0x1209, 0x0001, "GF-0043"})->connect(error);
  ASSERT_TRUE(link) << error;
  EXPECT_TRUE(b.claimed());
  EXPECT_FALSE(a.claimed());
}

// GIVEN the board streaming 30 s of frames WHEN captured over libusb THEN the archive holds
// exactly the bytes sent, in order, though they arrived in chunks of 1 B to 16 KiB over 8
// transfers in flight; every frame decodes and there is no gap.
TEST(Usb, BulkTransfersReachTheArchiveBitExact) {
  TestBed tb;
  VirtualUsbBoard board(tb.bed, "usb1", 1, UsbDescriptor{});
  board.plug(4);
  const auto sent = board_bytes(30);
  const fs::path dir = scratch("bulk");
  BackgroundCapture capture("1209:0001:GF-0042", dir);
  ASSERT_TRUE(wait_until([&] { return board.max_bulk_in_flight() == 8; })) << board.max_bulk_in_flight();
  board.send(sent);
  ASSERT_TRUE(wait_until([&] { return board.bytes_waiting() == 0; }));
  std::this_thread::sleep_for(300ms);
  const link::CaptureResult r = capture.finish();

  EXPECT_EQ(board.max_bulk_in_flight(), 8u);
  EXPECT_EQ(board.bulk_urb_bytes(), 16384u);
  EXPECT_EQ(r.unplugs, 0);
  std::vector<std::string> events;
  EXPECT_EQ(archive_bytes(dir, events), sent);
  EXPECT_NE(events.at(0).find("\"path\":\"usb bus 001 address 004 interface 0 endpoint 0x81\""), std::string::npos) << events.at(0);
  EXPECT_NE(events.at(1).find("\"transfers_in_flight\":8"), std::string::npos) << events.at(1);
  const link::DecodedCapture d = link::decode_capture(dir);
  EXPECT_EQ(d.stats.frames_science, 30u);
  EXPECT_EQ(d.stats.frames_housekeeping, 3u);
  EXPECT_EQ(d.stats.bytes_in_good_frames, sent.size());
  EXPECT_EQ(d.stats.sequence_gaps, 0u);
  EXPECT_EQ(d.table.samples(), 3000u);
}

// GIVEN a capture in progress WHEN the cable is pulled mid-stream, with transfers in flight, and
// the board comes back at a new address THEN the capture logs unplug then replug, waits in
// between without exiting, and resumes: every byte sent before and after is in the archive.
TEST(Usb, UnplugMidStreamThenReplugAtANewAddress) {
  TestBed tb;
  VirtualUsbBoard board(tb.bed, "usb1", 1, UsbDescriptor{});
  board.plug(4);
  const auto sent = board_bytes(20);
  const size_t half = sent.size() / 2 + 123;  // mid-frame
  const fs::path dir = scratch("unplug");
  BackgroundCapture capture("1209:0001", dir);
  ASSERT_TRUE(wait_until([&] { return board.max_bulk_in_flight() == 8; }));
  board.send(std::span(sent).first(half));
  ASSERT_TRUE(wait_until([&] { return board.bytes_waiting() == 0; }));
  std::this_thread::sleep_for(200ms);

  board.unplug();
  ASSERT_TRUE(wait_until([&] { return capture.saw_state("waiting: libusb 1209:0001: no such device"); }));
  std::this_thread::sleep_for(300ms);
  board.plug(5);
  ASSERT_TRUE(wait_until([&] { return board.claimed(); }));
  board.send(std::span(sent).subspan(half));
  ASSERT_TRUE(wait_until([&] { return board.bytes_waiting() == 0; }));
  std::this_thread::sleep_for(300ms);
  const link::CaptureResult r = capture.finish();

  EXPECT_EQ(r.unplugs, 1);
  std::vector<std::string> events;
  EXPECT_EQ(archive_bytes(dir, events), sent);
  const long unplug = index_of(events, "unplug"), replug = index_of(events, "replug");
  ASSERT_GE(unplug, 0);
  ASSERT_GT(replug, unplug);
  EXPECT_NE(events[static_cast<size_t>(unplug)].find("USB device disconnected"), std::string::npos) << events[static_cast<size_t>(unplug)];
  EXPECT_NE(events[static_cast<size_t>(replug)].find("address 005"), std::string::npos) << events[static_cast<size_t>(replug)];
  const link::DecodedCapture d = link::decode_capture(dir);
  EXPECT_EQ(d.stats.frames_science, 20u);
  EXPECT_EQ(d.stats.sequence_gaps, 0u);
  EXPECT_EQ(d.stats.bytes_rejected + d.stats.bytes_skipped, 0u);
}

// GIVEN a capture in progress WHEN the board stalls its bulk IN endpoint mid-stream THEN the
// host takes its other transfers back, clears the halt once, resubmits, and the stream goes on
// with nothing lost and no unplug logged.
TEST(Usb, AStalledEndpointIsClearedAndTheStreamResumes) {
  TestBed tb;
  VirtualUsbBoard board(tb.bed, "usb1", 1, UsbDescriptor{});
  board.plug(4);
  const auto sent = board_bytes(20);
  const size_t part = sent.size() / 3;
  const fs::path dir = scratch("stall");
  BackgroundCapture capture("1209:0001:GF-0042", dir);
  ASSERT_TRUE(wait_until([&] { return board.max_bulk_in_flight() == 8; }));
  board.send(std::span(sent).first(part));
  ASSERT_TRUE(wait_until([&] { return board.bytes_waiting() == 0; }));
  board.stall();
  board.send(std::span(sent).subspan(part));
  ASSERT_TRUE(wait_until([&] { return board.bytes_waiting() == 0; }));
  std::this_thread::sleep_for(300ms);
  const link::CaptureResult r = capture.finish();

  EXPECT_EQ(board.halts_cleared(), 1);
  EXPECT_EQ(r.unplugs, 0);
  std::vector<std::string> events;
  EXPECT_EQ(archive_bytes(dir, events), sent);
  EXPECT_EQ(link::decode_capture(dir).stats.frames_science, 20u);
}

// The command line end to end: `gyrofuse capture --usb` in a child process, which inherits the
// test bed ($UMOCKDEV_DIR and the preload) while this process plays the board.
TEST(Usb, CaptureCommandRecordsTheBoard) {
  TestBed tb;
  VirtualUsbBoard board(tb.bed, "usb1", 1, UsbDescriptor{});
  board.plug(7);
  const auto sent = board_bytes(10);
  board.send(sent);
  const fs::path dir = scratch("cli"), log = scratch("cli.log");
  const pid_t pid = ::fork();
  if (pid == 0) {
    const int fd = ::open(log.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    ::dup2(fd, 1);
    ::dup2(fd, 2);
    ::execl(GYROFUSE_EXE, GYROFUSE_EXE, "capture", "--usb", "1209:0001:GF-0042", "--out", dir.c_str(), "--duration", "3",
            static_cast<char*>(nullptr));
    ::_exit(127);
  }
  int status = 0;
  ::waitpid(pid, &status, 0);
  std::ifstream in(log);
  const std::string output((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  ASSERT_TRUE(WIFEXITED(status)) << output;
  EXPECT_EQ(WEXITSTATUS(status), 0) << output;
  EXPECT_NE(output.find("connected usb bus 001 address 007"), std::string::npos) << output;
  std::vector<std::string> events;
  EXPECT_EQ(archive_bytes(dir, events), sent);
}

// GIVEN two boards on adapters of one VID:PID, told apart by their USB serials, the second
// unplugged for good after it delivered 5 s WHEN checked out as one bench over libusb THEN each
// board is captured from its own adapter, named by the serial it announces, and the second is
// reported with what it delivered and said to be lost, without stopping the first. The bench
// runs in this process: umockdev's preload ends a child process whose device is unplugged.
TEST(Usb, ABenchTellsAdaptersOfOneVidPidApartAndSurvivesAnUnplug) {
  TestBed tb;
  VirtualUsbBoard a(tb.bed, "usb1", 1, UsbDescriptor{});
  VirtualUsbBoard b(tb.bed, "usb2", 2, UsbDescriptor{0x1209, 0x0001, 0xff, "GF-0043"});
  a.plug(3);
  b.plug(9);
  a.send(board_bytes(20, "BOARD-A"));
  b.send(board_bytes(5, "BOARD-B"));
  reports::BenchRequest rq;
  rq.links = {{"", "", "1209:0001:GF-0042", 921600, {}}, {"", "", "1209:0001:GF-0043", 921600, {}}};
  reports::name_links(rq.links);
  std::string error;
  for (const auto& l : rq.links) rq.sources.push_back(link::usb_source(*link::parse_usb_id(l.usb, error)));
  rq.capture.duration_s = 3.0;
  rq.out_dir = scratch("bench");
  rq.spec.none = true;
  rq.tool_version = "test";
  rq.gyrofuse_exe = GYROFUSE_EXE;
  reports::BenchResult result;
  std::thread bench([&] { result = reports::run_bench(rq); });
  ASSERT_TRUE(wait_until([&] { return b.claimed() && b.bytes_waiting() == 0; }));
  std::this_thread::sleep_for(200ms);
  b.unplug();
  bench.join();
  ASSERT_EQ(result.boards.size(), 2u);
  const reports::BenchBoard& first = result.boards[0];
  const reports::BenchBoard& second = result.boards[1];
  EXPECT_EQ(first.serial, "BOARD-A");
  EXPECT_EQ(first.capture.stats.frames_good, 22u);  // 20 science + 2 housekeeping
  EXPECT_TRUE(first.capture.connected_at_end);
  EXPECT_EQ(second.serial, "BOARD-B");
  EXPECT_EQ(second.capture.stats.frames_good, 6u);  // 5 science + 1 housekeeping
  EXPECT_FALSE(second.capture.connected_at_end);
  EXPECT_EQ(second.capture.unplugs, 1);
  EXPECT_EQ(second.result(), "NO SPEC");
  EXPECT_EQ(second.dir, rq.out_dir / "BOARD-B");
  EXPECT_EQ(link::decode_capture(second.dir / "capture").stats.frames_science, 5u);
  std::ifstream bench_file(rq.out_dir / "bench.json");
  const auto listing = nlohmann::json::parse(bench_file);
  EXPECT_EQ(listing["boards"][0]["link"], "usb:1209:0001:GF-0042");
  EXPECT_NE(listing["boards"][1]["link_state"].get<std::string>().find("lost at"), std::string::npos) << listing.dump(2);
}

namespace {

/// A USB-serial adapter in the test bed's sysfs, as the kernel lays it out: the USB device with
/// idVendor, idProduct and serial, its interface, the tty below it, and /sys/class/tty/NAME.
/// Written into the test bed's directory directly (not through the preload), so the layout is
/// exactly the kernel's.
void add_serial_adapter(UMockdevTestbed* bed, const std::string& usb_path, const std::string& tty, const std::string& serial) {
  gchar* sys_dir = umockdev_testbed_get_sys_dir(bed);
  const fs::path sys = sys_dir;
  g_free(sys_dir);
  const fs::path dev = sys / "devices" / usb_path, port = dev / (usb_path.substr(usb_path.rfind('/') + 1) + ":1.0") / tty;
  fs::create_directories(port);
  std::ofstream(dev / "idVendor") << "0403\n";
  std::ofstream(dev / "idProduct") << "6001\n";
  std::ofstream(dev / "serial") << serial << "\n";
  fs::create_symlink("..", port / "device");
  fs::create_directories(sys / "class" / "tty");
  fs::create_symlink(fs::relative(port, sys / "class" / "tty"), sys / "class" / "tty" / tty);
}

}  // namespace

// A USB-serial adapter named by USB identity (usb:VID:PID[:SERIAL]) is found through sysfs on
// every attempt, under whatever ttyUSBn it has; two adapters of one VID:PID need the serial.
TEST(UsbSerial, PortByUsbIdentityFollowsTheAdapterAndRefusesAmbiguity) {
  TestBed tb;
  add_serial_adapter(tb.bed, "pci0/usb1/1-1", "ttyUSB3", "FT-A");
  std::string error;
  EXPECT_EQ(link::PortSpec{"usb:0403:6001"}.resolve(error), "/dev/ttyUSB3") << error;
  EXPECT_EQ(link::PortSpec{"usb:0403:6001:FT-A"}.resolve(error), "/dev/ttyUSB3") << error;
  EXPECT_EQ(link::PortSpec{"usb:0403:6001:FT-B"}.resolve(error), "");
  EXPECT_EQ(error, "usb:0403:6001:FT-B: no such device");

  add_serial_adapter(tb.bed, "pci0/usb1/1-2", "ttyUSB0", "FT-B");
  EXPECT_EQ(link::PortSpec{"usb:0403:6001:FT-B"}.resolve(error), "/dev/ttyUSB0") << error;
  EXPECT_EQ(link::PortSpec{"usb:0403:6001"}.resolve(error), "");
  EXPECT_NE(error.find("2 adapters match (/dev/ttyUSB0 serial 'FT-B', /dev/ttyUSB3 serial 'FT-A')"), std::string::npos) << error;
}
