// A bench of several boards: gyrofuse checkout with several links, end to end over real
// pseudo-terminals with emulated boards, and bench.toml, the spec by part and the file names.
#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <csignal>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <thread>

#include "gyrofuse/base/error.hpp"
#include "gyrofuse/reports/bench.hpp"
#include "gyrofuse/reports/spec.hpp"
#include "process.hpp"

namespace fs = std::filesystem;
using namespace gyrofuse;
using nlohmann::json;
using test::spawn;
using test::wait_exit;

namespace {

fs::path scratch(const std::string& name) {
  const auto p = fs::temp_directory_path() / ("gyrofuse_bench_" + std::to_string(::getpid()) + "_" + name);
  fs::remove_all(p);
  return p;
}
fs::path write(const std::string& name, const std::string& text) {
  const fs::path p = scratch(name);
  std::ofstream(p) << text;
  return p;
}
json read_json(const fs::path& p) {
  std::ifstream in(p);
  return json::parse(in);
}
std::string read_text(const fs::path& p) {
  std::ifstream in(p);
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}
std::string error_of(const std::function<void()>& f) {
  try {
    f();
  } catch (const Error& e) {
    return e.what();
  }
  return "";
}
/// One XPath 1.0 string from an XML file, read by libxml2 (xmllint), not by gyrofuse.
std::string xpath(const fs::path& xml, const std::string& expr) {
  std::string out = test::shell("xmllint --xpath '" + expr + "' " + xml.string()).out;
  while (!out.empty() && out.back() == '\n') out.pop_back();
  return out;
}
const json& board_named(const json& bench, const std::string& serial) {
  for (const json& b : bench["boards"])
    if (b["serial"] == serial) return b;
  throw std::runtime_error("no board " + serial + " in " + bench.dump());
}
/// An emulated board on a new pty behind `link`, 25x real time.
pid_t emulate(const fs::path& link, const std::string& serial, std::vector<std::string> extra = {}) {
  std::vector<std::string> args = {"emulate", "--pty", "--link", link.string(), "--duration", "150", "--speed", "25", "--board-serial", serial};
  args.insert(args.end(), extra.begin(), extra.end());
  return spawn(args, link.string() + ".log");
}
void wait_for_links(const std::vector<fs::path>& links) {
  for (int i = 0; i < 100; ++i) {
    if (std::all_of(links.begin(), links.end(), [](const fs::path& l) { return fs::exists(l); })) return;
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
}

}  // namespace

TEST(BenchToml, ListsTheBoardsAndNamesTheBadLine) {
  const fs::path good = write("good.toml",
                              "[[board]]\nport = \"/dev/ttyUSB0\"\nname = \"slot 1\"\nspec = \"limits.toml\"\n"
                              "[[board]]\nusb = \"1209:0001:GF-0043\"\nbaud = 115200\n[[board]]\nport = \"/dev/serial/by-id/x\"\n");
  std::vector<reports::BenchLink> links = reports::read_bench(good);
  ASSERT_EQ(links.size(), 3u);
  EXPECT_EQ(links[0].port, "/dev/ttyUSB0");
  EXPECT_EQ(links[0].spec, good.parent_path() / "limits.toml");
  EXPECT_EQ(links[1].usb, "1209:0001:GF-0043");
  EXPECT_EQ(links[1].baud, 115200);
  reports::name_links(links);
  EXPECT_EQ(links[0].name, "slot_1");
  EXPECT_EQ(links[1].name, "usb-1209-0001-GF-0043");
  EXPECT_EQ(links[2].name, "x");

  EXPECT_NE(error_of([&] { (void)reports::read_bench(write("a.toml", "[[board]]\nport = \"a\"\nusb = \"1:2\"\n")); })
                .find("a.toml:1: a [[board]] needs exactly one of 'port' and 'usb'"),
            std::string::npos);
  EXPECT_NE(error_of([&] { (void)reports::read_bench(write("b.toml", "[[board]]\nport = \"a\"\nbaud = 9\n")); })
                .find("b.toml:3: 'baud' must be an integer from 50 to 4000000"),
            std::string::npos);
  EXPECT_NE(error_of([&] { (void)reports::read_bench(write("c.toml", "[[board]]\nport = \"a\"\ncolour = 1\n")); })
                .find("c.toml:3: unknown key 'colour' in [[board]]"),
            std::string::npos);
  EXPECT_NE(error_of([&] { (void)reports::read_bench(write("d.toml", "title = \"x\"\n")); }).find("d.toml:1: unknown key 'title'"),
            std::string::npos);
  EXPECT_NE(error_of([&] { (void)reports::read_bench(write("e.toml", "")); }).find("no [[board]] given"), std::string::npos);
}

TEST(BenchNames, SerialsBecomeSafeUniqueFileNames) {
  EXPECT_EQ(reports::safe_file_name("GF-0042"), "GF-0042");
  EXPECT_EQ(reports::safe_file_name("../etc/pass wd"), ".._etc_pass_wd");
  EXPECT_EQ(reports::safe_file_name(".."), "board");
  EXPECT_EQ(reports::safe_file_name(""), "board");
  std::vector<reports::BenchLink> links = {{"", "/dev/ttyUSB0", "", 9600, {}}, {"", "/tmp/b/ttyUSB0", "", 9600, {}}};
  reports::name_links(links);
  EXPECT_EQ(links[0].name, "ttyUSB0");
  EXPECT_EQ(links[1].name, "ttyUSB0-2");
}

TEST(SpecByPart, TheShippedSpecWhosePartTheBoardAnnounces) {
  const fs::path shipped = fs::path(GYROFUSE_SOURCE_DIR) / "assets" / "specs";
  EXPECT_TRUE(reports::same_part("MPU-3300", "mpu3300"));
  EXPECT_FALSE(reports::same_part("MPU-3300", "MPU-6000"));
  EXPECT_EQ(reports::spec_for_part(shipped, "MPU-3300"), shipped / "mpu3300-board.toml");
  EXPECT_EQ(reports::spec_for_part(shipped, "l3g4200d"), shipped / "l3g4200d-board.toml");
  EXPECT_FALSE(reports::spec_for_part(shipped, "BMI088"));
  EXPECT_FALSE(reports::spec_for_part(shipped, ""));
  link::Housekeeping hk;
  hk.gyro_part = "BMI088";
  const reports::SpecRule by_part{{}, false, shipped};
  EXPECT_EQ(reports::choose_spec(by_part, {}, hk).path, fs::path());
  EXPECT_NE(reports::choose_spec(by_part, {}, hk).note.find("no shipped spec"), std::string::npos);
  hk.gyro_part = "MPU-3300";
  EXPECT_EQ(reports::choose_spec(by_part, {}, hk).path, shipped / "mpu3300-board.toml");
  EXPECT_EQ(reports::choose_spec({{}, true, shipped}, {}, hk).path, fs::path());
  EXPECT_EQ(reports::choose_spec(by_part, "own.toml", hk).path, fs::path("own.toml"));
}

// GIVEN a board announcing MPU-3300 WHEN checked out without --spec THEN the shipped MPU-3300
// spec judges it and the output says so; with --spec none there is no verdict.
TEST(Checkout, WithoutASpecTheBoardsPartPicksTheShippedSpec) {
  const fs::path base = scratch("part");
  fs::create_directories(base);
  for (const std::string spec : {"", "none"}) {
    const fs::path link = base / ("tty" + spec), out = base / ("out" + spec);
    const pid_t emu = spawn({"emulate", "--pty", "--link", link, "--preset", "mpu3300-array", "--duration", "100", "--speed", "25"});
    wait_for_links({link});
    std::vector<std::string> args = {"checkout", "--port", link, "--duration", "2", "--out", out};
    if (!spec.empty()) args.insert(args.end(), {"--spec", spec});
    const fs::path log = base / ("checkout" + spec + ".log");
    const int code = wait_exit(spawn(args, log));
    ::kill(emu, SIGTERM);
    wait_exit(emu);
    const json s = read_json(out / "report" / "summary.json");
    if (spec.empty()) {
      EXPECT_EQ(code, 1) << read_text(log);  // 2 s cannot reach the spec's 2 h bias-instability limit
      EXPECT_EQ(fs::path(s["spec"]["path"].get<std::string>()).filename(), "mpu3300-board.toml");
      EXPECT_NE(read_text(log).find("spec: the shipped spec for the board's gyro part MPU-3300"), std::string::npos) << read_text(log);
    } else {
      EXPECT_EQ(code, 0) << read_text(log);
      EXPECT_EQ(s["verdict"]["result"], "NO SPEC");
      EXPECT_NE(read_text(log).find("spec: no verdict asked (--spec none)"), std::string::npos) << read_text(log);
    }
  }
}

// GIVEN three boards on pseudo-terminals, the second behind a link that corrupts frames and the
// third announcing itself 2 s late, and a spec of link and on-board limits WHEN checked out as
// one bench THEN the verdicts are PASS, FAIL on the link limits only, PASS; every board's
// folder carries its serial, bench.json, the page and JUnit say so, and the late board lost no
// frame by being renamed.
TEST(Bench, ThreeBoardsOneWithACorruptingLink) {
  const fs::path base = scratch("three");
  fs::create_directories(base);
  const fs::path spec = write("three.toml",
                              "name = \"link and firmware\"\n[limits.fused_rate_precision_dps]\nmax = 0.5\n[limits.residual_rms_dps]\n"
                              "max = 1e-4\n[limits.crc_failure_rate]\nmax = 0\n[limits.frames_missing]\nmax = 0\n");
  const std::vector<fs::path> links = {base / "tty-a", base / "tty-b", base / "tty-c"};
  const pid_t emus[3] = {emulate(links[0], "GF-A-0001"), emulate(links[1], "GF-B-0002", {"--bit-flip-rate", "2e-5", "--fault-seed", "3"}),
                         emulate(links[2], "GF-C-0003", {"--housekeeping-delay", "2"})};
  wait_for_links(links);
  const fs::path out = base / "out", log = base / "bench.log";
  const int code = wait_exit(spawn({"checkout", "--port", links[0], "--port", links[1], "--port", links[2], "--duration", "4", "--out", out,
                                    "--spec", spec, "--junit", out / "junit.xml"},
                                   log));
  for (pid_t e : emus) {
    ::kill(e, SIGTERM);
    wait_exit(e);
  }
  EXPECT_EQ(code, 1) << read_text(log);
  const json bench = read_json(out / "bench.json");
  ASSERT_EQ(bench["boards"].size(), 3u) << bench.dump(2);
  EXPECT_EQ(bench["result"], "FAIL");
  EXPECT_EQ(board_named(bench, "GF-A-0001")["verdict"]["result"], "PASS");
  EXPECT_EQ(board_named(bench, "GF-C-0003")["verdict"]["result"], "PASS");
  const json& bad = board_named(bench, "GF-B-0002");
  ASSERT_EQ(bad["verdict"]["result"], "FAIL") << bad.dump(2);
  for (const json& c : bad["verdict"]["checks"]) {
    const std::string metric = c["metric"].get<std::string>();
    EXPECT_EQ(c["pass"].get<bool>(), metric != "crc_failure_rate" && metric != "frames_missing") << c.dump();
  }
  for (const char* serial : {"GF-A-0001", "GF-B-0002", "GF-C-0003"}) {
    SCOPED_TRACE(serial);
    const json& b = board_named(bench, serial);
    EXPECT_EQ(b["dir"], serial);
    const json summary = read_json(out / serial / "report" / "summary.json");
    EXPECT_EQ(summary["board"]["serial"], serial);
    EXPECT_EQ(summary["link"]["frames_good"], b["frames_good"]);  // the report holds what the capture counted
    EXPECT_GE(b["frames_good"].get<int>(), 60);                      // 4 s at 25x: about 100 s of frames
  }
  for (const fs::path& l : links) EXPECT_FALSE(fs::exists(out / l.filename())) << l;  // renamed, none left under its link
  const std::string page = read_text(out / "index.html");
  for (const char* text : {"GF-A-0001/report/index.html", "GF-B-0002", "crc_failure_rate", "residual_rms_dps", ">FAIL", ">PASS"})
    EXPECT_NE(page.find(text), std::string::npos) << text;
  EXPECT_EQ(xpath(out / "junit.xml", "count(//testsuite)"), "3");
  for (const char* serial : {"GF-A-0001", "GF-B-0002", "GF-C-0003"})
    EXPECT_EQ(xpath(out / "junit.xml", std::string("count(//testsuite[@name=\"") + serial + "\"])"), "1") << serial;
  EXPECT_EQ(xpath(out / "junit.xml", "count(//testsuite[@name=\"GF-B-0002\"]//failure)"), "4");  // 2 spec + 2 link cases
}

// GIVEN two boards announcing the same serial, one of them killed (its pty gone for good) after
// about a second, and a third link that never exists WHEN checked out as a bench THEN the
// killed board is reported with what it delivered and said to be lost, the same serial gets
// a suffix, the missing link is NO FRAMES, and the exit code is 4 (a link never delivered, no
// board failed).
TEST(Bench, ALostBoardAndAMissingLinkDoNotStopTheOthers) {
  const fs::path base = scratch("lost");
  fs::create_directories(base);
  const std::vector<fs::path> links = {base / "tty-a", base / "tty-b"};
  const pid_t keep = emulate(links[0], "GF-TWIN"), lost = emulate(links[1], "GF-TWIN");
  wait_for_links(links);
  const fs::path out = base / "out", log = base / "bench.log";
  const pid_t chk = spawn({"checkout", "--port", links[0], "--port", links[1], "--port", base / "tty-never", "--duration", "4", "--out", out,
                           "--spec", "none", "--live", "--live-interval", "1"},
                          log);
  std::this_thread::sleep_for(std::chrono::milliseconds(1500));
  const std::string live = read_text(out / "live" / "index.html");
  ::kill(lost, SIGKILL);
  wait_exit(lost);
  const int code = wait_exit(chk);
  ::kill(keep, SIGTERM);
  wait_exit(keep);
  EXPECT_EQ(code, 4) << read_text(log);
  for (const char* text : {"tty-a", "tty-b", "tty-never", "GF-TWIN", "frame rate (frames/s)"}) EXPECT_NE(live.find(text), std::string::npos) << text;
  const json bench = read_json(out / "bench.json");
  ASSERT_EQ(bench["boards"].size(), 3u) << bench.dump(2);
  EXPECT_EQ(bench["boards"][0]["dir"], "GF-TWIN");
  EXPECT_EQ(bench["boards"][1]["dir"], "GF-TWIN-2");
  EXPECT_EQ(bench["boards"][0]["verdict"]["result"], "NO SPEC");
  EXPECT_EQ(bench["boards"][1]["verdict"]["result"], "NO SPEC");
  EXPECT_NE(bench["boards"][1]["link_state"].get<std::string>().find("lost at"), std::string::npos) << bench["boards"][1].dump();
  EXPECT_LT(bench["boards"][1]["frames_good"].get<int>(), bench["boards"][0]["frames_good"].get<int>());
  EXPECT_GT(bench["boards"][1]["frames_good"].get<int>(), 0);
  EXPECT_EQ(bench["boards"][2]["verdict"]["result"], "NO FRAMES");
  EXPECT_EQ(bench["boards"][2]["serial"], nullptr);
  EXPECT_TRUE(fs::exists(out / "GF-TWIN-2" / "report" / "summary.json"));
}

// GIVEN an emulated board on a pty that nobody reads WHEN it plays 60 s at 20x THEN it ends
// at its duration instead of blocking in a write, and says how many bytes it dropped.
TEST(Emulator, APtyNobodyReadsDropsInsteadOfBlocking) {
  const fs::path base = scratch("unread");
  fs::create_directories(base);
  const auto start = std::chrono::steady_clock::now();
  const pid_t emu = spawn({"emulate", "--pty", "--link", base / "tty", "--duration", "60", "--speed", "20"}, base / "emulate.log");
  const int code = wait_exit(emu);
  const double took_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  EXPECT_EQ(code, 0);
  EXPECT_LT(took_s, 30.0);  // 3 s of playback; it blocked forever before
  const std::string log = read_text(base / "emulate.log");
  EXPECT_NE(log.find("bytes dropped: nobody read the pty in time"), std::string::npos) << log;
}
