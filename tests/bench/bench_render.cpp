// Time per figure with decimation, against the same figure undecimated in the same run.
#include <benchmark/benchmark.h>

#include <chrono>
#include <cmath>
#include <filesystem>

#include "gyrofuse/core/allan.hpp"
#include "gyrofuse/core/simulator.hpp"
#include "gyrofuse/render/figures.hpp"
#include "gyrofuse/render/renderer.hpp"

using namespace gyrofuse;

namespace {

render::Figure long_series(size_t n) {
  render::Figure f;
  f.x_label = "time";
  f.y_label = "rate (deg/s)";
  f.time_axis = true;
  render::Line l{"gyro", std::vector<double>(n), std::vector<double>(n), render::palette::kBlue, 1.0f, 255};
  core::NormalSource normal(1);
  for (size_t k = 0; k < n; ++k) {
    l.x[k] = static_cast<double>(k) * 0.01;
    l.y[k] = 0.6 * normal.next();
  }
  f.lines.push_back(std::move(l));
  return f;
}

std::filesystem::path png(const char* name) { return std::filesystem::temp_directory_path() / name; }

}  // namespace

static void BM_WindowSetup(benchmark::State& state) {
  for (auto _ : state) {
    render::Renderer r;
    render::Figure f;
    f.lines.push_back({"", {0, 1}, {0, 1}, render::palette::kBlack, 1.0f, 255});
    r.render(f, png("gyrofuse_bench_setup.png"));
  }
}
BENCHMARK(BM_WindowSetup)->Unit(benchmark::kMillisecond)->Iterations(1);

static void BM_TimeSeries10M(benchmark::State& state) {
  const render::Figure f = long_series(10'000'000);
  render::Renderer fast;
  fast.render(f, png("gyrofuse_bench_ts.png"));  // warm the window
  for (auto _ : state) fast.render(f, png("gyrofuse_bench_ts.png"));
  render::RenderOptions raw;
  raw.decimate = false;
  render::Renderer slow(raw);
  const auto t0 = std::chrono::steady_clock::now();
  slow.render(f, png("gyrofuse_bench_ts_raw.png"));
  state.counters["undecimated_s"] = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}
BENCHMARK(BM_TimeSeries10M)->Unit(benchmark::kMillisecond)->Iterations(3);

static void BM_AllanPlot(benchmark::State& state) {
  core::NormalSource normal(2);
  std::vector<double> y(8'640'000);
  for (double& v : y) v = 0.6 * normal.next();
  const core::AllanCurve c = core::overlapping_adev(y, 0.01, core::TauGrid::kDense);
  std::vector<render::AllanSeries> series;
  for (int g = 0; g < 8; ++g) {
    render::AllanSeries s{"series", {}, {}, {}, {}, render::palette::kBlue, g == 7};
    for (const auto& p : c.points) {
      s.tau_s.push_back(p.tau_s);
      s.adev_dps.push_back(p.adev * (1.0 + 0.1 * g));
      s.ci_lo_dps.push_back(p.ci_lo);
      s.ci_hi_dps.push_back(p.ci_hi);
    }
    series.push_back(std::move(s));
  }
  const render::Figure f = render::allan_figure(series, {3.6, 8.9, std::nullopt, 4.0, 10.0}, "Allan");
  render::Renderer r;
  r.render(f, png("gyrofuse_bench_allan.png"));
  for (auto _ : state) r.render(f, png("gyrofuse_bench_allan.png"));
}
BENCHMARK(BM_AllanPlot)->Unit(benchmark::kMillisecond)->Iterations(3);
