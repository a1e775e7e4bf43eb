#pragma once
// The byte link a capture reads: a serial port or a USB bulk endpoint behind one interface, so
// that the capture loop (archive, reconnects, status) exists once (docs/protocol.md, "Capture").
#include <cstdint>
#include <functional>
#include <memory>
#include <nlohmann/json.hpp>
#include <optional>
#include <span>
#include <string>

namespace gyrofuse::link {

enum class ReadStatus { kData, kTimeout, kHangup, kError };
struct ReadResult {
  ReadStatus status = ReadStatus::kTimeout;
  size_t bytes = 0;
  std::string message;  ///< the cause for kHangup / kError
};

/// Kernel-side counters (TIOCGICOUNT), when the driver exposes them.
struct SerialCounters {
  std::uint64_t overrun = 0, buffer_overrun = 0, frame = 0, parity = 0;
};

/// One open connection to the board.
class ByteLink {
 public:
  ByteLink() = default;
  ByteLink(const ByteLink&) = delete;
  ByteLink& operator=(const ByteLink&) = delete;
  ByteLink(ByteLink&&) = default;
  ByteLink& operator=(ByteLink&&) = default;
  virtual ~ByteLink() = default;

  /// Waits up to timeout_ms for bytes. kHangup: the device went away (unplug).
  virtual ReadResult read(std::span<std::uint8_t> buffer, int timeout_ms) = 0;
  /// Error counters of the driver since the link opened, when it keeps any.
  [[nodiscard]] virtual std::optional<SerialCounters> counters() const = 0;
  /// Where the board is now: a tty path, or the USB bus, address and endpoint.
  [[nodiscard]] virtual std::string where() const = 0;
};

/// Finds and opens the board; asked again on every reconnect, so a board that comes back
/// under another name or address is found.
class LinkSource {
 public:
  LinkSource() = default;
  LinkSource(const LinkSource&) = delete;
  LinkSource& operator=(const LinkSource&) = delete;
  virtual ~LinkSource() = default;

  /// nullptr, with `error` naming the device and the cause, when the board is absent or unusable.
  virtual std::unique_ptr<ByteLink> connect(std::string& error) = 0;
  /// Waits up to max_s before the next attempt; a source with hotplug returns early when the
  /// device arrives, or when stop() turns true.
  virtual void wait_for_device(double max_s, const std::function<bool()>& stop);
  /// The board as the user named it.
  [[nodiscard]] virtual std::string name() const = 0;
  /// The link settings, for meta.json and the archive's settings event.
  [[nodiscard]] virtual nlohmann::json settings() const = 0;
};

}  // namespace gyrofuse::link
