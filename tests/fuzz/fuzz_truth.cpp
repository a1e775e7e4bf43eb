// libFuzzer target: the truth CSV (t_s,rate_dps_x,rate_dps_y,rate_dps_z).
#include "fuzz_file.hpp"
#include "gyrofuse/formats/csv.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using namespace gyrofuse;
  const auto& path = fuzz::as_file(data, size, "_truth.csv");
  fuzz::expect_parse_or_named_error(path, [&] {
    const TruthTable t = formats::read_truth_csv(path);
    if (t.rate_dps.size() != 3 * t.t_s.size()) std::abort();
    for (double v : t.t_s) fuzz::require_finite(v);
    for (double v : t.rate_dps) fuzz::require_finite(v);
  });
  return 0;
}
