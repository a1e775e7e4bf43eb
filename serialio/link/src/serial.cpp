#include "gyrofuse/link/serial.hpp"

#include <fcntl.h>
#include <fmt/format.h>
#include <linux/serial.h>
#include <poll.h>
#include <sys/ioctl.h>
#include <termios.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <vector>

#include "gyrofuse/link/usb.hpp"

namespace gyrofuse::link {

namespace {

std::string read_line(const std::filesystem::path& p) {
  std::ifstream in(p);
  std::string s;
  std::getline(in, s);
  return s;
}

speed_t standard_speed(int baud) {
  static const std::map<int, speed_t> rates = {
      {9600, B9600},       {19200, B19200},     {38400, B38400},     {57600, B57600},     {115200, B115200},
      {230400, B230400},   {460800, B460800},   {500000, B500000},   {576000, B576000},   {921600, B921600},
      {1000000, B1000000}, {1152000, B1152000}, {1500000, B1500000}, {2000000, B2000000}, {2500000, B2500000},
      {3000000, B3000000}, {3500000, B3500000}, {4000000, B4000000}};
  const auto it = rates.find(baud);
  return it == rates.end() ? 0 : it->second;
}

}  // namespace

std::string PortSpec::resolve(std::string& error) const {
  if (text.rfind("usb:", 0) != 0) {
    std::error_code ec;
    if (std::filesystem::exists(text, ec)) return text;
    error = fmt::format("{}: no such device", text);
    return {};
  }
  // usb:VID:PID[:SERIAL], matched against the USB device above each tty in sysfs.
  const auto id = parse_usb_id(std::string_view(text).substr(4), error);
  if (!id) return {};
  const std::string vid = fmt::format("{:04x}", id->vid), pid = fmt::format("{:04x}", id->pid);
  std::vector<std::string> matches, serials;
  std::error_code ec;
  for (const auto& entry : std::filesystem::directory_iterator("/sys/class/tty", ec)) {
    std::filesystem::path dev = std::filesystem::canonical(entry.path() / "device", ec);
    if (ec) {
      ec.clear();
      continue;
    }
    for (int up = 0; up < 4 && !dev.empty(); ++up, dev = dev.parent_path()) {
      if (!std::filesystem::exists(dev / "idVendor", ec)) continue;
      const std::string serial = read_line(dev / "serial");
      if (read_line(dev / "idVendor") == vid && read_line(dev / "idProduct") == pid && (id->serial.empty() || serial == id->serial)) {
        matches.push_back("/dev/" + entry.path().filename().string());
        serials.push_back(fmt::format("{} serial '{}'", matches.back(), serial));
      }
      break;
    }
  }
  std::sort(serials.begin(), serials.end());
  if (matches.size() == 1) return matches.front();
  error = matches.empty() ? fmt::format("{}: no such device", text)
                          : fmt::format("{}: {} adapters match ({}); name one with usb:VID:PID:SERIAL", text, matches.size(),
                                        fmt::join(serials, ", "));
  return {};
}

SerialPort::~SerialPort() { close(); }

SerialPort::SerialPort(SerialPort&& o) noexcept : fd_(o.fd_), path_(std::move(o.path_)) { o.fd_ = -1; }

SerialPort& SerialPort::operator=(SerialPort&& o) noexcept {
  if (this != &o) {
    close();
    fd_ = o.fd_;
    path_ = std::move(o.path_);
    o.fd_ = -1;
  }
  return *this;
}

void SerialPort::close() {
  if (fd_ >= 0) ::close(fd_);
  fd_ = -1;
}

std::optional<SerialPort> SerialPort::open(const std::string& path, const SerialSettings& s, std::string& error) {
  if (s.baud < 50 || s.baud > 4'000'000) {
    error = fmt::format("--baud {}: must be 50..4000000", s.baud);
    return std::nullopt;
  }
  const int fd = ::open(path.c_str(), O_RDWR | O_NOCTTY | O_NONBLOCK | O_CLOEXEC);
  if (fd < 0) {
    error = fmt::format("{}: cannot open: {}", path, std::strerror(errno));
    return std::nullopt;
  }
  termios tio{};
  if (tcgetattr(fd, &tio) != 0) {
    error = fmt::format("{}: not a serial port: {}", path, std::strerror(errno));
    ::close(fd);
    return std::nullopt;
  }
  cfmakeraw(&tio);  // raw 8N1, no flow control
  tio.c_cflag |= CLOCAL | CREAD;
  tio.c_cflag &= ~static_cast<tcflag_t>(CSTOPB | CRTSCTS);
  tio.c_cc[VMIN] = 0;
  tio.c_cc[VTIME] = 0;
  const speed_t sp = standard_speed(s.baud);
  if (sp != 0) cfsetspeed(&tio, sp);
  if (tcsetattr(fd, TCSANOW, &tio) != 0 || (sp == 0 && !set_custom_baud(fd, s.baud))) {
    error = fmt::format("{}: cannot set {} baud 8N1: {}", path, s.baud, std::strerror(errno));
    ::close(fd);
    return std::nullopt;
  }
  SerialPort port;
  port.fd_ = fd;
  port.path_ = path;
  return port;
}

ReadResult SerialPort::read(std::span<std::uint8_t> buffer, int timeout_ms) {
  pollfd p{fd_, POLLIN, 0};
  const int r = ::poll(&p, 1, timeout_ms);
  if (r < 0) {
    if (errno == EINTR) return {ReadStatus::kTimeout, 0, {}};
    return {ReadStatus::kError, 0, std::strerror(errno)};
  }
  if (r == 0) return {ReadStatus::kTimeout, 0, {}};
  const ssize_t n = ::read(fd_, buffer.data(), buffer.size());
  if (n > 0) return {ReadStatus::kData, static_cast<size_t>(n), {}};
  if (n < 0 && (errno == EAGAIN || errno == EINTR)) return {ReadStatus::kTimeout, 0, {}};
  // EIO (USB adapter unplugged, pty master closed) or end of file: the device went away.
  return {ReadStatus::kHangup, 0, n < 0 ? std::strerror(errno) : "end of file"};
}

std::optional<SerialCounters> SerialPort::counters() const {
  serial_icounter_struct ic{};
  if (::ioctl(fd_, TIOCGICOUNT, &ic) != 0) return std::nullopt;
  return SerialCounters{static_cast<std::uint64_t>(ic.overrun), static_cast<std::uint64_t>(ic.buf_overrun),
                        static_cast<std::uint64_t>(ic.frame), static_cast<std::uint64_t>(ic.parity)};
}

namespace {

class SerialSource final : public LinkSource {
 public:
  SerialSource(PortSpec port, SerialSettings settings) : port_(std::move(port)), settings_(settings) {}
  std::unique_ptr<ByteLink> connect(std::string& error) override {
    const std::string path = port_.resolve(error);
    if (path.empty()) return nullptr;
    auto port = SerialPort::open(path, settings_, error);
    return port ? std::make_unique<SerialPort>(std::move(*port)) : nullptr;
  }
  [[nodiscard]] std::string name() const override { return port_.text; }
  [[nodiscard]] nlohmann::json settings() const override { return {{"baud", settings_.baud}, {"format", "8N1"}}; }

 private:
  PortSpec port_;
  SerialSettings settings_;
};

}  // namespace

std::unique_ptr<LinkSource> serial_source(PortSpec port, SerialSettings settings) {
  return std::make_unique<SerialSource>(std::move(port), settings);
}

}  // namespace gyrofuse::link
