#pragma once
// The raw archive, the source of truth (docs/protocol.md, "Raw archive"): exactly the bytes
// received, in chunks stamped with monotonic and UTC receive times, interleaved with link
// events. Append-only records, each with its own CRC-32, so a capture killed at any moment
// (SIGKILL included) reads back up to its last complete record. A long capture is split into
// volumes, raw.gfa then raw.0001.gfa, raw.0002.gfa, ..., each a whole archive of its own.
#include <chrono>
#include <cstdint>
#include <filesystem>
#include <functional>
#include <span>
#include <string>
#include <thread>
#include <vector>

namespace gyrofuse::link {

enum class RecordType : std::uint8_t { kData = 1, kEvent = 2 };

struct ArchiveRecord {
  RecordType type = RecordType::kData;
  std::int64_t mono_ns = 0;  ///< CLOCK_MONOTONIC at receive
  std::int64_t utc_ns = 0;   ///< CLOCK_REALTIME at receive, ns since 1970
  std::span<const std::uint8_t> payload;  ///< data bytes, or the event's JSON text
  std::uint64_t offset = 0;  ///< file offset of the record within its volume
  std::uint32_t volume = 0;  ///< 0 for raw.gfa, k for raw.<k>.gfa
};

/// When a capture starts its next volume: once the current one holds max_s of receive time or
/// would grow past max_bytes (0: no limit). A volume holds at least one record.
struct VolumeLimit {
  double max_s = 0.0;
  std::uint64_t max_bytes = 0;
  /// Compress each closed volume but raw.gfa with zstd (compress_volume), in the background.
  bool compress = false;
};

/// Volume k of the archive whose first volume is `first` (dir/raw.gfa): `first` for 0,
/// dir/raw.<k, 4 digits or more>.gfa otherwise.
[[nodiscard]] std::filesystem::path volume_path(const std::filesystem::path& first, std::uint32_t k);

/// The volumes beside `first` in order, `first` included: every raw.<k>.gfa of its directory,
/// sorted by k. Empty when `first` does not exist.
[[nodiscard]] std::vector<std::filesystem::path> archive_volumes(const std::filesystem::path& first);

/// Appends records with write(2) as they come (nothing is held in user space) and calls
/// fdatasync at least once a second. Holds an advisory lock (flock) on the first volume while it
/// lives, so a second writer is refused, and on the volume it writes; the kernel drops the locks
/// when a writer dies, so a killed capture leaves no stale lock. With a VolumeLimit it closes a
/// full volume (synced) and goes on in the next.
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
  /// Creates the first volume, or appends to the last volume of an existing archive.
  /// Error(kBadInput) when the file cannot be opened or another writer holds it. `clock`
  /// stamps each record (a replay of a recording with its own times); empty: the system's.
  explicit ArchiveWriter(const std::filesystem::path& path, std::function<Stamp()> clock = {}, VolumeLimit limit = {});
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
  /// File bytes of every volume, headers included.
  [[nodiscard]] std::uint64_t bytes_written() const { return closed_bytes_ + offset_; }
  [[nodiscard]] std::uint32_t volume() const { return volume_; }
  /// The cause of the last refused write or sync, with the file and the offset.
  [[nodiscard]] const std::string& write_error() const { return error_; }

 private:
  bool append(RecordType type, std::span<const std::uint8_t> payload);
  bool refuse(const char* what, std::uint64_t at, int err);
  void compress_in_background(const std::filesystem::path& volume);
  /// Opens (and locks) volume k for appending, writing its header when it is new.
  void open_volume(std::uint32_t k);
  /// The next volume when the current one is full for a record of `bytes`; false on a refusal.
  bool rotate_if_full(std::size_t bytes, std::int64_t mono_ns);
  std::filesystem::path first_;
  std::filesystem::path path_;  ///< the volume being written
  int lock_fd_ = -1;            ///< the first volume, locked for the writer's life
  int fd_ = -1;                 ///< the volume being written (lock_fd_ while it is the first)
  std::uint32_t volume_ = 0;
  VolumeLimit limit_;
  std::int64_t volume_start_ns_ = -1;  ///< mono_ns of the volume's first record
  std::uint64_t closed_bytes_ = 0;
  std::uint64_t offset_ = 0;
  std::string error_;
  std::chrono::steady_clock::time_point last_sync_;
  std::function<Stamp()> clock_;
  std::vector<std::thread> compressing_;  ///< joined before the writer closes
};

struct ArchiveSummary {
  std::uint64_t records = 0;
  std::uint64_t data_bytes = 0;
  std::uint64_t valid_bytes = 0;  ///< file bytes up to the end of the last good record (summed over volumes)
  bool truncated = false;          ///< a partial or corrupt record ends a file
  std::string note;                ///< what ended it, with the file and the offset ("; " between volumes)
  std::uint32_t volumes = 1;
};

/// Reads every complete record in order. A missing file or a bad file header throws
/// Error(kBadInput) naming the file; a torn or corrupt tail stops the reading and is reported
/// in the summary (the state a SIGKILL leaves), not thrown.
ArchiveSummary read_archive(const std::filesystem::path& path, const std::function<void(const ArchiveRecord&)>& visit);

/// Every volume of the archive whose first volume is `first`, in order, as one archive. A
/// damaged volume costs only its own records from the damage on: the reading goes on with the
/// next volume, and the note names each damaged volume with its offset. A missing first volume
/// throws Error(kBadInput), as read_archive does. `from_volume`: the volumes numbered below it
/// are not read.
ArchiveSummary read_archive_volumes(const std::filesystem::path& first, const std::function<void(const ArchiveRecord&)>& visit,
                                    std::uint32_t from_volume = 0);

/// A volume's bytes as written, a compressed one decompressed: what identifies a capture. A
/// damaged compressed volume throws Error(kBadInput) naming it.
void read_volume_bytes(const std::filesystem::path& volume, const std::function<void(std::span<const char>)>& chunk);

/// Compresses a closed volume (raw.<k>.gfa) to raw.<k>.gfa.zst: written to a .partial file and
/// synced, renamed into place, and only then the original removed, so a crash at any point
/// leaves one whole copy that the readers take (the original while both exist). Returns the
/// new path; Error(kBadInput) naming the file when it fails, the original then untouched.
std::filesystem::path compress_volume(const std::filesystem::path& volume);

/// True while a writer holds the archive's lock on its first volume.
[[nodiscard]] bool archive_is_being_written(const std::filesystem::path& first);

/// Compresses every volume after raw.gfa that is closed (all but the last while a capture still
/// writes the archive) and not compressed yet; the volumes it compressed.
std::vector<std::filesystem::path> compress_closed_volumes(const std::filesystem::path& first);

}  // namespace gyrofuse::link
