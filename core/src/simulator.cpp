#include "gyrofuse/core/simulator.hpp"

#include <Eigen/Cholesky>
#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <numbers>
#include <sstream>
#include <stdexcept>

namespace gyrofuse::core {

namespace {
constexpr double kDegPerHourToDps = 1.0 / 3600.0;
constexpr double kEarthRateDps = 15.041067 / 3600.0;  // sidereal rotation, deg/s

// ARW in deg/sqrt(h) -> white rate sigma in dps at sample period dt: N/60 / sqrt(dt).
double white_sigma_dps(double arw_deg_per_sqrt_h, double dt_s) {
  return arw_deg_per_sqrt_h / 60.0 / std::sqrt(dt_s);
}
// RRW K in deg/h/sqrt(h) -> dps per sqrt(s): K / (3600 * 60).
double rrw_dps_per_sqrt_s(double k) { return k / 216000.0; }

std::vector<double> correlation_cholesky(double rho, int n) {
  Eigen::MatrixXd c = Eigen::MatrixXd::Constant(n, n, rho);
  c.diagonal().setOnes();
  Eigen::LLT<Eigen::MatrixXd> llt(c);
  if (llt.info() != Eigen::Success) throw std::invalid_argument("correlation is not positive definite");
  Eigen::MatrixXd l = llt.matrixL();
  std::vector<double> out(static_cast<size_t>(n * n));
  for (int i = 0; i < n; ++i)
    for (int j = 0; j < n; ++j) out[static_cast<size_t>(i * n + j)] = l(i, j);
  return out;
}

// out = L e for the lower-triangular L (row-major n x n).
void correlate(const std::vector<double>& l, int n, const double* e, double* out) {
  for (int i = 0; i < n; ++i) {
    double acc = 0.0;
    for (int j = 0; j <= i; ++j) acc += l[static_cast<size_t>(i * n + j)] * e[j];
    out[i] = acc;
  }
}

double segment_rate(const MotionSegment& s, double t) {
  switch (s.kind) {
    case MotionKind::kStatic: return 0.0;
    case MotionKind::kSteps: {
      const long phase = static_cast<long>(std::floor(t / s.step_period_s)) % 4;
      return phase == 1 ? s.amplitude_dps : (phase == 3 ? -s.amplitude_dps : 0.0);
    }
    case MotionKind::kSine: return s.amplitude_dps * std::sin(2.0 * std::numbers::pi * s.frequency_hz * t);
    case MotionKind::kChirp: {
      const double span = s.duration_s > 0.0 ? s.duration_s : 1.0;
      const double phase = s.frequency_hz * t + 0.5 * (s.end_frequency_hz - s.frequency_hz) * t * t / span;
      return s.amplitude_dps * std::sin(2.0 * std::numbers::pi * phase);
    }
    case MotionKind::kTable: {
      const auto& ts = s.table_t_s;
      if (t <= ts.front()) return s.table_rate_dps.front();
      if (t >= ts.back()) return s.table_rate_dps.back();
      const auto it = std::upper_bound(ts.begin(), ts.end(), t);
      const size_t hi = static_cast<size_t>(it - ts.begin());
      const double f = (t - ts[hi - 1]) / (ts[hi] - ts[hi - 1]);
      return s.table_rate_dps[hi - 1] + f * (s.table_rate_dps[hi] - s.table_rate_dps[hi - 1]);
    }
  }
  return 0.0;
}
}  // namespace

double NormalSource::next() {
  if (has_spare_) {
    has_spare_ = false;
    return spare_;
  }
  constexpr double kScale = 1.0 / 9007199254740992.0;  // 2^-53
  double u, v, s;
  do {
    u = 2.0 * static_cast<double>(engine_() >> 11) * kScale - 1.0;
    v = 2.0 * static_cast<double>(engine_() >> 11) * kScale - 1.0;
    s = u * u + v * v;
  } while (s >= 1.0 || s == 0.0);
  const double m = std::sqrt(-2.0 * std::log(s) / s);
  spare_ = v * m;
  has_spare_ = true;
  return u * m;
}

double gauss_markov_avar(double var, double t_s, double tau_s) {
  const double x = tau_s / t_s;
  return var / (x * x) * (2.0 * x - 3.0 + 4.0 * std::exp(-x) - std::exp(-2.0 * x));
}

GaussMarkovBank bias_instability_bank(double min_s, double max_s) {
  GaussMarkovBank bank;
  const int count = std::max(1, static_cast<int>(std::lround(2.0 * std::log10(max_s / min_s))) + 1);
  for (int j = 0; j < count; ++j)
    bank.corr_time_s.push_back(count == 1 ? min_s : min_s * std::pow(max_s / min_s, double(j) / (count - 1)));
  // Peak of the summed ADEV for unit variances, scanned on a fine log grid.
  double peak = 0.0;
  for (double tau = min_s / 10.0; tau < max_s * 10.0; tau *= 1.02) {
    double avar = 0.0;
    for (double t : bank.corr_time_s) avar += gauss_markov_avar(1.0, t, tau);
    peak = std::max(peak, std::sqrt(avar));
  }
  bank.sigma_per_unit_b = 0.664 / peak;
  return bank;
}

std::string validate(const SimulationSpec& s) {
  std::ostringstream err;
  const int n = static_cast<int>(s.gyros.size());
  if (!(std::isfinite(s.rate_hz) && s.rate_hz > 0.0 && s.rate_hz <= 100000.0))
    err << "rate_hz must be in (0, 100000], got " << s.rate_hz;
  else if (!(std::isfinite(s.duration_s) && s.duration_s > 0.0 && s.duration_s * s.rate_hz <= 1e10))
    err << "duration_s must be > 0 and give at most 1e10 samples, got " << s.duration_s;
  else if (n < 1 || n > kMaxGyros)
    err << "gyros must list 1.." << kMaxGyros << " gyros, got " << n;
  else if (!correlation_is_valid(s.rho_white, n))
    err << "rho_white = " << s.rho_white << " is not a valid correlation for " << n << " gyros";
  else if (!correlation_is_valid(s.rho_bias, n))
    err << "rho_bias = " << s.rho_bias << " is not a valid correlation for " << n << " gyros";
  else if (!(s.lsb_dps >= 0.0 && std::isfinite(s.lsb_dps)))
    err << "lsb_dps must be >= 0, got " << s.lsb_dps;
  else if (!(s.bias_corr_time_min_s > 0.0 && s.bias_corr_time_max_s >= s.bias_corr_time_min_s &&
             std::isfinite(s.bias_corr_time_max_s)))
    err << "bias_corr_time_min_s/max_s must satisfy 0 < min <= max";
  else if (!(std::isfinite(s.latitude_deg) && std::abs(s.latitude_deg) <= 90.0))
    err << "latitude_deg must be in [-90, 90], got " << s.latitude_deg;
  if (!err.str().empty()) return err.str();
  for (int i = 0; i < n; ++i) {
    const GyroNoiseSpec& g = s.gyros[static_cast<size_t>(i)];
    const double vals[] = {g.arw_deg_per_sqrt_h, g.bias_instability_deg_per_h, g.rrw_deg_per_h_per_sqrt_h};
    for (double v : vals)
      if (!(std::isfinite(v) && v >= 0.0)) {
        err << "gyros[" << i << "]: noise terms must be finite and >= 0";
        return err.str();
      }
    if (!(g.arw_deg_per_sqrt_h > 0.0)) {
      err << "gyros[" << i << "].arw_deg_per_sqrt_h must be > 0";
      return err.str();
    }
  }
  for (size_t j = 0; j < s.motion.size(); ++j) {
    const MotionSegment& m = s.motion[j];
    if (!(std::isfinite(m.duration_s) && m.duration_s >= 0.0) || !std::isfinite(m.amplitude_dps) ||
        !std::isfinite(m.frequency_hz) || m.frequency_hz < 0.0 || m.axes_mask == 0 || m.axes_mask > 7) {
      err << "motion[" << j << "]: duration, amplitude, frequency or axes out of range";
      return err.str();
    }
    if (m.kind == MotionKind::kSteps && !(m.step_period_s > 0.0)) {
      err << "motion[" << j << "].step_period_s must be > 0";
      return err.str();
    }
    if (m.kind == MotionKind::kTable) {
      if (m.table_t_s.size() < 2 || m.table_t_s.size() != m.table_rate_dps.size()) {
        err << "motion[" << j << "]: the turntable table needs >= 2 rows of t_s, rate_dps";
        return err.str();
      }
      for (size_t r = 1; r < m.table_t_s.size(); ++r)
        if (!(m.table_t_s[r] > m.table_t_s[r - 1])) {
          err << "motion[" << j << "]: turntable t_s must increase (row " << r + 1 << ")";
          return err.str();
        }
    }
  }
  return {};
}

ArraySimulator::ArraySimulator(SimulationSpec spec) : spec_(std::move(spec)), normal_(spec_.seed) {
  if (const std::string err = validate(spec_); !err.empty()) throw std::invalid_argument(err);
  n_ = static_cast<int>(spec_.gyros.size());
  dt_s_ = 1.0 / spec_.rate_hz;
  total_ = static_cast<long long>(std::llround(spec_.duration_s * spec_.rate_hz));
  bank_ = bias_instability_bank(spec_.bias_corr_time_min_s, spec_.bias_corr_time_max_s);
  white_chol_ = correlation_cholesky(spec_.rho_white, n_);
  bias_chol_ = correlation_cholesky(spec_.rho_bias, n_);
  const size_t comps = bank_.corr_time_s.size();
  gm_phi_.resize(comps);
  gm_drive_.resize(comps * static_cast<size_t>(n_));
  gm_state_.assign(3 * comps * static_cast<size_t>(n_), 0.0);
  rw_state_.assign(3 * static_cast<size_t>(n_), 0.0);
  for (size_t c = 0; c < comps; ++c) {
    gm_phi_[c] = std::exp(-dt_s_ / bank_.corr_time_s[c]);
    for (int i = 0; i < n_; ++i) {
      const double sigma = bank_.sigma_per_unit_b * spec_.gyros[static_cast<size_t>(i)].bias_instability_deg_per_h *
                           kDegPerHourToDps;
      gm_drive_[c * static_cast<size_t>(n_) + static_cast<size_t>(i)] = sigma * std::sqrt(1.0 - gm_phi_[c] * gm_phi_[c]);
      // Start each process in its stationary distribution.
      for (int a = 0; a < 3; ++a)
        gm_state_[(static_cast<size_t>(a) * comps + c) * static_cast<size_t>(n_) + static_cast<size_t>(i)] =
            sigma * normal_.next();
    }
  }
}

double ArraySimulator::truth_rate(double t_s, int axis) const {
  double rate = 0.0;
  double start = 0.0;
  for (const MotionSegment& seg : spec_.motion) {
    const bool last = &seg == &spec_.motion.back();
    if (seg.duration_s == 0.0 || t_s < start + seg.duration_s || last) {
      if ((seg.axes_mask >> axis) & 1u) rate = segment_rate(seg, t_s - start);
      break;
    }
    start += seg.duration_s;
  }
  if (spec_.earth_rate) {
    const double lat = spec_.latitude_deg * std::numbers::pi / 180.0;
    const double earth[3] = {kEarthRateDps * std::cos(lat), 0.0, -kEarthRateDps * std::sin(lat)};
    rate += earth[axis];
  }
  return rate;
}

bool ArraySimulator::next(double& t_s, std::array<double, 3>& truth_dps, std::span<double> measured_dps) {
  if (k_ >= total_) return false;
  if (measured_dps.size() < static_cast<size_t>(3 * n_))
    throw std::invalid_argument("measured_dps must hold 3 * N values");
  t_s = static_cast<double>(k_) * dt_s_;
  const size_t comps = bank_.corr_time_s.size();
  const size_t n = static_cast<size_t>(n_);
  std::array<double, kMaxGyros> e{}, white{}, drive{};
  for (int a = 0; a < 3; ++a) {
    truth_dps[static_cast<size_t>(a)] = truth_rate(t_s, a);
    for (size_t i = 0; i < n; ++i) e[i] = normal_.next();
    correlate(white_chol_, n_, e.data(), white.data());
    double* gm = &gm_state_[static_cast<size_t>(a) * comps * n];
    for (size_t c = 0; c < comps; ++c) {
      for (size_t i = 0; i < n; ++i) e[i] = normal_.next();
      correlate(bias_chol_, n_, e.data(), drive.data());
      for (size_t i = 0; i < n; ++i)
        gm[c * n + i] = gm_phi_[c] * gm[c * n + i] + gm_drive_[c * n + i] * drive[i];
    }
    for (size_t i = 0; i < n; ++i) e[i] = normal_.next();
    correlate(bias_chol_, n_, e.data(), drive.data());
    for (size_t i = 0; i < n; ++i) {
      const GyroNoiseSpec& g = spec_.gyros[i];
      double& rw = rw_state_[static_cast<size_t>(a) * n + i];
      double bias = g.bias_dps[static_cast<size_t>(a)] + rw;
      for (size_t c = 0; c < comps; ++c) bias += gm[c * n + i];
      double y = (1.0 + g.scale_factor_ppm * 1e-6) * truth_dps[static_cast<size_t>(a)] + bias +
                 white_sigma_dps(g.arw_deg_per_sqrt_h, dt_s_) * white[i];
      if (spec_.lsb_dps > 0.0) y = std::round(y / spec_.lsb_dps) * spec_.lsb_dps;
      measured_dps[static_cast<size_t>(a) * n + i] = y;
      rw += rrw_dps_per_sqrt_s(g.rrw_deg_per_h_per_sqrt_h) * std::sqrt(dt_s_) * drive[i];
    }
  }
  ++k_;
  return true;
}

ArrayModel ArraySimulator::true_model() const {
  ArrayModel m;
  m.dt_s = dt_s_;
  m.rho_white = spec_.rho_white;
  m.rho_bias = spec_.rho_bias;
  for (const GyroNoiseSpec& g : spec_.gyros) {
    const double sw = white_sigma_dps(g.arw_deg_per_sqrt_h, dt_s_);
    // Quantisation adds uniform noise of variance lsb^2 / 12.
    m.sigma_dps.push_back(std::sqrt(sw * sw + spec_.lsb_dps * spec_.lsb_dps / 12.0));
    const double k = rrw_dps_per_sqrt_s(g.rrw_deg_per_h_per_sqrt_h);
    double q = k * k * dt_s_;
    double gm_var = 0.0;
    for (double t : bank_.corr_time_s) {
      const double s = bank_.sigma_per_unit_b * g.bias_instability_deg_per_h * kDegPerHourToDps;
      q += s * s * (1.0 - std::exp(-2.0 * dt_s_ / t));  // GM increment variance per step
      gm_var += s * s;
    }
    m.q_bias_dps2.push_back(std::max(q, 1e-14));
    double bias2 = 0.0;
    for (double b : g.bias_dps) bias2 += b * b / 3.0;
    m.p0_bias_dps2.push_back(std::max(bias2 + gm_var, 1e-8));
  }
  // Rate model: a random walk whose increment variance matches the motion's.
  double sum_sq = 0.0;
  long long count = 0;
  const long long stride = std::max(1LL, total_ / 200000);
  for (long long k = 0; k + stride < total_; k += stride) {
    const double t = static_cast<double>(k) * dt_s_;
    for (int a = 0; a < 3; ++a) {
      const double d = truth_rate(t + dt_s_, a) - truth_rate(t, a);
      sum_sq += d * d;
      ++count;
    }
  }
  m.rate_ar_coeff = 1.0;
  m.q_rate_dps2 = std::max(count > 0 ? sum_sq / static_cast<double>(count) : 0.0, 1e-10);
  const double w0 = std::max({std::abs(truth_rate(0.0, 0)), std::abs(truth_rate(0.0, 1)),
                              std::abs(truth_rate(0.0, 2))});
  m.p0_rate_dps2 = 1.0 + w0 * w0;
  return m;
}

}  // namespace gyrofuse::core
