// analyse(): the model, the references, two lanes of fusion, Tables 1 and 2, the metrics and
// the verdict, all into one ReportData.
#include <fmt/format.h>

#include <algorithm>
#include <functional>
#include <limits>
#include <optional>
#include <vector>

#include "analysis.hpp"
#include "gyrofuse/core/fusion.hpp"
#include "gyrofuse/core/tasks.hpp"
#include "gyrofuse/reports/metrics.hpp"
#include "gyrofuse/reports/html.hpp"
#include "gyrofuse/base/error.hpp"

namespace gyrofuse::reports {

namespace {

constexpr double kNan = std::numeric_limits<double>::quiet_NaN();

constexpr Variant kVariants[] = {
    {VariantId::kMean, core::Method::kMean, false, "mean", "O(N)"},
    {VariantId::kBlue, core::Method::kBlue, false, "blue", "O(N)"},
    {VariantId::kKfSequential, core::Method::kKfSequential, false, "kf-sequential", "O(N n^2), scalar updates, no matrix inverse"},
    {VariantId::kKfBatch, core::Method::kKfBatch, false, "kf-batch", "O(n^3), LDLT of the N x N innovation covariance"},
    {VariantId::kKfDynamic, core::Method::kKfDynamic, false, "kf-dynamic", "O(N^3), N-1 scalar difference updates"},
    {VariantId::kKfSequentialSteady, core::Method::kKfSequential, true, "kf-sequential steady", "(N+1) N, constant gains"},
    {VariantId::kKfDynamicSteady, core::Method::kKfDynamic, true, "kf-dynamic steady", "O(N^2), constant gains"},
    {VariantId::kKfSequentialFitted, core::Method::kKfSequential, false, "kf-sequential fitted",
     "as kf-sequential, q_rate fitted by ML to this capture", VariantKind::kCausalFitted},
    {VariantId::kSmootherFixed, core::Method::kBlue, false, "smoother-fixed",
     "O(N) BLUE + 2-state RTS, one jerk PSD fitted by ML (ground only)", VariantKind::kGround, core::GroundMethod::kSmootherFixed},
    {VariantId::kSmoother, core::Method::kBlue, false, "smoother",
     "O(N) BLUE + 5 passes of a 2-state RTS, jerk noise refitted per step (ground only)", VariantKind::kGround,
     core::GroundMethod::kSmoother},
};

double value_or_nan(const std::optional<core::SlopeReading>& r) { return r ? r->value : kNan; }

InputSummary input_summary(const ReportRequest& rq) {
  const pipeline::SampleGrid& g = rq.samples;
  InputSummary in;
  in.path = rq.input.string();
  in.sha256 = input_sha256(rq.input);
  in.samples = g.samples();
  in.slots = g.slots();
  in.samples_off_grid = g.samples_off_grid();
  in.gyros = g.gyros();
  in.axes = g.axes();
  in.t0_s = g.t0_s();
  in.dt_s = g.dt_s();
  in.max_gap_s = g.max_gap_s();
  if (rq.window) {
    in.window_from_s = rq.window->from_s;
    in.window_to_s = rq.window->to_s;
  }
  if (rq.clock) {
    in.interval_mean_s = rq.clock->mean_s;
    in.interval_std_s = rq.clock->std_s;
    in.interval_max_s = rq.clock->max_s;
    in.interval_gaps = rq.clock->gaps;
  }
  return in;
}

/// What the fusion work returns: the single gyros, rho, one run per variant (in kVariants
/// order) and the on-board comparison.
struct FusionRuns {
  detail::SingleGyros gyros;
  double rho = 0.0;
  std::vector<detail::VariantRun> runs;
  std::optional<OnboardComparison> onboard;
};

/// The fusion work as tasks for the two cores, taken longest first so that both end together
/// (a day's times in s, two at a time: smoother 12, kf-batch 10, single gyros 8, kf-sequential
/// 5, the on-board comparison, kf-dynamic, kf-sequential fitted and smoother-fixed 4, blue 3,
/// mean 2, rho 1, the steady variants under 1). Two at a time, so memory holds two runs' series.
FusionRuns run_fusion(const detail::FusionContext& ctx, const std::optional<BoardInfo>& board) {
  FusionRuns out;
  out.runs.resize(std::size(kVariants));
  std::vector<std::function<void()>> tasks;
  const auto run = [&](VariantId id) {
    tasks.emplace_back([&out, &ctx, id] { out.runs[static_cast<std::size_t>(id)] = detail::run_variant(ctx, variant(id)); });
  };
  run(VariantId::kSmoother);
  run(VariantId::kKfBatch);
  tasks.emplace_back([&] { out.gyros = detail::single_gyros(ctx); });
  run(VariantId::kKfSequential);
  tasks.emplace_back([&] { out.onboard = detail::compare_onboard(ctx, board); });
  run(VariantId::kKfDynamic);
  run(VariantId::kKfSequentialFitted);
  run(VariantId::kSmootherFixed);
  run(VariantId::kBlue);
  run(VariantId::kMean);
  tasks.emplace_back([&] { out.rho = detail::white_noise_rho(ctx); });
  run(VariantId::kKfDynamicSteady);
  run(VariantId::kKfSequentialSteady);
  core::detail::run_tasks(tasks, 2);
  return out;
}

/// Table 1 in variant order, Table 2 rows of the variants after the gyros', and the traces.
void collect_runs(ReportData& d, std::vector<detail::VariantRun> runs) {
  std::sort(runs.begin(), runs.end(), [](const auto& a, const auto& b) { return a.outcome.id < b.outcome.id; });
  for (detail::VariantRun& run : runs) {
    const Variant& v = variant(run.outcome.id);
    for (std::size_t a = 0; a < run.table2.size(); ++a) {
      Table2Row row;
      row.kind = RowSource::kVariant;
      row.variant = v.id;
      row.source = std::string(v.name);
      row.stats = std::move(run.table2[a]);
      d.table2[a].push_back(std::move(row));
    }
    if (v.id == VariantId::kMean) d.traces.mean_dps = std::move(run.trace_x_dps);
    if (v.id == VariantId::kKfSequential) {
      d.traces.reference_dps = std::move(run.trace_x_dps);
      d.traces.reference_static_error_dps = std::move(run.static_error_x_dps);
    }
    if (v.id == VariantId::kSmoother) d.rate_fits.jerk = std::move(run.ground_fits);
    if (v.id == VariantId::kKfSequentialFitted) d.rate_fits.rate_walk = std::move(run.rate_walk_fits);
    d.methods.push_back(std::move(run.outcome));
  }
}

void add_single_gyros(ReportData& d, detail::SingleGyros gyros) {
  d.raw_static_rms_dps = pooled_rms(gyros.sums, kStatic);
  d.raw_dynamic_rms_dps = pooled_rms(gyros.sums, kDynamic);
  d.traces.raw_dps = std::move(gyros.traces_x_dps);
  for (std::size_t a = 0; a < gyros.stats.size(); ++a)
    for (std::size_t i = 0; i < gyros.stats[a].size(); ++i) {
      Table2Row row;
      row.gyro = static_cast<int>(i);
      row.source = fmt::format("gyro {}", i + 1);
      row.stats = std::move(gyros.stats[a][i]);
      d.table2[a].push_back(std::move(row));
    }
}

void add_traces(ReportData& d, const pipeline::SampleGrid& g) {
  d.traces.t_s = Envelope::times(g.slots(), g.t0_s(), g.dt_s());
  if (d.has_truth) {
    Envelope env(g.slots());
    for (std::size_t k = 0; k < g.slots(); ++k) env.add(d.references[0].at(k));
    d.traces.truth_dps = env.finish();
  }
  TimedEnvelope board(g.onboard().size());
  for (const pipeline::OnboardOutput& o : g.onboard())
    if (std::isfinite(o.rate_dps[0])) board.add(g.time_s(o.slot), o.rate_dps[0]);
  TimedEnvelope::Trace trace = board.finish();
  d.traces.onboard_t_s = std::move(trace.t_s);
  d.traces.onboard_dps = std::move(trace.v);
}

Theory theory_of(const ReportData& d) {
  Theory t;
  t.rho_white_estimated = d.theory.rho_white_estimated;
  const int n = d.input.gyros;
  std::vector<double> sigma;
  for (int i = 0; i < n; ++i) sigma.push_back(d.table2[0][static_cast<std::size_t>(i)].stats.sigma_dps);
  t.median_gyro_sigma_dps = median_finite(sigma);
  t.blue_bound_ratio = std::sqrt(static_cast<double>(n) / (1.0 + (n - 1) * t.rho_white_estimated));
  for (int a = 0; a < d.input.axes; ++a) {
    const core::ArrayModel& m = d.model.axis[static_cast<std::size_t>(a)];
    t.blue_bound_dps.push_back(core::blue_sigma_dps(m));
    const long per_second = std::max(1L, std::lround(1.0 / m.dt_s));
    const Eigen::VectorXd w = core::FuserFactory(m, {core::Method::kBlue, false}).blue_weights();
    t.blue_bound_1s_mean_dps.push_back(std::sqrt(core::window_mean_variance(m, w, per_second)));
  }
  return t;
}

}  // namespace

std::span<const Variant> report_variants() { return kVariants; }

std::optional<BestReference> best_ground_reference(const ReportData& d) {
  std::optional<BestReference> best;
  for (const MethodOutcome& o : d.methods) {
    if (!o.ran) continue;
    const double st = 100.0 * o.static_rms_dps / d.raw_static_rms_dps, dy = 100.0 * o.dynamic_rms_dps / d.raw_dynamic_rms_dps;
    const double worst = std::isfinite(dy) ? std::max(st, dy) : st;
    if (std::isfinite(worst) && (!best || worst < best->worst_pct_of_raw)) best = BestReference{o.id, worst};
  }
  return best;
}

ClockStats clock_stats(std::span<const double> t_s) {
  ClockStats c;
  if (t_s.size() < 2) return c;
  c.intervals = t_s.size() - 1;
  const double period = median_period_s(t_s);
  double sum = 0.0, ss = 0.0, max = 0.0;
  for (std::size_t k = 1; k < t_s.size(); ++k) {
    const double d = t_s[k] - t_s[k - 1];
    sum += d;
    max = std::max(max, d);
    c.gaps += d > 1.5 * period ? 1 : 0;
  }
  c.mean_s = sum / static_cast<double>(c.intervals);
  for (std::size_t k = 1; k < t_s.size(); ++k) ss += (t_s[k] - t_s[k - 1] - c.mean_s) * (t_s[k] - t_s[k - 1] - c.mean_s);
  c.std_s = c.intervals > 1 ? std::sqrt(ss / static_cast<double>(c.intervals - 1)) : 0.0;
  c.max_s = max;
  return c;
}

const Variant& variant(VariantId id) { return kVariants[static_cast<std::size_t>(id)]; }

namespace detail {

std::vector<Table2Row> onboard_rows(const pipeline::SampleGrid& g, std::span<const ErrorReference> refs) {
  // The board's fused output comes once per frame (each frame's last sample), so its bias and
  // 1-sigma are those of that series against the same reference. No Allan terms: samples once
  // per frame of a filtered output alias its noise, and their curve would not compare with the
  // full-rate curves of the other rows.
  const std::vector<pipeline::OnboardOutput>& board = g.onboard();
  if (!g.has_onboard() || board.size() < 3) return {};
  std::vector<std::size_t> steps;
  for (std::size_t j = 1; j < board.size(); ++j) steps.push_back(board[j].slot - board[j - 1].slot);
  std::nth_element(steps.begin(), steps.begin() + static_cast<std::ptrdiff_t>(steps.size() / 2), steps.end());
  const std::size_t every = std::max<std::size_t>(1, steps[steps.size() / 2]);  // slots per frame
  const std::size_t first = board.front().slot, count = (board.back().slot - first) / every + 1;
  const double frame_s = static_cast<double>(every) * g.dt_s();
  std::vector<Table2Row> rows;
  for (std::size_t a = 0; a < refs.size(); ++a) {
    const ErrorReference& r = refs[a];
    ErrorReference at_frames;
    at_frames.constant_dps = r.constant_dps;
    std::vector<std::uint8_t> frame_cls(count, kUnused);
    if (r.varies()) at_frames.truth_dps.assign(count, kNan);
    std::vector<double> series(count, kNan);
    for (const pipeline::OnboardOutput& o : board) {
      if ((o.slot - first) % every != 0) continue;  // off the frame rhythm (a shorter frame)
      const std::size_t j = (o.slot - first) / every;
      series[j] = o.rate_dps[a];
      frame_cls[j] = r.cls[o.slot];
      if (r.varies()) at_frames.truth_dps[j] = r.at(o.slot);
    }
    at_frames.cls = SlotClasses(frame_cls);
    Table2Row row;
    row.kind = RowSource::kOnboard;
    row.source = fmt::format("on-board ({:g} Hz)", 1.0 / frame_s);
    row.stats = error_stats(std::move(series), at_frames, frame_s, Deviations::kNone);
    rows.push_back(std::move(row));
  }
  return rows;
}

void add_gains(std::vector<Table2Row>& rows, int gyros) {
  std::vector<double> bi, arw, sigma;
  for (int i = 0; i < gyros; ++i) {
    const ErrorStats& s = rows[static_cast<std::size_t>(i)].stats;
    bi.push_back(value_or_nan(s.noise.bias_instability_deg_per_h));
    arw.push_back(value_or_nan(s.noise.arw_deg_per_sqrt_h));
    sigma.push_back(s.sigma_dps);
  }
  const double m_bi = median_finite(bi), m_arw = median_finite(arw), m_sigma = median_finite(sigma);
  for (Table2Row& r : rows) {
    r.precision_gain = m_sigma / r.stats.sigma_dps;
    r.bias_instability_gain = m_bi / value_or_nan(r.stats.noise.bias_instability_deg_per_h);
    r.arw_gain = m_arw / value_or_nan(r.stats.noise.arw_deg_per_sqrt_h);
  }
}

}  // namespace detail

ReportData analyse(const ReportRequest& rq) {
  const detail::Progress progress(rq.progress);
  const pipeline::SampleGrid& g = rq.samples;
  if (g.samples() < 10) throw_bad_input(fmt::format("{}: {} samples are too few for a report", rq.input.string(), g.samples()));
  ReportData d;
  detail::ReportModel model = detail::report_model(rq, progress);
  d.model = std::move(model.model);
  d.model_source = std::move(model.source);
  if (model.mounting_checks) {  // identify checked the mounting as the report would
    d.mounting_checks = std::move(*model.mounting_checks);
    d.references = detail::error_references(rq, d.model.dt_s());
  } else {
    d.references = detail::error_references(rq, d.model.dt_s(), [&] { d.mounting_checks = core::check_mounting(g.static_samples()); });
  }
  d.input = input_summary(rq);
  d.static_s = INFINITY;
  for (const ErrorReference& r : d.references) d.static_s = std::min(d.static_s, static_cast<double>(r.static_slots()) * g.dt_s());
  d.has_truth = rq.truth.has_value();
  d.truth_source = rq.truth_source;
  d.has_onboard_stream = g.has_onboard();

  detail::SharedBlue blue;
  const detail::FusionContext ctx{g,        d.model, d.model_source, d.references, progress, rq.window && rq.window->from_s > 0.0,
                                  rq.memory_steps, blue};
  FusionRuns fusion = run_fusion(ctx, rq.board);

  d.table2.resize(static_cast<std::size_t>(g.axes()));
  add_single_gyros(d, std::move(fusion.gyros));
  d.theory.rho_white_estimated = fusion.rho;
  std::vector<detail::VariantRun> runs = std::move(fusion.runs);
  collect_runs(d, std::move(runs));
  d.frontier = detail::sweep_frontier(ctx, d.rate_fits, d.raw_static_rms_dps, d.raw_dynamic_rms_dps);
  std::vector<Table2Row> board_rows = detail::onboard_rows(g, d.references);
  for (std::size_t ax = 0; ax < board_rows.size(); ++ax) d.table2[ax].push_back(std::move(board_rows[ax]));
  for (auto& rows : d.table2) detail::add_gains(rows, g.gyros());
  d.onboard = std::move(fusion.onboard);
  d.theory = theory_of(d);
  add_traces(d, g);
  d.thermal = detail::thermal_section(rq, d.model);
  d.calibration = detail::calibration_section(rq, d.model, d.references);
  // Copied after the fusion, when the grid's series are gone: a day's link timeline is MBs.
  d.link = rq.link;
  d.board = rq.board;
  d.spec = rq.spec;
  d.tool_version = rq.tool_version;
  d.metrics = measure_metrics(d);
  if (rq.spec) d.verdict = evaluate(*rq.spec, d.metrics, {d.static_s, rq.skip_out_of_reach});
  return d;
}

}  // namespace gyrofuse::reports
