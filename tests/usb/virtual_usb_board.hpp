#pragma once
// A board on USB for tests, under umockdev. umockdev gives the process a private sysfs and
// /dev (the test bed) and forwards every ioctl on the emulated /dev/bus/usb node to a handler in
// this process. The handler below answers usbfs the way the Linux kernel does: URB submit and
// reap, string descriptors over control transfers, interface claim, discard, and on unplug the
// in-flight URBs come back with -ESHUTDOWN and later calls fail with ENODEV.
//
// What is mocked: only the kernel (sysfs, usbfs). libusb, gyrofuse's capture loop and the
// archive run for real. The technique is the one of libusb's own tests/umockdev.c; this is our
// own handler. The test binary runs under umockdev-wrapper (LD_PRELOAD), set in CMake.
#include <linux/ioctl.h>
#include <linux/usbdevice_fs.h>
#include <umockdev.h>

#include <cstdint>
#include <deque>
#include <mutex>
#include <span>
#include <string>
#include <utility>
#include <vector>

namespace gyrofuse::test {

struct UsbDescriptor {
  std::uint16_t vid = 0x1209, pid = 0x0001;  // pid.codes test VID:PID
  std::uint8_t interface_class = 0xff;        // vendor-specific
  std::string serial = "GF-0042";
};

class VirtualUsbBoard {
 public:
  /// `sys_name` names the sysfs device (/devices/<sys_name>); bus and address make its node.
  VirtualUsbBoard(UMockdevTestbed* bed, std::string sys_name, int bus, UsbDescriptor descriptor);
  ~VirtualUsbBoard();
  VirtualUsbBoard(const VirtualUsbBoard&) = delete;
  VirtualUsbBoard& operator=(const VirtualUsbBoard&) = delete;

  /// Appears on the bus with this device address (a replug gets a new one).
  void plug(int address);
  /// The cable is pulled: in-flight bulk URBs end with -ESHUTDOWN, the node and sysfs entry go.
  void unplug();
  /// Bytes the board will put on its bulk IN endpoint, in chunks of varying size.
  void send(std::span<const std::uint8_t> bytes);
  /// The endpoint halts: the next bulk URB ends with -EPIPE (a stall) and the endpoint stays
  /// halted, delivering nothing, until the host clears it (CLEAR_HALT).
  void stall();

  [[nodiscard]] size_t bytes_waiting() const;
  [[nodiscard]] size_t max_bulk_in_flight() const;
  [[nodiscard]] size_t bulk_urb_bytes() const;  ///< buffer length of the bulk URBs seen
  [[nodiscard]] bool claimed() const;
  [[nodiscard]] int halts_cleared() const;

 private:
  static gboolean on_ioctl(UMockdevIoctlBase* handler, UMockdevIoctlClient* client, gpointer self);
  gboolean handle(UMockdevIoctlClient* client);
  void submit(UMockdevIoctlClient* client);
  void reap(UMockdevIoctlClient* client);
  [[nodiscard]] std::vector<std::uint8_t> string_descriptor(int index) const;
  [[nodiscard]] std::string devnode() const;

  UMockdevTestbed* bed_;
  UMockdevIoctlBase* handler_;
  std::string sys_name_;
  int bus_, address_ = 0;
  UsbDescriptor descriptor_;

  mutable std::mutex mutex_;  // the handler runs in umockdev's worker thread
  bool present_ = false, claimed_ = false;
  bool stall_pending_ = false, halted_ = false;
  int halts_cleared_ = 0;
  std::deque<std::uint8_t> waiting_;
  // URBs by the open file they came through (the kernel keeps them per file: two threads that
  // open the device at once, to read its serial, reap only their own).
  using Urb = std::pair<UMockdevIoctlClient*, UMockdevIoctlData*>;
  std::deque<Urb> bulk_in_flight_;  // submitted, not yet reaped (we hold a ref)
  std::deque<Urb> done_;            // completed, to be reaped first
  size_t max_in_flight_ = 0, urb_bytes_ = 0, chunk_ = 0;
};

}  // namespace gyrofuse::test
