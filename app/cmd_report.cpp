// report, checkout and demo: options, progress and one call each into reports/workflows.hpp.
#include <fmt/format.h>
#include <unistd.h>

#include <chrono>
#include <memory>
#include <set>
#include <cstdio>

#include "app.hpp"
#include "gyrofuse/reports/junit.hpp"
#include "gyrofuse/reports/live.hpp"
#include "gyrofuse/reports/workflows.hpp"

namespace gyrofuse::app {

reports::ProgressFn stage_printer() {
  const bool tty = ::isatty(STDERR_FILENO) == 1;
  const auto start = std::chrono::steady_clock::now();
  auto seen = std::make_shared<std::set<std::string>>();
  return [tty, start, seen](std::string_view stage, std::string_view note) {
    const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    if (tty)
      std::fprintf(stderr, "\r\033[K[report %5.1f s] %-10.*s %.*s", s, static_cast<int>(stage.size()), stage.data(),
                   static_cast<int>(note.size()), note.data());
    else if (seen->insert(std::string(stage)).second)
      std::fprintf(stderr, "[report %.1f s] %.*s: %.*s\n", s, static_cast<int>(stage.size()), stage.data(),
                   static_cast<int>(note.size()), note.data());
    std::fflush(stderr);
  };
}

void end_progress_line() {
  if (::isatty(STDERR_FILENO) == 1) std::fprintf(stderr, "\n");
}

namespace {
const char* check_word(const reports::Check& c) { return !c.judged ? "not checked" : c.pass ? "pass" : "FAIL"; }
}  // namespace

void print_verdict(const reports::Verdict& v) {
  fmt::print("verdict: {}\n", v.pass ? "PASS" : "FAIL");
  for (const auto& c : v.checks) fmt::print("  {} {}\n", check_word(c), c.text);
}

int verdict_code(const reports::ReportResult& r) { return r.verdict && !r.verdict->pass ? kVerdictFail : kOk; }

namespace {

double method_value(const nlohmann::json& summary, const std::string& method, const char* key) {
  for (const auto& m : summary["methods"])
    if (m["method"] == method && !m[key]["value"].is_null()) return m[key]["value"].get<double>();
  return NAN;
}

double value_of(const nlohmann::json& j) { return j.is_object() && !j["value"].is_null() ? j["value"].get<double>() : NAN; }

/// The demo's answer first: the verdict against the preset's spec, with every check.
void print_demo(const reports::DemoResult& r) {
  const nlohmann::json& s = r.report.summary;
  const reports::Verdict& v = *r.report.verdict;
  fmt::print("demo verdict: {} against \"{}\" ({}){}\n", v.pass ? "PASS" : "FAIL", s["spec"]["name"].get<std::string>(),
             s["spec"]["path"].get<std::string>(),
             v.not_judged() ? fmt::format(", {} limit(s) out of reach of a 400 s capture not checked", v.not_judged()) : "");
  for (const auto& c : v.checks) fmt::print("  {} {}\n", check_word(c), c.text);
  fmt::print("demo report: {}\n", std::filesystem::absolute(r.report.index_html).string());
  fmt::print("  link: {} frames over a pty, {} CRC failures; static RMS error (deg/s): raw {:.4f}, mean {:.4f}, kf-sequential {:.4f}\n",
             r.capture.stats.frames_good, r.capture.stats.frames_rejected_crc, value_of(s["raw_rms_error"]["static"]),
             method_value(s, "mean", "static_rms_error"), method_value(s, "kf-sequential", "static_rms_error"));
  fmt::print("  turntable RMS error (deg/s): raw {:.4f}, mean {:.4f}, kf-sequential {:.4f}, kf-dynamic {:.4f}; on-board vs reference "
             "RMS {:.2g} deg/s\n",
             value_of(s["raw_rms_error"]["dynamic"]), method_value(s, "mean", "dynamic_rms_error"),
             method_value(s, "kf-sequential", "dynamic_rms_error"), method_value(s, "kf-dynamic", "dynamic_rms_error"),
             s["onboard_vs_reference"].is_null() ? NAN : value_of(s["onboard_vs_reference"]["rms"]));
}

}  // namespace

void write_junit_if_asked(const std::string& path, const reports::ReportResult& r, const std::string& suite) {
  if (path.empty()) return;
  reports::write_junit(path, {reports::junit_suite(r.summary, suite)});
  fmt::print("junit: {}\n", path);
}

void add_junit_option(CLI::App& c, std::string& path) {
  c.add_option("--junit", path, "Also write JUnit XML for CI servers: a test case per spec limit, the link and the on-board check");
}

namespace {

void add_report_command(CLI::App& app, Runner& run) {
  auto in = std::make_shared<reports::ReportInputs>();
  auto junit = std::make_shared<std::string>();
  CLI::App* c = app.add_subcommand("report", "Reprocess a capture with every method and write an HTML/PNG/JSON report");
  c->add_option("INPUT", in->input, "Capture directory or generic CSV")->required();
  c->add_option("--out", in->out_dir, "Report directory")->required();
  c->add_option("--truth", in->truth, "Truth CSV t_s,rate_dps_x,rate_dps_y,rate_dps_z");
  c->add_option("--model", in->model, "model.json; wins over a capture's housekeeping model; identified when neither");
  c->add_option("--spec", in->spec, "spec.toml with the limits for a verdict (assets/specs/)");
  c->add_option("--from", in->from, "Report from this time: ISO-8601 UTC with a Z (a capture), or seconds from the start");
  c->add_option("--to", in->to, "Report up to (not including) this time, same forms; beyond what is written: up to now");
  c->add_option("--scale", in->render_scale, "Figure scale: 1 for 1600x900, 2 for 3200x1800")->check(CLI::Range(1, 2))->capture_default_str();
  add_csv_options(*c, in->csv);
  add_junit_option(*c, *junit);
  c->callback([in, junit, &run] {
    run = [in, junit] {
      in->tool_version = kVersion;
      in->progress = stage_printer();
      const reports::ReportResult result = reports::report_input(*in);
      end_progress_line();
      fmt::print("report: {}\n", result.index_html.string());
      write_junit_if_asked(*junit, result, in->input.lexically_normal().string());
      if (result.verdict) print_verdict(*result.verdict);
      return verdict_code(result);
    };
  });
}

void add_demo_command(CLI::App& app, Runner& run) {
  auto out = std::make_shared<std::string>("demo-out");
  CLI::App* c = app.add_subcommand("demo", "Emulate a six-gyro L3G4200D board over a pty, capture it and check it against its spec");
  c->add_option("--out", *out, "Output directory")->capture_default_str();
  c->callback([out, &run] {
    run = [out] {
      reports::DemoRequest rq;
      rq.out_dir = *out;
      rq.preset = resolve_preset("l3g4200d-array");
      rq.turntable = assets_dir() / "profiles" / "turntable-demo.csv";
      rq.spec = assets_dir() / "specs" / "l3g4200d-board.toml";
      rq.tool_version = kVersion;
      rq.log = [](const std::string& line) { std::fprintf(stderr, "[demo] %s\n", line.c_str()); };
      rq.progress = stage_printer();
      const reports::DemoResult r = reports::run_demo(rq);
      end_progress_line();
      print_demo(r);
      return verdict_code(r.report);
    };
  });
}

void add_live_page_command(CLI::App& app, Runner& run) {
  auto o = std::make_shared<reports::LivePageOptions>();
  CLI::App* c = app.add_subcommand("live-page", "Write the live page of a capture once (capture --live runs it every interval)");
  c->add_option("CAPTURE", o->capture_dir, "Capture directory, possibly still being written")->required();
  c->add_option("--out", o->live_dir, "Directory of the page")->required();
  c->add_option("--refresh", o->refresh_s, "Reload interval the page asks of the browser, s")->check(CLI::Range(1.0, 3600.0))->capture_default_str();
  c->add_option("--window", o->window_s, "Span of the traces, s")->check(CLI::Range(1.0, 3600.0))->capture_default_str();
  c->callback([o, &run] {
    run = [o] {
      reports::write_live_page(*o);
      return kOk;
    };
  });
}

}  // namespace

void add_report_commands(CLI::App& app, Runner& run) {
  add_report_command(app, run);
  add_live_page_command(app, run);
  add_checkout_command(app, run);
  add_demo_command(app, run);
}

}  // namespace gyrofuse::app
