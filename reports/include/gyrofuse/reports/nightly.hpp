#pragma once
// Nightly batches: the index of many reports, trends per board and regression flags
// (docs/reports.md, "Nightly").
#include <filesystem>
#include <map>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

namespace gyrofuse::reports {

/// One capture of the batch and what became of it.
struct NightlyEntry {
  std::string name;                 ///< capture path relative to the captures root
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

/// Stores the metrics of an existing report as its board's baseline; returns the board.
std::string promote_baseline(const std::filesystem::path& reports_root, const std::string& capture_name);

}  // namespace gyrofuse::reports
