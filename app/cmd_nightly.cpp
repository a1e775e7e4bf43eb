// gyrofuse nightly: options, progress and the one call into reports::run_nightly.
#include <fmt/format.h>
#include <unistd.h>

#include <cstdio>

#include "app.hpp"
#include "gyrofuse/reports/nightly.hpp"
#include "gyrofuse/reports/slurm.hpp"
#include "gyrofuse/base/error.hpp"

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

struct NightlyOpts {
  std::string captures, out, spec, junit, promote, scheduler = "local";
  int jobs = 1;
  reports::SlurmOptions slurm;
  bool wait = false;
  std::string slurm_task_plan, slurm_index_plan, array_job;
  std::size_t task_index = 0;
};

reports::NightlyRequest nightly_request(const NightlyOpts& o) {
  reports::NightlyRequest rq;
  rq.captures_root = o.captures;
  rq.reports_root = o.out;
  rq.spec = o.spec;
  rq.junit = o.junit;
  rq.jobs = o.jobs;
  rq.tool_version = kVersion;
  rq.gyrofuse_exe = std::filesystem::read_symlink("/proc/self/exe");
  rq.on_plan = [&o](std::size_t captures, std::size_t todo) {
    std::fprintf(stderr, "[nightly] %zu captures, %zu up to date, %zu to report %s\n", captures, captures - todo, todo,
                 o.scheduler == "slurm" ? "through Slurm" : fmt::format("with {} jobs", o.jobs).c_str());
  };
  return rq;
}

int print_outcome(const reports::NightlyOutcome& r, const std::string& out) {
  fmt::print("nightly: {} captures, {} reported now, {} errors -> {}\n", r.captures, r.reported_now, r.errors,
             (std::filesystem::path(out) / "index.html").string());
  return r.errors ? kBadInput : kOk;
}

int run_local(const NightlyOpts& o) {
  reports::NightlyRequest rq = nightly_request(o);
  rq.progress = print_progress;
  const reports::NightlyOutcome r = reports::run_nightly(rq);
  if (::isatty(STDERR_FILENO) == 1 && r.reported_now > 0) std::fprintf(stderr, "\n");
  return print_outcome(r, o.out);
}

int run_slurm(const NightlyOpts& o) {
  const reports::SlurmBatch b = reports::submit_nightly_slurm(nightly_request(o), o.slurm);
  if (b.in_flight > 0) fmt::print("slurm: {} captures left to an earlier batch still in flight\n", b.in_flight);
  if (b.array_job.empty() && b.in_flight > 0) return kOk;
  if (b.array_job.empty()) return print_outcome({b.captures, 0, 0}, o.out);
  fmt::print("slurm: array job {} ({} tasks), index job {} (afterany:{}); plan {}\n", b.array_job, b.tasks, b.index_job,
             b.array_job, b.plan_dir.string());
  std::fflush(stdout);
  return o.wait ? print_outcome(reports::wait_for_slurm_batch(b), o.out) : kOk;
}

/// The two commands the Slurm jobs run (task.sh and index.sh in the plan).
int run_slurm_job(const NightlyOpts& o) {
  if (!o.slurm_task_plan.empty()) return reports::run_slurm_task(o.slurm_task_plan, o.task_index) ? kOk : kBadInput;
  const reports::NightlyOutcome r = reports::finish_slurm_batch(o.slurm_index_plan, o.array_job);
  fmt::print("nightly: {} captures, {} reported by the array, {} errors\n", r.captures, r.reported_now, r.errors);
  return kOk;
}

void add_slurm_options(CLI::App& c, NightlyOpts& o) {
  c.add_option("--scheduler", o.scheduler, "Where the reports run: local (--jobs child processes) or slurm (a job array)")
      ->check(CLI::IsMember({"local", "slurm"}))
      ->capture_default_str();
  c.add_option("--partition", o.slurm.partition, "Slurm partition (default: the cluster's)");
  c.add_option("--time-limit", o.slurm.time_limit, "Slurm time limit per report: MM, HH:MM:SS or D-HH:MM:SS");
  c.add_option("--mem", o.slurm.mem, "Slurm memory per report, e.g. 4G");
  c.add_option("--sbatch-arg", o.slurm.sbatch_args, "Extra sbatch argument (repeat for several), e.g. --sbatch-arg=--account=gnc")
      ->allow_extra_args(false);
  c.add_flag("--wait", o.wait, "With slurm: wait for the batch and exit with its status (else return once submitted)");
  const char* internal = "";  // hidden: the commands of the batch's own jobs
  c.add_option("--slurm-task", o.slurm_task_plan, "plan directory of the array task")->group(internal);
  c.add_option("--task-index", o.task_index, "the array task's index")->group(internal);
  c.add_option("--slurm-index", o.slurm_index_plan, "plan directory of the index job")->group(internal);
  c.add_option("--array-job", o.array_job, "the array's job id")->group(internal);
}

}  // namespace

void add_nightly_command(CLI::App& app, Runner& run) {
  auto o = std::make_shared<NightlyOpts>();
  CLI::App* c = app.add_subcommand("nightly", "Report every capture under a directory that has no up-to-date report, with trends");
  c->add_option("--captures", o->captures, "Root directory holding capture directories");
  c->add_option("--out", o->out, "Reports directory");
  c->add_option("--jobs", o->jobs, "Captures reported in parallel (local scheduler)")->check(CLI::Range(1, 64))->capture_default_str();
  c->add_option("--spec", o->spec, "spec.toml for every capture's verdict");
  c->add_option("--junit", o->junit, "Also write the batch as JUnit XML (one suite per capture) to this file");
  c->add_option("--promote-baseline", o->promote, "Make this capture (its name in the index) its board's baseline, then stop");
  add_slurm_options(*c, *o);
  c->callback([o, &run] {
    if (!o->slurm_task_plan.empty() || !o->slurm_index_plan.empty()) {
      run = [o] { return run_slurm_job(*o); };
      return;
    }
    if (o->out.empty()) throw CLI::RequiredError("--out");
    if (o->promote.empty() && o->captures.empty()) throw CLI::RequiredError("--captures");
    if (o->scheduler == "slurm") {
      try {
        reports::check_slurm_options(o->slurm);
      } catch (const Error& e) {
        throw CLI::ValidationError(e.what());
      }
    }
    run = [o]() -> int {
      if (!o->promote.empty()) {
        const std::string board = reports::promote_baseline(o->out, o->promote);
        fmt::print("baseline of {} is now {}\n", board, o->promote);
        return kOk;
      }
      return o->scheduler == "slurm" ? run_slurm(*o) : run_local(*o);
    };
  });
}

}  // namespace gyrofuse::app
