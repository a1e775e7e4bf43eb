#pragma once
// The reference report of one capture: every method reprocessed, noise statistics, figures,
// index.html and summary.json (docs/reports.md).
#include <filesystem>
#include <functional>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <string_view>

#include "gyrofuse/core/fusion.hpp"
#include "gyrofuse/core/model.hpp"
#include "gyrofuse/serialio/csv.hpp"
#include "gyrofuse/serialio/capture.hpp"
#include "gyrofuse/serialio/decoder.hpp"
#include "gyrofuse/serialio/sample_grid.hpp"
#include "gyrofuse/reports/spec.hpp"

namespace gyrofuse::reports {

/// What the link delivered, for the report's header (captures only).
struct LinkHealth {
  io::LinkStats stats;
  io::LinkTimeline timeline;
  int unplugs = 0;
  std::uint64_t link_events = 0;
  std::string start_utc;
};

/// The board's identity and on-board fusion, from its housekeeping.
struct BoardInfo {
  std::string serial, firmware, gyro_part;
  bool float32 = true;  ///< the on-board filter runs in float32
  core::FuserOptions fusion;  ///< the method it announces; the on-board check reruns it
};

struct ReportRequest {
  std::filesystem::path input;          ///< hashed into summary.json
  io::SampleGrid samples;
  std::optional<io::TruthTable> truth;  ///< one row per sample that arrived, in order
  std::optional<core::ArrayModel> model;
  std::string model_source;             ///< "housekeeping", "--model FILE" ...; identified when no model
  std::optional<LinkHealth> link;
  std::optional<BoardInfo> board;
  std::optional<Spec> spec;  ///< limits for the verdict
  std::filesystem::path out_dir;
  int render_scale = 1;  ///< 2: figures at 3200 x 1800 for high-density screens and print
  std::string tool_version;
  /// Called at each stage ("fuse", "statistics", "render", "write") with a short note.
  std::function<void(std::string_view stage, std::string_view note)> progress;
};

struct ReportResult {
  nlohmann::json summary;
  std::filesystem::path index_html;
  std::optional<Verdict> verdict;  ///< with a spec
};

/// Writes DIR/index.html, DIR/*.png and DIR/summary.json. Files are written under temporary
/// names and renamed, summary.json last, so a killed run never leaves a report that looks
/// complete. Throws io::Error(kBadInput) for inconsistent inputs.
ReportResult write_report(const ReportRequest& request);

}  // namespace gyrofuse::reports
