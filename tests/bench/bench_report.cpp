// The report of a 24 h capture (100 Hz, six 3-axis gyros, the L3G4200D preset board), as a user
// runs it: `gyrofuse report CAPTURE` in a child process, with its wall time and peak resident
// memory (wait4). Baseline in the same run: `gyrofuse decode` of the same capture, the floor
// any report pays to read the archive. Targets (issue: reports): under 60 s and 1 GiB.
//
// The captures are made once per machine (the emulator straight into an archive, about a minute
// a day) and kept in $TMPDIR/gyrofuse_bench_24h and gyrofuse_bench_7d with a stamp naming their size.
#include <benchmark/benchmark.h>

#include <sys/wait.h>

#include <algorithm>
#include <chrono>
#include <csignal>
#include <filesystem>
#include <fstream>
#include <functional>
#include <string>
#include <thread>
#include <vector>

#include "../emulated_capture.hpp"
#include "../process.hpp"

namespace fs = std::filesystem;
using namespace gyrofuse;

namespace {

constexpr int kDaySeconds = 24 * 3600;
constexpr int kWeekSeconds = 7 * kDaySeconds;

/// The preset board's capture of `seconds`, made once per machine in $TMPDIR/<name>.
fs::path cached_capture(const std::string& name, int seconds) {
  const fs::path dir = fs::temp_directory_path() / name;
  const fs::path stamp = dir / "complete";
  if (fs::exists(stamp)) return dir;
  fs::remove_all(dir);
  test::write_emulated_capture(dir, test::preset_board("l3g4200d-array", seconds));
  std::ofstream(stamp) << seconds << " s\n";
  return dir;
}

fs::path capture_24h() { return cached_capture("gyrofuse_bench_24h", kDaySeconds); }

/// A command of a day and of a week in the same run, `argv` naming the capture: issue 29 asks
/// the week for at most 1.2x the day's peak memory and 7.7x its time.
void week_against_day(benchmark::State& state, const std::function<std::vector<std::string>(const fs::path&)>& argv) {
  const fs::path day = capture_24h(), week = cached_capture("gyrofuse_bench_7d", kWeekSeconds);
  test::ChildRun on_day, on_week;
  for (auto _ : state) {
    on_day = test::run_measured(argv(day));
    on_week = test::run_measured(argv(week));
  }
  state.counters["day_s"] = on_day.wall_s;
  state.counters["day_peak_MiB"] = on_day.peak_mib;
  state.counters["week_s"] = on_week.wall_s;
  state.counters["week_peak_MiB"] = on_week.peak_mib;
  state.counters["week_over_day_time"] = on_week.wall_s / on_day.wall_s;
  state.counters["week_over_day_memory"] = on_week.peak_mib / on_day.peak_mib;
}

fs::path bench_file(const std::string& name) { return fs::temp_directory_path() / ("gyrofuse_bench_week_" + name); }

/// The day's identified model, for the fuse runs (made once per run, outside the timing).
fs::path day_model() {
  const fs::path model = bench_file("model.json");
  if (!fs::exists(model)) (void)test::run_measured({"identify", capture_24h().string(), "--out", model.string()});
  return model;
}

/// `fuse --method <method>` of a capture into a CSV.
std::function<std::vector<std::string>(const fs::path&)> fuse_argv(const std::string& method) {
  return [method, model = day_model()](const fs::path& capture) {
    return std::vector<std::string>{"fuse", capture.string(), "--model", model.string(), "--method", method, "--out", bench_file(method + ".csv").string()};
  };
}

/// Resident memory of a running process (VmRSS), in KiB; 0 once it has gone.
long rss_kib(pid_t pid) {
  std::ifstream status("/proc/" + std::to_string(pid) + "/status");
  for (std::string key; status >> key;) {
    if (key == "VmRSS:") {
      long kib = 0;
      status >> kib;
      return kib;
    }
    status.ignore(1 << 12, '\n');
  }
  return 0;
}

/// Bytes in a capture's archive volumes so far.
std::uintmax_t archive_bytes(const fs::path& capture) {
  std::uintmax_t bytes = 0;
  std::error_code ec;
  for (const auto& f : fs::directory_iterator(capture, ec))
    if (f.path().filename().string().starts_with("raw")) bytes += f.file_size(ec);
  return bytes;
}

}  // namespace

static void BM_Report24hCapture(benchmark::State& state) {
  const fs::path capture = capture_24h();
  const fs::path out = fs::temp_directory_path() / "gyrofuse_bench_24h_report";
  test::ChildRun decode, report;
  for (auto _ : state) {
    decode = test::run_measured({"decode", capture.string(), "--json", (fs::temp_directory_path() / "gyrofuse_bench_24h_stats.json").string()});
    fs::remove_all(out);
    report = test::run_measured({"report", capture.string(), "--out", out.string()});
  }
  state.counters["report_s"] = report.wall_s;
  state.counters["report_peak_MiB"] = report.peak_mib;
  state.counters["decode_s"] = decode.wall_s;
  state.counters["decode_peak_MiB"] = decode.peak_mib;
  state.counters["report_over_decode"] = report.wall_s / decode.wall_s;
  state.counters["within_60s_1GiB"] = report.wall_s < 60.0 && report.peak_mib < 1024.0 ? 1.0 : 0.0;
}
BENCHMARK(BM_Report24hCapture)->Unit(benchmark::kSecond)->Iterations(1);

// `gyrofuse identify` of the same capture (issue 29: at most 10 s), against decode in the same run.
static void BM_Identify24hCapture(benchmark::State& state) {
  const fs::path capture = capture_24h();
  const fs::path model = fs::temp_directory_path() / "gyrofuse_bench_24h_model.json";
  test::ChildRun decode, identify;
  for (auto _ : state) {
    decode = test::run_measured({"decode", capture.string(), "--json", (fs::temp_directory_path() / "gyrofuse_bench_24h_stats.json").string()});
    identify = test::run_measured({"identify", capture.string(), "--out", model.string()});
  }
  state.counters["identify_s"] = identify.wall_s;
  state.counters["identify_peak_MiB"] = identify.peak_mib;
  state.counters["decode_s"] = decode.wall_s;
  state.counters["identify_over_decode"] = identify.wall_s / decode.wall_s;
}
BENCHMARK(BM_Identify24hCapture)->Unit(benchmark::kSecond)->Iterations(1);

// The week's capture (2.2 GB, made once, several minutes) against the day's, for each command
// that reads a whole capture.
static void BM_ReportWeekAgainstDay(benchmark::State& state) {
  week_against_day(state, [](const fs::path& capture) {
    fs::remove_all(bench_file("report"));
    return std::vector<std::string>{"report", capture.string(), "--out", bench_file("report").string()};
  });
}
static void BM_IdentifyWeekAgainstDay(benchmark::State& state) {
  week_against_day(state, [](const fs::path& capture) {
    return std::vector<std::string>{"identify", capture.string(), "--out", bench_file("identify.json").string()};
  });
}
static void BM_AllanWeekAgainstDay(benchmark::State& state) {
  week_against_day(state, [](const fs::path& capture) {
    return std::vector<std::string>{"allan", capture.string(), "--json", bench_file("allan.json").string()};
  });
}
static void BM_FuseWeekAgainstDay(benchmark::State& state) { week_against_day(state, fuse_argv("kf-sequential")); }
static void BM_FuseSmootherWeekAgainstDay(benchmark::State& state) { week_against_day(state, fuse_argv("smoother")); }
static void BM_DecodeWeekAgainstDay(benchmark::State& state) {
  week_against_day(state, [](const fs::path& capture) {
    return std::vector<std::string>{"decode", capture.string(), "--json", bench_file("stats.json").string()};
  });
}
BENCHMARK(BM_ReportWeekAgainstDay)->Unit(benchmark::kSecond)->Iterations(1);
BENCHMARK(BM_IdentifyWeekAgainstDay)->Unit(benchmark::kSecond)->Iterations(1);
BENCHMARK(BM_AllanWeekAgainstDay)->Unit(benchmark::kSecond)->Iterations(1);
BENCHMARK(BM_FuseWeekAgainstDay)->Unit(benchmark::kSecond)->Iterations(1);
BENCHMARK(BM_FuseSmootherWeekAgainstDay)->Unit(benchmark::kSecond)->Iterations(1);
BENCHMARK(BM_DecodeWeekAgainstDay)->Unit(benchmark::kSecond)->Iterations(1);

// `capture --live` of a week emulated at 3600x over a pseudo-terminal: an emulated hour a second,
// a volume per emulated hour (13 MiB), the live page refreshed every second from the archive's
// last volumes. The capture's resident memory is sampled each second, the emulated hour read
// from the archive's size; issue 29 asks the last hour's at most 10 % above the first hour's.
static void BM_CaptureWeekFlatMemory(benchmark::State& state) {
  const fs::path dir = fs::temp_directory_path() / "gyrofuse_bench_capture_week";
  const fs::path link = dir / "link", capture = dir / "capture";
  std::vector<std::pair<std::uintmax_t, long>> samples;  // archive bytes, capture's VmRSS (KiB)
  for (auto _ : state) {
    fs::remove_all(dir);
    fs::create_directories(dir);
    const pid_t emulator = test::spawn({"emulate", "--pty", "--link", link.string(), "--speed", "3600", "--duration", "168h", "--seed", "7"});
    for (int i = 0; i < 100 && !fs::exists(link); ++i) std::this_thread::sleep_for(std::chrono::milliseconds(100));
    const pid_t capturer = test::spawn({"capture", "--port", link.string(), "--out", capture.string(), "--volume", "13MiB", "--live",
                                        (dir / "live").string(), "--live-interval", "1"});
    while (::waitpid(emulator, nullptr, WNOHANG) == 0) {
      samples.emplace_back(archive_bytes(capture), rss_kib(capturer));
      std::this_thread::sleep_for(std::chrono::seconds(1));
    }
    std::this_thread::sleep_for(std::chrono::seconds(5));  // the capture drains the pty
    ::kill(capturer, SIGINT);
    (void)test::wait_exit(capturer);
  }
  const double per_hour = static_cast<double>(archive_bytes(capture)) / 168.0;
  long first = 0, last = 0;
  for (const auto& [bytes, kib] : samples) {
    const double hour = static_cast<double>(bytes) / per_hour;
    if (hour < 1.0) first = std::max(first, kib);
    if (hour >= 167.0) last = std::max(last, kib);
  }
  state.counters["first_hour_MiB"] = static_cast<double>(first) / 1024.0;
  state.counters["last_hour_MiB"] = static_cast<double>(last) / 1024.0;
  state.counters["last_over_first"] = static_cast<double>(last) / static_cast<double>(first);
  state.counters["samples"] = static_cast<double>(samples.size());
}
BENCHMARK(BM_CaptureWeekFlatMemory)->Unit(benchmark::kSecond)->Iterations(1);
