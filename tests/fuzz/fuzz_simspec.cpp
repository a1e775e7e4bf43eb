// libFuzzer target: the simulation spec (assets/presets/*.json). A spec that reads has a
// finite, positive rate and duration, finite motion and finite thermal terms.
#include "fuzz_file.hpp"
#include "gyrofuse/formats/model_json.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using namespace gyrofuse;
  const auto& path = fuzz::as_file(data, size, "_spec.json");
  fuzz::expect_parse_or_named_error(path, [&] {
    const core::SimulationSpec s = formats::read_simulation_spec(path);
    if (!(s.rate_hz > 0.0) || !(s.duration_s > 0.0)) std::abort();
    fuzz::require_finite(s.rate_hz);
    fuzz::require_finite(s.duration_s);
    for (const auto& m : s.motion) {
      fuzz::require_finite(m.amplitude_dps);
      for (double v : m.table_rate_dps) fuzz::require_finite(v);
    }
    fuzz::require_finite(s.thermal.temperature_c(0.0));
    fuzz::require_finite(s.thermal.temperature_c(0.5 * s.duration_s));
    for (const auto& g : s.gyros)
      for (std::size_t c = 0; c < 3; ++c) fuzz::require_finite(g.thermal.bias_dps_per_c[c] + g.thermal.bias_dps_per_c2[c] + g.thermal.scale_ppm_per_c[c]);
  });
  return 0;
}
