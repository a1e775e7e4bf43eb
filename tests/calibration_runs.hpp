#pragma once
// Simulated calibration runs of the two-sided board (assets/presets/two-sided-array.json, chips
// on the underside, 0.5-2 % scale errors, up to 0.5 deg misalignment) and the true figures
// calibrate is compared with.
#include <gtest/gtest.h>

#include <array>
#include <cmath>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <functional>
#include <sstream>
#include <string>
#include <vector>

#include "gyrofuse/core/calibration.hpp"
#include "gyrofuse/core/simulator.hpp"
#include "gyrofuse/formats/csv.hpp"
#include "gyrofuse/formats/model_json.hpp"

namespace gyrofuse::test {

struct TableRun {
  core::SimulationSpec spec;
  std::vector<double> samples, reference;
  std::vector<double> temp_c;  ///< [k * N + i], with a thermal profile
  std::vector<Eigen::Matrix3d> truth;
  std::vector<core::Mounting> nominal;
};

/// The two-sided preset on a rate-table programme about the axes of the mask; `adjust` changes
/// the spec before it runs (nonlinearity terms, a thermal profile).
inline TableRun simulate_table(std::uint64_t seed, unsigned axes_mask = 7,
                               const std::function<void(core::SimulationSpec&)>& adjust = {}) {
  TableRun run;
  run.spec = formats::read_simulation_spec(std::string(GYROFUSE_SOURCE_DIR) + "/assets/presets/two-sided-array.json");
  run.spec.seed = seed;
  run.spec.motion = core::rate_step_programme(axes_mask);
  run.spec.duration_s = core::programme_duration(run.spec.motion);
  if (adjust) adjust(run.spec);
  core::ArraySimulator sim(run.spec);
  const int n = sim.gyro_count();
  std::vector<double> row(static_cast<std::size_t>(3 * n));
  double t = 0.0;
  std::array<double, 3> truth{};
  while (sim.next(t, truth, row)) {
    run.samples.insert(run.samples.end(), row.begin(), row.end());
    run.reference.insert(run.reference.end(), truth.begin(), truth.end());
    if (run.spec.thermal.enabled()) run.temp_c.insert(run.temp_c.end(), sim.temperatures_c().begin(), sim.temperatures_c().end());
  }
  for (int i = 0; i < n; ++i) {
    run.truth.push_back(sim.transfer_matrix(i));
    run.nominal.push_back(run.spec.gyros[static_cast<std::size_t>(i)].mounting);
  }
  return run;
}

inline core::ArrayCalibration calibrate(const TableRun& run) {
  return core::calibrate_rate_table(run.samples, static_cast<int>(run.truth.size()), 1.0 / run.spec.rate_hz, run.reference,
                                    run.nominal);
}

/// The true figures of chip axis a of gyro i, as calibrate defines them.
inline double true_scale_error_ppm(const TableRun& run, std::size_t i, const core::ChipAxisCalibration& c, int a) {
  return (c.sign * run.truth[i](a, c.board_axis) - 1.0) * 1e6;
}
inline double true_misalignment_mrad(const TableRun& run, std::size_t i, const core::ChipAxisCalibration& c, int a, std::size_t s) {
  return run.truth[i](a, c.misalignment_towards[s]) / run.truth[i](a, c.board_axis) * 1e3;
}

/// The rate-table programme at three soak temperatures, 5, 25 and 45 degC: the programme, then
/// 600 s at rest while the chamber moves 20 degC in 300 s and the chips follow, and so on.
inline void three_soaks(core::SimulationSpec& spec) {
  const std::vector<core::MotionSegment> programme = core::rate_step_programme(7);
  const double length = core::programme_duration(programme), change = 600.0;
  core::MotionSegment rest;
  rest.kind = core::MotionKind::kStatic;
  rest.duration_s = change;
  spec.motion.clear();
  spec.thermal.kind = core::ThermalProfile::Kind::kTable;
  spec.thermal.table_t_s.clear();
  spec.thermal.table_temp_c.clear();
  double t = 0.0;
  for (int soak = 0; soak < 3; ++soak) {
    const double temp = 5.0 + 20.0 * soak;
    spec.motion.insert(spec.motion.end(), programme.begin(), programme.end());
    spec.thermal.table_t_s.insert(spec.thermal.table_t_s.end(), {t, t + length});
    spec.thermal.table_temp_c.insert(spec.thermal.table_temp_c.end(), {temp, temp});
    t += length;
    if (soak < 2) spec.motion.push_back(rest), t += change;
  }
  spec.duration_s = t;
}

/// RMS of each axis of a fused CSV (t_s,rate_dps_x,rate_dps_y,rate_dps_z,sigma...) against the
/// truth CSV, row by row from row `first` (the rows before it left out: filters settling).
inline std::array<double, 3> rms_error(const std::filesystem::path& fused, const std::filesystem::path& truth, std::size_t first = 0) {
  const TruthTable t = formats::read_truth_csv(truth);
  std::ifstream in(fused);
  std::string line;
  std::getline(in, line);
  std::array<double, 3> ss{0.0, 0.0, 0.0};
  std::size_t rows = 0;
  for (std::size_t k = 0; k < t.t_s.size() && std::getline(in, line); ++k) {
    std::istringstream row(line);
    std::string cell;
    std::getline(row, cell, ',');
    EXPECT_DOUBLE_EQ(std::stod(cell), t.t_s[k]);
    if (k < first) continue;
    ++rows;
    for (std::size_t a = 0; a < 3 && std::getline(row, cell, ','); ++a) ss[a] += std::pow(std::stod(cell) - t.rate_dps[k * 3 + a], 2);
  }
  for (double& v : ss) v = std::sqrt(v / static_cast<double>(rows));
  return ss;
}

}  // namespace gyrofuse::test
