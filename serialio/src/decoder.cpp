#include "gyrofuse/serialio/decoder.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <bit>
#include <cstring>

namespace gyrofuse::io {

namespace {

std::uint16_t be16(const std::uint8_t* p) { return static_cast<std::uint16_t>((p[0] << 8) | p[1]); }
std::uint32_t be32(const std::uint8_t* p) {
  return (static_cast<std::uint32_t>(p[0]) << 24) | (static_cast<std::uint32_t>(p[1]) << 16) |
         (static_cast<std::uint32_t>(p[2]) << 8) | p[3];
}
float bef32(const std::uint8_t* p) { return std::bit_cast<float>(be32(p)); }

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

/// A fixed-width text field of the board, up to its first NUL, as printable UTF-8: valid
/// multi-byte characters and printable ASCII as they are, a backslash as "\\", every other
/// byte as "\xNN". The raw bytes stay in the archive; every output can show this text.
std::string text(const std::uint8_t* p, size_t width) {
  size_t n = 0;
  while (n < width && p[n] != 0) ++n;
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

constexpr size_t kHead = 4 + kPrimaryHeaderBytes;  // marker + primary header

}  // namespace

bool parse_science(std::span<const std::uint8_t> u, ScienceFrame& f) {
  if (u.size() < 4 || u[0] != 1) return false;
  const size_t n = u[1], m = be16(&u[2]);
  if (n < 1 || n > 16 || m < 1 || m > static_cast<size_t>(kMaxSamplesPerFrame) || u.size() != science_user_bytes(n, m))
    return false;
  f.n_gyros = static_cast<std::uint8_t>(n);
  f.m_samples = static_cast<std::uint16_t>(m);
  f.period_us = be32(&u[4]);
  f.lsb_dps = bef32(&u[8]);
  f.status = be16(&u[12]);
  f.temperature_centi_c.resize(n);
  size_t o = 14;
  for (size_t i = 0; i < n; ++i, o += 2) f.temperature_centi_c[i] = static_cast<std::int16_t>(be16(&u[o]));
  for (size_t a = 0; a < 3; ++a, o += 4) f.fused_dps[a] = bef32(&u[o]);
  f.raw_counts.resize(m * n * 3);
  for (size_t k = 0; k < f.raw_counts.size(); ++k, o += 2) f.raw_counts[k] = static_cast<std::int16_t>(be16(&u[o]));
  return true;
}

bool parse_housekeeping(std::span<const std::uint8_t> u, Housekeeping& h) {
  if (u.size() < 53 || u[0] != 1) return false;
  const size_t n = u[49];
  if (n < 1 || n > 16 || u.size() != housekeeping_user_bytes(n) || u[50] > 4) return false;
  h.serial = text(&u[1], 16);
  h.firmware = text(&u[17], 16);
  h.gyro_part = text(&u[33], 16);
  h.n_gyros = static_cast<std::uint8_t>(n);
  h.method = static_cast<BoardMethod>(u[50]);
  h.steady_state = (u[51] & 1) != 0;
  h.float32 = (u[51] & 2) != 0;
  h.uptime_s = be32(&u[53]);
  size_t o = 57;
  float* scalars[] = {&h.dt_s, &h.rho_white, &h.rho_bias, &h.rate_ar_coeff, &h.q_rate_dps2, &h.p0_rate_dps2};
  for (float* s : scalars) {
    *s = bef32(&u[o]);
    o += 4;
  }
  for (auto* v : {&h.sigma_dps, &h.q_bias_dps2, &h.p0_bias_dps2}) {
    v->resize(n);
    for (size_t i = 0; i < n; ++i, o += 4) (*v)[i] = bef32(&u[o]);
  }
  return true;
}

Decoder::Decoder(Callbacks callbacks) : cb_(std::move(callbacks)) {}

void Decoder::push(std::span<const std::uint8_t> bytes) {
  if (pos_ > (1u << 16)) {
    buf_.erase(buf_.begin(), buf_.begin() + static_cast<long>(pos_));
    base_offset_ += pos_;
    pos_ = 0;
  }
  buf_.insert(buf_.end(), bytes.begin(), bytes.end());
  stats_.bytes_total += bytes.size();
  process(false);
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

void Decoder::reject(RejectReason reason) {
  switch (reason) {
    case RejectReason::kHeader: ++stats_.frames_rejected_header; break;
    case RejectReason::kLength: ++stats_.frames_rejected_length; break;
    case RejectReason::kCrc: ++stats_.frames_rejected_crc; break;
    case RejectReason::kUnknownApid: ++stats_.frames_unknown_apid; break;
  }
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
  const std::uint8_t* data = buf_.data();
  const size_t size = buf_.size();
  while (true) {
    if (!at_marker_) {
      // Hunt: memchr for the first marker byte, then compare the other three.
      size_t q = pos_;
      bool found = false;
      while (q + 4 <= size) {
        const void* hit = std::memchr(data + q, kSyncMarker[0], size - q - 3);
        if (!hit) {
          q = size - 3;
          break;
        }
        q = static_cast<size_t>(static_cast<const std::uint8_t*>(hit) - data);
        if (data[q + 1] == kSyncMarker[1] && data[q + 2] == kSyncMarker[2] && data[q + 3] == kSyncMarker[3]) {
          found = true;
          break;
        }
        ++q;
      }
      if (!found) {
        // Keep up to 3 bytes that may start a marker split across pushes.
        const size_t keep = at_end ? size : std::max(pos_, size >= 3 ? size - 3 : 0);
        if (keep > pos_) account_gap(keep);
        return;
      }
      account_gap(q);
      at_marker_ = true;
      after_reject_ = false;
    }
    if (size - pos_ < kHead) return;
    const std::uint8_t* h = data + pos_ + 4;
    const std::uint16_t word0 = be16(h), word1 = be16(h + 2), data_len = be16(h + 4);
    const unsigned version = word0 >> 13, type = (word0 >> 12) & 1u, sec = (word0 >> 11) & 1u;
    const std::uint16_t apid = word0 & 0x7FF;
    const unsigned seq_flags = word1 >> 14;
    const size_t field = static_cast<size_t>(data_len) + 1;
    if (version != 0 || type != 0 || sec != 1 || seq_flags != 3 || field < kSecondaryHeaderBytes + kCrcBytes ||
        kPrimaryHeaderBytes + field > kMaxPacketBytes) {
      reject(RejectReason::kHeader);
      continue;
    }
    const size_t user_len = field - kSecondaryHeaderBytes - kCrcBytes;
    // Science frames: check the length against N and M as soon as they have arrived, so a
    // corrupt length never makes the decoder wait for bytes that belong to later frames.
    if (apid == kApidScience && size - pos_ >= kHead + kSecondaryHeaderBytes + 4) {
      const std::uint8_t* u = h + kPrimaryHeaderBytes + kSecondaryHeaderBytes;
      const size_t n = u[1], m = be16(u + 2);
      if (u[0] != 1 || n < 1 || n > 16 || m < 1 || m > static_cast<size_t>(kMaxSamplesPerFrame) ||
          user_len != science_user_bytes(n, m)) {
        reject(RejectReason::kLength);
        continue;
      }
    }
    const size_t total = kHead + field;
    if (size - pos_ < total) return;
    const std::span<const std::uint8_t> packet(h, kPrimaryHeaderBytes + field - kCrcBytes);
    if (crc16_ibm3740(packet) != be16(h + kPrimaryHeaderBytes + field - kCrcBytes)) {
      reject(RejectReason::kCrc);
      continue;
    }
    const std::uint16_t seq = word1 & 0x3FFF;
    const std::uint8_t* cuc = h + kPrimaryHeaderBytes;
    const double time_s = be32(cuc) + be16(cuc + 4) / 65536.0;
    const std::span<const std::uint8_t> user(cuc + kSecondaryHeaderBytes, user_len);
    const std::uint64_t offset = base_offset_ + pos_;
    if (apid == kApidScience) {
      ScienceFrame f;
      if (!parse_science(user, f)) {
        reject(RejectReason::kLength);
        continue;
      }
      f.sequence = seq;
      f.board_time_s = time_s;
      ++stats_.frames_science;
      check_sequence(apid, seq);
      if (cb_.science) cb_.science(f, offset);
    } else if (apid == kApidHousekeeping) {
      Housekeeping hk;
      if (!parse_housekeeping(user, hk)) {
        reject(RejectReason::kLength);
        continue;
      }
      hk.sequence = seq;
      hk.board_time_s = time_s;
      ++stats_.frames_housekeeping;
      check_sequence(apid, seq);
      if (cb_.housekeeping) cb_.housekeeping(hk, offset);
    } else {
      // A well-formed frame of an APID we do not know: counted, its bytes rejected whole.
      ++stats_.frames_unknown_apid;
      if (cb_.rejected) cb_.rejected(RejectReason::kUnknownApid, offset);
      stats_.bytes_rejected += total;
      pos_ += total;
      at_marker_ = false;
      after_reject_ = false;
      continue;
    }
    ++stats_.frames_good;
    stats_.bytes_in_good_frames += total;
    pos_ += total;
    at_marker_ = false;
    after_reject_ = false;
  }
}

}  // namespace gyrofuse::io
