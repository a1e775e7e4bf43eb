// gyrofuse.allan: the overlapping Allan deviation with Greenhall intervals and the IEEE Std 952
// readings of each channel, as `gyrofuse allan` computes them (docs/allan.md).
#include <pybind11/stl.h>

#include <algorithm>
#include <cmath>
#include <fmt/format.h>
#include <limits>
#include <map>

#include "bindings.hpp"
#include "gyrofuse/core/allan.hpp"

namespace gyrofuse::python {

namespace {

constexpr double kNan = std::numeric_limits<double>::quiet_NaN();

/// One IEEE 952 reading: the coefficient of a fitted line of fixed slope and its tau range.
struct Reading {
  double value = 0.0, tau_lo_s = 0.0, tau_hi_s = 0.0, rel_uncertainty_1sigma = 0.0;
  int points = 0;
  bool upper_bound = false, from_total_deviation = false;
};

/// A channel's IEEE Std 952-1997 Annex C readings; a term that could not be read is None.
struct Readings {
  std::optional<Reading> arw_deg_per_sqrt_h, bias_instability_deg_per_h, rrw_deg_per_h_per_sqrt_h, quantization_deg;
  double bias_instability_tau_s = kNan;
  std::string bias_instability_note;
};

std::optional<Reading> reading(const std::optional<core::SlopeReading>& r) {
  if (!r) return std::nullopt;
  return Reading{r->value, r->tau_lo_s, r->tau_hi_s, r->rel_uncertainty, r->points, r->upper_bound, r->from_total_deviation};
}

Readings readings_of(const core::AllanCurve& curve) {
  const core::NoiseReadings r = core::read_noise_terms(curve);
  Readings out{reading(r.arw_deg_per_sqrt_h), reading(r.bias_instability_deg_per_h), reading(r.rrw_deg_per_h_per_sqrt_h),
               reading(r.quantization_deg), r.bias_instability_deg_per_h ? r.bias_instability_tau_s : kNan, r.bias_instability_note};
  return out;
}

/// Columns of per-tau values, one per channel, on the union of the channels' taus (NaN where a
/// channel has no value), as (T,) for one channel or (T, C).
class TauTable {
 public:
  explicit TauTable(std::size_t channels) : channels_(channels) {}
  void add(std::size_t channel, double tau_s, const char* key, double value) {
    auto& column = values_[key];
    if (column.empty()) column.resize(channels_);
    column[channel][tau_s] = value;
    taus_[tau_s] = 0;
  }
  [[nodiscard]] py::array column(const char* key) const {
    std::vector<double> out;
    out.reserve(taus_.size() * channels_);
    const auto found = values_.find(key);
    for (const auto& [tau, unused] : taus_)
      for (std::size_t c = 0; c < channels_; ++c) {
        if (found == values_.end()) {
          out.push_back(kNan);
          continue;
        }
        const auto at = found->second[c].find(tau);
        out.push_back(at == found->second[c].end() ? kNan : at->second);
      }
    return shaped(std::move(out));
  }
  [[nodiscard]] py::array taus() const {
    std::vector<double> out;
    for (const auto& [tau, unused] : taus_) out.push_back(tau);
    return to_numpy(std::move(out), {static_cast<py::ssize_t>(taus_.size())});
  }

 private:
  [[nodiscard]] py::array shaped(std::vector<double>&& v) const {
    const auto t = static_cast<py::ssize_t>(taus_.size());
    if (channels_ == 1) return to_numpy(std::move(v), {t});
    return to_numpy(std::move(v), {t, static_cast<py::ssize_t>(channels_)});
  }
  std::size_t channels_;
  std::map<double, int> taus_;
  std::map<std::string, std::vector<std::map<double, double>>> values_;
};

void add_curve(TauTable& t, std::size_t c, const core::AllanCurve& curve) {
  for (const core::AllanPoint& p : curve.points) {
    for (const auto& [key, v] : {std::pair{"adev", p.adev}, {"ci_lo", p.ci_lo}, {"ci_hi", p.ci_hi}, {"edf", p.edf},
                                 {"alpha", static_cast<double>(p.alpha)}, {"n_windows", static_cast<double>(p.n_windows)},
                                 {"totdev", p.totdev}, {"totdev_ci_lo", p.totdev_ci_lo}, {"totdev_ci_hi", p.totdev_ci_hi}})
      t.add(c, p.tau_s, key, v);
  }
}

void add_deviation(TauTable& t, std::size_t c, const core::DeviationCurve& d) {
  for (std::size_t j = 0; j < d.tau_s.size(); ++j)
    for (const auto& [key, v] : {std::pair{"dev", d.dev[j]}, {"ci_lo", d.ci_lo[j]}, {"ci_hi", d.ci_hi[j]}, {"edf", d.edf[j]}})
      t.add(c, d.tau_s[j], key, v);
}

/// A deviation other than the ADEV, on its own taus.
struct Deviation {
  py::array taus_s, dev, ci_lo, ci_hi, edf;
};
Deviation deviation_of(const TauTable& t) { return {t.taus(), t.column("dev"), t.column("ci_lo"), t.column("ci_hi"), t.column("edf")}; }

struct AllanResult {
  double tau0_s = 0.0, confidence = 0.0;
  py::array taus_s, adev, ci_lo, ci_hi, edf, alpha, n_windows, totdev, totdev_ci_lo, totdev_ci_hi;
  py::object readings, mdev, hdev;  ///< Readings (a list of them for several channels); Deviation or None
};

/// The averaging factors: a grid by name, or taus in s, each a whole multiple of tau0_s.
struct TauChoice {
  std::optional<core::TauGrid> grid;
  std::vector<long long> factors;
};

TauChoice tau_choice(const py::object& taus, double tau0_s) {
  if (py::isinstance<py::str>(taus)) {
    const std::string name = taus.cast<std::string>();
    if (name == "octave") return {core::TauGrid::kOctave, {}};
    if (name == "dense") return {core::TauGrid::kDense, {}};
    if (name == "all") return {core::TauGrid::kAll, {}};
    throw py::value_error(fmt::format("taus must be 'octave', 'dense', 'all' or an array of taus in s, got '{}'", name));
  }
  const auto given = taus.cast<DoubleArray>();
  TauChoice c;
  for (py::ssize_t j = 0; j < given.size(); ++j) {
    const double tau = given.data()[j];
    const long long m = std::llround(tau / tau0_s);
    if (!(std::abs(static_cast<double>(m) * tau0_s - tau) <= 1e-9 * std::abs(tau)) || m < 1)
      throw py::value_error(fmt::format("tau {} s is not a whole multiple (>= 1) of the sample period {} s", tau, tau0_s));
    c.factors.push_back(m);
  }
  return c;
}

template <typename Curve, typename Grid, typename Factors>
Curve curve_of(const TauChoice& taus, Grid by_grid, Factors by_factors) {
  return taus.grid ? by_grid(*taus.grid) : by_factors(std::span<const long long>(taus.factors));
}

struct Curves {
  std::vector<core::AllanCurve> adev;
  std::vector<core::DeviationCurve> mdev, hdev;
};

/// Every channel's curves, with the GIL released.
Curves compute(const DoubleArray& x, double tau0_s, const TauChoice& taus, bool mdev, bool hdev) {
  const std::size_t n = static_cast<std::size_t>(x.shape(0)), channels = x.ndim() == 2 ? static_cast<std::size_t>(x.shape(1)) : 1;
  const double* data = x.data();
  Curves out;
  py::gil_scoped_release unlocked;
  std::vector<double> column(channels == 1 ? 0 : n);
  for (std::size_t c = 0; c < channels; ++c) {
    std::span<const double> series(data, n);
    if (channels > 1) {
      for (std::size_t k = 0; k < n; ++k) column[k] = data[k * channels + c];
      series = column;
    }
    out.adev.push_back(curve_of<core::AllanCurve>(taus, [&](core::TauGrid g) { return core::overlapping_adev(series, tau0_s, g); },
                                                  [&](std::span<const long long> f) { return core::overlapping_adev(series, tau0_s, f); }));
    if (mdev)
      out.mdev.push_back(curve_of<core::DeviationCurve>(taus, [&](core::TauGrid g) { return core::modified_adev(series, tau0_s, g); },
                                                        [&](std::span<const long long> f) { return core::modified_adev(series, tau0_s, f); }));
    if (hdev)
      out.hdev.push_back(curve_of<core::DeviationCurve>(taus, [&](core::TauGrid g) { return core::overlapping_hdev(series, tau0_s, g); },
                                                        [&](std::span<const long long> f) { return core::overlapping_hdev(series, tau0_s, f); }));
  }
  return out;
}

/// The sample period: 1 / rate_hz, or tau0_s itself (as `gyrofuse allan` writes it in its JSON).
double sample_period(std::optional<double> rate_hz, std::optional<double> tau0_s) {
  if (rate_hz.has_value() == tau0_s.has_value()) throw py::value_error("give rate_hz or tau0_s, one of the two");
  const double tau0 = tau0_s ? *tau0_s : 1.0 / *rate_hz;
  if (!(tau0 > 0.0 && std::isfinite(tau0))) throw py::value_error(fmt::format("the sample period must be finite and > 0, got {} s", tau0));
  return tau0;
}

AllanResult allan(const DoubleArray& x, std::optional<double> rate_hz, const py::object& taus, bool mdev, bool hdev,
                  std::optional<double> tau0_s) {
  if (x.ndim() != 1 && x.ndim() != 2) throw py::value_error(fmt::format("x must be 1-D, or 2-D with one channel per column; got {} dimensions", x.ndim()));
  const double tau0 = sample_period(rate_hz, tau0_s);
  const std::size_t channels = x.ndim() == 2 ? static_cast<std::size_t>(x.shape(1)) : 1;
  if (channels == 0) throw py::value_error("x has no channel");
  const Curves curves = compute(x, tau0, tau_choice(taus, tau0), mdev, hdev);
  TauTable t(channels), tm(channels), th(channels);
  py::list readings;
  for (std::size_t c = 0; c < channels; ++c) {
    add_curve(t, c, curves.adev[c]);
    readings.append(py::cast(readings_of(curves.adev[c])));
    if (mdev) add_deviation(tm, c, curves.mdev[c]);
    if (hdev) add_deviation(th, c, curves.hdev[c]);
  }
  AllanResult r;
  r.tau0_s = tau0;
  r.confidence = curves.adev.front().confidence;
  r.taus_s = t.taus();
  r.adev = t.column("adev"), r.ci_lo = t.column("ci_lo"), r.ci_hi = t.column("ci_hi"), r.edf = t.column("edf");
  r.alpha = t.column("alpha"), r.n_windows = t.column("n_windows");
  r.totdev = t.column("totdev"), r.totdev_ci_lo = t.column("totdev_ci_lo"), r.totdev_ci_hi = t.column("totdev_ci_hi");
  r.readings = x.ndim() == 1 ? readings[0] : py::object(readings);
  r.mdev = mdev ? py::cast(deviation_of(tm)) : py::none();
  r.hdev = hdev ? py::cast(deviation_of(th)) : py::none();
  return r;
}

}  // namespace

void register_allan(py::module_& m) {
  py::class_<Reading>(m, "Reading", "One IEEE 952 reading: a line of fixed slope fitted on the log-log Allan curve")
      .def_readonly("value", &Reading::value, "the coefficient, in the unit its name in Readings gives")
      .def_readonly("tau_lo_s", &Reading::tau_lo_s)
      .def_readonly("tau_hi_s", &Reading::tau_hi_s)
      .def_readonly("points", &Reading::points)
      .def_readonly("rel_uncertainty_1sigma", &Reading::rel_uncertainty_1sigma)
      .def_readonly("upper_bound", &Reading::upper_bound, "the value bounds the term from above; it was not seen")
      .def_readonly("from_total_deviation", &Reading::from_total_deviation)
      .def("__repr__", [](const Reading& r) { return fmt::format("Reading(value={:g}, tau {:g}..{:g} s)", r.value, r.tau_lo_s, r.tau_hi_s); });
  py::class_<Readings>(m, "Readings", "IEEE Std 952-1997 Annex C noise terms of one channel; None where not read")
      .def_readonly("arw_deg_per_sqrt_h", &Readings::arw_deg_per_sqrt_h)
      .def_readonly("bias_instability_deg_per_h", &Readings::bias_instability_deg_per_h)
      .def_readonly("rrw_deg_per_h_per_sqrt_h", &Readings::rrw_deg_per_h_per_sqrt_h)
      .def_readonly("quantization_deg", &Readings::quantization_deg)
      .def_readonly("bias_instability_tau_s", &Readings::bias_instability_tau_s)
      .def_readonly("bias_instability_note", &Readings::bias_instability_note);
  py::class_<Deviation>(m, "Deviation", "A modified Allan or Hadamard deviation on its own taus (deg/s)")
      .def_readonly("taus_s", &Deviation::taus_s)
      .def_readonly("dev", &Deviation::dev)
      .def_readonly("ci_lo", &Deviation::ci_lo)
      .def_readonly("ci_hi", &Deviation::ci_hi)
      .def_readonly("edf", &Deviation::edf);
  py::class_<AllanResult>(m, "AllanResult",
                          "Overlapping Allan deviation per tau (deg/s), with Greenhall's EDF intervals; arrays are (T,) for one channel "
                          "and (T, C) for C channels, NaN where a channel has no value")
      .def_readonly("tau0_s", &AllanResult::tau0_s)
      .def_readonly("confidence", &AllanResult::confidence, "two-sided coverage of [ci_lo, ci_hi]")
      .def_readonly("taus_s", &AllanResult::taus_s)
      .def_readonly("adev", &AllanResult::adev)
      .def_readonly("ci_lo", &AllanResult::ci_lo)
      .def_readonly("ci_hi", &AllanResult::ci_hi)
      .def_readonly("edf", &AllanResult::edf)
      .def_readonly("alpha", &AllanResult::alpha, "power-law exponent of the rate noise the EDF assumes")
      .def_readonly("n_windows", &AllanResult::n_windows)
      .def_readonly("totdev", &AllanResult::totdev, "total deviation where the ADEV has few windows (NaN elsewhere)")
      .def_readonly("totdev_ci_lo", &AllanResult::totdev_ci_lo)
      .def_readonly("totdev_ci_hi", &AllanResult::totdev_ci_hi)
      .def_readonly("readings", &AllanResult::readings, "Readings, or a list of them for several channels")
      .def_readonly("mdev", &AllanResult::mdev)
      .def_readonly("hdev", &AllanResult::hdev);
  m.def("allan", &allan, py::arg("x"), py::arg("rate_hz") = py::none(), py::arg("taus") = py::str("octave"), py::arg("mdev") = false,
        py::arg("hdev") = false, py::kw_only(), py::arg("tau0_s") = py::none(),
        "Overlapping Allan deviation of a rate series in deg/s sampled at rate_hz (or every tau0_s), 1-D or one channel per "
        "column of a 2-D array (NaN: a missing sample), on 'octave', 'dense' or 'all' taus or given ones (s, whole multiples "
        "of the period), with the modified Allan (mdev) and Hadamard (hdev) deviations when asked; as `gyrofuse allan` computes them (NIST SP 1065, IEEE Std 952-1997 Annex C).");
}

}  // namespace gyrofuse::python
