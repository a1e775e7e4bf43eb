// A bench of several boards as a user runs it: emulated boards on pseudo-terminals at real time
// (--speed 1, 100 Hz), and one `gyrofuse checkout` of 25 s over them, in child processes.
// Baseline in the same run: the checkout of one board. Targets (issue: a bench of several
// boards): three boards in at most 1.3x one board's time; eight boards with every byte
// accounted and the captures' CPU under 10 % of one core per board (bench.json "capture").
#include <benchmark/benchmark.h>
#include <sys/wait.h>
#include <unistd.h>

#include <csignal>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <string>
#include <thread>
#include <vector>

#include "../process.hpp"

namespace fs = std::filesystem;
using namespace gyrofuse;

namespace {

constexpr double kCaptureS = 25.0;

struct BenchRun {
  test::ChildRun checkout;
  nlohmann::json listing;  ///< bench.json; null for one board
};

/// `boards` emulated boards, then one checkout of all of them.
BenchRun run_bench(int boards) {
  const fs::path dir = fs::temp_directory_path() / ("gyrofuse_bench_boards_" + std::to_string(boards));
  fs::remove_all(dir);
  fs::create_directories(dir);
  std::vector<pid_t> emulators;
  std::vector<std::string> args = {"checkout", "--duration", "25", "--out", (dir / "out").string(), "--spec", "none"};
  for (int i = 1; i <= boards; ++i) {
    const fs::path link = dir / ("tty" + std::to_string(i));
    emulators.push_back(test::spawn({"emulate", "--pty", "--link", link.string(), "--duration", "60", "--board-serial", "GF-BM-" + std::to_string(i)}));
    args.insert(args.end(), {"--port", link.string()});
  }
  for (int i = 1; i <= boards; ++i)
    for (int wait = 0; wait < 100 && !fs::exists(dir / ("tty" + std::to_string(i))); ++wait) std::this_thread::sleep_for(std::chrono::milliseconds(50));
  BenchRun run;
  run.checkout = test::run_measured(args);
  for (const pid_t pid : emulators) {
    ::kill(pid, SIGTERM);
    test::wait_exit(pid);
  }
  if (std::ifstream in(dir / "out" / "bench.json"); in) run.listing = nlohmann::json::parse(in);
  return run;
}

/// Frames the boards sent that their reports did not receive whole: refused or missing.
double frames_lost_or_refused(const nlohmann::json& listing, const fs::path& out) {
  double frames = 0.0;
  for (const auto& b : listing["boards"]) {
    std::ifstream in(out / b["dir"].get<std::string>() / "report" / "summary.json");
    const auto link = nlohmann::json::parse(in)["link"];
    frames += link["frames_rejected_crc"].get<double>() + link["frames_rejected_header"].get<double>() +
             link["frames_rejected_length"].get<double>() + link["frames_missing"].get<double>();
  }
  return frames;
}

}  // namespace

static void BM_BenchThreeBoardsAgainstOne(benchmark::State& state) {
  BenchRun one, three;
  for (auto _ : state) {
    one = run_bench(1);
    three = run_bench(3);
  }
  state.counters["one_board_s"] = one.checkout.wall_s;
  state.counters["three_boards_s"] = three.checkout.wall_s;
  state.counters["three_over_one"] = three.checkout.wall_s / one.checkout.wall_s;
}
BENCHMARK(BM_BenchThreeBoardsAgainstOne)->Unit(benchmark::kSecond)->Iterations(1);

static void BM_BenchEightBoards(benchmark::State& state) {
  BenchRun eight;
  for (auto _ : state) eight = run_bench(8);
  const auto& capture = eight.listing["capture"];
  state.counters["checkout_s"] = eight.checkout.wall_s;
  state.counters["capture_cpu_per_board_of_one_core"] = capture["cpu"]["value"].get<double>() / (8.0 * kCaptureS);
  state.counters["frames_lost_or_refused"] =
      frames_lost_or_refused(eight.listing, fs::temp_directory_path() / "gyrofuse_bench_boards_8" / "out");
}
BENCHMARK(BM_BenchEightBoards)->Unit(benchmark::kSecond)->Iterations(1);
