#pragma once
// Structure-aware mutation of a protocol-v1 byte stream, for the decoder and archive targets.
// Random bytes almost never pass the CRC, so most mutations here change fields of real frames
// (header, N, M, lengths, LSB, strings, method code) or splice in newly encoded frames with
// absurd values, and then, most of the time, recompute the CRC, so that the fuzzer spends its
// time in the code after the check.
#include <algorithm>
#include <bit>
#include <cstdint>
#include <cstring>
#include <limits>
#include <random>
#include <vector>

#include "gyrofuse/link/protocol.hpp"

extern "C" size_t LLVMFuzzerMutate(std::uint8_t* data, size_t size, size_t max_size);

namespace gyrofuse::fuzz {

class FrameMutator {
 public:
  explicit FrameMutator(unsigned seed) : rng_(seed) {}

  /// Mutates `bytes` in place, never beyond max_size.
  void mutate(std::vector<std::uint8_t>& bytes, size_t max_size) {
    const std::vector<size_t> starts = frame_starts(bytes);
    const unsigned pick = below(10);
    if (starts.empty() || pick == 0) return splice(bytes, max_size, starts);
    const size_t start = starts[below(static_cast<unsigned>(starts.size()))];
    if (pick <= 5) mutate_field(bytes, start);
    else if (pick <= 7) mutate_float(bytes, start);
    else if (pick == 8) duplicate_or_drop(bytes, max_size, starts, start);
    else splice(bytes, max_size, starts);
    if (below(100) < 85) fix_crc(bytes, start);
  }

 private:
  unsigned below(unsigned n) { return n ? static_cast<unsigned>(rng_() % n) : 0; }

  static std::vector<size_t> frame_starts(const std::vector<std::uint8_t>& b) {
    std::vector<size_t> out;
    for (size_t k = 0; k + 4 <= b.size(); ++k)
      if (std::equal(link::kSyncMarker.begin(), link::kSyncMarker.end(), b.begin() + static_cast<std::ptrdiff_t>(k))) out.push_back(k);
    return out;
  }

  /// A header or user-data byte (where N, M, lengths, the method and strings are) set to an
  /// edge value or a random one.
  void mutate_field(std::vector<std::uint8_t>& b, size_t start) {
    static constexpr std::uint8_t kEdges[] = {0, 1, 2, 3, 4, 5, 15, 16, 17, 0x7F, 0x80, 0xC0, 0xE0, 0xF0, 0xFE, 0xFF};
    const size_t span = std::min<size_t>(b.size() - start - 4, below(4) ? 64 : b.size());
    if (span == 0) return;
    const size_t at = start + 4 + below(static_cast<unsigned>(span));
    b[at] = below(2) ? kEdges[below(sizeof kEdges)] : static_cast<std::uint8_t>(rng_());
  }

  /// A 4-byte big-endian float field (period, LSB, fused rate, model) set to NaN, an infinity,
  /// zero, a negative, a denormal or a huge value.
  void mutate_float(std::vector<std::uint8_t>& b, size_t start) {
    static constexpr float kValues[] = {std::numeric_limits<float>::quiet_NaN(), std::numeric_limits<float>::infinity(),
                                        -std::numeric_limits<float>::infinity(), 0.0f, -1.0f, 1e-45f, 3e38f, 1e-30f};
    const size_t first = start + 20;  // the user data's fixed fields start here
    if (b.size() < first + 4) return;
    const size_t at = first + 4 * below(static_cast<unsigned>(std::min<size_t>(24, (b.size() - first) / 4)));
    const std::uint32_t v = std::bit_cast<std::uint32_t>(kValues[below(std::size(kValues))]);
    for (int i = 0; i < 4 && at + static_cast<size_t>(i) < b.size(); ++i) b[at + static_cast<size_t>(i)] = static_cast<std::uint8_t>(v >> (24 - 8 * i));
  }

  void duplicate_or_drop(std::vector<std::uint8_t>& b, size_t max_size, const std::vector<size_t>& starts, size_t start) {
    const auto it = std::upper_bound(starts.begin(), starts.end(), start);
    const size_t end = it == starts.end() ? b.size() : *it;
    std::vector<std::uint8_t> frame(b.begin() + static_cast<std::ptrdiff_t>(start), b.begin() + static_cast<std::ptrdiff_t>(end));
    if (below(2) || b.size() + frame.size() > max_size) {
      b.erase(b.begin() + static_cast<std::ptrdiff_t>(start), b.begin() + static_cast<std::ptrdiff_t>(end));
    } else {
      b.insert(b.begin() + static_cast<std::ptrdiff_t>(end), frame.begin(), frame.end());
    }
  }

  /// A newly encoded frame with random shape and values, at a frame boundary.
  void splice(std::vector<std::uint8_t>& b, size_t max_size, const std::vector<size_t>& starts) {
    const std::vector<std::uint8_t> frame = below(3) ? science_frame() : housekeeping_frame();
    if (b.size() + frame.size() > max_size) return;
    const size_t at = starts.empty() || below(4) == 0 ? b.size() : starts[below(static_cast<unsigned>(starts.size()))];
    b.insert(b.begin() + static_cast<std::ptrdiff_t>(at), frame.begin(), frame.end());
  }

  float any_float() {
    static constexpr float kOdd[] = {std::numeric_limits<float>::quiet_NaN(), std::numeric_limits<float>::infinity(), 0.0f, -0.00875f};
    return below(4) == 0 ? kOdd[below(std::size(kOdd))] : std::bit_cast<float>(static_cast<std::uint32_t>(rng_()));
  }

  std::vector<std::uint8_t> science_frame() {
    link::ScienceFrame f;
    f.sequence = static_cast<std::uint16_t>(rng_() & 0x3FFF);
    f.board_time_s = static_cast<double>(rng_() % 100000) + 0.5;
    f.n_gyros = static_cast<std::uint8_t>(1 + below(below(8) ? 8 : 16));
    const unsigned fits = (60000u - 2u * f.n_gyros) / (6u * f.n_gyros);  // a packet is at most 64 KiB
    f.m_samples = static_cast<std::uint16_t>(1 + below(std::min(below(8) ? 4u : 1000u, fits)));
    f.period_us = below(4) ? 10000u : static_cast<std::uint32_t>(rng_());
    f.lsb_dps = below(2) ? 0.00875f : any_float();
    f.status = static_cast<std::uint16_t>(rng_());
    f.temperature_centi_c.resize(f.n_gyros);
    for (auto& t : f.temperature_centi_c) t = static_cast<std::int16_t>(rng_());
    for (auto& v : f.fused_dps) v = below(2) ? 0.1f : any_float();
    f.raw_counts.resize(static_cast<size_t>(f.m_samples) * f.n_gyros * 3);
    for (auto& c : f.raw_counts) c = static_cast<std::int16_t>(rng_());
    return link::encode(f);
  }

  std::vector<std::uint8_t> housekeeping_frame() {
    link::Housekeeping h;
    h.sequence = static_cast<std::uint16_t>(rng_() & 0x3FFF);
    h.n_gyros = static_cast<std::uint8_t>(1 + below(16));
    for (std::string* s : {&h.serial, &h.firmware, &h.gyro_part}) {
      s->resize(below(17));
      for (char& c : *s) c = static_cast<char>(rng_());  // any byte, UTF-8 or not
    }
    h.method = static_cast<link::BoardMethod>(below(5));
    h.steady_state = below(2) != 0;
    h.float32 = below(2) != 0;
    for (float* v : {&h.dt_s, &h.rho_white, &h.rho_bias, &h.rate_ar_coeff, &h.q_rate_dps2, &h.p0_rate_dps2})
      if (below(3) == 0) *v = any_float();
    for (auto* v : {&h.sigma_dps, &h.q_bias_dps2, &h.p0_bias_dps2}) {
      v->assign(h.n_gyros, 0.1f);
      for (float& x : *v)
        if (below(3) == 0) x = any_float();
    }
    return link::encode(h);
  }

  /// The frame's CRC over its declared length, where that length fits the buffer.
  static void fix_crc(std::vector<std::uint8_t>& b, size_t start) {
    if (start + 4 + link::kPrimaryHeaderBytes > b.size()) return;
    const size_t field = static_cast<size_t>((b[start + 8] << 8) | b[start + 9]) + 1;
    const size_t end = start + 4 + link::kPrimaryHeaderBytes + field;
    if (field < link::kCrcBytes || end > b.size()) return;
    const std::uint16_t crc = link::crc16_ibm3740({b.data() + start + 4, link::kPrimaryHeaderBytes + field - link::kCrcBytes});
    b[end - 2] = static_cast<std::uint8_t>(crc >> 8);
    b[end - 1] = static_cast<std::uint8_t>(crc);
  }

  std::minstd_rand rng_;
};

}  // namespace gyrofuse::fuzz
