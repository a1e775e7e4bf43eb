#pragma once
// The reference report of one capture: every method reprocessed, noise statistics, figures,
// index.html and summary.json (docs/reports.md). analyse() computes a ReportData; figures,
// summary.json and index.html are its three views; write_report() does all of it.
#include <filesystem>
#include <functional>
#include <nlohmann/json.hpp>
#include <optional>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "gyrofuse/core/board.hpp"
#include "gyrofuse/core/model.hpp"
#include "gyrofuse/reports/report_data.hpp"
#include "gyrofuse/reports/spec.hpp"
#include "gyrofuse/formats/csv.hpp"
#include "gyrofuse/formats/kalibr.hpp"
#include "gyrofuse/pipeline/disk_tape.hpp"
#include "gyrofuse/pipeline/sample_grid.hpp"

namespace gyrofuse::reports {

/// Called at each stage ("identify", "fuse", "statistics", "render", "write") with a short
/// note; from one thread at a time.
using ProgressFn = std::function<void(std::string_view stage, std::string_view note)>;

/// The sample clock as it arrived: intervals between successive time stamps, in s. A jittered
/// clock is fused on the median period; these say how far it strays.
struct ClockStats {
  double mean_s = NAN, std_s = NAN, max_s = NAN;
  std::size_t intervals = 0;
  std::size_t gaps = 0;  ///< intervals over 1.5 median periods
};
[[nodiscard]] ClockStats clock_stats(std::span<const double> t_s);

struct ReportRequest {
  std::filesystem::path input;          ///< hashed into summary.json
  std::optional<link::CaptureWindow> window;  ///< --from/--to: the stretch reported
  pipeline::SampleGrid samples;
  std::optional<TruthTable> truth;  ///< one row per sample that arrived, in order
  std::string truth_source;             ///< the truth's file, and how it was found
  std::optional<ClockStats> clock;      ///< for inputs whose time stamps are kept (CSV)
  std::optional<core::BoardModel> model;
  std::string model_source;             ///< "housekeeping", "--model FILE" ...; identified when no model
  /// The `calibration` key of the model file, when it has one (docs/calibration.md).
  std::optional<core::ArrayCalibration> model_calibration;
  std::optional<LinkHealth> link;
  std::optional<BoardInfo> board;
  /// The thermal fit to the rests of the uncompensated readings, when the temperatures span
  /// enough to fit (docs/thermal.md); the grid then compensates with `thermal_source`'s model.
  std::optional<core::ThermalFit> thermal_fit;
  std::string thermal_source;
  std::optional<Spec> spec;  ///< limits for the verdict
  /// Limits out of reach of this capture's static seconds are listed as not checked instead of
  /// failing (the demo; EvaluationContext).
  bool skip_out_of_reach = false;
  std::filesystem::path out_dir;
  int render_scale = 1;  ///< 2: figures at 3200 x 1800 for high-density screens and print
  std::string tool_version;
  ProgressFn progress;
  /// The Allan deviations' integrals of series longer than this many steps go to disk
  /// temporaries; shorter ones stay in memory (pipeline::bounded_tapes).
  std::size_t memory_steps = pipeline::kIntegralMemorySteps;
};

/// Every number of the report. Throws Error(kBadInput) for inconsistent inputs (a model
/// that does not fit the data, a truth of another length, too few samples).
[[nodiscard]] ReportData analyse(const ReportRequest& request);

/// summary.json (docs/reports.md, "summary.json").
[[nodiscard]] nlohmann::json summary_json(const ReportData& data);

struct Figure {
  std::string file;  ///< name in the report directory
  std::string caption;
};
/// Renders every figure the data supports to DIR/<file>.partial, in the order of the page.
[[nodiscard]] std::vector<Figure> render_figures(const ReportData& data, const std::filesystem::path& dir, int scale);

/// The noise models the report writes for Kalibr: the BLUE as a virtual IMU (imu.yaml) and each
/// gyro (imu_gyro<i>.yaml), from Table 2's Allan readings of the static slots; nullopt when the
/// capture gives no angle random walk reading (too little static data) or has no BLUE row.
[[nodiscard]] std::optional<formats::KalibrSet> kalibr_set(const ReportData& data);

/// index.html, self-contained apart from the figures it names.
[[nodiscard]] std::string report_html(const ReportData& data, std::span<const Figure> figures);

struct ReportResult {
  nlohmann::json summary;
  std::filesystem::path index_html;
  std::optional<Verdict> verdict;  ///< with a spec
};

/// Writes DIR/index.html, DIR/*.png and DIR/summary.json. Files are written under temporary
/// names and renamed, summary.json last, so a killed run never leaves a report that looks
/// complete. Throws Error(kBadInput) for inconsistent inputs.
ReportResult write_report(const ReportRequest& request);

}  // namespace gyrofuse::reports
