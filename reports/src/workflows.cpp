#include "gyrofuse/reports/workflows.hpp"

#include "analysis.hpp"

#include <fmt/format.h>

#include <array>
#include <ctime>
#include <cstdlib>
#include <cstdio>
#include <cmath>
#include <thread>

#include "gyrofuse/core/simulator.hpp"
#include "gyrofuse/reports/live.hpp"
#include "gyrofuse/emulator/emulator.hpp"
#include "gyrofuse/formats/housekeeping_model.hpp"
#include "gyrofuse/base/atomic_file.hpp"
#include "gyrofuse/base/error.hpp"
#include "gyrofuse/base/utc.hpp"
#include "gyrofuse/pipeline/inputs.hpp"
#include "gyrofuse/formats/calibration_json.hpp"
#include "gyrofuse/formats/euroc.hpp"
#include "gyrofuse/formats/model_json.hpp"
#include "gyrofuse/emulator/playback.hpp"

namespace gyrofuse::reports {

namespace {

namespace fs = std::filesystem;

/// A truth beside a capture's archive (as the demo writes it) is used without being asked.
constexpr const char* kCaptureTruthName = "truth.csv";

/// What a capture adds to the report: its link's health and the board's housekeeping.
void add_capture(ReportRequest& rq, const fs::path& dir, const link::DecodedCapture& d) {
  rq.input = dir / link::kArchiveName;
  int unplugs = 0;
  for (const auto& e : d.events) unplugs += e.find("\"event\":\"unplug\"") != std::string::npos ? 1 : 0;
  rq.link = LinkHealth{d.stats, d.timeline, unplugs, d.events.size(), pipeline::capture_start_utc(dir)};
  if (!d.housekeeping) return;
  const link::Housekeeping& hk = *d.housekeeping;
  core::BoardModel announced = formats::model_from_housekeeping(hk);
  rq.board = BoardInfo{hk.serial, hk.firmware, hk.gyro_part, hk.float32, formats::fusion_from_housekeeping(hk), announced};
  if (rq.model) return;  // --model wins over what the board announces
  rq.model = std::move(announced);
  rq.model_source = fmt::format("board housekeeping (serial {})", hk.serial);
}

/// One bound: seconds from the start, or a UTC time against the start.
double window_bound(const std::string& text, const char* option, double start_utc_s, bool is_capture) {
  char* end = nullptr;
  const double seconds = std::strtod(text.c_str(), &end);
  if (end != text.c_str() && *end == '\0') {
    if (!(std::isfinite(seconds) && seconds >= 0.0)) throw_bad_input(fmt::format("{} {}: seconds from the start must be >= 0", option, text));
    return seconds;
  }
  const double utc = parse_utc_s(text);
  if (!std::isfinite(utc))
    throw_bad_input(fmt::format("{} {}: not seconds nor an ISO-8601 UTC time such as 2026-12-23T06:00:00Z", option, text));
  if (!is_capture) throw_bad_input(fmt::format("{} {}: a CSV has no UTC clock; give seconds from its first row", option, text));
  if (!std::isfinite(start_utc_s)) throw_bad_input(fmt::format("{} {}: the capture has no start_utc in its meta.json; give seconds", option, text));
  if (utc < start_utc_s) throw_bad_input(fmt::format("{} {}: before the capture's start", option, text));
  return utc - start_utc_s;
}

/// The simulator's truth for the capture's samples: the same seed replays it exactly.
void write_truth(const core::SimulationSpec& spec, const link::DecodedCapture& decoded, const fs::path& path) {
  core::ArraySimulator sim(spec);
  formats::CsvWriter truth(path, {"t_s", "rate_dps_x", "rate_dps_y", "rate_dps_z"});
  std::vector<double> measured(static_cast<size_t>(3 * sim.gyro_count()));
  std::array<double, 3> rate{};
  double t = 0;
  size_t k = 0;
  while (sim.next(t, rate, measured) && k < decoded.table.samples()) {
    const double row[4] = {decoded.table.t_s[k++], rate[0], rate[1], rate[2]};
    truth.row(row);
  }
  truth.close();
}

/// The demo board: 300 s at rest, then the turntable programme on x.
emulator::EmulatorOptions demo_board(const DemoRequest& rq) {
  emulator::EmulatorOptions eo;
  eo.spec = formats::read_simulation_spec(rq.preset);
  core::MotionSegment rest, table;
  rest.kind = core::MotionKind::kStatic;
  rest.duration_s = 300.0;
  table.kind = core::MotionKind::kTable;
  formats::read_turntable_csv(rq.turntable, table);
  eo.spec.motion = {rest, table};
  eo.spec.duration_s = 400.0;
  eo.lsb_dps = eo.spec.lsb_dps;
  return eo;
}

/// Plays the board on a pty in a thread and captures it until the board ends.
link::CaptureResult capture_demo_board(const DemoRequest& rq, const emulator::EmulatorOptions& eo, const fs::path& capture) {
  emulator::PlaybackOptions po;
  po.pty = true;
  po.speed = rq.speed;
  po.link = (rq.out_dir / "board-tty").string();
  fs::remove(po.link);
  std::atomic<bool> stop_board{false}, stop_capture{false};
  std::exception_ptr board_error;
  std::thread board([&] {
    try {
      emulator::play_board(po, eo, [&](const std::string& path) { if (rq.log) rq.log("board on " + path); }, stop_board);
    } catch (...) {
      board_error = std::current_exception();
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(500));  // the capture drains the pty
    stop_capture = true;
  });
  link::CaptureOptions co;
  co.source = link::serial_source(link::PortSpec{po.link}, {});
  co.out_dir = capture;
  co.stop = &stop_capture;
  co.tool_version = rq.tool_version;
  co.duration_s = 120.0;  // a bound in case the board never ends
  co.status = [&rq, ticks = 0](const link::CaptureStatus& s) mutable {
    if (++ticks % 10 == 0 && rq.log)  // every 5 s of the status's 0.5 s ticks
      rq.log(fmt::format("capture {:.0f} s: {}, {} frames, {} samples", s.elapsed_s, s.state, s.stats.frames_good, s.samples));
  };
  link::CaptureResult result;
  try {
    result = link::run_capture(co);
  } catch (...) {
    stop_board = true;
    board.join();
    throw;
  }
  board.join();
  if (board_error) std::rethrow_exception(board_error);
  return result;
}

}  // namespace

link::CaptureWindow report_window(const std::string& from, const std::string& to, const std::string& start_utc, bool is_capture) {
  const double start = start_utc.empty() ? NAN : parse_utc_s(start_utc);
  link::CaptureWindow w;
  if (!from.empty()) w.from_s = window_bound(from, "--from", start, is_capture);
  if (!to.empty()) w.to_s = window_bound(to, "--to", start, is_capture);
  if (!(w.from_s < w.to_s)) throw_bad_input(fmt::format("--from {} is not before --to {}", from, to));
  return w;
}

ReportRequest report_request(const ReportInputs& in) {
  ReportRequest rq;
  rq.progress = in.progress;
  if (rq.progress) rq.progress("decode", in.input.string());
  rq.input = in.input;
  rq.render_scale = in.render_scale;
  rq.skip_out_of_reach = in.skip_out_of_reach;
  if (!in.spec.empty()) rq.spec = read_spec(in.spec);
  if (!in.truth.empty()) {
    rq.truth = formats::read_truth_csv(in.truth);
    rq.truth_source = "--truth " + in.truth.string();
  } else if (link::is_capture_dir(in.input) && fs::is_regular_file(in.input / kCaptureTruthName)) {
    rq.truth = formats::read_truth_csv(in.input / kCaptureTruthName);
    rq.truth_source = (in.input / kCaptureTruthName).string() + ", the capture's own";
  }
  if (!in.model.empty()) {
    rq.model = formats::read_model(in.model);
    rq.model_calibration = formats::read_model_calibration(in.model);
    rq.model_source = "--model " + in.model.string();
  }
  const bool is_capture = pipeline::input_kind(in.input, in.csv) == pipeline::InputKind::kCapture;
  const link::CaptureWindow window = report_window(in.from, in.to, is_capture ? pipeline::capture_start_utc(in.input) : "", is_capture);
  pipeline::InputGrid grid = pipeline::input_grid(in.input, in.csv, window);
  rq.samples = std::move(grid.grid);
  if (grid.capture) add_capture(rq, in.input, *grid.capture);
  else rq.clock = clock_stats(grid.t_s);
  if (!window.whole()) rq.window = window;
  if (rq.model) {
    rq.samples.set_mounting(rq.model->mounting);
    try {
      rq.samples.set_thermal(rq.model->thermal);
    } catch (const Error& e) {
      throw_bad_input(fmt::format("{} with the model of {}: {}", in.input.string(), rq.model_source, e.what()));
    }
  }
  detail::prepare_thermal(rq);
  rq.out_dir = in.out_dir;
  rq.tool_version = in.tool_version;
  return rq;
}

ReportResult report_input(const ReportInputs& inputs) { return write_report(report_request(inputs)); }

link::CaptureResult capture_with_live(const link::CaptureOptions& capture, const std::optional<LiveOptions>& live) {
  if (!live) return link::run_capture(capture);
  create_output_directory(live->live_dir);
  const LiveRefresher refresher({live->gyrofuse_exe.string(), "live-page", capture.out_dir.string(), "--out", live->live_dir.string(),
                                 "--refresh", fmt::format("{}", live->interval_s)},
                                live->interval_s, live->live_dir / "live.log");
  return link::run_capture(capture);
}

CheckoutResult run_checkout(const CheckoutRequest& rq) {
  if (!rq.spec.spec.empty()) (void)read_spec(rq.spec.spec);  // a bad spec fails before the capture
  link::CaptureOptions co = rq.capture;
  co.out_dir = rq.out_dir / "capture";
  co.tool_version = rq.tool_version;
  fs::remove_all(co.out_dir);
  CheckoutResult result;
  result.capture = capture_with_live(co, rq.live);
  result.spec = choose_spec(rq.spec, {}, result.capture.board);
  ReportInputs in;
  in.input = co.out_dir;
  in.out_dir = rq.out_dir / "report";
  in.spec = result.spec.path;
  in.tool_version = rq.tool_version;
  in.progress = rq.progress;
  result.report = report_input(in);
  return result;
}

DemoResult run_demo(const DemoRequest& rq) {
  const fs::path capture = rq.out_dir / "capture";
  fs::remove_all(capture);
  create_output_directory(rq.out_dir);
  const emulator::EmulatorOptions eo = demo_board(rq);
  DemoResult result;
  result.capture = capture_demo_board(rq, eo, capture);
  write_truth(eo.spec, link::decode_capture(capture), capture / kCaptureTruthName);
  ReportInputs in;
  in.input = capture;
  in.out_dir = rq.out_dir / "report";
  in.spec = rq.spec;
  in.tool_version = rq.tool_version;
  in.skip_out_of_reach = true;
  in.progress = rq.progress;
  result.report = report_input(in);
  return result;
}

}  // namespace gyrofuse::reports
