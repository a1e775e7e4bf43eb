#pragma once
// The live page of a capture in progress (docs/reports.md, "Live page"): the last minute of
// every gyro and of the board's fused rate, link health, a per-gyro sanity table and a running
// Allan deviation, refreshed from the archive so far. It needs no server: the page reloads
// itself. The archive stays the source of truth, and the page is drawn in a child process, so
// that nothing the drawing does can stop the capture.
#include <atomic>
#include <cstddef>
#include <filesystem>
#include <string>
#include <thread>
#include <vector>

namespace gyrofuse::reports {

struct LivePageOptions {
  std::filesystem::path capture_dir;  ///< the capture being written
  std::filesystem::path live_dir;     ///< index.html and its PNGs
  double window_s = 60.0;             ///< the traces' span, s
  double refresh_s = 10.0;            ///< the page's reload interval, s
};

/// One refresh: decodes the archive so far and writes live_dir/index.html and its figures,
/// each under a temporary name first. A capture with no science frame yet gives a page that
/// says so. Throws Error(kBadInput) when the directory holds no archive.
void write_live_page(const LivePageOptions& options);

/// Runs `argv` in a child process every `interval_s` while it lives (a child still running
/// at an interval is left to finish; its output goes to `log`). A child that fails or
/// crashes is counted and tried again at the next interval.
class LiveRefresher {
 public:
  LiveRefresher(std::vector<std::string> argv, double interval_s, std::filesystem::path log);
  /// Stops, and waits for a running child up to 30 s before it is killed.
  ~LiveRefresher();
  LiveRefresher(const LiveRefresher&) = delete;
  LiveRefresher& operator=(const LiveRefresher&) = delete;
  [[nodiscard]] std::size_t runs() const { return runs_; }
  [[nodiscard]] std::size_t failures() const { return failures_; }

 private:
  void loop();
  std::vector<std::string> argv_;
  double interval_s_;
  std::filesystem::path log_;
  std::atomic<bool> stop_{false};
  std::atomic<std::size_t> runs_{0}, failures_{0};
  std::thread thread_;
};

}  // namespace gyrofuse::reports
