#pragma once
// The growth of peak resident memory (ru_maxrss) while a piece of work runs, measured in a
// forked child so that no earlier test's peak hides it: what the memory-ceiling tests assert.
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <functional>
#include <string>

namespace gyrofuse::test {

/// KiB that `work` adds to the child's peak resident memory; -1 when the child fails.
inline long peak_growth_kib(const std::function<void()>& work) {
  int fds[2];
  if (::pipe(fds) != 0) return -1;
  const pid_t child = ::fork();
  if (child == 0) {
    rusage before{}, after{};
    ::getrusage(RUSAGE_SELF, &before);
    work();
    ::getrusage(RUSAGE_SELF, &after);
    const std::string growth = std::to_string(after.ru_maxrss - before.ru_maxrss);
    (void)!::write(fds[1], growth.data(), growth.size());
    ::_exit(0);
  }
  ::close(fds[1]);
  char text[32] = {};
  const ssize_t n = ::read(fds[0], text, sizeof text - 1);
  ::close(fds[0]);
  int status = 0;
  ::waitpid(child, &status, 0);
  return n > 0 && WIFEXITED(status) && WEXITSTATUS(status) == 0 ? std::stol(text) : -1;
}

}  // namespace gyrofuse::test
