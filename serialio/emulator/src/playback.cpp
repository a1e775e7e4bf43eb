#include "gyrofuse/emulator/playback.hpp"

#include <fcntl.h>
#include <fmt/format.h>
#include <poll.h>
#include <pty.h>
#include <sys/ioctl.h>
#include <termios.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <cstring>
#include <deque>
#include <filesystem>
#include <fstream>
#include <thread>

#include "gyrofuse/base/error.hpp"
#include "gyrofuse/link/serial.hpp"

namespace gyrofuse::emulator {

namespace {

/// A pseudo-terminal whose slave is raw from the start, so no line discipline touches a byte.
struct Pty {
  int master = -1, slave = -1;
  std::string path;
  void open_new() {
    termios tio{};
    cfmakeraw(&tio);
    char name[256] = {};
    if (openpty(&master, &slave, name, &tio, nullptr) != 0)
      throw Error(ErrorKind::kLink, fmt::format("openpty failed: {}", std::strerror(errno)));
    path = name;
  }
  void close_all() {
    if (master >= 0) ::close(master);
    if (slave >= 0) ::close(slave);
    master = slave = -1;
  }
};

void relink(const std::string& link, const std::string& target) {
  if (link.empty()) return;
  const std::string tmp = link + ".new";
  std::filesystem::remove(tmp);
  std::filesystem::create_symlink(target, tmp);
  std::filesystem::rename(tmp, link);  // atomic: a reader sees the old or the new pty
}

void unlink_board(const std::string& link) {
  std::error_code ec;
  if (!link.empty()) std::filesystem::remove(link, ec);
}

bool write_all(int fd, const std::vector<std::uint8_t>& bytes) {
  size_t done = 0;
  while (done < bytes.size()) {
    const ssize_t n = ::write(fd, bytes.data() + done, bytes.size() - done);
    if (n < 0 && errno == EINTR) continue;
    if (n < 0) return false;
    done += static_cast<size_t>(n);
  }
  return true;
}

/// The board's transmit side on a pty: seconds of bytes queued in order and written as the pty
/// takes them, never blocking. A board's UART does not wait for a listener: when more than
/// kBacklogSeconds are queued (the pty's own buffer is full too), the oldest whole seconds
/// are dropped and counted, so a reader that comes back sees whole frames.
class Transmitter {
 public:
  static constexpr std::size_t kBacklogSeconds = 8;
  void queue(std::vector<std::uint8_t> bytes) { backlog_.push_back(std::move(bytes)); }
  /// Writes what the pty takes now; false when the pty was closed under us.
  bool flush(int fd) {
    while (!backlog_.empty()) {
      const std::vector<std::uint8_t>& front = backlog_.front();
      const ssize_t n = ::write(fd, front.data() + written_, front.size() - written_);
      if (n < 0) return errno == EAGAIN || errno == EINTR;
      written_ += static_cast<std::size_t>(n);
      if (written_ < front.size()) return true;
      sent_ += front.size();
      backlog_.pop_front();
      written_ = 0;
    }
    return true;
  }
  /// Waits up to `patience_s` for the reader while the backlog is over its bound, then drops
  /// the oldest whole seconds (not one being written).
  void bound(int fd, double patience_s, const std::atomic<bool>& stop) {
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::duration<double>(patience_s);
    while (backlog_.size() > kBacklogSeconds && !stop.load() && std::chrono::steady_clock::now() < deadline) {
      pollfd p{fd, POLLOUT, 0};
      ::poll(&p, 1, 20);
      if (!flush(fd)) break;
    }
    while (backlog_.size() > kBacklogSeconds) {
      auto victim = backlog_.begin() + (written_ > 0 ? 1 : 0);
      dropped_ += victim->size();
      backlog_.erase(victim);
    }
  }
  /// Whatever is queued when the pty goes away is lost.
  void lose_backlog() {
    for (const auto& b : backlog_) dropped_ += b.size() - (&b == &backlog_.front() ? written_ : 0);
    sent_ += backlog_.empty() ? 0 : written_;
    backlog_.clear();
    written_ = 0;
  }
  [[nodiscard]] bool empty() const { return backlog_.empty(); }
  [[nodiscard]] std::uint64_t sent() const { return sent_; }
  [[nodiscard]] std::uint64_t dropped() const { return dropped_; }

 private:
  std::deque<std::vector<std::uint8_t>> backlog_;
  std::size_t written_ = 0;  ///< bytes of the front already written
  std::uint64_t sent_ = 0, dropped_ = 0;
};

/// Waits until the reader has taken what the slave holds, at most `limit_s`.
void wait_until_read(int slave, double limit_s) {
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::duration<double>(limit_s);
  int queued = 0;
  while (std::chrono::steady_clock::now() < deadline && ::ioctl(slave, FIONREAD, &queued) == 0 && queued > 0)
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
}

int open_port(const PlaybackOptions& o) {
  std::string error;
  auto port = link::SerialPort::open(o.port, {o.baud}, error);  // sets the line up
  if (!port) throw Error(ErrorKind::kLink, error);
  const int fd = ::open(o.port.c_str(), O_RDWR | O_NOCTTY | O_CLOEXEC);
  if (fd < 0) throw Error(ErrorKind::kLink, fmt::format("{}: cannot open: {}", o.port, std::strerror(errno)));
  return fd;
}

/// The board's end of the wire: a pty that can be pulled and plugged back, or a port.
class Wire {
 public:
  Wire(const PlaybackOptions& o, const std::function<void(const std::string&)>& on_path) : o_(o), on_path_(on_path) {
    if (o.pty) plug();
    else fd_ = open_port(o);
  }
  ~Wire() {
    if (!o_.pty) {
      ::close(fd_);
      return;
    }
    wait_until_read(pty_.slave, 2.0);
    std::this_thread::sleep_for(std::chrono::milliseconds(300));  // let the reader drain the pty
    unlink_board(o_.link);
    pty_.close_all();
  }
  Wire(const Wire&) = delete;
  Wire& operator=(const Wire&) = delete;

  /// The cable is pulled: the reader sees a hang-up and, as udev removes a by-id link, the
  /// link goes too, so nobody follows it to a pty number the kernel hands out again. Then it
  /// is plugged back in, as a new device.
  void pull_for(double seconds) {
    tx_.lose_backlog();
    unlink_board(o_.link);
    pty_.close_all();
    std::this_thread::sleep_for(std::chrono::duration<double>(seconds));
    plug();
  }
  /// On a pty, queued and written as the reader takes it, waiting for it at most `patience_s`.
  void send(const std::vector<std::uint8_t>& bytes, double patience_s, const std::atomic<bool>& stop) {
    if (!o_.pty) {
      if (!write_all(fd_, bytes)) throw Error(ErrorKind::kLink, fmt::format("write to the port failed: {}", std::strerror(errno)));
      sent_ += bytes.size();
      return;
    }
    tx_.queue(bytes);
    if (!tx_.flush(fd_)) tx_.lose_backlog();
    tx_.bound(fd_, patience_s, stop);
  }
  /// The end of the run: what is queued goes out if the reader takes it within 2 s.
  PlaybackResult finish(const std::atomic<bool>& stop) {
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(2);
    while (o_.pty && !tx_.empty() && !stop.load() && std::chrono::steady_clock::now() < deadline && tx_.flush(fd_)) {
      pollfd p{fd_, POLLOUT, 0};
      ::poll(&p, 1, 20);
    }
    tx_.lose_backlog();
    return {sent_ + tx_.sent(), tx_.dropped()};
  }

 private:
  void plug() {
    pty_.open_new();
    fd_ = pty_.master;
    ::fcntl(fd_, F_SETFL, ::fcntl(fd_, F_GETFL) | O_NONBLOCK);
    relink(o_.link, pty_.path);
    on_path_(pty_.path);
  }
  const PlaybackOptions& o_;
  const std::function<void(const std::string&)>& on_path_;
  Pty pty_;
  int fd_ = -1;
  Transmitter tx_;
  std::uint64_t sent_ = 0;  ///< to a serial port
};

/// Seconds spent in the events (pauses or pulls) that start at simulated second `second`.
double event_seconds(const std::vector<std::pair<double, double>>& events, int second) {
  double s = 0.0;
  for (const auto& [at, len] : events)
    if (second == static_cast<int>(at)) s += len;
  return s;
}

}  // namespace

PlaybackResult play_board(const PlaybackOptions& o, const EmulatorOptions& eo, const std::function<void(const std::string&)>& on_path,
                          const std::atomic<bool>& stop) {
  BoardEmulator emu(eo);
  Wire wire(o, on_path);
  std::ofstream record;
  if (!o.record.empty()) record.open(o.record, std::ios::binary);
  const auto start = std::chrono::steady_clock::now();
  double paused_s = 0.0;
  std::vector<std::uint8_t> bytes, clean;
  for (int second = 0; !stop.load(); ++second) {
    if (const double pause = event_seconds(o.pauses_s, second); pause > 0.0) {
      std::this_thread::sleep_for(std::chrono::duration<double>(pause));
      paused_s += pause;
    }
    bytes.clear();
    clean.clear();
    if (!emu.next_second(bytes, &clean)) break;
    if (o.speed > 0.0) std::this_thread::sleep_until(start + std::chrono::duration<double>(second / o.speed + paused_s));
    if (o.pty)
      for (const auto& [at, len] : o.disconnects_s)
        if (second == static_cast<int>(at)) {
          wire.pull_for(len);
          paused_s += len;
        }
    // Paced: a full backlog may wait for the reader until the next second is due; as fast as
    // possible: a reader that takes nothing for 1 s is not coming back soon.
    wire.send(bytes, o.speed > 0.0 ? 1.0 / o.speed : 1.0, stop);
    if (record) record.write(reinterpret_cast<const char*>(clean.data()), static_cast<std::streamsize>(clean.size()));
  }
  return wire.finish(stop);
}

}  // namespace gyrofuse::emulator
