// White plus AR(1) noise of one channel within the rests (docs/allan.md, "Coloured noise").
#include <algorithm>
#include <array>
#include <cmath>
#include <vector>

#include "gyrofuse/core/identify.hpp"
#include "rest_windows.hpp"

namespace gyrofuse::core {

namespace {

constexpr int kBatches = 20;               ///< stretches of the rests for the jackknife
constexpr double kWhiteFloor = 1e-4;       ///< s_v^2 >= this share of A1: the white part's floor
constexpr double kMinExcess = 0.02;        ///< (A2 - A1) / A1 below it: the noise counts as white

/// Sums within the rests: squares and lag-1 products about each rest's mean; squared first and
/// second differences, y(k+1) - y(k) and y(k+2) - y(k); squared differences of consecutive
/// whole-block means. A bias drift slow against a block reaches none but the first two.
struct Moments {
  double ss = 0.0, n0 = 0.0, lag = 0.0, nlag = 0.0, d1 = 0.0, n1 = 0.0, d2 = 0.0, n2 = 0.0, dss = 0.0, nd = 0.0;
  Moments& operator+=(const Moments& o) {
    ss += o.ss, n0 += o.n0, lag += o.lag, nlag += o.nlag;
    d1 += o.d1, n1 += o.n1, d2 += o.d2, n2 += o.n2, dss += o.dss, nd += o.nd;
    return *this;
  }
  Moments operator-(const Moments& o) const {
    Moments m = *this;
    m.ss -= o.ss, m.n0 -= o.n0, m.lag -= o.lag, m.nlag -= o.nlag;
    m.d1 -= o.d1, m.n1 -= o.n1, m.d2 -= o.d2, m.n2 -= o.n2, m.dss -= o.dss, m.nd -= o.nd;
    return m;
  }
};

/// The model's moments for (s_v^2, s_c^2, phi) with means of n samples:
/// var of a mean V = (s_v^2 n + s_c^2 (n + 2 S)) / n^2, S = sum_{L<n} (n - L) phi^L, and the
/// covariance of adjacent means C = s_c^2 phi (1 - phi^n)^2 / ((1 - phi) n)^2; D = V - C.
struct ModelMoments {
  double block_var, half_diff_var;
};
ModelMoments model_moments(double white_var, double ar_var, double phi, double n) {
  const double s = phi == 0.0 ? 0.0 : phi * (n * (1.0 - phi) - (1.0 - std::pow(phi, n))) / ((1.0 - phi) * (1.0 - phi));
  const double v = (white_var * n + ar_var * (n + 2.0 * s)) / (n * n);
  const double c = ar_var * phi * std::pow((1.0 - std::pow(phi, n)) / ((1.0 - phi) * n), 2);
  return {v, v - c};
}

struct Fit {
  double white_var = 0.0, ar_var = 0.0, phi = 0.0, block_var = 0.0, g0 = 0.0;
  double excess = 0.0;  ///< (A2 - A1) / A1: what an AR part adds to the second difference
  bool at_floor = false;
};

/// phi in [lo, 1) with half_diff_var(phi) = target, by bisection (it increases with phi).
template <typename F>
double solve_phi(F half_diff_var, double target, double lo) {
  double hi = 1.0 - 1e-9;
  for (int it = 0; it < 200 && hi - lo > 1e-12; ++it) {
    const double mid = 0.5 * (lo + hi);
    (half_diff_var(mid) < target ? lo : hi) = mid;
  }
  return 0.5 * (lo + hi);
}

/// g0 = s_v^2 + s_c^2 and g1 = s_c^2 phi about the rests' means, D from the 1 s means. With
/// r1 = g1 / g0 held, phi sets the long-run level g0 + 2 g1 / (1 - phi), increasing in phi, which
/// D fixes. A1 = var(y(k+1) - y(k)) / 2 = s_v^2 + s_c^2 (1 - phi) and
/// A2 = var(y(k+2) - y(k)) / 2 = s_v^2 + s_c^2 (1 - phi^2) tell whether there is an AR part at
/// all, A2 - A1 = s_c^2 phi (1 - phi): a drift raises g1 but not A2 - A1.
Fit fit_moments(const Moments& m, double n) {
  Fit f;
  f.g0 = m.ss / m.n0;
  const double g1 = m.lag / m.nlag, d = m.dss / (2.0 * m.nd);
  const double a1 = m.d1 / (2.0 * m.n1), a2 = m.d2 / (2.0 * m.n2);
  f.excess = (a2 - a1) / a1;
  f.white_var = a1;  // the first-difference level, as for white samples
  f.block_var = f.g0 / n;
  if (!(g1 > 0.0) || !(d > model_moments(f.g0, 0.0, 0.0, n).half_diff_var)) return f;
  // s_c^2 = g1 / phi, s_v^2 = g0 - s_c^2 >= the floor: phi >= lowest_phi.
  const double max_ar = (1.0 - kWhiteFloor) * f.g0, lowest_phi = g1 / max_ar;
  const auto with_r1 = [&](double phi) { return model_moments(f.g0 - g1 / phi, g1 / phi, phi, n).half_diff_var; };
  if (lowest_phi < 1.0 && with_r1(lowest_phi) <= d) {
    f.phi = solve_phi(with_r1, d, lowest_phi);
    f.ar_var = g1 / f.phi;
  } else {  // shorter memory than an AR(1) can hold with this r1: keep the levels, not r1
    f.at_floor = true;
    f.phi = solve_phi([&](double phi) { return model_moments(f.g0 - max_ar, max_ar, phi, n).half_diff_var; }, d, 0.0);
    f.ar_var = max_ar;
  }
  f.white_var = f.g0 - f.ar_var;
  f.block_var = model_moments(f.white_var, f.ar_var, f.phi, n).block_var;
  return f;
}

/// Which batch a sample goes to by its position among all rest samples (an integer-valued
/// double): batches of per_batch positions, the last one taking the remainder.
struct BatchOf {
  double per_batch;
  [[nodiscard]] std::size_t operator()(double pos) const {
    return static_cast<std::size_t>(std::min(kBatches - 1, static_cast<int>(pos / per_batch)));
  }
  /// The first position from `pos` on that is in a later batch than `pos` (infinite in the last):
  /// found from the boundary's estimate and checked against operator(), which is monotonic.
  [[nodiscard]] double next_change(double pos) const {
    const std::size_t b = (*this)(pos);
    if (b == kBatches - 1) return INFINITY;
    double c = std::max(pos, std::floor(static_cast<double>(b + 1) * per_batch));
    while ((*this)(c) == b) c += 1.0;
    while (c - 1.0 > pos && (*this)(c - 1.0) != b) c -= 1.0;
    return c;
  }
};

/// Adds samples b .. end - 1 of a rest ending at `last`, about its mean, to the batches, and
/// returns their sum. The current batch's moments are held in a local while the positions stay
/// within it.
double add_samples(const detail::Window& w, std::size_t b, std::size_t end, std::size_t last, double mean, const BatchOf& batch_of,
                   double& position_io, std::array<Moments, kBatches>& batch) {
  double block_sum = 0.0, position = position_io;  // a local: the output may alias the window as far as the compiler knows
  for (std::size_t k = b; k < end;) {
    const std::size_t index = batch_of(position);
    const double change = batch_of.next_change(position);
    Moments m = batch[index];
    for (; k < end && position < change; ++k) {
      block_sum += w[k];
      if (!std::isfinite(w[k])) continue;
      position += 1.0;
      m.ss += (w[k] - mean) * (w[k] - mean), m.n0 += 1.0;
      if (k + 1 < last && std::isfinite(w[k + 1])) {
        m.lag += (w[k] - mean) * (w[k + 1] - mean), m.nlag += 1.0;
        m.d1 += (w[k + 1] - w[k]) * (w[k + 1] - w[k]), m.n1 += 1.0;
      }
      if (k + 2 < last && std::isfinite(w[k + 2])) m.d2 += (w[k + 2] - w[k]) * (w[k + 2] - w[k]), m.n2 += 1.0;
    }
    batch[index] = m;
  }
  position_io = position;
  return block_sum;
}

/// Adds one rest, whose finite sum is f, to the batches, each sample to the batch of its position
/// among all rest samples: a pass over the rest, a window at a time.
void add_rest(const StepReader<double>& y, const StaticSegment& r, const detail::FiniteSum& f, std::size_t block, double per_batch,
              double& position, std::array<Moments, kBatches>& batch) {
  if (f.count < 2.0) return;
  const double mean = f.sum / f.count;
  const BatchOf batch_of{per_batch};
  double previous_mean = NAN;
  detail::for_each_rest_window(y, r, block, [&](const detail::Window& w, std::size_t begin, std::size_t window_end) {
    for (std::size_t b = begin; b < window_end; b += block) {
      const std::size_t end = std::min(r.last, b + block);
      const double block_sum = add_samples(w, b, end, r.last, mean, batch_of, position, batch);
      const double block_mean = end - b == block ? block_sum / static_cast<double>(block) : NAN;
      if (std::isfinite(block_mean) && std::isfinite(previous_mean)) {
        Moments& m = batch[batch_of(position)];
        m.dss += (block_mean - previous_mean) * (block_mean - previous_mean), m.nd += 1.0;
      }
      previous_mean = block_mean;
    }
  });
}

/// sqrt((B - 1) / B sum (x_i - mean)^2), the delete-one jackknife's 1-sigma.
double jackknife_sigma(const std::array<double, kBatches>& leave_one_out) {
  double mean = 0.0, ss = 0.0;
  for (double v : leave_one_out) mean += v / kBatches;
  for (double v : leave_one_out) ss += (v - mean) * (v - mean);
  return std::sqrt((kBatches - 1.0) / kBatches * ss);
}

}  // namespace

ColouredNoise fit_coloured_noise(std::span<const double> y, const std::vector<StaticSegment>& rests, double dt_s) {
  return fit_coloured_noise(SpanReader<double>(y), rests, dt_s);
}

ColouredNoise fit_coloured_noise(const StepReader<double>& y, const std::vector<StaticSegment>& rests, double dt_s) {
  const auto block = static_cast<std::size_t>(std::max(1.0, std::round(1.0 / dt_s)));
  std::vector<detail::FiniteSum> sums;
  double samples = 0.0;
  for (const StaticSegment& r : rests) samples += sums.emplace_back(detail::finite_sum(y, r, block)).count;
  ColouredNoise out;
  std::array<Moments, kBatches> batch{};
  double position = 0.0;
  for (std::size_t k = 0; k < rests.size(); ++k) add_rest(y, rests[k], sums[k], block, samples / kBatches, position, batch);
  Moments all;
  for (const Moments& m : batch) all += m;
  if (!(all.n2 > 2.0 && all.d1 > 0.0 && all.ss > 0.0 && all.nd > 1.0)) return out;
  const double n = static_cast<double>(block);
  const Fit whole = fit_moments(all, n);
  out.sample_sigma_dps = std::sqrt(whole.g0);
  out.white_sigma_dps = std::sqrt(whole.white_var);
  out.mean_1s_sigma_dps = std::sqrt(whole.block_var);
  out.coloured = whole.ar_var > 0.0 && whole.excess > std::max(kMinExcess, 8.0 / std::sqrt(all.n2));
  if (!out.coloured) return out;
  out.at_floor = whole.at_floor;
  out.ar_sigma_dps = std::sqrt(whole.ar_var);
  out.ar_coeff = whole.phi;
  std::array<double, kBatches> white{}, ar{}, phi{}, sample{}, mean_1s{};
  for (int b = 0; b < kBatches; ++b) {
    const Fit f = fit_moments(all - batch[static_cast<std::size_t>(b)], n);
    white[static_cast<std::size_t>(b)] = std::sqrt(f.white_var);
    ar[static_cast<std::size_t>(b)] = std::sqrt(f.ar_var);
    phi[static_cast<std::size_t>(b)] = f.phi;
    sample[static_cast<std::size_t>(b)] = std::sqrt(f.g0);
    mean_1s[static_cast<std::size_t>(b)] = std::sqrt(f.block_var);
  }
  out.white_sigma_1sigma_dps = jackknife_sigma(white);
  out.ar_sigma_1sigma_dps = jackknife_sigma(ar);
  out.ar_coeff_1sigma = jackknife_sigma(phi);
  out.sample_sigma_1sigma_dps = jackknife_sigma(sample);
  out.mean_1s_sigma_1sigma_dps = jackknife_sigma(mean_1s);
  return out;
}

}  // namespace gyrofuse::core
