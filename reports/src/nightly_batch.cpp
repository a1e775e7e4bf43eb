// The nightly batch: which captures need a report, a pool of child processes that report them,
// and the swap of each finished report into place.
#include <fcntl.h>
#include <fmt/format.h>
#include <sys/wait.h>
#include <sys/stat.h>
#include <sys/file.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstring>
#include <ctime>
#include <fstream>

#include "gyrofuse/reports/html.hpp"
#include "gyrofuse/reports/nightly.hpp"
#include "nightly_jobs.hpp"
#include "gyrofuse/link/capture.hpp"
#include "gyrofuse/link/archive.hpp"
#include "gyrofuse/base/atomic_file.hpp"
#include "gyrofuse/base/error.hpp"
#include "gyrofuse/base/utc.hpp"

namespace gyrofuse::reports {

namespace {

namespace fs = std::filesystem;
using nlohmann::json;

json read_summary(const fs::path& dir) {
  std::ifstream in(dir / "summary.json");
  if (!in) return json();
  return json::parse(in, nullptr, false);
}

pid_t spawn(const Job& job) {
  const pid_t pid = ::fork();
  if (pid < 0) throw_environment(fmt::format("{}: cannot start a report process: {}", job.argv.front(), std::strerror(errno)));
  if (pid != 0) return pid;
  const int fd = ::open(job.log.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd >= 0) {
    ::dup2(fd, 1);
    ::dup2(fd, 2);
  }
  std::vector<std::string> args = job.argv;
  std::vector<char*> argv;
  for (auto& a : args) argv.push_back(a.data());
  argv.push_back(nullptr);
  ::execv(argv[0], argv.data());
  ::_exit(127);
}

int exit_code(int status) { return WIFEXITED(status) ? WEXITSTATUS(status) : kJobKilled; }

/// Codes of `gyrofuse report` that leave a complete report: 0, and 1 (verdict FAIL).
bool report_written(int code, const NightlyEntry& e) {
  return (code == 0 || code == 1) && fs::exists(partial_dir(e) / "summary.json");
}

}  // namespace

std::string day_entry_name(const std::string& capture, const std::string& date) { return capture + "@" + date; }

std::string capture_of_entry(const std::string& name) {
  const std::size_t at = name.rfind('@');
  if (at == std::string::npos) return name;
  const std::string date = name.substr(at + 1);
  const bool is_date = date.size() == 10 && date[4] == '-' && date[7] == '-' &&
                       std::all_of(date.begin(), date.end(), [](char c) { return c == '-' || (c >= '0' && c <= '9'); });
  return is_date ? name.substr(0, at) : name;
}

fs::path partial_dir(const NightlyEntry& e) { return e.report_dir.string() + ".partial"; }

std::string last_error_line(const fs::path& log) {
  std::ifstream in(log);
  std::string line, last = "report failed";
  while (std::getline(in, line))
    if (line.find("error") != std::string::npos) last = line;
  return last;
}

void publish(NightlyEntry& e, int code) {
  if (report_written(code, e)) {
    fs::remove_all(e.report_dir);
    fs::rename(partial_dir(e), e.report_dir);
    e.summary = read_summary(e.report_dir);
  } else {
    fs::remove_all(partial_dir(e));
    e.error = last_error_line(e.report_dir.string() + ".log");
  }
}

namespace {

constexpr std::int64_t kDay_s = 86400;

/// The receive times of an archive's first and last records, s since the epoch (UTC).
std::optional<std::pair<std::int64_t, std::int64_t>> utc_span_s(const fs::path& archive) {
  std::optional<std::int64_t> first;
  std::int64_t last = 0;
  try {
    (void)link::read_archive_volumes(archive, [&](const link::ArchiveRecord& r) {
      if (!first) first = r.utc_ns / 1'000'000'000;
      last = r.utc_ns / 1'000'000'000;
    });
  } catch (const Error&) {
    return std::nullopt;  // unreadable: reported whole, where its report says why
  }
  if (!first) return std::nullopt;
  return std::pair{*first, last};
}

/// The entries of one capture: its complete UTC days when it spans more than a day, or is
/// still being written (then the days before today), else the whole capture. The days come
/// from the archive's own receive times, so a copied capture keeps them.
void add_entries(const fs::path& root, const fs::path& reports_root, const fs::path& dir, std::vector<NightlyEntry>& entries) {
  NightlyEntry whole;
  whole.capture = whole.name = fs::relative(dir, root).string();
  whole.report_dir = reports_root / report_name(whole.name);
  const fs::path archive = dir / link::kArchiveName;
  std::error_code ec;
  if (!fs::is_regular_file(archive, ec)) return entries.push_back(whole);  // a FIFO or worse: its report says why
  const bool writing = link::archive_is_being_written(archive);
  const auto span = utc_span_s(archive);
  if (!span || (!writing && span->second - span->first <= kDay_s)) return entries.push_back(whole);
  const auto [start, end] = *span;
  const std::int64_t last = writing ? static_cast<std::int64_t>(std::time(nullptr)) : end + 1;
  for (std::int64_t day = start - start % kDay_s; day < last; day += kDay_s) {
    if (writing && day + kDay_s > last) break;  // today is not complete
    NightlyEntry e = whole;
    e.day = format_utc_date(static_cast<double>(day));
    e.name = day_entry_name(whole.capture, e.day);
    e.from_s = static_cast<double>(std::max<std::int64_t>(0, day - start));
    e.to_s = static_cast<double>(day + kDay_s - start);
    e.report_dir = reports_root / report_name(e.name);
    entries.push_back(e);
  }
}

}  // namespace

std::vector<NightlyEntry> capture_entries(const fs::path& root, const fs::path& reports_root, const fs::path& dir) {
  std::vector<NightlyEntry> entries;
  add_entries(root, reports_root, dir, entries);
  return entries;
}

std::vector<NightlyEntry> find_captures(const fs::path& root, const fs::path& reports_root) {
  if (!fs::is_directory(root)) throw_bad_input(fmt::format("--captures {}: not a directory", root.string()));
  std::vector<NightlyEntry> entries;
  for (const auto& e : fs::recursive_directory_iterator(root))
    if (e.is_directory() && link::is_capture_dir(e.path())) add_entries(root, reports_root, e.path(), entries);
  std::sort(entries.begin(), entries.end(), [](const auto& a, const auto& b) { return a.name < b.name; });
  return entries;
}

std::optional<json> up_to_date_summary(const fs::path& report_dir, const fs::path& archive, const std::string& version) {
  const json s = read_summary(report_dir);
  if (!s.is_object()) return std::nullopt;
  try {
    if (s.at("tool").at("version") == version && s.at("input").at("sha256") == input_sha256(archive)) return s;
  } catch (const std::exception&) {
    // a summary without these fields, or an archive that cannot be read: report again
  }
  return std::nullopt;
}

void run_jobs(std::span<const Job> jobs, int parallel, const std::function<void(std::size_t, int)>& on_done) {
  std::vector<std::pair<pid_t, std::size_t>> running;
  std::size_t next = 0;
  while (next < jobs.size() || !running.empty()) {
    while (next < jobs.size() && running.size() < static_cast<std::size_t>(std::max(1, parallel))) {
      const pid_t pid = spawn(jobs[next]);
      if (pid < 0) throw Error(ErrorKind::kBadInput, fmt::format("fork failed: {}", std::strerror(errno)));
      running.emplace_back(pid, next++);
    }
    int status = 0;
    const pid_t pid = ::waitpid(-1, &status, 0);
    const auto it = std::find_if(running.begin(), running.end(), [&](const auto& r) { return r.first == pid; });
    if (it == running.end()) continue;  // not one of ours (or EINTR)
    const std::size_t index = it->second;
    running.erase(it);
    on_done(index, exit_code(status));
  }
}

std::optional<json> up_to_date_day_summary(const NightlyEntry& e, const std::string& version) {
  // A complete day's records never change (the archive only grows), so its report stays
  // good while the tool and the window are the same.
  const json s = read_summary(e.report_dir);
  if (!s.is_object()) return std::nullopt;
  try {
    const json& w = s.at("input").at("window");
    if (s.at("tool").at("version") == version && w.at("from_s") == e.from_s && w.at("to_s") == e.to_s) return s;
  } catch (const std::exception&) {
    // a summary without these fields: report again
  }
  return std::nullopt;
}

std::vector<std::size_t> entries_to_report(std::vector<NightlyEntry>& entries, const NightlyRequest& rq) {
  std::vector<std::size_t> todo;
  for (std::size_t i = 0; i < entries.size(); ++i) {
    entries[i].summary = entries[i].day.empty()
                             ? up_to_date_summary(entries[i].report_dir, rq.captures_root / entries[i].capture / link::kArchiveName, rq.tool_version)
                             : up_to_date_day_summary(entries[i], rq.tool_version);
    if (!entries[i].summary) todo.push_back(i);
  }
  return todo;
}

Job report_job(const NightlyRequest& rq, const NightlyEntry& e) {
  Job job{{rq.gyrofuse_exe.string(), "report", (rq.captures_root / e.capture).string(), "--out", partial_dir(e).string()},
          e.report_dir.string() + ".log"};
  if (!e.day.empty()) job.argv.insert(job.argv.end(), {"--from", fmt::format("{}", e.from_s), "--to", fmt::format("{}", e.to_s)});
  if (!rq.spec.empty()) job.argv.insert(job.argv.end(), {"--spec", rq.spec.string()});
  return job;
}

void write_batch_index(const NightlyRequest& rq, const std::vector<NightlyEntry>& entries) {
  write_nightly_index(rq.reports_root, entries, rq.tool_version);
  if (!rq.junit.empty()) write_nightly_junit(rq.junit, entries);
}

NightlyOutcome count_outcome(const std::vector<NightlyEntry>& entries, std::size_t reported_now) {
  NightlyOutcome out{entries.size(), reported_now, 0};
  for (const auto& e : entries) out.errors += e.summary ? 0 : 1;
  return out;
}

NightlyOutcome run_nightly(const NightlyRequest& rq) {
  std::vector<NightlyEntry> entries = find_captures(rq.captures_root, rq.reports_root);
  create_output_directory(rq.reports_root);
  const std::vector<std::size_t> todo = entries_to_report(entries, rq);
  std::vector<Job> jobs;
  for (std::size_t i : todo) {
    fs::remove_all(partial_dir(entries[i]));
    jobs.push_back(report_job(rq, entries[i]));
  }
  if (rq.on_plan) rq.on_plan(entries.size(), todo.size());
  const auto start = std::chrono::steady_clock::now();
  std::size_t done = 0;
  run_jobs(jobs, rq.jobs, [&](std::size_t j, int code) {
    publish(entries[todo[j]], code);
    ++done;
    const double elapsed = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    if (rq.progress) rq.progress(done, todo.size(), elapsed / static_cast<double>(done) * static_cast<double>(todo.size() - done));
  });
  write_batch_index(rq, entries);
  return count_outcome(entries, todo.size());
}

}  // namespace gyrofuse::reports
