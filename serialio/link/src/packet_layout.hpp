#pragma once
// The byte layout of each protocol-v1 packet (docs/protocol.md), written once as a sequence of
// fields and run by both the encoder (FieldWriter) and the decoder (FieldReader), in the way of
// a serialization archive: the layout function visits every field in wire order.
#include <algorithm>
#include <bit>
#include <cstdint>
#include <initializer_list>
#include <span>
#include <string>
#include <vector>

#include "gyrofuse/link/protocol.hpp"

namespace gyrofuse::link::detail {

/// A field of a layout: its name (unique within its packet; the XTCE export's parameter), the
/// unit of its value and what it means. `scale`: the value is the raw field times it (0: the
/// raw field is the value). The writer and the reader ignore all of it; FieldDescriber keeps it.
struct Field {
  const char* name;
  const char* unit = "";
  const char* description = "";
  double scale = 0.0;
};

/// One dimension of an array field: its length, and the earlier field that gives it (nullptr:
/// a fixed length).
struct Dim {
  std::size_t count;
  const char* by = nullptr;
};
using Dims = std::initializer_list<Dim>;

[[nodiscard]] inline std::size_t element_count(Dims dims) {
  std::size_t n = 1;
  for (const Dim& d : dims) n *= d.count;
  return n;
}

/// A test of an earlier field that includes the fields of a `when` block: the writer and the
/// reader decide with holds(), the XTCE export writes it as the block's IncludeCondition.
enum class Compare { kEquals, kAtLeast };
struct Condition {
  const char* field;
  Compare compare;
  unsigned value;
  unsigned actual;  ///< the field's value in this packet
  [[nodiscard]] bool holds() const { return compare == Compare::kEquals ? actual == value : actual >= value; }
};

/// Appends big-endian fields. `require` records an inconsistent frame (the encoder throws).
class FieldWriter {
 public:
  static constexpr bool kReads = false;
  explicit FieldWriter(std::vector<std::uint8_t>& out) : out_(out) {}
  void u8(Field, std::uint8_t v) { out_.push_back(v); }
  void u16(Field, std::uint16_t v) {
    out_.push_back(static_cast<std::uint8_t>(v >> 8));
    out_.push_back(static_cast<std::uint8_t>(v));
  }
  void u32(Field f, std::uint32_t v) {
    u16(f, static_cast<std::uint16_t>(v >> 16));
    u16(f, static_cast<std::uint16_t>(v));
  }
  void i16(Field f, std::int16_t v) { u16(f, static_cast<std::uint16_t>(v)); }
  void f32(Field f, float v) { u32(f, std::bit_cast<std::uint32_t>(v)); }
  /// Fixed width, NUL padded; longer text is cut at the width.
  void text(Field, const std::string& s, std::size_t width) {
    for (std::size_t i = 0; i < width; ++i) out_.push_back(i < s.size() ? static_cast<std::uint8_t>(s[i]) : 0);
  }
  template <typename T>
  void array(Field f, const std::vector<T>& v, Dims dims) {
    require(v.size() == element_count(dims), "an array of its announced length");
    for (T x : v) scalar(f, x);
  }
  void i16s(Field f, const std::vector<std::int16_t>& v, Dims dims) { array(f, v, dims); }
  void u8s(Field f, const std::vector<std::uint8_t>& v, Dims dims) { array(f, v, dims); }
  void f32s(Field f, const std::vector<float>& v, Dims dims) { array(f, v, dims); }
  template <typename Body>
  void when(const Condition& c, Body&& body) {
    if (c.holds()) body();
  }
  /// `rule` says what a valid frame has, for the decoder's explanation; the writer only records.
  void require(bool condition, const char* /*rule*/) { ok_ = ok_ && condition; }
  [[nodiscard]] bool ok() const { return ok_; }

 private:
  void scalar(Field f, std::int16_t x) { i16(f, x); }
  void scalar(Field f, std::uint8_t x) { u8(f, x); }
  void scalar(Field f, float x) { f32(f, x); }
  std::vector<std::uint8_t>& out_;
  bool ok_ = true;
};

/// Reads big-endian fields, never past the end. A read past the end or a failed `require`
/// stops the reading: every later field reads as zero and ok() is false.
class FieldReader {
 public:
  static constexpr bool kReads = true;
  explicit FieldReader(std::span<const std::uint8_t> in) : in_(in) {}
  void u8(Field, std::uint8_t& v) { v = take(1) ? in_[pos_ - 1] : 0; }
  void u16(Field, std::uint16_t& v) { v = take(2) ? static_cast<std::uint16_t>((in_[pos_ - 2] << 8) | in_[pos_ - 1]) : 0; }
  void u32(Field f, std::uint32_t& v) {
    std::uint16_t hi = 0, lo = 0;
    u16(f, hi);
    u16(f, lo);
    v = (static_cast<std::uint32_t>(hi) << 16) | lo;
  }
  void i16(Field f, std::int16_t& v) {
    std::uint16_t u = 0;
    u16(f, u);
    v = static_cast<std::int16_t>(u);
  }
  void f32(Field f, float& v) {
    std::uint32_t u = 0;
    u32(f, u);
    v = std::bit_cast<float>(u);
  }
  /// Up to the first NUL, shown as printable UTF-8 (escape_board_text).
  void text(Field, std::string& s, std::size_t width);
  /// One bounds check for the whole array: a frame's counts are most of the link's bytes.
  void i16s(Field, std::vector<std::int16_t>& v, Dims dims) {
    const std::uint8_t* p = take_array(v, dims, 2);
    for (std::size_t k = 0; k < v.size(); ++k) v[k] = static_cast<std::int16_t>((p[2 * k] << 8) | p[2 * k + 1]);
  }
  void u8s(Field, std::vector<std::uint8_t>& v, Dims dims) {
    const std::uint8_t* p = take_array(v, dims, 1);
    std::copy(p, p + v.size(), v.begin());
  }
  void f32s(Field f, std::vector<float>& v, Dims dims) {
    v.resize(ok_ ? element_count(dims) : 0);
    for (auto& x : v) f32(f, x);
  }
  template <typename Body>
  void when(const Condition& c, Body&& body) {
    if (c.holds()) body();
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
  /// Sizes v for the array and returns its first byte; v ends empty when the bytes run out.
  template <typename T>
  const std::uint8_t* take_array(std::vector<T>& v, Dims dims, std::size_t width) {
    v.resize(ok_ ? element_count(dims) : 0);
    if (!take(width * v.size())) v.clear();
    return in_.data() + pos_ - width * v.size();
  }
  std::span<const std::uint8_t> in_;
  std::size_t pos_ = 0;
  bool ok_ = true, ran_out_ = false;
  const char* failed_rule_ = nullptr;
};

/// Runs a layout to list its fields for the XTCE export (xtce.cpp): it reads nothing, enters
/// every `when` block and keeps each field with its encoding, its dimensions and the conditions
/// that include it.
class FieldDescriber {
 public:
  static constexpr bool kReads = true;
  enum class Encoding { kUnsigned, kSigned, kFloat, kText };
  struct Entry {
    Field field;
    Encoding encoding;
    unsigned bits;  ///< of one element
    std::vector<Dim> dims;
    std::vector<Condition> conditions;
  };
  void u8(Field f, std::uint8_t&) { add(f, Encoding::kUnsigned, 8); }
  void u16(Field f, std::uint16_t&) { add(f, Encoding::kUnsigned, 16); }
  void u32(Field f, std::uint32_t&) { add(f, Encoding::kUnsigned, 32); }
  void i16(Field f, std::int16_t&) { add(f, Encoding::kSigned, 16); }
  void f32(Field f, float&) { add(f, Encoding::kFloat, 32); }
  void text(Field f, std::string&, std::size_t width) { add(f, Encoding::kText, static_cast<unsigned>(8 * width)); }
  void i16s(Field f, std::vector<std::int16_t>&, Dims dims) { add(f, Encoding::kSigned, 16, dims); }
  void u8s(Field f, std::vector<std::uint8_t>&, Dims dims) { add(f, Encoding::kUnsigned, 8, dims); }
  void f32s(Field f, std::vector<float>&, Dims dims) { add(f, Encoding::kFloat, 32, dims); }
  template <typename Body>
  void when(const Condition& c, Body&& body) {
    conditions_.push_back(c);
    body();
    conditions_.pop_back();
  }
  void require(bool, const char*) {}
  [[nodiscard]] const std::vector<Entry>& entries() const { return entries_; }

 private:
  void add(Field f, Encoding e, unsigned bits, Dims dims = {}) { entries_.push_back({f, e, bits, dims, conditions_}); }
  std::vector<Entry> entries_;
  std::vector<Condition> conditions_;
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
  io.u8({"version", "", "science user data format version (1)"}, version);
  io.require(version == kUserVersion, "science user data of version 1");
  io.u8({"n_gyros", "", "gyros N in the frame (1..16)"}, f.n_gyros);
  io.u16({"m_samples", "", "samples M per gyro axis in the frame (1..1000)"}, f.m_samples);
  const std::size_t n = f.n_gyros, m = f.m_samples;
  io.require(n >= 1 && n <= 16 && m >= 1 && m <= static_cast<std::size_t>(kMaxSamplesPerFrame), "1..16 gyros and 1..1000 samples per frame");
  io.u32({"period_us", "us", "sample period; sample j of M was taken at the packet time - (M - 1 - j) * period"}, f.period_us);
  io.f32({"lsb_dps", "deg/s", "rate of one count of raw_counts: rate_dps = raw count * lsb_dps"}, f.lsb_dps);
  io.u16({"status", "", "status flags"}, f.status);
  io.i16s({"temperature_c", "degC", "each gyro's temperature, in 0.01 degC steps", 0.01}, f.temperature_centi_c, {{n, "n_gyros"}});
  io.f32({"fused_dps_x", "deg/s", "the board's fused rate about board x at the packet time"}, f.fused_dps[0]);
  io.f32({"fused_dps_y", "deg/s", "the board's fused rate about board y at the packet time"}, f.fused_dps[1]);
  io.f32({"fused_dps_z", "deg/s", "the board's fused rate about board z at the packet time"}, f.fused_dps[2]);
  io.i16s({"raw_counts", "count", "[M][N][3] raw samples (sample, gyro, axis x y z; the last index varies fastest); rate_dps = count * lsb_dps"},
          f.raw_counts, {{m, "m_samples"}, {n, "n_gyros"}, {3}});
}

/// The names of one board axis's model fields in housekeeping v2 (y, then z).
struct AxisModelFields {
  Field rho_white, rho_bias, sigma, q_bias, p0_bias;
};
inline const AxisModelFields kAxisModelFields[2] = {
    {{"rho_white_y", "", "correlation of the gyros' white noise, board y"},
     {"rho_bias_y", "", "correlation of the gyros' bias drift, board y"},
     {"sigma_dps_y", "deg/s", "each gyro's white noise per sample, board y"},
     {"q_bias_dps2_y", "(deg/s)^2", "each gyro's bias random-walk variance per sample, board y"},
     {"p0_bias_dps2_y", "(deg/s)^2", "each gyro's initial bias variance, board y"}},
    {{"rho_white_z", "", "correlation of the gyros' white noise, board z"},
     {"rho_bias_z", "", "correlation of the gyros' bias drift, board z"},
     {"sigma_dps_z", "deg/s", "each gyro's white noise per sample, board z"},
     {"q_bias_dps2_z", "(deg/s)^2", "each gyro's bias random-walk variance per sample, board z"},
     {"p0_bias_dps2_z", "(deg/s)^2", "each gyro's initial bias variance, board z"}}};

/// Housekeeping user data (APID 0x101): version, identity, the on-board fusion and its model.
/// v2's extension: y and z axis models when they differ from x's, and the gyros' mounting.
template <typename Io, typename Packet>
void housekeeping_v2_layout(Io& io, Packet& h, std::size_t n) {
  std::uint8_t model_axes = h.axes_yz ? 3 : 1;
  io.u8({"model_axes", "", "board axes in the model: 1 (y and z share x's) or 3"}, model_axes);
  io.require(model_axes == 1 || model_axes == 3, "a model of 1 or 3 axes");
  io.when({"model_axes", Compare::kEquals, 3, model_axes}, [&] {
    if constexpr (Io::kReads) h.axes_yz.emplace();
    for (std::size_t k = 0; k < 2; ++k) {
      const AxisModelFields& name = kAxisModelFields[k];
      auto& axis = (*h.axes_yz)[k];
      io.f32(name.rho_white, axis.rho_white);
      io.f32(name.rho_bias, axis.rho_bias);
      io.f32s(name.sigma, axis.sigma_dps, {{n, "n_gyros"}});
      io.f32s(name.q_bias, axis.q_bias_dps2, {{n, "n_gyros"}});
      io.f32s(name.p0_bias, axis.p0_bias_dps2, {{n, "n_gyros"}});
    }
  });
  std::uint8_t mounted = h.mounting.empty() ? 0 : 1;
  io.u8({"mounted", "", "mounting given: 0 (every chip aligned) or 1"}, mounted);
  io.require(mounted <= 1, "a mounting flag of 0 or 1");
  io.when({"mounted", Compare::kEquals, 1, mounted}, [&] {
    io.u8s({"mounting", "", "each gyro's signed axis permutation, (p << 3) | signs (docs/protocol.md)"}, h.mounting, {{n, "n_gyros"}});
    for (std::uint8_t code : h.mounting) io.require((code >> 3) <= 5, "mounting codes of the 6 axis permutations");  // core::mounting_code
  });
}

/// v3's extension: whether the firmware compensates temperature, and its model.
template <typename Io, typename Packet>
void housekeeping_v3_layout(Io& io, Packet& h, std::size_t n) {
  std::uint8_t thermal = h.thermal ? 1 : 0;
  io.u8({"thermal", "", "thermal compensation given: 0 (the firmware does not compensate) or 1"}, thermal);
  io.require(thermal <= 1, "a thermal flag of 0 or 1");
  io.when({"thermal", Compare::kEquals, 1, thermal}, [&] {
    if constexpr (Io::kReads) h.thermal.emplace();
    io.f32({"thermal_reference_c", "degC", "temperature at which the compensation is 0"}, h.thermal->reference_c);
    io.f32s({"thermal_lag_s", "s", "each gyro's thermal lag"}, h.thermal->lag_s, {{n, "n_gyros"}});
    io.f32s({"thermal_coeff", "deg/s/degC^k", "[3][N][3]: per board axis and gyro, c1..c3 of the bias in (T - reference)^k"},
            h.thermal->coeff, {{3}, {n, "n_gyros"}, {3}});
  });
}

/// The fields every housekeeping version has (v1), from the identity to the model of board x.
template <typename Io, typename Packet>
void housekeeping_v1_layout(Io& io, Packet& h, std::size_t n) {
  std::uint8_t method = static_cast<std::uint8_t>(h.method);
  std::uint8_t flags = static_cast<std::uint8_t>((h.steady_state ? 1 : 0) | (h.float32 ? 2 : 0));
  std::uint8_t reserved = 0;
  io.u8({"method", "", "on-board fusion: 0 mean, 1 blue, 2 kf-sequential, 3 kf-batch, 4 kf-dynamic"}, method);
  io.require(method <= static_cast<std::uint8_t>(BoardMethod::kKfDynamic), "a fusion method code of 0..4");
  io.u8({"flags", "", "bit 0 steady-state gains, bit 1 float32 arithmetic"}, flags);
  io.u8({"reserved", "", "0"}, reserved);
  if constexpr (Io::kReads) {
    h.method = static_cast<BoardMethod>(method);
    h.steady_state = (flags & 1) != 0;
    h.float32 = (flags & 2) != 0;
  }
  io.u32({"uptime_s", "s", "time since the board started"}, h.uptime_s);
  io.f32({"dt_s", "s", "the filter's sample period"}, h.dt_s);
  io.f32({"rho_white", "", "correlation of the gyros' white noise (board x in v2)"}, h.rho_white);
  io.f32({"rho_bias", "", "correlation of the gyros' bias drift (board x in v2)"}, h.rho_bias);
  io.f32({"rate_ar_coeff", "", "AR(1) coefficient of the rate model"}, h.rate_ar_coeff);
  io.f32({"q_rate_dps2", "(deg/s)^2", "rate model's process noise variance per sample"}, h.q_rate_dps2);
  io.f32({"p0_rate_dps2", "(deg/s)^2", "initial rate variance"}, h.p0_rate_dps2);
  io.f32s({"sigma_dps", "deg/s", "each gyro's white noise per sample (board x in v2)"}, h.sigma_dps, {{n, "n_gyros"}});
  io.f32s({"q_bias_dps2", "(deg/s)^2", "each gyro's bias random-walk variance per sample (board x in v2)"}, h.q_bias_dps2, {{n, "n_gyros"}});
  io.f32s({"p0_bias_dps2", "(deg/s)^2", "each gyro's initial bias variance (board x in v2)"}, h.p0_bias_dps2, {{n, "n_gyros"}});
}

template <typename Io, typename Packet>
void housekeeping_layout(Io& io, Packet& h) {
  std::uint8_t version = h.version;
  io.u8({"version", "", "housekeeping format version (1..3)"}, version);
  io.require(version >= 1 && version <= 3, "housekeeping of version 1..3");
  if constexpr (Io::kReads) h.version = version;
  io.text({"serial", "", "board serial number, NUL-padded"}, h.serial, kHousekeepingTextBytes);
  io.text({"firmware", "", "firmware version, NUL-padded"}, h.firmware, kHousekeepingTextBytes);
  io.text({"gyro_part", "", "gyro part name, NUL-padded"}, h.gyro_part, kHousekeepingTextBytes);
  io.u8({"n_gyros", "", "gyros N (1..16)"}, h.n_gyros);
  const std::size_t n = h.n_gyros;
  io.require(n >= 1 && n <= 16, "1..16 gyros");
  housekeeping_v1_layout(io, h, n);
  if constexpr (Io::kReads) {
    h.axes_yz.reset();
    h.mounting.clear();
    h.thermal.reset();
  }
  io.when({"version", Compare::kAtLeast, 2, version}, [&] { housekeeping_v2_layout(io, h, n); });
  io.when({"version", Compare::kAtLeast, 3, version}, [&] { housekeeping_v3_layout(io, h, n); });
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
  io.u16({"packet_identification"}, word0);
  io.u16({"packet_sequence_control"}, word1);
  io.u16({"packet_data_length", "", "octets in the packet data field - 1"}, h.data_length);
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
  io.u32({"time_seconds", "s", "CUC time of the packet's last sample: whole seconds"}, t.seconds);
  io.u16({"time_fraction", "s", "CUC time: fraction of a second", 1.0 / 65536.0}, t.fraction);
}

}  // namespace gyrofuse::link::detail
