// The fixed-interval RTS smoother over checkpointed blocks, and the ML fit of a process noise
// (docs/fusion.md, "The ground reference").
#include "gyrofuse/core/smoother.hpp"

#include <algorithm>
#include <cmath>
#include <numbers>
#include <string>
#include <utility>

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

  ForwardFilter(const System& system, RateMeasurement measurement) : system_(system), f_(system.transition()), r_(measurement.var_dps2) {}

  /// Predicts into the next step with process noise q.
  void predict(State& x, Cov& p, double q) const { system_.predict(x, p, q); }
  /// Updates with z (skipped when z is NaN): K = P h / S, S = h^T P h + r; P is downdated on
  /// its lower triangle and mirrored, so it stays exactly symmetric. Returns S (0 when skipped)
  /// and sets nu, for the likelihood, and K.
  double update(double z, State& x, Cov& p, double& nu, State& gain) const {
    if (!std::isfinite(z)) return 0.0;
    const State h = System::observation();
    const State ph = p * h;
    const double s = h.dot(ph) + r_;
    nu = z - h.dot(x);
    gain = ph / s;
    x += gain * nu;
    for (int c = 0; c < System::kStates; ++c)
      for (int r = c; r < System::kStates; ++r) p(c, r) = p(r, c) = p(r, c) - gain[r] * ph[c];
    return s;
  }
  double update(double z, State& x, Cov& p, double& nu) const {
    State gain;
    return update(z, x, p, nu, gain);
  }
  [[nodiscard]] const System& system() const { return system_; }
  [[nodiscard]] const Cov& transition() const { return f_; }

 private:
  System system_;
  Cov f_;
  double r_;
};

/// The filtered estimate after one step.
template <typename System>
struct Filtered {
  typename System::State x;
  typename System::Cov p;
};

/// A step's filtered estimate with its update, K and nu / S (0 and 0 when z was missing), for
/// the backward pass.
template <typename System>
struct FilteredStep : Filtered<System> {
  typename System::State gain = System::State::Zero();
  double nu_over_s = 0.0;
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
///   M = F P F^T + Q,  G = P F^T M^-1,  x_s = x + G (x_s' - F x),  P_s = P + G (P_s' - M) G^T.
template <typename System>
Filtered<System> rts_step(const ForwardFilter<System>& filter, std::size_t k, double q_next, const Filtered<System>& filtered,
                          const Filtered<System>& next_smoothed) {
  using Cov = typename System::Cov;
  Filtered<System> predicted = filtered;
  filter.predict(predicted.x, predicted.p, q_next);
  const Cov gain = (filtered.p * filter.transition().transpose()) * spd_inverse(predicted.p, k + 1);
  Filtered<System> s;
  s.x = filtered.x + gain * (next_smoothed.x - predicted.x);
  const Cov correction = gain * (next_smoothed.p - predicted.p) * gain.transpose();
  s.p = filtered.p + 0.5 * (correction + correction.transpose());
  return s;
}

/// One backward step of the modified Bryson-Frazier smoother (Bierman 1977, ch. X), for the
/// mean alone: with lambda the adjoint after step k (0 after the last),
///   x_s = x - P lambda,  lambda~ = lambda - h (nu / S + K^T lambda),  lambda <- F^T lambda~.
/// Algebraically the RTS mean (both give x + P F^T h nu / S at the step before the last), in
/// O(n^2) and without M^-1, since every update is a scalar.
template <typename System>
Filtered<System> mbf_mean_step(const ForwardFilter<System>& filter, const FilteredStep<System>& f, typename System::State& lambda) {
  Filtered<System> s;
  s.x = f.x - f.p * lambda;
  s.p.setConstant(std::numeric_limits<double>::quiet_NaN());
  lambda -= System::observation() * (f.nu_over_s + f.gain.dot(lambda));
  lambda = (filter.transition().transpose() * lambda).eval();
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

/// One block of every lane's z (offset taken out) and q, the latter one step past the block
/// (the RTS step at the block's end predicts into the next block's first step).
template <typename System, std::size_t L>
class LaneBlock {
 public:
  LaneBlock(const std::array<SmootherLane<System>, L>& lanes, std::size_t block) : lanes_(lanes) {
    for (std::size_t l = 0; l < L; ++l) {
      z_[l].resize(block);
      q_[l].resize(block + 1);
    }
  }
  /// Steps first .. first + count - 1, and q of first + count when the series goes on.
  void load(std::size_t first, std::size_t count, std::size_t steps) {
    const std::size_t q_count = std::min(count + 1, steps - first);
    for (std::size_t l = 0; l < L; ++l) {
      const SmootherLane<System>& lane = lanes_[l];
      lane.z_dps->read(first, std::span<double>(z_[l].data(), count));
      if (lane.z_offset_dps != 0.0)
        for (std::size_t j = 0; j < count; ++j) z_[l][j] -= lane.z_offset_dps;
      if (lane.per_step) lane.per_step->read(first, std::span<float>(q_[l].data(), q_count));
    }
  }
  [[nodiscard]] double z(std::size_t l, std::size_t j) const { return z_[l][j]; }
  [[nodiscard]] double q(std::size_t l, std::size_t j) const {
    return lanes_[l].per_step ? static_cast<double>(q_[l][j]) : lanes_[l].constant_noise;
  }

 private:
  const std::array<SmootherLane<System>, L>& lanes_;
  std::array<std::vector<double>, L> z_;
  std::array<std::vector<float>, L> q_;
};

template <typename System, std::size_t L>
using LaneFiltered = std::array<FilteredStep<System>, L>;

template <typename System, std::size_t L>
std::array<ForwardFilter<System>, L> lane_filters(const std::array<SmootherLane<System>, L>& lanes) {
  return [&]<std::size_t... l>(std::index_sequence<l...>) {
    return std::array<ForwardFilter<System>, L>{ForwardFilter<System>(lanes[l].system, lanes[l].measurement)...};
  }(std::make_index_sequence<L>{});
}

/// Every lane's filter through steps first .. first + count - 1 of a loaded block; `keep` sees
/// the filtered estimates after each step.
template <typename System, std::size_t L, typename Keep>
void filter_block(const std::array<ForwardFilter<System>, L>& filters, const LaneBlock<System, L>& in, std::size_t first,
                  std::size_t count, LaneFiltered<System, L>& e, Keep&& keep) {
  for (std::size_t j = 0; j < count; ++j) {
    for (std::size_t l = 0; l < L; ++l) {
      if (first + j > 0) filters[l].predict(e[l].x, e[l].p, in.q(l, j));
      double nu = 0.0;
      const double s = filters[l].update(in.z(l, j), e[l].x, e[l].p, nu, e[l].gain);
      if (s > 0.0) e[l].nu_over_s = nu / s;
      else e[l].gain.setZero(), e[l].nu_over_s = 0.0;
    }
    keep(j, e);
  }
}

template <typename System, std::size_t L>
void check_lanes(const std::array<SmootherLane<System>, L>& lanes, std::size_t block_steps) {
  if (block_steps == 0) throw_bad_input("smoother: a block of 0 steps");
  for (const SmootherLane<System>& lane : lanes)
    if (!lane.z_dps || lane.z_dps->size() != lanes[0].z_dps->size() || (lane.per_step && lane.per_step->size() != lane.z_dps->size()))
      throw_bad_input("smoother: every lane needs z, and its series the same length");
}

}  // namespace

template <typename System, std::size_t L>
void smooth_lanes(const std::array<SmootherLane<System>, L>& lanes, const LaneBlockFn& visit, std::size_t block_steps,
                  SmoothedOutputs outputs) {
  check_lanes(lanes, block_steps);
  const std::size_t steps = lanes[0].z_dps->size();
  const std::array<ForwardFilter<System>, L> filters = lane_filters(lanes);
  LaneBlock<System, L> in(lanes, block_steps);
  // Forward pass: the filtered estimates before every block's first step.
  std::vector<LaneFiltered<System, L>> starts;
  LaneFiltered<System, L> e;
  for (std::size_t l = 0; l < L; ++l) e[l] = {{System::State::Zero(), lanes[l].system.prior()}};
  for (std::size_t first = 0; first < steps; first += block_steps) {
    const std::size_t count = std::min(block_steps, steps - first);
    starts.push_back(e);
    in.load(first, count, steps);
    filter_block(filters, in, first, count, e, [](std::size_t, const LaneFiltered<System, L>&) {});
  }
  // Backward pass: each block rerun from its checkpoint, then smoothed from its end.
  std::vector<LaneFiltered<System, L>> filtered(block_steps);
  std::array<std::vector<SmoothedRate>, L> out;
  for (auto& o : out) o.resize(block_steps);
  std::array<Filtered<System>, L> next;  // the smoothed step after the block
  next.fill({System::State::Zero(), System::Cov::Zero()});
  std::array<typename System::State, L> adjoint;  // the MBF adjoint after the block (kMeanOnly)
  adjoint.fill(System::State::Zero());
  for (std::size_t b = starts.size(); b-- > 0;) {
    const std::size_t first = b * block_steps, count = std::min(block_steps, steps - first);
    in.load(first, count, steps);
    e = starts[b];
    filter_block(filters, in, first, count, e, [&](std::size_t j, const LaneFiltered<System, L>& f) { filtered[j] = f; });
    for (std::size_t j = count; j-- > 0;) {
      const bool last = first + j + 1 == steps;
      for (std::size_t l = 0; l < L; ++l) {
        if (outputs == SmoothedOutputs::kMeanOnly) next[l] = mbf_mean_step(filters[l], filtered[j][l], adjoint[l]);
        else next[l] = last ? filtered[j][l] : rts_step(filters[l], first + j, in.q(l, j + 1), filtered[j][l], next[l]);
        out[l][j] = smoothed_rate(next[l]);
      }
    }
    for (std::size_t l = 0; l < L; ++l) visit(l, first, std::span<const SmoothedRate>(out[l].data(), count));
  }
}

template <typename System>
void smooth_rate(const System& system, RateMeasurement measurement, ProcessNoise noise, std::span<const double> z_dps,
                 const SmoothedBlockFn& visit, std::size_t block_steps, SmoothedOutputs outputs) {
  const SpanReader<double> z(z_dps);
  const SpanReader<float> q(noise.per_step);
  const std::array<SmootherLane<System>, 1> lane{
      SmootherLane<System>{system, measurement, noise.constant, noise.per_step.empty() ? nullptr : &q, &z, 0.0}};
  smooth_lanes(lane, [&](std::size_t, std::size_t first, std::span<const SmoothedRate> block) { visit(first, block); }, block_steps,
               outputs);
}

template <typename System>
double innovation_log_likelihood(const System& system, RateMeasurement measurement, double process_noise,
                                 std::span<const double> z_dps) {
  // With a constant q the covariance converges; once a step leaves P unchanged to 1e-13 the gain
  // and S are constant until the next gap, and only the state recursion runs.
  const ForwardFilter<System> filter(system, measurement);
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
    if (k > 0) filter.predict(x, p, process_noise);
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

/// The whole series, or kFitBlocks evenly spread blocks of kFitSteps / kFitBlocks steps, read
/// with the offset taken out.
std::vector<std::vector<double>> fit_blocks(const StepReader<double>& z, double z_offset_dps) {
  const std::size_t n = z.size(), length = n <= kFitSteps ? n : kFitSteps / kFitBlocks, count = n <= kFitSteps ? 1 : kFitBlocks;
  const double stride = count > 1 ? static_cast<double>(n - length) / static_cast<double>(count - 1) : 0.0;
  std::vector<std::vector<double>> parts(count, std::vector<double>(length));
  for (std::size_t b = 0; b < count; ++b) {
    z.read(static_cast<std::size_t>(stride * static_cast<double>(b)), parts[b]);
    for (double& v : parts[b]) v -= z_offset_dps;
  }
  return parts;
}

}  // namespace

template <typename System>
ProcessNoiseFit fit_process_noise(const System& system, RateMeasurement measurement, const StepReader<double>& z_dps,
                                  double z_offset_dps, double lo, double hi) {
  if (!(lo > 0.0 && hi > lo)) throw_bad_input("fit_process_noise: needs 0 < lo < hi");
  const std::vector<std::vector<double>> parts = fit_blocks(z_dps, z_offset_dps);
  const auto ll = [&](double ln_q) {
    double sum = 0.0;
    for (const std::vector<double>& part : parts) sum += innovation_log_likelihood(system, measurement, std::exp(ln_q), part);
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
template void smooth_lanes<JerkRateSystem, 1>(const std::array<SmootherLane<JerkRateSystem>, 1>&, const LaneBlockFn&, std::size_t,
                                              SmoothedOutputs);
template void smooth_lanes<JerkRateSystem, 2>(const std::array<SmootherLane<JerkRateSystem>, 2>&, const LaneBlockFn&, std::size_t,
                                              SmoothedOutputs);
template void smooth_lanes<JerkRateSystem, 3>(const std::array<SmootherLane<JerkRateSystem>, 3>&, const LaneBlockFn&, std::size_t,
                                              SmoothedOutputs);
template void smooth_lanes<ColouredJerkRateSystem, 1>(const std::array<SmootherLane<ColouredJerkRateSystem>, 1>&, const LaneBlockFn&,
                                                      std::size_t, SmoothedOutputs);
template void smooth_lanes<ColouredJerkRateSystem, 2>(const std::array<SmootherLane<ColouredJerkRateSystem>, 2>&, const LaneBlockFn&,
                                                      std::size_t, SmoothedOutputs);
template void smooth_lanes<ColouredJerkRateSystem, 3>(const std::array<SmootherLane<ColouredJerkRateSystem>, 3>&, const LaneBlockFn&,
                                                      std::size_t, SmoothedOutputs);
template double innovation_log_likelihood<JerkRateSystem>(const JerkRateSystem&, RateMeasurement, double, std::span<const double>);
template double innovation_log_likelihood<ColouredJerkRateSystem>(const ColouredJerkRateSystem&, RateMeasurement, double,
                                                                   std::span<const double>);
template double innovation_log_likelihood<ArRateSystem>(const ArRateSystem&, RateMeasurement, double, std::span<const double>);
template ProcessNoiseFit fit_process_noise<JerkRateSystem>(const JerkRateSystem&, RateMeasurement, const StepReader<double>&, double, double, double);
template ProcessNoiseFit fit_process_noise<ColouredJerkRateSystem>(const ColouredJerkRateSystem&, RateMeasurement, const StepReader<double>&, double, double, double);
template ProcessNoiseFit fit_process_noise<ArRateSystem>(const ArRateSystem&, RateMeasurement, const StepReader<double>&, double, double, double);

}  // namespace gyrofuse::core
