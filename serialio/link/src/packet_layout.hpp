#pragma once
// The byte layout of each protocol-v1 packet (docs/protocol.md), written once as a sequence of
// fields and run by both the encoder (FieldWriter) and the decoder (FieldReader), in the way of
// a serialization archive: the layout function visits every field in wire order.
#include <bit>
#include <cstdint>
#include <span>
#include <string>
#include <vector>

#include "gyrofuse/link/protocol.hpp"

namespace gyrofuse::link::detail {

/// Appends big-endian fields. `require` records an inconsistent frame (the encoder throws).
class FieldWriter {
 public:
  static constexpr bool kReads = false;
  explicit FieldWriter(std::vector<std::uint8_t>& out) : out_(out) {}
  void u8(std::uint8_t v) { out_.push_back(v); }
  void u16(std::uint16_t v) {
    out_.push_back(static_cast<std::uint8_t>(v >> 8));
    out_.push_back(static_cast<std::uint8_t>(v));
  }
  void u32(std::uint32_t v) {
    u16(static_cast<std::uint16_t>(v >> 16));
    u16(static_cast<std::uint16_t>(v));
  }
  void i16(std::int16_t v) { u16(static_cast<std::uint16_t>(v)); }
  void f32(float v) { u32(std::bit_cast<std::uint32_t>(v)); }
  /// Fixed width, NUL padded; longer text is cut at the width.
  void text(const std::string& s, std::size_t width) {
    for (std::size_t i = 0; i < width; ++i) out_.push_back(i < s.size() ? static_cast<std::uint8_t>(s[i]) : 0);
  }
  void i16s(const std::vector<std::int16_t>& v, std::size_t count) {
    require(v.size() == count, "an array of its announced length");
    for (std::int16_t x : v) i16(x);
  }
  void f32s(const std::vector<float>& v, std::size_t count) {
    require(v.size() == count, "an array of its announced length");
    for (float x : v) f32(x);
  }
  /// `rule` says what a valid frame has, for the decoder's explanation; the writer only records.
  void require(bool condition, const char* /*rule*/) { ok_ = ok_ && condition; }
  [[nodiscard]] bool ok() const { return ok_; }

 private:
  std::vector<std::uint8_t>& out_;
  bool ok_ = true;
};

/// Reads big-endian fields, never past the end. A read past the end or a failed `require`
/// stops the reading: every later field reads as zero and ok() is false.
class FieldReader {
 public:
  static constexpr bool kReads = true;
  explicit FieldReader(std::span<const std::uint8_t> in) : in_(in) {}
  void u8(std::uint8_t& v) { v = take(1) ? in_[pos_ - 1] : 0; }
  void u16(std::uint16_t& v) { v = take(2) ? static_cast<std::uint16_t>((in_[pos_ - 2] << 8) | in_[pos_ - 1]) : 0; }
  void u32(std::uint32_t& v) {
    std::uint16_t hi = 0, lo = 0;
    u16(hi);
    u16(lo);
    v = (static_cast<std::uint32_t>(hi) << 16) | lo;
  }
  void i16(std::int16_t& v) {
    std::uint16_t u = 0;
    u16(u);
    v = static_cast<std::int16_t>(u);
  }
  void f32(float& v) {
    std::uint32_t u = 0;
    u32(u);
    v = std::bit_cast<float>(u);
  }
  /// Up to the first NUL, shown as printable UTF-8 (escape_board_text).
  void text(std::string& s, std::size_t width);
  /// One bounds check for the whole array: a frame's counts are most of the link's bytes.
  void i16s(std::vector<std::int16_t>& v, std::size_t count) {
    v.resize(ok_ ? count : 0);
    if (!take(2 * v.size())) return v.clear();
    const std::uint8_t* p = in_.data() + pos_ - 2 * v.size();
    for (std::size_t k = 0; k < v.size(); ++k) v[k] = static_cast<std::int16_t>((p[2 * k] << 8) | p[2 * k + 1]);
  }
  void f32s(std::vector<float>& v, std::size_t count) {
    v.resize(ok_ ? count : 0);
    for (auto& x : v) f32(x);
  }
  /// A failed requirement stops the reading; the first one's rule is kept (failed_rule).
  void require(bool condition, const char* rule) {
    if (!condition && ok_) failed_rule_ = rule;
    ok_ = ok_ && condition;
  }
  [[nodiscard]] bool ok() const { return ok_; }
  /// What the bytes broke: the first failed requirement's rule, "the user data ends early", or
  /// "bytes after the last field".
  [[nodiscard]] std::string why() const {
    if (failed_rule_) return failed_rule_;
    if (ran_out_) return "the user data ends before its last field";
    return ok_ && pos_ != in_.size() ? "bytes after its last field" : "";
  }
  /// Whole: every byte read and every requirement met.
  [[nodiscard]] bool ok_and_at_end() const { return ok_ && pos_ == in_.size(); }
  /// The reading stopped at the end of the bytes, not at a failed requirement (a prefix).
  [[nodiscard]] bool ran_out() const { return ran_out_; }

 private:
  bool take(std::size_t n) {
    if (!ok_) return false;
    if (in_.size() - pos_ < n) {
      ok_ = false;
      ran_out_ = true;
      return false;
    }
    pos_ += n;
    return true;
  }
  std::span<const std::uint8_t> in_;
  std::size_t pos_ = 0;
  bool ok_ = true, ran_out_ = false;
  const char* failed_rule_ = nullptr;
};

/// A fixed-width text field of the board, up to its first NUL, as printable UTF-8: valid
/// multi-byte characters and printable ASCII as they are, a backslash as "\\", every other
/// byte as "\xNN". The raw bytes stay in the archive; every output can show this text.
[[nodiscard]] std::string escape_board_text(std::span<const std::uint8_t> field);

inline constexpr std::uint8_t kUserVersion = 1;
static_assert(kMaxSamplesPerFrame == 1000, "science_layout's rule names the limit");

/// Science user data (APID 0x100): version, N, M, period, LSB, status, N temperatures, the
/// fused rate, then M x N x 3 counts.
template <typename Io, typename Frame>
void science_layout(Io& io, Frame& f) {
  std::uint8_t version = kUserVersion;
  io.u8(version);
  io.require(version == kUserVersion, "science user data of version 1");
  io.u8(f.n_gyros);
  io.u16(f.m_samples);
  const std::size_t n = f.n_gyros, m = f.m_samples;
  io.require(n >= 1 && n <= 16 && m >= 1 && m <= static_cast<std::size_t>(kMaxSamplesPerFrame), "1..16 gyros and 1..1000 samples per frame");
  io.u32(f.period_us);
  io.f32(f.lsb_dps);
  io.u16(f.status);
  io.i16s(f.temperature_centi_c, n);
  for (std::size_t a = 0; a < 3; ++a) io.f32(f.fused_dps[a]);
  io.i16s(f.raw_counts, m * n * 3);
}

/// Housekeeping user data (APID 0x101): version, identity, the on-board fusion and its model.
/// v2's extension: y and z axis models when they differ from x's, and the gyros' mounting.
template <typename Io, typename Packet>
void housekeeping_v2_layout(Io& io, Packet& h, std::size_t n) {
  std::uint8_t model_axes = h.axes_yz ? 3 : 1;
  io.u8(model_axes);
  io.require(model_axes == 1 || model_axes == 3, "a model of 1 or 3 axes");
  if constexpr (Io::kReads) {
    if (model_axes == 3) h.axes_yz.emplace();
    else h.axes_yz.reset();
  }
  if (model_axes == 3 && h.axes_yz)
    for (auto& axis : *h.axes_yz) {
      io.f32(axis.rho_white);
      io.f32(axis.rho_bias);
      io.f32s(axis.sigma_dps, n);
      io.f32s(axis.q_bias_dps2, n);
      io.f32s(axis.p0_bias_dps2, n);
    }
  std::uint8_t mounted = h.mounting.empty() ? 0 : 1;
  io.u8(mounted);
  io.require(mounted <= 1, "a mounting flag of 0 or 1");
  if constexpr (Io::kReads) h.mounting.resize(mounted && io.ok() ? n : 0);
  io.require(h.mounting.size() == (mounted ? n : 0), "one mounting code per gyro");
  for (auto& code : h.mounting) {
    io.u8(code);
    io.require((code >> 3) <= 5, "mounting codes of the 6 axis permutations");  // core::mounting_code
  }
}

/// v3's extension: whether the firmware compensates temperature, and its model.
template <typename Io, typename Packet>
void housekeeping_v3_layout(Io& io, Packet& h, std::size_t n) {
  std::uint8_t thermal = h.thermal ? 1 : 0;
  io.u8(thermal);
  io.require(thermal <= 1, "a thermal flag of 0 or 1");
  if constexpr (Io::kReads) {
    if (thermal == 1) h.thermal.emplace();
    else h.thermal.reset();
  }
  if (!h.thermal) return;
  io.f32(h.thermal->reference_c);
  io.f32s(h.thermal->lag_s, n);
  io.f32s(h.thermal->coeff, 9 * n);
}

template <typename Io, typename Packet>
void housekeeping_layout(Io& io, Packet& h) {
  std::uint8_t version = h.version;
  io.u8(version);
  io.require(version >= 1 && version <= 3, "housekeeping of version 1..3");
  if constexpr (Io::kReads) h.version = version;
  io.text(h.serial, 16);
  io.text(h.firmware, 16);
  io.text(h.gyro_part, 16);
  io.u8(h.n_gyros);
  const std::size_t n = h.n_gyros;
  io.require(n >= 1 && n <= 16, "1..16 gyros");
  std::uint8_t method = static_cast<std::uint8_t>(h.method);
  std::uint8_t flags = static_cast<std::uint8_t>((h.steady_state ? 1 : 0) | (h.float32 ? 2 : 0));
  std::uint8_t reserved = 0;
  io.u8(method);
  io.require(method <= static_cast<std::uint8_t>(BoardMethod::kKfDynamic), "a fusion method code of 0..4");
  io.u8(flags);
  io.u8(reserved);
  if constexpr (Io::kReads) {
    h.method = static_cast<BoardMethod>(method);
    h.steady_state = (flags & 1) != 0;
    h.float32 = (flags & 2) != 0;
  }
  io.u32(h.uptime_s);
  io.f32(h.dt_s);
  io.f32(h.rho_white);
  io.f32(h.rho_bias);
  io.f32(h.rate_ar_coeff);
  io.f32(h.q_rate_dps2);
  io.f32(h.p0_rate_dps2);
  io.f32s(h.sigma_dps, n);
  io.f32s(h.q_bias_dps2, n);
  io.f32s(h.p0_bias_dps2, n);
  if (version >= 2) {
    housekeeping_v2_layout(io, h, n);
  } else if constexpr (Io::kReads) {
    h.axes_yz.reset();
    h.mounting.clear();
  }
  if (version >= 3) housekeeping_v3_layout(io, h, n);
  else if constexpr (Io::kReads) h.thermal.reset();
}

/// The CCSDS primary header (CCSDS 133.0-B-2 sec. 4.1.3).
struct PrimaryHeader {
  unsigned version = 0, type = 0, secondary = 1;  ///< version 0, telemetry, with a secondary header
  std::uint16_t apid = 0;
  unsigned sequence_flags = 3;    ///< unsegmented
  std::uint16_t sequence = 0;     ///< 14 bits
  std::uint16_t data_length = 0;  ///< data field bytes - 1
  [[nodiscard]] std::size_t data_field_bytes() const { return static_cast<std::size_t>(data_length) + 1; }
};

template <typename Io, typename Header>
void primary_header_layout(Io& io, Header& h) {
  std::uint16_t word0 = static_cast<std::uint16_t>((h.version << 13) | (h.type << 12) | (h.secondary << 11) | (h.apid & 0x7FFu));
  std::uint16_t word1 = static_cast<std::uint16_t>((h.sequence_flags << 14) | (h.sequence & 0x3FFFu));
  io.u16(word0);
  io.u16(word1);
  io.u16(h.data_length);
  if constexpr (Io::kReads) {
    h.version = word0 >> 13;
    h.type = (word0 >> 12) & 1u;
    h.secondary = (word0 >> 11) & 1u;
    h.apid = word0 & 0x7FF;
    h.sequence_flags = word1 >> 14;
    h.sequence = word1 & 0x3FFF;
  }
}

/// The secondary header: CUC time, 4 octets of seconds and 2 of 1/65536 s (CCSDS 301.0-B-4).
struct TimeCode {
  std::uint32_t seconds = 0;
  std::uint16_t fraction = 0;
  [[nodiscard]] double time_s() const { return seconds + fraction / 65536.0; }
};

template <typename Io, typename Time>
void time_code_layout(Io& io, Time& t) {
  io.u32(t.seconds);
  io.u16(t.fraction);
}

}  // namespace gyrofuse::link::detail
