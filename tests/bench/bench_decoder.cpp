// Decoder throughput on a large in-memory stream, against a plain memory scan (a byte sum that
// must read every byte) in the same run, and as a multiple of 4 Mbaud (400 kB/s).
#include <benchmark/benchmark.h>


#include "gyrofuse/link/decoder.hpp"
#include "gyrofuse/emulator/emulator.hpp"

using namespace gyrofuse;

namespace {

const std::vector<std::uint8_t>& stream() {
  static const std::vector<std::uint8_t> bytes = [] {
    emulator::EmulatorOptions o;
    o.spec.rate_hz = 100;
    o.spec.duration_s = 3600;  // one hour of board output, ~13 MB
    core::GyroNoiseSpec g;
    g.arw_deg_per_sqrt_h.fill(3.6);
    o.spec.gyros.assign(6, g);
    emulator::BoardEmulator emu(o);
    std::vector<std::uint8_t> wire;
    while (emu.next_second(wire)) {
    }
    return wire;
  }();
  return bytes;
}

}  // namespace

static void BM_MemoryScan(benchmark::State& state) {
  const auto& s = stream();
  for (auto _ : state) {
    std::uint64_t sum = 0;
    for (std::uint8_t b : s) sum += b;
    benchmark::DoNotOptimize(sum);
  }
  state.SetBytesProcessed(static_cast<std::int64_t>(state.iterations() * s.size()));
}
BENCHMARK(BM_MemoryScan)->Unit(benchmark::kMillisecond);

static void BM_Decode(benchmark::State& state) {
  const auto& s = stream();
  std::uint64_t frames = 0;
  for (auto _ : state) {
    link::Decoder d({[&](const link::ScienceFrame& f, std::uint64_t) { frames += f.m_samples > 0; }, {}, {}});
    for (size_t pos = 0; pos < s.size(); pos += 65536)
      d.push(std::span<const std::uint8_t>(s.data() + pos, std::min<size_t>(65536, s.size() - pos)));
    d.finish();
  }
  benchmark::DoNotOptimize(frames);
  state.SetBytesProcessed(static_cast<std::int64_t>(state.iterations() * s.size()));
  state.counters["x_4Mbaud"] = benchmark::Counter(static_cast<double>(state.iterations() * s.size()) / 400000.0,
                                                  benchmark::Counter::kIsRate);
}
BENCHMARK(BM_Decode)->Unit(benchmark::kMillisecond);
