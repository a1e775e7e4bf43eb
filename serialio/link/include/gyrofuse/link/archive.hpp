#pragma once
// The raw archive, the source of truth (docs/protocol.md, "Raw archive"): exactly the bytes
// received, in chunks stamped with monotonic and UTC receive times, interleaved with link
// events. Append-only records, each with its own CRC-32, so a capture killed at any moment
// (SIGKILL included) reads back up to its last complete record.
#include <chrono>
#include <cstdint>
#include <filesystem>
#include <functional>
#include <span>
#include <string>

namespace gyrofuse::link {

enum class RecordType : std::uint8_t { kData = 1, kEvent = 2 };

struct ArchiveRecord {
  RecordType type = RecordType::kData;
  std::int64_t mono_ns = 0;  ///< CLOCK_MONOTONIC at receive
  std::int64_t utc_ns = 0;   ///< CLOCK_REALTIME at receive, ns since 1970
  std::span<const std::uint8_t> payload;  ///< data bytes, or the event's JSON text
  std::uint64_t offset = 0;  ///< file offset of the record
};

/// Appends records with write(2) as they come (nothing is held in user space) and calls
/// fdatasync at least once a second. Holds an advisory lock (flock) on the file while it lives,
/// so a second writer is refused; the kernel drops the lock when a writer dies, so a killed
/// capture leaves no stale lock.
///
/// A record the disk refuses (ENOSPC, EFBIG, EIO) is not stored: data() and event() return
/// false, write_error() says why, and a record written in part is cut off again, so the
/// archive stays readable to its last whole record and can be appended to later.
class ArchiveWriter {
 public:
  /// A record's receive times, CLOCK_MONOTONIC and CLOCK_REALTIME in ns.
  struct Stamp {
    std::int64_t mono_ns = 0, utc_ns = 0;
  };
  /// Creates the file, or appends to an existing archive after checking its header.
  /// Error(kBadInput) when the file cannot be opened or another writer holds it. `clock`
  /// stamps each record (a replay of a recording with its own times); empty: the system's.
  explicit ArchiveWriter(const std::filesystem::path& path, std::function<Stamp()> clock = {});
  ~ArchiveWriter();
  ArchiveWriter(const ArchiveWriter&) = delete;
  ArchiveWriter& operator=(const ArchiveWriter&) = delete;

  [[nodiscard]] bool data(std::span<const std::uint8_t> bytes);
  /// A link event: `event` is one of open, settings, error, unplug, replug, close, overrun,
  /// gap, note; `json_fields` is a JSON object body without braces (may be empty).
  [[nodiscard]] bool event(const std::string& event, const std::string& json_fields = "");
  /// fdatasync when the last one is 1 s old or more; false when it failed.
  [[nodiscard]] bool sync_if_due();
  [[nodiscard]] bool sync();
  [[nodiscard]] std::uint64_t bytes_written() const { return offset_; }
  /// The cause of the last refused write or sync, with the file and the offset.
  [[nodiscard]] const std::string& write_error() const { return error_; }

 private:
  bool append(RecordType type, std::span<const std::uint8_t> payload);
  bool refuse(const char* what, std::uint64_t at, int err);
  std::filesystem::path path_;
  int fd_ = -1;
  std::uint64_t offset_ = 0;
  std::string error_;
  std::chrono::steady_clock::time_point last_sync_;
  std::function<Stamp()> clock_;
};

struct ArchiveSummary {
  std::uint64_t records = 0;
  std::uint64_t data_bytes = 0;
  std::uint64_t valid_bytes = 0;  ///< file bytes up to the end of the last good record
  bool truncated = false;          ///< a partial or corrupt record ends the file
  std::string note;                ///< what ended it, with the offset
};

/// Reads every complete record in order. A missing file or a bad file header throws
/// Error(kBadInput) naming the file; a torn or corrupt tail stops the reading and is reported
/// in the summary (the state a SIGKILL leaves), not thrown.
ArchiveSummary read_archive(const std::filesystem::path& path, const std::function<void(const ArchiveRecord&)>& visit);

}  // namespace gyrofuse::link
