// `gyrofuse identify` as a user runs it (issue 12): a 10 min capture of the two-sided-array
// preset (8 gyros x 3 axes at 62.5 Hz, 24 poses of 23 s, about 37,500 rows), as a whole process,
// against reading the same CSV in this process, measured in the same run (target: under 2 s).
#include <benchmark/benchmark.h>

#include <chrono>
#include <filesystem>

#include "../process.hpp"
#include "gyrofuse/core/identify.hpp"
#include "gyrofuse/formats/csv.hpp"
#include "gyrofuse/pipeline/inputs.hpp"
#include "gyrofuse/formats/model_json.hpp"

namespace fs = std::filesystem;
using namespace gyrofuse;

namespace {

double seconds_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

/// The preset's board for 10 min: 24 rests of 23 s with 2 s turns (598 s).
fs::path ten_minute_capture() {
  const fs::path csv = fs::temp_directory_path() / "gyrofuse_bench_two_sided_10min.csv";
  core::SimulationSpec spec = formats::read_simulation_spec(fs::path(GYROFUSE_SOURCE_DIR) / "assets/presets/two-sided-array.json");
  spec.motion.front().poses = 24;
  spec.duration_s = core::segment_duration(spec.motion.front());
  (void)pipeline::write_simulation(spec, {csv, {}, {}, "", {}});
  return csv;
}

}  // namespace

static void BM_IdentifyProcess(benchmark::State& state) {
  const fs::path csv = ten_minute_capture();
  const fs::path model = fs::temp_directory_path() / "gyrofuse_bench_two_sided_model.json";
  test::ChildRun identify;
  for (auto _ : state) identify = test::run_measured({"identify", csv.string(), "--out", model.string(), "--detect-mounting"});
  // Baselines in this run: the read alone, and identification of the table in memory.
  auto t0 = std::chrono::steady_clock::now();
  const GyroTable table = formats::read_gyro_csv(csv);
  const double read_s = seconds_since(t0);
  std::vector<std::vector<double>> axes;
  for (int a = 0; a < 3; ++a) axes.push_back(table.axis_samples(a));
  core::IdentifyOptions options;
  options.detect_mounting = true;
  t0 = std::chrono::steady_clock::now();
  benchmark::DoNotOptimize(core::identify_model(axes, table.gyros, table.period_s(), options));
  const double engine_s = seconds_since(t0);
  state.counters["rows"] = static_cast<double>(table.samples());
  state.counters["process_s"] = identify.wall_s;
  state.counters["process_peak_MiB"] = identify.peak_mib;
  state.counters["read_s"] = read_s;
  state.counters["engine_s"] = engine_s;
  state.counters["process_over_read"] = identify.wall_s / read_s;
}
BENCHMARK(BM_IdentifyProcess)->Unit(benchmark::kSecond)->Iterations(3);
