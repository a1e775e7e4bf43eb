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
/// of the adaptive smoother, with a running window sum, a block of d2 (and its window's edges)
/// read at a time. Returns the steps whose q exceeds busy_above.
std::size_t reweight(const StepReader<float>& d2, std::size_t half, double floor, StepTape<float>& q, double busy_above) {
  const std::size_t n = d2.size();
  std::vector<float> in(kSmootherBlock + 2 * half + 1), out(kSmootherBlock);
  double sum = 0.0;  // of d2 over [k - half, k + half] within [0, n)
  d2.read(0, std::span<float>(in.data(), std::min(n, half)));
  for (std::size_t j = 0; j < std::min(n, half); ++j) sum += in[j];
  std::size_t busy = 0;
  for (std::size_t first = 0; first < n; first += kSmootherBlock) {
    const std::size_t count = std::min(kSmootherBlock, n - first);
    const std::size_t lo = first > half ? first - half - 1 : 0, hi = std::min(n, first + count + half);
    d2.read(lo, std::span<float>(in.data(), hi - lo));
    for (std::size_t k = first; k < first + count; ++k) {
      if (k + half < n) sum += in[k + half - lo];
      if (k > half) sum -= in[k - half - 1 - lo];
      const std::size_t window = std::min(n, k + half + 1) - (k > half ? k - half : 0);
      const double mean = std::max(0.0, sum) / static_cast<double>(window);
      const float v = static_cast<float>(std::max({static_cast<double>(in[k - lo]), mean, floor}));
      busy += v > busy_above ? 1 : 0;
      out[k - first] = v;
    }
    q.write(first, std::span<const float>(out.data(), count));
  }
  return busy;
}

template <std::size_t L>
using LaneTapes = std::array<std::unique_ptr<StepTape<float>>, L>;

/// One smoothing pass of every lane that keeps only d2_k = (a_k - a_{k-1})^2 / dt.
template <typename System, std::size_t L>
void acceleration_changes(const std::array<SmootherLane<System>, L>& lanes, LaneTapes<L>& d2) {
  const std::size_t n = lanes[0].z_dps->size();
  std::array<double, L> after;  // each lane's smoothed acceleration at the step after the block
  after.fill(kNan);
  std::vector<float> changes(kSmootherBlock);
  const LaneBlockFn keep_changes = [&](std::size_t l, std::size_t first, std::span<const SmoothedRate> block) {
    const double dt = lanes[l].system.dt_s;
    const std::size_t last = first + block.size() - 1;
    if (last + 1 < n) {
      const double da = after[l] - block.back().accel_dps_per_s;
      const float change = static_cast<float>(da * da / dt);
      d2[l]->write(last + 1, std::span<const float>(&change, 1));
    }
    for (std::size_t j = 1; j < block.size(); ++j) {
      const double da = block[j].accel_dps_per_s - block[j - 1].accel_dps_per_s;
      changes[j - 1] = static_cast<float>(da * da / dt);
    }
    d2[l]->write(first + 1, std::span<const float>(changes.data(), block.size() - 1));
    after[l] = block.front().accel_dps_per_s;
  };
  smooth_lanes(lanes, keep_changes, kSmootherBlock, SmoothedOutputs::kMeanOnly);
  constexpr float kNone = 0.0f;
  if (n > 0)
    for (auto& tape : d2) tape->write(0, std::span<const float>(&kNone, 1));
}

void fill(StepTape<float>& tape, float value) {
  const std::vector<float> block(kSmootherBlock, value);
  for (std::size_t first = 0; first < tape.size(); first += block.size())
    tape.write(first, std::span<const float>(block.data(), std::min(block.size(), tape.size() - first)));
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

std::vector<double> BlueBuilder::take_steps() {
  std::vector<double> steps;
  steps.swap(out_.z_dps);
  taken_ += steps.size();
  return steps;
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

/// One axis ready for a lane: its system and measurement, the noise level the floor scales
/// with, and its BLUE with the common bias's prior mean to take out.
template <typename System>
struct GroundAxis {
  std::size_t axis = 0;
  System system;
  RateMeasurement measurement;
  double long_run_var_dps2 = 0.0;
  const StepReader<double>* z_dps = nullptr;
  double z_offset_dps = 0.0;
  GroundOptions options;
};

/// The ML fit of one lane's jerk PSD (or the given one) and the adaptive smoother's floor.
template <typename System>
GroundFit fixed_fit(const GroundAxis<System>& a) {
  GroundFit fit;
  if (a.options.jerk_psd_deg2_per_s5) fit.single.value = *a.options.jerk_psd_deg2_per_s5;
  else fit.single = fit_process_noise(a.system, a.measurement, *a.z_dps, a.z_offset_dps, kJerkPsdLo, kJerkPsdHi);
  fit.floor_deg2_per_s5 = a.long_run_var_dps2 * a.system.dt_s * std::pow(2.0 * std::numbers::pi / a.options.longest_smoothing_s, 4);
  return fit;
}

/// The reweighting passes of the adaptive smoother: each lane's per-step noise into q.
template <typename System, std::size_t L>
void adapt_noise(std::span<const GroundAxis<System>> axes, std::array<SmootherLane<System>, L>& lanes, std::array<GroundFit, L>& fits,
                 LaneTapes<L>& q, const FloatTapes& tapes) {
  const std::size_t n = lanes[0].z_dps->size();
  LaneTapes<L> d2;
  std::array<std::size_t, L> busy{};
  for (std::size_t l = 0; l < L; ++l) {
    const float start = static_cast<float>(std::max(fits[l].single.value, fits[l].floor_deg2_per_s5));
    q[l] = tapes(n);
    d2[l] = tapes(n);
    fill(*q[l], start);
    busy[l] = start > 100.0 * fits[l].floor_deg2_per_s5 ? n : 0;
    lanes[l].per_step = q[l].get();
  }
  for (int it = 0; it < axes[0].options.iterations; ++it) {
    acceleration_changes(lanes, d2);
    for (std::size_t l = 0; l < L; ++l) {
      const auto half = static_cast<std::size_t>(std::lround(axes[l].options.window_s / axes[l].system.dt_s));
      busy[l] = reweight(*d2[l], half, fits[l].floor_deg2_per_s5, *q[l], 100.0 * fits[l].floor_deg2_per_s5);
    }
  }
  for (std::size_t l = 0; l < L; ++l) fits[l].manoeuvre_fraction = n ? static_cast<double>(busy[l]) / static_cast<double>(n) : 0.0;
}

/// The fit, the reweighting passes and the final smoothing pass of L axes in lockstep.
template <typename System, std::size_t L>
void smooth_group(std::span<const GroundAxis<System>> axes, GroundMethod method, const LaneBlockFn& visit, const FloatTapes& tapes,
                  std::vector<GroundFit>& fits) {
  std::array<SmootherLane<System>, L> lanes;
  std::array<GroundFit, L> fit;
  for (std::size_t l = 0; l < L; ++l) {
    const GroundAxis<System>& a = axes[l];
    fit[l] = fixed_fit(a);
    lanes[l] = SmootherLane<System>{a.system, a.measurement, fit[l].single.value, nullptr, a.z_dps, a.z_offset_dps};
  }
  LaneTapes<L> q;
  if (method == GroundMethod::kSmoother) adapt_noise(axes, lanes, fit, q, tapes);
  smooth_lanes(lanes, [&](std::size_t l, std::size_t first, std::span<const SmoothedRate> block) { visit(axes[l].axis, first, block); });
  for (std::size_t l = 0; l < L; ++l) fits[axes[l].axis] = fit[l];
}

/// Axes of one system, in lanes of up to three.
template <typename System>
void smooth_groups(std::span<const GroundAxis<System>> axes, GroundMethod method, const LaneBlockFn& visit, const FloatTapes& tapes,
                   std::vector<GroundFit>& fits) {
  for (std::size_t first = 0; first < axes.size(); first += 3) {
    const std::span<const GroundAxis<System>> group = axes.subspan(first, std::min<std::size_t>(3, axes.size() - first));
    if (group.size() == 3) smooth_group<System, 3>(group, method, visit, tapes, fits);
    else if (group.size() == 2) smooth_group<System, 2>(group, method, visit, tapes, fits);
    else smooth_group<System, 1>(group, method, visit, tapes, fits);
  }
}

void check_ground_options(const GroundOptions& o, const GroundOptions& first) {
  if (o.iterations < 0 || !(o.window_s >= 0.0) || !(o.longest_smoothing_s > 0.0) ||
      (o.jerk_psd_deg2_per_s5 && !(*o.jerk_psd_deg2_per_s5 > 0.0 && std::isfinite(*o.jerk_psd_deg2_per_s5))))
    throw_bad_input("smoother: iterations >= 0, window_s >= 0, longest_smoothing_s > 0 and a finite jerk PSD > 0 are needed");
  if (o.iterations != first.iterations) throw_bad_input("smoother: the axes smoothed together need the same iterations");
}

}  // namespace

std::vector<GroundFit> smooth_axes_blocks(std::span<const ArrayModel> models, GroundMethod method, std::span<const BlueAxis> blue,
                                          const LaneBlockFn& visit, std::span<const GroundOptions> options, const FloatTapes& tapes) {
  if (blue.size() != models.size() || options.size() != models.size()) throw_bad_input("smoother: one model, BLUE and options per axis");
  std::vector<GroundAxis<JerkRateSystem>> white;
  std::vector<GroundAxis<ColouredJerkRateSystem>> coloured;
  for (std::size_t a = 0; a < models.size(); ++a) {
    const ArrayModel& model = models[a];
    check_ground_options(options[a], options[0]);
    const CommonBias bias(model);
    // The common bias's prior mean is taken out of z, so the state starts at 0. Known to 1e-6
    // deg/s at least: that keeps the predicted covariance positive definite when the model
    // gives the biases neither a prior nor a drift.
    const CommonBiasPrior prior = common_bias_prior(model, blue[a].gyro_mean_dps);
    const double p0_bias = std::max(prior.var_dps2, 1e-12), p0_accel = JerkRateSystem{}.p0_accel_dps2_per_s2;
    if (!model.coloured()) {
      const double var = blue_var_dps2(model);
      white.push_back({a, JerkRateSystem{model.dt_s, model.p0_rate_dps2, p0_accel, p0_bias, bias.q_dps2}, RateMeasurement{var}, var,
                       blue[a].z_dps, prior.mean_dps, options[a]});
      continue;
    }
    const BlueNoise noise(model);
    coloured.push_back({a,
                        ColouredJerkRateSystem{model.dt_s, model.p0_rate_dps2, p0_accel, p0_bias, bias.q_dps2, noise.ar_coeff,
                                               noise.ar_var_dps2},
                        RateMeasurement{noise.white_var_dps2}, noise.long_run_var_dps2, blue[a].z_dps, prior.mean_dps, options[a]});
  }
  std::vector<GroundFit> fits(models.size());
  smooth_groups<JerkRateSystem>(white, method, visit, tapes, fits);
  smooth_groups<ColouredJerkRateSystem>(coloured, method, visit, tapes, fits);
  return fits;
}

GroundFit smooth_axis_blocks(const ArrayModel& model, GroundMethod method, const BlueSeries& blue, const SmoothedBlockFn& visit,
                             const GroundOptions& options) {
  const SpanReader<double> z(blue.z_dps);
  const BlueAxis axis{&z, blue.gyro_mean_dps};
  return smooth_axes_blocks(std::span<const ArrayModel>(&model, 1), method, std::span<const BlueAxis>(&axis, 1),
                            [&](std::size_t, std::size_t first, std::span<const SmoothedRate> block) { visit(first, block); },
                            std::span<const GroundOptions>(&options, 1))
      .front();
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

ProcessNoiseFit fit_rate_walk(const ArrayModel& model, const StepReader<double>& z_dps) {
  const ArRateSystem system{model.dt_s, model.rate_ar_coeff, model.p0_rate_dps2};
  return fit_process_noise(system, RateMeasurement{blue_var_dps2(model)}, z_dps, 0.0, kRateWalkLo, kRateWalkHi);
}

}  // namespace gyrofuse::core
