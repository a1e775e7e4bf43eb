#pragma once
// Streaming decoder of protocol v1 (docs/protocol.md). Push bytes in any chunking; frames come
// out through the sink. Every byte lands in exactly one class of LinkStats:
//   bytes_total = bytes_in_good_frames + bytes_skipped + bytes_rejected + bytes_truncated.
#include <cstdint>
#include <functional>
#include <string>
#include <optional>
#include <map>
#include <span>
#include <vector>

#include "gyrofuse/link/protocol.hpp"

namespace gyrofuse::link {

struct LinkStats {
  std::uint64_t bytes_total = 0;
  std::uint64_t bytes_in_good_frames = 0;
  std::uint64_t bytes_skipped = 0;    ///< outside any frame, while hunting for the marker
  std::uint64_t bytes_rejected = 0;   ///< from a rejected marker up to the next marker
  std::uint64_t bytes_truncated = 0;  ///< an incomplete frame at the end of the stream
  std::uint64_t frames_good = 0;
  std::uint64_t frames_science = 0;
  std::uint64_t frames_housekeeping = 0;
  std::uint64_t frames_rejected_crc = 0;
  std::uint64_t frames_rejected_header = 0;  ///< version, type, flags or length bounds
  std::uint64_t frames_rejected_length = 0;  ///< user data inconsistent with N and M
  std::uint64_t frames_unknown_apid = 0;     ///< valid CRC, APID not 0x100 or 0x101 (rejected)
  std::uint64_t sequence_gaps = 0;           ///< times the 14-bit count jumped
  std::uint64_t frames_missing = 0;          ///< frames the jumps skipped
};

enum class RejectReason { kHeader, kLength, kCrc, kUnknownApid };

/// The check a refused frame failed, as statistics and messages name it.
[[nodiscard]] const char* reject_reason_name(RejectReason reason);

/// The first frame the decoder refused: where its marker is, which check it failed, and why,
/// for a user to see what the board sends.
struct FirstRefusal {
  std::uint64_t offset = 0;  ///< byte of its sync marker in the stream
  RejectReason reason = RejectReason::kHeader;
  std::string why;           ///< "1..16 gyros and 1..1000 samples per frame; it announces 17 gyros and 10 samples"
};

class Decoder {
 public:
  struct Callbacks {
    std::function<void(const ScienceFrame&, std::uint64_t offset)> science;
    std::function<void(const Housekeeping&, std::uint64_t offset)> housekeeping;
    std::function<void(RejectReason, std::uint64_t offset)> rejected;
  };
  explicit Decoder(Callbacks callbacks = {});
  void push(std::span<const std::uint8_t> bytes);
  /// End of stream: a frame still incomplete is truncated.
  void finish();
  [[nodiscard]] const LinkStats& stats() const { return stats_; }
  [[nodiscard]] const std::optional<FirstRefusal>& first_refusal() const { return first_refusal_; }

 private:
  /// A packet whose header and CRC checked out, before its user data is parsed.
  struct Packet {
    std::uint16_t apid, sequence;
    double time_s;       ///< CUC time
    size_t total_bytes;  ///< marker to CRC
    std::span<const std::uint8_t> user;
  };
  void process(bool at_end);
  /// Hunts for the next marker from pos_; false when there is none yet (the bytes before it
  /// are accounted as a gap, up to 3 kept for a marker split across pushes).
  bool find_marker(bool at_end);
  /// At a marker: primary header, length, CRC, then dispatch. False when more bytes are needed.
  bool decode_frame();
  void dispatch(const Packet& packet);
  template <typename Frame, typename Parse, typename Sink>
  void deliver(const Packet& packet, Parse parse, std::uint64_t& count, const Sink& sink);
  void consume(size_t bytes);
  void account_gap(size_t end);
  /// Counts the refusal; `why` is asked only for the first.
  void reject(RejectReason reason, const std::function<std::string()>& why);
  void check_sequence(std::uint16_t apid, std::uint16_t seq);

  Callbacks cb_;
  LinkStats stats_;
  std::vector<std::uint8_t> buf_;
  size_t pos_ = 0;               ///< first unaccounted byte in buf_
  std::uint64_t base_offset_ = 0;///< stream offset of buf_[0]
  bool at_marker_ = false;       ///< buf_[pos_] starts a sync marker
  bool after_reject_ = false;    ///< bytes until the next marker belong to a rejected frame
  std::map<std::uint16_t, std::uint16_t> last_seq_;
  std::optional<FirstRefusal> first_refusal_;
};

/// Parses user data (no marker, header or CRC). Returns false when inconsistent.
bool parse_science(std::span<const std::uint8_t> user, ScienceFrame& out);
bool parse_housekeeping(std::span<const std::uint8_t> user, Housekeeping& out);

}  // namespace gyrofuse::link
