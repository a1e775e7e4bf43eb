#include "gyrofuse/link/archive.hpp"

#include <fcntl.h>
#include <sys/file.h>
#include <fmt/format.h>
#include <sys/stat.h>
#include <unistd.h>
#include <zlib.h>

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <fstream>
#include <memory>
#include <optional>
#include <utility>
#include <vector>

#include "gyrofuse/base/error.hpp"
#include "volume_zstd.hpp"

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


/// Volume k's number from its file name beside `first`: raw.gfa is 0, raw.0007.gfa is 7; nullopt
/// for any other name.
bool is_compressed(const std::filesystem::path& path) { return path.extension() == detail::kZstdExtension; }

std::optional<std::uint32_t> volume_number(const std::filesystem::path& first, const std::filesystem::path& file) {
  if (file.filename() == first.filename()) return 0u;
  std::string name = file.filename().string();
  if (is_compressed(file)) name.resize(name.size() - std::string(detail::kZstdExtension).size());
  const std::string stem = first.stem().string() + ".", ext = first.extension().string();
  if (name.size() <= stem.size() + ext.size() || name.compare(0, stem.size(), stem) != 0 ||
      name.compare(name.size() - ext.size(), ext.size(), ext) != 0)
    return std::nullopt;
  const std::string digits = name.substr(stem.size(), name.size() - stem.size() - ext.size());
  if (digits.size() < 4 || digits.size() > 9 || !std::all_of(digits.begin(), digits.end(), [](char c) { return c >= '0' && c <= '9'; }))
    return std::nullopt;
  const auto k = static_cast<std::uint32_t>(std::stoul(digits));
  return k > 0 ? std::optional(k) : std::nullopt;
}

/// The volumes of an archive with their numbers, in order.
std::vector<std::pair<std::uint32_t, std::filesystem::path>> numbered_volumes(const std::filesystem::path& first) {
  std::vector<std::pair<std::uint32_t, std::filesystem::path>> out;
  std::error_code ec;
  if (!std::filesystem::exists(first, ec)) return out;
  for (const auto& entry : std::filesystem::directory_iterator(first.parent_path().empty() ? "." : first.parent_path(), ec))
    if (const auto k = volume_number(first, entry.path())) out.emplace_back(*k, first.parent_path() / entry.path().filename());
  // raw.<k>.gfa sorts before raw.<k>.gfa.zst: when a compression stopped between its rename and
  // the removal of the original, the original is read and the copy ignored.
  std::sort(out.begin(), out.end());
  out.erase(std::unique(out.begin(), out.end(), [](const auto& a, const auto& b) { return a.first == b.first; }), out.end());
  return out;
}

/// Opens an archive file for appending and locks it; writes the file header when it is new.
/// Returns the descriptor and sets `size` to the file's length.
int open_locked(const std::filesystem::path& path, std::uint64_t& size) {
  const int fd = ::open(path.c_str(), O_WRONLY | O_CREAT | O_APPEND | O_CLOEXEC, 0644);
  if (fd < 0) throw Error(ErrorKind::kLink, fmt::format("{}: cannot open archive: {}", path.string(), std::strerror(errno)));
  if (::flock(fd, LOCK_EX | LOCK_NB) != 0) {
    const int err = errno;
    ::close(fd);
    throw Error(ErrorKind::kBadInput,
                err == EWOULDBLOCK ? fmt::format("{}: another capture is writing this archive (it holds its lock); stop it, or "
                                                 "capture into another directory",
                                                 path.string())
                                   : fmt::format("{}: cannot lock the archive: {}", path.string(), std::strerror(err)));
  }
  struct stat st {};
  ::fstat(fd, &st);
  size = static_cast<std::uint64_t>(st.st_size);
  if (size == 0) {
    if (::write(fd, kFileMagic, sizeof kFileMagic) != static_cast<ssize_t>(sizeof kFileMagic)) {
      const int err = errno;
      ::close(fd);
      throw Error(ErrorKind::kBadInput, fmt::format("{}: cannot write archive header: {}", path.string(), std::strerror(err)));
    }
    size = sizeof kFileMagic;
    ::fdatasync(fd);
  }
  return fd;
}

}  // namespace

std::filesystem::path volume_path(const std::filesystem::path& first, std::uint32_t k) {
  if (k == 0) return first;
  return first.parent_path() / fmt::format("{}.{:04d}{}", first.stem().string(), k, first.extension().string());
}

std::vector<std::filesystem::path> archive_volumes(const std::filesystem::path& first) {
  std::vector<std::filesystem::path> out;
  for (auto& [k, path] : numbered_volumes(first)) out.push_back(std::move(path));
  return out;
}

ArchiveWriter::ArchiveWriter(const std::filesystem::path& path, std::function<Stamp()> clock, VolumeLimit limit)
    : first_(path), path_(path), limit_(limit), last_sync_(std::chrono::steady_clock::now()), clock_(std::move(clock)) {
  lock_fd_ = fd_ = open_locked(path, offset_);
  const auto volumes = numbered_volumes(path);
  if (volumes.size() < 2) return;
  try {
    for (std::size_t i = 0; i + 1 < volumes.size(); ++i) closed_bytes_ += std::filesystem::file_size(volumes[i].second);
    open_volume(volumes.back().first);  // a capture that goes on appends to its last volume
  } catch (...) {
    ::close(lock_fd_);
    throw;
  }
}

void ArchiveWriter::open_volume(std::uint32_t k) {
  path_ = volume_path(first_, k);
  fd_ = open_locked(path_, offset_);
  volume_ = k;
  volume_start_ns_ = -1;
}

bool ArchiveWriter::rotate_if_full(std::size_t bytes, std::int64_t mono_ns) {
  if (offset_ <= sizeof kFileMagic) return true;  // a volume holds at least one record
  const bool by_bytes = limit_.max_bytes > 0 && offset_ + bytes > limit_.max_bytes;
  const bool by_time = limit_.max_s > 0.0 && volume_start_ns_ >= 0 &&
                       static_cast<double>(mono_ns - volume_start_ns_) >= limit_.max_s * 1e9;
  if (!by_bytes && !by_time) return true;
  if (::fdatasync(fd_) != 0) return refuse("fdatasync before the next volume", offset_, errno);
  const int full = fd_;
  const std::uint64_t full_bytes = offset_;
  try {
    open_volume(volume_ + 1);
  } catch (const Error& e) {
    fd_ = full;
    path_ = volume_path(first_, volume_);
    error_ = e.what();
    return false;
  }
  if (full != lock_fd_) ::close(full);
  closed_bytes_ += full_bytes;
  if (limit_.compress && volume_ > 1) compress_in_background(volume_path(first_, volume_ - 1));
  return true;
}

void ArchiveWriter::compress_in_background(const std::filesystem::path& volume) {
  compressing_.emplace_back([volume] {
    try {
      (void)compress_volume(volume);
    } catch (const std::exception&) {
      // the volume stays as it was written: nothing is lost, it is only not compressed
    }
  });
}

ArchiveWriter::~ArchiveWriter() {
  for (std::thread& t : compressing_) t.join();
  if (fd_ >= 0) {
    ::fdatasync(fd_);
    ::close(fd_);
  }
  if (lock_fd_ >= 0 && lock_fd_ != fd_) ::close(lock_fd_);
}

bool ArchiveWriter::refuse(const char* what, std::uint64_t at, int err) {
  error_ = fmt::format("{}: offset {}: {} failed: {}", path_.string(), at, what, std::strerror(err));
  return false;
}

bool ArchiveWriter::append(RecordType type, std::span<const std::uint8_t> payload) {
  const Stamp at = clock_ ? clock_() : Stamp{now_ns(CLOCK_MONOTONIC), now_ns(CLOCK_REALTIME)};
  if (!rotate_if_full(kRecordHead + payload.size() + 4, at.mono_ns)) return false;
  std::vector<std::uint8_t> rec;
  rec.reserve(kRecordHead + payload.size() + 4);
  put(rec, kRecordMagic, 4);
  put(rec, static_cast<std::uint8_t>(type), 1);
  put(rec, 0, 3);
  put(rec, payload.size(), 4);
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
  if (volume_start_ns_ < 0) volume_start_ns_ = at.mono_ns;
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

namespace {

/// A volume's bytes as written: the file itself, or a compressed one through zstd.
struct VolumeStream {
  std::ifstream plain;
  std::unique_ptr<detail::ZstdReadBuf> unzstd;
  std::istream in{nullptr};
  explicit VolumeStream(const std::filesystem::path& path) {
    if (is_compressed(path)) {
      unzstd = std::make_unique<detail::ZstdReadBuf>(path);
      if (unzstd->is_open()) in.rdbuf(unzstd.get());
    } else {
      plain.open(path, std::ios::binary);
      if (plain.is_open()) in.rdbuf(plain.rdbuf());
    }
  }
  [[nodiscard]] bool opened() const { return in.rdbuf() != nullptr; }
  /// zstd's reason a compressed volume ended early; empty otherwise.
  [[nodiscard]] std::string error() const { return unzstd ? unzstd->error() : std::string(); }
};

/// One volume's records. A file that cannot be opened or has no archive header throws
/// Error(kBadInput); with `header_error`, that is written there instead and no record is read.
ArchiveSummary read_volume(const std::filesystem::path& path, std::uint32_t volume, const std::function<void(const ArchiveRecord&)>& visit,
                           std::string* header_error) {
  VolumeStream stream(path);
  std::istream& in = stream.in;
  const bool opened = stream.opened();
  char magic[16];
  if (opened) in.read(magic, sizeof magic);
  if (!opened || in.gcount() != sizeof magic || std::memcmp(magic, kFileMagic, sizeof magic) != 0) {
    const std::string why = !opened ? fmt::format("{}: cannot open archive", path.string())
                                    : fmt::format("{}: offset 0: not a gyrofuse raw archive (bad file header)", path.string());
    if (!header_error) throw Error(ErrorKind::kBadInput, why);
    *header_error = why;
    return {};
  }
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
    r.volume = volume;
    visit(r);
    ++s.records;
    if (r.type == RecordType::kData) s.data_bytes += len;
    offset += kRecordHead + len + 4;
    s.valid_bytes = offset;
  }
  if (s.valid_bytes == 0) s.valid_bytes = sizeof magic;
  if (!stream.error().empty()) {
    s.truncated = true;
    s.note = fmt::format("{}: offset {} of its uncompressed bytes: {}", path.string(), offset, stream.error());
  }
  return s;
}

}  // namespace

ArchiveSummary read_archive(const std::filesystem::path& path, const std::function<void(const ArchiveRecord&)>& visit) {
  return read_volume(path, 0, visit, nullptr);
}

ArchiveSummary read_archive_volumes(const std::filesystem::path& first, const std::function<void(const ArchiveRecord&)>& visit,
                                    std::uint32_t from_volume) {
  auto volumes = numbered_volumes(first);
  if (volumes.size() < 2) return read_archive(first, visit);
  if (from_volume > 0) {
    std::erase_if(volumes, [&](const auto& v) { return v.first < from_volume; });
    if (volumes.empty()) return {};
  }
  ArchiveSummary total;
  total.volumes = static_cast<std::uint32_t>(volumes.size());
  total.valid_bytes = 0;
  for (const auto& [k, path] : volumes) {
    std::string header_error;
    const ArchiveSummary s = read_volume(path, k, visit, k == 0 ? nullptr : &header_error);
    total.records += s.records;
    total.data_bytes += s.data_bytes;
    total.valid_bytes += s.valid_bytes;
    const std::string note = header_error.empty() ? s.note : header_error;
    if (note.empty()) continue;
    total.truncated = true;
    total.note += (total.note.empty() ? "" : "; ") + note;
  }
  return total;
}

void read_volume_bytes(const std::filesystem::path& volume, const std::function<void(std::span<const char>)>& chunk) {
  VolumeStream stream(volume);
  std::istream& in = stream.in;
  if (!stream.opened()) throw Error(ErrorKind::kBadInput, fmt::format("{}: cannot open archive volume", volume.string()));
  std::vector<char> buf(1 << 16);
  while (in) {
    in.read(buf.data(), static_cast<std::streamsize>(buf.size()));
    if (in.gcount() > 0) chunk(std::span<const char>(buf.data(), static_cast<std::size_t>(in.gcount())));
  }
  if (!stream.error().empty()) throw Error(ErrorKind::kBadInput, fmt::format("{}: {}", volume.string(), stream.error()));
}

std::filesystem::path compress_volume(const std::filesystem::path& volume) {
  const std::filesystem::path target = volume.string() + detail::kZstdExtension;
  const std::filesystem::path partial = target.string() + ".partial";
  detail::compress_file(volume, partial);
  std::filesystem::rename(partial, target);
  std::filesystem::remove(volume);
  return target;
}

bool archive_is_being_written(const std::filesystem::path& first) {
  const int fd = ::open(first.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) return false;
  const bool locked = ::flock(fd, LOCK_SH | LOCK_NB) != 0 && errno == EWOULDBLOCK;
  ::close(fd);
  return locked;
}

std::vector<std::filesystem::path> compress_closed_volumes(const std::filesystem::path& first) {
  auto volumes = numbered_volumes(first);
  if (!volumes.empty() && archive_is_being_written(first)) volumes.pop_back();  // the writer's volume stays open
  std::vector<std::filesystem::path> done;
  for (const auto& [k, path] : volumes)
    if (k > 0 && !is_compressed(path)) done.push_back(compress_volume(path));
  return done;
}

}  // namespace gyrofuse::link
