// libFuzzer target: model.json. A model that reads passes the fusion's own validation; its
// calibration key reads or is refused with a named error.
#include "fuzz_file.hpp"
#include "gyrofuse/core/board.hpp"
#include "gyrofuse/formats/calibration_json.hpp"
#include "gyrofuse/formats/model_json.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using namespace gyrofuse;
  const auto& path = fuzz::as_file(data, size, "_model.json");
  fuzz::expect_parse_or_named_error(path, [&] {
    const core::BoardModel m = formats::read_model(path);
    if (!core::validate(m).empty()) std::abort();
    for (const core::Mounting& mount : m.mounting)
      if (!mount.allFinite()) std::abort();
  });
  fuzz::expect_parse_or_named_error(path, [&] {
    if (const auto cal = formats::read_model_calibration(path))
      for (const core::GyroCalibration& g : cal->gyro)
        if (g.transfer.array().isInf().any()) std::abort();  // null reads NaN, a number stays finite
  });
  return 0;
}
