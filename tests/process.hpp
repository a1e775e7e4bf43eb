#pragma once
// Running gyrofuse as a child process in tests: argv without a shell, output to a log file.
#include <fcntl.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <cmath>
#include <filesystem>
#include <functional>
#include <string>
#include <vector>

namespace gyrofuse::test {

/// Output of a shell command (stderr folded in) and its exit code.
struct ShellResult {
  int code = -1;
  std::string out;
};
inline ShellResult shell(const std::string& command) {
  ShellResult r;
  FILE* p = ::popen((command + " 2>&1").c_str(), "r");
  if (!p) return r;
  char buf[4096];
  while (const size_t n = std::fread(buf, 1, sizeof buf, p)) r.out.append(buf, n);
  const int status = ::pclose(p);
  r.code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  return r;
}

/// Starts gyrofuse with these arguments, stdout and stderr to `log`; returns its pid.
/// `in_child` runs in the child before the exec (a resource limit, say).
inline pid_t spawn(std::vector<std::string> args, const std::filesystem::path& log = "/dev/null",
                   const std::function<void()>& in_child = {}) {
  const pid_t pid = ::fork();
  if (pid == 0) {
    if (in_child) in_child();
    const int fd = ::open(log.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    ::dup2(fd, 1);
    ::dup2(fd, 2);
    std::vector<char*> argv;
    std::string exe = GYROFUSE_EXE;
    argv.push_back(exe.data());
    for (auto& a : args) argv.push_back(a.data());
    argv.push_back(nullptr);
    ::execv(exe.c_str(), argv.data());
    ::_exit(127);
  }
  return pid;
}

/// Exit code, or minus the signal that ended the process.
inline int wait_exit(pid_t pid) {
  int status = 0;
  ::waitpid(pid, &status, 0);
  return WIFEXITED(status) ? WEXITSTATUS(status) : -WTERMSIG(status);
}

/// Wall time and peak resident memory of a child that exited 0; NaN otherwise.
struct ChildRun {
  double wall_s = NAN;
  double peak_mib = NAN;
};

/// gyrofuse with these arguments, output discarded, measured through wait4.
inline ChildRun run_measured(std::vector<std::string> args) {
  const auto t0 = std::chrono::steady_clock::now();
  const pid_t pid = spawn(std::move(args));
  int status = 0;
  rusage usage{};
  ::wait4(pid, &status, 0, &usage);
  ChildRun r;
  if (WIFEXITED(status) && WEXITSTATUS(status) == 0) {
    r.wall_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    r.peak_mib = static_cast<double>(usage.ru_maxrss) / 1024.0;  // ru_maxrss is in KiB
  }
  return r;
}

}  // namespace gyrofuse::test
