// gyrofuse nightly: report every capture under a root that has no up-to-date report, in parallel
// child processes, then write the batch index with trends and regression flags.
#include <fcntl.h>
#include <fmt/format.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>

#include "app.hpp"
#include "gyrofuse/reports/html.hpp"
#include "gyrofuse/reports/nightly.hpp"
#include "gyrofuse/serialio/capture.hpp"
#include "gyrofuse/serialio/error.hpp"

namespace gyrofuse::app {

namespace {

namespace fs = std::filesystem;
using nlohmann::json;

json read_summary(const fs::path& dir) {
  std::ifstream in(dir / "summary.json");
  if (!in) return json();
  return json::parse(in, nullptr, false);
}

std::string last_error_line(const fs::path& log) {
  std::ifstream in(log);
  std::string line, last = "report failed";
  while (std::getline(in, line))
    if (line.find("error") != std::string::npos) last = line;
  return last;
}

struct Job {
  pid_t pid;
  size_t index;
  std::chrono::steady_clock::time_point start;
};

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
      const fs::path out(o->out);
      if (!o->promote.empty()) {
        const std::string board = reports::promote_baseline(out, o->promote);
        fmt::print("baseline of {} is now {}\n", board, o->promote);
        return kOk;
      }
      const fs::path root(o->captures);
      if (!fs::is_directory(root)) io::throw_bad_input(fmt::format("--captures {}: not a directory", root.string()));
      fs::create_directories(out);
      std::vector<reports::NightlyEntry> entries;
      for (const auto& e : fs::recursive_directory_iterator(root))
        if (e.is_directory() && io::is_capture_dir(e.path())) {
          reports::NightlyEntry n;
          n.name = fs::relative(e.path(), root).string();
          n.report_dir = out / reports::report_name(n.name);
          entries.push_back(n);
        }
      std::sort(entries.begin(), entries.end(), [](const auto& a, const auto& b) { return a.name < b.name; });
      // Up to date: a complete report (summary.json is written last) of the same archive bytes
      // by the same tool version.
      std::vector<size_t> todo;
      for (size_t i = 0; i < entries.size(); ++i) {
        const json s = read_summary(entries[i].report_dir);
        bool fresh = false;
        if (s.is_object()) {
          try {
            fresh = s["tool"]["version"] == kVersion &&
                    s["input"]["sha256"] == reports::sha256_file(root / entries[i].name / io::kArchiveName);
          } catch (const std::exception&) {
          }
        }
        if (fresh) entries[i].summary = s;
        else todo.push_back(i);
      }
      std::fprintf(stderr, "[nightly] %zu captures, %zu up to date, %zu to report with %d jobs\n", entries.size(),
                   entries.size() - todo.size(), todo.size(), o->jobs);
      const bool tty = ::isatty(STDERR_FILENO) == 1;
      const auto batch_start = std::chrono::steady_clock::now();
      std::vector<Job> running;
      size_t next = 0, done = 0;
      const std::string self = fs::read_symlink("/proc/self/exe").string();
      auto progress = [&] {
        const double elapsed = std::chrono::duration<double>(std::chrono::steady_clock::now() - batch_start).count();
        const double eta = done ? elapsed / static_cast<double>(done) * static_cast<double>(todo.size() - done) : 0.0;
        const int width = 30, filled = todo.empty() ? width : static_cast<int>(width * done / todo.size());
        const std::string bar = std::string(static_cast<size_t>(filled), '#') + std::string(static_cast<size_t>(width - filled), '.');
        if (tty) std::fprintf(stderr, "\r\033[K[nightly] [%s] %zu/%zu, ETA %.0f s", bar.c_str(), done, todo.size(), eta);
        else std::fprintf(stderr, "[nightly] %zu/%zu done, ETA %.0f s\n", done, todo.size(), eta);
      };
      while (next < todo.size() || !running.empty()) {
        while (next < todo.size() && running.size() < static_cast<size_t>(o->jobs)) {
          const size_t i = todo[next++];
          const fs::path partial = entries[i].report_dir.string() + ".partial";
          fs::remove_all(partial);
          const std::string capture = (root / entries[i].name).string(), partial_s = partial.string(),
                            log = entries[i].report_dir.string() + ".log";
          const pid_t pid = ::fork();
          if (pid == 0) {
            const int fd = ::open(log.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
            ::dup2(fd, 1);
            ::dup2(fd, 2);
            std::vector<std::string> args = {self, "report", capture, "--out", partial_s};
            if (!o->spec.empty()) args.insert(args.end(), {"--spec", o->spec});
            std::vector<char*> argv;
            for (auto& a : args) argv.push_back(a.data());
            argv.push_back(nullptr);
            ::execv(self.c_str(), argv.data());
            ::_exit(127);
          }
          running.push_back({pid, i, std::chrono::steady_clock::now()});
        }
        int status = 0;
        const pid_t pid = ::wait(&status);
        const auto it = std::find_if(running.begin(), running.end(), [&](const Job& j) { return j.pid == pid; });
        if (it == running.end()) continue;
        reports::NightlyEntry& e = entries[it->index];
        const fs::path partial = e.report_dir.string() + ".partial";
        const int code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
        // A report becomes visible only whole: the finished directory replaces the old one.
        if ((code == kOk || code == kVerdictFail) && fs::exists(partial / "summary.json")) {
          fs::remove_all(e.report_dir);
          fs::rename(partial, e.report_dir);
          e.summary = read_summary(e.report_dir);
        } else {
          fs::remove_all(partial);
          e.error = last_error_line(e.report_dir.string() + ".log");
        }
        running.erase(it);
        ++done;
        progress();
      }
      if (tty && !todo.empty()) std::fprintf(stderr, "\n");
      reports::write_nightly_index(out, entries, kVersion);
      size_t errors = 0;
      for (const auto& e : entries) errors += e.summary ? 0 : 1;
      fmt::print("nightly: {} captures, {} reported now, {} errors -> {}\n", entries.size(), todo.size(), errors,
                 (out / "index.html").string());
      return errors ? kBadInput : kOk;
    };
  });
}

}  // namespace gyrofuse::app
