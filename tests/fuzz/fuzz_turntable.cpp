// libFuzzer target: the turntable profile CSV (t_s,rate_dps). A profile that reads has finite
// values and strictly increasing times.
#include "fuzz_file.hpp"
#include "gyrofuse/formats/model_json.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using namespace gyrofuse;
  const auto& path = fuzz::as_file(data, size, "_table.csv");
  fuzz::expect_parse_or_named_error(path, [&] {
    core::MotionSegment seg;
    formats::read_turntable_csv(path, seg);
    if (seg.table_t_s.size() != seg.table_rate_dps.size()) std::abort();
    for (std::size_t k = 0; k < seg.table_t_s.size(); ++k) {
      fuzz::require_finite(seg.table_t_s[k]);
      fuzz::require_finite(seg.table_rate_dps[k]);
      if (k > 0 && !(seg.table_t_s[k] > seg.table_t_s[k - 1])) std::abort();
    }
  });
  return 0;
}
