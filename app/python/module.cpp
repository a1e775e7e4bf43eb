// The `gyrofuse` Python module (docs/python.md): numpy in, numpy out, the engine's errors as
// Python exceptions, the GIL released while the engine works.
#include <fmt/format.h>

#include "bindings.hpp"
#include "gyrofuse/base/error.hpp"

namespace gyrofuse::python {

py::array to_numpy(std::vector<double>&& values, std::vector<py::ssize_t> shape) {
  auto* owned = new std::vector<double>(std::move(values));
  const py::capsule free_when_done(owned, [](void* p) { delete static_cast<std::vector<double>*>(p); });
  return py::array_t<double>(shape, owned->data(), free_when_done);
}

GyroTable table_from_numpy(const DoubleArray& samples, double rate_hz, const std::optional<DoubleArray>& t_s,
                           const std::optional<DoubleArray>& temp_c) {
  if (samples.ndim() != 2 && !(samples.ndim() == 3 && samples.shape(2) == 3))
    throw py::value_error(fmt::format("samples must be shaped (n, N) or (n, N, 3), got {} dimensions", samples.ndim()));
  if (!(rate_hz > 0.0) && !t_s) throw py::value_error("rate_hz must be > 0 (or give t_s)");
  GyroTable table;
  const auto n = static_cast<std::size_t>(samples.shape(0));
  table.gyros = static_cast<int>(samples.shape(1));
  table.axes = samples.ndim() == 3 ? 3 : 1;
  if (table.gyros < 1) throw py::value_error("samples must hold at least one gyro");
  const auto axes = static_cast<std::size_t>(table.axes), gyros = static_cast<std::size_t>(table.gyros);
  const double* y = samples.data();
  table.rate_dps.resize(n * axes * gyros);
  // numpy's (n, N, 3) is [k][i][a]; the engine steps on [k][a][i], the N readings of one axis.
  for (std::size_t k = 0; k < n; ++k)
    for (std::size_t i = 0; i < gyros; ++i)
      for (std::size_t a = 0; a < axes; ++a) table.rate_dps[(k * axes + a) * gyros + i] = y[(k * gyros + i) * axes + a];
  if (t_s) {
    if (t_s->ndim() != 1 || static_cast<std::size_t>(t_s->shape(0)) != n)
      throw py::value_error(fmt::format("t_s must be shaped ({},), one time per sample", n));
    table.t_s.assign(t_s->data(), t_s->data() + n);
  } else {
    for (std::size_t k = 0; k < n; ++k) table.t_s.push_back(static_cast<double>(k) / rate_hz);
  }
  if (temp_c) {
    if (temp_c->ndim() != 2 || static_cast<std::size_t>(temp_c->shape(0)) != n || static_cast<std::size_t>(temp_c->shape(1)) != gyros)
      throw py::value_error(fmt::format("temp_c must be shaped ({}, {}), one reading per sample and gyro", n, gyros));
    table.has_temperature = true;
    table.temperature_c.assign(temp_c->data(), temp_c->data() + n * gyros);
  }
  return table;
}

}  // namespace gyrofuse::python

PYBIND11_MODULE(gyrofuse, m) {
  using namespace gyrofuse;
  m.doc() = "gyrofuse: fusion, noise statistics and calibration of MEMS gyroscope arrays (docs/python.md). Rates in deg/s, "
            "times in s.";
  m.attr("__version__") = GYROFUSE_VERSION;
  // Bad input is a ValueError, a link, device or file failure an OSError, each with the message
  // the command would print.
  python::py::register_exception_translator([](std::exception_ptr p) {
    try {
      if (p) std::rethrow_exception(p);
    } catch (const Error& e) {
      if (e.kind() == ErrorKind::kBadInput) PyErr_SetString(PyExc_ValueError, e.what());
      else PyErr_SetString(PyExc_OSError, e.what());
    }
  });
  python::register_allan(m);
  python::register_model(m);
  python::register_fuse(m);
  python::register_io(m);
}
