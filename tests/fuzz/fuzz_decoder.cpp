// libFuzzer target: the streaming decoder of protocol v1, fed in two chunks split at a
// data-dependent point. Invariants: the byte classes add up to the total and to the input;
// every frame delivered has consistent sizes; every board string serialises to JSON (which
// refuses invalid UTF-8); a housekeeping model either validates or is refused with a reason.
// The custom mutator (frame_mutator.hpp) keeps most inputs past the CRC.
#include <cstdlib>
#include <nlohmann/json.hpp>

#include "frame_mutator.hpp"
#include "gyrofuse/core/model.hpp"
#include "gyrofuse/link/decoder.hpp"
#include "gyrofuse/formats/housekeeping_model.hpp"

namespace {

using namespace gyrofuse;

void check_science(const link::ScienceFrame& f) {
  if (f.raw_counts.size() != static_cast<size_t>(f.m_samples) * f.n_gyros * 3 || f.temperature_centi_c.size() != f.n_gyros) std::abort();
  volatile double sink = 0.0;
  for (int j = 0; j < f.m_samples; ++j) sink = sink + f.sample_time_s(j) + f.rate_dps(j, f.n_gyros - 1, 2);
}

void check_housekeeping(const link::Housekeeping& h) {
  (void)nlohmann::json({{"serial", h.serial}, {"firmware", h.firmware}, {"part", h.gyro_part}}).dump();
  if (h.sigma_dps.size() != h.n_gyros) std::abort();
  (void)core::validate(formats::model_from_housekeeping(h));
  (void)formats::fusion_from_housekeeping(h);
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, size_t size) {
  link::Decoder d({[](const link::ScienceFrame& f, std::uint64_t) { check_science(f); },
                 [](const link::Housekeeping& h, std::uint64_t) { check_housekeeping(h); }, {}});
  const size_t cut = size ? data[0] % (size + 1) : 0;
  d.push({data, cut});
  d.push({data + cut, size - cut});
  d.finish();
  const auto& s = d.stats();
  if (s.bytes_total != s.bytes_in_good_frames + s.bytes_skipped + s.bytes_rejected + s.bytes_truncated || s.bytes_total != size)
    std::abort();
  return 0;
}

extern "C" size_t LLVMFuzzerCustomMutator(std::uint8_t* data, size_t size, size_t max_size, unsigned seed) {
  gyrofuse::fuzz::FrameMutator m(seed);
  if (seed % 5 == 0) return LLVMFuzzerMutate(data, size, max_size);  // raw bytes too: resync and corruption paths
  std::vector<std::uint8_t> bytes(data, data + size);
  m.mutate(bytes, max_size);
  std::copy(bytes.begin(), bytes.end(), data);
  return bytes.size();
}
