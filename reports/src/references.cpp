// The model a report fuses with and the references its errors are measured against.
#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <limits>

#include "analysis.hpp"
#include "gyrofuse/core/tasks.hpp"
#include "gyrofuse/core/identify.hpp"
#include "gyrofuse/core/segments.hpp"
#include "gyrofuse/pipeline/disk_tape.hpp"
#include "gyrofuse/base/error.hpp"

namespace gyrofuse::reports::detail {

namespace {

constexpr double kNan = std::numeric_limits<double>::quiet_NaN();
constexpr double kSettleS = 10.0;  ///< filters settle; the truth must hold this long to count as static

core::IdentifiedModel identified_model(const ReportRequest& rq) {
  try {
    core::IdentifyOptions options;
    options.tapes = pipeline::bounded_tapes<double>(rq.memory_steps);
    return core::identify_model(rq.samples.static_samples(), rq.samples.dt_s(), options);
  } catch (const Error& e) {
    throw_bad_input(
        fmt::format("{}: no model was given and identifying one failed: {} (pass --model)", rq.input.string(), e.what()));
  }
}

/// ", the bias drift of gyros 1, 3 an upper bound (...)" where identify could only bound it.
std::string bounded_note(const std::array<core::IdentifiedModel::Uncertainty, core::kBoardAxes>& axes) {
  std::string gyros;
  for (size_t i = 0; i < axes[0].q_bias_is_upper_bound.size(); ++i)
    if (std::any_of(axes.begin(), axes.end(), [i](const auto& u) { return u.q_bias_is_upper_bound[i]; }))
      gyros += (gyros.empty() ? "" : ", ") + std::to_string(i + 1);
  if (gyros.empty()) return "";
  return "; the bias drift of gyro(s) " + gyros + " is an upper bound: the capture is too short for the Allan deviation to flatten";
}

std::vector<ErrorReference> truth_references(const ReportRequest& rq) {
  const pipeline::SampleGrid& g = rq.samples;
  const TruthTable& truth = *rq.truth;
  if (truth.t_s.size() != g.samples())
    throw_bad_input(fmt::format("truth: {} rows, but {} has {} samples", truth.t_s.size(), rq.input.string(), g.samples()));
  std::vector<ErrorReference> ref(static_cast<std::size_t>(g.axes()));
  for (auto& r : ref) r.truth_dps.assign(g.slots(), kNan);
  std::size_t row = 0;
  for (std::size_t k = 0; k < g.slots(); ++k) {
    if (!g.present(k)) continue;
    if (std::abs(truth.t_s[row] - g.time_s(k)) > 0.25 * g.dt_s())
      throw_bad_input(fmt::format("truth: row {} has t_s = {}, but sample {} of {} is at {}", row + 2, truth.t_s[row], row + 1,
                                      rq.input.string(), g.time_s(k)));
    for (std::size_t a = 0; a < ref.size(); ++a) ref[a].truth_dps[k] = truth.rate_dps[row * 3 + a];
    ++row;
  }
  return ref;
}

/// The array's mean rate of one axis per slot, NaN in the gaps, computed as it is read.
class ArrayMean final : public core::StepReader<double> {
 public:
  ArrayMean(const pipeline::SampleGrid& g, int axis) : g_(g), axis_(axis) {}
  [[nodiscard]] std::size_t size() const override { return g_.slots(); }
  void read(std::size_t first, std::span<double> out) const override {
    const auto n = static_cast<std::size_t>(g_.gyros());
    readings_.resize(out.size() * n);
    g_.read_rows(first, out.size(), axis_, readings_.data());
    for (std::size_t j = 0; j < out.size(); ++j) {
      out[j] = kNan;
      if (!g_.present(first + j)) continue;
      long double sum = 0.0L;
      for (std::size_t i = 0; i < n; ++i) sum += readings_[j * n + i];
      out[j] = static_cast<double>(sum / static_cast<long double>(n));
    }
  }

 private:
  const pipeline::SampleGrid& g_;
  int axis_;
  mutable std::vector<double> readings_;
};

/// Without a truth: the static segments of an axis (core::find_static_segments on the array's
/// mean rate), each with its own constant rate, so that a multi-position test or a capture
/// with a turntable programme is measured where the board rests and not across its motion.
ErrorReference segment_reference(const pipeline::SampleGrid& g, int axis) {
  ErrorReference r;
  r.from_segments = true;
  const auto segments = core::find_static_segments(ArrayMean(g, axis), g.dt_s());
  std::vector<PiecewiseRate::Run> runs;
  for (const core::StaticSegment& s : segments) runs.push_back({s.first, s.last, s.rate_dps});
  r.segment_dps = PiecewiseRate(g.slots(), runs);
  r.segments = segments.size();
  return r;
}

}  // namespace

ReportModel report_model(const ReportRequest& rq, const Progress& progress) {
  const pipeline::SampleGrid& g = rq.samples;
  ReportModel out;
  out.source = rq.model_source;
  if (rq.model) {
    out.model = *rq.model;
  } else {
    progress("identify", "no model given: identifying it from the data");
    core::IdentifiedModel id = identified_model(rq);
    out.model = id.model;
    out.source = fmt::format("identified from this capture's {} static segments, {:.0f} s (gyrofuse identify){}", id.segments.size(), id.static_s,
                             bounded_note(id.uncertainty));
    out.mounting_checks = std::move(id.mounting_checks);
  }
  const core::BoardModel& model = out.model;
  if (model.gyro_count() != g.gyros())
    throw_bad_input(fmt::format("model ({}): {} gyros, the data has {}", out.source, model.gyro_count(), g.gyros()));
  if (std::abs(g.dt_s() - model.dt_s()) > 0.01 * model.dt_s())
    throw_bad_input(fmt::format("{}: sample period {} s differs from the model's dt_s = {} s", rq.input.string(), g.dt_s(),
                                    model.dt_s()));
  return out;
}

std::vector<ErrorReference> error_references(const ReportRequest& rq, double model_dt_s, const std::function<void()>& alongside) {
  const pipeline::SampleGrid& g = rq.samples;
  std::vector<ErrorReference> ref = rq.truth ? truth_references(rq) : std::vector<ErrorReference>(static_cast<std::size_t>(g.axes()));
  const auto settle = static_cast<std::size_t>(std::ceil(kSettleS / model_dt_s));
  std::vector<std::function<void()>> tasks;
  if (alongside) tasks.push_back(alongside);
  for (std::size_t a = 0; a < ref.size(); ++a)
    tasks.emplace_back([&, a] {
      if (!rq.truth) ref[a] = segment_reference(g, static_cast<int>(a));
      classify_slots(ref[a], g.slots(), settle);
    });
  core::detail::run_tasks(tasks, 2);
  return ref;
}

}  // namespace gyrofuse::reports::detail
