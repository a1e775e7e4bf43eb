#include "gyrofuse/core/identify.hpp"

#include <algorithm>
#include <cmath>
#include <sstream>
#include <stdexcept>

namespace gyrofuse::core {

WhiteNoiseStats white_noise_statistics(std::span<const double> y, int n) {
  const size_t nn = static_cast<size_t>(n);
  const size_t count = y.size() / nn;
  Eigen::VectorXd mean = Eigen::VectorXd::Zero(n);
  Eigen::MatrixXd m2 = Eigen::MatrixXd::Zero(n, n);
  Eigen::VectorXd d(n);
  long long pairs = 0;
  for (size_t k = 0; k + 1 < count; ++k) {
    bool ok = true;
    for (size_t i = 0; i < nn && ok; ++i) {
      d[static_cast<Eigen::Index>(i)] = y[(k + 1) * nn + i] - y[k * nn + i];
      ok = std::isfinite(d[static_cast<Eigen::Index>(i)]);
    }
    if (!ok) continue;
    ++pairs;  // Welford update of mean and co-moment
    const Eigen::VectorXd delta = d - mean;
    mean += delta / static_cast<double>(pairs);
    m2 += delta * (d - mean).transpose();
  }
  WhiteNoiseStats s;
  s.pairs = pairs;
  if (pairs < 2) throw std::invalid_argument("white-noise statistics need at least 3 consecutive samples");
  s.covariance_dps2 = m2 / (2.0 * static_cast<double>(pairs - 1));
  const Eigen::VectorXd sd = s.covariance_dps2.diagonal().cwiseSqrt();
  s.correlation = s.covariance_dps2.array() / (sd * sd.transpose()).array();
  double acc = 0.0;
  for (int i = 0; i < n; ++i)
    for (int j = 0; j < n; ++j)
      if (i != j) acc += s.correlation(i, j);
  s.rho_mean = n > 1 ? acc / (n * (n - 1)) : 0.0;
  return s;
}

namespace {

/// One channel's bias drift as a random walk, from its Allan readings.
struct BiasDrift {
  double q_dps2 = 0.0;   ///< increment variance per step
  double rel_uncertainty = 0.0;
  double floor_dps2 = 0.0;  ///< variance of the bias at the floor, for P0
  double tau_b_s = 0.0;
  bool upper_bound = false;
};

/// The random walk matched to the flicker floor at tau_B, plus the rate random walk:
/// q = dt (3 (0.664 B)^2 / tau_B + K^2), B and K in dps units (IEEE Std 952 Annex C: the
/// flicker floor is 0.664 B). With no floor read, the curve's upper 68 % bound at its longest
/// tau bounds the floor from above (a floor would sit at or below the curve), so the same
/// formula at that tau bounds q.
BiasDrift bias_drift(const ChannelNoise& ch, double dt_s) {
  BiasDrift d;
  const double k_dps = ch.readings.rrw_deg_per_h_per_sqrt_h ? ch.readings.rrw_deg_per_h_per_sqrt_h->value / 216000.0 : 0.0;
  double floor_dps = 0.0;
  if (ch.readings.bias_instability_deg_per_h) {
    floor_dps = 0.664 * ch.readings.bias_instability_deg_per_h->value / 3600.0;
    d.tau_b_s = ch.readings.bias_instability_tau_s;
    d.rel_uncertainty = 2.0 * ch.readings.bias_instability_deg_per_h->rel_uncertainty;
    d.upper_bound = ch.readings.bias_instability_deg_per_h->upper_bound;
  } else {
    const AllanPoint& last = ch.curve.points.back();
    floor_dps = last.ci_hi;
    d.tau_b_s = last.tau_s;
    d.upper_bound = true;
  }
  d.q_dps2 = dt_s * (3.0 * floor_dps * floor_dps / d.tau_b_s + k_dps * k_dps);
  d.floor_dps2 = floor_dps * floor_dps;
  return d;
}

/// rho_bias's terms: the Allan covariance of each pair of gyros at the mean bias-instability
/// tau, minus its white part R_ij tau0 / tau, over the pair's drift deviations (Vaccaro & Zaki
/// 2017). Two channels in memory at a time: each is read again for every pair it is in.
struct BiasCorrelation {
  double sum = 0.0;  ///< of the pairs' correlations
  int terms = 0;
  double edf = 1.0;  ///< averages of that tau in the capture
};

BiasCorrelation bias_correlation(const StaticSamples& samples, const Eigen::MatrixXd& r, const std::vector<double>& tau_b,
                                 double dt_s) {
  const size_t nn = static_cast<size_t>(samples.gyros);
  BiasCorrelation out;
  double tb = 0.0;
  for (double t : tau_b) tb += t / static_cast<double>(nn);
  const long long mb = std::max(1LL, std::llround(tb / dt_s));
  auto white = [&](size_t i, size_t j) { return r(static_cast<Eigen::Index>(i), static_cast<Eigen::Index>(j)) / static_cast<double>(mb); };
  for (int a = 0; a < samples.axes; ++a) {
    std::vector<double> drift(nn);
    for (size_t i = 0; i < nn; ++i) {
      const std::vector<double> ci = samples.channel(a, static_cast<int>(i));
      drift[i] = allan_covariance(ci, ci, mb) - white(i, i);
    }
    for (size_t i = 0; i < nn; ++i) {
      if (!(drift[i] > 0.0)) continue;
      const std::vector<double> ci = samples.channel(a, static_cast<int>(i));
      for (size_t j = i + 1; j < nn; ++j) {
        if (!(drift[j] > 0.0)) continue;
        const std::vector<double> cj = samples.channel(a, static_cast<int>(j));
        out.sum += (allan_covariance(ci, cj, mb) - white(i, j)) / std::sqrt(drift[i] * drift[j]);
        ++out.terms;
      }
    }
  }
  out.edf = std::max(1.0, static_cast<double>(samples.count) / static_cast<double>(mb));
  return out;
}

/// Refuses only what cannot give even the white noise, saying what capture would be needed.
void check_identifiable(const StaticSamples& samples, double dt_s) {
  if (samples.gyros < 1 || samples.gyros > kMaxGyros) throw std::invalid_argument("identify: gyro count must be 1..16");
  if (samples.axes < 1) throw std::invalid_argument("identify: no axes");
  constexpr size_t kMinSamples = 1000;
  if (samples.count >= kMinSamples) return;
  std::ostringstream e;
  e << "identify: " << samples.count << " samples (" << samples.count * dt_s << " s) are too short: the white noise "
    << "needs at least " << kMinSamples << " samples (" << kMinSamples * dt_s << " s at this rate), and the "
    << "bias instability a capture long enough for the Allan deviation to pass its minimum (typically hours)";
  throw std::invalid_argument(e.str());
}

/// The white-noise covariance and mean correlation, pooled over the axes (first differences).
struct PooledWhiteNoise {
  Eigen::MatrixXd covariance_dps2;
  double rho_mean = 0.0;  ///< 0 for one gyro
  long long pairs = 0;
};

PooledWhiteNoise pooled_white_noise(const StaticSamples& samples) {
  const int n = samples.gyros;
  const double nax = static_cast<double>(samples.axes);
  Eigen::MatrixXd r_sum = Eigen::MatrixXd::Zero(n, n);
  double rho_sum = 0.0;
  PooledWhiteNoise out;
  for (int a = 0; a < samples.axes; ++a) {
    const WhiteNoiseStats ws = white_noise_statistics(samples.axis(a), n);
    r_sum += ws.covariance_dps2;
    rho_sum += ws.rho_mean;
    out.pairs += ws.pairs;
  }
  out.covariance_dps2 = r_sum / nax;
  out.rho_mean = n > 1 ? rho_sum / nax : 0.0;
  return out;
}

}  // namespace

IdentifiedModel identify_model(const StaticSamples& samples, double dt_s, double q_rate_dps2) {
  check_identifiable(samples, dt_s);
  const int n = samples.gyros;
  const size_t nn = static_cast<size_t>(n), n_axes = static_cast<size_t>(samples.axes);
  const size_t count = samples.count;
  IdentifiedModel out;
  ArrayModel& m = out.model;
  m.dt_s = dt_s;
  m.rate_ar_coeff = 1.0;
  m.q_rate_dps2 = q_rate_dps2;
  const double nax = static_cast<double>(n_axes);

  const PooledWhiteNoise white = pooled_white_noise(samples);
  const Eigen::MatrixXd& r = white.covariance_dps2;
  const long long pairs = white.pairs;
  m.rho_white = white.rho_mean;

  std::vector<double> q_sum(nn, 0.0), q_rel(nn, 0.0), p0(nn, 0.0), tau_b(nn, 0.0), means(nn * n_axes);
  std::vector<bool> bounded(nn, false);
  for (size_t a = 0; a < n_axes; ++a) {
    for (size_t i = 0; i < nn; ++i) {
      const std::vector<double> channel = samples.channel(static_cast<int>(a), static_cast<int>(i));
      double sum = 0.0;
      size_t finite = 0;
      for (size_t k = 0; k < count; ++k) {
        if (std::isfinite(channel[k])) {
          sum += channel[k];
          ++finite;
        }
      }
      means[a * nn + i] = finite ? sum / static_cast<double>(finite) : 0.0;
      ChannelNoise ch;
      ch.gyro = static_cast<int>(i);
      ch.axis = static_cast<int>(a);
      ch.curve = overlapping_adev(channel, dt_s, TauGrid::kOctave);
      ch.readings = read_noise_terms(ch.curve);
      const BiasDrift drift = bias_drift(ch, dt_s);
      q_sum[i] += drift.q_dps2;
      q_rel[i] = std::max(q_rel[i], drift.rel_uncertainty);
      bounded[i] = bounded[i] || drift.upper_bound;
      p0[i] += drift.floor_dps2;
      tau_b[i] += drift.tau_b_s / nax;
      out.channels.push_back(std::move(ch));
    }
  }
  double grand = 0.0;
  for (double v : means) grand += v / static_cast<double>(means.size());
  for (size_t i = 0; i < nn; ++i) {
    const double sigma = std::sqrt(r(static_cast<Eigen::Index>(i), static_cast<Eigen::Index>(i)));
    m.sigma_dps.push_back(sigma);
    m.q_bias_dps2.push_back(q_sum[i] / nax);
    double spread = 0.0;
    for (size_t a = 0; a < n_axes; ++a) spread += std::pow(means[a * nn + i] - grand, 2) / nax;
    m.p0_bias_dps2.push_back(std::max(spread + p0[i] / nax, 1e-8));
    out.uncertainty.sigma_dps.push_back(sigma / std::sqrt(2.0 * static_cast<double>(pairs)));
    out.uncertainty.q_bias_dps2.push_back(bounded[i] ? 0.0 : q_rel[i] * m.q_bias_dps2.back());
    out.uncertainty.q_bias_is_upper_bound.push_back(bounded[i]);
  }
  m.p0_rate_dps2 = 1.0 + grand * grand;

  const BiasCorrelation bc = n > 1 ? bias_correlation(samples, r, tau_b, dt_s) : BiasCorrelation{};
  const double rho_b = bc.sum;
  const int rho_terms = bc.terms;
  const double edf_b = bc.edf;
  const double lo = n > 1 ? -1.0 / (n - 1) + 1e-3 : -1.0;
  m.rho_bias = rho_terms > 0 ? std::clamp(rho_b / rho_terms, lo, 0.999) : 0.0;
  out.uncertainty.rho_white = (1.0 - m.rho_white * m.rho_white) / std::sqrt(static_cast<double>(pairs));
  out.uncertainty.rho_bias = (1.0 - m.rho_bias * m.rho_bias) / std::sqrt(edf_b);
  if (const std::string err = validate(m); !err.empty()) throw std::invalid_argument("identify: " + err);
  return out;
}

IdentifiedModel identify_model(const std::vector<std::vector<double>>& axes, int n, double dt_s, double q_rate_dps2) {
  if (n < 1 || n > kMaxGyros) throw std::invalid_argument("identify: gyro count must be 1..16");
  const size_t nn = static_cast<size_t>(n);
  StaticSamples samples;
  samples.axes = static_cast<int>(axes.size());
  samples.gyros = n;
  samples.count = axes.empty() ? 0 : axes.front().size() / nn;
  samples.axis = [&](int a) { return axes[static_cast<size_t>(a)]; };
  samples.channel = [&](int a, int i) {
    std::vector<double> c(samples.count);
    for (size_t k = 0; k < samples.count; ++k) c[k] = axes[static_cast<size_t>(a)][k * nn + static_cast<size_t>(i)];
    return c;
  };
  return identify_model(samples, dt_s, q_rate_dps2);
}

}  // namespace gyrofuse::core
