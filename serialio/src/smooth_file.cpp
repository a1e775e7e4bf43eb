// `gyrofuse fuse --method smoother|smoother-fixed` and `--fit-rate-model`: the input's BLUE
// per axis on the model's time grid, then the ground smoother or the ML fit of q_rate
// (docs/fusion.md, "The ground reference").
#include <fmt/format.h>

#include <cmath>
#include <limits>

#include "gyrofuse/core/smoother.hpp"
#include "gyrofuse/serialio/error.hpp"
#include "gyrofuse/serialio/euroc.hpp"
#include "gyrofuse/serialio/fuse_file.hpp"
#include "gyrofuse/serialio/inputs.hpp"
#include "gyrofuse/serialio/model_json.hpp"

namespace gyrofuse::io {

namespace {

constexpr double kNan = std::numeric_limits<double>::quiet_NaN();

/// Each row's time and slot, and each axis's BLUE per slot (NaN in a gap): 8 bytes per slot and
/// axis plus 12 per row, so a day at 100 Hz is about 0.3 GB.
class BlueGrid {
 public:
  BlueGrid(const core::BoardModel& model, int axes)
      : model_(model), dt_s_(model.dt_s()), z_(static_cast<std::size_t>(axes)), sums_(z_.size()), used_(z_.size(), 0) {
    for (int a = 0; a < axes; ++a)
      weights_.push_back(core::FuserFactory(model.axis[static_cast<std::size_t>(a)], {core::Method::kBlue, false}).blue_weights());
  }

  void add(const GyroTable& block) {
    const std::size_t axes = z_.size(), n = static_cast<std::size_t>(block.gyros);
    std::vector<double> row(axes * n);
    for (std::size_t k = 0; k < block.samples(); ++k) {
      const std::size_t slot = slot_of(block.t_s[k]);
      std::copy_n(block.rate_dps.data() + k * axes * n, row.size(), row.begin());
      if (!model_.mounting.empty()) core::to_board_frame(model_.mounting, block.gyros, row);
      for (std::size_t a = 0; a < axes; ++a) {
        const Eigen::Map<const Eigen::VectorXd> y(&row[a * n], static_cast<Eigen::Index>(n));
        z_[a].z_dps.resize(slot, kNan);
        z_[a].z_dps.push_back(weights_[a].dot(y));
        if (!std::isfinite(z_[a].z_dps.back())) continue;
        sums_[a].resize(n, 0.0);
        for (std::size_t i = 0; i < n; ++i) sums_[a][i] += y[static_cast<Eigen::Index>(i)];
        ++used_[a];
      }
      t_s_.push_back(block.t_s[k]);
      slots_.push_back(static_cast<std::uint32_t>(slot));
    }
  }
  /// Axis a's BLUE series with its gyros' means.
  [[nodiscard]] core::BlueSeries axis(std::size_t a) const {
    core::BlueSeries s = z_[a];
    s.gyro_mean_dps = sums_[a];
    for (double& m : s.gyro_mean_dps) m /= static_cast<double>(std::max<std::size_t>(1, used_[a]));
    return s;
  }
  [[nodiscard]] std::size_t axes() const { return z_.size(); }
  [[nodiscard]] std::size_t rows() const { return t_s_.size(); }
  [[nodiscard]] std::size_t gap_slots() const { return z_.empty() ? 0 : z_[0].z_dps.size() - rows(); }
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
  std::vector<Eigen::VectorXd> weights_;
  std::vector<core::BlueSeries> z_;  ///< gyro_mean_dps unused: the sums are kept apart
  std::vector<std::vector<double>> sums_;
  std::vector<std::size_t> used_;
  std::vector<double> t_s_;
  std::vector<std::uint32_t> slots_;
};

/// Reads the whole input into a BlueGrid, checking it as the causal fuse does.
BlueGrid read_blue(const std::filesystem::path& input, const core::BoardModel& model, const std::filesystem::path& model_path,
                   const CsvReadOptions& csv) {
  const core::BoardFactory factory = [&] {
    try {
      return core::BoardFactory(model, {core::Method::kBlue, false});
    } catch (const std::invalid_argument& e) {
      throw_bad_input(fmt::format("{}: {}", model_path.string(), e.what()));
    }
  }();
  const FuseSetup setup{factory, model.mounting};
  if (input_is_directory(input) || is_euroc_imu(input) || !csv.joined_inputs.empty()) {
    const GyroTable table = load_gyro_input(input, csv);
    check_fuse_block(table, setup, input.string());
    BlueGrid grid(model, table.axes);
    grid.add(table);
    return grid;
  }
  GyroCsvReader reader(input, csv);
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

FuseFileResult smooth_input(const std::filesystem::path& input, const std::filesystem::path& model_path, core::GroundMethod method,
                            const std::filesystem::path& output, const CsvReadOptions& csv) {
  const core::BoardModel model = read_model(model_path);
  const BlueGrid grid = read_blue(input, model, model_path, csv);
  std::vector<core::GroundSeries> axes;
  for (std::size_t a = 0; a < grid.axes(); ++a) {
    try {
      axes.push_back(core::smooth_axis(model.axis[a], method, grid.axis(a)));
    } catch (const std::invalid_argument& e) {
      throw_bad_input(fmt::format("{}: {}", model_path.string(), e.what()));
    }
  }
  CsvWriter out(output, fused_header(static_cast<int>(grid.axes())));
  std::vector<double> row(1 + 2 * grid.axes());
  for (std::size_t r = 0; r < grid.rows(); ++r) {
    row[0] = grid.t_s(r);
    for (std::size_t a = 0; a < grid.axes(); ++a) {
      row[1 + a] = axes[a].rate_dps[grid.slot(r)];
      row[1 + grid.axes() + a] = axes[a].sigma_dps[grid.slot(r)];
    }
    out.row(row);
  }
  out.close();
  return {grid.rows(), grid.gap_slots(), {}};
}

std::vector<core::ProcessNoiseFit> fit_rate_walks(const std::filesystem::path& input, const core::BoardModel& model,
                                                  const std::filesystem::path& model_path, const CsvReadOptions& csv) {
  const BlueGrid grid = read_blue(input, model, model_path, csv);
  std::vector<core::ProcessNoiseFit> fits;
  for (std::size_t a = 0; a < grid.axes(); ++a) fits.push_back(core::fit_rate_walk(model.axis[a], grid.axis(a).z_dps));
  return fits;
}

}  // namespace gyrofuse::io
