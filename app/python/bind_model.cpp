// gyrofuse.Model, read_model, write_model and identify: model.json as objects (docs/model-json.md)
// and the identification of a static capture (docs/allan.md).
#include <pybind11/stl.h>

#include <fmt/format.h>

#include "bindings.hpp"
#include "gyrofuse/core/board.hpp"
#include "gyrofuse/core/identify.hpp"
#include "gyrofuse/formats/model_json.hpp"
#include "gyrofuse/pipeline/inputs.hpp"

namespace gyrofuse::python {

namespace {

py::array matrix(const Eigen::Matrix3d& m) {
  std::vector<double> v;
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) v.push_back(m(r, c));
  return to_numpy(std::move(v), {3, 3});
}

core::Mounting mounting_of(const DoubleArray& a) {
  if (a.ndim() != 2 || a.shape(0) != 3 || a.shape(1) != 3) throw py::value_error("a mounting must be a 3 x 3 array (rate_board = M rate_chip)");
  core::Mounting m;
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) m(r, c) = a.at(r, c);
  return m;
}

py::list mountings(const core::BoardModel& b) {
  py::list out;
  for (const core::Mounting& m : b.mounting) out.append(matrix(m));
  return out;
}

/// What identify found, beside the model.
struct Identification {
  core::BoardModel model;
  double static_s = 0.0;
  int segments = 0;
  std::vector<std::string> mounting_detected;  ///< per gyro, against gyro 1, by name
};

Identification identify(const DoubleArray& samples, double rate_hz, const std::optional<DoubleArray>& t_s, bool detect_mounting,
                        double q_rate_dps2) {
  const GyroTable table = table_from_numpy(samples, rate_hz, t_s, std::nullopt);
  core::IdentifyOptions options;
  options.detect_mounting = detect_mounting;
  options.q_rate_dps2 = q_rate_dps2;
  core::IdentifiedModel id;
  {
    py::gil_scoped_release unlocked;
    id = pipeline::identify_table(table, "samples", options);
  }
  Identification out{id.model, id.static_s, static_cast<int>(id.segments.size()), {}};
  for (const core::MountingCheck& c : id.mounting_checks) out.mounting_detected.push_back(core::mounting_name(c.detected));
  return out;
}

void register_axis_model(py::module_& m) {
  py::class_<core::ArrayModel>(m, "AxisModel", "One board axis's array model (model.json's per-axis keys)")
      .def(py::init<>())
      .def_readwrite("dt_s", &core::ArrayModel::dt_s, "sample period, s")
      .def_readwrite("sigma_dps", &core::ArrayModel::sigma_dps, "white part of the noise, 1 sigma per gyro at the sample rate, deg/s")
      .def_readwrite("q_bias_dps2", &core::ArrayModel::q_bias_dps2, "bias random-walk increment variance per step per gyro, (deg/s)^2")
      .def_readwrite("rho_white", &core::ArrayModel::rho_white, "white-noise correlation across gyros")
      .def_readwrite("rho_bias", &core::ArrayModel::rho_bias, "bias-increment correlation across gyros")
      .def_readwrite("rate_ar_coeff", &core::ArrayModel::rate_ar_coeff, "a in omega(k+1) = a omega(k) + w")
      .def_readwrite("q_rate_dps2", &core::ArrayModel::q_rate_dps2, "var(w) per step, (deg/s)^2")
      .def_readwrite("p0_rate_dps2", &core::ArrayModel::p0_rate_dps2, "initial variance of the rate, (deg/s)^2")
      .def_readwrite("p0_bias_dps2", &core::ArrayModel::p0_bias_dps2, "initial variance of each bias, (deg/s)^2")
      .def_readwrite("ar_sigma_dps", &core::ArrayModel::ar_sigma_dps,
                     "stationary 1 sigma of each gyro's coloured (AR(1)) noise, deg/s; empty: white noise")
      .def_readwrite("ar_coeff", &core::ArrayModel::ar_coeff, "AR(1) coefficient of each gyro's coloured noise")
      .def_property_readonly("gyro_count", &core::ArrayModel::gyro_count);
}

}  // namespace

void register_model(py::module_& m) {
  register_axis_model(m);
  py::class_<core::BoardModel>(m, "Model", "model.json: an array model per board axis, each gyro's mounting and the thermal model")
      .def(py::init<>())
      .def_property_readonly("dt_s", &core::BoardModel::dt_s)
      .def_property_readonly("gyro_count", &core::BoardModel::gyro_count)
      .def_property(
          "x", [](const core::BoardModel& b) { return b.axis[0]; }, [](core::BoardModel& b, const core::ArrayModel& a) { b.axis[0] = a; })
      .def_property(
          "y", [](const core::BoardModel& b) { return b.axis[1]; }, [](core::BoardModel& b, const core::ArrayModel& a) { b.axis[1] = a; })
      .def_property(
          "z", [](const core::BoardModel& b) { return b.axis[2]; }, [](core::BoardModel& b, const core::ArrayModel& a) { b.axis[2] = a; })
      .def_property(
          "mounting", &mountings,
          [](core::BoardModel& b, const std::vector<DoubleArray>& ms) {
            b.mounting.clear();
            for (const DoubleArray& a : ms) b.mounting.push_back(mounting_of(a));
          },
          "each gyro's 3 x 3 mounting, rate_board = M rate_chip (empty: every chip aligned)")
      .def_property_readonly("mounting_names", [](const core::BoardModel& b) {
        std::vector<std::string> names;
        for (const core::Mounting& mm : b.mounting) names.push_back(core::mounting_name(mm));
        return names;
      })
      .def_property_readonly("has_thermal", [](const core::BoardModel& b) { return !b.thermal.empty(); })
      .def("validate", [](const core::BoardModel& b) { return core::validate(b); }, "empty when usable, else the reason");
  m.def("read_model", [](const std::string& path) { return formats::read_model(path); }, py::arg("path"),
        "Reads and validates model.json; ValueError naming the file, axis and key otherwise.");
  m.def("write_model", [](const core::BoardModel& model, const std::string& path, const std::string& source) {
        if (const std::string err = core::validate(model); !err.empty()) throw py::value_error(err);
        formats::write_model(path, model, source);
      },
        py::arg("model"), py::arg("path"), py::arg("source") = "python", "Writes model.json atomically.");
  py::class_<Identification>(m, "Identification", "What identify found: the model and the static data it used")
      .def_readonly("model", &Identification::model)
      .def_readonly("static_s", &Identification::static_s, "seconds of rests the noise was identified from")
      .def_readonly("segments", &Identification::segments)
      .def_readonly("mounting_detected", &Identification::mounting_detected, "each gyro's axes against gyro 1's, by name");
  m.def("identify", &identify, py::arg("samples"), py::arg("rate_hz"), py::arg("t_s") = py::none(), py::arg("detect_mounting") = false,
        py::arg("q_rate_dps2") = 1e-10,
        "Identifies the array model from the rests of samples shaped (n, N) or (n, N, 3) in deg/s, as `gyrofuse identify` "
        "does (rate_hz, or the times t_s in s).");
}

}  // namespace gyrofuse::python
