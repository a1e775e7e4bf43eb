// `gyrofuse fuse` streamed block by block against the in-memory engine: the same bytes.
#include <gtest/gtest.h>

#include <fstream>
#include <sstream>

#include "gyrofuse/core/fusion.hpp"
#include "gyrofuse/core/smoother.hpp"
#include "gyrofuse/formats/csv.hpp"
#include "gyrofuse/base/error.hpp"
#include "gyrofuse/pipeline/fuse_file.hpp"
#include "gyrofuse/formats/model_json.hpp"
#include "model_data.hpp"

using namespace gyrofuse;

namespace {

namespace fs = std::filesystem;

fs::path temp(const std::string& name) { return fs::temp_directory_path() / ("gyrofuse_fusefile_" + name); }

std::string slurp(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

/// Three axes of six gyros drawn from the model, with rows [gap_from, gap_to) left out.
GyroTable three_axis_table(const core::ArrayModel& m, long steps, size_t gap_from, size_t gap_to) {
  GyroTable t;
  t.gyros = m.gyro_count();
  t.axes = 3;
  std::vector<test::ModelData> axes;
  for (std::uint64_t a = 0; a < 3; ++a) axes.push_back(test::draw_from_model(m, steps, 11 + a, 5.0 * static_cast<double>(a)));
  const size_t n = static_cast<size_t>(t.gyros);
  for (size_t k = 0; k < static_cast<size_t>(steps); ++k) {
    if (k >= gap_from && k < gap_to) continue;
    t.t_s.push_back(m.dt_s * static_cast<double>(k));
    for (const auto& d : axes) t.rate_dps.insert(t.rate_dps.end(), d.samples_dps.begin() + static_cast<long>(k * n),
                                                 d.samples_dps.begin() + static_cast<long>((k + 1) * n));
  }
  return t;
}

void write_table(const GyroTable& t, const fs::path& p) {
  std::vector<std::string> header = {"t_s"};
  for (const auto& name : channel_names(t.gyros, t.axes)) header.push_back(name);
  formats::CsvWriter w(p, header);
  std::vector<double> row(header.size());
  const size_t n = static_cast<size_t>(t.gyros);
  for (size_t k = 0; k < t.samples(); ++k) {
    row[0] = t.t_s[k];
    for (size_t i = 0; i < n; ++i)
      for (size_t a = 0; a < 3; ++a) row[1 + 3 * i + a] = t.rate_dps[(k * 3 + a) * n + i];
    w.row(row);
  }
  w.close();
}

/// The whole-series engine on the gridded axes (NaN in the gap), written row by row.
void fuse_in_memory(const GyroTable& t, const core::FuserFactory& f, core::Arith arith, const fs::path& out) {
  const GyroTable::Grid grid = t.grid(f.model().dt_s);
  const std::vector<std::vector<double>> axes = t.gridded_axes(grid);
  const auto fused = core::fuse_axes(f, arith, std::vector<std::span<const double>>(axes.begin(), axes.end()));
  formats::CsvWriter w(out, pipeline::fused_header(3));
  for (size_t k = 0; k < t.samples(); ++k) {
    std::vector<double> row = {t.t_s[k]};
    for (const auto& s : fused) row.push_back(s.rate_dps[grid.slot_of(k)]);
    for (const auto& s : fused) row.push_back(s.sigma_dps[grid.slot_of(k)]);
    w.row(row);
  }
  w.close();
}

}  // namespace

// GIVEN a three-axis CSV with a telemetry gap, WHEN it is fused streamed in blocks of 97 rows
// (so blocks, the gap and the parsing thread all interleave), THEN the output is byte for byte
// what the whole-series engine gives, for every method, in double and in float32.
TEST(FuseFile, StreamedEqualsTheInMemoryEngineByteForByte) {
  const core::ArrayModel m = test::six_gyro_model(0.1);
  const GyroTable table = three_axis_table(m, 3000, 1200, 1213);
  const fs::path csv = temp("in.csv");
  write_table(table, csv);
  for (core::Method method : core::kAllMethods)
    for (core::Arith arith : {core::Arith::kDouble, core::Arith::kFloat32}) {
      const core::FuserFactory f(m, {method, false});
      const core::BoardFactory board(core::BoardModel::uniform(m), {method, false});
      const core::ThermalModel no_thermal;
      const pipeline::FuseSetup setup{board, {}, no_thermal};
      fuse_in_memory(table, f, arith, temp("memory.csv"));
      formats::GyroCsvReader reader(csv);
      const pipeline::FuseFileResult r = pipeline::fuse_csv(reader, setup, arith, temp("streamed.csv"), csv.string(), 97);
      EXPECT_EQ(r.rows, table.samples());
      EXPECT_EQ(r.gap_slots, 13u);
      const std::string expected = slurp(temp("memory.csv"));
      ASSERT_GT(expected.size(), 100000u);
      EXPECT_EQ(slurp(temp("streamed.csv")), expected) << core::method_name(method);
      (void)pipeline::fuse_table(formats::read_gyro_csv(csv), setup, arith, temp("table.csv"), csv.string());
      EXPECT_EQ(slurp(temp("table.csv")), expected) << core::method_name(method);
    }
}

TEST(FuseFile, RefusesAPeriodThatIsNotTheModels) {
  core::ArrayModel m = test::six_gyro_model();
  const fs::path csv = temp("period.csv");
  write_table(three_axis_table(m, 50, 0, 0), csv);
  m.dt_s = 0.005;
  const core::BoardFactory f(core::BoardModel::uniform(m), {core::Method::kBlue, false});
  formats::GyroCsvReader reader(csv);
  try {
    (void)pipeline::fuse_csv(reader, {f, {}, core::ThermalModel{}}, core::Arith::kDouble, temp("o.csv"), csv.string());
    FAIL() << "no error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("differs from the model's dt_s = 0.005 s"), std::string::npos)
        << e.what();
  }
}

// GIVEN a CSV with a telemetry gap WHEN `fuse --method smoother` runs THEN it writes one row per
// input row, and each equals the core smoother of that axis's BLUE on the model's grid (NaN in
// the gap) to rounding (the BLUE is summed in another order).
TEST(FuseFile, SmootherOfACsvEqualsTheCoreSmootherOnTheGrid) {
  const core::ArrayModel m = test::six_gyro_model(0.1);
  const GyroTable t = three_axis_table(m, 3000, 1200, 1250);
  write_table(t, temp("smooth_in.csv"));
  formats::write_model(temp("smooth_model.json"), core::BoardModel::uniform(m), "test");
  const pipeline::FuseFileResult r = pipeline::smooth_input(temp("smooth_in.csv"), temp("smooth_model.json"), core::GroundMethod::kSmoother,
                                                temp("smooth_out.csv"));
  EXPECT_EQ(r.rows, t.samples());
  EXPECT_EQ(r.gap_slots, 50u);
  const GyroTable::Grid grid = t.grid(m.dt_s);
  std::vector<std::vector<double>> out;
  std::istringstream text(slurp(temp("smooth_out.csv")));
  std::string line;
  std::getline(text, line);
  EXPECT_EQ(line, "t_s,rate_dps_x,rate_dps_y,rate_dps_z,sigma_dps_x,sigma_dps_y,sigma_dps_z");
  while (std::getline(text, line)) {
    std::vector<double> row;
    std::istringstream cells(line);
    for (std::string cell; std::getline(cells, cell, ',');) row.push_back(std::stod(cell));
    out.push_back(row);
  }
  ASSERT_EQ(out.size(), t.samples());
  for (int a = 0; a < 3; ++a) {
    const core::GroundSeries s = core::smooth_axis(m, core::GroundMethod::kSmoother, core::blue_series(m, t.gridded_axis(a, grid)));
    double worst = 0.0;
    for (size_t row = 0; row < out.size(); ++row) {
      worst = std::max(worst, std::abs(out[row][1 + static_cast<size_t>(a)] - s.rate_dps[grid.slot_of(row)]));
      worst = std::max(worst, std::abs(out[row][4 + static_cast<size_t>(a)] - s.sigma_dps[grid.slot_of(row)]));
    }
    EXPECT_LT(worst, 1e-9) << "axis " << a;
  }
}

// --fit-rate-model changes the model only where there is a rate model to fit.
TEST(FuseFile, FitRateModelRefusesAMethodWithoutARateModel) {
  const core::ArrayModel m = test::six_gyro_model(0.0);
  write_table(three_axis_table(m, 500, 0, 0), temp("fit_in.csv"));
  formats::write_model(temp("fit_model.json"), core::BoardModel::uniform(m), "test");
  EXPECT_THROW((void)pipeline::fuse_input(temp("fit_in.csv"), temp("fit_model.json"), {core::Method::kBlue, false}, core::Arith::kDouble,
                                    temp("fit_out.csv"), {}, true),
               Error);
  const pipeline::FuseFileResult r = pipeline::fuse_input(temp("fit_in.csv"), temp("fit_model.json"), {core::Method::kKfSequential, false},
                                              core::Arith::kDouble, temp("fit_out.csv"), {}, true);
  ASSERT_EQ(r.rate_fits.size(), 3u);
  for (const auto& f : r.rate_fits) EXPECT_GT(f.value, 0.0);
}
