// The ground smoother over several axes at once (core::smooth_axes_blocks): lanes in lockstep
// against each axis smoothed alone, working series on disk (pipeline::DiskTape), and memory
// that does not grow with the capture.
#include <gtest/gtest.h>
#include <unistd.h>

#include <cmath>
#include <filesystem>
#include <limits>
#include <string>

#include "gyrofuse/base/error.hpp"
#include "gyrofuse/core/simulator.hpp"
#include "gyrofuse/core/smoother.hpp"
#include "gyrofuse/pipeline/disk_tape.hpp"
#include "peak_memory.hpp"

using namespace gyrofuse;
namespace fs = std::filesystem;

namespace {

constexpr double kNan = std::numeric_limits<double>::quiet_NaN();

core::ArrayModel three_gyros(double sigma_dps, bool coloured) {
  core::ArrayModel m;
  m.sigma_dps = {sigma_dps, 1.2 * sigma_dps, 0.9 * sigma_dps};
  m.q_bias_dps2.assign(3, 1e-9);
  m.p0_bias_dps2 = {0.01, 0.02, 0.015};
  m.rho_white = 0.1;
  if (coloured) {
    m.ar_sigma_dps = {0.3, 0.25, 0.35};
    m.ar_coeff = {0.6, 0.5, 0.7};
  }
  return m;
}

/// One axis's BLUE: turns of a different size per axis, noise, and a gap.
core::BlueSeries axis_series(std::size_t steps, int axis) {
  core::NormalSource normal(40 + static_cast<std::uint64_t>(axis));
  core::BlueSeries s{std::vector<double>(steps), {0.1 * axis, -0.05, 0.02}};
  for (std::size_t k = 0; k < steps; ++k) {
    const double t = std::fmod(static_cast<double>(k) * 0.01, 20.0);
    s.z_dps[k] = (t < 2.0 ? (30.0 + 10.0 * axis) * std::sin(3.141592653589793 * t / 2.0) : 0.0) + 0.3 * normal.next();
  }
  for (std::size_t k = steps / 3; k < steps / 3 + 50; ++k) s.z_dps[k] = kNan;
  return s;
}

struct Smoothed {
  std::vector<double> rate_dps, var_dps2;
};

void keep(Smoothed& s, std::size_t first, std::span<const core::SmoothedRate> block) {
  for (std::size_t j = 0; j < block.size(); ++j) {
    s.rate_dps[first + j] = block[j].rate_dps;
    s.var_dps2[first + j] = block[j].var_dps2;
  }
}

/// Bitwise equality that counts NaN equal to NaN.
bool same(double a, double b) { return std::isnan(a) ? std::isnan(b) : a == b; }

}  // namespace

// GIVEN three axes, two of a white model and one of a coloured one, WHEN smoothed together as
// lanes (working series on disk) THEN each axis's rates, variances and fits equal those of the
// axis smoothed alone, bit for bit, for the adaptive and the fixed smoother.
TEST(SmootherLanes, AxesInLanesEqualEachAxisAlone) {
  constexpr std::size_t kSteps = 30000;  // several blocks
  const std::vector<core::ArrayModel> models{three_gyros(0.5, false), three_gyros(0.7, true), three_gyros(0.4, false)};
  std::vector<core::BlueSeries> series;
  for (int a = 0; a < 3; ++a) series.push_back(axis_series(kSteps, a));
  std::vector<core::SpanReader<double>> readers;
  for (const auto& s : series) readers.emplace_back(s.z_dps);
  std::vector<core::BlueAxis> axes;
  for (int a = 0; a < 3; ++a) axes.push_back({&readers[static_cast<std::size_t>(a)], series[static_cast<std::size_t>(a)].gyro_mean_dps});
  const std::vector<core::GroundOptions> options(3);
  for (core::GroundMethod method : {core::GroundMethod::kSmoother, core::GroundMethod::kSmootherFixed}) {
    std::vector<Smoothed> together(3, Smoothed{std::vector<double>(kSteps), std::vector<double>(kSteps)});
    const std::vector<core::GroundFit> fits = core::smooth_axes_blocks(
        models, method, axes, [&](std::size_t a, std::size_t first, std::span<const core::SmoothedRate> b) { keep(together[a], first, b); },
        options, pipeline::disk_tapes<float>());
    for (std::size_t a = 0; a < 3; ++a) {
      Smoothed alone{std::vector<double>(kSteps), std::vector<double>(kSteps)};
      const core::GroundFit fit = core::smooth_axis_blocks(models[a], method, series[a],
                                                           [&](std::size_t first, std::span<const core::SmoothedRate> b) { keep(alone, first, b); });
      EXPECT_EQ(fits[a].single.value, fit.single.value) << a;
      EXPECT_EQ(fits[a].manoeuvre_fraction, fit.manoeuvre_fraction) << a;
      for (std::size_t k = 0; k < kSteps; ++k) {
        ASSERT_TRUE(same(together[a].rate_dps[k], alone.rate_dps[k])) << "axis " << a << " step " << k;
        ASSERT_TRUE(same(together[a].var_dps2[k], alone.var_dps2[k])) << "axis " << a << " step " << k;
      }
    }
    if (method == core::GroundMethod::kSmoother) {
      EXPECT_GT(fits[0].manoeuvre_fraction, 0.01);  // the turns were found
    }
  }
}

// GIVEN lanes of different lengths or options WHEN smoothed together THEN a clear error.
TEST(SmootherLanes, RefusesLanesThatCannotRunTogether) {
  const core::BlueSeries a = axis_series(1000, 0), b = axis_series(900, 1);
  const core::SpanReader<double> ra(a.z_dps), rb(b.z_dps);
  const std::vector<core::ArrayModel> models(2, three_gyros(0.5, false));
  const std::vector<core::BlueAxis> axes{{&ra, a.gyro_mean_dps}, {&rb, b.gyro_mean_dps}};
  std::vector<core::GroundOptions> options(2);
  const auto run = [&] { (void)core::smooth_axes_blocks(models, core::GroundMethod::kSmoother, axes, [](std::size_t, std::size_t, auto) {}, options); };
  EXPECT_THROW(run(), Error);
  const std::vector<core::BlueAxis> same_length{{&ra, a.gyro_mean_dps}, {&ra, a.gyro_mean_dps}};
  options[1].iterations = 2;
  EXPECT_THROW((void)core::smooth_axes_blocks(models, core::GroundMethod::kSmoother, same_length, [](std::size_t, std::size_t, auto) {}, options),
               Error);
}

// GIVEN a disk tape WHEN blocks are written and read back THEN they round-trip, untouched steps
// read 0, and steps beyond the end or a folder that does not exist give errors that say where.
TEST(DiskTape, RoundTripsAndSaysWhereItFails) {
  pipeline::DiskTape<double> tape(1000);
  const std::vector<double> block{1.5, -2.25, kNan, 1e300};
  tape.write(996, block);
  std::vector<double> back(4), start(2);
  tape.read(996, back);
  for (std::size_t j = 0; j < block.size(); ++j) EXPECT_TRUE(same(back[j], block[j])) << j;
  tape.read(0, start);
  EXPECT_EQ(start, (std::vector<double>{0.0, 0.0}));
  EXPECT_THROW(tape.read(998, back), Error);
  try {
    pipeline::DiskTape<float> nowhere(10, "/nonexistent/gyrofuse");
    FAIL() << "a tape in a folder that does not exist";
  } catch (const Error& e) {
    EXPECT_EQ(e.kind(), ErrorKind::kEnvironment);
    EXPECT_NE(std::string(e.what()).find("/nonexistent/gyrofuse"), std::string::npos) << e.what();
  }
}

namespace {

/// A BLUE computed as it is read (turns and a fixed pseudo-noise), so that nothing of its length
/// is held.
class GeneratedAxis final : public core::StepReader<double> {
 public:
  explicit GeneratedAxis(std::size_t steps) : steps_(steps) {}
  [[nodiscard]] std::size_t size() const override { return steps_; }
  void read(std::size_t first, std::span<double> out) const override {
    for (std::size_t j = 0; j < out.size(); ++j) {
      const std::size_t k = first + j;
      const double t = std::fmod(static_cast<double>(k) * 0.01, 25.0);
      out[j] = (t < 2.0 ? 45.0 * std::sin(3.141592653589793 * t / 2.0) : 0.0) + 0.3 * std::sin(1.0e4 * static_cast<double>(k % 7919));
    }
  }

 private:
  std::size_t steps_;
};

/// The growth of peak memory while one adaptive lane of `steps` is smoothed, in KiB.
long smoother_growth_kib(std::size_t steps, const core::FloatTapes& tapes) {
  return test::peak_growth_kib([&] {
    const GeneratedAxis z(steps);
    const std::vector<core::ArrayModel> model{three_gyros(0.5, false)};
    const std::vector<core::BlueAxis> axis{{&z, {0.0, 0.0, 0.0}}};
    std::vector<core::GroundOptions> options(1);
    options[0].iterations = 1;
    double sum = 0.0;
    (void)core::smooth_axes_blocks(model, core::GroundMethod::kSmoother, axis,
                                   [&](std::size_t, std::size_t, std::span<const core::SmoothedRate> b) { sum += b[0].rate_dps; }, options, tapes);
    if (!std::isfinite(sum)) ::_exit(1);
  });
}

}  // namespace

// GIVEN 2^23 steps (23 h at 100 Hz) WHEN one axis goes through the adaptive smoother with its
// working series on disk THEN its peak memory grows by less than 16 MiB: the two per-step float
// series alone would take 64 MiB in memory, as the same run with memory tapes shows.
TEST(SmootherLanes, ADayOfStepsSmoothsInBoundedMemory) {
  constexpr std::size_t kSteps = std::size_t{1} << 23;
  const long on_disk = smoother_growth_kib(kSteps, pipeline::disk_tapes<float>());
  const long in_memory = smoother_growth_kib(kSteps, core::memory_float_tape);
  RecordProperty("growth_on_disk_kib", std::to_string(on_disk));
  RecordProperty("growth_in_memory_kib", std::to_string(in_memory));
  ASSERT_GE(on_disk, 0);
  EXPECT_LT(on_disk, 16 * 1024);
  EXPECT_GT(in_memory, 60 * 1024);
}
