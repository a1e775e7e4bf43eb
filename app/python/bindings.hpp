#pragma once
// What the binding files of the `gyrofuse` module share: numpy conversions and the registration
// of each part (module.cpp calls them in turn).
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include <optional>
#include <span>
#include <string>
#include <vector>

#include "gyrofuse/base/tables.hpp"

namespace gyrofuse::python {

namespace py = pybind11;

/// A numpy array as C-contiguous doubles: float32, integers and strided views are converted
/// (one copy), a C-contiguous float64 array is used in place.
using DoubleArray = py::array_t<double, py::array::c_style | py::array::forcecast>;

/// A new numpy array of `shape` holding `values` (moved, no copy).
[[nodiscard]] py::array to_numpy(std::vector<double>&& values, std::vector<py::ssize_t> shape);

/// Samples shaped (n, N) (single-axis gyros) or (n, N, 3) (three axes per gyro) as a GyroTable
/// with t_s (k / rate_hz when `t_s` is absent) and, when given, temp_c of shape (n, N).
/// ValueError naming the argument for any other shape or a length that does not match.
[[nodiscard]] GyroTable table_from_numpy(const DoubleArray& samples, double rate_hz, const std::optional<DoubleArray>& t_s,
                                         const std::optional<DoubleArray>& temp_c);

void register_allan(py::module_& m);
void register_model(py::module_& m);
void register_fuse(py::module_& m);
void register_io(py::module_& m);

}  // namespace gyrofuse::python
