// The fusion work of a report: every variant over the grid, the single gyros, rho and the
// on-board comparison. Each function returns its own result, so the lanes share no output.
#include <fmt/format.h>

#include <algorithm>
#include <array>
#include <chrono>
#include <functional>
#include <limits>

#include "analysis.hpp"
#include "gyrofuse/core/select_rank.hpp"
#include "gyrofuse/core/identify.hpp"
#include "gyrofuse/pipeline/disk_tape.hpp"
#include "gyrofuse/base/error.hpp"

namespace gyrofuse::reports::detail {

namespace {

constexpr double kNan = std::numeric_limits<double>::quiet_NaN();
constexpr std::size_t kHistogramErrors = std::size_t{1} << 18;  // 262,144 errors place a histogram's bins to about 1 %
/// Slots of one gyro's series written to its disk temporary at a time.
constexpr std::size_t kGyroBlock = 65536;

using ChunkConsumer = std::function<void(std::size_t first, std::size_t count, const double* rates)>;

/// Runs every slot of the grid through one method, a chunk at a time, and hands each chunk of
/// outputs (rates[k * axes + a]) to `consume`. Bit-exact with core::fuse_axes on the gridded
/// axes. Returns the time spent inside the fuser, in ns, so reading the grid and the statistics
/// do not count as the method's cost.
template <typename S>
double fuse_grid(const core::BoardFactory& factory, const pipeline::SampleGrid& g, const ChunkConsumer& consume,
                 const pipeline::SampleGrid::Reading* how = nullptr) {
  constexpr std::size_t kChunk = 4096;
  const std::size_t axes = static_cast<std::size_t>(g.axes()), n = static_cast<std::size_t>(g.gyros());
  core::BoardFuser<S> fuser(factory.axes().first(axes));
  std::vector<S> y(kChunk * axes * n);
  std::vector<double> readings(kChunk * n), rates(kChunk * axes);
  std::array<std::span<const S>, 3> ys;
  std::array<core::RateEstimate<S>, 3> est{};
  double ns = 0.0;
  for (std::size_t first = 0; first < g.slots(); first += kChunk) {
    const std::size_t count = std::min(kChunk, g.slots() - first);
    for (std::size_t a = 0; a < axes; ++a) {
      if (how)
        for (std::size_t k = 0; k < count; ++k) g.read_in(*how, first + k, static_cast<int>(a), readings.data() + k * n);
      else
        g.read_rows(first, count, static_cast<int>(a), readings.data());
      for (std::size_t k = 0; k < count; ++k)
        for (std::size_t i = 0; i < n; ++i) y[(k * axes + a) * n + i] = static_cast<S>(readings[k * n + i]);
    }
    const auto start = std::chrono::steady_clock::now();
    for (std::size_t k = 0; k < count; ++k) {
      if (g.present(first + k)) {
        for (std::size_t a = 0; a < axes; ++a) ys[a] = std::span<const S>(&y[(k * axes + a) * n], n);
        fuser.step(ys.data(), est.data());
      } else {
        fuser.skip(est.data());
      }
      for (std::size_t a = 0; a < axes; ++a) rates[k * axes + a] = static_cast<double>(est[a].rate_dps);
    }
    ns += std::chrono::duration<double, std::nano>(std::chrono::steady_clock::now() - start).count();
    consume(first, count, rates.data());
  }
  return ns;
}

/// The Hadamard deviation of the BLUE's x axis joins the Allan figure where it differs.
Deviations deviations_for(const Variant& v, int axis) {
  return v.id == VariantId::kBlue && axis == 0 ? Deviations::kAllanAndHadamard : Deviations::kAllan;
}

}  // namespace

VariantRun run_variant(const FusionContext& ctx, const Variant& v) {
  ctx.progress("fuse", v.name);
  switch (v.kind) {
    case VariantKind::kGround: return run_ground(ctx, v);
    case VariantKind::kCausalFitted: return run_fitted(ctx, v);
    case VariantKind::kCausal: break;
  }
  return run_causal(ctx, v, ctx.model);
}

VariantRun run_causal(const FusionContext& ctx, const Variant& v, const core::BoardModel& model, CausalOutputs outputs) {
  VariantRun run;
  run.outcome.id = v.id;
  std::unique_ptr<core::BoardFactory> factory;
  try {
    factory = std::make_unique<core::BoardFactory>(model, core::FuserOptions{v.method, v.steady}, ctx.grid.axes());
  } catch (const Error& e) {
    if (!v.optional()) throw_bad_input(fmt::format("model ({}): {}", ctx.model_source, e.what()));
    run.outcome.not_run = e.what();
    return run;
  }
  const pipeline::SampleGrid& g = ctx.grid;
  const std::size_t slots = g.slots(), axes = static_cast<std::size_t>(g.axes());
  const bool all = outputs == CausalOutputs::kAll;
  const bool keep = all && v.in_table2(), traced = all && (v.id == VariantId::kMean || v.id == VariantId::kKfSequential);
  const bool reference = all && v.id == VariantId::kKfSequential;
  std::vector<std::unique_ptr<pipeline::DiskTape<double>>> series;
  for (std::size_t a = 0; keep && a < axes; ++a) series.push_back(std::make_unique<pipeline::DiskTape<double>>(slots));
  std::vector<double> axis_rates;
  std::vector<RmsSums> sums(axes);
  Envelope env(slots);
  // The histogram's errors: every static slot up to kHistogramErrors, evenly thinned beyond.
  core::EvenSample histogram(ctx.refs[0].static_slots(), kHistogramErrors);
  std::vector<double> ref_dps;
  std::vector<std::uint8_t> classes;
  const double ns = fuse_grid<double>(*factory, g, [&](std::size_t first, std::size_t count, const double* rates) {
    for (std::size_t a = 0; a < axes; ++a) {
      ctx.refs[a].read(first, count, ref_dps, classes);
      sums[a].add(rates + a, axes, ref_dps, classes);
      if (a != 0 || !(traced || reference)) continue;
      for (std::size_t j = 0; j < count; ++j) {
        if (traced) env.add(rates[j * axes]);
        if (reference && classes[j] == kStatic && histogram.take()) run.static_error_x_dps.push_back(rates[j * axes] - ref_dps[j]);
      }
    }
    for (std::size_t a = 0; a < series.size(); ++a) {
      axis_rates.resize(count);
      for (std::size_t j = 0; j < count; ++j) axis_rates[j] = rates[j * axes + a];
      series[a]->write(first, axis_rates);
    }
  });
  if (traced) run.trace_x_dps = env.finish();
  run.outcome.ran = true;
  run.outcome.ns_per_step = ns / static_cast<double>(slots * axes);
  run.outcome.static_rms_dps = pooled_rms(sums, kStatic);
  run.outcome.dynamic_rms_dps = pooled_rms(sums, kDynamic);
  if (keep) {
    ctx.progress("statistics", std::string(v.name) + ": errors, Allan deviations, noise terms");
    for (std::size_t a = 0; a < axes; ++a)
      run.table2.push_back(error_stats(*series[a], ctx.refs[a], ctx.model.dt_s(), deviations_for(v, static_cast<int>(a)), pipeline::bounded_tapes<double>(ctx.memory_steps), pipeline::disk_tapes<double>()));
  }
  return run;
}

SingleGyros single_gyros(const FusionContext& ctx) {
  ctx.progress("statistics", "single gyros: errors, Allan deviations, noise terms");
  const pipeline::SampleGrid& g = ctx.grid;
  const std::size_t slots = g.slots();
  SingleGyros out;
  out.stats.resize(static_cast<std::size_t>(g.axes()));
  for (int a = 0; a < g.axes(); ++a)
    for (int i = 0; i < g.gyros(); ++i) {
      const ErrorReference& r = ctx.refs[static_cast<std::size_t>(a)];
      pipeline::DiskTape<double> series(slots);
      std::vector<double> block;
      RmsSums sums;
      Envelope env(slots);
      for (std::size_t first = 0; first < slots; first += kGyroBlock) {
        g.channel_samples(a, i, first, std::min(kGyroBlock, slots - first), block);
        for (std::size_t j = 0; j < block.size(); ++j) {
          sums.add(block[j], r, first + j);
          if (a == 0) env.add(block[j]);
        }
        series.write(first, block);
      }
      out.sums.push_back(sums);
      if (a == 0) out.traces_x_dps.push_back(env.finish());
      out.stats[static_cast<std::size_t>(a)].push_back(error_stats(series, r, ctx.model.dt_s(), Deviations::kAllan, pipeline::bounded_tapes<double>(ctx.memory_steps), pipeline::disk_tapes<double>()));
    }
  return out;
}

double white_noise_rho(const FusionContext& ctx) {
  // At most 2^20 static slots per axis, which fixes rho to about 0.001. The rows are read a
  // block at a time, every other slot a gap, so no difference spans a hole.
  constexpr std::size_t kRhoSlots = std::size_t{1} << 20;
  const pipeline::SampleGrid& g = ctx.grid;
  const auto n = static_cast<std::size_t>(g.gyros());
  double rho = 0.0;
  for (int a = 0; a < g.axes(); ++a) {
    const ErrorReference& ref = ctx.refs[static_cast<std::size_t>(a)];
    const auto still = [&](std::size_t k) { return ref.cls[k] == kStatic && g.present(k); };
    std::size_t rows = 0;  // up to and including the last static slot used
    for (std::size_t k = 0, used = 0; k < g.slots() && used < kRhoSlots; ++k)
      if (still(k)) ++used, rows = k + 1;
    const core::RowBlocks static_rows = [&](std::size_t first, std::size_t count, std::vector<double>& out) {
      out.resize(count * n);
      g.read_rows(first, count, a, out.data());
      for (std::size_t j = 0; j < count; ++j)
        if (!still(first + j)) std::fill_n(out.begin() + static_cast<std::ptrdiff_t>(j * n), n, kNan);
    };
    try {
      rho += core::white_noise_statistics(static_rows, rows, g.gyros()).rho_mean / g.axes();
    } catch (const Error&) {
      // too few static differences on this axis: it adds nothing
    }
  }
  return rho;
}

namespace {

/// Residual under which the board's filter and the reference agree again after a loss: float32
/// rounding of the rate (8 ulp) above a floor of 1e-6 deg/s.
double agreement_dps(double rate_dps) { return 1e-6 + 8.0 * std::numeric_limits<float>::epsilon() * std::abs(rate_dps); }

/// |on-board - reference| at the board's outputs, every axis; axis x also as a time series.
/// After a loss (a slot without a sample since the board's previous output: the firmware
/// filtered samples the reference never received) the two filters hold different states, so
/// the outputs are left out, and their time counted, until every axis agrees again: what is
/// compared is the firmware alone, never the link.
class OnboardResiduals {
 public:
  /// `mid_stream`: the input starts after the firmware's filter had run, a loss of its own.
  OnboardResiduals(const pipeline::SampleGrid& g, OnboardComparison& out, bool mid_stream, const core::FloatTapes& tapes)
      : g_(g), out_(out), residual_x_(g.onboard().size()), abs_residuals_(tapes(3 * g.onboard().size())), resyncing_(mid_stream) {
    out_.losses = mid_stream ? 1 : 0;
  }
  /// Axis x's residuals, as the figure's envelope.
  void finish_trace() {
    TimedEnvelope::Trace trace = residual_x_.finish();
    out_.residual_t_s = std::move(trace.t_s);
    out_.residual_x_dps = std::move(trace.v);
  }
  void operator()(std::size_t first, std::size_t count, const double* rates) {
    const std::vector<pipeline::OnboardOutput>& board = g_.onboard();
    const auto axes = static_cast<std::size_t>(g_.axes());
    for (; next_ < board.size() && board[next_].slot < first + count; ++next_) take(board[next_], rates + (board[next_].slot - first) * axes);
  }
  /// |residual| of every axis: their sum of squares and maximum exact.
  double sum_squares = 0.0, max_abs = 0.0;
  [[nodiscard]] std::size_t residuals() const { return kept_ + pending_.size(); }
  /// Of every |residual|, the one of rank `rank` (0-based), exact (core::select_rank). They are
  /// kept in float on a tape: a week of 1 Hz outputs costs 7 MB, not 15, and no memory once the
  /// tape is on disk.
  [[nodiscard]] double abs_residual_of_rank(std::size_t rank) {
    flush();
    return core::select_rank([&](const auto& fn) {
      core::for_each_step(core::StepRange<float>(*abs_residuals_, 0, kept_), [&](std::size_t, float v) { fn(static_cast<double>(v)); });
    }, rank);
  }

 private:
  void take(const pipeline::OnboardOutput& o, const double* reference) {
    const auto axes = static_cast<std::size_t>(g_.axes());
    std::array<double, 3> r{NAN, NAN, NAN};
    bool agree = true;
    for (std::size_t a = 0; a < axes; ++a)
      if (std::isfinite(o.rate_dps[a])) {
        r[a] = o.rate_dps[a] - reference[a];
        agree = agree && std::abs(r[a]) <= agreement_dps(o.rate_dps[a]);
      }
    const double span_s = g_.time_s(o.slot) - g_.time_s(previous_);
    if (lost_since(o.slot)) {
      ++out_.losses;
      resyncing_ = true;
    }
    previous_ = o.slot;
    if (resyncing_ && !agree) {
      out_.time_left_out_s += span_s;
      return;
    }
    resyncing_ = false;
    for (std::size_t a = 0; a < axes; ++a) {
      if (!std::isfinite(r[a])) continue;
      sum_squares += r[a] * r[a];
      max_abs = std::max(max_abs, std::abs(r[a]));
      pending_.push_back(static_cast<float>(std::abs(r[a])));
      if (pending_.size() == kPending) flush();
      if (a == 0) residual_x_.add(g_.time_s(o.slot), r[a]);
    }
  }
  void flush() {
    abs_residuals_->write(kept_, pending_);
    kept_ += pending_.size();
    pending_.clear();
  }
  /// Whether a slot after the previous output, up to `slot`, holds no sample.
  bool lost_since(std::size_t slot) {
    bool lost = false;
    for (std::size_t k = checked_ + 1; k <= slot; ++k) lost = lost || !g_.present(k);
    checked_ = std::max(checked_, slot);
    return lost;
  }
  const pipeline::SampleGrid& g_;
  OnboardComparison& out_;
  TimedEnvelope residual_x_;
  static constexpr std::size_t kPending = 4096;
  std::unique_ptr<core::StepTape<float>> abs_residuals_;
  std::vector<float> pending_;
  std::size_t kept_ = 0;
  std::size_t next_ = 0, previous_ = 0, checked_ = 0;
  bool resyncing_ = false;
};

}  // namespace

std::optional<OnboardComparison> compare_onboard(const FusionContext& ctx, const std::optional<BoardInfo>& board) {
  // The method and model the board announces (kf-sequential with the report's model when it
  // says nothing), rerun in the board's arithmetic and in the frame it fuses in, whatever
  // mounting the report's model gives (a calibrated one, say), at the instants the board
  // reported its fused rate (each frame's last sample).
  const pipeline::SampleGrid& g = ctx.grid;
  if (!g.has_onboard() || g.onboard().empty()) return std::nullopt;
  const bool f32 = !board || board->float32;
  const core::FuserOptions fusion = board ? board->fusion : core::FuserOptions{};
  const core::BoardModel& model = board ? board->model : ctx.model;
  OnboardComparison out;
  out.reference = fmt::format("{}{}, {}", core::method_name(fusion.method), fusion.steady_state ? " steady" : "",
                              f32 ? "float32 as the board" : "double");
  ctx.progress("fuse", out.reference + ": the board's fusion again, against its output");
  std::unique_ptr<core::BoardFactory> factory;
  try {
    factory = std::make_unique<core::BoardFactory>(model, fusion, g.axes());
  } catch (const Error& e) {
    out.note = fmt::format("cannot rerun the board's fusion: {}", e.what());
    return out;
  }
  // The board's own compensation, or none: the report's fit is not what the firmware ran. Its
  // element temperatures are the grid's, so its lags must be the report model's.
  if (!model.thermal.empty() && !(g.thermal().lag_s == model.thermal.lag_s && g.has_temperature())) {
    out.note = "the board compensates temperature with other lags than the report's model, or the report does not compensate; not rerun";
    return out;
  }
  const pipeline::SampleGrid::Reading as_board{model.mounting, model.thermal.empty() ? nullptr : &model.thermal};
  OnboardResiduals collector(g, out, ctx.starts_mid_stream, pipeline::bounded_tapes<float>(ctx.memory_steps));
  const ChunkConsumer collect = [&collector](std::size_t first, std::size_t count, const double* rates) { collector(first, count, rates); };
  if (f32) (void)fuse_grid<float>(*factory, g, collect, &as_board);
  else (void)fuse_grid<double>(*factory, g, collect, &as_board);
  collector.finish_trace();
  out.samples = collector.residuals();
  if (out.samples == 0) return out.losses > 0 ? std::optional(out) : std::nullopt;
  out.rms_dps = std::sqrt(collector.sum_squares / static_cast<double>(out.samples));
  out.max_dps = collector.max_abs;
  out.p99_dps = collector.abs_residual_of_rank(static_cast<std::size_t>(0.99 * static_cast<double>(out.samples - 1)));
  return out;
}

}  // namespace gyrofuse::reports::detail
