// The fixed-interval RTS smoother over checkpointed blocks, and the ML fit of a process noise
// (docs/fusion.md, "The ground reference").
#include "gyrofuse/core/smoother.hpp"

#include <algorithm>
#include <cmath>
#include <numbers>
#include <string>

#include "gyrofuse/base/error.hpp"

namespace gyrofuse::core {

template <bool Coloured>
typename BasicJerkRateSystem<Coloured>::Cov BasicJerkRateSystem<Coloured>::transition() const {
  Cov f = Cov::Identity();
  f(kRate, kAccel) = dt_s;
  if constexpr (Coloured) f(kColoured, kColoured) = ar_coeff;
  return f;
}

template <bool Coloured>
typename BasicJerkRateSystem<Coloured>::Cov BasicJerkRateSystem<Coloured>::noise(double jerk_psd_deg2_per_s5) const {
  Cov q = Cov::Zero();
  q(kRate, kRate) = jerk_psd_deg2_per_s5 * dt_s * dt_s * dt_s / 3.0;
  q(kRate, kAccel) = q(kAccel, kRate) = jerk_psd_deg2_per_s5 * dt_s * dt_s / 2.0;
  q(kAccel, kAccel) = jerk_psd_deg2_per_s5 * dt_s;
  q(kBias, kBias) = q_bias_dps2;
  if constexpr (Coloured) q(kColoured, kColoured) = (1.0 - ar_coeff * ar_coeff) * ar_var_dps2;
  return q;
}

template <bool Coloured>
typename BasicJerkRateSystem<Coloured>::Cov BasicJerkRateSystem<Coloured>::prior() const {
  Cov p = Cov::Zero();
  p(kRate, kRate) = p0_rate_dps2;
  p(kAccel, kAccel) = p0_accel_dps2_per_s2;
  p(kBias, kBias) = p0_bias_dps2;
  if constexpr (Coloured) p(kColoured, kColoured) = ar_var_dps2;
  return p;
}

template struct BasicJerkRateSystem<false>;
template struct BasicJerkRateSystem<true>;

namespace {

/// The forward Kalman filter of one system, one step at a time.
template <typename System>
class ForwardFilter {
 public:
  using State = typename System::State;
  using Cov = typename System::Cov;

  ForwardFilter(const System& system, RateMeasurement measurement, ProcessNoise noise)
      : system_(system), f_(system.transition()), r_(measurement.var_dps2), noise_(noise) {}

  /// Predicts into step k (k > 0) with q_k.
  void predict(std::size_t k, State& x, Cov& p) const { system_.predict(x, p, noise_.at(k)); }
  /// Updates with z (skipped when z is NaN): K = P h / S, S = h^T P h + r; P is downdated on
  /// its lower triangle and mirrored, so it stays exactly symmetric. Returns S (0 when skipped)
  /// and sets nu, for the likelihood.
  double update(double z, State& x, Cov& p, double& nu) const {
    if (!std::isfinite(z)) return 0.0;
    const State h = System::observation();
    const State ph = p * h;
    const double s = h.dot(ph) + r_;
    nu = z - h.dot(x);
    const State gain = ph / s;
    x += gain * nu;
    for (int c = 0; c < System::kStates; ++c)
      for (int r = c; r < System::kStates; ++r) p(c, r) = p(r, c) = p(r, c) - gain[r] * ph[c];
    return s;
  }
  double update(double z, State& x, Cov& p) const {
    double nu = 0.0;
    return update(z, x, p, nu);
  }
  [[nodiscard]] const System& system() const { return system_; }
  [[nodiscard]] const Cov& transition() const { return f_; }
  [[nodiscard]] double noise_at(std::size_t k) const { return noise_.at(k); }

 private:
  System system_;
  Cov f_;
  double r_;
  ProcessNoise noise_;
};

/// The filtered estimate after one step.
template <typename System>
struct Filtered {
  typename System::State x;
  typename System::Cov p;
};

/// M^-1 for a small symmetric M through its LDL^T factorisation, every pivot checked > 0, written
/// out for fixed sizes (Eigen's LLT::solve takes the blocked triangular path even for 3 x 3).
template <typename Cov>
Cov spd_inverse(const Cov& m, std::size_t step) {
  constexpr int n = Cov::RowsAtCompileTime;
  Cov l = Cov::Identity();
  Eigen::Matrix<double, n, 1> d;
  for (int j = 0; j < n; ++j) {
    double pivot = m(j, j);
    for (int k = 0; k < j; ++k) pivot -= l(j, k) * l(j, k) * d[k];
    if (!(pivot > 0.0))
      throw_bad_input("smoother: the predicted covariance at step " + std::to_string(step) + " is not positive definite");
    d[j] = pivot;
    for (int i = j + 1; i < n; ++i) {
      double v = m(i, j);
      for (int k = 0; k < j; ++k) v -= l(i, k) * l(j, k) * d[k];
      l(i, j) = v / pivot;
    }
  }
  Cov l_inv = Cov::Identity();  // unit lower triangular
  for (int i = 1; i < n; ++i)
    for (int j = 0; j < i; ++j) {
      double v = 0.0;
      for (int k = j; k < i; ++k) v -= l(i, k) * l_inv(k, j);
      l_inv(i, j) = v;
    }
  return l_inv.transpose() * d.cwiseInverse().asDiagonal() * l_inv;
}

/// One RTS step (Rauch, Tung & Striebel 1965): smoothed k from filtered k and smoothed k + 1,
///   M = F P F^T + Q,  G = P F^T M^-1,  x_s = x + G (x_s' - F x),  P_s = P + G (P_s' - M) G^T;
/// P_s is NaN for kMeanOnly (x_s does not need it).
template <typename System>
Filtered<System> rts_step(const ForwardFilter<System>& filter, std::size_t k, const Filtered<System>& filtered,
                          const Filtered<System>& next_smoothed, SmoothedOutputs outputs) {
  using Cov = typename System::Cov;
  Filtered<System> predicted = filtered;
  filter.system().predict(predicted.x, predicted.p, filter.noise_at(k + 1));
  const Cov gain = (filtered.p * filter.transition().transpose()) * spd_inverse(predicted.p, k + 1);
  Filtered<System> s;
  s.x = filtered.x + gain * (next_smoothed.x - predicted.x);
  if (outputs == SmoothedOutputs::kMeanOnly) {
    s.p.setConstant(std::numeric_limits<double>::quiet_NaN());
    return s;
  }
  const Cov correction = gain * (next_smoothed.p - predicted.p) * gain.transpose();
  s.p = filtered.p + 0.5 * (correction + correction.transpose());
  return s;
}

template <typename System>
SmoothedRate smoothed_rate(const Filtered<System>& s) {
  SmoothedRate out;
  out.rate_dps = s.x[System::kRate];
  out.var_dps2 = s.p(System::kRate, System::kRate);
  if constexpr (System::kStates > 1) out.accel_dps_per_s = s.x[JerkRateSystem::kAccel];
  return out;
}

/// Forward pass: the filtered estimate before every block's first step (after the step before).
template <typename System>
std::vector<Filtered<System>> checkpoints(const System& system, const ForwardFilter<System>& filter, std::span<const double> z,
                                          std::size_t block) {
  std::vector<Filtered<System>> out;
  Filtered<System> e{System::State::Zero(), system.prior()};
  for (std::size_t k = 0; k < z.size(); ++k) {
    if (k % block == 0) out.push_back(e);
    if (k > 0) filter.predict(k, e.x, e.p);
    (void)filter.update(z[k], e.x, e.p);
  }
  return out;
}

}  // namespace

template <typename System>
void smooth_rate(const System& system, RateMeasurement measurement, ProcessNoise noise, std::span<const double> z_dps,
                 const SmoothedBlockFn& visit, std::size_t block_steps, SmoothedOutputs outputs) {
  if (block_steps == 0) throw_bad_input("smoother: a block of 0 steps");
  const ForwardFilter<System> filter(system, measurement, noise);
  const std::vector<Filtered<System>> starts = checkpoints(system, filter, z_dps, block_steps);
  std::vector<Filtered<System>> block(block_steps);
  std::vector<SmoothedRate> out(block_steps);
  Filtered<System> next{System::State::Zero(), System::Cov::Zero()};  // the smoothed step after the block
  for (std::size_t b = starts.size(); b-- > 0;) {
    const std::size_t first = b * block_steps, count = std::min(block_steps, z_dps.size() - first);
    Filtered<System> e = starts[b];
    for (std::size_t j = 0; j < count; ++j) {
      if (first + j > 0) filter.predict(first + j, e.x, e.p);
      (void)filter.update(z_dps[first + j], e.x, e.p);
      block[j] = e;
    }
    for (std::size_t j = count; j-- > 0;) {
      const bool last = first + j + 1 == z_dps.size();
      next = last ? block[j] : rts_step(filter, first + j, block[j], next, outputs);
      out[j] = smoothed_rate(next);
    }
    visit(first, std::span<const SmoothedRate>(out.data(), count));
  }
}

template <typename System>
double innovation_log_likelihood(const System& system, RateMeasurement measurement, double process_noise,
                                 std::span<const double> z_dps) {
  // With a constant q the covariance converges; once a step leaves P unchanged to 1e-13 the gain
  // and S are constant until the next gap, and only the state recursion runs.
  const ForwardFilter<System> filter(system, measurement, ProcessNoise{process_noise, {}});
  const typename System::Cov f = system.transition();
  typename System::State x = System::State::Zero(), gain = System::State::Zero();
  typename System::Cov p = system.prior();
  double ll = 0.0, s = 0.0, ln_2pi_s = 0.0, nu = 0.0;
  bool steady = false;
  for (std::size_t k = 0; k < z_dps.size(); ++k) {
    if (steady && std::isfinite(z_dps[k])) {
      x = f * x;
      nu = z_dps[k] - System::observation().dot(x);
      x += gain * nu;
      ll -= 0.5 * (ln_2pi_s + nu * nu / s);
      continue;
    }
    const typename System::Cov before = p;
    if (k > 0) filter.predict(k, x, p);
    gain = p * System::observation() / (System::observation().dot(p * System::observation()) + measurement.var_dps2);
    if (const double sk = filter.update(z_dps[k], x, p, nu); sk > 0.0) {
      steady = k > 0 && std::abs(sk - s) <= 1e-13 * sk && (p - before).cwiseAbs().maxCoeff() <= 1e-13 * p.cwiseAbs().maxCoeff();
      if (sk != s) ln_2pi_s = std::log(2.0 * std::numbers::pi * sk);
      s = sk;
      ll -= 0.5 * (ln_2pi_s + nu * nu / s);
    } else {
      steady = false;
    }
  }
  return ll;
}

namespace {

/// The whole series, or kFitBlocks evenly spread blocks of kFitSteps / kFitBlocks steps.
std::vector<std::span<const double>> fit_blocks(std::span<const double> z) {
  if (z.size() <= kFitSteps) return {z};
  constexpr std::size_t kLength = kFitSteps / kFitBlocks;
  std::vector<std::span<const double>> parts;
  const double stride = static_cast<double>(z.size() - kLength) / static_cast<double>(kFitBlocks - 1);
  for (std::size_t b = 0; b < kFitBlocks; ++b) parts.push_back(z.subspan(static_cast<std::size_t>(stride * static_cast<double>(b)), kLength));
  return parts;
}

}  // namespace

template <typename System>
ProcessNoiseFit fit_process_noise(const System& system, RateMeasurement measurement, std::span<const double> z_dps,
                                  double lo, double hi) {
  if (!(lo > 0.0 && hi > lo)) throw_bad_input("fit_process_noise: needs 0 < lo < hi");
  const std::vector<std::span<const double>> parts = fit_blocks(z_dps);
  const auto ll = [&](double ln_q) {
    double sum = 0.0;
    for (std::span<const double> part : parts) sum += innovation_log_likelihood(system, measurement, std::exp(ln_q), part);
    return sum;
  };
  const double a = std::log(lo), b = std::log(hi), grid_step = 2.0 * std::log(10.0);  // two decades
  const int points = static_cast<int>(std::ceil((b - a) / grid_step)) + 1;
  int best = 0;
  double best_ll = -INFINITY;
  for (int i = 0; i < points; ++i)
    if (const double v = ll(std::min(b, a + i * grid_step)); v > best_ll) best_ll = v, best = i;
  // Golden-section search in the bracket around the best grid point.
  const double phi = (std::sqrt(5.0) - 1.0) / 2.0;
  double left = std::max(a, a + (best - 1) * grid_step), right = std::min(b, a + (best + 1) * grid_step);
  double x1 = right - phi * (right - left), x2 = left + phi * (right - left), f1 = ll(x1), f2 = ll(x2);
  while (right - left > 1e-3) {
    if (f1 < f2) left = x1, x1 = x2, f1 = f2, x2 = left + phi * (right - left), f2 = ll(x2);
    else right = x2, x2 = x1, f2 = f1, x1 = right - phi * (right - left), f1 = ll(x1);
  }
  ProcessNoiseFit fit;
  const double ln_q = 0.5 * (left + right), h = 0.1;
  fit.value = std::exp(ln_q);
  fit.log_likelihood = ll(ln_q);
  const double curvature = (ll(ln_q + h) - 2.0 * fit.log_likelihood + ll(ln_q - h)) / (h * h);
  fit.ln_sigma = curvature < 0.0 ? 1.0 / std::sqrt(-curvature) : INFINITY;
  fit.at_bound = ln_q - a < 0.05 || b - ln_q < 0.05;
  return fit;
}

template void smooth_rate<JerkRateSystem>(const JerkRateSystem&, RateMeasurement, ProcessNoise, std::span<const double>,
                                          const SmoothedBlockFn&, std::size_t, SmoothedOutputs);
template void smooth_rate<ColouredJerkRateSystem>(const ColouredJerkRateSystem&, RateMeasurement, ProcessNoise,
                                                  std::span<const double>, const SmoothedBlockFn&, std::size_t, SmoothedOutputs);
template void smooth_rate<ArRateSystem>(const ArRateSystem&, RateMeasurement, ProcessNoise, std::span<const double>,
                                        const SmoothedBlockFn&, std::size_t, SmoothedOutputs);
template double innovation_log_likelihood<JerkRateSystem>(const JerkRateSystem&, RateMeasurement, double, std::span<const double>);
template double innovation_log_likelihood<ColouredJerkRateSystem>(const ColouredJerkRateSystem&, RateMeasurement, double,
                                                                   std::span<const double>);
template double innovation_log_likelihood<ArRateSystem>(const ArRateSystem&, RateMeasurement, double, std::span<const double>);
template ProcessNoiseFit fit_process_noise<JerkRateSystem>(const JerkRateSystem&, RateMeasurement, std::span<const double>, double,
                                                           double);
template ProcessNoiseFit fit_process_noise<ColouredJerkRateSystem>(const ColouredJerkRateSystem&, RateMeasurement,
                                                                   std::span<const double>, double, double);
template ProcessNoiseFit fit_process_noise<ArRateSystem>(const ArRateSystem&, RateMeasurement, std::span<const double>, double,
                                                         double);

}  // namespace gyrofuse::core
