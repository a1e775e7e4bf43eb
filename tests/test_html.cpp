// The report page in a real browser: Debian's chromium, headless, driven over the DevTools
// protocol on a pipe (--remote-debugging-pipe: NUL-separated JSON on fds 3 and 4).
#include <fcntl.h>
#include <gtest/gtest.h>
#include <poll.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <cstring>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>

#include "gyrofuse/reports/bench.hpp"
#include "gyrofuse/reports/nightly.hpp"
#include "png_image.hpp"

namespace fs = std::filesystem;
using nlohmann::json;

namespace {

class Browser {
 public:
  explicit Browser(const fs::path& profile) {
    int to_browser[2], from_browser[2];
    if (::pipe(to_browser) != 0 || ::pipe(from_browser) != 0) throw std::runtime_error("pipe");
    pid_ = ::fork();
    if (pid_ == 0) {
      ::dup2(to_browser[0], 3);
      ::dup2(from_browser[1], 4);
      const int null = ::open("/dev/null", O_WRONLY);
      ::dup2(null, 1);
      ::dup2(null, 2);
      const std::string user_data = "--user-data-dir=" + profile.string();
      ::execl("/usr/bin/chromium", "chromium", "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
              "--disable-background-networking", "--disable-component-update", "--disable-sync", "--remote-debugging-pipe",
              "--window-size=1600,1200", user_data.c_str(), static_cast<char*>(nullptr));
      ::_exit(127);
    }
    ::close(to_browser[0]);
    ::close(from_browser[1]);
    out_ = to_browser[1];
    in_ = from_browser[0];
  }
  ~Browser() {
    ::close(out_);
    ::close(in_);
    ::kill(pid_, SIGKILL);
    ::waitpid(pid_, nullptr, 0);
  }

  json call(const std::string& method, json params = json::object(), const std::string& session = "") {
    const int id = next_id_++;
    json msg = {{"id", id}, {"method", method}, {"params", std::move(params)}};
    if (!session.empty()) msg["sessionId"] = session;
    const std::string text = msg.dump() + std::string(1, '\0');
    if (::write(out_, text.data(), text.size()) != static_cast<ssize_t>(text.size())) throw std::runtime_error("write to chromium");
    while (true) {
      json m = next_message(20000);
      if (m.contains("id") && m["id"] == id) {
        if (m.contains("error")) throw std::runtime_error(method + ": " + m["error"].dump());
        return m["result"];
      }
      events.push_back(std::move(m));
    }
  }

  /// A new tab with the Page, Runtime, Log and Network domains on, at `url` once it has loaded;
  /// returns its session.
  std::string open(const std::string& url) {
    const std::string target = call("Target.createTarget", {{"url", "about:blank"}})["targetId"];
    const std::string session = call("Target.attachToTarget", {{"targetId", target}, {"flatten", true}})["sessionId"];
    for (const char* domain : {"Page.enable", "Runtime.enable", "Log.enable", "Network.enable"}) call(domain, {}, session);
    call("Page.navigate", {{"url", url}}, session);
    wait_event("Page.loadEventFired", 20000);
    return session;
  }

  /// Waits for an event of this method (already received or coming).
  json wait_event(const std::string& method, int timeout_ms) {
    const auto until = std::chrono::steady_clock::now() + std::chrono::milliseconds(timeout_ms);
    for (size_t seen = 0;;) {
      for (; seen < events.size(); ++seen)
        if (events[seen].value("method", "") == method) return events[seen];
      const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(until - std::chrono::steady_clock::now()).count();
      if (left <= 0) throw std::runtime_error("timeout waiting for " + method);
      events.push_back(next_message(static_cast<int>(left)));
    }
  }

  std::vector<json> events;

 private:
  json next_message(int timeout_ms) {
    while (true) {
      const size_t nul = buffer_.find('\0');
      if (nul != std::string::npos) {
        json m = json::parse(buffer_.substr(0, nul));
        buffer_.erase(0, nul + 1);
        return m;
      }
      pollfd p{in_, POLLIN, 0};
      if (::poll(&p, 1, timeout_ms) <= 0) throw std::runtime_error("chromium did not answer");
      std::array<char, 65536> chunk{};
      const ssize_t n = ::read(in_, chunk.data(), chunk.size());
      if (n <= 0) throw std::runtime_error("chromium closed the pipe");
      buffer_.append(chunk.data(), static_cast<size_t>(n));
    }
  }
  pid_t pid_ = -1;
  int out_ = -1, in_ = -1, next_id_ = 1;
  std::string buffer_;
};

int run(const std::string& cmd) { return std::system(cmd.c_str()); }

std::string base64_decode(const std::string& in) {
  std::string out;
  int val = 0, bits = -8;
  for (unsigned char c : in) {
    const char* table = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    const char* pos = std::strchr(table, c);
    if (!pos || c == 0) continue;
    val = (val << 6) + static_cast<int>(pos - table);
    bits += 6;
    if (bits >= 0) {
      out.push_back(static_cast<char>((val >> bits) & 0xFF));
      bits -= 8;
    }
  }
  return out;
}

}  // namespace

// GIVEN a report of a capture whose file name holds HTML metacharacters WHEN it is opened from
// disk in headless Chromium THEN it loads with no console error, every image loads, nothing
// outside the report directory is fetched, and the name is shown escaped.
TEST(Html, ReportLoadsCleanlyInChromium) {
  const fs::path dir = fs::temp_directory_path() / ("gyrofuse_html_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  fs::create_directories(dir);
  const fs::path data = dir / "b<o>&\"ard.csv", truth = dir / "truth.csv", model = dir / "model.json", out = dir / "report";
  const std::string exe = GYROFUSE_EXE;
  ASSERT_EQ(run(exe + " simulate --duration 120 --motion sine --amplitude-dps 10 --frequency-hz 0.1 --out '" + data.string() +
                "' --truth " + truth.string() + " --model-out " + model.string() + " > /dev/null"), 0);
  ASSERT_EQ(run(exe + " report '" + data.string() + "' --truth " + truth.string() + " --model " + model.string() + " --out " +
                out.string() + " > /dev/null 2>&1"), 0);
  std::ifstream in(out / "index.html");
  const std::string html((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  EXPECT_NE(html.find("b&lt;o&gt;&amp;&quot;ard.csv"), std::string::npos);
  EXPECT_EQ(html.find("b<o>"), std::string::npos);
  for (const char* external : {"http://", "https://", "<script", "<link"}) EXPECT_EQ(html.find(external), std::string::npos) << external;

  Browser b(dir / "profile");
  const std::string session = b.open("file://" + (out / "index.html").string());
  const json images = b.call("Runtime.evaluate",
                             {{"expression", "JSON.stringify(Array.from(document.images).map(i => [i.getAttribute('src'), "
                                             "i.complete, i.naturalWidth]))"},
                              {"returnByValue", true}},
                             session)["result"]["value"];
  const json list = json::parse(images.get<std::string>());
  EXPECT_GE(list.size(), 4u);
  for (const auto& img : list) {
    EXPECT_TRUE(img[1].get<bool>()) << img.dump();
    EXPECT_GT(img[2].get<int>(), 1000) << img.dump();  // a decoded 1600 px figure, not a broken icon
  }
  for (const auto& e : b.events) {
    const std::string m = e.value("method", "");
    EXPECT_NE(m, "Runtime.exceptionThrown") << e.dump();
    if (m == "Runtime.consoleAPICalled") {
      EXPECT_NE(e["params"]["type"], "error") << e.dump();
    }
    if (m == "Log.entryAdded") {
      EXPECT_NE(e["params"]["entry"]["level"], "error") << e.dump();
    }
    if (m == "Network.requestWillBeSent") {
      const std::string url = e["params"]["request"]["url"];
      EXPECT_EQ(url.rfind("file://" + out.string(), 0), 0u) << url;
    }
  }
  const std::string shot = b.call("Page.captureScreenshot", {{"format", "png"}}, session)["data"];
  const fs::path png = out / "screenshot.png";
  std::ofstream(png, std::ios::binary) << base64_decode(shot);
  const auto img = gyrofuse::test::read_png(png);
  EXPECT_EQ(img.width, 1600);
  // The top of the page is the white report with dark text: both must be present.
  int dark = 0, white = 0;
  for (int r = 0; r < 200; ++r)
    for (int c = 0; c < 800; ++c) {
      const auto* p = img.at(c, r);
      const int sum = p[0] + p[1] + p[2];
      dark += sum < 200;
      white += sum > 750;
    }
  EXPECT_GT(dark, 500);
  EXPECT_GT(white, 50000);
}

// GIVEN the live page of a capture WHEN Chromium opens it from disk THEN its figures load with
// no console error, and it reloads by itself at the interval it was written with (no server).
TEST(Html, LivePageLoadsAndReloadsItselfInChromium) {
  const fs::path dir = fs::temp_directory_path() / ("gyrofuse_live_html_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  const fs::path live = dir / "live", capture = fs::path(GYROFUSE_SOURCE_DIR) / "tests" / "golden" / "capture";
  ASSERT_EQ(run(std::string(GYROFUSE_EXE) + " live-page " + capture.string() + " --out " + live.string() + " --refresh 2 > /dev/null 2>&1"), 0);
  Browser b(dir / "profile");
  const std::string session = b.open("file://" + (live / "index.html").string());
  const json images = b.call("Runtime.evaluate",
                             {{"expression", "JSON.stringify(Array.from(document.images).map(i => [i.complete, i.naturalWidth]))"},
                              {"returnByValue", true}},
                             session)["result"]["value"];
  const json list = json::parse(images.get<std::string>());
  EXPECT_EQ(list.size(), 4u);  // x, y, z traces and the running Allan deviation
  for (const auto& img : list) EXPECT_GT(img[1].get<int>(), 1000) << img.dump();
  const size_t loads_before = std::count_if(b.events.begin(), b.events.end(),
                                            [](const json& e) { return e.value("method", "") == "Page.loadEventFired"; });
  b.events.clear();
  b.wait_event("Page.loadEventFired", 8000);  // the meta refresh, 2 s later
  EXPECT_EQ(loads_before, 1u);
  for (const auto& e : b.events) {
    EXPECT_NE(e.value("method", ""), "Runtime.exceptionThrown") << e.dump();
    if (e.value("method", "") == "Log.entryAdded") {
      EXPECT_NE(e["params"]["entry"]["level"], "error") << e.dump();
    }
  }
}

// GIVEN a nightly index whose rows carry long regression flags and a FAIL's failed limits WHEN
// it is shown 1280 px wide in headless Chromium THEN nothing runs off the page: the table wraps.
TEST(Html, NightlyIndexFitsA1280PxPage) {
  const fs::path dir = fs::temp_directory_path() / ("gyrofuse_nightly_html_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  fs::create_directories(dir / "reports");
  std::vector<gyrofuse::reports::NightlyEntry> entries;
  for (int night = 0; night < 4; ++night) {
    json s = {{"board", {{"serial", "GF-EMU-0001"}}},
              {"link", {{"start_utc", "2026-12-1" + std::to_string(night) + "T22:00:00Z"}}},
              {"verdict", {{"result", night == 3 ? "FAIL" : "PASS"},
                           {"reasons", {"fused_bias_instability_deg_per_h = 12.5 deg/h (limit <= 5 deg/h, margin -150.0 %)",
                                        "onboard_residual_rms_dps = 0.0031 deg/s (limit <= 0.0001 deg/s, margin -3000.0 %)"}}}},
              {"metrics", json::object()}};
    for (const auto& m : gyrofuse::reports::trend_metrics()) s["metrics"][m.key] = {{"value", night == 0 ? 0.0 : 0.01 * night * night}};
    gyrofuse::reports::NightlyEntry e;
    e.name = "thermal-vacuum/week-51/board-GF-EMU-0001/night-" + std::to_string(night);
    e.summary = s;
    entries.push_back(std::move(e));
  }
  gyrofuse::reports::write_nightly_index(dir / "reports", entries, "test");
  Browser b(dir / "profile");
  const std::string session = b.open("file://" + (dir / "reports" / "index.html").string());
  b.call("Emulation.setDeviceMetricsOverride", {{"width", 1280}, {"height", 900}, {"deviceScaleFactor", 1}, {"mobile", false}}, session);
  const json width = b.call("Runtime.evaluate", {{"expression", "[document.documentElement.scrollWidth, document.documentElement.clientWidth]"},
                                                 {"returnByValue", true}},
                            session)["result"]["value"];
  EXPECT_GE(width[1].get<int>(), 1260) << width.dump();  // 1280 less a vertical scroll bar
  EXPECT_LE(width[0].get<int>(), width[1].get<int>()) << width.dump();
  fs::remove_all(dir);
}

// GIVEN a bench of three boards, one failing two link limits and one that never delivered a
// frame WHEN its page is opened in headless Chromium at 1280 px THEN it fits the width, shows
// one row per board with every limit's value and margin, and its report links resolve.
TEST(Html, BenchPageShowsTheBoardsSideBySideWithinA1280PxPage) {
  const fs::path dir = fs::temp_directory_path() / ("gyrofuse_bench_html_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  gyrofuse::reports::BenchResult bench;
  const char* metrics[] = {"fused_rate_precision_dps", "fused_arw_deg_per_sqrt_h", "fused_bias_instability_deg_per_h", "residual_rms_dps",
                           "crc_failure_rate", "frames_missing", "max_gap_s"};
  for (int i = 0; i < 3; ++i) {
    gyrofuse::reports::BenchBoard b;
    b.link.name = "ttyUSB" + std::to_string(i);
    b.link.port = "/dev/serial/by-id/usb-FTDI_FT232R_USB_UART_A9X1000" + std::to_string(i) + "-if00-port0";
    b.dir = dir / (i == 2 ? b.link.name : "GF-BENCH-000" + std::to_string(i));
    b.spec.note = "the shipped spec for the board's gyro part L3G4200D: /usr/share/gyrofuse/specs/l3g4200d-board.toml";
    if (i == 2) {
      b.capture_error = "/dev/ttyUSB2: the device never appeared; the empty capture is in " + b.dir.string();
    } else {
      b.serial = "GF-BENCH-000" + std::to_string(i);
      b.capture.connected_at_end = true;
      b.capture.stats.frames_good = 28;
      json checks = json::array();
      for (const char* m : metrics) {
        const bool link_limit = std::string(m) == "crc_failure_rate" || std::string(m) == "frames_missing";
        const bool pass = i == 0 || !link_limit;
        checks.push_back({{"metric", m}, {"pass", pass}, {"value", {{"value", pass ? 0.0 : 3.0}, {"unit", link_limit ? "frames" : "deg/s"}}},
                          {"limit", {{"min", nullptr}, {"max", link_limit ? 0.0 : 0.5}, {"line", 3}}}, {"margin", nullptr}, {"text", m}});
      }
      b.summary = json{{"verdict", {{"result", i == 0 ? "PASS" : "FAIL"}, {"reasons", {"crc_failure_rate = 3 frames", "frames_missing = 3 frames"}}, {"checks", checks}}}};
      fs::create_directories(b.dir / "report");
      std::ofstream(b.dir / "report" / "index.html") << "<!DOCTYPE html><title>report</title>";
    }
    bench.boards.push_back(std::move(b));
  }
  gyrofuse::reports::write_bench_page(bench, dir, "test");
  Browser browser(dir / "profile");
  const std::string session = browser.open("file://" + (dir / "index.html").string());
  browser.call("Emulation.setDeviceMetricsOverride", {{"width", 1280}, {"height", 900}, {"deviceScaleFactor", 1}, {"mobile", false}}, session);
  const auto eval = [&](const std::string& expression) {
    return browser.call("Runtime.evaluate", {{"expression", expression}, {"returnByValue", true}}, session)["result"]["value"];
  };
  const json width = eval("[document.documentElement.scrollWidth, document.documentElement.clientWidth]");
  EXPECT_LE(width[0].get<int>(), width[1].get<int>()) << width.dump();
  EXPECT_EQ(eval("document.querySelectorAll('tr').length").get<int>(), 4);             // header and three boards
  EXPECT_EQ(eval("document.querySelectorAll('tr:nth-child(3) td.FAIL').length").get<int>(), 3);  // verdict and two limits
  EXPECT_NE(eval("document.querySelector('tr:nth-child(3)').innerText").get<std::string>().find("exceeded by 3 frames"), std::string::npos);
  EXPECT_NE(eval("document.querySelector('tr:nth-child(4)').innerText").get<std::string>().find("NO FRAMES"), std::string::npos);
  const json links = eval("Array.from(document.querySelectorAll('a')).map(a => a.href)");
  ASSERT_EQ(links.size(), 2u) << links.dump();
  for (const auto& href : links) EXPECT_TRUE(fs::exists(href.get<std::string>().substr(std::string("file://").size()))) << href;
  fs::remove_all(dir);
}
