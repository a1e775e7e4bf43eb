#pragma once
// The board on a USB vendor-class interface: its bulk IN endpoint carries the protocol-v1 byte
// stream (docs/protocol.md, "USB"). libusb, with several asynchronous transfers in flight.
#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "gyrofuse/link/link.hpp"

namespace gyrofuse::link {

/// "VID:PID[:SERIAL]", VID and PID in hex (1 to 4 digits, as lsusb prints them).
struct UsbId {
  std::uint16_t vid = 0, pid = 0;
  std::string serial;  ///< empty: any serial number
  [[nodiscard]] std::string text() const;
};

/// An empty optional with `error` saying what is wrong with the text.
[[nodiscard]] std::optional<UsbId> parse_usb_id(std::string_view text, std::string& error);

struct UsbSettings {
  int transfers_in_flight = 8;    ///< bulk IN transfers kept submitted; more absorb host latency
  int transfer_bytes = 16384;     ///< per transfer, rounded up to the endpoint's packet size
};

/// A USB device that matches the identity, as enumeration sees it.
struct UsbBoard {
  int bus = 0, address = 0;
  std::string serial;   ///< empty when unreadable
  std::string problem;  ///< why it cannot be used (no vendor bulk IN interface, no access), or empty
};

/// The matching devices now; throws Error(kLink) when libusb cannot start.
[[nodiscard]] std::vector<UsbBoard> list_usb_boards(const UsbId& id);

/// The board over libusb. Unplug is seen as the transfers completing with NO_DEVICE; the device
/// is looked for again on each connect() (a replug gets a new address), and hotplug, where
/// libusb has it, cuts the wait short. Throws Error(kLink) when libusb cannot start.
[[nodiscard]] std::unique_ptr<LinkSource> usb_source(UsbId id, UsbSettings settings = {});

}  // namespace gyrofuse::link
