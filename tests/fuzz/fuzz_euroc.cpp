// libFuzzer target: EuRoC / Kalibr imu0.csv, as the commands load an input file. A table that
// reads is one 3-axis gyro with finite values and increasing times.
#include "fuzz_file.hpp"
#include "gyrofuse/formats/euroc.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using namespace gyrofuse;
  const auto& path = fuzz::as_file(data, size, "_imu0.csv");
  fuzz::expect_parse_or_named_error(path, [&] {
    const GyroTable t = formats::read_euroc_imu(path);
    if (t.gyros != 1 || t.axes != 3 || t.rate_dps.size() != 3 * t.samples()) std::abort();
    for (std::size_t k = 0; k < t.samples(); ++k) {
      fuzz::require_finite(t.t_s[k]);
      if (k > 0 && !(t.t_s[k] > t.t_s[k - 1])) std::abort();
    }
    for (double v : t.rate_dps) fuzz::require_finite(v);
  });
  return 0;
}
