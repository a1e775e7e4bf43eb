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

/// All `total` bytes at `offset` through pread or pwrite (`io`), as many calls as that takes;
/// Error(kEnvironment) naming the folder, the byte offset and the cause (`none` when a call
/// moves nothing).
template <typename Byte, typename Io>
void transfer(Io io, int fd, Byte* bytes, std::size_t total, std::size_t offset, const std::filesystem::path& dir, const char* none) {
  for (std::size_t done = 0; done < total;) {
    const ssize_t moved = io(fd, bytes + done, total - done, static_cast<off_t>(offset + done));
    if (moved < 0 && errno == EINTR) continue;
    if (moved <= 0)
      throw_environment("disk tape in " + dir.string() + " at byte " + std::to_string(offset + done) + ": " +
                        (moved < 0 ? std::strerror(errno) : none));
    done += static_cast<std::size_t>(moved);
  }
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
  transfer(::pread, fd_, reinterpret_cast<char*>(out.data()), out.size_bytes(), first * sizeof(T), dir_, "short read");
}

template <typename T>
void DiskTape<T>::write(std::size_t first, std::span<const T> in) {
  if (first > steps_ || in.size() > steps_ - first) throw_bad_input("disk tape: steps beyond its end");
  transfer(::pwrite, fd_, reinterpret_cast<const char*>(in.data()), in.size_bytes(), first * sizeof(T), dir_, "nothing written");
}

template class DiskTape<std::int16_t>;
template class DiskTape<float>;
template class DiskTape<double>;

template <typename T>
core::Tapes<T> disk_tapes(const std::filesystem::path& dir) {
  return [dir](std::size_t steps) -> std::unique_ptr<core::StepTape<T>> { return std::make_unique<DiskTape<T>>(steps, dir); };
}
template core::Tapes<float> disk_tapes(const std::filesystem::path&);
template core::Tapes<double> disk_tapes(const std::filesystem::path&);

template <typename T>
core::Tapes<T> bounded_tapes(std::size_t memory_steps, const std::filesystem::path& dir) {
  return [memory_steps, dir](std::size_t steps) -> std::unique_ptr<core::StepTape<T>> {
    if (steps <= memory_steps) return core::reused_memory_tape<T>(steps);
    return std::make_unique<DiskTape<T>>(steps, dir);
  };
}
template core::Tapes<float> bounded_tapes(std::size_t, const std::filesystem::path&);
template core::Tapes<double> bounded_tapes(std::size_t, const std::filesystem::path&);

}  // namespace gyrofuse::pipeline
