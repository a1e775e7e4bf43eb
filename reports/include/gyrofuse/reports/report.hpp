#pragma once
// The reference report of one capture: every method reprocessed, noise statistics, figures,
// index.html and summary.json (docs/reports.md).
#include <filesystem>
#include <functional>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <string_view>

#include "gyrofuse/core/model.hpp"
#include "gyrofuse/serialio/csv.hpp"

namespace gyrofuse::reports {

struct ReportRequest {
  std::filesystem::path input;          ///< hashed into summary.json
  io::GyroTable table;
  std::optional<io::TruthTable> truth;  ///< aligned row by row with the table
  std::optional<core::ArrayModel> model;
  std::string model_source;             ///< "housekeeping", "--model FILE" ...; identified when no model
  std::filesystem::path out_dir;
  std::string tool_version;
  /// Called at each stage ("fuse", "statistics", "render", "write") with a short note.
  std::function<void(std::string_view stage, std::string_view note)> progress;
};

struct ReportResult {
  nlohmann::json summary;
  std::filesystem::path index_html;
};

/// Writes DIR/index.html, DIR/*.png and DIR/summary.json. Files are written under temporary
/// names and renamed, summary.json last, so a killed run never leaves a report that looks
/// complete. Throws io::Error(kBadInput) for inconsistent inputs.
ReportResult write_report(const ReportRequest& request);

}  // namespace gyrofuse::reports
