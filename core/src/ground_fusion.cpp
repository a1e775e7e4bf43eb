// The ground reference over one axis of an array: the BLUE series, the fitted jerk model and
// the adaptive process noise (docs/fusion.md, "The ground reference").
#include <Eigen/Cholesky>
#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>

#include "gyrofuse/core/fusion.hpp"
#include "gyrofuse/core/smoother.hpp"
#include "gyrofuse/base/error.hpp"

namespace gyrofuse::core {

namespace {

constexpr double kNan = std::numeric_limits<double>::quiet_NaN();
// Search ranges of the ML fits, wide enough for any gyro of this class: a jerk PSD from a board
// at rest to a shaker (deg^2/s^5), and a rate random walk per step (deg^2/s^2).
constexpr double kJerkPsdLo = 1e-16, kJerkPsdHi = 1e10;
constexpr double kRateWalkLo = 1e-16, kRateWalkHi = 1e4;

double blue_var_dps2(const ArrayModel& model) {
  const double s = blue_sigma_dps(model);
  return s * s;
}

/// The BLUE's noise w^T v + w^T c as the smoother models it: the white part as the measurement
/// noise and w^T c as one AR(1) state. With unequal phi_i the sum of AR(1)s is not one; phi is
/// chosen so that the state's long-run variance, s^2 (1 + phi) / (1 - phi), equals the sum's,
/// sum_ij w_i w_j C_ij (1 - phi_i phi_j) / ((1 - phi_i)(1 - phi_j)): the level averages see.
struct BlueNoise {
  double white_var_dps2 = 0.0;
  double ar_var_dps2 = 0.0;
  double ar_coeff = 0.0;
  double long_run_var_dps2 = 0.0;  ///< per step, of the whole noise
  explicit BlueNoise(const ArrayModel& m) {
    const Eigen::VectorXd w = FuserFactory(m, {Method::kBlue, false}).blue_weights();
    white_var_dps2 = w.dot(white_noise_covariance(m) * w);
    long_run_var_dps2 = white_var_dps2;
    if (!m.coloured()) return;
    const Eigen::MatrixXd c = coloured_noise_covariance(m);
    ar_var_dps2 = w.dot(c * w);
    double long_run = 0.0;
    for (Eigen::Index i = 0; i < w.size(); ++i)
      for (Eigen::Index j = 0; j < w.size(); ++j) {
        const double pi = m.ar_coeff[static_cast<std::size_t>(i)], pj = m.ar_coeff[static_cast<std::size_t>(j)];
        long_run += w[i] * w[j] * c(i, j) * (1.0 - pi * pj) / ((1.0 - pi) * (1.0 - pj));
      }
    ar_coeff = ar_var_dps2 > 0.0 ? std::clamp((long_run - ar_var_dps2) / (long_run + ar_var_dps2), -0.999999, 0.999999) : 0.0;
    long_run_var_dps2 += long_run;
  }
};

/// The random walk of the BLUE's common bias w^T b per step, w^T Q_b w.
struct CommonBias {
  double q_dps2 = 0.0;
  explicit CommonBias(const ArrayModel& m) {
    const Eigen::VectorXd w = FuserFactory(m, {Method::kBlue, false}).blue_weights();
    q_dps2 = w.dot(bias_increment_covariance(m) * w);
  }
};

/// q_k = max(d2_k, mean of d2 over k +- half, floor), d2_k = da_k^2 / dt: the reweighting step
/// of the adaptive smoother, with a running window sum.
void reweight(std::span<const float> d2, std::size_t half, double floor, std::span<float> q) {
  const std::size_t n = d2.size();
  double sum = 0.0;
  for (std::size_t j = 0; j < std::min(n, half); ++j) sum += d2[j];
  for (std::size_t k = 0; k < n; ++k) {
    if (k + half < n) sum += d2[k + half];
    if (k > half) sum -= d2[k - half - 1];
    const std::size_t lo = k > half ? k - half : 0, hi = std::min(n, k + half + 1);
    const double mean = std::max(0.0, sum) / static_cast<double>(hi - lo);
    q[k] = static_cast<float>(std::max({static_cast<double>(d2[k]), mean, floor}));
  }
}

/// One smoothing pass that keeps only d2_k = (a_k - a_{k-1})^2 / dt.
template <typename System>
void acceleration_changes(const System& system, RateMeasurement m, std::span<const float> q, std::span<const double> z,
                          std::span<float> d2) {
  double after = kNan;  // the smoothed acceleration at the step after the block
  const SmoothedBlockFn keep_changes = [&](std::size_t first, std::span<const SmoothedRate> block) {
    const std::size_t last = first + block.size() - 1;
    if (last + 1 < z.size()) {
      const double da = after - block.back().accel_dps_per_s;
      d2[last + 1] = static_cast<float>(da * da / system.dt_s);
    }
    for (std::size_t j = 1; j < block.size(); ++j) {
      const double da = block[j].accel_dps_per_s - block[j - 1].accel_dps_per_s;
      d2[first + j] = static_cast<float>(da * da / system.dt_s);
    }
    after = block.front().accel_dps_per_s;
  };
  smooth_rate(system, m, ProcessNoise{0.0, q}, z, keep_changes, kSmootherBlock, SmoothedOutputs::kMeanOnly);
  if (!d2.empty()) d2[0] = 0.0f;
}

}  // namespace

BlueBuilder::BlueBuilder(const ArrayModel& model)
    : w_(FuserFactory(model, {Method::kBlue, false}).blue_weights()),
      out_{{}, std::vector<double>(static_cast<std::size_t>(model.gyro_count()), 0.0)} {}

void BlueBuilder::add(std::span<const double> y_dps) {
  const Eigen::Map<const Eigen::VectorXd> y(y_dps.data(), w_.size());
  const double z = w_.dot(y);
  if (!std::isfinite(z)) return gap();
  out_.z_dps.push_back(z);
  for (Eigen::Index i = 0; i < y.size(); ++i) out_.gyro_mean_dps[static_cast<std::size_t>(i)] += y[i];
  ++used_;
}

BlueSeries BlueBuilder::finish() && {
  for (double& m : out_.gyro_mean_dps) m = used_ ? m / static_cast<double>(used_) : 0.0;
  return std::move(out_);
}

BlueSeries blue_series(const ArrayModel& model, std::span<const double> samples_dps) {
  const std::size_t n = static_cast<std::size_t>(model.gyro_count());
  BlueBuilder blue(model);
  for (std::size_t k = 0; k < samples_dps.size() / n; ++k) blue.add(samples_dps.subspan(k * n, n));
  return std::move(blue).finish();
}

CommonBiasPrior common_bias_prior(const ArrayModel& model, std::span<const double> gyro_mean_dps) {
  const Eigen::Index n = model.gyro_count();
  const Eigen::VectorXd w = FuserFactory(model, {Method::kBlue, false}).blue_weights();
  const Eigen::MatrixXd p0 = Eigen::Map<const Eigen::VectorXd>(model.p0_bias_dps2.data(), n).asDiagonal();
  CommonBiasPrior prior{0.0, w.dot(p0 * w)};
  if (n < 2 || static_cast<Eigen::Index>(gyro_mean_dps.size()) != n) return prior;
  Eigen::MatrixXd d = Eigen::MatrixXd::Zero(n - 1, n);
  for (Eigen::Index i = 0; i + 1 < n; ++i) d(i, i) = 1.0, d(i, i + 1) = -1.0;
  const Eigen::LDLT<Eigen::MatrixXd> ldlt(d * p0 * d.transpose());
  if (ldlt.info() != Eigen::Success || !(ldlt.vectorD().minCoeff() > 0.0)) return prior;
  const Eigen::VectorXd gain = ldlt.solve(d * p0 * w);  // (D P0 D^T)^-1 D P0 w
  prior.mean_dps = gain.dot(d * Eigen::Map<const Eigen::VectorXd>(gyro_mean_dps.data(), n));
  prior.var_dps2 = std::max(0.0, prior.var_dps2 - gain.dot(d * p0 * w));
  return prior;
}

namespace {

/// The fit, the reweighting passes and the final smoothing pass of smooth_axis_blocks.
template <typename System>
GroundFit smooth_ground(const System& system, RateMeasurement measurement, double long_run_var_dps2, GroundMethod method,
                        std::span<const double> z_dps, const SmoothedBlockFn& visit, const GroundOptions& options) {
  GroundFit fit;
  if (options.jerk_psd_deg2_per_s5) fit.single.value = *options.jerk_psd_deg2_per_s5;
  else fit.single = fit_process_noise(system, measurement, z_dps, kJerkPsdLo, kJerkPsdHi);
  fit.floor_deg2_per_s5 = long_run_var_dps2 * system.dt_s * std::pow(2.0 * std::numbers::pi / options.longest_smoothing_s, 4);
  std::vector<float> q;
  if (method == GroundMethod::kSmoother) {
    q.assign(z_dps.size(), static_cast<float>(std::max(fit.single.value, fit.floor_deg2_per_s5)));
    std::vector<float> d2(z_dps.size());
    const auto half = static_cast<std::size_t>(std::lround(options.window_s / system.dt_s));
    for (int it = 0; it < options.iterations; ++it) {
      acceleration_changes(system, measurement, q, z_dps, d2);
      reweight(d2, half, fit.floor_deg2_per_s5, q);
    }
    const auto busy = std::count_if(q.begin(), q.end(), [&](float v) { return v > 100.0 * fit.floor_deg2_per_s5; });
    fit.manoeuvre_fraction = q.empty() ? 0.0 : static_cast<double>(busy) / static_cast<double>(q.size());
  }
  smooth_rate(system, measurement, ProcessNoise{fit.single.value, q}, z_dps, visit);
  return fit;
}

}  // namespace

GroundFit smooth_axis_blocks(const ArrayModel& model, GroundMethod method, const BlueSeries& blue, const SmoothedBlockFn& visit,
                             const GroundOptions& options) {
  if (options.iterations < 0 || !(options.window_s >= 0.0) || !(options.longest_smoothing_s > 0.0) ||
      (options.jerk_psd_deg2_per_s5 && !(*options.jerk_psd_deg2_per_s5 > 0.0 && std::isfinite(*options.jerk_psd_deg2_per_s5))))
    throw_bad_input("smoother: iterations >= 0, window_s >= 0, longest_smoothing_s > 0 and a finite jerk PSD > 0 are needed");
  const CommonBias bias(model);
  const CommonBiasPrior prior = common_bias_prior(model, blue.gyro_mean_dps);
  // The common bias's prior mean is taken out of z, so the state starts at 0. Known to 1e-6 deg/s
  // at least: that keeps the predicted covariance positive definite when the model gives the
  // biases neither a prior nor a drift.
  std::vector<double> z(blue.z_dps);
  for (double& v : z) v -= prior.mean_dps;
  const double p0_bias = std::max(prior.var_dps2, 1e-12), p0_accel = JerkRateSystem{}.p0_accel_dps2_per_s2;
  if (!model.coloured()) {
    const JerkRateSystem system{model.dt_s, model.p0_rate_dps2, p0_accel, p0_bias, bias.q_dps2};
    const double var = blue_var_dps2(model);
    return smooth_ground(system, RateMeasurement{var}, var, method, z, visit, options);
  }
  const BlueNoise noise(model);
  const ColouredJerkRateSystem system{model.dt_s, model.p0_rate_dps2, p0_accel, p0_bias, bias.q_dps2, noise.ar_coeff,
                                      noise.ar_var_dps2};
  return smooth_ground(system, RateMeasurement{noise.white_var_dps2}, noise.long_run_var_dps2, method, z, visit, options);
}

GroundSeries smooth_axis(const ArrayModel& model, GroundMethod method, const BlueSeries& blue, const GroundOptions& options) {
  GroundSeries out;
  out.rate_dps.resize(blue.z_dps.size());
  out.sigma_dps.resize(blue.z_dps.size());
  out.fit = smooth_axis_blocks(
      model, method, blue,
      [&](std::size_t first, std::span<const SmoothedRate> block) {
        for (std::size_t j = 0; j < block.size(); ++j) {
          out.rate_dps[first + j] = block[j].rate_dps;
          out.sigma_dps[first + j] = std::sqrt(block[j].var_dps2);
        }
      },
      options);
  return out;
}

ProcessNoiseFit fit_rate_walk(const ArrayModel& model, std::span<const double> z_dps) {
  const ArRateSystem system{model.dt_s, model.rate_ar_coeff, model.p0_rate_dps2};
  return fit_process_noise(system, RateMeasurement{blue_var_dps2(model)}, z_dps, kRateWalkLo, kRateWalkHi);
}

}  // namespace gyrofuse::core
