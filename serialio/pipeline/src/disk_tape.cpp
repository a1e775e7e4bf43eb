#include "gyrofuse/pipeline/disk_tape.hpp"

#include <fcntl.h>
#include <unistd.h>

#include <cerrno>
#include <cstdint>
#include <cstring>
#include <string>

#include "gyrofuse/base/error.hpp"

namespace gyrofuse::pipeline {

namespace {

/// An unnamed file: O_TMPFILE where the file system has it, else made and unlinked at once.
int unnamed_file(const std::filesystem::path& dir) {
  int fd = ::open(dir.c_str(), O_TMPFILE | O_RDWR | O_CLOEXEC, 0600);
  if (fd >= 0) return fd;
  std::string name = (dir / "gyrofuse-tape-XXXXXX").string();
  fd = ::mkostemp(name.data(), O_CLOEXEC);
  if (fd < 0) throw_environment("disk tape in " + dir.string() + ": " + std::strerror(errno));
  ::unlink(name.c_str());
  return fd;
}

std::string where(const std::filesystem::path& dir, std::size_t offset) {
  return "disk tape in " + dir.string() + " at byte " + std::to_string(offset);
}

}  // namespace

template <typename T>
DiskTape<T>::DiskTape(std::size_t steps, const std::filesystem::path& dir) : fd_(unnamed_file(dir)), dir_(dir) {
  try {
    resize(steps);
  } catch (const Error&) {
    ::close(fd_);
    throw;
  }
}

template <typename T>
void DiskTape<T>::resize(std::size_t steps) {
  if (::ftruncate(fd_, static_cast<off_t>(steps * sizeof(T))) != 0)
    throw_environment("disk tape of " + std::to_string(steps * sizeof(T)) + " bytes in " + dir_.string() + ": " + std::strerror(errno));
  steps_ = steps;
}

template <typename T>
DiskTape<T>::~DiskTape() {
  ::close(fd_);
}

template <typename T>
void DiskTape<T>::read(std::size_t first, std::span<T> out) const {
  if (first > steps_ || out.size() > steps_ - first) throw_bad_input("disk tape: steps beyond its end");
  auto* bytes = reinterpret_cast<char*>(out.data());
  std::size_t done = 0, total = out.size_bytes(), offset = first * sizeof(T);
  while (done < total) {
    const ssize_t got = ::pread(fd_, bytes + done, total - done, static_cast<off_t>(offset + done));
    if (got < 0 && errno == EINTR) continue;
    if (got <= 0) throw_environment(where(dir_, offset + done) + ": " + (got < 0 ? std::strerror(errno) : "short read"));
    done += static_cast<std::size_t>(got);
  }
}

template <typename T>
void DiskTape<T>::write(std::size_t first, std::span<const T> in) {
  if (first > steps_ || in.size() > steps_ - first) throw_bad_input("disk tape: steps beyond its end");
  const auto* bytes = reinterpret_cast<const char*>(in.data());
  std::size_t done = 0, total = in.size_bytes(), offset = first * sizeof(T);
  while (done < total) {
    const ssize_t put = ::pwrite(fd_, bytes + done, total - done, static_cast<off_t>(offset + done));
    if (put < 0 && errno == EINTR) continue;
    if (put <= 0) throw_environment(where(dir_, offset + done) + ": " + (put < 0 ? std::strerror(errno) : "nothing written"));
    done += static_cast<std::size_t>(put);
  }
}

template class DiskTape<std::int16_t>;
template class DiskTape<float>;
template class DiskTape<double>;

core::FloatTapes disk_float_tapes(const std::filesystem::path& dir) {
  return [dir](std::size_t steps) -> std::unique_ptr<core::StepTape<float>> { return std::make_unique<DiskTape<float>>(steps, dir); };
}

}  // namespace gyrofuse::pipeline
