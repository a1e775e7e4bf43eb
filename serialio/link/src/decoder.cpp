#include "gyrofuse/link/decoder.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <cstring>
#include <type_traits>

#include "packet_layout.hpp"

namespace gyrofuse::link {

namespace {

std::uint16_t be16(const std::uint8_t* p) { return static_cast<std::uint16_t>((p[0] << 8) | p[1]); }

/// Length of the valid UTF-8 sequence (RFC 3629) at p, or 0.
size_t utf8_sequence(const std::uint8_t* p, size_t left) {
  const std::uint8_t b = p[0];
  size_t len = 0;
  std::uint8_t lo = 0x80, hi = 0xBF;  // bounds of the second byte
  if (b >= 0xC2 && b <= 0xDF) len = 2;
  else if (b >= 0xE0 && b <= 0xEF) len = 3, lo = b == 0xE0 ? 0xA0 : 0x80, hi = b == 0xED ? 0x9F : 0xBF;
  else if (b >= 0xF0 && b <= 0xF4) len = 4, lo = b == 0xF0 ? 0x90 : 0x80, hi = b == 0xF4 ? 0x8F : 0xBF;
  if (len == 0 || len > left || p[1] < lo || p[1] > hi) return 0;
  for (size_t k = 2; k < len; ++k)
    if (p[k] < 0x80 || p[k] > 0xBF) return 0;
  return len;
}

constexpr size_t kHead = 4 + kPrimaryHeaderBytes;  // marker + primary header

}  // namespace

bool parse_science(std::span<const std::uint8_t> u, ScienceFrame& f) {
  detail::FieldReader r(u);
  detail::science_layout(r, f);
  return r.ok_and_at_end();
}

bool parse_housekeeping(std::span<const std::uint8_t> u, Housekeeping& h) {
  detail::FieldReader r(u);
  detail::housekeeping_layout(r, h);
  return r.ok_and_at_end();
}

namespace detail {

std::string escape_board_text(std::span<const std::uint8_t> field) {
  size_t n = 0;
  while (n < field.size() && field[n] != 0) ++n;
  const std::uint8_t* p = field.data();
  std::string out;
  for (size_t k = 0; k < n;) {
    if (p[k] >= 0x20 && p[k] < 0x7F) {
      out += p[k] == '\\' ? "\\\\" : std::string(1, static_cast<char>(p[k]));
      ++k;
    } else if (const size_t len = utf8_sequence(p + k, n - k)) {
      out.append(reinterpret_cast<const char*>(p + k), len);
      k += len;
    } else {
      out += fmt::format("\\x{:02X}", p[k]);
      ++k;
    }
  }
  return out;
}

void FieldReader::text(Field, std::string& s, std::size_t width) {
  s = take(width) ? escape_board_text(in_.subspan(pos_ - width, width)) : std::string();
}

}  // namespace detail

Decoder::Decoder(Callbacks callbacks) : cb_(std::move(callbacks)) {}

void Decoder::push(std::span<const std::uint8_t> bytes) {
  // In slices, so that a record of many megabytes costs a buffer of one slice and a frame.
  constexpr std::size_t kSlice = std::size_t{1} << 16;
  for (std::size_t first = 0; first < bytes.size(); first += kSlice) {
    if (pos_ > kSlice) {
      buf_.erase(buf_.begin(), buf_.begin() + static_cast<long>(pos_));
      base_offset_ += pos_;
      pos_ = 0;
    }
    const auto slice = bytes.subspan(first, std::min(kSlice, bytes.size() - first));
    buf_.insert(buf_.end(), slice.begin(), slice.end());
    stats_.bytes_total += slice.size();
    process(false);
  }
}

void Decoder::finish() {
  process(true);
  if (at_marker_) {
    stats_.bytes_truncated += buf_.size() - pos_;
  } else {
    account_gap(buf_.size());
  }
  pos_ = buf_.size();
  at_marker_ = false;
}

void Decoder::account_gap(size_t end) {
  (after_reject_ ? stats_.bytes_rejected : stats_.bytes_skipped) += end - pos_;
  pos_ = end;
}

const char* reject_reason_name(RejectReason reason) {
  switch (reason) {
    case RejectReason::kHeader: return "header";
    case RejectReason::kLength: return "length";
    case RejectReason::kCrc: return "crc";
    case RejectReason::kUnknownApid: return "unknown_apid";
  }
  return "unknown";
}

void Decoder::reject(RejectReason reason, const std::function<std::string()>& why) {
  switch (reason) {
    case RejectReason::kHeader: ++stats_.frames_rejected_header; break;
    case RejectReason::kLength: ++stats_.frames_rejected_length; break;
    case RejectReason::kCrc: ++stats_.frames_rejected_crc; break;
    case RejectReason::kUnknownApid: ++stats_.frames_unknown_apid; break;
  }
  if (!first_refusal_) first_refusal_ = FirstRefusal{base_offset_ + pos_, reason, why()};
  if (cb_.rejected) cb_.rejected(reason, base_offset_ + pos_);
  // Resync from the byte after the rejected marker; what lies before the next marker belongs
  // to this rejected frame.
  stats_.bytes_rejected += 1;
  ++pos_;
  at_marker_ = false;
  after_reject_ = true;
}

void Decoder::check_sequence(std::uint16_t apid, std::uint16_t seq) {
  const auto it = last_seq_.find(apid);
  if (it != last_seq_.end()) {
    const std::uint16_t expected = static_cast<std::uint16_t>((it->second + 1) & 0x3FFF);
    if (seq != expected) {
      ++stats_.sequence_gaps;
      stats_.frames_missing += static_cast<std::uint16_t>((seq - expected) & 0x3FFF);
    }
  }
  last_seq_[apid] = seq;
}

void Decoder::process(bool at_end) {
  while ((at_marker_ || find_marker(at_end)) && decode_frame()) {
  }
}

bool Decoder::find_marker(bool at_end) {
  // memchr for the first marker byte, then compare the other three.
  const std::uint8_t* data = buf_.data();
  const size_t size = buf_.size();
  for (size_t q = pos_; q + 4 <= size; ++q) {
    const void* hit = std::memchr(data + q, kSyncMarker[0], size - q - 3);
    if (!hit) break;
    q = static_cast<size_t>(static_cast<const std::uint8_t*>(hit) - data);
    if (data[q + 1] == kSyncMarker[1] && data[q + 2] == kSyncMarker[2] && data[q + 3] == kSyncMarker[3]) {
      account_gap(q);
      at_marker_ = true;
      after_reject_ = false;
      return true;
    }
  }
  // Keep up to 3 bytes that may start a marker split across pushes.
  const size_t keep = at_end ? size : std::max(pos_, size >= 3 ? size - 3 : 0);
  if (keep > pos_) account_gap(keep);
  return false;
}

namespace {

bool header_in_bounds(const detail::PrimaryHeader& h) {
  const size_t field = h.data_field_bytes();
  return h.version == 0 && h.type == 0 && h.secondary == 1 && h.sequence_flags == 3 &&
         field >= kSecondaryHeaderBytes + kCrcBytes && kPrimaryHeaderBytes + field <= kMaxPacketBytes;
}

/// A science frame's N and M, as soon as they have arrived, against its length, so that a
/// corrupt length never makes the decoder wait for bytes that belong to later frames.
bool science_length_plausible(std::span<const std::uint8_t> user_prefix, size_t user_len) {
  ScienceFrame shape;
  detail::FieldReader r(user_prefix);
  detail::science_layout(r, shape);
  if (!r.ok() && !r.ran_out()) return false;
  return user_len == science_user_bytes(shape.n_gyros, shape.m_samples);
}

/// Why a primary header is out of bounds, with what it says.
std::string header_refusal(const detail::PrimaryHeader& h) {
  return fmt::format("a primary header of version 0, telemetry, a secondary header and unsegmented, with a data field of {}..{} "
                     "bytes; it says version {}, type {}, secondary flag {}, sequence flags {}, {} bytes",
                     kSecondaryHeaderBytes + kCrcBytes, kMaxPacketBytes - kPrimaryHeaderBytes, h.version, h.type, h.secondary,
                     h.sequence_flags, h.data_field_bytes());
}

/// Why a science frame's shape does not fit its length.
std::string science_shape_refusal(std::span<const std::uint8_t> user_prefix, size_t user_len) {
  ScienceFrame shape;
  detail::FieldReader r(user_prefix);
  detail::science_layout(r, shape);
  const std::string rule = r.ok() || r.ran_out() ? fmt::format("a length of {} user bytes for its shape", science_user_bytes(shape.n_gyros, shape.m_samples))
                                                 : r.why();
  return fmt::format("{}; it announces {} gyros and {} samples in {} user bytes", rule, shape.n_gyros, shape.m_samples, user_len);
}

/// Why a frame's user data did not parse, from the layout's first failed rule.
template <typename Frame>
std::string user_data_refusal(std::span<const std::uint8_t> user) {
  Frame f;
  detail::FieldReader r(user);
  if constexpr (std::is_same_v<Frame, ScienceFrame>) detail::science_layout(r, f);
  else detail::housekeeping_layout(r, f);
  return fmt::format("{} {}", std::is_same_v<Frame, ScienceFrame> ? "science:" : "housekeeping:", r.why());
}

}  // namespace

bool Decoder::decode_frame() {
  const size_t left = buf_.size() - pos_;
  if (left < kHead) return false;
  const std::uint8_t* h = buf_.data() + pos_ + 4;
  detail::PrimaryHeader header;
  detail::FieldReader header_reader(std::span<const std::uint8_t>(h, kPrimaryHeaderBytes));
  detail::primary_header_layout(header_reader, header);
  if (!header_in_bounds(header)) {
    reject(RejectReason::kHeader, [&] { return header_refusal(header); });
    return true;
  }
  const size_t field = header.data_field_bytes(), user_len = field - kSecondaryHeaderBytes - kCrcBytes;
  const std::uint8_t* user = h + kPrimaryHeaderBytes + kSecondaryHeaderBytes;
  constexpr size_t kShapeBytes = 4;  // version, N, M
  if (header.apid == kApidScience && left >= kHead + kSecondaryHeaderBytes + kShapeBytes &&
      !science_length_plausible({user, kShapeBytes}, user_len)) {
    reject(RejectReason::kLength, [&] { return science_shape_refusal({user, kShapeBytes}, user_len); });
    return true;
  }
  if (left < kHead + field) return false;
  const std::uint16_t crc = crc16_ibm3740({h, kPrimaryHeaderBytes + field - kCrcBytes});
  const std::uint16_t sent = be16(h + kPrimaryHeaderBytes + field - kCrcBytes);
  if (crc != sent) {
    reject(RejectReason::kCrc, [&] { return fmt::format("CRC-16 0x{:04X} in the frame, 0x{:04X} computed over its bytes", sent, crc); });
    return true;
  }
  detail::TimeCode time;
  detail::FieldReader time_reader(std::span<const std::uint8_t>(h + kPrimaryHeaderBytes, kSecondaryHeaderBytes));
  detail::time_code_layout(time_reader, time);
  dispatch({header.apid, header.sequence, time.time_s(), kHead + field, {user, user_len}});
  return true;
}

void Decoder::dispatch(const Packet& p) {
  if (p.apid == kApidScience) {
    deliver<ScienceFrame>(p, parse_science, stats_.frames_science, cb_.science);
  } else if (p.apid == kApidHousekeeping) {
    deliver<Housekeeping>(p, parse_housekeeping, stats_.frames_housekeeping, cb_.housekeeping);
  } else {
    // A well-formed frame of an APID we do not know: counted, its bytes rejected whole.
    ++stats_.frames_unknown_apid;
    if (!first_refusal_)
      first_refusal_ = FirstRefusal{base_offset_ + pos_, RejectReason::kUnknownApid,
                                    fmt::format("APID 0x{:03X}; known: 0x100 science, 0x101 housekeeping", p.apid)};
    if (cb_.rejected) cb_.rejected(RejectReason::kUnknownApid, base_offset_ + pos_);
    stats_.bytes_rejected += p.total_bytes;
    consume(p.total_bytes);
  }
}

template <typename Frame, typename Parse, typename Sink>
void Decoder::deliver(const Packet& p, Parse parse, std::uint64_t& count, const Sink& sink) {
  Frame frame;
  if (!parse(p.user, frame)) {
    reject(RejectReason::kLength, [&] { return user_data_refusal<Frame>(p.user); });
    return;
  }
  frame.sequence = p.sequence;
  frame.board_time_s = p.time_s;
  ++count;
  check_sequence(p.apid, p.sequence);
  if (sink) sink(frame, base_offset_ + pos_);
  ++stats_.frames_good;
  stats_.bytes_in_good_frames += p.total_bytes;
  consume(p.total_bytes);
}

void Decoder::consume(size_t bytes) {
  pos_ += bytes;
  at_marker_ = false;
  after_reject_ = false;
}

}  // namespace gyrofuse::link
