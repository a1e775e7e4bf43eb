#pragma once
// The one registry of report metrics: what summary.json "metrics" holds, what spec.toml can
// limit and what nightly trends. Adding a metric is one entry here (docs/reports.md, "Metrics").
#include <map>
#include <optional>
#include <span>
#include <string>
#include <string_view>

namespace gyrofuse::reports {

struct ReportData;

struct MetricDef {
  std::string_view id;           ///< key in summary.json "metrics" and in spec.toml [limits]
  std::string_view unit;         ///< also in the id's suffix where it has one
  std::string_view trend_label;  ///< nightly's trend label with its unit; empty: not trended
  std::string_view meaning;      ///< one line for docs and error messages
  /// The value on a report: nullopt when the metric does not apply to this input (no link, no
  /// on-board output), NaN when it applies but could not be measured. Trended metrics are
  /// "lower is better".
  std::optional<double> (*read)(const ReportData&);
};

[[nodiscard]] std::span<const MetricDef> metric_registry();
/// nullptr for an unknown id.
[[nodiscard]] const MetricDef* find_metric(std::string_view id);
/// "a, b, c": every id, for error messages.
[[nodiscard]] std::string metric_ids();
/// Every registry metric that applies to the data.
[[nodiscard]] std::map<std::string, double> measure_metrics(const ReportData& data);

}  // namespace gyrofuse::reports
