#include "gyrofuse/formats/kalibr.hpp"

#include <fmt/format.h>

#include "gyrofuse/core/fusion.hpp"
#include "gyrofuse/core/model.hpp"
#include "gyrofuse/base/atomic_file.hpp"
#include "gyrofuse/base/error.hpp"

namespace gyrofuse::formats {

namespace {

constexpr const char* kAxisNames = "xyz";

/// K of an axis when its +1/2 slope was seen, else nullptr.
const core::SlopeReading* seen_rrw(const core::NoiseReadings& r) {
  return r.rrw_deg_per_h_per_sqrt_h && !r.rrw_deg_per_h_per_sqrt_h->upper_bound ? &*r.rrw_deg_per_h_per_sqrt_h : nullptr;
}

std::string percent(double rel) { return std::isfinite(rel) ? fmt::format("+-{:.1f} %", 100.0 * rel) : "uncertainty unknown"; }

std::string axis_comment(const KalibrGyro& g, int a) {
  const core::NoiseReadings& r = g.axes[static_cast<std::size_t>(a)];
  std::string n = r.arw_deg_per_sqrt_h
                      ? fmt::format("N {:.6g} deg/sqrt(h) ({})", r.arw_deg_per_sqrt_h->value, percent(r.arw_deg_per_sqrt_h->rel_uncertainty))
                      : std::string("N not read");
  const core::SlopeReading* k = seen_rrw(r);
  std::string kk = k ? fmt::format("K {:.6g} deg/h/sqrt(h) ({})", k->value, percent(k->rel_uncertainty))
                     : fmt::format("K not seen (no +1/2 slope); the model's bias random walk {:.6g} deg/h/sqrt(h)",
                                   g.model_rrw_deg_per_h_per_sqrt_h[static_cast<std::size_t>(a)]);
  return fmt::format("#   {}: {}, {}\n", kAxisNames[a], n, kk);
}

/// A per-step random-walk variance (dps^2) as K, deg/h/sqrt(h).
double rrw_of_step_variance(double q_dps2, double dt_s) { return std::sqrt(q_dps2 / dt_s) * 216000.0; }

}  // namespace

KalibrSet kalibr_set(const core::BoardModel& model, const std::array<core::NoiseReadings, 3>& fused,
                     const std::vector<std::array<core::NoiseReadings, 3>>& gyros) {
  KalibrSet set{{"the fused output (BLUE of " + std::to_string(gyros.size()) + " gyros)", fused, {}}, {}};
  for (std::size_t i = 0; i < gyros.size(); ++i) set.gyros.push_back({"gyro " + std::to_string(i + 1), gyros[i], {}});
  for (std::size_t a = 0; a < 3; ++a) {
    const core::ArrayModel& m = model.axis[a];
    const Eigen::VectorXd w = core::FuserFactory(m, core::FuserOptions{core::Method::kBlue, false}).blue_weights();
    set.fused.model_rrw_deg_per_h_per_sqrt_h[a] = rrw_of_step_variance(w.dot(core::bias_increment_covariance(m) * w), m.dt_s);
    for (std::size_t i = 0; i < set.gyros.size() && i < m.q_bias_dps2.size(); ++i)
      set.gyros[i].model_rrw_deg_per_h_per_sqrt_h[a] = rrw_of_step_variance(m.q_bias_dps2[i], m.dt_s);
  }
  return set;
}

KalibrSet kalibr_set(const core::IdentifiedModel& id) {
  std::array<core::NoiseReadings, 3> fused;
  for (std::size_t a = 0; a < 3; ++a) fused[a] = id.fused[a].readings;
  std::vector<std::array<core::NoiseReadings, 3>> gyros(static_cast<std::size_t>(id.model.gyro_count()));
  for (const core::ChannelNoise& ch : id.channels) gyros[static_cast<std::size_t>(ch.gyro)][static_cast<std::size_t>(ch.axis)] = ch.readings;
  // A one-axis input identifies x only, and x serves every axis (as in the model).
  if (id.channels.size() == gyros.size())
    for (auto& g : gyros) g[1] = g[2] = g[0];
  return kalibr_set(id.model, fused, gyros);
}

KalibrDensities kalibr_densities(const KalibrGyro& g) {
  KalibrDensities d;
  bool any_k = false;
  for (int a = 0; a < 3; ++a)
    any_k = any_k || seen_rrw(g.axes[static_cast<std::size_t>(a)]) != nullptr;
  d.random_walk_from_model = !any_k;
  for (int a = 0; a < 3; ++a) {
    const core::NoiseReadings& r = g.axes[static_cast<std::size_t>(a)];
    if (r.arw_deg_per_sqrt_h) {
      const double n = core::arw_rad_per_s_per_sqrt_hz(r.arw_deg_per_sqrt_h->value);
      if (!(n <= d.noise_density_rad_s_sqrt_hz)) {
        d.noise_density_rad_s_sqrt_hz = n;
        d.noise_density_rel_1sigma = r.arw_deg_per_sqrt_h->rel_uncertainty;
        d.noise_density_axis = a;
      }
    }
    const core::SlopeReading* k = seen_rrw(r);
    const double k_value = any_k ? (k ? k->value : NAN) : g.model_rrw_deg_per_h_per_sqrt_h[static_cast<std::size_t>(a)];
    const double rw = core::rrw_rad_per_s2_per_sqrt_hz(k_value);
    if (std::isfinite(rw) && !(rw <= d.random_walk_rad_s2_sqrt_hz)) {
      d.random_walk_rad_s2_sqrt_hz = rw;
      d.random_walk_rel_1sigma = k && any_k ? k->rel_uncertainty : NAN;
      d.random_walk_axis = a;
    }
  }
  if (!std::isfinite(d.noise_density_rad_s_sqrt_hz))
    throw_bad_input(fmt::format("Kalibr imu.yaml of {}: no axis has an angle random walk reading (too few samples at tau = 1 s)", g.name));
  return d;
}

std::string kalibr_imu_yaml(const KalibrGyro& g, double update_rate_hz, const std::string& source) {
  const KalibrDensities d = kalibr_densities(g);
  std::string y = fmt::format(
      "# Kalibr IMU noise model of {}, written by gyrofuse from {}.\n"
      "# Kalibr defines both gyroscope values as continuous-time densities:\n"
      "#   gyroscope_noise_density = N [deg/sqrt(h)] * (pi/180) / 60        rad/s/sqrt(Hz)\n"
      "#   gyroscope_random_walk   = K [deg/h/sqrt(h)] * (pi/180) / 216000  rad/s^2/sqrt(Hz)\n"
      "# with N read on the Allan deviation's -1/2 line at tau = 1 s and K on its +1/2 line at\n"
      "# tau = 3 s (IEEE Std 952-1997 Annex C). Discrete-time values at update_rate f:\n"
      "#   sigma_g_d = gyroscope_noise_density * sqrt(f), sigma_bg_d = gyroscope_random_walk / sqrt(f).\n"
      "# Kalibr takes one value for all axes: the largest axis is written. Per axis, 1 sigma:\n",
      g.name, source);
  for (int a = 0; a < 3; ++a) y += axis_comment(g, a);
  y += "# The values are as identified, not inflated: if you inflate them for unmodelled errors, note the factor.\n";
  if (d.random_walk_from_model)
    y += "# No axis showed the +1/2 slope of K (a capture of hours shows it): gyroscope_random_walk is the\n"
         "# fusion model's bias random walk, matched to the flicker floor, an upper bound of K.\n";
  y += "#\n# A gyroscope array has no accelerometer: take these two from the IMU's own identification\n"
       "# before running Kalibr (it stops while they are missing).\n"
       "# accelerometer_noise_density: <m/s^2/sqrt(Hz)>\n# accelerometer_random_walk: <m/s^3/sqrt(Hz)>\n";
  y += fmt::format("gyroscope_noise_density: {:.6e}   # rad/s/sqrt(Hz), axis {} ({})\n", d.noise_density_rad_s_sqrt_hz,
                   kAxisNames[d.noise_density_axis], percent(d.noise_density_rel_1sigma));
  y += fmt::format("gyroscope_random_walk: {:.6e}     # rad/s^2/sqrt(Hz), axis {}{}\n", d.random_walk_rad_s2_sqrt_hz,
                   kAxisNames[d.random_walk_axis], d.random_walk_from_model ? ", from the model" : " (" + percent(d.random_walk_rel_1sigma) + ")");
  y += "rostopic: /imu0   # placeholder: the topic your bag publishes this IMU on\n";
  return y + fmt::format("update_rate: {:.6g}   # Hz\n", update_rate_hz);
}

std::vector<std::filesystem::path> write_kalibr_imus(const std::filesystem::path& path, const KalibrGyro& fused,
                                                     const std::vector<KalibrGyro>& gyros, double update_rate_hz,
                                                     const std::string& source) {
  std::vector<std::filesystem::path> files{path};
  write_file_atomically(path, kalibr_imu_yaml(fused, update_rate_hz, source));
  for (std::size_t i = 0; i < gyros.size(); ++i) {
    std::filesystem::path p = path;
    p.replace_filename(fmt::format("{}_gyro{}{}", path.stem().string(), i + 1, path.extension().string()));
    write_file_atomically(p, kalibr_imu_yaml(gyros[i], update_rate_hz, source));
    files.push_back(p);
  }
  return files;
}

}  // namespace gyrofuse::formats
