#pragma once
// Nightly batches: the index of many reports, trends per board and regression flags
// (docs/reports.md, "Nightly").
#include <filesystem>
#include <functional>
#include <map>
#include <nlohmann/json.hpp>
#include <optional>
#include <span>
#include <string>
#include <vector>

namespace gyrofuse::reports {

/// One capture of the batch and what became of it.
struct NightlyEntry {
  std::string name;                 ///< capture path relative to the captures root, with @DATE for a day
  std::string capture;              ///< capture path relative to the captures root
  /// A capture over several UTC days is reported a day at a time: the day's window, s from the
  /// capture's start, and its date (YYYY-MM-DD); a whole capture has no day.
  std::string day;
  double from_s = 0.0, to_s = 0.0;
  std::filesystem::path report_dir; ///< REPORTS/<name with / as __>
  std::optional<nlohmann::json> summary;  ///< absent when the report failed
  std::string error;                ///< why it failed
};

/// Metrics compared across nights: the registry's entries with a trend label, all "lower is
/// better", with the relative worsening that flags a regression.
struct TrendMetric {
  std::string key;    ///< key in summary.json "metrics"
  std::string label;  ///< with its unit
};
[[nodiscard]] const std::vector<TrendMetric>& trend_metrics();
inline constexpr double kRegressionFraction = 0.20;

/// Report directory name for a capture: its relative path with '/' replaced by "__".
[[nodiscard]] std::string report_name(const std::string& capture_name);

/// Regressions of an entry against the previous night of the same board and against the
/// board's promoted baseline (metrics by key), as lines for people.
[[nodiscard]] std::vector<std::string> regressions(const nlohmann::json& summary, const nlohmann::json* previous,
                                                   const nlohmann::json* baseline_metrics);

/// Writes REPORTS/index.html (one row per capture, newest first, with verdict, metrics and
/// flags), trend PNGs per board, and REPORTS/nightly.json. Baselines: REPORTS/baselines.json.
void write_nightly_index(const std::filesystem::path& reports_root, const std::vector<NightlyEntry>& entries,
                         const std::string& tool_version);

/// Every capture directory under `captures_root`, sorted by name, with its report directory
/// under `reports_root`. A capture whose receive times span several UTC days gives one entry
/// per complete day (every day of one no capture writes any more; the days before today of one
/// still being written, which holds its archive's lock); one within a UTC day, one entry.
[[nodiscard]] std::vector<NightlyEntry> find_captures(const std::filesystem::path& captures_root,
                                                      const std::filesystem::path& reports_root);

/// The summary of a complete report (summary.json is written last) of the same archive bytes
/// by the same tool version; nullopt when the report is missing, partial, unreadable or stale.
[[nodiscard]] std::optional<nlohmann::json> up_to_date_summary(const std::filesystem::path& report_dir,
                                                               const std::filesystem::path& archive,
                                                               const std::string& tool_version);

/// One child process of the pool: argv[0] is the executable, stdout and stderr go to `log`.
struct Job {
  std::vector<std::string> argv;
  std::filesystem::path log;
};
/// Exit code of a job that did not exit (a signal killed it); 127: it could not be executed.
inline constexpr int kJobKilled = -1;
/// Runs the jobs in child processes, at most `parallel` at a time, in order; `on_done(index,
/// exit code)` is called in the caller's thread as each ends.
void run_jobs(std::span<const Job> jobs, int parallel, const std::function<void(std::size_t index, int exit_code)>& on_done);

struct NightlyRequest {
  std::filesystem::path captures_root, reports_root;
  std::filesystem::path spec;  ///< empty: no verdicts
  std::filesystem::path junit; ///< JUnit XML of the batch, one suite per capture; empty: none
  int jobs = 1;
  std::string tool_version;
  std::filesystem::path gyrofuse_exe;  ///< runs `report` for each capture in a child process
  /// Before the first report: captures found, and how many of them need a report.
  std::function<void(std::size_t captures, std::size_t to_report)> on_plan;
  /// After each report: captures done, to do, and the estimated seconds left.
  std::function<void(std::size_t done, std::size_t todo, double eta_s)> progress;
};
struct NightlyOutcome {
  std::size_t captures = 0, reported_now = 0, errors = 0;
};
/// Reports every capture without an up-to-date report (a report becomes visible only whole:
/// the finished directory replaces the old one), then writes the batch index.
NightlyOutcome run_nightly(const NightlyRequest& request);

/// The batch as JUnit suites: each report's cases (junit.hpp), an error case for a capture
/// that has none; written to `path` atomically.
void write_nightly_junit(const std::filesystem::path& path, const std::vector<NightlyEntry>& entries);

/// Stores the metrics of an existing report as its board's baseline; returns the board.
std::string promote_baseline(const std::filesystem::path& reports_root, const std::string& capture_name);

}  // namespace gyrofuse::reports
