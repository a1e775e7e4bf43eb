// Overlapping ADEV of 24 h at 100 Hz, against a naive O(N m) implementation in the same run.
#include <benchmark/benchmark.h>

#include <chrono>
#include <cmath>

#include "gyrofuse/core/allan.hpp"
#include "gyrofuse/core/simulator.hpp"

using namespace gyrofuse::core;

namespace {

const std::vector<double>& day() {
  static const std::vector<double> y = [] {
    std::vector<double> v(8'640'000);
    NormalSource normal(3);
    for (double& x : v) x = 0.6 * normal.next();
    return v;
  }();
  return y;
}

/// Naive overlapping AVAR at one m: every window average summed directly, O(N m).
double naive_avar(const std::vector<double>& y, long long m) {
  double s = 0.0;
  const long long n = static_cast<long long>(y.size());
  for (long long k = 0; k + 2 * m <= n; ++k) {
    double a = 0.0, b = 0.0;
    for (long long j = 0; j < m; ++j) {
      a += y[static_cast<size_t>(k + j)];
      b += y[static_cast<size_t>(k + m + j)];
    }
    const double d = (b - a) / static_cast<double>(m);
    s += d * d;
  }
  return s / (2.0 * static_cast<double>(n - 2 * m + 1));
}

void BM_Adev(benchmark::State& state, TauGrid grid) {
  const auto& y = day();
  benchmark::DoNotOptimize(overlapping_adev(y, 0.01, grid));  // first touch of the reused buffers
  for (auto _ : state) benchmark::DoNotOptimize(overlapping_adev(y, 0.01, grid));
  // Baseline in this run: the naive method on the octave points m <= 64 (the rest would take
  // hours); the ratio compares the same points.
  const auto t0 = std::chrono::steady_clock::now();
  for (long long m = 1; m <= 64; m *= 2) benchmark::DoNotOptimize(naive_avar(y, m));
  const double naive_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  const auto t1 = std::chrono::steady_clock::now();
  benchmark::DoNotOptimize(overlapping_adev(std::span<const double>(y), 0.01, TauGrid::kOctave));
  const double fast_octave_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t1).count();
  state.counters["naive_m1_to_64_s"] = naive_s;
  state.counters["speedup_vs_naive_m1_to_64"] = naive_s / (fast_octave_s * 7.0 / static_cast<double>(tau_factors(static_cast<long long>(y.size()), TauGrid::kOctave).size()));
}

}  // namespace

BENCHMARK_CAPTURE(BM_Adev, octave, TauGrid::kOctave)->Unit(benchmark::kMillisecond)->Iterations(3);
BENCHMARK_CAPTURE(BM_Adev, dense, TauGrid::kDense)->Unit(benchmark::kMillisecond)->Iterations(3);
