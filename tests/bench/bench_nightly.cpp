// Nightly over 10 captures (copies of the golden capture under different names) with --jobs 2,
// against --jobs 1 in the same run. Each run starts from an empty reports directory.
#include <benchmark/benchmark.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstdlib>
#include <filesystem>

namespace fs = std::filesystem;

namespace {

fs::path captures_root() {
  static const fs::path root = [] {
    const fs::path r = fs::temp_directory_path() / ("gyrofuse_bench_nightly_" + std::to_string(::getpid()));
    fs::remove_all(r);
    fs::create_directories(r);
    for (int i = 0; i < 10; ++i)
      fs::copy(fs::path(GYROFUSE_SOURCE_DIR) / "tests" / "golden" / "capture", r / ("night" + std::to_string(i)), fs::copy_options::recursive);
    return r;
  }();
  return root;
}

double nightly_s(int jobs) {
  const fs::path out = captures_root().string() + "_reports_" + std::to_string(jobs);
  fs::remove_all(out);
  const std::string cmd = std::string(GYROFUSE_EXE) + " nightly --captures " + captures_root().string() + " --out " + out.string() +
                          " --jobs " + std::to_string(jobs) + " > /dev/null 2>&1";
  const auto t0 = std::chrono::steady_clock::now();
  if (std::system(cmd.c_str()) != 0) return NAN;
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

}  // namespace

static void BM_Nightly10Captures(benchmark::State& state) {
  double one = 0.0, two = 0.0;
  for (auto _ : state) {
    one = nightly_s(1);
    two = nightly_s(2);
  }
  state.counters["jobs1_s"] = one;
  state.counters["jobs2_s"] = two;
  state.counters["speedup_jobs2"] = one / two;
}
BENCHMARK(BM_Nightly10Captures)->Unit(benchmark::kSecond)->Iterations(1);
