#include "gyrofuse/link/archive.hpp"

#include <fcntl.h>
#include <sys/file.h>
#include <fmt/format.h>
#include <sys/stat.h>
#include <unistd.h>
#include <zlib.h>

#include <cerrno>
#include <cstring>
#include <fstream>
#include <utility>
#include <vector>

#include "gyrofuse/base/error.hpp"

namespace gyrofuse::link {

namespace {

// File header: 16 bytes. Records, little-endian:
//   u32 magic "GFRC" | u8 type | u8 0 | u16 0 | u32 payload length | i64 mono_ns | i64 utc_ns |
//   payload | u32 CRC-32 (zlib) of everything from the magic to the end of the payload.
constexpr char kFileMagic[16] = {'G', 'Y', 'R', 'O', 'F', 'U', 'S', 'E', '-', 'R', 'A', 'W', '-', 'v', '1', '\n'};
constexpr std::uint32_t kRecordMagic = 0x43524647;  // "GFRC" little-endian
constexpr size_t kRecordHead = 4 + 4 + 4 + 8 + 8;
constexpr std::uint32_t kMaxPayload = 16u << 20;

std::int64_t now_ns(clockid_t clock) {
  timespec ts{};
  clock_gettime(clock, &ts);
  return static_cast<std::int64_t>(ts.tv_sec) * 1'000'000'000 + ts.tv_nsec;
}

void put(std::vector<std::uint8_t>& out, std::uint64_t v, int bytes) {
  for (int i = 0; i < bytes; ++i) out.push_back(static_cast<std::uint8_t>(v >> (8 * i)));
}
std::uint64_t get(const std::uint8_t* p, int bytes) {
  std::uint64_t v = 0;
  for (int i = bytes - 1; i >= 0; --i) v = (v << 8) | p[i];
  return v;
}

}  // namespace

ArchiveWriter::ArchiveWriter(const std::filesystem::path& path, std::function<Stamp()> clock)
    : path_(path), last_sync_(std::chrono::steady_clock::now()), clock_(std::move(clock)) {
  fd_ = ::open(path.c_str(), O_WRONLY | O_CREAT | O_APPEND | O_CLOEXEC, 0644);
  if (fd_ < 0) throw Error(ErrorKind::kLink, fmt::format("{}: cannot open archive: {}", path.string(), std::strerror(errno)));
  if (::flock(fd_, LOCK_EX | LOCK_NB) != 0) {
    const int err = errno;
    ::close(fd_);
    fd_ = -1;
    throw Error(ErrorKind::kBadInput,
                err == EWOULDBLOCK ? fmt::format("{}: another capture is writing this archive (it holds its lock); stop it, or "
                                                 "capture into another directory",
                                                 path.string())
                                   : fmt::format("{}: cannot lock the archive: {}", path.string(), std::strerror(err)));
  }
  struct stat st {};
  ::fstat(fd_, &st);
  offset_ = static_cast<std::uint64_t>(st.st_size);
  if (offset_ == 0) {
    if (::write(fd_, kFileMagic, sizeof kFileMagic) != static_cast<ssize_t>(sizeof kFileMagic)) {
      const int err = errno;
      ::close(fd_);
      fd_ = -1;
      throw Error(ErrorKind::kBadInput, fmt::format("{}: cannot write archive header: {}", path.string(), std::strerror(err)));
    }
    offset_ = sizeof kFileMagic;
    ::fdatasync(fd_);
  }
}

ArchiveWriter::~ArchiveWriter() {
  if (fd_ >= 0) {
    ::fdatasync(fd_);
    ::close(fd_);
  }
}

bool ArchiveWriter::refuse(const char* what, std::uint64_t at, int err) {
  error_ = fmt::format("{}: offset {}: {} failed: {}", path_.string(), at, what, std::strerror(err));
  return false;
}

bool ArchiveWriter::append(RecordType type, std::span<const std::uint8_t> payload) {
  std::vector<std::uint8_t> rec;
  rec.reserve(kRecordHead + payload.size() + 4);
  put(rec, kRecordMagic, 4);
  put(rec, static_cast<std::uint8_t>(type), 1);
  put(rec, 0, 3);
  put(rec, payload.size(), 4);
  const Stamp at = clock_ ? clock_() : Stamp{now_ns(CLOCK_MONOTONIC), now_ns(CLOCK_REALTIME)};
  put(rec, static_cast<std::uint64_t>(at.mono_ns), 8);
  put(rec, static_cast<std::uint64_t>(at.utc_ns), 8);
  rec.insert(rec.end(), payload.begin(), payload.end());
  put(rec, crc32(0L, rec.data(), static_cast<uInt>(rec.size())), 4);
  // One write(2) per record: after a SIGKILL the kernel still holds every byte written, so at
  // most the record being written is lost; fdatasync bounds a power loss to one second.
  size_t done = 0;
  while (done < rec.size()) {
    const ssize_t n = ::write(fd_, rec.data() + done, rec.size() - done);
    if (n < 0 && errno == EINTR) continue;
    if (n < 0) {
      const int err = errno;
      // Cut a torn record off again, so that the archive ends with a whole record.
      if (done > 0 && ::ftruncate(fd_, static_cast<off_t>(offset_)) != 0) return refuse("write (and cutting the torn record)", offset_ + done, err);
      return refuse("write", offset_ + done, err);
    }
    done += static_cast<size_t>(n);
  }
  offset_ += rec.size();
  return sync_if_due();
}

bool ArchiveWriter::data(std::span<const std::uint8_t> bytes) { return bytes.empty() || append(RecordType::kData, bytes); }

bool ArchiveWriter::event(const std::string& event, const std::string& fields) {
  const std::string text = fmt::format("{{\"event\":\"{}\"{}{}}}", event, fields.empty() ? "" : ",", fields);
  return append(RecordType::kEvent, std::span<const std::uint8_t>(reinterpret_cast<const std::uint8_t*>(text.data()), text.size()));
}

bool ArchiveWriter::sync_if_due() {
  return std::chrono::steady_clock::now() - last_sync_ < std::chrono::milliseconds(900) || sync();
}

bool ArchiveWriter::sync() {
  last_sync_ = std::chrono::steady_clock::now();
  return ::fdatasync(fd_) == 0 || refuse("fdatasync", offset_, errno);
}

ArchiveSummary read_archive(const std::filesystem::path& path, const std::function<void(const ArchiveRecord&)>& visit) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw Error(ErrorKind::kBadInput, fmt::format("{}: cannot open archive", path.string()));
  char magic[16];
  in.read(magic, sizeof magic);
  if (in.gcount() != sizeof magic || std::memcmp(magic, kFileMagic, sizeof magic) != 0)
    throw Error(ErrorKind::kBadInput, fmt::format("{}: offset 0: not a gyrofuse raw archive (bad file header)", path.string()));
  ArchiveSummary s;
  std::uint64_t offset = sizeof magic;
  std::vector<std::uint8_t> buf;
  while (true) {
    buf.resize(kRecordHead);
    in.read(reinterpret_cast<char*>(buf.data()), static_cast<std::streamsize>(kRecordHead));
    const auto got = static_cast<size_t>(in.gcount());
    if (got == 0) break;
    if (got < kRecordHead) {
      s.truncated = true;
      s.note = fmt::format("{}: offset {}: record header cut short ({} of {} bytes): the capture was interrupted",
                           path.string(), offset, got, kRecordHead);
      break;
    }
    const auto len = static_cast<std::uint32_t>(get(&buf[8], 4));
    if (get(buf.data(), 4) != kRecordMagic || len > kMaxPayload || (buf[4] != 1 && buf[4] != 2)) {
      s.truncated = true;
      s.note = fmt::format("{}: offset {}: corrupt record header", path.string(), offset);
      break;
    }
    buf.resize(kRecordHead + len + 4);
    in.read(reinterpret_cast<char*>(buf.data() + kRecordHead), len + 4);
    if (static_cast<size_t>(in.gcount()) != len + 4) {
      s.truncated = true;
      s.note = fmt::format("{}: offset {}: record cut short: the capture was interrupted", path.string(), offset);
      break;
    }
    const std::uint32_t crc = static_cast<std::uint32_t>(get(&buf[kRecordHead + len], 4));
    if (crc32(0L, buf.data(), static_cast<uInt>(kRecordHead + len)) != crc) {
      s.truncated = true;
      s.note = fmt::format("{}: offset {}: record CRC mismatch", path.string(), offset);
      break;
    }
    ArchiveRecord r;
    r.type = static_cast<RecordType>(buf[4]);
    r.mono_ns = static_cast<std::int64_t>(get(&buf[12], 8));
    r.utc_ns = static_cast<std::int64_t>(get(&buf[20], 8));
    r.payload = std::span<const std::uint8_t>(buf.data() + kRecordHead, len);
    r.offset = offset;
    visit(r);
    ++s.records;
    if (r.type == RecordType::kData) s.data_bytes += len;
    offset += kRecordHead + len + 4;
    s.valid_bytes = offset;
  }
  if (s.valid_bytes == 0) s.valid_bytes = sizeof magic;
  return s;
}

}  // namespace gyrofuse::link
