#include "gyrofuse/link/link.hpp"

#include <chrono>
#include <thread>

namespace gyrofuse::link {

void LinkSource::wait_for_device(double max_s, const std::function<bool()>& stop) {
  using Clock = std::chrono::steady_clock;
  const auto until = Clock::now() + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(max_s));
  while (!stop() && Clock::now() < until) std::this_thread::sleep_for(std::chrono::milliseconds(20));
}

}  // namespace gyrofuse::link
