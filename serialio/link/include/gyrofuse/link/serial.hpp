#pragma once
// Serial ports through POSIX termios (docs/protocol.md, "Serial"). termios rather than
// libserialport: we need termios2 for arbitrary rates up to 4 Mbaud, exact VMIN/VTIME read
// timeouts, TIOCGICOUNT for kernel overrun counters and pseudo-terminals for the tests, all of
// which are a few lines of termios while libserialport hides the descriptor behind its own
// enumeration.
#include <cstdint>
#include <memory>
#include <optional>
#include <span>
#include <string>

#include "gyrofuse/link/link.hpp"

namespace gyrofuse::link {

struct SerialSettings {
  int baud = 921600;  ///< any rate up to 4000000; non-standard rates use termios2
};

/// Where the board is: a path (/dev/ttyUSB0, /dev/serial/by-id/..., a symlink) or a USB
/// identity "usb:VID:PID[:SERIAL]" looked up in /sys/class/tty on every (re)connect, so a
/// board that comes back as ttyUSB3 instead of ttyUSB0 is found again.
struct PortSpec {
  std::string text;
  /// The device path now; empty, with `error` saying why, when it is absent or when a bare
  /// usb:VID:PID matches several adapters (which one is the board cannot be told).
  [[nodiscard]] std::string resolve(std::string& error) const;
};

class SerialPort final : public ByteLink {
 public:
  SerialPort() = default;
  ~SerialPort() override;
  SerialPort(SerialPort&& other) noexcept;
  SerialPort& operator=(SerialPort&& other) noexcept;

  /// Opens raw 8N1 at the rate; an empty optional with `error` set names the path and cause.
  static std::optional<SerialPort> open(const std::string& path, const SerialSettings& settings, std::string& error);
  ReadResult read(std::span<std::uint8_t> buffer, int timeout_ms) override;
  [[nodiscard]] std::optional<SerialCounters> counters() const override;
  [[nodiscard]] std::string where() const override { return path_; }
  void close();

 private:
  int fd_ = -1;
  std::string path_;
};

/// The board on a serial port, looked up again (PortSpec::resolve) on every reconnect.
[[nodiscard]] std::unique_ptr<LinkSource> serial_source(PortSpec port, SerialSettings settings);

/// Sets an arbitrary baud rate through termios2 (BOTHER). Returns false with errno set.
bool set_custom_baud(int fd, int baud);

}  // namespace gyrofuse::link
