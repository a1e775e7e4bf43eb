#pragma once
// What the analysis of one capture found, before any of it is drawn or written: the model, the
// error references, one outcome per fusion variant, the paper's Tables 1 and 2 for this data,
// the on-board comparison, the link summary and the metrics. Figures, summary.json and
// index.html are three views of one ReportData (docs/reports.md).
#include <array>
#include <cmath>
#include <cstdint>
#include <map>
#include <optional>
#include <stdexcept>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "gyrofuse/core/calibration.hpp"
#include "gyrofuse/core/fusion.hpp"
#include "gyrofuse/core/board.hpp"
#include "gyrofuse/core/identify.hpp"
#include "gyrofuse/core/model.hpp"
#include "gyrofuse/core/smoother.hpp"
#include "gyrofuse/reports/spec.hpp"
#include "gyrofuse/reports/statistics.hpp"
#include "gyrofuse/link/capture.hpp"
#include "gyrofuse/link/decoder.hpp"

namespace gyrofuse::reports {

/// The fusion variants a report runs, in the order of Table 1.
enum class VariantId : std::uint8_t {
  kMean,
  kBlue,
  kKfSequential,  ///< the reference fusion
  kKfBatch,
  kKfDynamic,
  kKfSequentialSteady,
  kKfDynamicSteady,
  kKfSequentialFitted,  ///< kf-sequential with q_rate fitted to the capture (--fit-rate-model)
  kSmootherFixed,       ///< the ground smoother with one fitted jerk PSD
  kSmoother,            ///< the ground reference: the adaptive smoother
};

/// How a variant fuses: causally, as a board could, or on the ground with the whole capture.
enum class VariantKind : std::uint8_t { kCausal, kCausalFitted, kGround };

struct Variant {
  VariantId id;
  core::Method method;
  bool steady;
  std::string_view name;        ///< in summary.json "methods" and Table 2 "source"
  std::string_view complexity;  ///< multiply-adds per step for N gyros, n = N + 1 states
  VariantKind kind = VariantKind::kCausal;
  core::GroundMethod ground = core::GroundMethod::kSmoother;  ///< kGround only
  /// Table 2 (and so the Allan figure) needs its full-rate output series.
  [[nodiscard]] bool in_table2() const { return kind == VariantKind::kCausal && !steady && method != core::Method::kKfBatch; }
  /// A model may not support it (no steady state, too few gyros): the report says why and goes on.
  [[nodiscard]] bool optional() const { return steady || method == core::Method::kKfDynamic; }
};

[[nodiscard]] std::span<const Variant> report_variants();
[[nodiscard]] const Variant& variant(VariantId id);

/// What the link delivered, for the report's header (captures only).
struct LinkHealth {
  link::LinkStats stats;
  link::LinkTimeline timeline;
  int unplugs = 0;
  std::uint64_t link_events = 0;
  std::string start_utc;
  /// CRC failures per frame that reached the CRC check.
  [[nodiscard]] double crc_failure_rate() const {
    const double tried = static_cast<double>(stats.frames_good + stats.frames_rejected_crc);
    return tried > 0 ? static_cast<double>(stats.frames_rejected_crc) / tried : 0.0;
  }
};

/// The board's identity and on-board fusion, from its housekeeping.
struct BoardInfo {
  std::string serial, firmware, gyro_part;
  bool float32 = true;        ///< the on-board filter runs in float32
  core::FuserOptions fusion;  ///< the method it announces; the on-board check reruns it
  /// The model it announces and fuses with: its noise terms, the mounting of the frame it fuses
  /// in, and its thermal compensation (housekeeping v3; empty: none).
  core::BoardModel model;
};

struct InputSummary {
  std::string path, sha256;
  std::size_t samples = 0, slots = 0, samples_off_grid = 0;
  int gyros = 0, axes = 0;
  double t0_s = 0.0, dt_s = 0.0, max_gap_s = 0.0;
  /// Of the time stamps as they arrived, when the input kept them (a CSV): mean, 1-sigma and
  /// largest interval in s, and intervals over 1.5 periods.
  double interval_mean_s = NAN, interval_std_s = NAN, interval_max_s = NAN;
  std::size_t interval_gaps = 0;
  /// --from/--to: the window reported, s from the input's start; to is infinite for "up to
  /// now"; NaN: the whole input.
  double window_from_s = NAN, window_to_s = NAN;
  [[nodiscard]] double duration_s() const { return static_cast<double>(slots) * dt_s; }
};

/// One row of Table 1: a variant over every slot of every axis.
struct MethodOutcome {
  VariantId id{};
  bool ran = false;
  std::string not_run;  ///< why an optional variant did not run
  double ns_per_step = NAN;
  double static_rms_dps = NAN, dynamic_rms_dps = NAN;
};

/// Where a Table 2 row comes from.
enum class RowSource : std::uint8_t { kGyro, kVariant, kOnboard };

/// One row of Table 2 (one axis): the static error of a gyro, a variant or the board's output.
struct Table2Row {
  RowSource kind = RowSource::kGyro;
  int gyro = 0;       ///< kGyro: 0-based
  VariantId variant{};  ///< kVariant
  std::string source;   ///< "gyro 3", "blue", "on-board (1 Hz)"
  ErrorStats stats;
  /// Against the median single gyro of the axis, x (NaN where either side is missing).
  double precision_gain = NAN, bias_instability_gain = NAN, arw_gain = NAN;
};

/// The board's fused output against the reference rerun of the method it announces.
struct OnboardComparison {
  std::string reference;  ///< "kf-sequential, float32 as the board"
  std::string note;       ///< set when the rerun was impossible (then no residuals)
  std::size_t samples = 0;
  double rms_dps = NAN, max_dps = NAN, p99_dps = NAN;  ///< of |residual| over every axis
  /// Link losses, after each of which the outputs are left out until the filters agree again:
  /// the firmware filtered samples the reference never received.
  std::size_t losses = 0;
  double time_left_out_s = 0.0;
  std::vector<double> residual_t_s, residual_x_dps;    ///< axis x, for the figure (TimedEnvelope)
};

/// Decimated traces of axis x for the time-series and histogram figures.
struct Traces {
  std::vector<double> t_s;
  std::vector<std::vector<double>> raw_dps;  ///< per gyro
  std::vector<double> mean_dps, reference_dps, truth_dps;
  std::vector<double> onboard_t_s, onboard_dps;  ///< TimedEnvelope of the board's outputs
  std::vector<double> reference_static_error_dps;  ///< static slots (at most 2^18, evenly spread), for the histogram
};

struct Theory {
  double rho_white_estimated = 0.0;
  double blue_bound_ratio = NAN;       ///< sqrt(N / (1 + (N - 1) rho)), x
  double median_gyro_sigma_dps = NAN;  ///< axis x
  /// Per axis, the model's BLUE 1-sigma, sqrt(w^T R w) = 1 / sqrt(1^T R^-1 1): the best any
  /// static combination of the gyros reaches at the sample rate.
  std::vector<double> blue_bound_dps;
  /// The 1-sigma of the BLUE's 1 s means per axis, from the model's lag covariances: the ARW's
  /// level, which for coloured noise is not blue_bound_dps / sqrt(samples per second).
  std::vector<double> blue_bound_1s_mean_dps;
};

/// The rate models fitted to this capture, per axis (docs/fusion.md, "The ground reference").
struct RateModelFits {
  std::vector<core::GroundFit> jerk;             ///< smoother and smoother-fixed
  std::vector<core::ProcessNoiseFit> rate_walk;  ///< kf-sequential fitted: q_rate per step
};

/// The noise-lag frontier: static against dynamic error (% of raw) for the causal filter and
/// the single-model smoother swept over their process noise (x the fitted value).
struct Frontier {
  struct Point {
    double factor = 1.0;  ///< process noise over the fitted value
    double static_pct = NAN, dynamic_pct = NAN;
  };
  std::vector<Point> kf_sequential, smoother_fixed;
  std::string note;  ///< set when the sweep was not run, and why
};

/// The capture's temperatures and what compensating them did (docs/thermal.md).
struct ThermalSection {
  core::ThermalFit fit;             ///< on the rests of the uncompensated readings
  std::string compensation_source;  ///< whose model the grid subtracts
  std::vector<double> t_s;          ///< decimated times of the traces below
  std::vector<std::vector<double>> temp_c;  ///< per gyro, the readings at t_s
  /// Axis x, the BLUE of the array before and after compensation, as window means at t_s.
  std::vector<double> fused_before_dps, fused_after_dps;
  core::AllanCurve adev_before, adev_after;  ///< of the full-rate BLUE of axis x
  /// The largest RMS, over gyro axes, of the compensated rest-window averages about their mean.
  double compensated_residual_dps = NAN;
};

/// The gyros' rate transfer (docs/calibration.md): the rate-table fit to this capture's truth,
/// or the calibration the model carries.
struct CalibrationSection {
  core::ArrayCalibration fit;  ///< no gyros when neither was there (then `note` says why)
  std::string source;          ///< where `fit` comes from
  std::string note;            ///< why the capture's truth was not fitted, if it was tried
  /// The gyros' disagreement in motion (docs/calibration.md): the RMS, over the slots where the
  /// array turns faster than 1 deg/s and the board axes, of each gyro's reading less the mean of
  /// the others (their constant offset removed), read through the nominal mounting (the signed
  /// permutation nearest each of the model's) and through the model's own; NaN without motion.
  /// The same at rest is the noise floor: the gyros' white noise against each other.
  double disagreement_nominal_dps = NAN, disagreement_calibrated_dps = NAN, disagreement_at_rest_dps = NAN;
  [[nodiscard]] bool has_fit() const { return !fit.gyro.empty(); }
};

/// What the errors are measured against, for people.
[[nodiscard]] inline std::string error_reference_text(const std::vector<ErrorReference>& refs, bool has_truth, double dt_s) {
  if (has_truth) return "the truth";
  std::string text = "the static segments of the capture, each at its own constant rate (";
  const char* axes = "xyz";
  for (std::size_t a = 0; a < refs.size(); ++a)
    text += (a ? "; " : "") + std::string(1, axes[a]) + ": " + std::to_string(refs[a].segments) + " segment(s), " +
            std::to_string(static_cast<long long>(std::llround(static_cast<double>(refs[a].static_slots()) * dt_s))) + " s used";
  return text + ")";
}

struct ReportData {
  InputSummary input;
  core::BoardModel model;
  std::string model_source;
  bool has_truth = false;
  std::string truth_source;  ///< "--truth FILE", or the capture's own truth.csv
  bool has_onboard_stream = false;
  std::vector<ErrorReference> references;  ///< per axis
  /// Each gyro's axes against gyro 1's, in the board frame of the model's mounting (empty for
  /// one gyro or one axis): a check other than +x+y+z is a chip mounted otherwise than the
  /// model says.
  std::vector<core::MountingCheck> mounting_checks;
  double static_s = 0.0;  ///< static seconds the statistics use: the axis with the fewest
  double raw_static_rms_dps = NAN, raw_dynamic_rms_dps = NAN;
  std::vector<MethodOutcome> methods;       ///< one per report_variants(), in order
  RateModelFits rate_fits;
  Frontier frontier;
  std::vector<std::vector<Table2Row>> table2;  ///< per axis: gyros, Table 2 variants, on-board
  Theory theory;
  std::optional<OnboardComparison> onboard;
  Traces traces;
  std::optional<LinkHealth> link;
  std::optional<BoardInfo> board;
  std::optional<ThermalSection> thermal;
  std::optional<CalibrationSection> calibration;
  std::map<std::string, double> metrics;  ///< by registry id; only the metrics that apply
  std::optional<Spec> spec;
  std::optional<Verdict> verdict;
  std::string tool_version;

  [[nodiscard]] const MethodOutcome& method(VariantId id) const {
    for (const MethodOutcome& m : methods)
      if (m.id == id) return m;
    throw std::logic_error("ReportData: no outcome for a variant");
  }
  /// The row of a variant on an axis; nullptr when it did not run.
  [[nodiscard]] const Table2Row* row(int axis, VariantId id) const {
    for (const Table2Row& r : table2.at(static_cast<std::size_t>(axis)))
      if (r.kind == RowSource::kVariant && r.variant == id) return &r;
    return nullptr;
  }
};

/// The method with the lowest worst-class error, max(static, dynamic) as % of raw (static alone
/// when the capture has no dynamic slots): the best ground reference for this capture.
struct BestReference {
  VariantId id{};
  double worst_pct_of_raw = NAN;
};
[[nodiscard]] std::optional<BestReference> best_ground_reference(const ReportData& d);

}  // namespace gyrofuse::reports
