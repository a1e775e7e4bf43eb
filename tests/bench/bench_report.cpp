// The report of a 24 h capture (100 Hz, six 3-axis gyros, the L3G4200D preset board), as a user
// runs it: `gyrofuse report CAPTURE` in a child process, with its wall time and peak resident
// memory (wait4). Baseline in the same run: `gyrofuse decode` of the same capture, the floor
// any report pays to read the archive. Targets (issue: reports): under 60 s and 1 GiB.
//
// The capture is made once per machine (the emulator straight into an archive, about a minute)
// and kept in $TMPDIR/gyrofuse_bench_24h with a stamp naming its size.
#include <benchmark/benchmark.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "../emulated_capture.hpp"
#include "../process.hpp"

namespace fs = std::filesystem;
using namespace gyrofuse;

namespace {

constexpr int kSeconds = 24 * 3600;

fs::path capture_24h() {
  const fs::path dir = fs::temp_directory_path() / "gyrofuse_bench_24h";
  const fs::path stamp = dir / "complete";
  if (fs::exists(stamp)) return dir;
  fs::remove_all(dir);
  test::write_emulated_capture(dir, test::preset_board("l3g4200d-array", kSeconds));
  std::ofstream(stamp) << kSeconds << " s\n";
  return dir;
}

struct ChildRun {
  double wall_s = NAN;
  double peak_mib = NAN;
};

/// gyrofuse with these arguments, output discarded; wall time and peak RSS of the child.
ChildRun run_gyrofuse(std::vector<std::string> args) {
  const auto t0 = std::chrono::steady_clock::now();
  const pid_t pid = test::spawn(std::move(args));
  int status = 0;
  rusage usage{};
  ::wait4(pid, &status, 0, &usage);
  ChildRun r;
  if (WIFEXITED(status) && WEXITSTATUS(status) == 0) {
    r.wall_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    r.peak_mib = static_cast<double>(usage.ru_maxrss) / 1024.0;  // ru_maxrss is in KiB
  }
  return r;
}

}  // namespace

static void BM_Report24hCapture(benchmark::State& state) {
  const fs::path capture = capture_24h();
  const fs::path out = fs::temp_directory_path() / "gyrofuse_bench_24h_report";
  ChildRun decode, report;
  for (auto _ : state) {
    decode = run_gyrofuse({"decode", capture.string(), "--json", (fs::temp_directory_path() / "gyrofuse_bench_24h_stats.json").string()});
    fs::remove_all(out);
    report = run_gyrofuse({"report", capture.string(), "--out", out.string()});
  }
  state.counters["report_s"] = report.wall_s;
  state.counters["report_peak_MiB"] = report.peak_mib;
  state.counters["decode_s"] = decode.wall_s;
  state.counters["decode_peak_MiB"] = decode.peak_mib;
  state.counters["report_over_decode"] = report.wall_s / decode.wall_s;
  state.counters["within_60s_1GiB"] = report.wall_s < 60.0 && report.peak_mib < 1024.0 ? 1.0 : 0.0;
}
BENCHMARK(BM_Report24hCapture)->Unit(benchmark::kSecond)->Iterations(1);
