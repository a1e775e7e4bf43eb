// Memory ceilings (issue 29): work over a long capture measured in a child process
// (test::peak_growth_kib), against what the same data would take in memory.
#include <gtest/gtest.h>

#include <filesystem>
#include <vector>

#include "emulated_capture.hpp"
#include "gyrofuse/pipeline/sample_grid.hpp"
#include "peak_memory.hpp"

using namespace gyrofuse;
namespace fs = std::filesystem;

// GIVEN a 4 h capture of the preset board (1.44 M slots: its counts and temperatures take 69 MB
// as int16, 276 MB as doubles) WHEN gridded and every channel and every slot read THEN peak
// memory grows by less than 40 MiB: the samples stay in the grid's disk store, and what grows
// is one channel of doubles (11.5 MB) and the store's block cache.
TEST(BoundedMemory, AGridOfHoursHoldsItsSamplesOnDisk) {
  const fs::path dir = fs::temp_directory_path() / ("gyrofuse_bounded_grid_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  test::write_emulated_capture(dir, test::preset_board("l3g4200d-array", 4 * 3600.0));
  const long growth = test::peak_growth_kib([&] {
    link::DecodedCapture info;
    const pipeline::SampleGrid grid = pipeline::SampleGrid::from_capture(dir, info);
    if (grid.slots() != 4u * 3600u * 100u) ::_exit(1);
    std::vector<double> channel, readings(6);
    double sum = 0.0;
    for (int a = 0; a < 3; ++a)
      for (int i = 0; i < grid.gyros(); ++i) {
        grid.channel_samples(a, i, 0, grid.slots(), channel);
        sum += channel[channel.size() / 2];
      }
    for (std::size_t k = 0; k < grid.slots(); ++k) {
      grid.read(k, 0, readings.data());
      sum += readings[0] + grid.temperature_c(k, 5);
    }
    if (!std::isfinite(sum)) ::_exit(1);
  });
  RecordProperty("growth_kib", std::to_string(growth));
  ASSERT_GE(growth, 0) << "the child failed";
  EXPECT_LT(growth, 40 * 1024);
  fs::remove_all(dir);
}
