// nightly on Slurm: the plan, the two sbatch calls, the array task, the index job and the wait.
#include <fcntl.h>
#include <fmt/format.h>
#include <poll.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <ctime>
#include <cstring>
#include <fstream>
#include <map>
#include <regex>
#include <sstream>
#include <thread>

#include "gyrofuse/reports/slurm.hpp"
#include "gyrofuse/base/atomic_file.hpp"
#include "gyrofuse/base/error.hpp"
#include "nightly_jobs.hpp"

namespace gyrofuse::reports {

namespace {

namespace fs = std::filesystem;
using nlohmann::json;

struct CommandResult {
  int exit_code = -1;  ///< -1: killed by a signal or not started
  std::string out, err;
};

/// Runs argv[0] from $PATH with stdout and stderr captured.
CommandResult run_command(const std::vector<std::string>& args) {
  int out_pipe[2], err_pipe[2];
  if (::pipe2(out_pipe, O_CLOEXEC) != 0 || ::pipe2(err_pipe, O_CLOEXEC) != 0)
    throw_environment(fmt::format("{}: cannot make a pipe: {}", args[0], std::strerror(errno)));
  const pid_t pid = ::fork();
  if (pid < 0) throw_environment(fmt::format("{}: cannot start a process: {}", args[0], std::strerror(errno)));
  if (pid == 0) {
    ::dup2(out_pipe[1], 1);
    ::dup2(err_pipe[1], 2);
    std::vector<std::string> copy = args;
    std::vector<char*> argv;
    for (auto& a : copy) argv.push_back(a.data());
    argv.push_back(nullptr);
    ::execvp(argv[0], argv.data());
    std::fprintf(stderr, "cannot run %s: %s\n", argv[0], std::strerror(errno));
    ::_exit(127);
  }
  ::close(out_pipe[1]);
  ::close(err_pipe[1]);
  CommandResult r;
  pollfd fds[2] = {{out_pipe[0], POLLIN, 0}, {err_pipe[0], POLLIN, 0}};
  std::string* sinks[2] = {&r.out, &r.err};
  for (int open_fds = 2; open_fds > 0;) {
    if (::poll(fds, 2, -1) < 0 && errno != EINTR) break;
    for (int i = 0; i < 2; ++i) {
      if (fds[i].fd < 0 || fds[i].revents == 0) continue;
      char buf[4096];
      const ssize_t n = ::read(fds[i].fd, buf, sizeof buf);
      if (n > 0) {
        sinks[i]->append(buf, static_cast<size_t>(n));
      } else if (n == 0 || errno != EINTR) {  // end of output, or a read error: stop reading it
        ::close(fds[i].fd);
        fds[i].fd = -1;
        --open_fds;
      }
    }
  }
  int status = 0;
  ::waitpid(pid, &status, 0);
  r.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  return r;
}

std::string trimmed(std::string s) {
  s.erase(s.find_last_not_of(" \t\r\n") + 1);
  s.erase(0, s.find_first_not_of(" \t\r\n"));
  return s;
}

std::string shell_quoted(const std::string& s) {
  std::string out = "'";
  for (char c : s) out += c == '\'' ? std::string("'\\''") : std::string(1, c);
  return out + "'";
}

json read_json_file(const fs::path& p) {
  std::ifstream in(p);
  if (!in) throw_bad_input(fmt::format("{}: cannot read the Slurm batch's plan", p.string()));
  json j = json::parse(in, nullptr, false);
  if (j.is_discarded() || !j.is_object()) throw_bad_input(fmt::format("{}: not a JSON object", p.string()));
  return j;
}

json plan_json(const NightlyRequest& rq, const std::vector<NightlyEntry>& entries, const std::vector<std::size_t>& todo) {
  json tasks = json::array();
  for (std::size_t i : todo) tasks.push_back(entries[i].name);
  return {{"captures_root", fs::absolute(rq.captures_root).string()},
          {"reports_root", fs::absolute(rq.reports_root).string()},
          {"spec", rq.spec.empty() ? "" : fs::absolute(rq.spec).string()},
          {"junit", rq.junit.empty() ? "" : fs::absolute(rq.junit).string()},
          {"tool_version", rq.tool_version},
          {"gyrofuse_exe", fs::absolute(rq.gyrofuse_exe).string()},
          {"tasks", tasks}};
}

NightlyRequest request_of(const json& plan) {
  NightlyRequest rq;
  rq.captures_root = plan.at("captures_root").get<std::string>();
  rq.reports_root = plan.at("reports_root").get<std::string>();
  rq.spec = plan.at("spec").get<std::string>();
  rq.junit = plan.at("junit").get<std::string>();
  rq.tool_version = plan.at("tool_version").get<std::string>();
  rq.gyrofuse_exe = plan.at("gyrofuse_exe").get<std::string>();
  return rq;
}

/// REPORTS/.slurm/<UTC time>-<pid>: one folder per submission.
fs::path new_plan_dir(const fs::path& reports_root) {
  const std::time_t now = std::time(nullptr);
  char stamp[32];
  std::strftime(stamp, sizeof stamp, "%Y%m%dT%H%M%SZ", std::gmtime(&now));
  const fs::path dir = fs::absolute(reports_root) / ".slurm" / fmt::format("{}-{}", stamp, ::getpid());
  create_output_directory(dir);
  return dir;
}

void write_script(const fs::path& path, const std::string& command) {
  write_file_atomically(path, "#!/bin/sh\n# written by gyrofuse nightly --scheduler slurm\nexec " + command + "\n");
  fs::permissions(path, fs::perms::owner_exec | fs::perms::group_exec | fs::perms::others_exec, fs::perm_options::add);
}

std::vector<std::string> sbatch_command(const SlurmOptions& o, const std::string& job_name, const fs::path& plan_dir) {
  std::vector<std::string> args{"sbatch", "--parsable", "--job-name=" + job_name, "--chdir=" + plan_dir.string()};
  if (!o.partition.empty()) args.push_back("--partition=" + o.partition);
  if (!o.time_limit.empty()) args.push_back("--time=" + o.time_limit);
  if (!o.mem.empty()) args.push_back("--mem=" + o.mem);
  args.insert(args.end(), o.sbatch_args.begin(), o.sbatch_args.end());
  return args;
}

/// The job id sbatch --parsable prints ("id" or "id;cluster").
std::string submit(std::vector<std::string> args, const std::string& what) {
  const CommandResult r = run_command(args);
  if (r.exit_code == 127) throw_environment(fmt::format("the {}: {}", what, trimmed(r.err)));
  const std::string id = trimmed(r.out.substr(0, r.out.find(';')));
  if (r.exit_code != 0 || id.empty() || id.find_first_not_of("0123456789") != std::string::npos)
    throw_bad_input(fmt::format("sbatch refused the {} (exit {}): {}", what, r.exit_code, trimmed(r.err + r.out)));
  return id;
}

struct SlurmState {
  std::string state, reason;
};

/// "a|b|c" lines into their fields.
std::vector<std::vector<std::string>> split_rows(const std::string& text) {
  std::vector<std::vector<std::string>> rows;
  std::istringstream lines(text);
  for (std::string line; std::getline(lines, line);) {
    std::vector<std::string> fields;
    std::istringstream parts(line);
    for (std::string f; std::getline(parts, f, '|');) fields.push_back(trimmed(f));
    if (!fields.empty()) rows.push_back(std::move(fields));
  }
  return rows;
}

/// State and reason of each array task by task index: sacct when accounting is kept, else
/// squeue (which forgets a job MinJobAge, 300 s by default, after it ended).
std::map<std::string, SlurmState> task_states(const std::string& array_job) {
  std::map<std::string, SlurmState> states;
  const CommandResult acct = run_command({"sacct", "-n", "-P", "-X", "-j", array_job, "--format=JobID,State,Reason"});
  if (acct.exit_code == 0)
    for (const auto& f : split_rows(acct.out))
      if (f.size() == 3 && f[0].rfind(array_job + "_", 0) == 0) states[f[0].substr(array_job.size() + 1)] = {f[1], f[2]};
  if (!states.empty()) return states;
  const CommandResult queue = run_command({"squeue", "-h", "-r", "-t", "all", "-j", array_job, "-o", "%K|%T|%r"});
  for (const auto& f : split_rows(queue.out))
    if (f.size() == 3) states[f[0]] = {f[1], f[2]};
  return states;
}

/// slurmstepd's own line in a task's output ("*** JOB 8 ON node CANCELLED AT ... DUE TO TIME
/// LIMIT ***"), or empty.
std::string slurmstepd_line(const fs::path& out) {
  std::ifstream in(out);
  std::string line, found;
  while (std::getline(in, line))
    if (line.find("slurmstepd") != std::string::npos && line.find("***") != std::string::npos) found = trimmed(line);
  return found;
}

std::string task_error(const std::string& array_job, std::size_t task, const std::map<std::string, SlurmState>& states,
                       const fs::path& plan_dir, const NightlyEntry& e) {
  const auto it = states.find(std::to_string(task));
  std::string what = it == states.end() ? "has no record in Slurm (cancelled before it started, or purged: keep accounting for its state)" : it->second.state;
  if (it != states.end() && !it->second.reason.empty() && it->second.reason != "None") what += " (" + it->second.reason + ")";
  std::string detail = slurmstepd_line(plan_dir / fmt::format("task_{}.out", task));
  const fs::path log = e.report_dir.string() + ".log";
  if (detail.empty()) detail = fs::exists(log) ? last_error_line(log) : "the task never ran";
  return fmt::format("Slurm task {}_{} {}: {}", array_job, task, what, detail);
}

/// A job that neither squeue nor sacct reports for this long is lost (a controller restarted
/// without its state, say), s.
constexpr double kForgottenJobS = 300.0;

bool is_terminal(const std::string& state) {
  static const char* kEnded[] = {"COMPLETED", "FAILED", "CANCELLED", "TIMEOUT", "NODE_FAIL", "PREEMPTED", "OUT_OF_MEMORY",
                                 "BOOT_FAIL", "DEADLINE"};
  const std::string word = state.substr(0, state.find(' '));  // sacct writes "CANCELLED by 0"
  return std::any_of(std::begin(kEnded), std::end(kEnded), [&](const char* s) { return word == s; });
}

/// The job's state, "" while Slurm does not know it (yet, or any more).
SlurmState job_state(const std::string& job) {
  const CommandResult queue = run_command({"squeue", "-h", "-t", "all", "-j", job, "-o", "%T|%r"});
  if (const auto rows = split_rows(queue.out); queue.exit_code == 0 && !rows.empty() && rows[0].size() == 2)
    return {rows[0][0], rows[0][1]};
  const CommandResult acct = run_command({"sacct", "-n", "-P", "-X", "-j", job, "--format=State,Reason"});
  if (const auto rows = split_rows(acct.out); acct.exit_code == 0 && !rows.empty() && rows[0].size() == 2)
    return {rows[0][0], rows[0][1]};
  return {};
}

/// The array, then the index job that depends on it; their ids go into the plan (jobs.json) so
/// that a later submission can tell the batch is still in flight.
void submit_jobs(const NightlyRequest& rq, const SlurmOptions& o, std::size_t tasks, SlurmBatch& batch) {
  const std::string exe = shell_quoted(fs::absolute(rq.gyrofuse_exe).string()), plan = shell_quoted(batch.plan_dir.string());
  write_script(batch.plan_dir / "task.sh", exe + " nightly --slurm-task " + plan + " --task-index \"$SLURM_ARRAY_TASK_ID\"");
  auto array = sbatch_command(o, "gyrofuse-nightly", batch.plan_dir);
  array.insert(array.end(), {fmt::format("--array=0-{}", tasks - 1), "--output=task_%a.out", "task.sh"});
  batch.array_job = submit(array, "job array");
  write_script(batch.plan_dir / "index.sh", exe + " nightly --slurm-index " + plan + " --array-job " + batch.array_job);
  auto index = sbatch_command(o, "gyrofuse-nightly-index", batch.plan_dir);
  index.insert(index.end(), {"--dependency=afterany:" + batch.array_job, "--output=index.out", "index.sh"});
  batch.index_job = submit(index, "index job");
  write_file_atomically(batch.plan_dir / "jobs.json",
                            json({{"array_job", batch.array_job}, {"index_job", batch.index_job}}).dump(2) + "\n");
}

/// Removes from `todo` the captures of earlier batches whose index job Slurm still runs or
/// queues, so that an overlapping submission (tonight's cron while last night's batch runs)
/// does not report them twice into the same .partial directories.
void drop_in_flight(const fs::path& reports_root, const std::vector<NightlyEntry>& entries, std::vector<std::size_t>& todo) {
  std::error_code ec;
  for (const auto& d : fs::directory_iterator(reports_root / ".slurm", ec)) {
    if (fs::exists(d.path() / "outcome.json") || !fs::exists(d.path() / "jobs.json")) continue;
    const json jobs = json::parse(std::ifstream(d.path() / "jobs.json"), nullptr, false);
    const json plan = json::parse(std::ifstream(d.path() / "plan.json"), nullptr, false);
    if (!jobs.is_object() || !plan.is_object() || !jobs["index_job"].is_string() || !plan["tasks"].is_array()) continue;
    const SlurmState s = job_state(jobs["index_job"].get<std::string>());
    if (s.state.empty() || is_terminal(s.state)) continue;
    const auto tasks = plan["tasks"].get<std::vector<std::string>>();
    std::erase_if(todo, [&](std::size_t i) { return std::find(tasks.begin(), tasks.end(), entries[i].name) != tasks.end(); });
  }
}

}  // namespace

void check_slurm_options(const SlurmOptions& o) {
  static const std::regex time_form(R"(^(UNLIMITED|INFINITE|\d+(:\d{1,2}){0,2}|\d+-\d{1,2}(:\d{1,2}){0,2})$)");
  static const std::regex mem_form(R"(^[1-9]\d*[KMGT]?$)");
  if (!o.time_limit.empty() && (!std::regex_match(o.time_limit, time_form) || o.time_limit.find_first_not_of("0:-") == std::string::npos))
    throw_bad_input(fmt::format("--time-limit '{}': not a Slurm time limit above zero (MM, MM:SS, HH:MM:SS, D-HH[:MM[:SS]])",
                                    o.time_limit));
  if (!o.mem.empty() && !std::regex_match(o.mem, mem_form))
    throw_bad_input(fmt::format("--mem '{}': not a Slurm memory size (a positive number with K, M, G or T)", o.mem));
}

SlurmBatch submit_nightly_slurm(const NightlyRequest& rq, const SlurmOptions& o) {
  check_slurm_options(o);
  std::vector<NightlyEntry> entries = find_captures(rq.captures_root, rq.reports_root);
  create_output_directory(rq.reports_root);
  std::vector<std::size_t> todo = entries_to_report(entries, rq);
  const std::size_t before = todo.size();
  drop_in_flight(rq.reports_root, entries, todo);
  SlurmBatch batch{entries.size(), todo.size(), before - todo.size(), "", "", ""};
  if (rq.on_plan) rq.on_plan(entries.size(), todo.size());
  if (todo.empty()) {
    if (batch.in_flight == 0) write_batch_index(rq, entries);  // else the batch in flight writes it
    return batch;
  }
  batch.plan_dir = new_plan_dir(rq.reports_root);
  for (std::size_t i : todo) fs::remove(entries[i].report_dir.string() + ".log");  // a task that never runs leaves none
  write_file_atomically(batch.plan_dir / "plan.json", plan_json(rq, entries, todo).dump(2) + "\n");
  submit_jobs(rq, o, todo.size(), batch);
  return batch;
}

bool run_slurm_task(const fs::path& plan_dir, std::size_t task) {
  const json plan = read_json_file(plan_dir / "plan.json");
  const json& tasks = plan.at("tasks");
  if (task >= tasks.size())
    throw_bad_input(fmt::format("{}: task {} of a plan with {} tasks", (plan_dir / "plan.json").string(), task, tasks.size()));
  const NightlyRequest rq = request_of(plan);
  // The task's entry as find_captures makes it (a day of a capture has its window).
  const std::string name = tasks[task].get<std::string>();
  const std::vector<NightlyEntry> entries = capture_entries(rq.captures_root, rq.reports_root, rq.captures_root / capture_of_entry(name));
  const auto found = std::find_if(entries.begin(), entries.end(), [&](const NightlyEntry& x) { return x.name == name; });
  if (found == entries.end()) throw_bad_input(fmt::format("{}: task {} names '{}', which is no capture under {}", (plan_dir / "plan.json").string(), task, name, rq.captures_root.string()));
  NightlyEntry e = *found;
  fs::remove_all(partial_dir(e));
  const Job job = report_job(rq, e);
  run_jobs(std::span<const Job>(&job, 1), 1, [&](std::size_t, int code) { publish(e, code); });
  return e.summary.has_value();
}

NightlyOutcome finish_slurm_batch(const fs::path& plan_dir, const std::string& array_job) {
  const json plan = read_json_file(plan_dir / "plan.json");
  const NightlyRequest rq = request_of(plan);
  std::vector<NightlyEntry> entries = find_captures(rq.captures_root, rq.reports_root);
  const std::vector<std::size_t> missing = entries_to_report(entries, rq);
  const auto tasks = plan.at("tasks").get<std::vector<std::string>>();
  const auto states = task_states(array_job);
  std::size_t failed_tasks = 0;
  for (std::size_t i : missing) {
    const auto t = std::find(tasks.begin(), tasks.end(), entries[i].name);
    if (t == tasks.end()) {
      entries[i].error = "not in this Slurm batch (new since its submission, or left to an earlier batch in flight): run nightly again";
      continue;
    }
    entries[i].error = task_error(array_job, static_cast<std::size_t>(t - tasks.begin()), states, plan_dir, entries[i]);
    ++failed_tasks;
  }
  write_batch_index(rq, entries);
  const NightlyOutcome out = count_outcome(entries, tasks.size() - failed_tasks);
  write_file_atomically(plan_dir / "outcome.json",
                            json({{"captures", out.captures}, {"reported_now", out.reported_now}, {"errors", out.errors}}).dump(2) + "\n");
  return out;
}

NightlyOutcome wait_for_slurm_batch(const SlurmBatch& batch) {
  if (batch.index_job.empty()) return {batch.captures, 0, 0};
  const fs::path outcome = batch.plan_dir / "outcome.json";  // the index job's last write
  constexpr double kTickS = 0.25;
  SlurmState s;
  for (double waited_s = 0.0, next_poll_s = kTickS, interval_s = kTickS, unknown_s = 0.0; !fs::exists(outcome); waited_s += kTickS) {
    std::this_thread::sleep_for(std::chrono::duration<double>(kTickS));
    if (waited_s < next_poll_s) continue;
    s = job_state(batch.index_job);
    if (is_terminal(s.state)) break;
    unknown_s = s.state.empty() ? unknown_s + interval_s : 0.0;
    if (unknown_s > kForgottenJobS)
      throw_bad_input(fmt::format("Slurm has not known index job {} for {:.0f} s (squeue and sacct)", batch.index_job, unknown_s));
    interval_s = std::min(5.0, interval_s * 1.5);
    next_poll_s = waited_s + interval_s;
  }
  if (fs::exists(outcome)) {
    const json o = read_json_file(outcome);
    return {o.at("captures").get<std::size_t>(), o.at("reported_now").get<std::size_t>(), o.at("errors").get<std::size_t>()};
  }
  throw_bad_input(fmt::format("Slurm index job {} ended {} ({}) without writing the index; its output: {}", batch.index_job,
                                  s.state, s.reason, (batch.plan_dir / "index.out").string()));
}

}  // namespace gyrofuse::reports
