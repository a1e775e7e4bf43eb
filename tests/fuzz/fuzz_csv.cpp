// libFuzzer target: the generic CSV reader (spreadsheet exports included: BOM, ';' or tab,
// decimal commas). A table that reads has finite times and rates and rows of its own width.
#include "fuzz_file.hpp"
#include "gyrofuse/formats/csv.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using namespace gyrofuse;
  const auto& path = fuzz::as_file(data, size, ".csv");
  fuzz::expect_parse_or_named_error(path, [&] {
    const GyroTable t = formats::read_gyro_csv(path);
    if (t.rate_dps.size() != t.samples() * t.row_width()) std::abort();
    for (double v : t.t_s) fuzz::require_finite(v);
    for (double v : t.rate_dps) fuzz::require_finite(v);
  });
  return 0;
}
