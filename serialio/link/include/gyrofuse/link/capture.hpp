#pragma once
// Capture a board into a capture directory (raw.gfa + meta.json), and decode one back.
#include <atomic>
#include <cmath>
#include <cstdint>
#include <limits>
#include <filesystem>
#include <functional>
#include <memory>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "gyrofuse/link/archive.hpp"
#include "gyrofuse/base/tables.hpp"
#include "gyrofuse/link/decoder.hpp"
#include "gyrofuse/link/link.hpp"
#include "gyrofuse/link/serial.hpp"
#include "gyrofuse/link/usb.hpp"

namespace gyrofuse::link {

inline constexpr const char* kArchiveName = "raw.gfa";
inline constexpr const char* kMetaName = "meta.json";

struct CaptureStatus {
  std::string state;        ///< "connected WHERE" or "waiting: REASON"
  LinkStats stats;          ///< live decode of what arrived
  std::uint64_t samples = 0;
  double bytes_per_s = 0.0;
  int unplugs = 0;
  double elapsed_s = 0.0;
  std::optional<SerialCounters> counters;
  std::string board_serial;  ///< from the latest housekeeping; empty until one arrives
};

struct CaptureOptions {
  std::shared_ptr<LinkSource> source;      ///< serial_source() or usb_source()
  std::filesystem::path out_dir;
  double duration_s = 0.0;                 ///< 0: until *stop
  const std::atomic<bool>* stop = nullptr;
  std::function<void(const CaptureStatus&)> status;  ///< about twice a second
  std::string tool_version;
  /// When the archive refuses a write (a full disk): false stops the capture at once; true
  /// keeps reading the link and retries every retry_interval_s, logging the lost stretch as a
  /// "gap" link event when writing works again.
  bool keep_going = false;
  double retry_interval_s = 1.0;
  /// When the archive goes on in its next volume (raw.0001.gfa, ...): by default every hour.
  VolumeLimit volume{3600.0, 0};
};

struct CaptureResult {
  LinkStats stats;                  ///< of the bytes stored in the archive
  std::uint64_t bytes_not_stored = 0;  ///< received but refused by the disk
  std::string write_error;          ///< the first refusal's cause, with the file and the offset
  int unplugs = 0;
  bool ever_connected = false;
  bool connected_at_end = false;     ///< false: the link was lost and never came back
  double last_data_s = 0.0;          ///< capture time of the last bytes received, s
  std::optional<Housekeeping> board; ///< the latest housekeeping of the live decode
};

/// Records until the duration has passed or *stop is set. Read errors and unplugs are logged in
/// the archive and retried with bounded backoff (0.1 s doubling to 2 s, cut short by hotplug);
/// the device is looked up again on every attempt. Throws Error(kLink) when the device never
/// appeared at all, and, without keep_going, when the archive refused a write: the message says
/// why and how many bytes were not stored; everything stored before is synced. With
/// keep_going the result carries bytes_not_stored instead. Error(kBadInput) when another
/// capture is writing the same archive.
CaptureResult run_capture(const CaptureOptions& options);

/// The link along the capture, in receive time from the first record, in at most kMaxBins
/// bins of a whole number of seconds: the bins' width doubles as the capture grows, so a week
/// costs what an hour does. Within each bin, the fewest and most good frames and the most
/// rejected frames of any whole second keep a one-second drop visible at any length. A record
/// that steps back in time (a damaged archive) counts at the latest time seen.
class LinkTimeline {
 public:
  static constexpr std::size_t kMaxBins = 4096;
  static constexpr std::uint64_t kNoSecond = std::numeric_limits<std::uint64_t>::max();
  struct Bin {
    std::uint64_t frames_good = 0, frames_rejected = 0, sequence_gaps = 0;  ///< in the bin
    /// Over the whole seconds of the bin (kNoSecond and 0 when it holds none).
    std::uint64_t fewest_good_per_s = kNoSecond, most_good_per_s = 0, most_rejected_per_s = 0;
  };
  /// A data record at t_s with the decoder's counters after it (cumulative, as LinkStats).
  void add(double t_s, std::uint64_t frames_good, std::uint64_t frames_rejected, std::uint64_t sequence_gaps);
  /// Each bin is bin_width_s() wide from 0 s; the last ends at or after last_s().
  [[nodiscard]] const std::vector<Bin>& bins() const { return bins_; }
  [[nodiscard]] double bin_width_s() const { return static_cast<double>(width_s_); }
  [[nodiscard]] double last_s() const { return last_s_; }
  [[nodiscard]] std::uint64_t records() const { return records_; }
  std::vector<std::pair<double, std::string>> events;  ///< receive time, event name

 private:
  void cover(std::uint64_t second);
  void close_second(std::uint64_t next_second);
  Bin& bin_of(std::uint64_t second) { return bins_[second / width_s_]; }
  std::vector<Bin> bins_;
  std::uint64_t width_s_ = 1, second_ = 0, good_in_second_ = 0, rejected_in_second_ = 0;
  std::uint64_t good_ = 0, rejected_ = 0, gaps_ = 0, records_ = 0;
  double last_s_ = 0.0;
};

struct DecodedCapture {
  GyroTable table;                       ///< 3 axes, on-board fused columns, t_s in board time
  LinkStats stats;
  std::optional<Housekeeping> housekeeping;  ///< the latest
  std::vector<std::string> events;       ///< link events (JSON text) in order
  ArchiveSummary archive;
  std::uint64_t samples_out_of_order = 0;
  LinkTimeline timeline;
  std::optional<FirstRefusal> first_refusal;  ///< the first frame the decoder refused, and why
};

/// A stretch of a capture by receive time, in s from its first record (the capture's start,
/// meta.json `start_utc`): [from_s, to_s). Records outside it are not decoded at all, so every
/// statistic of a scan is the window's; a frame that straddles an edge counts as skipped or
/// truncated bytes there.
struct CaptureWindow {
  double from_s = 0.0, to_s = INFINITY;
  /// Records read at most: a second pass over a capture still being written reads what the
  /// first pass read, not what came since.
  std::uint64_t max_records = std::numeric_limits<std::uint64_t>::max();
  /// The archive volumes numbered below it are not read (the live page reads the last ones).
  std::uint32_t from_volume = 0;
  [[nodiscard]] bool holds(double t_s) const { return t_s >= from_s && t_s < to_s; }
  [[nodiscard]] bool whole() const { return from_s <= 0.0 && to_s == INFINITY; }
};

/// A pure function of the archive: a replay is a re-decode. Throws Error(kBadInput) when the
/// directory holds no archive or no science frame.
[[nodiscard]] DecodedCapture decode_capture(const std::filesystem::path& dir);

/// decode_capture's table a block of `rows` rows at a time (the last block may be shorter),
/// handed to on_block in order and then reused: for readers of a capture of any length. The
/// returned capture's table stays empty. Throws as decode_capture does.
[[nodiscard]] DecodedCapture decode_capture_blocks(const std::filesystem::path& dir, std::size_t rows,
                                                   const std::function<void(const GyroTable&)>& on_block);

/// decode_capture without the table: every good science frame goes to on_frame in archive
/// order, for readers that keep the samples in their own form (SampleGrid). `table` stays
/// empty; the rest is filled. Throws Error(kBadInput) when there is no archive.
[[nodiscard]] DecodedCapture scan_capture(const std::filesystem::path& dir,
                                          const std::function<void(const ScienceFrame&)>& on_frame, const CaptureWindow& window = {});

/// scan_capture sample by sample, as decode_capture keeps them: frames with another gyro count
/// than the first are skipped, and a sample not later than the one before (a repeated or
/// reordered frame) is dropped and counted in samples_out_of_order. on_sample gets the frame,
/// the sample's index j in it and its board time.
[[nodiscard]] DecodedCapture scan_samples(const std::filesystem::path& dir,
                                          const std::function<void(const ScienceFrame&, int j, double t_s)>& on_sample,
                                          const CaptureWindow& window = {});

/// Error(kBadInput): the capture holds no science frame, with what the archive held instead.
[[noreturn]] void throw_no_frames(const std::filesystem::path& dir, const DecodedCapture& decoded);

[[nodiscard]] bool is_capture_dir(const std::filesystem::path& path);

/// The link statistics under the documented stats.json keys.
[[nodiscard]] nlohmann::json to_json(const LinkStats& stats);

}  // namespace gyrofuse::link
