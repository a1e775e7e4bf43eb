// The ground reference at the size issue 13 names: 24 h at 100 Hz, 3 axes, N = 6 through
// `smoother` (adaptive) and `smoother-fixed`, one core, against the BLUE of the same samples
// in the same run (the BLUE series is the smoother's input, so the ratio is the smoother's
// own cost), and against the same three axes smoothed one at a time (one lane each). Target:
// under 10 s for the three axes, peak memory under 1 GiB.
#include <benchmark/benchmark.h>
#include <sys/resource.h>

#include <chrono>

#include "gyrofuse/core/fusion.hpp"
#include "gyrofuse/core/simulator.hpp"
#include "gyrofuse/core/smoother.hpp"

using namespace gyrofuse;

namespace {

constexpr std::size_t kDaySteps = 24 * 3600 * 100;

core::ArrayModel board_model() {
  core::ArrayModel m;
  m.sigma_dps = {0.55, 0.6, 0.65, 0.58, 0.62, 0.6};
  m.q_bias_dps2.assign(6, 1e-9);
  m.p0_bias_dps2.assign(6, 0.01);
  m.rho_white = 0.1;
  return m;
}

/// One axis of a day: a turn of 90 deg (half-sine rate, 2 s) every 25 s, and white noise.
std::vector<double> day_of_samples(std::uint64_t seed) {
  core::NormalSource normal(seed);
  std::vector<double> y(kDaySteps * 6);
  for (std::size_t k = 0; k < kDaySteps; ++k) {
    const double t = std::fmod(static_cast<double>(k) * 0.01, 25.0);
    const double rate = t < 2.0 ? 45.0 * std::sin(3.141592653589793 * t / 2.0) : 0.0;
    for (std::size_t i = 0; i < 6; ++i) y[k * 6 + i] = rate + 0.6 * normal.next();
  }
  return y;
}

double seconds_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

double peak_mib() {
  rusage u{};
  getrusage(RUSAGE_SELF, &u);
  return static_cast<double>(u.ru_maxrss) / 1024.0;
}

void smooth_day(benchmark::State& state, core::GroundMethod method) {
  const core::ArrayModel m = board_model();
  const std::vector<double> y = day_of_samples(7);
  double blue_s = 0.0, lanes_s = 0.0, one_by_one_s = 0.0, sum = 0.0;
  for (auto _ : state) {
    auto t0 = std::chrono::steady_clock::now();
    const core::BlueSeries z = core::blue_series(m, y);
    blue_s = 3.0 * seconds_since(t0);
    const core::SpanReader<double> reader(z.z_dps);
    const std::vector<core::ArrayModel> models(3, m);
    const std::vector<core::BlueAxis> axes(3, core::BlueAxis{&reader, z.gyro_mean_dps});
    const std::vector<core::GroundOptions> options(3);
    t0 = std::chrono::steady_clock::now();
    (void)core::smooth_axes_blocks(models, method, axes,
                                   [&](std::size_t, std::size_t, std::span<const core::SmoothedRate> b) { sum += b.front().rate_dps; }, options);
    lanes_s = seconds_since(t0);
    t0 = std::chrono::steady_clock::now();
    for (int axis = 0; axis < 3; ++axis)
      (void)core::smooth_axis_blocks(m, method, z, [&](std::size_t, std::span<const core::SmoothedRate> b) { sum += b.front().rate_dps; });
    one_by_one_s = seconds_since(t0);
  }
  benchmark::DoNotOptimize(sum);
  state.counters["smoother_3_axes_s"] = lanes_s;
  state.counters["one_axis_at_a_time_s"] = one_by_one_s;
  state.counters["blue_3_axes_s"] = blue_s;
  state.counters["smoother_over_blue"] = lanes_s / blue_s;
  state.counters["lanes_over_one_at_a_time"] = lanes_s / one_by_one_s;
  state.counters["peak_MiB"] = peak_mib();
}

}  // namespace

static void BM_SmootherDay(benchmark::State& state) { smooth_day(state, core::GroundMethod::kSmoother); }
static void BM_SmootherFixedDay(benchmark::State& state) { smooth_day(state, core::GroundMethod::kSmootherFixed); }
BENCHMARK(BM_SmootherDay)->Unit(benchmark::kSecond)->Iterations(1);
BENCHMARK(BM_SmootherFixedDay)->Unit(benchmark::kSecond)->Iterations(1);
