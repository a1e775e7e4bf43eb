#pragma once
// Serial ports through POSIX termios (docs/protocol.md, "Serial"). termios rather than
// libserialport: we need termios2 for arbitrary rates up to 4 Mbaud, exact VMIN/VTIME read
// timeouts, TIOCGICOUNT for kernel overrun counters and pseudo-terminals for the tests, all of
// which are a few lines of termios while libserialport hides the descriptor behind its own
// enumeration.
#include <cstdint>
#include <optional>
#include <span>
#include <string>

namespace gyrofuse::io {

struct SerialSettings {
  int baud = 921600;  ///< any rate up to 4000000; non-standard rates use termios2
};

/// Where the board is: a path (/dev/ttyUSB0, /dev/serial/by-id/..., a symlink) or a USB
/// identity "usb:VID:PID[:SERIAL]" looked up in /sys/class/tty on every (re)connect, so a
/// board that comes back as ttyUSB3 instead of ttyUSB0 is found again.
struct PortSpec {
  std::string text;
  /// The device path now, or empty when absent.
  [[nodiscard]] std::string resolve() const;
};

enum class ReadStatus { kData, kTimeout, kHangup, kError };
struct ReadResult {
  ReadStatus status = ReadStatus::kTimeout;
  size_t bytes = 0;
  std::string message;  ///< errno text for kHangup / kError
};

/// Kernel-side counters (TIOCGICOUNT), when the driver exposes them.
struct SerialCounters {
  std::uint64_t overrun = 0, buffer_overrun = 0, frame = 0, parity = 0;
};

class SerialPort {
 public:
  SerialPort() = default;
  ~SerialPort();
  SerialPort(SerialPort&& other) noexcept;
  SerialPort& operator=(SerialPort&& other) noexcept;
  SerialPort(const SerialPort&) = delete;
  SerialPort& operator=(const SerialPort&) = delete;

  /// Opens raw 8N1 at the rate; an empty optional with `error` set names the path and cause.
  static std::optional<SerialPort> open(const std::string& path, const SerialSettings& settings, std::string& error);
  /// Waits up to timeout_ms for bytes.
  ReadResult read(std::span<std::uint8_t> buffer, int timeout_ms);
  [[nodiscard]] std::optional<SerialCounters> counters() const;
  [[nodiscard]] const std::string& path() const { return path_; }
  void close();

 private:
  int fd_ = -1;
  std::string path_;
};

/// Sets an arbitrary baud rate through termios2 (BOTHER). Returns false with errno set.
bool set_custom_baud(int fd, int baud);

}  // namespace gyrofuse::io
