// gyrofuse.read_capture and gyrofuse.simulate: a recorded capture and the simulator as arrays.
#include <pybind11/stl.h>

#include <fmt/format.h>

#include <cstdlib>
#include <filesystem>

#include "bindings.hpp"
#include "gyrofuse/core/simulator.hpp"
#include "gyrofuse/formats/housekeeping_model.hpp"
#include "gyrofuse/formats/model_json.hpp"
#include "gyrofuse/link/capture.hpp"

namespace gyrofuse::python {

namespace {

namespace fs = std::filesystem;

struct Capture {
  py::array t_s, samples_dps;  ///< (n,), (n, N, 3)
  py::object onboard_dps, temp_c;
  py::dict stats, board;
  py::list events;
};

/// The engine's [k][a][i] as numpy's (n, N, 3) [k][i][a].
py::array samples_of(const GyroTable& t) {
  const std::size_t n = t.samples(), gyros = static_cast<std::size_t>(t.gyros), axes = static_cast<std::size_t>(t.axes);
  std::vector<double> out(n * gyros * axes);
  for (std::size_t k = 0; k < n; ++k)
    for (std::size_t a = 0; a < axes; ++a)
      for (std::size_t i = 0; i < gyros; ++i) out[(k * gyros + i) * axes + a] = t.rate_dps[(k * axes + a) * gyros + i];
  if (axes == 1) return to_numpy(std::move(out), {static_cast<py::ssize_t>(n), static_cast<py::ssize_t>(gyros)});
  return to_numpy(std::move(out), {static_cast<py::ssize_t>(n), static_cast<py::ssize_t>(gyros), 3});
}

py::dict stats_of(const link::LinkStats& s) {
  py::dict d;
  d["bytes_total"] = s.bytes_total, d["bytes_in_good_frames"] = s.bytes_in_good_frames, d["bytes_skipped"] = s.bytes_skipped;
  d["bytes_rejected"] = s.bytes_rejected, d["bytes_truncated"] = s.bytes_truncated, d["frames_good"] = s.frames_good;
  d["frames_science"] = s.frames_science, d["frames_housekeeping"] = s.frames_housekeeping;
  d["frames_rejected_crc"] = s.frames_rejected_crc, d["frames_rejected_header"] = s.frames_rejected_header;
  d["frames_rejected_length"] = s.frames_rejected_length, d["frames_unknown_apid"] = s.frames_unknown_apid;
  d["sequence_gaps"] = s.sequence_gaps, d["frames_missing"] = s.frames_missing;
  return d;
}

Capture read_capture(const std::string& path) {
  fs::path dir(path);
  if (fs::is_regular_file(dir) && dir.filename() == link::kArchiveName) dir = dir.parent_path();
  link::DecodedCapture d;
  {
    py::gil_scoped_release unlocked;
    d = link::decode_capture(dir);
  }
  const GyroTable& t = d.table;
  const auto n = static_cast<py::ssize_t>(t.samples()), gyros = static_cast<py::ssize_t>(t.gyros);
  Capture c{to_numpy(std::vector<double>(t.t_s), {n}), samples_of(t), py::none(), py::none(), stats_of(d.stats), py::dict(), py::list()};
  if (t.has_onboard) c.onboard_dps = to_numpy(std::vector<double>(t.onboard_dps), {n, 3});
  if (t.has_temperature) c.temp_c = to_numpy(std::vector<double>(t.temperature_c), {n, gyros});
  const py::object loads = py::module_::import("json").attr("loads");
  for (const std::string& e : d.events) c.events.append(loads(e));
  if (d.housekeeping) {
    c.board["serial"] = d.housekeeping->serial, c.board["firmware"] = d.housekeeping->firmware;
    c.board["gyro_part"] = d.housekeeping->gyro_part;
    c.board["model"] = formats::model_from_housekeeping(*d.housekeeping);
  }
  return c;
}

struct Simulation {
  py::array t_s, samples_dps, truth_dps;
  py::object temp_c;
  core::BoardModel model;
};

/// The assets: $GYROFUSE_ASSETS, else share/gyrofuse of the prefix the module is installed in
/// (PREFIX/lib/python3*/dist-packages/gyrofuse.so), else the source tree's.
fs::path assets_dir() {
  if (const char* env = std::getenv("GYROFUSE_ASSETS"); env && *env) return env;
  const fs::path module(py::module_::import("gyrofuse").attr("__file__").cast<std::string>());
  const fs::path installed = module.parent_path().parent_path().parent_path().parent_path() / "share" / "gyrofuse";
  std::error_code ec;
  if (fs::is_directory(installed / "presets", ec)) return installed;
  return GYROFUSE_ASSETS_DIR;
}

Simulation simulate(const std::string& preset, std::optional<double> duration_s, std::optional<std::uint64_t> seed,
                    std::optional<double> rate_hz, const std::optional<std::string>& thermal) {
  const fs::path file = preset.find('/') != std::string::npos || preset.ends_with(".json")
                            ? fs::path(preset)
                            : assets_dir() / "presets" / (preset + ".json");
  core::SimulationSpec spec = formats::read_simulation_spec(file);
  if (duration_s) spec.duration_s = *duration_s;
  if (seed) spec.seed = *seed;
  if (rate_hz) spec.rate_hz = *rate_hz;
  if (thermal) spec.thermal = formats::parse_thermal_profile(*thermal);
  if (const std::string err = core::validate(spec); !err.empty()) throw py::value_error(fmt::format("{}: {}", file.string(), err));
  std::vector<double> t_s, samples, truth, temps;
  core::BoardModel model;
  int n = 0;
  {
    py::gil_scoped_release unlocked;
    core::ArraySimulator sim(spec);
    n = sim.gyro_count();
    std::vector<double> measured(static_cast<std::size_t>(3 * n));
    std::array<double, 3> rate{};
    double t = 0.0;
    while (sim.next(t, rate, measured)) {
      t_s.push_back(t);
      truth.insert(truth.end(), rate.begin(), rate.end());
      for (int i = 0; i < n; ++i)
        for (int a = 0; a < 3; ++a) samples.push_back(measured[static_cast<std::size_t>(a * n + i)]);
      if (spec.thermal.enabled()) temps.insert(temps.end(), sim.temperatures_c().begin(), sim.temperatures_c().end());
    }
    model = sim.true_model();
  }
  const auto rows = static_cast<py::ssize_t>(t_s.size());
  Simulation s{to_numpy(std::move(t_s), {rows}), to_numpy(std::move(samples), {rows, n, 3}), to_numpy(std::move(truth), {rows, 3}),
               py::none(), std::move(model)};
  if (!temps.empty()) s.temp_c = to_numpy(std::move(temps), {rows, n});
  return s;
}

}  // namespace

void register_io(py::module_& m) {
  py::class_<Capture>(m, "Capture", "A capture directory decoded, as `gyrofuse decode` reads it")
      .def_readonly("t_s", &Capture::t_s, "each sample's board time, s")
      .def_readonly("samples_dps", &Capture::samples_dps, "(n, N, 3): sample, gyro, chip axis; deg/s")
      .def_readonly("onboard_dps", &Capture::onboard_dps, "(n, 3) the board's fused rate, NaN between its outputs; None without")
      .def_readonly("temp_c", &Capture::temp_c, "(n, N) each chip's temperature, degC; None without")
      .def_readonly("stats", &Capture::stats, "the decoder's link statistics")
      .def_readonly("board", &Capture::board, "serial, firmware, gyro_part and the model the board announces (empty without housekeeping)")
      .def_readonly("events", &Capture::events, "link events in order");
  m.def("read_capture", &read_capture, py::arg("path"), "Decodes a capture directory (or its raw.gfa); ValueError naming the file otherwise.");
  py::class_<Simulation>(m, "Simulation", "A simulated array: samples, truth and the true model")
      .def_readonly("t_s", &Simulation::t_s)
      .def_readonly("samples_dps", &Simulation::samples_dps, "(n, N, 3), deg/s")
      .def_readonly("truth_dps", &Simulation::truth_dps, "(n, 3) the board rate, deg/s")
      .def_readonly("temp_c", &Simulation::temp_c, "(n, N) with a thermal profile, else None")
      .def_readonly("model", &Simulation::model);
  m.def("simulate", &simulate, py::arg("preset") = "l3g4200d-array", py::arg("duration_s") = py::none(), py::arg("seed") = py::none(),
        py::arg("rate_hz") = py::none(), py::arg("thermal") = py::none(),
        "Runs the simulator of a preset (assets/presets: l3g4200d-array, mpu3300-array, two-sided-array) or a spec file "
        "(docs/simulator.md: every noise term, mounting and motion segment), as `gyrofuse simulate --preset` does; "
        "thermal is a profile as --thermal takes it (soak:T, ramp:FROM:TO:RATE, cycle:LO:HI:RATE:N, or a CSV).");
}

}  // namespace gyrofuse::python
