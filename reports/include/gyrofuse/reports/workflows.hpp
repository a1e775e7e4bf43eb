#pragma once
// The jobs behind `report`, `checkout` and `demo`: each command parses its options and calls
// one of these (docs/reports.md).
#include <atomic>
#include <filesystem>
#include <functional>
#include <optional>
#include <string>

#include "gyrofuse/reports/bench.hpp"
#include "gyrofuse/reports/report.hpp"
#include "gyrofuse/link/capture.hpp"
#include "gyrofuse/formats/csv.hpp"

namespace gyrofuse::reports {

/// What `gyrofuse report` is given.
struct ReportInputs {
  std::filesystem::path input;   ///< capture directory or generic CSV
  std::filesystem::path out_dir;
  std::filesystem::path truth, model, spec;  ///< empty: none
  int render_scale = 1;
  formats::CsvReadOptions csv;
  std::string tool_version;
  bool skip_out_of_reach = false;
  /// --from / --to: ISO-8601 UTC with a Z (a capture: against its start_utc) or seconds from
  /// the start (a capture: its first record; a CSV: its first row); empty: the whole input.
  std::string from, to;
  ProgressFn progress;
};

/// The window --from/--to name, [from, to) in s from the input's start. Error(kBadInput) for a
/// time that does not parse, a UTC time for a CSV or for a capture without start_utc, a time
/// before the start, or from >= to.
[[nodiscard]] link::CaptureWindow report_window(const std::string& from, const std::string& to, const std::string& start_utc,
                                                bool is_capture);

/// The request for an input: a capture's archive is decoded with its link health and board;
/// its housekeeping model comes before --model (the reference reprocesses with what the board
/// uses); a CSV is gridded on its median period.
[[nodiscard]] ReportRequest report_request(const ReportInputs& inputs);

/// report_request, then write_report.
ReportResult report_input(const ReportInputs& inputs);

/// A live page beside a capture (live.hpp): `gyrofuse live-page` run every interval.
struct LiveOptions {
  std::filesystem::path live_dir;      ///< DIR/index.html
  double interval_s = 10.0;
  std::filesystem::path gyrofuse_exe;  ///< draws the page in a child process
};

/// link::run_capture with the live page refreshed while it runs (when `live` is given).
link::CaptureResult capture_with_live(const link::CaptureOptions& capture, const std::optional<LiveOptions>& live);

struct CheckoutRequest {
  link::CaptureOptions capture;    ///< out_dir is replaced by OUT/capture
  std::filesystem::path out_dir; ///< OUT: capture/ and report/
  SpecRule spec;
  std::string tool_version;
  ProgressFn progress;
  std::optional<LiveOptions> live;
};
struct CheckoutResult {
  link::CaptureResult capture;
  SpecChoice spec;
  ReportResult report;
};
/// Captures into OUT/capture (a spec that does not parse fails first) and reports into
/// OUT/report, against the spec the rule gives for the board's announced part.
CheckoutResult run_checkout(const CheckoutRequest& request);

struct DemoRequest {
  std::filesystem::path out_dir;   ///< OUT: capture/, report/ and the board's pty link
  std::filesystem::path preset;    ///< the board's simulation spec
  std::filesystem::path turntable; ///< turntable profile CSV, played after 300 s at rest
  std::filesystem::path spec;      ///< the preset's shipped spec
  double speed = 40.0;             ///< playback speed of the emulated board
  std::string tool_version;
  ProgressFn progress;
  std::function<void(const std::string&)> log;  ///< "[demo] ..." lines
};
struct DemoResult {
  link::CaptureResult capture;
  ReportResult report;
};
/// An emulated board over a real pty: captured, its truth written beside the capture, and
/// reported against the spec, with the limits a 400 s capture cannot reach listed as not
/// checked (EvaluationContext::skip_out_of_reach).
DemoResult run_demo(const DemoRequest& request);

}  // namespace gyrofuse::reports
