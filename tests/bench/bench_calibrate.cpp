// `gyrofuse calibrate` as a user runs it (issue 28): the rate-table programme of the
// two-sided-array preset about x, y and z (19 min, 8 gyros x 3 axes at 62.5 Hz, 71,063 rows), as
// a whole process, against reading the same CSV and the fit in memory, in the same run (target:
// under 2 s).
#include <benchmark/benchmark.h>

#include <chrono>
#include <filesystem>

#include "../process.hpp"
#include "gyrofuse/core/calibration.hpp"
#include "gyrofuse/formats/csv.hpp"
#include "gyrofuse/formats/model_json.hpp"
#include "gyrofuse/pipeline/inputs.hpp"

namespace fs = std::filesystem;
using namespace gyrofuse;

namespace {

double seconds_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

struct TableFiles {
  fs::path samples, truth, model;
};

TableFiles rate_table_run() {
  const fs::path dir = fs::temp_directory_path();
  TableFiles f{dir / "gyrofuse_bench_rate_table.csv", dir / "gyrofuse_bench_rate_table_truth.csv", dir / "gyrofuse_bench_rate_table_model.json"};
  core::SimulationSpec spec = formats::read_simulation_spec(fs::path(GYROFUSE_SOURCE_DIR) / "assets/presets/two-sided-array.json");
  spec.motion = core::rate_step_programme(7);
  spec.duration_s = core::programme_duration(spec.motion);
  (void)pipeline::write_simulation(spec, {f.samples, f.truth, f.model, "bench", {}});
  return f;
}

}  // namespace

static void BM_CalibrateProcess(benchmark::State& state) {
  const TableFiles f = rate_table_run();
  const fs::path out = fs::temp_directory_path() / "gyrofuse_bench_calibrated.json";
  test::ChildRun calibrate;
  for (auto _ : state)
    calibrate = test::run_measured({"calibrate", f.samples.string(), "--truth", f.truth.string(), "--model", f.model.string(), "--out", out.string()});
  // Baselines in this run: the read alone, and the fit of the table in memory.
  auto t0 = std::chrono::steady_clock::now();
  const GyroTable table = formats::read_gyro_csv(f.samples);
  const TruthTable truth = formats::read_truth_csv(f.truth);
  const double read_s = seconds_since(t0);
  t0 = std::chrono::steady_clock::now();
  benchmark::DoNotOptimize(core::calibrate_rate_table(table.rate_dps, table.gyros, table.period_s(), truth.rate_dps, formats::read_model(f.model).mounting));
  const double fit_s = seconds_since(t0);
  state.counters["rows"] = static_cast<double>(table.samples());
  state.counters["process_s"] = calibrate.wall_s;
  state.counters["process_peak_MiB"] = calibrate.peak_mib;
  state.counters["read_s"] = read_s;
  state.counters["fit_s"] = fit_s;
  state.counters["process_over_read"] = calibrate.wall_s / read_s;
}
BENCHMARK(BM_CalibrateProcess)->Unit(benchmark::kSecond)->Iterations(3);
