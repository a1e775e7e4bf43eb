#pragma once
// The steps of analyse(), one job per function (private to reports/).
#include <functional>
#include <memory>
#include <mutex>
#include <optional>
#include <span>
#include <string>
#include <vector>

#include "gyrofuse/reports/report.hpp"

namespace gyrofuse::reports::detail {

/// Serialises the progress notes of the two analysis lanes.
class Progress {
 public:
  explicit Progress(const ProgressFn& fn) : fn_(fn) {}
  void operator()(std::string_view stage, std::string_view note) const {
    const std::lock_guard lock(mutex_);
    if (fn_) fn_(stage, note);
  }

 private:
  mutable std::mutex mutex_;
  const ProgressFn& fn_;
};

/// The model a report fuses with: the request's, or one identified from the data.
struct ReportModel {
  core::BoardModel model;
  std::string source;  ///< where it came from
  /// An identified model's mounting checks: identify checks the grid as the report would.
  std::optional<std::vector<core::MountingCheck>> mounting_checks;
};

/// The request's model, or one identified from the data; checked against the data's gyro
/// count and period.
[[nodiscard]] ReportModel report_model(const ReportRequest& rq, const Progress& progress);

/// Per axis: the truth aligned with the grid's slots, or the static segments of the array's
/// mean rate, with the slots classified for a filter that settles in 10 s. The axes are tasks
/// on the two cores, and `alongside` (another reader of the grid, or empty) one more.
[[nodiscard]] std::vector<ErrorReference> error_references(const ReportRequest& rq, double model_dt_s,
                                                           const std::function<void()>& alongside = {});

/// What the fusion lanes share; every member outlives both lanes.
/// The BLUE of one axis per slot of the grid, NaN where the slot is missing, in a disk
/// temporary, and the gyros' means.
struct BlueTape {
  std::unique_ptr<pipeline::DiskTape<double>> z_dps;
  std::vector<double> gyro_mean_dps;
};
struct FusionContext;
/// Each axis's BLUE, built once for the runs that read it (the ground rows, kf-sequential
/// fitted, the frontier): the first run to ask builds it, one that asks meanwhile waits.
class SharedBlue {
 public:
  [[nodiscard]] const std::vector<BlueTape>& get(const FusionContext& ctx);

 private:
  std::once_flag built_;
  std::vector<BlueTape> axes_;
};

struct FusionContext {
  const pipeline::SampleGrid& grid;
  const core::BoardModel& model;
  const std::string& model_source;
  std::span<const ErrorReference> refs;
  const Progress& progress;
  /// The input is a window that starts after the capture's start (--from): the firmware's
  /// filter ran on samples before it, which the reference never sees.
  bool starts_mid_stream = false;
  std::size_t memory_steps = pipeline::kIntegralMemorySteps;  ///< ReportRequest::memory_steps
  SharedBlue& blue;
};

/// One variant over the grid.
struct VariantRun {
  MethodOutcome outcome;
  std::vector<ErrorStats> table2;       ///< per axis, for Table 2 variants
  std::vector<double> trace_x_dps;      ///< Envelope of axis x: mean and the reference only
  std::vector<double> static_error_x_dps;  ///< the reference only: axis x's static slots, at most 2^18 evenly spread
  std::vector<core::GroundFit> ground_fits;            ///< ground variants, per axis
  std::vector<core::ProcessNoiseFit> rate_walk_fits;   ///< kf-sequential fitted, per axis
};
[[nodiscard]] VariantRun run_variant(const FusionContext& ctx, const Variant& v);
/// What a causal run keeps beyond its RMS errors: everything its variant shows, or nothing
/// (the frontier's sweep).
enum class CausalOutputs { kAll, kRmsOnly };
/// A causal variant with the given model (the context's, or one with fitted rate models).
[[nodiscard]] VariantRun run_causal(const FusionContext& ctx, const Variant& v, const core::BoardModel& model,
                                    CausalOutputs outputs = CausalOutputs::kAll);
/// smoother or smoother-fixed over every axis of the grid (ground_lanes.cpp).
[[nodiscard]] VariantRun run_ground(const FusionContext& ctx, const Variant& v, const core::GroundOptions& options = {});
/// kf-sequential with each axis's q_rate fitted by ML to the grid's BLUE.
[[nodiscard]] VariantRun run_fitted(const FusionContext& ctx, const Variant& v);
/// Static and dynamic RMS of kf-sequential and smoother-fixed over a sweep of their process
/// noise around the fitted values; a note instead when the capture has no dynamic slots or is
/// too long for the sweep.
[[nodiscard]] Frontier sweep_frontier(const FusionContext& ctx, const RateModelFits& fits, double raw_static_rms_dps,
                                      double raw_dynamic_rms_dps);

/// Each gyro on its own.
struct SingleGyros {
  std::vector<RmsSums> sums;                       ///< every gyro of every axis
  std::vector<std::vector<ErrorStats>> stats;      ///< [axis][gyro]
  std::vector<std::vector<double>> traces_x_dps;   ///< Envelope of axis x, per gyro
};
[[nodiscard]] SingleGyros single_gyros(const FusionContext& ctx);

/// The white-noise correlation rho (paper eq. 26-27), mean over the axes, from first
/// differences over the static slots.
[[nodiscard]] double white_noise_rho(const FusionContext& ctx);

/// The board's method rerun in its arithmetic, against its fused output; nullopt without an
/// on-board stream or without any finite residual.
[[nodiscard]] std::optional<OnboardComparison> compare_onboard(const FusionContext& ctx, const std::optional<BoardInfo>& board);

/// The on-board rows of Table 2, one per axis; empty with fewer than 3 board outputs.
[[nodiscard]] std::vector<Table2Row> onboard_rows(const pipeline::SampleGrid& grid, std::span<const ErrorReference> refs);

/// Fills every row's gains against the axis's median single gyro.
void add_gains(std::vector<Table2Row>& axis_rows, int gyros);

/// Fits the thermal model to the rests of the uncompensated readings when some gyro's
/// temperature spans core::ThermalFitOptions::min_range_c, and makes the grid compensate with
/// the model's thermal coefficients if it has them, else with the fit (thermal_report.cpp).
void prepare_thermal(ReportRequest& rq);
/// The thermal section of a request that prepare_thermal fitted; nullopt otherwise.
[[nodiscard]] std::optional<ThermalSection> thermal_section(const ReportRequest& rq, const core::BoardModel& model);

/// The rate-transfer fit to the truth when it rests and moves (the gyros' chip outputs, read back
/// through the model's mounting), else the model's own calibration; nullopt with neither
/// (calibration_report.cpp).
[[nodiscard]] std::optional<CalibrationSection> calibration_section(const ReportRequest& rq, const core::BoardModel& model,
                                                                    std::span<const ErrorReference> refs);



}  // namespace gyrofuse::reports::detail
