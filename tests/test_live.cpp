// The live page of a capture in progress: the running Allan deviation against independent
// computations, and `capture --live` over a real pty, including a page renderer that crashes.
#include <fmt/format.h>
#include <gtest/gtest.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <regex>
#include <thread>

#include "gyrofuse/core/allan.hpp"
#include "gyrofuse/core/running_allan.hpp"
#include "gyrofuse/core/simulator.hpp"
#include "gyrofuse/reports/workflows.hpp"
#include "gyrofuse/link/capture.hpp"
#include "gyrofuse/formats/model_json.hpp"
#include "gyrofuse/emulator/playback.hpp"
#include "emulated_capture.hpp"
#include "gyrofuse/link/decoder.hpp"
#include "png_image.hpp"
#include "process.hpp"

namespace fs = std::filesystem;
using namespace gyrofuse;

namespace {

/// Non-overlapping Allan deviation at m samples per average, straight from its definition
/// (IEEE Std 952 Annex C eq. C.2), over one gap-free series.
double direct_adev(const std::vector<double>& y, size_t m) {
  std::vector<double> means;
  for (size_t k = 0; k + m <= y.size(); k += m) {
    double s = 0.0;
    for (size_t j = 0; j < m; ++j) s += y[k + j];
    means.push_back(s / static_cast<double>(m));
  }
  double ss = 0.0;
  for (size_t k = 1; k < means.size(); ++k) ss += (means[k] - means[k - 1]) * (means[k] - means[k - 1]);
  return std::sqrt(ss / (2.0 * static_cast<double>(means.size() - 1)));
}

std::string read_text(const fs::path& p) {
  std::ifstream in(p);
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

fs::path temp_dir(const std::string& name) {
  const fs::path d = fs::temp_directory_path() / ("gyrofuse_live_" + name + "_" + std::to_string(::getpid()));
  fs::remove_all(d);
  fs::create_directories(d);
  return d;
}

}  // namespace

TEST(RunningAllan, EqualsTheNonOverlappingDefinitionAtEveryOctave) {
  core::NormalSource normal(5);
  std::vector<double> y(5000);
  double walk = 0.0;
  for (double& v : y) v = 0.3 * normal.next() + (walk += 0.002 * normal.next());
  core::RunningAllan running(0.01);
  for (double v : y) running.push(v);
  const auto curve = running.curve();
  ASSERT_EQ(curve.size(), 12u);  // m = 1 ... 2048: at least two blocks of 2^j in 5000 samples
  for (size_t j = 0; j < curve.size(); ++j) {
    const size_t m = size_t{1} << j;
    EXPECT_DOUBLE_EQ(curve[j].tau_s, 0.01 * static_cast<double>(m));
    EXPECT_EQ(curve[j].differences, y.size() / m - 1);
    EXPECT_NEAR(curve[j].adev, direct_adev(y, m), 1e-12 * direct_adev(y, m)) << "m = " << m;
  }
  // At m = 1 the overlapping estimator is the same sum.
  EXPECT_NEAR(curve[0].adev, core::overlapping_adev(y, 0.01).points.front().adev, 1e-12);
}

TEST(RunningAllan, AGapRestartsTheAveragesSoNoneSpansIt) {
  std::vector<double> a(64), b(40);
  core::NormalSource normal(6);
  for (double& v : a) v = normal.next();
  for (double& v : b) v = 10.0 + normal.next();  // a step across the gap that must not count
  core::RunningAllan running(1.0);
  for (double v : a) running.push(v);
  running.push(NAN);
  for (double v : b) running.push(v);
  const auto curve = running.curve();
  for (const auto& p : curve) {
    const size_t m = static_cast<size_t>(p.tau_s);
    const size_t da = a.size() / m >= 2 ? a.size() / m - 1 : 0, db = b.size() / m >= 2 ? b.size() / m - 1 : 0;
    ASSERT_EQ(p.differences, da + db) << m;
    const double va = da ? direct_adev(a, m) : 0.0, vb = db ? direct_adev(b, m) : 0.0;
    EXPECT_NEAR(p.adev, std::sqrt((va * va * da + vb * vb * db) / static_cast<double>(da + db)), 1e-12) << m;
  }
}

// GIVEN a board whose gyro 2 is five times noisier than the others, played over a real pty,
// WHEN it is captured with --live DIR --live-interval 1 THEN the page exists, asks the browser
// to reload every second, names gyro 2 as noisy and no other gyro, and its trace figures are
// drawn (the board's fused rate in its colour).
TEST(Live, CapturePageShowsTheBoardAndFlagsTheGyroThatStandsOut) {
  const fs::path dir = temp_dir("page");
  nlohmann::json preset;
  std::ifstream(fs::path(GYROFUSE_SOURCE_DIR) / "assets" / "presets" / "l3g4200d-array.json") >> preset;
  preset["gyros"][1]["arw_deg_per_sqrt_h"] = 5.0 * preset["gyros"][1]["arw_deg_per_sqrt_h"].get<double>();
  std::ofstream(dir / "noisy.json") << preset.dump();
  const pid_t board = test::spawn({"emulate", "--preset", (dir / "noisy.json").string(), "--pty", "--link", (dir / "tty").string(),
                                   "--duration", "40", "--speed", "8"});
  const pid_t capture = test::spawn({"capture", "--port", (dir / "tty").string(), "--out", (dir / "capture").string(), "--duration",
                                     "6", "--live", (dir / "live").string(), "--live-interval", "1"});
  ASSERT_EQ(test::wait_exit(capture), 0);
  ASSERT_EQ(test::wait_exit(board), 0);
  const std::string html = read_text(dir / "live" / "index.html");
  EXPECT_NE(html.find("<meta http-equiv=\"refresh\" content=\"1\">"), std::string::npos) << html;
  const std::regex row("<tr><td>gyro (\\d)</td>.*?<td class=\"flag\">([^<]*)</td></tr>");
  int rows = 0;
  for (auto it = std::sregex_iterator(html.begin(), html.end(), row); it != std::sregex_iterator(); ++it, ++rows) {
    const std::string flags = (*it)[2].str();
    if ((*it)[1].str() == "2") {
      for (const char* axis : {"x: noisy", "y: noisy", "z: noisy"}) EXPECT_NE(flags.find(axis), std::string::npos) << flags;
    } else {
      EXPECT_EQ(flags, "") << "gyro " << (*it)[1].str();
    }
  }
  EXPECT_EQ(rows, 6);
  const auto png = test::read_png(dir / "live" / "live_x.png");
  ASSERT_EQ(png.width, 1600);
  int fused = 0;  // the on-board trace: vermillion (213, 94, 0)
  for (int r = 0; r < png.height; ++r)
    for (int c = 0; c < png.width; ++c) {
      const auto* p = png.at(c, r);
      fused += std::abs(p[0] - 213) < 20 && std::abs(p[1] - 94) < 20 && p[2] < 30;
    }
  EXPECT_GT(fused, 500);
  EXPECT_EQ(read_text(dir / "live" / "live.log"), "");  // every refresh succeeded
}

// GIVEN a page renderer that crashes on every refresh WHEN a board is captured with it THEN
// the capture gets every frame, each crash is logged, and the archive decodes whole.
TEST(Live, ACrashingPageRendererNeverStopsTheCapture) {
  const fs::path dir = temp_dir("crash");
  const fs::path crasher = dir / "crash.sh";
  std::ofstream(crasher) << "#!/bin/sh\nkill -SEGV $$\n";
  fs::permissions(crasher, fs::perms::owner_all);
  emulator::EmulatorOptions eo;
  eo.spec = formats::read_simulation_spec(fs::path(GYROFUSE_SOURCE_DIR) / "assets" / "presets" / "l3g4200d-array.json");
  eo.spec.duration_s = 20.0;
  eo.lsb_dps = eo.spec.lsb_dps;
  emulator::PlaybackOptions po;
  po.pty = true;
  po.speed = 5.0;
  po.link = (dir / "tty").string();
  std::atomic<bool> stop_board{false}, stop_capture{false};
  std::thread player([&] {
    emulator::play_board(po, eo, [](const std::string&) {}, stop_board);
    std::this_thread::sleep_for(std::chrono::milliseconds(500));
    stop_capture = true;
  });
  link::CaptureOptions co;
  co.source = link::serial_source(link::PortSpec{po.link}, {});
  co.out_dir = dir / "capture";
  co.stop = &stop_capture;
  co.duration_s = 60.0;
  const link::CaptureResult r = reports::capture_with_live(co, reports::LiveOptions{dir / "live", 1.0, crasher});
  player.join();
  EXPECT_EQ(r.stats.frames_science, 20u);
  EXPECT_EQ(r.stats.frames_rejected_crc, 0u);
  const link::DecodedCapture d = link::decode_capture(co.out_dir);
  EXPECT_EQ(d.table.samples(), 2000u);
  EXPECT_FALSE(d.archive.truncated);
  const std::string log = read_text(dir / "live" / "live.log");
  EXPECT_NE(log.find("page refresh killed by signal 11; the capture goes on"), std::string::npos) << log;
  EXPECT_FALSE(fs::exists(dir / "live" / "index.html"));
}

// GIVEN a capture of many volumes WHEN its live page is written THEN it reads only the last two
// volumes, says so, and counts exactly the samples those volumes hold (decoded here straight
// from their files): a refresh of a week-long capture reads two hours, not the week.
TEST(Live, APageOfALongCaptureReadsItsLastTwoVolumes) {
  const fs::path dir = temp_dir("volumes");
  test::write_emulated_capture(dir / "capture", test::preset_board("l3g4200d-array", 120.0), {}, {0.0, 65536});
  const auto volumes = link::archive_volumes(dir / "capture" / link::kArchiveName);
  ASSERT_GE(volumes.size(), 5u);
  std::size_t samples = 0;
  link::Decoder decoder({[&](const link::ScienceFrame& f, std::uint64_t) { samples += static_cast<std::size_t>(f.m_samples); }, {}, {}});
  for (std::size_t k = volumes.size() - 2; k < volumes.size(); ++k)
    (void)link::read_archive(volumes[k], [&](const link::ArchiveRecord& r) {
      if (r.type == link::RecordType::kData) decoder.push(r.payload);
    });
  decoder.finish();
  ASSERT_GT(samples, 0u);
  ASSERT_EQ(test::wait_exit(test::spawn({"live-page", (dir / "capture").string(), "--out", (dir / "live").string()})), 0);
  const std::string html = read_text(dir / "live" / "index.html");
  EXPECT_NE(html.find(fmt::format("Of the archive's last 2 volumes (of {})", volumes.size())), std::string::npos) << html;
  EXPECT_NE(html.find(fmt::format("6 gyros, {} samples", samples)), std::string::npos) << html;
}
