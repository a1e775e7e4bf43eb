// `gyrofuse fuse --method smoother|smoother-fixed` and `--fit-rate-model`: the input's BLUE
// per axis on the model's time grid, then the ground smoother or the ML fit of q_rate
// (docs/fusion.md, "The ground reference").
#include <fmt/format.h>

#include <cmath>
#include <limits>

#include "gyrofuse/core/smoother.hpp"
#include "gyrofuse/base/error.hpp"
#include "gyrofuse/formats/euroc.hpp"
#include "gyrofuse/pipeline/fuse_file.hpp"
#include "gyrofuse/pipeline/inputs.hpp"
#include "gyrofuse/formats/model_json.hpp"

namespace gyrofuse::pipeline {

namespace {


/// Each row's time and slot, and each axis's BLUE per slot (NaN in a gap) with the gyros' means:
/// 8 bytes per slot and axis plus 12 per row, so a day at 100 Hz is about 0.3 GB.
class BlueGrid {
 public:
  BlueGrid(const core::BoardModel& model, int axes) : model_(model), dt_s_(model.dt_s()) {
    for (int a = 0; a < axes; ++a) axes_.emplace_back(model.axis[static_cast<std::size_t>(a)]);
    if (!model.thermal.empty()) thermal_ = std::make_unique<core::ThermalCompensator>(model.thermal, dt_s_);
  }

  void add(const GyroTable& block) {
    const std::size_t n = static_cast<std::size_t>(block.gyros);
    std::vector<double> row(axes_.size() * n);
    for (std::size_t k = 0; k < block.samples(); ++k) {
      const std::size_t slot = slot_of(block.t_s[k]);
      std::copy_n(block.rate_dps.data() + k * row.size(), row.size(), row.begin());
      if (!model_.mounting.empty()) core::to_board_frame(model_.mounting, block.gyros, row);
      if (thermal_) {
        for (std::size_t s = axes_.front().steps(); s < slot; ++s) thermal_->skip();
        thermal_->apply(row, std::span<const double>(block.temperature_c).subspan(k * n, n), block.axes);
      }
      for (std::size_t a = 0; a < axes_.size(); ++a) {
        while (axes_[a].steps() < slot) axes_[a].gap();
        axes_[a].add(std::span<const double>(row).subspan(a * n, n));
      }
      t_s_.push_back(block.t_s[k]);
      slots_.push_back(static_cast<std::uint32_t>(slot));
    }
  }
  /// The axes' BLUE series; the grid is spent.
  [[nodiscard]] std::vector<core::BlueSeries> take_axes() {
    std::vector<core::BlueSeries> out;
    for (core::BlueBuilder& b : axes_) out.push_back(std::move(b).finish());
    return out;
  }
  [[nodiscard]] std::size_t rows() const { return t_s_.size(); }
  [[nodiscard]] std::size_t axes() const { return axes_.size(); }
  [[nodiscard]] double t_s(std::size_t row) const { return t_s_[row]; }
  [[nodiscard]] std::size_t slot(std::size_t row) const { return slots_[row]; }

 private:
  /// As the causal fuse: a row that does not reach the next slot (a jittered clock) is the next
  /// sample; a time jump of k periods leaves k - 1 empty slots.
  std::size_t slot_of(double t_s) {
    if (t_s_.empty()) {
      t0_s_ = t_s;
      return 0;
    }
    const long long jump = std::llround((t_s - t0_s_) / dt_s_);
    const std::size_t next = static_cast<std::size_t>(slots_.back()) + 1;
    if (jump > static_cast<long long>(std::numeric_limits<std::uint32_t>::max()))
      throw_bad_input(fmt::format("t_s = {}: more than 2^32 periods after the first row", t_s));
    return std::max(next, static_cast<std::size_t>(std::max(0LL, jump)));
  }

  const core::BoardModel& model_;
  double dt_s_, t0_s_ = 0.0;
  std::vector<core::BlueBuilder> axes_;
  std::unique_ptr<core::ThermalCompensator> thermal_;
  std::vector<double> t_s_;
  std::vector<std::uint32_t> slots_;
};

/// The blue factory of `model`, its errors named by `model_name`.
core::BoardFactory blue_factory(const core::BoardModel& model, const std::string& model_name) {
  try {
    return core::BoardFactory(model, {core::Method::kBlue, false});
  } catch (const Error& e) {
    rethrow_with_context(e, model_name);
  }
}

/// Reads the whole input into a BlueGrid, checking it as the causal fuse does.
BlueGrid read_blue(const std::filesystem::path& input, const core::BoardModel& model, const std::filesystem::path& model_path,
                   const formats::CsvReadOptions& csv) {
  const core::BoardFactory factory = blue_factory(model, model_path.string());
  const FuseSetup setup{factory, model.mounting, model.thermal};
  if (input_is_directory(input) || formats::is_euroc_imu(input) || !csv.joined_inputs.empty()) {
    const GyroTable table = load_gyro_input(input, csv);
    check_fuse_block(table, setup, input.string());
    BlueGrid grid(model, table.axes);
    grid.add(table);
    return grid;
  }
  formats::GyroCsvReader reader(input, csv);
  GyroTable block = reader.layout();
  reader.read(block, kFuseBlockRows);
  check_fuse_block(block, setup, input.string());
  BlueGrid grid(model, block.axes);
  while (block.samples() > 0) {
    grid.add(block);
    block.clear_rows();
    reader.read(block, kFuseBlockRows);
  }
  return grid;
}

}  // namespace

namespace {

/// Each axis of the grid smoothed, one output row per input row.
FuseFileResult smooth_grid(BlueGrid& grid, const core::BoardModel& model, core::GroundMethod method, FusedRows& out,
                           const std::string& model_name) {
  std::vector<core::BlueSeries> blue = grid.take_axes();
  std::vector<core::GroundSeries> axes;
  for (std::size_t a = 0; a < blue.size(); ++a) {
    try {
      axes.push_back(core::smooth_axis(model.axis[a], method, blue[a]));
    } catch (const Error& e) {
      rethrow_with_context(e, model_name);
    }
    blue[a] = {};
  }
  const std::size_t slots = axes.empty() ? 0 : axes[0].rate_dps.size();
  std::vector<double> row(1 + 2 * axes.size());
  for (std::size_t r = 0; r < grid.rows(); ++r) {
    row[0] = grid.t_s(r);
    for (std::size_t a = 0; a < axes.size(); ++a) {
      row[1 + a] = axes[a].rate_dps[grid.slot(r)];
      row[1 + axes.size() + a] = axes[a].sigma_dps[grid.slot(r)];
    }
    out.row(row);
  }
  return {grid.rows(), slots - grid.rows(), {}};
}

}  // namespace

FuseFileResult smooth_input(const std::filesystem::path& input, const std::filesystem::path& model_path, core::GroundMethod method,
                            const std::filesystem::path& output, const formats::CsvReadOptions& csv) {
  const core::BoardModel model = formats::read_model(model_path);
  BlueGrid grid = read_blue(input, model, model_path, csv);
  FusedCsv out(output, static_cast<int>(grid.axes()));
  FuseFileResult r = smooth_grid(grid, model, method, out, model_path.string());
  out.close();
  return r;
}

FuseFileResult smooth_table(const GyroTable& table, const core::BoardModel& model, core::GroundMethod method, FusedRows& out,
                            const std::string& input_name, const std::string& model_name) {
  const core::BoardFactory factory = blue_factory(model, model_name);
  check_fuse_block(table, {factory, model.mounting, model.thermal}, input_name);
  BlueGrid grid(model, table.axes);
  grid.add(table);
  return smooth_grid(grid, model, method, out, model_name);
}

std::vector<core::ProcessNoiseFit> fit_rate_walks(const std::filesystem::path& input, const core::BoardModel& model,
                                                  const std::filesystem::path& model_path, const formats::CsvReadOptions& csv) {
  BlueGrid grid = read_blue(input, model, model_path, csv);
  const std::vector<core::BlueSeries> blue = grid.take_axes();
  std::vector<core::ProcessNoiseFit> fits;
  for (std::size_t a = 0; a < blue.size(); ++a) fits.push_back(core::fit_rate_walk(model.axis[a], blue[a].z_dps));
  return fits;
}

}  // namespace gyrofuse::pipeline
