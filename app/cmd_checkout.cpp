// checkout: one board (OUT/capture, OUT/report) or a bench of several (OUT/<serial>/..., bench.json,
// index.html), each against the spec given or the shipped spec for the part it announces.
#include <fmt/format.h>

#include <memory>

#include "app.hpp"
#include "gyrofuse/reports/bench.hpp"
#include "gyrofuse/reports/junit.hpp"
#include "gyrofuse/reports/workflows.hpp"

namespace gyrofuse::app {

namespace {

struct CheckoutOptions {
  std::vector<std::string> ports, usbs;
  std::string bench, out, duration, spec, junit;
  int baud = 921600, jobs = 0;
  bool live = false, keep_going = false;
  double live_interval_s = 10.0;
};

reports::SpecRule spec_rule(const CheckoutOptions& o) {
  reports::SpecRule rule;
  rule.none = o.spec == "none";
  if (!rule.none) rule.spec = o.spec;
  rule.shipped_dir = assets_dir() / "specs";
  return rule;
}

/// The links in the order given: bench.toml's boards, or every --port then every --usb.
std::vector<reports::BenchLink> bench_links(const CheckoutOptions& o) {
  std::vector<reports::BenchLink> links;
  if (!o.bench.empty()) {
    links = reports::read_bench(o.bench);
  } else {
    for (const auto& p : o.ports) links.push_back({"", p, "", o.baud, {}});
    for (const auto& u : o.usbs) links.push_back({"", "", u, o.baud, {}});
  }
  for (const auto& l : links) check_link_options({l.port, l.usb, l.baud});
  reports::name_links(links);
  return links;
}

int run_single(const CheckoutOptions& o, const reports::BenchLink& l) {
  reports::CheckoutRequest rq;
  rq.capture = capture_options_cli();
  rq.capture.source = link_source({l.port, l.usb, l.baud});
  rq.capture.duration_s = parse_duration_s(o.duration, "--duration");
  rq.capture.keep_going = o.keep_going;
  rq.out_dir = o.out;
  rq.spec = spec_rule(o);
  rq.tool_version = kVersion;
  rq.progress = stage_printer();
  rq.live = live_options(o.live ? (std::filesystem::path(o.out) / "live").string() : "", o.live_interval_s);
  const reports::CheckoutResult r = reports::run_checkout(rq);
  end_progress_line();
  const int stored = print_capture_summary(r.capture, rq.out_dir / "capture");
  fmt::print("report: {}\nspec: {}\n", r.report.index_html.string(), r.spec.note);
  if (!r.report.verdict) fmt::print("verdict: NO SPEC (no limits checked)\n");
  else print_verdict(*r.report.verdict);
  const std::string serial = r.capture.board ? r.capture.board->serial : "";
  write_junit_if_asked(o.junit, r.report, "checkout of " + (serial.empty() ? o.out : serial));
  return stored != kOk ? stored : verdict_code(r.report);
}

int run_bench(const CheckoutOptions& o, std::vector<reports::BenchLink> links) {
  reports::BenchRequest rq;
  rq.capture = capture_options_cli();
  rq.capture.status = nullptr;  // the bench logs one line for all links instead
  rq.capture.duration_s = parse_duration_s(o.duration, "--duration");
  rq.capture.keep_going = o.keep_going;
  for (const auto& l : links) rq.sources.push_back(link_source({l.port, l.usb, l.baud}));
  rq.links = std::move(links);
  rq.out_dir = o.out;
  rq.spec = spec_rule(o);
  rq.tool_version = kVersion;
  rq.gyrofuse_exe = std::filesystem::read_symlink("/proc/self/exe");
  rq.jobs = o.jobs;
  if (o.live) rq.live_interval_s = o.live_interval_s;
  rq.log = [](const std::string& line) { std::fprintf(stderr, "[bench] %s\n", line.c_str()); };
  const reports::BenchResult r = reports::run_bench(rq);
  for (const auto& b : r.boards)
    fmt::print("{}: {} ({} good frames) -> {}\n", b.serial.empty() ? b.link.name : b.serial, b.result(), b.capture.stats.frames_good,
               b.dir.string());
  fmt::print("bench: {}\n", r.index_html.string());
  if (!o.junit.empty()) {
    reports::write_bench_junit(o.junit, r);
    fmt::print("junit: {}\n", o.junit);
  }
  if (r.any_failed()) return kVerdictFail;
  return r.any_without_frames() ? kLinkError : kOk;
}

}  // namespace

void add_checkout_command(CLI::App& app, Runner& run) {
  auto o = std::make_shared<CheckoutOptions>();
  CLI::App* c = app.add_subcommand("checkout", "Capture one board or a bench of several, report each and give PASS/FAIL verdicts (exit 0 PASS, 1 FAIL)");
  auto* port = c->add_option("--port", o->ports, "Path, /dev/serial/by-id/..., or usb:VID:PID[:SERIAL] of a USB-serial adapter; repeat for a bench");
  auto* usb = c->add_option("--usb", o->usbs, "VID:PID[:SERIAL] of a vendor-class bulk device (libusb); repeat for a bench");
  c->add_option("--bench", o->bench, "bench.toml: [[board]] tables with port or usb, and name, baud, spec")->excludes(port)->excludes(usb);
  c->add_option("--baud", o->baud, "Baud rate, up to 4000000")->check(CLI::Range(50, 4000000))->capture_default_str();
  c->add_option("--duration", o->duration, "Capture length: seconds, or with s, m or h")->required();
  c->add_option("--out", o->out, "Directory for capture/ and report/ (a bench: one folder per board)")->required();
  c->add_option("--spec", o->spec, "spec.toml with the limits (assets/specs/); 'none' for no verdict; default: the shipped spec for the board's announced part");
  c->add_option("--jobs", o->jobs, "A bench's reports at once (default: the machine's cores)")->check(CLI::Range(1, 256));
  c->add_flag("--live", o->live, "Keep a live page of the capture in OUT/live/index.html");
  add_junit_option(*c, o->junit);
  c->add_flag("--keep-going", o->keep_going, "When the disk refuses a write (full), keep reading and retry instead of stopping");
  c->add_option("--live-interval", o->live_interval_s, "Seconds between refreshes of the live page")
      ->check(CLI::Range(1.0, 3600.0))
      ->capture_default_str();
  c->callback([o, &run] {
    if (o->ports.empty() && o->usbs.empty() && o->bench.empty()) throw CLI::RequiredError("--port, --usb or --bench");
    auto links = bench_links(*o);
    run = [o, links] { return links.size() == 1 && o->bench.empty() ? run_single(*o, links.front()) : run_bench(*o, links); };
  });
}

}  // namespace gyrofuse::app
