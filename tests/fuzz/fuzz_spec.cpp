// libFuzzer target: spec.toml. A spec that reads has limits on known metrics, finite bounds
// with min <= max, and evaluates against any metrics without throwing.
#include "fuzz_file.hpp"
#include "gyrofuse/reports/metrics.hpp"
#include "gyrofuse/reports/spec.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using namespace gyrofuse;
  const auto& path = fuzz::as_file(data, size, "_spec.toml");
  fuzz::expect_parse_or_named_error(path, [&] {
    const reports::Spec spec = reports::read_spec(path);
    for (const reports::Limit& l : spec.limits) {
      if (!reports::find_metric(l.metric) || (!l.min && !l.max)) std::abort();
      if (l.min && l.max && *l.min > *l.max) std::abort();
    }
    (void)reports::evaluate(spec, {{"max_gap_s", 1.0}}, {100.0, true});
  });
  return 0;
}
