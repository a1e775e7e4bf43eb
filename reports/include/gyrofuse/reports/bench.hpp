#pragma once
// A bench of several boards (docs/reports.md, "A bench of several boards"): the links captured
// side by side in one process, each board reported against its spec, and one page, bench.json
// and JUnit file for the lot.
#include <atomic>
#include <filesystem>
#include <functional>
#include <memory>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "gyrofuse/link/capture.hpp"

namespace gyrofuse::reports {

/// How a board's spec is chosen: the one given, none, or the shipped spec whose `part` is the
/// gyro part the board announces.
struct SpecRule {
  std::filesystem::path spec;         ///< given: used for every board without its own
  bool none = false;                  ///< `--spec none`: no verdict
  std::filesystem::path shipped_dir;  ///< assets/specs, searched by part when no spec is given
};
struct SpecChoice {
  std::filesystem::path path;  ///< empty: no verdict
  std::string note;            ///< which spec and why, or why none, for people
};
/// `own` (a bench.toml board's spec) wins over the rule; `board` is the latest housekeeping.
[[nodiscard]] SpecChoice choose_spec(const SpecRule& rule, const std::filesystem::path& own,
                                     const std::optional<link::Housekeeping>& board);

/// One link of a bench: a bench.toml [[board]] table or a repeated --port / --usb.
struct BenchLink {
  std::string name;        ///< the board's folder name until it announces its serial
  std::string port, usb;   ///< exactly one is set (as --port and --usb take them)
  int baud = 921600;
  std::filesystem::path spec;  ///< empty: the bench's SpecRule
};

/// bench.toml: [[board]] tables with `port` or `usb`, and optional `name`, `baud` and `spec` (a
/// path relative to the file). Error(kBadInput) names the file and the line.
[[nodiscard]] std::vector<BenchLink> read_bench(const std::filesystem::path& path);

/// Names the links that have none: a port's file name, or usb-VID-PID[-SERIAL]; a name given
/// twice gets a suffix -2, -3, ... Names are made safe as file names.
void name_links(std::vector<BenchLink>& links);

/// `text` as a file name: letters, digits, '.', '-' and '_' kept, anything else '_'; "board"
/// for an empty or dot-only name.
[[nodiscard]] std::string safe_file_name(const std::string& text);

struct BenchRequest {
  std::vector<BenchLink> links;
  std::vector<std::shared_ptr<link::LinkSource>> sources;  ///< one per link, in order
  link::CaptureOptions capture;  ///< duration, stop and keep_going for every link
  std::filesystem::path out_dir;
  SpecRule spec;
  std::string tool_version;
  std::filesystem::path gyrofuse_exe;    ///< reports each board in a child process
  int jobs = 0;                          ///< reports at once; 0: the machine's cores
  std::optional<double> live_interval_s; ///< OUT/live/index.html refreshed every interval, s
  std::function<void(const std::string&)> log;  ///< a status line every 10 s, and the steps
};

struct BenchBoard {
  BenchLink link;
  std::string serial;              ///< announced; empty when no housekeeping arrived
  std::filesystem::path dir;       ///< OUT/<serial>, or OUT/<link name> without one
  link::CaptureResult capture;
  std::string capture_error;       ///< the link never delivered, or the disk refused
  SpecChoice spec;
  std::optional<nlohmann::json> summary;  ///< the report's, with a verdict; absent when it could not be made
  std::string report_error;
  /// PASS, FAIL or NO SPEC as the report says; NO FRAMES when it has no science frame.
  [[nodiscard]] std::string result() const;
};

struct BenchResult {
  std::vector<BenchBoard> boards;
  double capture_s = 0.0;      ///< wall time of the captures, s
  double capture_cpu_s = 0.0;  ///< CPU time (user + system) of this process over the captures, s
  std::filesystem::path index_html, bench_json;
  [[nodiscard]] bool any_failed() const;
  [[nodiscard]] bool any_without_frames() const;
};

/// Captures every link side by side for the same duration (one thread each, with its own
/// archive, reconnects and statistics), names each board's folder after the serial it
/// announced, reports the boards in parallel, and writes OUT/bench.json and OUT/index.html.
/// A link that fails does not stop the others. Error(kBadInput) when a given spec does not
/// parse (before any capture).
[[nodiscard]] BenchResult run_bench(const BenchRequest& request);

/// OUT/bench.json and OUT/index.html of a finished bench (run_bench calls it).
void write_bench_page(BenchResult& result, const std::filesystem::path& out_dir, const std::string& tool_version);

/// The bench's live page: one row per link with its state, frame rate and link statistics.
[[nodiscard]] std::string bench_live_html(const std::vector<BenchLink>& links, const std::vector<link::CaptureStatus>& latest,
                                          const std::vector<double>& frame_rate_hz, double refresh_s);

/// One JUnit suite per board, named with its serial (the link's name without one).
void write_bench_junit(const std::filesystem::path& path, const BenchResult& result);

}  // namespace gyrofuse::reports
