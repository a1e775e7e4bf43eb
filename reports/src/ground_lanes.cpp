// The ground-only variants of a report: the smoothers, kf-sequential with a fitted rate model,
// and the noise-lag frontier (docs/fusion.md, "The ground reference").
#include <fmt/format.h>

#include <algorithm>
#include <chrono>
#include <limits>
#include <memory>

#include "analysis.hpp"
#include "gyrofuse/core/smoother.hpp"
#include "gyrofuse/pipeline/disk_tape.hpp"
#include "gyrofuse/base/error.hpp"

namespace gyrofuse::reports::detail {

namespace {

constexpr double kSweepFactors[] = {1e-3, 1e-2, 1e-1, 1.0, 1e1, 1e2, 1e3};
/// Steps of the BLUE written to its tape at a time.
constexpr std::size_t kBlueBlock = std::size_t{1} << 16;

BlueTape grid_blue(const pipeline::SampleGrid& g, const core::ArrayModel& m, int axis) {
  BlueTape out{std::make_unique<pipeline::DiskTape<double>>(g.slots()), {}};
  core::BlueBuilder blue(m);
  const auto n = static_cast<std::size_t>(g.gyros());
  std::vector<double> readings(kBlueBlock * n);
  for (std::size_t first = 0; first < g.slots(); first += kBlueBlock) {
    const std::size_t count = std::min(kBlueBlock, g.slots() - first);
    g.read_rows(first, count, axis, readings.data());
    for (std::size_t j = 0; j < count; ++j)
      if (!g.present(first + j)) blue.gap();
      else blue.add(std::span<const double>(readings).subspan(j * n, n));
    out.z_dps->write(first, blue.take_steps());
  }
  out.gyro_mean_dps = std::move(blue).finish().gyro_mean_dps;
  return out;
}

core::ArrayModel axis_model(const FusionContext& ctx, int axis) {
  return ctx.model.axis[static_cast<std::size_t>(axis)];
}


/// Static and dynamic RMS of one ground run, in deg/s, pooled over the axes.
struct GroundRms {
  double static_dps = std::numeric_limits<double>::quiet_NaN(), dynamic_dps = std::numeric_limits<double>::quiet_NaN(), ns = 0.0;
  std::vector<core::GroundFit> fits;
};
/// Every axis through one ground method as lanes of one smoother, its working series on disk.
/// `jerk_psd`: each axis's fixed jerk PSD (empty: fitted).
GroundRms ground_rms(const FusionContext& ctx, core::GroundMethod method, const std::vector<BlueTape>& blue,
                     const std::vector<double>& jerk_psd) {
  GroundRms out;
  const auto axes = static_cast<std::size_t>(ctx.grid.axes());
  std::vector<RmsSums> sums(axes);
  std::vector<core::ArrayModel> models;
  std::vector<core::BlueAxis> inputs;
  std::vector<core::GroundOptions> options(axes);
  for (std::size_t a = 0; a < axes; ++a) {
    models.push_back(axis_model(ctx, static_cast<int>(a)));
    inputs.push_back({blue[a].z_dps.get(), blue[a].gyro_mean_dps});
    if (!jerk_psd.empty()) options[a].jerk_psd_deg2_per_s5 = jerk_psd[a];
  }
  std::vector<double> rates_dps, ref_dps;
  std::vector<std::uint8_t> classes;
  const auto start = std::chrono::steady_clock::now();
  out.fits = core::smooth_axes_blocks(
      models, method, inputs,
      [&](std::size_t a, std::size_t first, std::span<const core::SmoothedRate> block) {
        rates_dps.resize(block.size());
        std::transform(block.begin(), block.end(), rates_dps.begin(), [](const core::SmoothedRate& r) { return r.rate_dps; });
        ctx.refs[a].read(first, block.size(), ref_dps, classes);
        sums[a].add(rates_dps.data(), 1, ref_dps, classes);
      },
      options, pipeline::disk_tapes<float>());
  out.ns = std::chrono::duration<double, std::nano>(std::chrono::steady_clock::now() - start).count();
  out.static_dps = pooled_rms(sums, kStatic);
  out.dynamic_dps = pooled_rms(sums, kDynamic);
  return out;
}

/// The context's model with each axis's q_rate replaced.
core::BoardModel with_rate_walk(const core::BoardModel& model, const std::vector<double>& q_rate_dps2) {
  core::BoardModel m = model;
  for (std::size_t a = 0; a < q_rate_dps2.size(); ++a) m.axis[a].q_rate_dps2 = q_rate_dps2[a];
  return m;
}

}  // namespace

const std::vector<BlueTape>& SharedBlue::get(const FusionContext& ctx) {
  std::call_once(built_, [&] {
    for (int a = 0; a < ctx.grid.axes(); ++a) axes_.push_back(grid_blue(ctx.grid, axis_model(ctx, a), a));
  });
  return axes_;
}

VariantRun run_ground(const FusionContext& ctx, const Variant& v, const core::GroundOptions& options) {
  VariantRun run;
  run.outcome.id = v.id;
  std::vector<double> fixed;
  if (options.jerk_psd_deg2_per_s5) fixed.assign(static_cast<std::size_t>(ctx.grid.axes()), *options.jerk_psd_deg2_per_s5);
  try {
    const GroundRms r = ground_rms(ctx, v.ground, ctx.blue.get(ctx), fixed);
    run.outcome.ran = true;
    run.outcome.ns_per_step = r.ns / static_cast<double>(ctx.grid.slots() * static_cast<std::size_t>(ctx.grid.axes()));
    run.outcome.static_rms_dps = r.static_dps;
    run.outcome.dynamic_rms_dps = r.dynamic_dps;
    run.ground_fits = r.fits;
  } catch (const Error& e) {
    throw_bad_input(fmt::format("model ({}): {}: {}", ctx.model_source, v.name, e.what()));
  }
  return run;
}

VariantRun run_fitted(const FusionContext& ctx, const Variant& v) {
  std::vector<core::ProcessNoiseFit> fits;
  std::vector<double> q;
  const std::vector<BlueTape>& blue = ctx.blue.get(ctx);
  for (int a = 0; a < ctx.grid.axes(); ++a) {
    fits.push_back(core::fit_rate_walk(axis_model(ctx, a), *blue[static_cast<std::size_t>(a)].z_dps));
    q.push_back(fits.back().value);
  }
  VariantRun run = run_causal(ctx, v, with_rate_walk(ctx.model, q));
  run.rate_walk_fits = std::move(fits);
  return run;
}

Frontier sweep_frontier(const FusionContext& ctx, const RateModelFits& fits, double raw_static_rms_dps, double raw_dynamic_rms_dps) {
  Frontier f;
  const bool dynamic = std::any_of(ctx.refs.begin(), ctx.refs.end(), [](const ErrorReference& r) {
    return r.cls.count(kDynamic) > 0;
  });
  if (!dynamic) f.note = "no dynamic slots: the frontier needs a truth with motion";
  else if (fits.jerk.empty() || fits.rate_walk.empty()) f.note = "the rate models could not be fitted";
  if (!f.note.empty()) return f;
  ctx.progress("fuse", "noise-lag frontier: kf-sequential and smoother-fixed over their process noise");
  const std::vector<BlueTape>& blue = ctx.blue.get(ctx);
  const Variant& kf = variant(VariantId::kKfSequential);
  for (double factor : kSweepFactors) {
    std::vector<double> q, jerk;
    for (std::size_t a = 0; a < blue.size(); ++a) {
      q.push_back(factor * fits.rate_walk[a].value);
      jerk.push_back(factor * fits.jerk[a].single.value);
    }
    const VariantRun k = run_causal(ctx, kf, with_rate_walk(ctx.model, q), CausalOutputs::kRmsOnly);
    f.kf_sequential.push_back({factor, 100.0 * k.outcome.static_rms_dps / raw_static_rms_dps, 100.0 * k.outcome.dynamic_rms_dps / raw_dynamic_rms_dps});
    const GroundRms s = ground_rms(ctx, core::GroundMethod::kSmootherFixed, blue, jerk);
    f.smoother_fixed.push_back({factor, 100.0 * s.static_dps / raw_static_rms_dps, 100.0 * s.dynamic_dps / raw_dynamic_rms_dps});
  }
  return f;
}

}  // namespace gyrofuse::reports::detail
