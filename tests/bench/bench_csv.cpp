// What a user runs on big CSV files, as whole processes, each against baselines measured in the
// same run (issue: whole-process speed):
// - BM_CsvRead: read_gyro_csv against BM_MemoryScan's pass over the same bytes (target: at
//   least 400 MB/s of file);
// - BM_FuseProcess: `gyrofuse fuse` of 2 M rows x 6 gyros with kf-sequential against the
//   in-memory engine plus reading and writing the same bytes (target: at most 1.5 s and at most
//   twice that sum; peak memory under 100 MB);
// - BM_AllanProcess: `gyrofuse allan --taus octave` of 8.64 M rows against the in-memory ADEV
//   plus the read (target: at most 0.8 s, peak memory under 3 bytes per byte of CSV).
// The files are written once per machine into $TMPDIR, full-precision values as a user's script
// writes them, and kept with a stamp.
#include <benchmark/benchmark.h>
#include <fcntl.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <optional>
#include <filesystem>
#include <fstream>
#include <vector>

#include "../process.hpp"
#include "gyrofuse/core/allan.hpp"
#include "gyrofuse/core/fusion.hpp"
#include "gyrofuse/core/simulator.hpp"
#include "gyrofuse/formats/csv.hpp"
#include "gyrofuse/formats/model_json.hpp"

namespace fs = std::filesystem;
using namespace gyrofuse;

namespace {

constexpr size_t kFuseRows = 2'000'000;
constexpr int kFuseGyros = 6;
constexpr size_t kAllanRows = 8'640'000;

double seconds_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

/// t_s,g1..gN of white noise around per-gyro offsets, made once and kept with a stamp. With
/// `decimals` the values are rounded to that many decimals and the time written as k / 100, as a
/// logger exports them (8.64 M rows then take 183 MB, the file of the issue); without, every
/// digit of a double, as a user's script writes them.
fs::path white_csv(const std::string& name, size_t rows, int gyros, std::optional<int> decimals = std::nullopt) {
  const fs::path path = fs::temp_directory_path() / ("gyrofuse_bench_" + name + ".csv");
  const fs::path stamp = fs::path(path.string() + ".complete");
  if (fs::exists(stamp)) return path;
  std::vector<std::string> header = {"t_s"};
  for (const auto& c : channel_names(gyros, 1)) header.push_back(c);
  formats::CsvWriter w(path, header);
  core::NormalSource normal(17);
  const double scale = decimals ? std::pow(10.0, *decimals) : 1.0;
  std::vector<double> row(header.size());
  for (size_t k = 0; k < rows; ++k) {
    row[0] = decimals ? static_cast<double>(k) / 100.0 : 0.01 * static_cast<double>(k);
    for (int i = 0; i < gyros; ++i) {
      const double v = 0.05 * i + 0.3 * normal.next();
      row[static_cast<size_t>(1 + i)] = decimals ? std::round(v * scale) / scale : v;
    }
    w.row(row);
  }
  w.close();
  std::ofstream(stamp) << rows << " rows\n";
  return path;
}

core::ArrayModel fuse_model() {
  core::ArrayModel m;
  m.dt_s = 0.01;
  m.sigma_dps.assign(kFuseGyros, 0.3);
  m.q_bias_dps2.assign(kFuseGyros, 1e-8);
  m.p0_bias_dps2.assign(kFuseGyros, 0.01);
  m.rho_white = 0.05;
  m.rho_bias = 0.2;
  m.rate_ar_coeff = 0.999;
  m.q_rate_dps2 = 1e-4;
  m.p0_rate_dps2 = 1.0;
  return m;
}

/// Every byte of the file, read once and summed: the floor any parser pays.
double memory_scan_s(const fs::path& path, std::vector<char>& bytes) {
  std::ifstream in(path, std::ios::binary);
  bytes.assign(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
  const auto t0 = std::chrono::steady_clock::now();
  size_t newlines = 0;
  for (char c : bytes) newlines += c == '\n';
  benchmark::DoNotOptimize(newlines);
  return seconds_since(t0);
}

}  // namespace

static void BM_CsvRead(benchmark::State& state) {
  const fs::path path = white_csv("fuse6", kFuseRows, kFuseGyros);
  const double mb = static_cast<double>(fs::file_size(path)) / 1e6;
  double read_s = 0.0;
  for (auto _ : state) {
    const auto t0 = std::chrono::steady_clock::now();
    benchmark::DoNotOptimize(formats::read_gyro_csv(path));
    read_s = seconds_since(t0);
  }
  std::vector<char> bytes;
  const double scan_s = memory_scan_s(path, bytes);
  state.counters["csv_MB"] = mb;
  state.counters["read_MBps"] = mb / read_s;
  state.counters["memory_scan_MBps"] = mb / scan_s;
  state.counters["read_over_scan"] = read_s / scan_s;
}
BENCHMARK(BM_CsvRead)->Unit(benchmark::kMillisecond)->Iterations(3);

static void BM_FuseProcess(benchmark::State& state) {
  const fs::path csv = white_csv("fuse6", kFuseRows, kFuseGyros);
  const fs::path model = fs::temp_directory_path() / "gyrofuse_bench_fuse6_model.json";
  const fs::path out = fs::temp_directory_path() / "gyrofuse_bench_fuse6_out.csv";
  formats::write_model(model, core::BoardModel::uniform(fuse_model()), "bench");
  test::ChildRun fuse;
  for (auto _ : state) fuse = test::run_measured({"fuse", csv.string(), "--method", "kf-sequential", "--model",
                                                  model.string(), "--out", out.string()});
  // Baselines in this run: the read, the engine on the table in memory, and the write.
  auto t0 = std::chrono::steady_clock::now();
  const GyroTable table = formats::read_gyro_csv(csv);
  const double read_s = seconds_since(t0);
  const core::FuserFactory factory(fuse_model(), {core::Method::kKfSequential, false});
  t0 = std::chrono::steady_clock::now();
  const core::FusedSeries fused = core::fuse_axis(factory, core::Arith::kDouble, table.rate_dps);
  const double engine_s = seconds_since(t0);
  t0 = std::chrono::steady_clock::now();
  {
    formats::CsvWriter w(out, {"t_s", "rate_dps", "sigma_dps"});
    for (size_t k = 0; k < table.samples(); ++k) {
      const double row[] = {table.t_s[k], fused.rate_dps[k], fused.sigma_dps[k]};
      w.row(row);
    }
    w.close();
  }
  const double write_s = seconds_since(t0);
  state.counters["process_s"] = fuse.wall_s;
  state.counters["process_peak_MiB"] = fuse.peak_mib;
  state.counters["read_s"] = read_s;
  state.counters["engine_s"] = engine_s;
  state.counters["write_s"] = write_s;
  state.counters["process_over_parts"] = fuse.wall_s / (read_s + engine_s + write_s);
}
BENCHMARK(BM_FuseProcess)->Unit(benchmark::kSecond)->Iterations(3);

static void BM_AllanProcess(benchmark::State& state) {
  const fs::path csv = white_csv("white8", kAllanRows, 1, 8);
  const fs::path json = fs::temp_directory_path() / "gyrofuse_bench_white_allan.json";
  test::ChildRun allan;
  for (auto _ : state) allan = test::run_measured({"allan", csv.string(), "--taus", "octave", "--json", json.string()});
  auto t0 = std::chrono::steady_clock::now();
  const GyroTable table = formats::read_gyro_csv(csv);
  const double read_s = seconds_since(t0);
  t0 = std::chrono::steady_clock::now();
  benchmark::DoNotOptimize(core::overlapping_adev(table.rate_dps, 0.01, core::TauGrid::kOctave));
  const double adev_s = seconds_since(t0);
  const double csv_mib = static_cast<double>(fs::file_size(csv)) / (1024.0 * 1024.0);
  state.counters["process_s"] = allan.wall_s;
  state.counters["process_peak_MiB"] = allan.peak_mib;
  state.counters["peak_bytes_per_csv_byte"] = allan.peak_mib / csv_mib;
  state.counters["read_s"] = read_s;
  state.counters["adev_s"] = adev_s;
  state.counters["process_over_parts"] = allan.wall_s / (read_s + adev_s);
}
BENCHMARK(BM_AllanProcess)->Unit(benchmark::kSecond)->Iterations(3);
