// ns per array step for every method, as a ratio against kf-batch measured in the same run.
#include <benchmark/benchmark.h>

#include <algorithm>
#include <array>
#include <chrono>
#include <string>

#include "gyrofuse/core/fusion.hpp"
#include "gyrofuse/core/simulator.hpp"

using namespace gyrofuse::core;

namespace {

ArrayModel model(int n) {
  ArrayModel m;
  for (int i = 0; i < n; ++i) {
    m.sigma_dps.push_back(0.55 + 0.01 * i);
    m.q_bias_dps2.push_back(1e-8 * (1 + i % 3));
    m.p0_bias_dps2.push_back(0.01);
  }
  m.rho_white = 0.1;
  m.rho_bias = 0.3;
  m.rate_ar_coeff = 0.999;
  m.q_rate_dps2 = 1e-4;
  return m;
}

std::vector<double> samples(int n, int steps) {
  NormalSource normal(5);
  std::vector<double> y(static_cast<size_t>(n * steps));
  for (double& v : y) v = 0.6 * normal.next();
  return y;
}

double ns_per_step(AxisFuser<double>& f, const std::vector<double>& y, int n, int steps) {
  const auto t0 = std::chrono::steady_clock::now();
  double sink = 0.0;
  for (int k = 0; k < steps; ++k) sink += f.step(std::span<const double>(&y[static_cast<size_t>(k * n)], static_cast<size_t>(n))).rate_dps;
  benchmark::DoNotOptimize(sink);
  return std::chrono::duration<double, std::nano>(std::chrono::steady_clock::now() - t0).count() / steps;
}

/// kf-batch baseline for N, measured right beside each method (alternating, best of 5 for
/// both), so load changes on a noisy machine hit both sides of the ratio alike.
double batch_ns(int n, AxisFuser<double>& mine, const std::vector<double>& y, int steps, double& mine_ns) {
  const FuserFactory f(model(n), {Method::kKfBatch, false});
  auto batch = f.make<double>();
  double best_batch = 1e300, best_mine = 1e300;
  for (int round = 0; round < 5; ++round) {
    best_batch = std::min(best_batch, ns_per_step(*batch, y, n, steps));
    best_mine = std::min(best_mine, ns_per_step(mine, y, n, steps));
  }
  mine_ns = best_mine;
  return best_batch;
}

/// The timed loop: one array step per iteration, cycling over the samples.
void step_through(benchmark::State& state, AxisFuser<double>& fuser, const std::vector<double>& y, int n, int steps) {
  int k = 0;
  for (auto _ : state) {
    benchmark::DoNotOptimize(fuser.step(std::span<const double>(&y[static_cast<size_t>(k * n)], static_cast<size_t>(n))));
    k = (k + 1) % steps;
  }
}

void BM_Step(benchmark::State& state, Method method, bool steady) {
  const int n = static_cast<int>(state.range(0));
  const FuserFactory f(model(n), {method, steady});
  auto fuser = f.make<double>();
  const int steps = 4096;
  const auto y = samples(n, steps);
  step_through(state, *fuser, y, n, steps);
  double mine = 0.0;
  const double batch = batch_ns(n, *fuser, y, steps, mine);
  state.counters["ns_per_step"] = mine;
  state.counters["speedup_vs_kf_batch"] = batch / mine;
}

/// The same gyros with coloured noise (docs/fusion.md, "Coloured noise"): 90 % of each variance
/// in an AR(1) part with phi 0.55.
ArrayModel coloured(int n) {
  ArrayModel m = model(n);
  for (double& s : m.sigma_dps) {
    m.ar_sigma_dps.push_back(s * 0.9487);
    m.ar_coeff.push_back(0.55);
    s *= 0.3162;
  }
  return m;
}

/// A method with the shaping states against the same method on the white model, alternating,
/// best of 5 for both.
void BM_StepColoured(benchmark::State& state, Method method, bool steady) {
  const int n = static_cast<int>(state.range(0));
  const FuserFactory f(coloured(n), {method, steady}), white(model(n), {method, steady});
  auto fuser = f.make<double>();
  auto white_fuser = white.make<double>();
  const int steps = 4096;
  const auto y = samples(n, steps);
  step_through(state, *fuser, y, n, steps);
  double best = 1e300, best_white = 1e300;
  for (int round = 0; round < 5; ++round) {
    best = std::min(best, ns_per_step(*fuser, y, n, steps));
    best_white = std::min(best_white, ns_per_step(*white_fuser, y, n, steps));
  }
  state.counters["ns_per_step"] = best;
  state.counters["white_ns_per_step"] = best_white;
  state.counters["cost_vs_white"] = best / best_white;
}

}  // namespace

BENCHMARK_CAPTURE(BM_StepColoured, kf_sequential, Method::kKfSequential, false)->Arg(6);
BENCHMARK_CAPTURE(BM_StepColoured, kf_sequential_steady, Method::kKfSequential, true)->Arg(6);
BENCHMARK_CAPTURE(BM_StepColoured, kf_dynamic, Method::kKfDynamic, false)->Arg(6);
BENCHMARK_CAPTURE(BM_StepColoured, kf_dynamic_steady, Method::kKfDynamic, true)->Arg(6);

BENCHMARK_CAPTURE(BM_Step, mean, Method::kMean, false)->Arg(6)->Arg(16);
BENCHMARK_CAPTURE(BM_Step, blue, Method::kBlue, false)->Arg(6)->Arg(16);
BENCHMARK_CAPTURE(BM_Step, kf_batch, Method::kKfBatch, false)->Arg(6)->Arg(16);
BENCHMARK_CAPTURE(BM_Step, kf_sequential, Method::kKfSequential, false)->Arg(6)->Arg(16);
BENCHMARK_CAPTURE(BM_Step, kf_sequential_steady, Method::kKfSequential, true)->Arg(6)->Arg(16);
BENCHMARK_CAPTURE(BM_Step, kf_dynamic, Method::kKfDynamic, false)->Arg(6)->Arg(16);
BENCHMARK_CAPTURE(BM_Step, kf_dynamic_steady, Method::kKfDynamic, true)->Arg(6)->Arg(16);

// 24 h at 100 Hz, 3 axes, N = 6, through the five methods and the two --steady-state variants,
// on one core, streamed through core::BoardFuser as the report runs them (the three axes of a
// Kalman filter share one covariance recursion; outputs are consumed, not stored). Per-variant
// seconds as counters; methods_total_s is the five --method values, total_s adds the two
// constant-gain variants.
static void BM_AllMethods24h(benchmark::State& state) {
  const int n = 6;
  const long steps = 8'640'000;
  const int distinct = 1 << 16;  // a 65536-step block of samples, replayed: the data do not matter
  std::vector<double> y(static_cast<size_t>(n) * distinct);
  NormalSource normal(9);
  for (double& v : y) v = 0.6 * normal.next();
  double total = 0.0, methods_total = 0.0;
  for (auto _ : state) {
    total = 0.0;
    methods_total = 0.0;
    for (Method m : kAllMethods)
      for (bool steady : {false, true}) {
        if (steady && m != Method::kKfSequential && m != Method::kKfDynamic) continue;
        const FuserFactory f(model(n), {m, steady});
        BoardFuser<double> fuser(f, 3);
        std::array<RateEstimate<double>, 3> est{};
        double sink = 0.0;
        const auto t0 = std::chrono::steady_clock::now();
        for (long k = 0; k < steps; ++k) {
          const std::span<const double> one(&y[static_cast<size_t>(k % distinct) * n], static_cast<size_t>(n));
          const std::array<std::span<const double>, 3> axes = {one, one, one};
          fuser.step(axes.data(), est.data());
          sink += est[0].rate_dps + est[2].rate_dps;
        }
        benchmark::DoNotOptimize(sink);
        const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
        state.counters[std::string(method_name(m)) + (steady ? "_steady_s" : "_s")] = s;
        total += s;
        if (!steady) methods_total += s;
      }
  }
  state.counters["methods_total_s"] = methods_total;
  state.counters["total_s"] = total;
  state.counters["budget_s"] = 10.0;
}
BENCHMARK(BM_AllMethods24h)->Unit(benchmark::kSecond)->Iterations(1);
