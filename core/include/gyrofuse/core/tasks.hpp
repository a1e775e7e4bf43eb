#pragma once
// Independent tasks shared among the machine's cores (identify's axes, the report's fusion runs).
#include <algorithm>
#include <atomic>
#include <cstddef>
#include <exception>
#include <functional>
#include <thread>
#include <vector>

namespace gyrofuse::core::detail {

/// Runs every task once, taken in list order by up to `max_threads` threads (the calling one
/// among them, and no more than the cores), and returns when all have ended; then rethrows the
/// first task's exception in list order, if any. Tasks must not share what they write.
inline void run_tasks(const std::vector<std::function<void()>>& tasks, unsigned max_threads) {
  std::vector<std::exception_ptr> failed(tasks.size());
  std::atomic<std::size_t> next{0};
  const auto work = [&] {
    for (std::size_t k = next++; k < tasks.size(); k = next++) try {
        tasks[k]();
      } catch (...) {
        failed[k] = std::current_exception();
      }
  };
  const unsigned cores = std::max(1u, std::thread::hardware_concurrency());
  const auto threads = static_cast<std::size_t>(std::min({max_threads, cores, static_cast<unsigned>(tasks.size())}));
  std::vector<std::jthread> helpers;
  for (std::size_t t = 1; t < threads; ++t) helpers.emplace_back(work);
  work();
  helpers.clear();  // joins
  for (const std::exception_ptr& e : failed)
    if (e) std::rethrow_exception(e);
}

}  // namespace gyrofuse::core::detail
