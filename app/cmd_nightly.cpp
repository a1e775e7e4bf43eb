// gyrofuse nightly: options, progress and the one call into reports::run_nightly.
#include <fmt/format.h>
#include <unistd.h>

#include <cstdio>

#include "app.hpp"
#include "gyrofuse/reports/nightly.hpp"

namespace gyrofuse::app {

namespace {

/// A progress bar on a terminal, log lines otherwise.
void print_progress(std::size_t done, std::size_t todo, double eta_s) {
  constexpr int kWidth = 30;
  const int filled = todo == 0 ? kWidth : static_cast<int>(kWidth * done / todo);
  const std::string bar = std::string(static_cast<size_t>(filled), '#') + std::string(static_cast<size_t>(kWidth - filled), '.');
  if (::isatty(STDERR_FILENO) == 1) std::fprintf(stderr, "\r\033[K[nightly] [%s] %zu/%zu, ETA %.0f s", bar.c_str(), done, todo, eta_s);
  else std::fprintf(stderr, "[nightly] %zu/%zu done, ETA %.0f s\n", done, todo, eta_s);
}

}  // namespace

void add_nightly_command(CLI::App& app, Runner& run) {
  struct Opts {
    std::string captures, out, spec, promote;
    int jobs = 1;
  };
  auto o = std::make_shared<Opts>();
  CLI::App* c = app.add_subcommand("nightly", "Report every capture under a directory that has no up-to-date report, with trends");
  c->add_option("--captures", o->captures, "Root directory holding capture directories");
  c->add_option("--out", o->out, "Reports directory")->required();
  c->add_option("--jobs", o->jobs, "Captures reported in parallel")->check(CLI::Range(1, 64))->capture_default_str();
  c->add_option("--spec", o->spec, "spec.toml for every capture's verdict");
  c->add_option("--promote-baseline", o->promote, "Make this capture (its name in the index) its board's baseline, then stop");
  c->callback([o, &run] {
    if (o->promote.empty() && o->captures.empty()) throw CLI::RequiredError("--captures");
    run = [o] {
      if (!o->promote.empty()) {
        const std::string board = reports::promote_baseline(o->out, o->promote);
        fmt::print("baseline of {} is now {}\n", board, o->promote);
        return kOk;
      }
      reports::NightlyRequest rq;
      rq.captures_root = o->captures;
      rq.reports_root = o->out;
      rq.spec = o->spec;
      rq.jobs = o->jobs;
      rq.tool_version = kVersion;
      rq.gyrofuse_exe = std::filesystem::read_symlink("/proc/self/exe");
      rq.on_plan = [jobs = o->jobs](std::size_t captures, std::size_t todo) {
        std::fprintf(stderr, "[nightly] %zu captures, %zu up to date, %zu to report with %d jobs\n", captures, captures - todo, todo,
                     jobs);
      };
      rq.progress = print_progress;
      const reports::NightlyOutcome r = reports::run_nightly(rq);
      if (::isatty(STDERR_FILENO) == 1 && r.reported_now > 0) std::fprintf(stderr, "\n");
      fmt::print("nightly: {} captures, {} reported now, {} errors -> {}\n", r.captures, r.reported_now, r.errors,
                 (std::filesystem::path(o->out) / "index.html").string());
      return r.errors ? kBadInput : kOk;
    };
  });
}

}  // namespace gyrofuse::app
