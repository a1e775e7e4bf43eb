#include "virtual_usb_board.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <array>
#include <cerrno>
#include <cstddef>
#include <stdexcept>

namespace gyrofuse::test {

namespace {

/// usbfs capabilities we announce: one URB per transfer, reap after disconnect (as Linux >= 3.x).
constexpr std::uint32_t kCapabilities =
    USBDEVFS_CAP_ZERO_PACKET | USBDEVFS_CAP_BULK_CONTINUATION | USBDEVFS_CAP_NO_PACKET_SIZE_LIM | USBDEVFS_CAP_REAP_AFTER_DISCONNECT;

/// Bulk IN chunk sizes the board hands out in turn: single bytes, odd sizes, full transfers, so
/// that frames straddle transfers in every way.
constexpr std::array<size_t, 6> kChunks = {1, 61, 512, 3000, 16384, 7};

std::string hex(const std::vector<std::uint8_t>& bytes) {
  std::string s;
  for (const auto b : bytes) s += fmt::format("{:02x}", b);
  return s;
}

/// Device, configuration, interface and one bulk IN endpoint (0x81, 512 B packets), as the
/// kernel's sysfs "descriptors" file holds them (USB 2.0 §9.6).
std::vector<std::uint8_t> descriptors(const UsbDescriptor& d) {
  const auto lo = [](unsigned v) { return static_cast<std::uint8_t>(v & 0xff); };
  const auto hi = [](unsigned v) { return static_cast<std::uint8_t>(v >> 8); };
  return {// device: USB 2.0, class per interface, EP0 64 B, strings 1..3, one configuration
          0x12, 0x01, 0x00, 0x02, 0x00, 0x00, 0x00, 0x40, lo(d.vid), hi(d.vid), lo(d.pid), hi(d.pid), 0x00, 0x01, 0x01,
          0x02, 0x03, 0x01,
          // configuration 1: 25 bytes in all, one interface, bus powered, 100 mA
          0x09, 0x02, 0x19, 0x00, 0x01, 0x01, 0x00, 0x80, 0x32,
          // interface 0, alternate 0, one endpoint
          0x09, 0x04, 0x00, 0x00, 0x01, d.interface_class, 0x00, 0x00, 0x00,
          // endpoint 0x81, bulk, 512 B
          0x07, 0x05, 0x81, 0x02, 0x00, 0x02, 0x00};
}

usbdevfs_urb* urb_of(UMockdevIoctlData* data) { return reinterpret_cast<usbdevfs_urb*>(data->data); }

}  // namespace

VirtualUsbBoard::VirtualUsbBoard(UMockdevTestbed* bed, std::string sys_name, int bus, UsbDescriptor descriptor)
    : bed_(bed), handler_(umockdev_ioctl_base_new()), sys_name_(std::move(sys_name)), bus_(bus), descriptor_(std::move(descriptor)) {
  g_signal_connect(handler_, "handle-ioctl", G_CALLBACK(&VirtualUsbBoard::on_ioctl), this);
}

VirtualUsbBoard::~VirtualUsbBoard() {
  if (present_) unplug();
  {
    std::lock_guard lock(mutex_);
    for (auto& [c, d] : bulk_in_flight_) g_object_unref(d);
    for (auto& [c, d] : done_) g_object_unref(d);
    bulk_in_flight_.clear();
    done_.clear();
  }
  g_object_unref(handler_);
}

std::string VirtualUsbBoard::devnode() const { return fmt::format("/dev/bus/usb/{:03d}/{:03d}", bus_, address_); }

void VirtualUsbBoard::plug(int address) {
  {
    std::lock_guard lock(mutex_);
    address_ = address;
    present_ = true;
    claimed_ = false;
  }
  GError* error = nullptr;
  if (!umockdev_testbed_attach_ioctl(bed_, devnode().c_str(), handler_, &error))
    throw std::runtime_error(fmt::format("umockdev: cannot attach {}: {}", devnode(), error ? error->message : "?"));
  const std::string record = fmt::format(
      "P: /devices/{0}\n"
      "N: bus/usb/{1:03d}/{2:03d}\n"
      "E: SUBSYSTEM=usb\nE: DEVTYPE=usb_device\nE: DRIVER=usb\n"
      "E: BUSNUM={1:03d}\nE: DEVNUM={2:03d}\nE: DEVNAME=/dev/bus/usb/{1:03d}/{2:03d}\n"
      "A: busnum={1}\\n\nA: devnum={2}\\n\nA: bConfigurationValue=1\\n\nA: speed=480\\n\n"
      "A: idVendor={3:04x}\\n\nA: idProduct={4:04x}\\n\nA: serial={5}\\n\n"
      "H: descriptors={6}\n",
      sys_name_, bus_, address, descriptor_.vid, descriptor_.pid, descriptor_.serial, hex(descriptors(descriptor_)));
  if (!umockdev_testbed_add_from_string(bed_, record.c_str(), &error))
    throw std::runtime_error(fmt::format("umockdev: cannot add {}: {}", sys_name_, error ? error->message : "?"));
}

void VirtualUsbBoard::unplug() {
  {
    std::lock_guard lock(mutex_);
    present_ = false;
    claimed_ = false;
    // The host controller gives back every URB of a vanished device with -ESHUTDOWN.
    for (auto& urb : bulk_in_flight_) {
      urb_of(urb.second)->status = -ESHUTDOWN;
      urb_of(urb.second)->actual_length = 0;
      done_.push_back(urb);
    }
    bulk_in_flight_.clear();
  }
  const std::string sys = "/sys/devices/" + sys_name_;
  umockdev_testbed_uevent(bed_, sys.c_str(), "remove");
  umockdev_testbed_remove_device(bed_, sys.c_str());
  GError* error = nullptr;
  umockdev_testbed_detach_ioctl(bed_, devnode().c_str(), &error);
  if (error) g_error_free(error);
}

void VirtualUsbBoard::send(std::span<const std::uint8_t> bytes) {
  std::lock_guard lock(mutex_);
  waiting_.insert(waiting_.end(), bytes.begin(), bytes.end());
}

size_t VirtualUsbBoard::bytes_waiting() const {
  std::lock_guard lock(mutex_);
  return waiting_.size();
}
size_t VirtualUsbBoard::max_bulk_in_flight() const {
  std::lock_guard lock(mutex_);
  return max_in_flight_;
}
size_t VirtualUsbBoard::bulk_urb_bytes() const {
  std::lock_guard lock(mutex_);
  return urb_bytes_;
}
bool VirtualUsbBoard::claimed() const {
  std::lock_guard lock(mutex_);
  return claimed_;
}
int VirtualUsbBoard::halts_cleared() const {
  std::lock_guard lock(mutex_);
  return halts_cleared_;
}

void VirtualUsbBoard::stall() {
  std::lock_guard lock(mutex_);
  stall_pending_ = true;
}

gboolean VirtualUsbBoard::on_ioctl(UMockdevIoctlBase*, UMockdevIoctlClient* client, gpointer self) {
  return static_cast<VirtualUsbBoard*>(self)->handle(client);
}

gboolean VirtualUsbBoard::handle(UMockdevIoctlClient* client) {
  const gulong request = umockdev_ioctl_client_get_request(client);
  std::lock_guard lock(mutex_);
  if (request == USBDEVFS_REAPURB || request == USBDEVFS_REAPURBNDELAY) {
    reap(client);
    return TRUE;
  }
  if (!present_) {
    umockdev_ioctl_client_complete(client, -1, ENODEV);
    return TRUE;
  }
  UMockdevIoctlData* arg = umockdev_ioctl_client_get_arg(client);
  switch (request) {
    case USBDEVFS_GET_CAPABILITIES: {
      UMockdevIoctlData* caps = umockdev_ioctl_data_resolve(arg, 0, sizeof(std::uint32_t), nullptr);
      *reinterpret_cast<std::uint32_t*>(caps->data) = kCapabilities;
      umockdev_ioctl_client_complete(client, 0, 0);
      g_object_unref(caps);
      break;
    }
    case USBDEVFS_CLAIMINTERFACE:
    case USBDEVFS_DISCONNECT_CLAIM:
      claimed_ = true;
      umockdev_ioctl_client_complete(client, 0, 0);
      break;
    case USBDEVFS_RELEASEINTERFACE:
      claimed_ = false;
      umockdev_ioctl_client_complete(client, 0, 0);
      break;
    case USBDEVFS_CLEAR_HALT:
      if (halted_) ++halts_cleared_;
      halted_ = false;
      umockdev_ioctl_client_complete(client, 0, 0);
      break;
    case USBDEVFS_RESETEP:
    case USBDEVFS_RESET:
      umockdev_ioctl_client_complete(client, 0, 0);
      break;
    case USBDEVFS_GETDRIVER:
    case USBDEVFS_IOCTL:
      umockdev_ioctl_client_complete(client, -1, ENODATA);  // no kernel driver is bound
      break;
    case USBDEVFS_SUBMITURB:
      submit(client);
      break;
    case USBDEVFS_DISCARDURB: {
      const auto addr = reinterpret_cast<gulong>(*reinterpret_cast<void**>(arg->data));
      const auto it = std::find_if(bulk_in_flight_.begin(), bulk_in_flight_.end(),
                                   [&](const Urb& u) { return u.first == client && u.second->client_addr == addr; });
      if (it == bulk_in_flight_.end()) {
        umockdev_ioctl_client_complete(client, -1, EINVAL);
        break;
      }
      urb_of(it->second)->status = -ENOENT;
      urb_of(it->second)->actual_length = 0;
      done_.push_back(*it);
      bulk_in_flight_.erase(it);
      umockdev_ioctl_client_complete(client, 0, 0);
      break;
    }
    default:
      umockdev_ioctl_client_complete(client, -1, ENOTTY);
      break;
  }
  return TRUE;
}

void VirtualUsbBoard::submit(UMockdevIoctlClient* client) {
  UMockdevIoctlData* arg = umockdev_ioctl_client_get_arg(client);
  UMockdevIoctlData* data = umockdev_ioctl_data_resolve(arg, 0, sizeof(usbdevfs_urb), nullptr);
  usbdevfs_urb* urb = urb_of(data);
  UMockdevIoctlData* buffer =
      umockdev_ioctl_data_resolve(data, offsetof(usbdevfs_urb, buffer), static_cast<gsize>(urb->buffer_length), nullptr);
  g_object_unref(buffer);  // the URB's data keeps it
  urb = urb_of(data);
  auto* bytes = static_cast<std::uint8_t*>(urb->buffer);
  if (urb->type == USBDEVFS_URB_TYPE_CONTROL && urb->buffer_length >= 8) {
    // Only GET_DESCRIPTOR(string) is needed: libusb reads the serial number with it.
    const int request_type = bytes[0], request = bytes[1], value = bytes[2] | bytes[3] << 8, length = bytes[6] | bytes[7] << 8;
    urb->actual_length = 0;
    urb->status = -EPIPE;  // a stall, for anything else
    if (request_type == 0x80 && request == 0x06 && (value >> 8) == 0x03) {
      const auto text = string_descriptor(value & 0xff);
      const size_t n = std::min({text.size(), static_cast<size_t>(length), static_cast<size_t>(urb->buffer_length - 8)});
      std::copy_n(text.begin(), n, bytes + 8);
      urb->actual_length = static_cast<int>(n);
      urb->status = 0;
    }
    done_.emplace_back(client, data);
  } else if (urb->type == USBDEVFS_URB_TYPE_BULK && (urb->endpoint & 0x80) != 0) {
    bulk_in_flight_.emplace_back(client, data);
    max_in_flight_ = std::max(max_in_flight_, bulk_in_flight_.size());
    urb_bytes_ = static_cast<size_t>(urb->buffer_length);
  } else {
    g_object_unref(data);
    umockdev_ioctl_client_complete(client, -1, EINVAL);
    return;
  }
  umockdev_ioctl_client_complete(client, 0, 0);
}

void VirtualUsbBoard::reap(UMockdevIoctlClient* client) {
  UMockdevIoctlData* urb_data = nullptr;
  const auto mine = [client](const Urb& u) { return u.first == client; };
  const auto in_flight = std::find_if(bulk_in_flight_.begin(), bulk_in_flight_.end(), mine);
  if (const auto done = std::find_if(done_.begin(), done_.end(), mine); done != done_.end()) {
    urb_data = done->second;
    done_.erase(done);
  } else if (present_ && stall_pending_ && in_flight != bulk_in_flight_.end()) {
    urb_data = in_flight->second;
    bulk_in_flight_.erase(in_flight);
    urb_of(urb_data)->status = -EPIPE;
    urb_of(urb_data)->actual_length = 0;
    stall_pending_ = false;
    halted_ = true;
  } else if (present_ && !halted_ && in_flight != bulk_in_flight_.end() && !waiting_.empty()) {
    urb_data = in_flight->second;
    bulk_in_flight_.erase(in_flight);
    usbdevfs_urb* urb = urb_of(urb_data);
    const size_t n = std::min({waiting_.size(), static_cast<size_t>(urb->buffer_length), kChunks[chunk_++ % kChunks.size()]});
    std::copy_n(waiting_.begin(), n, static_cast<std::uint8_t*>(urb->buffer));
    waiting_.erase(waiting_.begin(), waiting_.begin() + static_cast<std::ptrdiff_t>(n));
    urb->actual_length = static_cast<int>(n);
    urb->status = 0;
  }
  if (!urb_data) {
    umockdev_ioctl_client_complete(client, -1, present_ ? EAGAIN : ENODEV);
    return;
  }
  UMockdevIoctlData* slot = umockdev_ioctl_data_resolve(umockdev_ioctl_client_get_arg(client), 0, sizeof(gpointer), nullptr);
  umockdev_ioctl_data_set_ptr(slot, 0, urb_data);
  umockdev_ioctl_client_complete(client, 0, 0);
  g_object_unref(slot);
  g_object_unref(urb_data);
}

std::vector<std::uint8_t> VirtualUsbBoard::string_descriptor(int index) const {
  if (index == 0) return {0x04, 0x03, 0x09, 0x04};  // language IDs: en-US
  const std::string text = index == 1 ? "gyrofuse tests" : index == 2 ? "virtual gyro board" : index == 3 ? descriptor_.serial : "";
  std::vector<std::uint8_t> out = {static_cast<std::uint8_t>(2 + 2 * text.size()), 0x03};
  for (const char c : text) {
    out.push_back(static_cast<std::uint8_t>(c));  // UTF-16LE of ASCII
    out.push_back(0);
  }
  return out;
}

}  // namespace gyrofuse::test
