// `gyrofuse fuse --method smoother|smoother-fixed` and `--fit-rate-model`: the input's BLUE
// per axis on the model's time grid, then the ground smoother or the ML fit of q_rate
// (docs/fusion.md, "The ground reference").
#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <memory>

#include "gyrofuse/core/smoother.hpp"
#include "gyrofuse/base/error.hpp"
#include "gyrofuse/formats/euroc.hpp"
#include "gyrofuse/link/capture.hpp"
#include "gyrofuse/pipeline/disk_tape.hpp"
#include "gyrofuse/pipeline/fuse_file.hpp"
#include "gyrofuse/pipeline/inputs.hpp"
#include "gyrofuse/formats/model_json.hpp"

namespace gyrofuse::pipeline {

namespace {


constexpr std::size_t kBlueBlock = std::size_t{1} << 16;  ///< steps taken from a builder to its tape at a time

/// A tape that grows as it is written, in disk temporaries: a series of unknown length.
class GrowingTape {
 public:
  void append(std::span<const double> values) {
    if (tape_.size() < used_ + values.size()) tape_.resize(std::max(2 * tape_.size(), used_ + values.size()));
    tape_.write(used_, values);
    used_ += values.size();
  }
  [[nodiscard]] std::size_t size() const { return used_; }
  /// The series as written, its length fixed.
  [[nodiscard]] DiskTape<double>& finish() {
    tape_.resize(used_);
    return tape_;
  }

 private:
  DiskTape<double> tape_{0};
  std::size_t used_ = 0;
};

/// Each axis's BLUE per slot (NaN in a gap) and its gyros' means, and each row's time and slot,
/// all in disk temporaries as the rows arrive: memory holds a block of each, whatever the
/// input's length.
class BlueTapes {
 public:
  BlueTapes(const core::BoardModel& model, int axes) : model_(model), dt_s_(model.dt_s()), z_(static_cast<std::size_t>(axes)) {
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
        while (axes_[a].steps() < slot) gap(a);
        axes_[a].add(std::span<const double>(row).subspan(a * n, n));
        take_full(a);
      }
      times_.push_back(block.t_s[k]);
      slots_.push_back(static_cast<double>(slot));
      last_slot_ = slot;
      ++rows_;
      if (times_.size() == kBlueBlock) take_rows();
    }
  }
  /// The axes as the smoother reads them; the builders are spent.
  [[nodiscard]] std::vector<core::BlueAxis> finish() {
    take_rows();
    std::vector<core::BlueAxis> out;
    for (std::size_t a = 0; a < axes_.size(); ++a) {
      z_[a].append(axes_[a].take_steps());
      out.push_back({&z_[a].finish(), std::move(axes_[a]).finish().gyro_mean_dps});
    }
    return out;
  }
  [[nodiscard]] std::size_t rows() const { return rows_; }
  [[nodiscard]] std::size_t slots() const { return rows_ == 0 ? 0 : last_slot_ + 1; }
  [[nodiscard]] std::size_t axes() const { return axes_.size(); }
  /// Each row's time (s) and slot (an integer-valued double), after finish().
  [[nodiscard]] const core::StepReader<double>& row_times() { return times_tape_.finish(); }
  [[nodiscard]] const core::StepReader<double>& row_slots() { return slots_tape_.finish(); }

 private:
  /// As the causal fuse: a row that does not reach the next slot (a jittered clock) is the next
  /// sample; a time jump of k periods leaves k - 1 empty slots.
  std::size_t slot_of(double t_s) {
    if (rows_ == 0) {
      t0_s_ = t_s;
      return 0;
    }
    const long long jump = std::llround((t_s - t0_s_) / dt_s_);
    if (jump > static_cast<long long>(std::numeric_limits<std::uint32_t>::max()))
      throw_bad_input(fmt::format("t_s = {}: more than 2^32 periods after the first row", t_s));
    return std::max(last_slot_ + 1, static_cast<std::size_t>(std::max(0LL, jump)));
  }
  void gap(std::size_t a) {
    axes_[a].gap();
    take_full(a);
  }
  void take_full(std::size_t a) {
    if (axes_[a].steps() - z_[a].size() == kBlueBlock) z_[a].append(axes_[a].take_steps());
  }
  void take_rows() {
    times_tape_.append(times_);
    slots_tape_.append(slots_);
    times_.clear();
    slots_.clear();
  }

  const core::BoardModel& model_;
  double dt_s_, t0_s_ = 0.0;
  std::vector<core::BlueBuilder> axes_;
  std::vector<GrowingTape> z_;
  std::unique_ptr<core::ThermalCompensator> thermal_;
  std::vector<double> times_, slots_;  ///< rows not yet on their tapes
  GrowingTape times_tape_, slots_tape_;
  std::size_t rows_ = 0, last_slot_ = 0;
};

/// A series read at increasing steps, a block of 65,536 at a time.
class ForwardCursor {
 public:
  explicit ForwardCursor(const core::StepReader<double>& series) : series_(series) {}
  double at(std::size_t k) {
    if (k < first_ || k >= first_ + part_.size()) {
      first_ = k;
      part_ = series_.view(k, std::min(kBlock, series_.size() - k), buffer_);
    }
    return part_[k - first_];
  }

 private:
  static constexpr std::size_t kBlock = 65536;
  const core::StepReader<double>& series_;
  std::size_t first_ = 0;
  std::span<const double> part_;
  std::vector<double> buffer_;
};

/// The blue factory of `model`, its errors named by `model_name`.
core::BoardFactory blue_factory(const core::BoardModel& model, const std::string& model_name) {
  try {
    return core::BoardFactory(model, {core::Method::kBlue, false});
  } catch (const Error& e) {
    rethrow_with_context(e, model_name);
  }
}

/// Reads the input a block at a time into BlueTapes, checking it as the causal fuse does: a
/// capture directory as it is decoded, a CSV as it is parsed; EuRoC and joined inputs through
/// a table in memory.
std::unique_ptr<BlueTapes> read_blue(const std::filesystem::path& input, const core::BoardModel& model, const std::filesystem::path& model_path,
                                     const formats::CsvReadOptions& csv) {
  const core::BoardFactory factory = blue_factory(model, model_path.string());
  const FuseSetup setup{factory, model.mounting, model.thermal};
  std::unique_ptr<BlueTapes> blue;
  const auto add = [&](const GyroTable& block) {
    if (!blue) {
      check_fuse_block(block, setup, input.string());
      blue = std::make_unique<BlueTapes>(model, block.axes);
    }
    blue->add(block);
  };
  const InputKind kind = input_kind(input, csv);
  if (kind == InputKind::kCapture) {
    (void)link::decode_capture_blocks(input, kFuseBlockRows, add);
  } else if (kind == InputKind::kTable) {
    add(load_gyro_input(input, csv));
  } else {
    formats::GyroCsvReader reader(input, csv);
    GyroTable block = reader.layout();
    reader.read(block, kFuseBlockRows);
    if (block.samples() == 0) check_fuse_block(block, setup, input.string());
    while (block.samples() > 0) {
      add(block);
      block.clear_rows();
      reader.read(block, kFuseBlockRows);
    }
  }
  return blue;
}

/// One output row per input row: its time, then each axis's smoothed rate and 1-sigma at its slot.
void write_rows(BlueTapes& blue, const std::vector<std::unique_ptr<DiskTape<double>>>& rate,
                const std::vector<std::unique_ptr<DiskTape<double>>>& sigma, FusedRows& out) {
  const std::size_t axes = rate.size();
  ForwardCursor times(blue.row_times()), slots(blue.row_slots());
  std::vector<ForwardCursor> rates, sigmas;
  for (std::size_t a = 0; a < axes; ++a) rates.emplace_back(*rate[a]), sigmas.emplace_back(*sigma[a]);
  std::vector<double> row(1 + 2 * axes);
  for (std::size_t r = 0; r < blue.rows(); ++r) {
    row[0] = times.at(r);
    const auto slot = static_cast<std::size_t>(slots.at(r));
    for (std::size_t a = 0; a < axes; ++a) {
      row[1 + a] = rates[a].at(slot);
      row[1 + axes + a] = sigmas[a].at(slot);
    }
    out.row(row);
  }
}

/// Every axis of the BLUE smoothed as lanes of one smoother, its output on disk tapes, then one
/// output row per input row, read forward.
FuseFileResult smooth_blue(BlueTapes& blue, const core::BoardModel& model, core::GroundMethod method, FusedRows& out,
                           const std::string& model_name) {
  const std::vector<core::BlueAxis> axes = blue.finish();
  const std::size_t slots = blue.slots();
  std::vector<core::ArrayModel> models;
  std::vector<std::unique_ptr<DiskTape<double>>> rate, sigma;
  for (std::size_t a = 0; a < axes.size(); ++a) {
    models.push_back(model.axis[a]);
    rate.push_back(std::make_unique<DiskTape<double>>(slots));
    sigma.push_back(std::make_unique<DiskTape<double>>(slots));
  }
  std::vector<double> rates, sigmas;
  try {
    (void)core::smooth_axes_blocks(
        models, method, axes,
        [&](std::size_t a, std::size_t first, std::span<const core::SmoothedRate> block) {
          rates.resize(block.size());
          sigmas.resize(block.size());
          for (std::size_t j = 0; j < block.size(); ++j) rates[j] = block[j].rate_dps, sigmas[j] = std::sqrt(block[j].var_dps2);
          rate[a]->write(first, rates);
          sigma[a]->write(first, sigmas);
        },
        std::vector<core::GroundOptions>(axes.size()), disk_tapes<float>());
  } catch (const Error& e) {
    rethrow_with_context(e, model_name);
  }
  write_rows(blue, rate, sigma, out);
  return {blue.rows(), slots - blue.rows(), {}};
}

}  // namespace

FuseFileResult smooth_input(const std::filesystem::path& input, const std::filesystem::path& model_path, core::GroundMethod method,
                            const std::filesystem::path& output, const formats::CsvReadOptions& csv) {
  const core::BoardModel model = formats::read_model(model_path);
  const std::unique_ptr<BlueTapes> blue = read_blue(input, model, model_path, csv);
  FusedCsv out(output, static_cast<int>(blue->axes()));
  FuseFileResult r = smooth_blue(*blue, model, method, out, model_path.string());
  out.close();
  return r;
}

FuseFileResult smooth_table(const GyroTable& table, const core::BoardModel& model, core::GroundMethod method, FusedRows& out,
                            const std::string& input_name, const std::string& model_name) {
  const core::BoardFactory factory = blue_factory(model, model_name);
  check_fuse_block(table, {factory, model.mounting, model.thermal}, input_name);
  BlueTapes blue(model, table.axes);
  blue.add(table);
  return smooth_blue(blue, model, method, out, model_name);
}

std::vector<core::ProcessNoiseFit> fit_rate_walks(const std::filesystem::path& input, const core::BoardModel& model,
                                                  const std::filesystem::path& model_path, const formats::CsvReadOptions& csv) {
  const std::unique_ptr<BlueTapes> blue = read_blue(input, model, model_path, csv);
  std::vector<core::ProcessNoiseFit> fits;
  const std::vector<core::BlueAxis> axes = blue->finish();
  for (std::size_t a = 0; a < axes.size(); ++a) fits.push_back(core::fit_rate_walk(model.axis[a], *axes[a].z_dps));
  return fits;
}

}  // namespace gyrofuse::pipeline
