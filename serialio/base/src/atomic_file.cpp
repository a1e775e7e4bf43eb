#include "gyrofuse/base/atomic_file.hpp"

#include <fcntl.h>
#include <fmt/format.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>

#include "gyrofuse/base/error.hpp"

namespace gyrofuse {

namespace {

[[noreturn]] void fail(const std::filesystem::path& tmp, const char* what, int err) {
  ::unlink(tmp.c_str());
  throw_environment(fmt::format("{}: {} failed: {}", tmp.string(), what, std::strerror(err)));
}

}  // namespace

void write_file_atomically(const std::filesystem::path& path, std::string_view text) {
  const std::filesystem::path tmp = path.string() + ".partial";
  const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd < 0) throw_environment(fmt::format("{}: cannot create: {}", tmp.string(), std::strerror(errno)));
  std::size_t done = 0;
  while (done < text.size()) {
    const ssize_t n = ::write(fd, text.data() + done, text.size() - done);
    if (n < 0 && errno == EINTR) continue;
    if (n < 0) {
      const int err = errno;
      ::close(fd);
      fail(tmp, "write", err);
    }
    done += static_cast<std::size_t>(n);
  }
  if (::fsync(fd) != 0) {
    const int err = errno;
    ::close(fd);
    fail(tmp, "fsync", err);
  }
  if (::close(fd) != 0) fail(tmp, "close", errno);
  if (::rename(tmp.c_str(), path.c_str()) != 0) fail(tmp, "rename", errno);
}

void create_output_directory(const std::filesystem::path& dir) {
  std::error_code ec;
  std::filesystem::create_directories(dir, ec);
  if (ec) throw_environment(fmt::format("{}: cannot create the output directory: {}", dir.string(), ec.message()));
}

}  // namespace gyrofuse
