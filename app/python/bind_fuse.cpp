// gyrofuse.fuse: every method of `gyrofuse fuse` over samples in memory, the same steps and the
// same values as the command's CSV (docs/fusion.md).
#include <pybind11/stl.h>

#include <fmt/format.h>

#include <memory>

#include "bindings.hpp"
#include "gyrofuse/base/error.hpp"
#include "gyrofuse/core/fusion.hpp"
#include "gyrofuse/core/smoother.hpp"
#include "gyrofuse/pipeline/fuse_file.hpp"

namespace gyrofuse::python {

namespace {

/// The fused rows kept as columns: t_s, rate_dps and sigma_dps per axis.
class ColumnRows final : public pipeline::FusedRows {
 public:
  explicit ColumnRows(std::size_t axes) : axes_(axes) {}
  void row(std::span<const double> v) override {
    t_s_.push_back(v[0]);
    rate_.insert(rate_.end(), v.begin() + 1, v.begin() + 1 + static_cast<std::ptrdiff_t>(axes_));
    sigma_.insert(sigma_.end(), v.begin() + 1 + static_cast<std::ptrdiff_t>(axes_), v.end());
  }
  std::vector<double> t_s_, rate_, sigma_;
  std::size_t axes_;
};

struct FuseResult {
  py::array t_s, rate_dps, sigma_dps;
  std::size_t gap_slots = 0;
};

FuseResult result_of(ColumnRows&& rows, std::size_t gaps) {
  const auto n = static_cast<py::ssize_t>(rows.t_s_.size());
  std::vector<py::ssize_t> shape = rows.axes_ == 3 ? std::vector<py::ssize_t>{n, 3} : std::vector<py::ssize_t>{n};
  return {to_numpy(std::move(rows.t_s_), {n}), to_numpy(std::move(rows.rate_), shape), to_numpy(std::move(rows.sigma_), shape), gaps};
}

std::optional<core::GroundMethod> ground_method(const std::string& name) {
  if (name == "smoother") return core::GroundMethod::kSmoother;
  if (name == "smoother-fixed") return core::GroundMethod::kSmootherFixed;
  return std::nullopt;
}

FuseResult fuse(const DoubleArray& samples, const core::BoardModel& model, const std::string& method, const std::optional<DoubleArray>& t_s,
                const std::optional<DoubleArray>& temp_c, bool steady_state, const std::string& arith) {
  if (arith != "double" && arith != "float32") throw py::value_error(fmt::format("arith must be 'double' or 'float32', got '{}'", arith));
  const std::optional<core::GroundMethod> ground = ground_method(method);
  const std::optional<core::Method> causal = core::parse_method(method);
  if (!ground && !causal)
    throw py::value_error(fmt::format("unknown method '{}': mean, blue, kf-sequential, kf-batch, kf-dynamic, smoother, smoother-fixed", method));
  if (ground && (steady_state || arith != "double"))
    throw py::value_error(fmt::format("method {} fits its own rate model in double; steady_state and arith='float32' do not apply", method));
  const GyroTable table = table_from_numpy(samples, 1.0 / model.dt_s(), t_s, temp_c);
  if (table.gyros != model.gyro_count())
    throw py::value_error(fmt::format("samples: {} gyros, but the model describes {}", table.gyros, model.gyro_count()));
  ColumnRows rows(static_cast<std::size_t>(table.axes));
  py::gil_scoped_release unlocked;
  if (ground) {
    const pipeline::FuseFileResult r = pipeline::smooth_table(table, model, *ground, rows, "samples", "the model");
    py::gil_scoped_acquire locked;
    return result_of(std::move(rows), r.gap_slots);
  }
  std::unique_ptr<core::BoardFactory> factory;
  try {
    factory = std::make_unique<core::BoardFactory>(model, core::FuserOptions{*causal, steady_state});
  } catch (const Error& e) {
    rethrow_with_context(e, "the model");
  }
  const pipeline::FuseSetup setup{*factory, model.mounting, model.thermal};
  const core::Arith a = arith == "float32" ? core::Arith::kFloat32 : core::Arith::kDouble;
  const pipeline::FuseFileResult r = pipeline::fuse_table(table, setup, a, rows, "samples");
  py::gil_scoped_acquire locked;
  return result_of(std::move(rows), r.gap_slots);
}

}  // namespace

void register_fuse(py::module_& m) {
  py::class_<FuseResult>(m, "FuseResult", "The fused rate per input row, as `gyrofuse fuse` writes it")
      .def_readonly("t_s", &FuseResult::t_s, "each row's time, s")
      .def_readonly("rate_dps", &FuseResult::rate_dps, "fused rate, deg/s: (n, 3), or (n,) for single-axis gyros")
      .def_readonly("sigma_dps", &FuseResult::sigma_dps, "its stated 1 sigma, deg/s")
      .def_readonly("gap_slots", &FuseResult::gap_slots, "missing samples the filters predicted through");
  m.def("fuse", &fuse, py::arg("samples"), py::arg("model"), py::arg("method") = "blue", py::arg("t_s") = py::none(),
        py::arg("temp_c") = py::none(), py::arg("steady_state") = false, py::arg("arith") = "double",
        "Fuses samples shaped (n, N) or (n, N, 3) in deg/s with one method (mean, blue, kf-sequential, kf-batch, kf-dynamic, "
        "smoother, smoother-fixed) of the model: every row one step of the model's period, t_s (s) giving gaps and jitter, "
        "temp_c (n, N) feeding the thermal compensation; the values equal `gyrofuse fuse`'s to the bit.");
}

}  // namespace gyrofuse::python
