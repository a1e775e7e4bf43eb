#include "gyrofuse/link/usb.hpp"

#include <fmt/format.h>
#include <libusb.h>

#include <algorithm>
#include <charconv>
#include <chrono>
#include <functional>

#include "gyrofuse/base/error.hpp"

namespace gyrofuse::link {

namespace {

using Clock = std::chrono::steady_clock;

std::string usb_error(int code) { return fmt::format("{} ({})", libusb_strerror(code), libusb_error_name(code)); }

/// One libusb context, shared by the source and its links so that it outlives both.
class UsbContext {
 public:
  UsbContext() {
    if (const int r = libusb_init(&ctx_); r < 0) throw Error(ErrorKind::kLink, "libusb: cannot start: " + usb_error(r));
  }
  ~UsbContext() { libusb_exit(ctx_); }
  UsbContext(const UsbContext&) = delete;
  UsbContext& operator=(const UsbContext&) = delete;
  [[nodiscard]] libusb_context* get() const { return ctx_; }

  /// Runs libusb's event loop for at most `wait` (transfer and hotplug callbacks run in here).
  int handle_events(std::chrono::microseconds wait) const {
    timeval tv{static_cast<time_t>(wait.count() / 1'000'000), static_cast<suseconds_t>(wait.count() % 1'000'000)};
    return libusb_handle_events_timeout_completed(ctx_, &tv, nullptr);
  }

 private:
  libusb_context* ctx_ = nullptr;
};

/// A matching device, opened for inspection.
struct Probe {
  UsbBoard board;
  libusb_device_handle* handle = nullptr;
  int interface_number = -1;
  std::uint8_t endpoint = 0;
  int packet_bytes = 0;
};

/// The first vendor-class interface (alternate setting 0) of the active configuration that
/// has a bulk IN endpoint.
bool find_bulk_in(libusb_device* dev, Probe& p) {
  libusb_config_descriptor* cfg = nullptr;
  if (const int r = libusb_get_active_config_descriptor(dev, &cfg); r < 0) {
    p.board.problem = "no active configuration: " + usb_error(r);
    return false;
  }
  for (int i = 0; i < cfg->bNumInterfaces && p.interface_number < 0; ++i) {
    if (cfg->interface[i].num_altsetting < 1) continue;
    const libusb_interface_descriptor& alt = cfg->interface[i].altsetting[0];
    if (alt.bInterfaceClass != LIBUSB_CLASS_VENDOR_SPEC) continue;
    for (int e = 0; e < alt.bNumEndpoints; ++e) {
      const libusb_endpoint_descriptor& ep = alt.endpoint[e];
      if ((ep.bmAttributes & 0x03) == LIBUSB_TRANSFER_TYPE_BULK && (ep.bEndpointAddress & LIBUSB_ENDPOINT_IN) != 0) {
        p.interface_number = alt.bInterfaceNumber;
        p.endpoint = ep.bEndpointAddress;
        p.packet_bytes = std::max(1, ep.wMaxPacketSize & 0x7ff);
        break;
      }
    }
  }
  libusb_free_config_descriptor(cfg);
  if (p.interface_number < 0) p.board.problem = "no vendor-class interface with a bulk IN endpoint";
  return p.interface_number >= 0;
}

/// Opens every device with the identity's VID:PID in turn. `take` may keep the probe's handle
/// (returns true); otherwise the handle is closed.
void probe_devices(libusb_context* ctx, const UsbId& id, const std::function<bool(Probe&)>& take) {
  libusb_device** list = nullptr;
  const ssize_t n = libusb_get_device_list(ctx, &list);
  if (n < 0) throw Error(ErrorKind::kLink, "libusb: cannot list devices: " + usb_error(static_cast<int>(n)));
  for (ssize_t i = 0; i < n; ++i) {
    libusb_device* dev = list[i];
    libusb_device_descriptor d{};
    if (libusb_get_device_descriptor(dev, &d) != 0 || d.idVendor != id.vid || d.idProduct != id.pid) continue;
    Probe p;
    p.board.bus = libusb_get_bus_number(dev);
    p.board.address = libusb_get_device_address(dev);
    if (const int r = libusb_open(dev, &p.handle); r < 0) {
      p.board.problem = "cannot open: " + usb_error(r) + (r == LIBUSB_ERROR_ACCESS ? "; a udev rule must grant access" : "");
      p.handle = nullptr;
    } else {
      if (d.iSerialNumber != 0) {
        unsigned char text[256];
        const int len = libusb_get_string_descriptor_ascii(p.handle, d.iSerialNumber, text, sizeof text);
        if (len > 0) p.board.serial.assign(reinterpret_cast<const char*>(text), static_cast<size_t>(len));
      }
      if (!id.serial.empty() && p.board.serial != id.serial)
        p.board.problem = fmt::format("serial number '{}', not '{}'", p.board.serial, id.serial);
      else
        find_bulk_in(dev, p);
    }
    if (!take(p) && p.handle) libusb_close(p.handle);
  }
  libusb_free_device_list(list, 1);
}

/// The open bulk IN endpoint, with `transfers_in_flight` transfers kept submitted. Every
/// callback runs inside read(), in the caller's thread; transfers on one endpoint complete in
/// submission order, so the bytes queue up in wire order.
class UsbBulkLink final : public ByteLink {
 public:
  UsbBulkLink(std::shared_ptr<UsbContext> ctx, const Probe& p, const UsbSettings& s)
      : ctx_(std::move(ctx)), handle_(p.handle), interface_number_(p.interface_number), endpoint_(p.endpoint),
        where_(fmt::format("usb bus {:03d} address {:03d} interface {} endpoint 0x{:02x}", p.board.bus, p.board.address,
                           p.interface_number, p.endpoint)) {
    const int packet = p.packet_bytes;
    const int bytes = (s.transfer_bytes + packet - 1) / packet * packet;  // whole packets: no overflow
    for (int i = 0; i < s.transfers_in_flight; ++i) {
      auto slot = std::make_unique<Slot>();
      slot->link = this;
      slot->buffer.resize(static_cast<size_t>(bytes));
      slot->transfer = libusb_alloc_transfer(0);
      if (!slot->transfer) throw Error(ErrorKind::kLink, "libusb: cannot allocate a transfer");
      slots_.push_back(std::move(slot));
    }
    for (auto& slot : slots_) submit(*slot);
  }

  ~UsbBulkLink() override {
    stopping_ = true;
    for (auto& slot : slots_)
      if (slot->in_flight) libusb_cancel_transfer(slot->transfer);
    const auto until = Clock::now() + std::chrono::seconds(1);
    while (in_flight_ > 0 && Clock::now() < until) ctx_->handle_events(std::chrono::milliseconds(50));
    libusb_release_interface(handle_, interface_number_);  // fails harmlessly after an unplug
    libusb_close(handle_);  // drops any transfer the kernel never gave back
    for (auto& slot : slots_) libusb_free_transfer(slot->transfer);
  }
  UsbBulkLink(const UsbBulkLink&) = delete;
  UsbBulkLink& operator=(const UsbBulkLink&) = delete;
  UsbBulkLink(UsbBulkLink&&) = delete;
  UsbBulkLink& operator=(UsbBulkLink&&) = delete;

  ReadResult read(std::span<std::uint8_t> buffer, int timeout_ms) override {
    const auto until = Clock::now() + std::chrono::milliseconds(timeout_ms);
    while (queued_from_ == queued_.size() && !end_) {
      if (stalled_ && in_flight_ == 0) recover_from_stall();
      const auto left = std::chrono::duration_cast<std::chrono::microseconds>(until - Clock::now());
      if (left.count() <= 0) break;
      if (const int r = ctx_->handle_events(left); r < 0 && r != LIBUSB_ERROR_INTERRUPTED)
        end_ = ReadResult{ReadStatus::kError, 0, "libusb event handling failed: " + usb_error(r)};
    }
    if (queued_from_ < queued_.size()) {
      const size_t n = std::min(buffer.size(), queued_.size() - queued_from_);
      std::copy_n(queued_.begin() + static_cast<std::ptrdiff_t>(queued_from_), n, buffer.begin());
      queued_from_ += n;
      if (queued_from_ == queued_.size()) {
        queued_.clear();
        queued_from_ = 0;
      }
      return {ReadStatus::kData, n, {}};
    }
    if (end_) return *end_;
    return {ReadStatus::kTimeout, 0, {}};
  }

  [[nodiscard]] std::optional<SerialCounters> counters() const override { return std::nullopt; }
  [[nodiscard]] std::string where() const override { return where_; }

 private:
  struct Slot {
    UsbBulkLink* link = nullptr;
    libusb_transfer* transfer = nullptr;
    std::vector<unsigned char> buffer;
    bool in_flight = false;
  };

  /// Consecutive failed transfers before the link counts as broken and is reopened.
  static constexpr int kMaxConsecutiveErrors = 16;

  void submit(Slot& slot) {
    libusb_fill_bulk_transfer(slot.transfer, handle_, endpoint_, slot.buffer.data(), static_cast<int>(slot.buffer.size()),
                              &UsbBulkLink::on_complete, &slot, 0);
    const int r = libusb_submit_transfer(slot.transfer);
    if (r == 0) {
      slot.in_flight = true;
      ++in_flight_;
    } else if (!end_) {
      end_ = r == LIBUSB_ERROR_NO_DEVICE ? ReadResult{ReadStatus::kHangup, 0, "USB device disconnected (submit: " + usb_error(r) + ")"}
                                         : ReadResult{ReadStatus::kError, 0, "cannot submit a bulk IN transfer: " + usb_error(r)};
    }
  }

  void recover_from_stall() {
    stalled_ = false;
    if (const int r = libusb_clear_halt(handle_, endpoint_); r < 0) {
      end_ = ReadResult{ReadStatus::kError, 0, "bulk IN endpoint stalled and cannot be cleared: " + usb_error(r)};
      return;
    }
    for (auto& slot : slots_)
      if (!slot->in_flight) submit(*slot);
  }

  static void LIBUSB_CALL on_complete(libusb_transfer* t) {
    auto& slot = *static_cast<Slot*>(t->user_data);
    UsbBulkLink& self = *slot.link;
    slot.in_flight = false;
    --self.in_flight_;
    if (t->status == LIBUSB_TRANSFER_CANCELLED) {  // bytes that arrived before the cancel still count
      self.queued_.insert(self.queued_.end(), slot.buffer.begin(), slot.buffer.begin() + t->actual_length);
      return;
    }
    if (self.stopping_) return;
    switch (t->status) {
      case LIBUSB_TRANSFER_COMPLETED:
        self.queued_.insert(self.queued_.end(), slot.buffer.begin(), slot.buffer.begin() + t->actual_length);
        self.consecutive_errors_ = 0;
        break;
      case LIBUSB_TRANSFER_NO_DEVICE:
        if (!self.end_) self.end_ = ReadResult{ReadStatus::kHangup, 0, "USB device disconnected"};
        return;
      case LIBUSB_TRANSFER_STALL:
        // The endpoint is halted and the transfers queued behind this one would wait forever:
        // take them back; read() clears the halt once all have returned, then resubmits.
        self.stalled_ = true;
        for (auto& other : self.slots_)
          if (other->in_flight) libusb_cancel_transfer(other->transfer);
        return;
      default:  // ERROR, OVERFLOW, TIMED_OUT: bytes of this transfer are lost; retry a bounded number of times
        if (++self.consecutive_errors_ >= kMaxConsecutiveErrors && !self.end_)
          self.end_ = ReadResult{ReadStatus::kError, 0,
                                 fmt::format("bulk IN failed {} times in a row ({})", self.consecutive_errors_,
                                             libusb_error_name(static_cast<int>(t->status)))};
        break;
    }
    if (!self.end_) self.submit(slot);
  }

  std::shared_ptr<UsbContext> ctx_;
  libusb_device_handle* handle_;
  int interface_number_;
  std::uint8_t endpoint_;
  std::string where_;
  std::vector<std::unique_ptr<Slot>> slots_;  // stable addresses: each is a transfer's user_data
  std::vector<std::uint8_t> queued_;
  size_t queued_from_ = 0;
  int in_flight_ = 0;
  int consecutive_errors_ = 0;
  bool stopping_ = false, stalled_ = false;
  std::optional<ReadResult> end_;  ///< the hang-up or error, reported once the queued bytes are read
};

class UsbSource final : public LinkSource {
 public:
  UsbSource(UsbId id, UsbSettings settings) : id_(std::move(id)), settings_(settings), ctx_(std::make_shared<UsbContext>()) {
    if (settings_.transfers_in_flight < 1 || settings_.transfers_in_flight > 64 || settings_.transfer_bytes < 64 ||
        settings_.transfer_bytes > (1 << 20))
      throw Error(ErrorKind::kBadInput, fmt::format("USB settings: {} transfers of {} bytes; need 1..64 transfers of 64 B..1 MiB",
                                                    settings_.transfers_in_flight, settings_.transfer_bytes));
    if (libusb_has_capability(LIBUSB_CAP_HAS_HOTPLUG) != 0)
      hotplug_ = libusb_hotplug_register_callback(ctx_->get(), LIBUSB_HOTPLUG_EVENT_DEVICE_ARRIVED, 0, id_.vid, id_.pid,
                                                  LIBUSB_HOTPLUG_MATCH_ANY, &UsbSource::on_arrival, this, &hotplug_handle_) == 0;
  }
  ~UsbSource() override {
    if (hotplug_) libusb_hotplug_deregister_callback(ctx_->get(), hotplug_handle_);
  }
  UsbSource(const UsbSource&) = delete;
  UsbSource& operator=(const UsbSource&) = delete;
  UsbSource(UsbSource&&) = delete;
  UsbSource& operator=(UsbSource&&) = delete;

  std::unique_ptr<ByteLink> connect(std::string& error) override {
    arrived_ = false;
    std::vector<Probe> usable;
    std::vector<std::string> seen;
    probe_devices(ctx_->get(), id_, [&](Probe& p) {
      if (!p.board.problem.empty()) {
        seen.push_back(fmt::format("bus {:03d} address {:03d}: {}", p.board.bus, p.board.address, p.board.problem));
        return false;
      }
      usable.push_back(p);
      return true;
    });
    if (usable.empty()) {
      error = fmt::format("{}: no such device{}", name(), seen.empty() ? "" : fmt::format(" ({})", fmt::join(seen, "; ")));
      return nullptr;
    }
    if (usable.size() > 1) {
      // Two boards answer: recording either could be the wrong one, so neither is.
      std::vector<std::string> serials;
      for (const Probe& p : usable) {
        serials.push_back(fmt::format("'{}' on bus {:03d} address {:03d}", p.board.serial, p.board.bus, p.board.address));
        libusb_close(p.handle);
      }
      error = fmt::format("{}: {} boards match ({}); name one with VID:PID:SERIAL", name(), usable.size(), fmt::join(serials, ", "));
      return nullptr;
    }
    const Probe* chosen = &usable.front();
    libusb_set_auto_detach_kernel_driver(chosen->handle, 1);  // LIBUSB_ERROR_NOT_SUPPORTED off Linux: harmless
    if (const int r = libusb_claim_interface(chosen->handle, chosen->interface_number); r < 0) {
      error = fmt::format("{}: cannot claim interface {}: {}", name(), chosen->interface_number, usb_error(r));
      libusb_close(chosen->handle);
      return nullptr;
    }
    return std::make_unique<UsbBulkLink>(ctx_, *chosen, settings_);
  }

  void wait_for_device(double max_s, const std::function<bool()>& stop) override {
    if (!hotplug_) {
      LinkSource::wait_for_device(max_s, stop);
      return;
    }
    const auto until = Clock::now() + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(max_s));
    while (Clock::now() < until && !stop() && !arrived_) ctx_->handle_events(std::chrono::milliseconds(20));
  }

  [[nodiscard]] std::string name() const override { return "libusb " + id_.text(); }
  [[nodiscard]] nlohmann::json settings() const override {
    return {{"usb", id_.text()}, {"transfers_in_flight", settings_.transfers_in_flight}, {"transfer_bytes", settings_.transfer_bytes},
            {"hotplug", hotplug_}};
  }

 private:
  static int LIBUSB_CALL on_arrival(libusb_context*, libusb_device*, libusb_hotplug_event, void* self) {
    static_cast<UsbSource*>(self)->arrived_ = true;
    return 0;  // stay registered
  }

  UsbId id_;
  UsbSettings settings_;
  std::shared_ptr<UsbContext> ctx_;
  bool hotplug_ = false, arrived_ = false;
  libusb_hotplug_callback_handle hotplug_handle_{};
};

}  // namespace

std::string UsbId::text() const { return fmt::format("{:04x}:{:04x}{}", vid, pid, serial.empty() ? "" : ":" + serial); }

std::optional<UsbId> parse_usb_id(std::string_view text, std::string& error) {
  const size_t first = text.find(':');
  const size_t second = first == std::string_view::npos ? first : text.find(':', first + 1);
  UsbId id;
  auto hex16 = [&](std::string_view part, const char* what, std::uint16_t& out) {
    unsigned value = 0;
    const auto [end, ec] = std::from_chars(part.data(), part.data() + part.size(), value, 16);
    if (part.empty() || part.size() > 4 || ec != std::errc() || end != part.data() + part.size()) {
      error = fmt::format("'{}': the {} '{}' must be 1 to 4 hex digits (VID:PID[:SERIAL])", text, what, part);
      return false;
    }
    out = static_cast<std::uint16_t>(value);
    return true;
  };
  if (first == std::string_view::npos) {
    error = fmt::format("'{}': expected VID:PID[:SERIAL] in hex, for example 1209:0001", text);
    return std::nullopt;
  }
  const std::string_view pid = second == std::string_view::npos ? text.substr(first + 1) : text.substr(first + 1, second - first - 1);
  if (!hex16(text.substr(0, first), "vendor ID", id.vid) || !hex16(pid, "product ID", id.pid)) return std::nullopt;
  if (second != std::string_view::npos) {
    id.serial = std::string(text.substr(second + 1));
    if (id.serial.empty()) {
      error = fmt::format("'{}': the serial number after the second ':' is empty", text);
      return std::nullopt;
    }
  }
  return id;
}

std::vector<UsbBoard> list_usb_boards(const UsbId& id) {
  UsbContext ctx;
  std::vector<UsbBoard> boards;
  probe_devices(ctx.get(), id, [&](Probe& p) {
    boards.push_back(p.board);
    return false;
  });
  return boards;
}

std::unique_ptr<LinkSource> usb_source(UsbId id, UsbSettings settings) {
  return std::make_unique<UsbSource>(std::move(id), settings);
}

}  // namespace gyrofuse::link
