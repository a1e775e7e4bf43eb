// The fixed-interval smoother over checkpointed blocks (modified Bryson-Frazier), and the ML fit
// of a process noise (docs/fusion.md, "The ground reference").
#include "gyrofuse/core/smoother.hpp"

#include <algorithm>
#include <cmath>
#include <numbers>

#include "gyrofuse/base/error.hpp"
#include "lanes.hpp"

namespace gyrofuse::core {

template <bool Coloured, typename T>
typename BasicJerkRateSystem<Coloured, T>::Cov BasicJerkRateSystem<Coloured, T>::transition() const {
  Cov f = Cov::Identity();
  f(kRate, kAccel) = dt_s;
  if constexpr (Coloured) f(kColoured, kColoured) = ar_coeff;
  return f;
}

template <bool Coloured, typename T>
typename BasicJerkRateSystem<Coloured, T>::Cov BasicJerkRateSystem<Coloured, T>::noise(double jerk_psd_deg2_per_s5) const {
  Cov q = Cov::Zero();
  q(kRate, kRate) = jerk_psd_deg2_per_s5 * dt_s * dt_s * dt_s / 3.0;
  q(kRate, kAccel) = q(kAccel, kRate) = jerk_psd_deg2_per_s5 * dt_s * dt_s / 2.0;
  q(kAccel, kAccel) = jerk_psd_deg2_per_s5 * dt_s;
  q(kBias, kBias) = q_bias_dps2;
  if constexpr (Coloured) q(kColoured, kColoured) = (1.0 - ar_coeff * ar_coeff) * ar_var_dps2;
  return q;
}

template <bool Coloured, typename T>
typename BasicJerkRateSystem<Coloured, T>::Cov BasicJerkRateSystem<Coloured, T>::prior() const {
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

using detail::kLaneWidth;
using detail::Lanes;

/// A symmetric S x S matrix of lanes, its lower triangle packed: p(r, c) and p(c, r) are one entry.
template <typename V, int S>
class SymmetricLanes {
 public:
  static constexpr std::size_t kEntries = static_cast<std::size_t>(S * (S + 1) / 2);
  V& operator()(int r, int c) { return v_[index(r, c)]; }
  const V& operator()(int r, int c) const { return v_[index(r, c)]; }
  [[nodiscard]] const std::array<V, kEntries>& entries() const { return v_; }

 private:
  static constexpr std::size_t index(int r, int c) { return static_cast<std::size_t>(r >= c ? r * (r + 1) / 2 + c : c * (c + 1) / 2 + r); }
  std::array<V, kEntries> v_{};
};

/// A system with lanes of parameters in place of doubles.
template <typename System, typename V>
struct WithLanes;
template <bool C, typename V>
struct WithLanes<BasicJerkRateSystem<C>, V> {
  using type = BasicJerkRateSystem<C, V>;
};
template <typename V>
struct WithLanes<ArRateSystem, V> {
  using type = BasicArRateSystem<V>;
};

/// W lanes of `value(l)`, the padding lanes past `lanes` repeating lane 0.
template <std::size_t W, typename F>
Lanes<W> gather(std::size_t lanes, F&& value) {
  Lanes<W> v;
  for (std::size_t l = 0; l < W; ++l) v.set(l, value(l < lanes ? l : 0));
  return v;
}

/// The lanes' systems as one system whose parameters are lanes.
template <std::size_t W, bool C, std::size_t L>
BasicJerkRateSystem<C, Lanes<W>> lane_system(const std::array<BasicJerkRateSystem<C>, L>& systems) {
  using System = BasicJerkRateSystem<C>;
  const auto of = [&](double System::*member) { return gather<W>(L, [&](std::size_t l) { return systems[l].*member; }); };
  return {of(&System::dt_s),        of(&System::p0_rate_dps2), of(&System::p0_accel_dps2_per_s2), of(&System::p0_bias_dps2),
          of(&System::q_bias_dps2), of(&System::ar_coeff),     of(&System::ar_var_dps2)};
}
template <std::size_t W, std::size_t L>
BasicArRateSystem<Lanes<W>> lane_system(const std::array<ArRateSystem, L>& systems) {
  const auto of = [&](double ArRateSystem::*member) { return gather<W>(L, [&](std::size_t l) { return systems[l].*member; }); };
  return {of(&ArRateSystem::dt_s), of(&ArRateSystem::ar_coeff), of(&ArRateSystem::p0_rate_dps2)};
}

/// The forward Kalman filter and the backward smoothing step of L series at once, each series a
/// lane: the same recursions as one series alone, lane by lane.
template <typename System, std::size_t L>
class LaneFilter {
 public:
  static constexpr std::size_t kWidth = kLaneWidth<L>;
  static constexpr int kStates = System::kStates;
  using V = Lanes<kWidth>;
  using Vector = std::array<V, kStates>;
  using Matrix = SymmetricLanes<V, kStates>;
  struct Estimate {
    Vector x{};
    Matrix p;
  };
  /// A filtered step with its scalar update's gain K, innovation nu and 1 / S (all 0 in a lane
  /// whose z was missing), for the backward step.
  struct Step : Estimate {
    Vector gain{};
    V nu, inv_s;
  };
  /// The adjoint after a step (0 after the last): lambda, and Lambda when variances are wanted.
  struct Adjoint {
    Vector lambda{};
    Matrix lambda_cov;
  };
  struct Smoothed {
    V rate_dps, accel_dps_per_s, var_dps2;
  };

  LaneFilter(const std::array<System, L>& systems, const std::array<RateMeasurement, L>& measurements)
      : system_(lane_system<kWidth>(systems)),
        r_(gather<kWidth>(L, [&](std::size_t l) { return measurements[l].var_dps2; })) {
    for (std::size_t l = 0; l < L; ++l)
      if (!(measurements[l].var_dps2 > 0.0 && std::isfinite(measurements[l].var_dps2)))
        throw_bad_input("smoother: the measurement variance must be finite and > 0");
    for (int r = 0; r < kStates; ++r)
      for (int c = 0; c <= r; ++c) prior_.p(r, c) = gather<kWidth>(L, [&](std::size_t l) { return systems[l].prior()(r, c); });
  }
  [[nodiscard]] const Estimate& prior() const { return prior_; }

  /// x = F x, P = F P F^T + Q(q).
  void predict(Estimate& e, const V& q) const {
    system_.predict_state(e.x);
    system_.predict_covariance(e.p, q);
  }
  void predict_state(Estimate& e) const { system_.predict_state(e.x); }

  /// The scalar update of every lane (Kalman 1960): S = h^T P h + r, K = P h / S, x += K nu,
  /// P -= K (P h)^T on the lower triangle. A lane whose z is not finite keeps its estimate.
  void update(const V& z, Step& e) const {
    const Vector ph = observed_columns(e.p);
    V s = r_;
    for (int j = 0; j < kStates; ++j)
      if (kH[j] != 0.0) s += kH[j] * ph[j];
    e.inv_s = where_finite(z, 1.0 / s, 0.0);
    e.nu = where_finite(z, innovation(z, e.x), 0.0);
    for (int i = 0; i < kStates; ++i) {
      e.gain[i] = ph[i] * e.inv_s;
      e.x[i] += e.gain[i] * e.nu;
    }
    for (int c = 0; c < kStates; ++c)
      for (int r = c; r < kStates; ++r) e.p(r, c) -= e.gain[r] * ph[c];
  }
  /// The state's update alone, with the gain of the last update (a filter in steady state).
  void update_state(const V& z, Step& e) const {
    e.nu = innovation(z, e.x);
    for (int i = 0; i < kStates; ++i) e.x[i] += e.gain[i] * e.nu;
  }

  /// One backward step of the modified Bryson-Frazier smoother (Bierman 1977, ch. X), with
  /// lambda and Lambda the adjoint after step k:
  ///   x_s = x - P lambda,  P_s = P - P Lambda P,
  ///   lambda~ = lambda - h (nu / S + K^T lambda),  Lambda~ = (I - K h^T)^T Lambda (I - K h^T) + h h^T / S,
  ///   lambda <- F^T lambda~,  Lambda <- F^T Lambda~ F.
  /// The RTS posterior (docs/fusion.md), in O(n^2) per step. kMeanOnly leaves Lambda out and
  /// gives NaN variances.
  Smoothed step_back(const Step& f, Adjoint& a, SmoothedOutputs outputs) const {
    const bool variance = outputs == SmoothedOutputs::kMeanAndVariance;
    Smoothed s{f.x[0] - row_dot(f.p, 0, a.lambda), 0.0, std::numeric_limits<double>::quiet_NaN()};
    if constexpr (kStates > 1) s.accel_dps_per_s = f.x[1] - row_dot(f.p, 1, a.lambda);
    if (variance) s.var_dps2 = f.p(0, 0) - quadratic(a.lambda_cov, f.p, 0);
    if (variance) fold_in_update_cov(f, a.lambda_cov);
    const V t = f.nu * f.inv_s + dot(f.gain, a.lambda);
    for (int j = 0; j < kStates; ++j)
      if (kH[j] != 0.0) a.lambda[j] -= kH[j] * t;
    system_.adjoint_state(a.lambda);
    if (variance) system_.adjoint_covariance(a.lambda_cov);
    return s;
  }

 private:
  static constexpr const std::array<double, kStates>& kH = System::kObservation;

  static V dot(const Vector& a, const Vector& b) {
    V d = a[0] * b[0];
    for (int i = 1; i < kStates; ++i) d += a[i] * b[i];
    return d;
  }
  static V row_dot(const Matrix& m, int r, const Vector& v) {
    V d = m(r, 0) * v[0];
    for (int c = 1; c < kStates; ++c) d += m(r, c) * v[c];
    return d;
  }
  /// p_c^T M p_c, p_c column c of P.
  static V quadratic(const Matrix& m, const Matrix& p, int c) {
    V q = 0.0;
    for (int i = 0; i < kStates; ++i) {
      V row = 0.0;
      for (int j = 0; j < kStates; ++j) row += m(i, j) * p(j, c);
      q += p(i, c) * row;
    }
    return q;
  }
  /// P h, h of zeros and ones.
  static Vector observed_columns(const Matrix& p) {
    Vector ph{};
    for (int i = 0; i < kStates; ++i)
      for (int j = 0; j < kStates; ++j)
        if (kH[j] != 0.0) ph[i] += kH[j] * p(i, j);
    return ph;
  }
  static V innovation(const V& z, const Vector& x) {
    V hx = 0.0;
    for (int j = 0; j < kStates; ++j)
      if (kH[j] != 0.0) hx += kH[j] * x[j];
    return z - hx;
  }
  /// Lambda~ = Lambda - u h^T - h u^T + (K^T u + 1 / S) h h^T, u = Lambda K.
  static void fold_in_update_cov(const Step& f, Matrix& l) {
    Vector u{};
    for (int r = 0; r < kStates; ++r)
      for (int c = 0; c < kStates; ++c) u[r] += l(r, c) * f.gain[c];
    const V both = dot(f.gain, u) + f.inv_s;
    for (int c = 0; c < kStates; ++c)
      for (int r = c; r < kStates; ++r) {
        if (kH[c] != 0.0) l(r, c) -= u[r] * kH[c];
        if (kH[r] != 0.0) l(r, c) -= kH[r] * u[c];
        if (kH[r] != 0.0 && kH[c] != 0.0) l(r, c) += both * (kH[r] * kH[c]);
      }
  }

  typename WithLanes<System, V>::type system_;
  V r_;
  Estimate prior_;
};

template <typename System, std::size_t L>
LaneFilter<System, L> lane_filter(const std::array<SmootherLane<System>, L>& lanes) {
  std::array<System, L> systems;
  std::array<RateMeasurement, L> measurements;
  for (std::size_t l = 0; l < L; ++l) systems[l] = lanes[l].system, measurements[l] = lanes[l].measurement;
  return LaneFilter<System, L>(systems, measurements);
}

/// One block of every lane's z (offset taken out) and q, a step's lanes side by side.
template <typename System, std::size_t L>
class LaneBlock {
 public:
  using V = typename LaneFilter<System, L>::V;
  LaneBlock(const std::array<SmootherLane<System>, L>& lanes, std::size_t block)
      : lanes_(lanes), z_(block), q_(block), z_scratch_(block), q_scratch_(block) {}
  /// Steps first .. first + count - 1.
  void load(std::size_t first, std::size_t count) {
    for (std::size_t l = 0; l < L; ++l) {
      const SmootherLane<System>& lane = lanes_[l];
      lane.z_dps->read(first, std::span<double>(z_scratch_.data(), count));
      for (std::size_t j = 0; j < count; ++j) z_[j].set(l, z_scratch_[j] - lane.z_offset_dps);
      if (lane.per_step) lane.per_step->read(first, std::span<float>(q_scratch_.data(), count));
      for (std::size_t j = 0; j < count; ++j) q_[j].set(l, lane.per_step ? static_cast<double>(q_scratch_[j]) : lane.constant_noise);
    }
    for (std::size_t l = L; l < V::kWidth; ++l)
      for (std::size_t j = 0; j < count; ++j) z_[j].set(l, z_[j][0]), q_[j].set(l, q_[j][0]);
  }
  [[nodiscard]] const V& z(std::size_t j) const { return z_[j]; }
  [[nodiscard]] const V& q(std::size_t j) const { return q_[j]; }

 private:
  const std::array<SmootherLane<System>, L>& lanes_;
  std::vector<V> z_, q_;
  std::vector<double> z_scratch_;
  std::vector<float> q_scratch_;
};

/// Every lane's filter through steps first .. first + count - 1 of a loaded block; `keep` sees
/// the filtered step after each.
template <typename System, std::size_t L, typename Keep>
GYROFUSE_LANE_LOOP void filter_block(const LaneFilter<System, L>& filter, const LaneBlock<System, L>& in, std::size_t first, std::size_t count,
                  typename LaneFilter<System, L>::Step& e, Keep&& keep) {
  for (std::size_t j = 0; j < count; ++j) {
    if (first + j > 0) filter.predict(e, in.q(j));
    filter.update(in.z(j), e);
    keep(j, e);
  }
}

/// The backward steps through one block's filtered steps, from its end, into each lane's `out`.
template <typename System, std::size_t L>
GYROFUSE_LANE_LOOP void smooth_block(const LaneFilter<System, L>& filter, std::span<const typename LaneFilter<System, L>::Step> filtered,
                                     typename LaneFilter<System, L>::Adjoint& adjoint, SmoothedOutputs outputs,
                                     std::array<std::vector<SmoothedRate>, L>& out) {
  for (std::size_t j = filtered.size(); j-- > 0;) {
    const typename LaneFilter<System, L>::Smoothed s = filter.step_back(filtered[j], adjoint, outputs);
    for (std::size_t l = 0; l < L; ++l) out[l][j] = SmoothedRate{s.rate_dps[l], s.var_dps2[l], s.accel_dps_per_s[l]};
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
  using Filter = LaneFilter<System, L>;
  check_lanes(lanes, block_steps);
  const std::size_t steps = lanes[0].z_dps->size();
  const Filter filter = lane_filter(lanes);
  LaneBlock<System, L> in(lanes, block_steps);
  // Forward pass: the filtered estimates before every block's first step.
  std::vector<typename Filter::Estimate> starts;
  typename Filter::Step e;
  static_cast<typename Filter::Estimate&>(e) = filter.prior();
  for (std::size_t first = 0; first < steps; first += block_steps) {
    const std::size_t count = std::min(block_steps, steps - first);
    starts.push_back(e);
    in.load(first, count);
    filter_block(filter, in, first, count, e, [](std::size_t, const typename Filter::Step&) {});
  }
  // Backward pass: each block rerun from its checkpoint, then smoothed from its end.
  std::vector<typename Filter::Step> filtered(block_steps);
  std::array<std::vector<SmoothedRate>, L> out;
  for (auto& o : out) o.resize(block_steps);
  typename Filter::Adjoint adjoint;
  for (std::size_t b = starts.size(); b-- > 0;) {
    const std::size_t first = b * block_steps, count = std::min(block_steps, steps - first);
    in.load(first, count);
    static_cast<typename Filter::Estimate&>(e) = starts[b];
    filter_block(filter, in, first, count, e, [&](std::size_t j, const typename Filter::Step& f) { filtered[j] = f; });
    smooth_block(filter, std::span<const typename Filter::Step>(filtered.data(), count), adjoint, outputs, out);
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
  using Filter = LaneFilter<System, 1>;
  const Filter filter({system}, {measurement});
  typename Filter::Step e;
  static_cast<typename Filter::Estimate&>(e) = filter.prior();
  const typename Filter::V q = process_noise;
  double ll = 0.0, inv_s = 0.0, ln_2pi_s = 0.0;
  bool steady = false;
  for (std::size_t k = 0; k < z_dps.size(); ++k) {
    const typename Filter::V z = z_dps[k];
    if (steady && std::isfinite(z_dps[k])) {
      filter.predict_state(e);
      filter.update_state(z, e);
      ll -= 0.5 * (ln_2pi_s + e.nu[0] * e.nu[0] * inv_s);
      continue;
    }
    const typename Filter::Matrix before = e.p;
    if (k > 0) filter.predict(e, q);
    filter.update(z, e);
    steady = false;
    if (!std::isfinite(z_dps[k])) continue;
    double change = 0.0, largest = 0.0;
    for (std::size_t i = 0; i < Filter::Matrix::kEntries; ++i)
      change = std::max(change, std::abs(e.p.entries()[i][0] - before.entries()[i][0])), largest = std::max(largest, std::abs(e.p.entries()[i][0]));
    steady = k > 0 && std::abs(e.inv_s[0] - inv_s) <= 1e-13 * e.inv_s[0] && change <= 1e-13 * largest;
    if (e.inv_s[0] != inv_s) ln_2pi_s = std::log(2.0 * std::numbers::pi / e.inv_s[0]);
    inv_s = e.inv_s[0];
    ll -= 0.5 * (ln_2pi_s + e.nu[0] * e.nu[0] * inv_s);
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
