// report and demo; the link-dependent subcommands are listed until the link lands.
#include <fmt/format.h>
#include <unistd.h>

#include <array>
#include <chrono>
#include <cstdio>
#include <fstream>
#include <nlohmann/json.hpp>
#include <thread>

#include "app.hpp"
#include "gyrofuse/core/simulator.hpp"
#include "gyrofuse/reports/report.hpp"
#include "gyrofuse/reports/spec.hpp"
#include "gyrofuse/serialio/capture.hpp"
#include "gyrofuse/serialio/error.hpp"
#include "gyrofuse/serialio/model_json.hpp"
#include "gyrofuse/serialio/sample_grid.hpp"

namespace gyrofuse::app {

namespace {

/// Stage progress with the time since the report began: one rewritten line on a terminal,
/// plain log lines otherwise.
std::function<void(std::string_view, std::string_view)> stage_printer() {
  const bool tty = ::isatty(STDERR_FILENO) == 1;
  const auto start = std::chrono::steady_clock::now();
  return [tty, start](std::string_view stage, std::string_view note) {
    const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    if (tty)
      std::fprintf(stderr, "\r\033[K[report %5.1f s] %-10.*s %.*s", s, static_cast<int>(stage.size()), stage.data(),
                   static_cast<int>(note.size()), note.data());
    else
      std::fprintf(stderr, "[report %.1f s] %.*s: %.*s\n", s, static_cast<int>(stage.size()), stage.data(),
                   static_cast<int>(note.size()), note.data());
    std::fflush(stderr);
  };
}

reports::ReportResult run_report(const std::filesystem::path& input, const std::filesystem::path& out,
                                 const std::string& truth, const std::string& model, const std::string& spec = "",
                                 int scale = 1, const io::CsvReadOptions& csv = {}) {
  reports::ReportRequest rq;
  rq.progress = stage_printer();
  rq.progress("decode", input.string());
  rq.input = input;
  rq.render_scale = scale;
  if (!spec.empty()) rq.spec = reports::read_spec(spec);
  if (!truth.empty()) rq.truth = io::read_truth_csv(truth);
  if (!model.empty()) {
    rq.model = io::read_model(model);
    rq.model_source = "--model " + model;
  }
  if (io::is_capture_dir(input)) {
    io::DecodedCapture d;
    rq.samples = io::SampleGrid::from_capture(input, d);
    rq.input = input / io::kArchiveName;
    std::string start;
    if (std::ifstream meta(input / io::kMetaName); meta) {
      const auto j = nlohmann::json::parse(meta, nullptr, false);
      if (j.is_object() && j.contains("start_utc") && j["start_utc"].is_string()) start = j["start_utc"].get<std::string>();
    }
    int unplugs = 0;
    for (const auto& e : d.events) unplugs += e.find("\"event\":\"unplug\"") != std::string::npos ? 1 : 0;
    rq.link = reports::LinkHealth{d.stats, d.timeline, unplugs, d.events.size(), start};
    if (d.housekeeping) {
      rq.board = reports::BoardInfo{d.housekeeping->serial, d.housekeeping->firmware, d.housekeeping->gyro_part, d.housekeeping->float32,
                                    io::fusion_from_housekeeping(*d.housekeeping)};
      // The board's own model comes first: the reference reprocesses with what the board uses.
      rq.model = io::model_from_housekeeping(*d.housekeeping);
      rq.model_source = fmt::format("board housekeeping (serial {})", d.housekeeping->serial);
    }
  } else {
    const io::GyroTable table = load_input(input, csv);
    rq.samples = io::SampleGrid::from_table(table, table.period_s());
  }
  rq.out_dir = out;
  rq.tool_version = kVersion;
  reports::ReportResult result = reports::write_report(rq);
  if (::isatty(STDERR_FILENO) == 1) std::fprintf(stderr, "\n");
  return result;
}

void print_verdict(const reports::Verdict& v) {
  fmt::print("verdict: {}\n", v.pass ? "PASS" : "FAIL");
  for (const auto& c : v.checks) fmt::print("  {} {}\n", c.pass ? "pass" : "FAIL", c.text);
}

double method_value(const nlohmann::json& summary, const std::string& method, const char* key) {
  for (const auto& m : summary["methods"])
    if (m["method"] == method && !m[key]["value"].is_null()) return m[key]["value"].get<double>();
  return std::numeric_limits<double>::quiet_NaN();
}

}  // namespace

void add_report_commands(CLI::App& app, Runner& run) {
  {
    struct Opts {
      std::string input, out, truth, model, spec;
      int scale = 1;
      io::CsvReadOptions csv;
    };
    auto o = std::make_shared<Opts>();
    CLI::App* c = app.add_subcommand("report", "Reprocess a capture with every method and write an HTML/PNG/JSON report");
    c->add_option("INPUT", o->input, "Capture directory or generic CSV")->required();
    c->add_option("--out", o->out, "Report directory")->required();
    c->add_option("--truth", o->truth, "Truth CSV t_s,rate_dps_x,rate_dps_y,rate_dps_z");
    c->add_option("--model", o->model, "model.json; a capture's housekeeping model comes first; identified when neither");
    c->add_option("--spec", o->spec, "spec.toml with the limits for a verdict (assets/specs/)");
    c->add_option("--scale", o->scale, "Figure scale: 1 for 1600x900, 2 for 3200x1800")->check(CLI::Range(1, 2))->capture_default_str();
    add_csv_options(*c, o->csv);
    c->callback([o, &run] {
      run = [o] {
        const auto result = run_report(o->input, o->out, o->truth, o->model, o->spec, o->scale, o->csv);
        fmt::print("report: {}\n", result.index_html.string());
        if (result.verdict) print_verdict(*result.verdict);
        return result.verdict && !result.verdict->pass ? kVerdictFail : kOk;
      };
    });
  }
  {
    struct Opts : LinkOptions {
      std::string out, duration, spec;
    };
    auto o = std::make_shared<Opts>();
    CLI::App* c = app.add_subcommand("checkout", "Capture a board, report it and give a PASS/FAIL verdict (exit 0 PASS, 1 FAIL)");
    add_link_options(*c, *o);
    c->add_option("--duration", o->duration, "Capture length: seconds, or with s, m or h")->required();
    c->add_option("--out", o->out, "Directory for capture/ and report/")->required();
    c->add_option("--spec", o->spec, "spec.toml with the limits (assets/specs/)");
    c->callback([o, &run] {
      check_link_options(*o);
      run = [o] {
        if (!o->spec.empty()) (void)reports::read_spec(o->spec);  // a bad spec fails before the capture
        io::CaptureOptions co;
        co.source = link_source(*o);
        co.out_dir = std::filesystem::path(o->out) / "capture";
        co.duration_s = parse_duration_s(o->duration, "--duration");
        co.tool_version = kVersion;
        std::filesystem::remove_all(co.out_dir);
        run_capture_cli(co);
        const auto result = run_report(co.out_dir, std::filesystem::path(o->out) / "report", "", "", o->spec);
        fmt::print("report: {}\n", result.index_html.string());
        if (!result.verdict) {
          fmt::print("verdict: NO SPEC (no limits checked)\n");
          return kOk;
        }
        print_verdict(*result.verdict);
        return result.verdict->pass ? kOk : kVerdictFail;
      };
    });
  }
  {
    auto out = std::make_shared<std::string>("demo-out");
    CLI::App* c = app.add_subcommand("demo", "Emulate a six-gyro L3G4200D board over a pty, capture it and report it");
    c->add_option("--out", *out, "Output directory")->capture_default_str();
    c->callback([out, &run] {
      run = [out] {
        const std::filesystem::path dir(*out), capture = dir / "capture";
        std::filesystem::remove_all(capture);
        // The board: 300 s static, then the turntable programme on x, played 40x accelerated.
        EmulateSettings es;
        es.pty = true;
        es.speed = 40.0;
        es.link = (dir / "board-tty").string();
        io::EmulatorOptions eo;
        eo.spec = io::read_simulation_spec(resolve_preset("l3g4200d-array"));
        core::MotionSegment rest, table;
        rest.kind = core::MotionKind::kStatic;
        rest.duration_s = 300.0;
        table.kind = core::MotionKind::kTable;
        io::read_turntable_csv(assets_dir() / "profiles" / "turntable-demo.csv", table);
        eo.spec.motion = {rest, table};
        eo.spec.duration_s = 400.0;
        eo.lsb_dps = eo.spec.lsb_dps;
        std::filesystem::create_directories(dir);
        std::filesystem::remove(es.link);
        std::atomic<bool> stop_board{false}, stop_capture{false};
        std::exception_ptr board_error;
        std::thread board([&] {
          try {
            run_emulator(es, eo, [](const std::string& path) { std::fprintf(stderr, "[demo] board on %s\n", path.c_str()); }, stop_board);
          } catch (...) {
            board_error = std::current_exception();
          }
          std::this_thread::sleep_for(std::chrono::milliseconds(500));  // the capture drains the pty
          stop_capture = true;
        });
        io::CaptureOptions co;
        co.source = io::serial_source(io::PortSpec{es.link}, {});
        co.out_dir = capture;
        co.stop = &stop_capture;
        co.tool_version = kVersion;
        co.duration_s = 120.0;  // a bound in case the board never ends
        co.status = [](const io::CaptureStatus& s) {
          static int ticks = 0;
          if (++ticks % 4 == 0)
            std::fprintf(stderr, "[demo] capture %.0f s: %s, %llu frames, %llu samples\n", s.elapsed_s, s.state.c_str(),
                         static_cast<unsigned long long>(s.stats.frames_good), static_cast<unsigned long long>(s.samples));
        };
        io::CaptureResult cap;
        try {
          cap = io::run_capture(co);
        } catch (...) {
          stop_board = true;
          board.join();
          throw;
        }
        board.join();
        if (board_error) std::rethrow_exception(board_error);
        // The simulator's truth for the errors: the same seed replays it exactly.
        core::ArraySimulator sim(eo.spec);
        const io::DecodedCapture decoded = io::decode_capture(capture);
        {
          io::CsvWriter truth(capture / "truth.csv", {"t_s", "rate_dps_x", "rate_dps_y", "rate_dps_z"});
          std::vector<double> m(static_cast<size_t>(3 * sim.gyro_count()));
          std::array<double, 3> tr{};
          double t = 0;
          size_t k = 0;
          while (sim.next(t, tr, m) && k < decoded.table.samples()) {
            const double row[4] = {decoded.table.t_s[k++], tr[0], tr[1], tr[2]};
            truth.row(row);
          }
          truth.close();
        }
        const auto result = run_report(capture, dir / "report", (capture / "truth.csv").string(), "");
        fmt::print("demo report: {}\n", std::filesystem::absolute(result.index_html).string());
        fmt::print("  link: {} frames over a pty, {} CRC failures; static RMS error (deg/s): raw {:.4f}, mean {:.4f}, kf-sequential {:.4f}\n",
                   cap.stats.frames_good, cap.stats.frames_rejected_crc, result.summary["raw_rms_error"]["static"]["value"].get<double>(),
                   method_value(result.summary, "mean", "static_rms_error"), method_value(result.summary, "kf-sequential", "static_rms_error"));
        fmt::print("  turntable RMS error (deg/s): raw {:.4f}, mean {:.4f}, kf-sequential {:.4f}, kf-dynamic {:.4f}; on-board vs reference RMS {:.2g} deg/s\n",
                   result.summary["raw_rms_error"]["dynamic"]["value"].get<double>(), method_value(result.summary, "mean", "dynamic_rms_error"),
                   method_value(result.summary, "kf-sequential", "dynamic_rms_error"),
                   method_value(result.summary, "kf-dynamic", "dynamic_rms_error"),
                   result.summary["onboard_vs_reference"].is_null() ? NAN : result.summary["onboard_vs_reference"]["rms"]["value"].get<double>());
        return kOk;
      };
    });
  }
}

}  // namespace gyrofuse::app
