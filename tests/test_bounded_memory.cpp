// Memory ceilings (issue 29): work over a long capture measured in a child process
// (test::peak_growth_kib), against what the same data would take in memory.
#include <gtest/gtest.h>

#include <algorithm>
#include <filesystem>
#include <string>
#include <vector>

#include "emulated_capture.hpp"
#include "gyrofuse/core/simulator.hpp"
#include "gyrofuse/formats/csv.hpp"
#include "gyrofuse/pipeline/disk_tape.hpp"
#include "gyrofuse/pipeline/inputs.hpp"
#include "gyrofuse/pipeline/sample_grid.hpp"
#include "gyrofuse/reports/report.hpp"
#include "gyrofuse/reports/workflows.hpp"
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

namespace {

/// Peak memory growth, in KiB, of a whole report (decode, every method, the statistics, the
/// figures and the page) of an emulated capture of `hours` with every working series beyond
/// `memory_steps` on disk; -1 when the report fails.
long report_growth_kib(double hours, std::size_t memory_steps) {
  const std::string tag = std::to_string(::getpid()) + "_" + std::to_string(static_cast<int>(hours));
  const fs::path dir = fs::temp_directory_path() / ("gyrofuse_bounded_report_" + tag), out = dir.string() + "_out";
  fs::remove_all(dir);
  fs::remove_all(out);
  test::write_emulated_capture(dir, test::preset_board("l3g4200d-array", hours * 3600.0));
  const long growth = test::peak_growth_kib([&] {
    reports::ReportInputs in;
    in.input = dir;
    in.out_dir = out;
    reports::ReportRequest rq = reports::report_request(in);
    rq.memory_steps = memory_steps;
    (void)reports::write_report(rq);
    if (!fs::is_regular_file(out / "summary.json")) ::_exit(1);
  });
  fs::remove_all(dir);
  fs::remove_all(out);
  return growth;
}

}  // namespace

// GIVEN emulated captures of 1 h and 8 h WHEN each is reported in a child with the working
// series on disk THEN the longer one's peak grows by less than 32 MiB more. The 2.52 M slots
// between them take 20 MB per series of doubles, and a report that held its series (Table 2's
// rows in each lane, a single gyro's, the Allan integrals and gap counts, the array means) had
// about ten of them at once: 200 MB. What still grows is a bit per slot (present or not), the
// board's outputs (32 bytes a second) and the ACF's block edges, capped at 65,537 per tau, which
// a 1 h capture does not fill: under 1 byte per slot in all (docs/reports.md); a series of
// doubles held again would cross the bound.
TEST(BoundedMemory, AReportOfHoursHoldsNoSeriesPerSlot) {
  const long hour = report_growth_kib(1.0, 0), eight = report_growth_kib(8.0, 0);
  RecordProperty("growth_1h_kib", std::to_string(hour));
  RecordProperty("growth_8h_kib", std::to_string(eight));
  ASSERT_GE(hour, 0) << "the 1 h report failed";
  ASSERT_GE(eight, 0) << "the 8 h report failed";
  EXPECT_LT(eight - hour, 32 * 1024) << "1 h: " << hour << " KiB, 8 h: " << eight << " KiB";
}

namespace {

/// Peak memory growth, in KiB, of identify (with --thermal or without) of `hours` of three gyros
/// at 20 Hz through a temperature cycle, with its working series on disk; -1 when it fails.
long thermal_identify_growth_kib(double hours, bool thermal_fit) {
  core::SimulationSpec spec;
  spec.rate_hz = 20.0;
  spec.duration_s = hours * 3600.0;
  spec.seed = 11;
  spec.thermal = formats::parse_thermal_profile("cycle:-20:60:2:24");
  for (int i = 0; i < 3; ++i) {
    core::GyroNoiseSpec g;
    g.arw_deg_per_sqrt_h.fill(3.3);
    g.bias_instability_deg_per_h.fill(8.94);
    g.thermal.bias_dps_per_c = {0.02, -0.015 * i, 0.01};
    g.thermal.lag_s = 60.0;
    spec.gyros.push_back(g);
  }
  const fs::path csv = fs::temp_directory_path() / ("gyrofuse_bounded_thermal_" + std::to_string(::getpid()) + "_" +
                                                     std::to_string(static_cast<int>(hours)) + ".csv");
  (void)pipeline::write_simulation(spec, {csv, {}, {}, "test", {}});
  const long growth = test::peak_growth_kib([&] {
    core::IdentifyOptions options;
    options.tapes = pipeline::disk_tapes<double>();
    const core::ThermalFitOptions thermal;
    const core::IdentifiedModel id = pipeline::identify_input(csv, {}, options, thermal_fit ? &thermal : nullptr);
    if (thermal_fit && (!id.thermal_fit || !id.thermal_fit->gyro[0].fitted)) ::_exit(1);
  });
  fs::remove(csv);
  return growth;
}

}  // namespace

// GIVEN temperature cycles of 1 h and 8 h (three gyros at 20 Hz) WHEN each is identified in a
// child, with --thermal and without, its working series on disk THEN what the thermal fit adds
// to the peak grows by less than 12 MiB from the short cycle to the long one. The 504,000 slots
// between them take 48 MB as the table of doubles that identify --thermal read before, which
// it held with three gridded copies of its rates and temperatures (about 150 MB more, measured
// 2026-12-24 through the CLI on 24 h: 4.8 GiB against 612 MiB). What the fit may add is the
// element temperatures' tape, in memory below 2^24 values (6 MB here). identify's own growth
// (its samples for the medians, capped at 2^20 per pair, and the Allan deviations' block edges,
// at 65,537 per tau) is the same in both runs and cancels.
TEST(BoundedMemory, AThermalFitOfHoursAddsNoSeriesPerSlot) {
  const long hour = thermal_identify_growth_kib(1.0, true), hour_plain = thermal_identify_growth_kib(1.0, false);
  const long eight = thermal_identify_growth_kib(8.0, true), eight_plain = thermal_identify_growth_kib(8.0, false);
  ASSERT_GE(std::min({hour, hour_plain, eight, eight_plain}), 0) << "an identification failed";
  const long added_1h = hour - hour_plain, added_8h = eight - eight_plain;
  RecordProperty("thermal_added_1h_kib", std::to_string(added_1h));
  RecordProperty("thermal_added_8h_kib", std::to_string(added_8h));
  EXPECT_LT(added_8h - added_1h, 12 * 1024) << "added by the fit: 1 h " << added_1h << " KiB, 8 h " << added_8h << " KiB";
}
