#include "gyrofuse/pipeline/fuse_file.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <future>
#include <memory>
#include <optional>
#include <variant>

#include "gyrofuse/link/capture.hpp"
#include "gyrofuse/base/error.hpp"
#include "gyrofuse/formats/euroc.hpp"
#include "gyrofuse/pipeline/inputs.hpp"
#include "gyrofuse/formats/model_json.hpp"

namespace gyrofuse::pipeline {

namespace {

/// The fuser and the output of one fuse run, fed block by block.
template <typename S>
class RowFuser {
 public:
  RowFuser(const FuseSetup& setup, const GyroTable& layout, FusedRows& output)
      : fuser_(setup.factory.axes().first(static_cast<size_t>(layout.axes))),
        mounting_(setup.mounting),
        thermal_(setup.thermal.empty() ? nullptr : std::make_unique<core::ThermalCompensator>(setup.thermal, setup.factory.dt_s())),
        out_(output),
        dt_s_(setup.factory.dt_s()),
        axes_(static_cast<size_t>(layout.axes)),
        gyros_(static_cast<size_t>(layout.gyros)),
        row_(1 + 2 * axes_),
        board_(axes_ * gyros_) {}

  void add(const GyroTable& block) {
    for (size_t k = 0; k < block.samples(); ++k) {
      advance_to(block.t_s[k]);
      const double* y = block.rate_dps.data() + k * axes_ * gyros_;
      if (!mounting_.empty() || thermal_) {
        std::copy(y, y + board_.size(), board_.begin());
        if (!mounting_.empty()) core::to_board_frame(mounting_, static_cast<int>(gyros_), board_);
        if (thermal_)
          thermal_->apply(board_, std::span<const double>(block.temperature_c).subspan(k * gyros_, gyros_), static_cast<int>(axes_));
        y = board_.data();
      }
      std::array<std::span<const S>, 3> ys;
      for (size_t a = 0; a < axes_; ++a) {
        for (size_t i = 0; i < gyros_; ++i) y_[a][i] = static_cast<S>(y[a * gyros_ + i]);
        ys[a] = std::span<const S>(y_[a].data(), gyros_);
      }
      fuser_.step(ys.data(), est_.data());
      write(block.t_s[k]);
    }
    result_.rows += block.samples();
  }

  [[nodiscard]] const FuseFileResult& result() const { return result_; }

 private:
  /// Predicts through the slots a time jump leaves empty; a row that does not reach the next
  /// slot (a jittered clock) is taken as the next sample.
  void advance_to(double t_s) {
    if (!started_) {
      started_ = true;
      t0_s_ = t_s;
      return;
    }
    const long long slot = std::llround((t_s - t0_s_) / dt_s_);
    for (; slot_ + 1 < slot; ++slot_, ++result_.gap_slots) {
      fuser_.skip(est_.data());
      if (thermal_) thermal_->skip();
    }
    ++slot_;
  }

  void write(double t_s) {
    row_[0] = t_s;
    for (size_t a = 0; a < axes_; ++a) {
      row_[1 + a] = static_cast<double>(est_[a].rate_dps);
      row_[1 + axes_ + a] = static_cast<double>(est_[a].sigma_dps);
    }
    out_.row(row_);
  }

  core::BoardFuser<S> fuser_;
  std::span<const core::Mounting> mounting_;
  std::unique_ptr<core::ThermalCompensator> thermal_;
  FusedRows& out_;
  double dt_s_;
  size_t axes_, gyros_;
  std::vector<double> row_;
  std::vector<double> board_;  ///< one row in the board frame
  std::array<std::array<S, core::kMaxGyros>, 3> y_{};
  std::array<core::RateEstimate<S>, 3> est_{};
  bool started_ = false;
  double t0_s_ = 0.0;
  long long slot_ = 0;
  FuseFileResult result_;
};

using AnyRowFuser = std::variant<std::unique_ptr<RowFuser<double>>, std::unique_ptr<RowFuser<float>>>;

AnyRowFuser make_row_fuser(const FuseSetup& setup, core::Arith arith, const GyroTable& layout, FusedRows& output) {
  if (arith == core::Arith::kFloat32) return std::make_unique<RowFuser<float>>(setup, layout, output);
  return std::make_unique<RowFuser<double>>(setup, layout, output);
}

}  // namespace

void check_fuse_block(const GyroTable& block, const FuseSetup& setup, const std::string& input_name) {
  if (block.samples() == 0) throw_bad_input(fmt::format("{}: header only, no samples", input_name));
  const double period = median_period_s(std::span(block.t_s).first(std::min(block.samples(), kFuseBlockRows)));
  const double dt = setup.factory.dt_s();
  if (period <= 0.0) throw_bad_input(fmt::format("{}: at least 2 samples are needed", input_name));
  if (std::abs(period - dt) > 0.01 * dt)
    throw_bad_input(fmt::format("{}: sample period {} s differs from the model's dt_s = {} s", input_name, period, dt));
  if (block.gyros != setup.factory.gyro_count())
    throw_bad_input(fmt::format("{}: {} gyros, but the model describes {}", input_name, block.gyros,
                                setup.factory.gyro_count()));
  if (!setup.mounting.empty() && block.axes != core::kBoardAxes)
    throw_bad_input(fmt::format("{}: the model gives the gyros' mounting, which needs all three axes; the input has {}",
                                input_name, block.axes));
  if (!setup.thermal.empty() && !block.has_temperature)
    throw_bad_input(fmt::format("{}: the model has thermal coefficients, which need each chip's temperature (temp_c_1..temp_c_{}); "
                                "the input has none",
                                input_name, block.gyros));
}

FusedCsv::FusedCsv(const std::filesystem::path& path, int axes) : out_(path, fused_header(axes)) {}

std::vector<std::string> fused_header(int axes) {
  std::vector<std::string> header = {"t_s"};
  const char* suffix[3] = {"_x", "_y", "_z"};
  for (const char* what : {"rate_dps", "sigma_dps"})
    for (int a = 0; a < axes; ++a) header.push_back(std::string(what) + (axes == 3 ? suffix[a] : ""));
  return header;
}

FuseFileResult fuse_csv(formats::GyroCsvReader& reader, const FuseSetup& setup, core::Arith arith,
                        const std::filesystem::path& output, const std::string& input_name, size_t block_rows) {
  std::array<GyroTable, 2> blocks = {reader.layout(), reader.layout()};
  auto load = [&reader, block_rows](GyroTable& block) {
    block.clear_rows();
    return reader.read(block, block_rows);
  };
  load(blocks[0]);
  check_fuse_block(blocks[0], setup, input_name);
  FusedCsv out(output, reader.layout().axes);
  AnyRowFuser fuser = make_row_fuser(setup, arith, reader.layout(), out);
  for (size_t current = 0; blocks[current].samples() > 0; current = 1 - current) {
    // The next block is parsed while this one is fused and written.
    auto next = std::async(std::launch::async, load, std::ref(blocks[1 - current]));
    std::visit([&](auto& f) { f->add(blocks[current]); }, fuser);
    next.get();
  }
  out.close();
  return std::visit([](auto& f) { return f->result(); }, fuser);
}

FuseFileResult fuse_table(const GyroTable& table, const FuseSetup& setup, core::Arith arith, FusedRows& out,
                          const std::string& input_name) {
  check_fuse_block(table, setup, input_name);
  AnyRowFuser fuser = make_row_fuser(setup, arith, table, out);
  return std::visit(
      [&](auto& f) {
        f->add(table);
        return f->result();
      },
      fuser);
}

FuseFileResult fuse_table(const GyroTable& table, const FuseSetup& setup, core::Arith arith,
                          const std::filesystem::path& output, const std::string& input_name) {
  check_fuse_block(table, setup, input_name);
  FusedCsv out(output, table.axes);
  FuseFileResult r = fuse_table(table, setup, arith, out, input_name);
  out.close();
  return r;
}

namespace {

/// The factory validates the model against the options; its errors name the model file.
std::unique_ptr<core::BoardFactory> make_factory(const core::BoardModel& model, const core::FuserOptions& options,
                                                 const std::filesystem::path& model_path) {
  try {
    return std::make_unique<core::BoardFactory>(model, options);
  } catch (const Error& e) {
    rethrow_with_context(e, model_path.string());
  }
}

void check_gyros(int gyros, const core::BoardModel& model, const std::filesystem::path& input, const std::filesystem::path& model_path) {
  if (gyros != model.gyro_count())
    throw_bad_input(fmt::format("{}: {} gyros, but {} describes {}", input.string(), gyros, model_path.string(), model.gyro_count()));
}

/// A capture directory fused as it is decoded, a block of rows at a time: memory holds one
/// block, whatever the capture's length.
FuseFileResult fuse_capture(const std::filesystem::path& input, const core::BoardModel& model, const FuseSetup& setup, core::Arith arith,
                            const std::filesystem::path& output, const std::filesystem::path& model_path) {
  FusedCsv out(output, core::kBoardAxes);
  std::optional<AnyRowFuser> fuser;
  (void)link::decode_capture_blocks(input, kFuseBlockRows, [&](const GyroTable& block) {
    if (!fuser) {
      check_gyros(block.gyros, model, input, model_path);
      check_fuse_block(block, setup, input.string());
      fuser = make_row_fuser(setup, arith, block, out);
    }
    std::visit([&](auto& f) { f->add(block); }, *fuser);
  });
  out.close();
  return std::visit([](auto& f) { return f->result(); }, *fuser);
}

}  // namespace

FuseFileResult fuse_input(const std::filesystem::path& input, const std::filesystem::path& model_path,
                          const core::FuserOptions& options, core::Arith arith, const std::filesystem::path& output,
                          const formats::CsvReadOptions& csv, bool fit_rate_model) {
  core::BoardModel model = formats::read_model(model_path);
  std::vector<core::ProcessNoiseFit> fits;
  if (fit_rate_model) {
    if (options.method != core::Method::kKfSequential && options.method != core::Method::kKfBatch)
      throw_bad_input(fmt::format("--fit-rate-model: {} has no rate model; it applies to kf-sequential and kf-batch",
                                  core::method_name(options.method)));
    fits = fit_rate_walks(input, model, model_path, csv);
    for (std::size_t a = 0; a < fits.size(); ++a) model.axis[a].q_rate_dps2 = fits[a].value;
  }
  const auto factory = make_factory(model, options, model_path);
  const FuseSetup setup{*factory, model.mounting, model.thermal};
  const InputKind kind = input_kind(input, csv);
  if (kind == InputKind::kCapture) {
    FuseFileResult r = fuse_capture(input, model, setup, arith, output, model_path);
    r.rate_fits = std::move(fits);
    return r;
  }
  if (kind == InputKind::kTable) {
    const GyroTable table = load_gyro_input(input, csv);
    check_gyros(table.gyros, model, input, model_path);
    FuseFileResult r = fuse_table(table, setup, arith, output, input.string());
    r.rate_fits = std::move(fits);
    return r;
  }
  formats::GyroCsvReader reader(input, csv);
  check_gyros(reader.layout().gyros, model, input, model_path);
  FuseFileResult r = fuse_csv(reader, setup, arith, output, input.string());
  r.rate_fits = std::move(fits);
  return r;
}

}  // namespace gyrofuse::pipeline
