#include "gyrofuse/core/simulator.hpp"

#include <Eigen/Cholesky>
#include <Eigen/Core>
#include <Eigen/Geometry>
#include <Eigen/LU>
#include <algorithm>
#include <bit>
#include <cmath>
#include <numbers>
#include <utility>
#include <sstream>

#include "gyrofuse/base/error.hpp"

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
  if (llt.info() != Eigen::Success) throw_bad_input("correlation is not positive definite");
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
    case MotionKind::kPositions: {
      // Pose j rests over [j (dwell + turn), j (dwell + turn) + dwell); then a half-sine turn
      // whose integral is turn_deg: peak pi turn_deg / (2 turn_s).
      const double cycle = s.dwell_s + s.turn_s;
      const auto j = static_cast<long>(std::floor(t / cycle));
      const double into_turn = t - static_cast<double>(j) * cycle - s.dwell_s;
      if (j >= s.poses - 1 || into_turn < 0.0) return 0.0;
      return s.turn_deg * std::numbers::pi / (2.0 * s.turn_s) * std::sin(std::numbers::pi * into_turn / s.turn_s);
    }
    case MotionKind::kTurns: {
      const double cycle = s.dwell_s + s.turn_s;
      const auto j = static_cast<long>(std::floor(t / cycle));
      const double into_turn = t - static_cast<double>(j) * cycle - s.dwell_s;
      if (j >= s.poses - 1 || into_turn < 0.0) return 0.0;
      const long axes = std::popcount(s.axes_mask);
      const double sign = (j / axes) % 2 == 0 ? 1.0 : -1.0;  // x+ y+ z+, then x- y- z-
      return sign * s.turn_deg / s.turn_s * (1.0 - std::cos(2.0 * std::numbers::pi * into_turn / s.turn_s));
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

/// The axis a positions turn j drives: the set bits of axes_mask in turn.
int positions_axis(const MotionSegment& s, double t) {
  int axes[3], count = 0;
  for (int a = 0; a < 3; ++a)
    if ((s.axes_mask >> a) & 1u) axes[count++] = a;
  const auto j = static_cast<long>(std::floor(t / (s.dwell_s + s.turn_s)));
  return axes[j % count];
}

/// A rotation by small angles (rad) about x, y, z, composed x then y then z.
Eigen::Matrix3d small_rotation(const std::array<double, 3>& deg) {
  const double k = std::numbers::pi / 180.0;
  return (Eigen::AngleAxisd(deg[2] * k, Eigen::Vector3d::UnitZ()) * Eigen::AngleAxisd(deg[1] * k, Eigen::Vector3d::UnitY()) *
          Eigen::AngleAxisd(deg[0] * k, Eigen::Vector3d::UnitX()))
      .toRotationMatrix();
}

/// A chip's rate from the board's: diag(1 + s) (M R)^T, where the chip's axes sit at M R in the
/// board frame. Exactly diag(1 + s) for an aligned chip without misalignment.
Eigen::Matrix3d chip_from_board(const GyroNoiseSpec& g) {
  Eigen::Matrix3d axes_in_board = g.mounting;
  if (g.misalignment_deg != std::array<double, 3>{0.0, 0.0, 0.0}) axes_in_board = g.mounting * small_rotation(g.misalignment_deg);
  Eigen::Matrix3d a = axes_in_board.transpose();
  for (int c = 0; c < 3; ++c) a.row(c) *= 1.0 + g.scale_factor_ppm[static_cast<size_t>(c)] * 1e-6;
  return a;
}
/// Row c of A times the board rate (core::board_axis: zeros skipped, so an aligned chip reads
/// (1 + s) omega_c exactly).
double chip_rate(const Eigen::Matrix3d& a, size_t c, const Eigen::Vector3d& board_dps) {
  return board_axis(a, static_cast<int>(c), [&board_dps](int b) { return board_dps[b]; });
}
/// The chip axis's nonlinearity and asymmetry on its linear rate r (GyroNoiseSpec).
double nonlinear_rate(const GyroNoiseSpec& g, size_t c, double r) {
  const double q = g.scale_quadratic_ppm_per_dps[c], a = g.scale_asymmetry_ppm[c];
  if (q == 0.0 && a == 0.0) return r;
  return r * (1.0 + 1e-6 * (q * r + (r > 0.0 ? 0.5 : r < 0.0 ? -0.5 : 0.0) * a));
}
}  // namespace

double segment_duration(const MotionSegment& s) {
  if (is_posed(s.kind)) return s.poses * s.dwell_s + (s.poses - 1) * s.turn_s;
  return s.duration_s;
}

double programme_duration(std::span<const MotionSegment> programme) {
  double total = 0.0;
  for (const MotionSegment& s : programme) total += segment_duration(s);
  return total;
}

std::vector<MotionSegment> rate_step_programme(unsigned axes_mask, double plateau_s, double rest_s) {
  constexpr double kRamp_s = 0.5;
  MotionSegment table;
  table.kind = MotionKind::kTable;
  double t = rest_s;
  table.table_t_s = {0.0, t};
  table.table_rate_dps = {0.0, 0.0};
  for (double rate : {5.0, 10.0, 20.0, 50.0, 100.0, 200.0, 300.0})
    for (double sign : {1.0, -1.0}) {
      // The ends of the ramp up, the plateau, the ramp down and the rest.
      const std::pair<double, double> points[] = {{kRamp_s, sign * rate}, {plateau_s, sign * rate}, {kRamp_s, 0.0}, {rest_s, 0.0}};
      for (const auto& [dt, point_rate] : points) {
        t += dt;
        table.table_t_s.push_back(t);
        table.table_rate_dps.push_back(point_rate);
      }
    }
  table.duration_s = t;
  std::vector<MotionSegment> programme;
  for (unsigned axis = 0; axis < 3; ++axis)
    if ((axes_mask >> axis) & 1u) {
      table.axes_mask = 1u << axis;
      programme.push_back(table);
    }
  return programme;
}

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

namespace {

/// The array-wide keys; empty when usable.
std::string validate_array(const SimulationSpec& s) {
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
  else if (s.lowpass.kind == LowPassSpec::Kind::kFirstOrder && !(s.lowpass.cutoff_hz > 0.0 && s.lowpass.cutoff_hz <= 10.0 * s.rate_hz))
    err << "lowpass.cutoff_hz must be in (0, 10 * rate_hz], got " << s.lowpass.cutoff_hz;
  else if (s.lowpass.kind == LowPassSpec::Kind::kBartlett && !(s.lowpass.taps >= 1 && s.lowpass.taps <= 1024))
    err << "lowpass.taps must be in [1, 1024], got " << s.lowpass.taps;
  else if (!(s.bias_corr_time_min_s > 0.0 && s.bias_corr_time_max_s >= s.bias_corr_time_min_s &&
             std::isfinite(s.bias_corr_time_max_s)))
    err << "bias_corr_time_min_s/max_s must satisfy 0 < min <= max";
  else if (!(std::isfinite(s.latitude_deg) && std::abs(s.latitude_deg) <= 90.0))
    err << "latitude_deg must be in [-90, 90], got " << s.latitude_deg;
  else if (!(std::isfinite(s.clock_jitter_s) && s.clock_jitter_s >= 0.0 && s.clock_jitter_s <= 0.2 / s.rate_hz))
    err << "clock_jitter_s must be in [0, 0.2 / rate_hz] (stamps stay in order), got " << s.clock_jitter_s;
  return err.str();
}

/// One chip's noise, errors and mounting; the message names gyros[i].
std::string validate_gyro(const GyroNoiseSpec& g, std::size_t i) {
  const std::string at = "gyros[" + std::to_string(i) + "]";
  for (size_t c = 0; c < 3; ++c) {
    for (double v : {g.arw_deg_per_sqrt_h[c], g.bias_instability_deg_per_h[c], g.rrw_deg_per_h_per_sqrt_h[c]})
      if (!(std::isfinite(v) && v >= 0.0)) return at + ": noise terms must be finite and >= 0";
    if (!(g.arw_deg_per_sqrt_h[c] > 0.0)) return at + ".arw_deg_per_sqrt_h must be > 0 on every axis";
    if (!(std::isfinite(g.scale_factor_ppm[c]) && std::abs(g.scale_factor_ppm[c]) <= 1e5) ||
        !(std::isfinite(g.misalignment_deg[c]) && std::abs(g.misalignment_deg[c]) <= 10.0))
      return at + ": scale_factor_ppm must be within +-1e5 and misalignment_deg within +-10";
    if (!(std::isfinite(g.scale_quadratic_ppm_per_dps[c]) && std::abs(g.scale_quadratic_ppm_per_dps[c]) <= 100.0) ||
        !(std::isfinite(g.scale_asymmetry_ppm[c]) && std::abs(g.scale_asymmetry_ppm[c]) <= 1e5))
      return at + ": scale_quadratic_ppm_per_dps must be within +-100 and scale_asymmetry_ppm within +-1e5";
  }
  if (!is_signed_permutation(g.mounting)) return at + ".mounting must be a signed permutation (misalignment_deg gives small rotations)";
  return {};
}

/// The thermal profile and each chip's thermal terms; the message names the key.
std::string validate_thermal(const SimulationSpec& s) {
  const ThermalProfile& p = s.thermal;
  auto temperature_ok = [](double c) { return std::isfinite(c) && c >= -150.0 && c <= 200.0; };
  if (!temperature_ok(s.thermal_reference_c)) return "thermal_reference_c must be in [-150, 200] degC";
  if (!(std::isfinite(s.temperature_noise_c) && s.temperature_noise_c >= 0.0 && s.temperature_noise_c <= 10.0))
    return "temperature_noise_c must be in [0, 10] degC";
  if (!temperature_ok(p.from_c) || !temperature_ok(p.to_c)) return "thermal: temperatures must be in [-150, 200] degC";
  if ((p.kind == ThermalProfile::Kind::kRamp || p.kind == ThermalProfile::Kind::kCycle) &&
      !(std::isfinite(p.rate_c_per_min) && p.rate_c_per_min > 0.0 && p.rate_c_per_min <= 1000.0))
    return "thermal: the rate must be in (0, 1000] degC/min";
  if (p.kind == ThermalProfile::Kind::kCycle && !(p.cycles >= 1 && p.cycles <= 10000)) return "thermal: cycles must be 1..10000";
  if (p.kind == ThermalProfile::Kind::kTable) {
    if (p.table_t_s.size() < 2 || p.table_t_s.size() != p.table_temp_c.size()) return "thermal: the table needs >= 2 rows of t_s, temp_c";
    for (size_t r = 0; r < p.table_t_s.size(); ++r)
      if (!temperature_ok(p.table_temp_c[r]) || !std::isfinite(p.table_t_s[r]) || (r > 0 && !(p.table_t_s[r] > p.table_t_s[r - 1])))
        return "thermal: table row " + std::to_string(r + 1) + " needs an increasing t_s and a temperature in [-150, 200] degC";
  }
  for (size_t i = 0; i < s.gyros.size(); ++i) {
    const GyroThermalSpec& g = s.gyros[i].thermal;
    for (size_t c = 0; c < 3; ++c)
      if (!(std::abs(g.bias_dps_per_c[c]) <= 10.0 && std::abs(g.bias_dps_per_c2[c]) <= 1.0 && std::abs(g.scale_ppm_per_c[c]) <= 1e4 &&
            g.hysteresis_dps[c] >= 0.0 && g.hysteresis_dps[c] <= 100.0))
        return "gyros[" + std::to_string(i) + "].thermal: |bias_dps_per_c| <= 10, |bias_dps_per_c2| <= 1, |scale_ppm_per_c| <= 1e4 "
               "and hysteresis_dps in [0, 100]";
    if (!(g.lag_s >= 0.0 && g.lag_s <= 1e5 && g.element_lag_s >= 0.0 && g.element_lag_s <= 1e5 && std::abs(g.self_heating_c) <= 50.0))
      return "gyros[" + std::to_string(i) + "].thermal: lag_s and element_lag_s must be in [0, 1e5] s, |self_heating_c| <= 50 degC";
  }
  return {};
}

/// One motion segment; the message names motion[j].
std::string validate_motion(const MotionSegment& m, std::size_t j) {
  const std::string at = "motion[" + std::to_string(j) + "]";
  if (!(std::isfinite(m.duration_s) && m.duration_s >= 0.0) || !std::isfinite(m.amplitude_dps) ||
      !std::isfinite(m.frequency_hz) || m.frequency_hz < 0.0 || m.axes_mask == 0 || m.axes_mask > 7)
    return at + ": duration, amplitude, frequency or axes out of range";
  if (is_posed(m.kind) &&
      !(m.poses >= 1 && m.poses <= 100000 && m.dwell_s > 0.0 && m.turn_s > 0.0 && std::isfinite(m.dwell_s) &&
        std::isfinite(m.turn_s) && std::isfinite(m.turn_deg) && std::abs(m.turn_deg) <= 360.0))
    return at + ": positions needs 1..100000 poses, dwell_s > 0, turn_s > 0 and |turn_deg| <= 360";
  if (m.kind == MotionKind::kSteps && !(m.step_period_s > 0.0)) return at + ".step_period_s must be > 0";
  if (m.kind != MotionKind::kTable) return {};
  if (m.table_t_s.size() < 2 || m.table_t_s.size() != m.table_rate_dps.size())
    return at + ": the turntable table needs >= 2 rows of t_s, rate_dps";
  for (size_t r = 1; r < m.table_t_s.size(); ++r)
    if (!(m.table_t_s[r] > m.table_t_s[r - 1])) return at + ": turntable t_s must increase (row " + std::to_string(r + 1) + ")";
  return {};
}

}  // namespace

std::string validate(const SimulationSpec& s) {
  if (std::string err = validate_array(s); !err.empty()) return err;
  for (size_t i = 0; i < s.gyros.size(); ++i)
    if (std::string err = validate_gyro(s.gyros[i], i); !err.empty()) return err;
  for (size_t j = 0; j < s.motion.size(); ++j)
    if (std::string err = validate_motion(s.motion[j], j); !err.empty()) return err;
  return validate_thermal(s);
}

std::vector<double> LowPassSpec::impulse_response(double dt_s) const {
  if (kind == Kind::kBartlett) {
    // A moving average of `taps` convolved with itself: weights 1, 2, ..., taps, ..., 2, 1.
    std::vector<double> h(static_cast<size_t>(2 * taps - 1));
    for (int j = 0; j < 2 * taps - 1; ++j) h[static_cast<size_t>(j)] = static_cast<double>(std::min(j + 1, 2 * taps - 1 - j)) / (static_cast<double>(taps) * taps);
    return h;
  }
  if (kind == Kind::kNone) return {1.0};
  const double a = std::exp(-2.0 * std::numbers::pi * cutoff_hz * dt_s);
  std::vector<double> h;
  for (double w = 1.0 - a; w > 1e-12 * (1.0 - a) && h.size() < 1000000; w *= a) h.push_back(w);
  return h;
}

LowPassFilter::LowPassFilter(const LowPassSpec& spec, double dt_s) {
  if (spec.kind == LowPassSpec::Kind::kFirstOrder) a_ = std::exp(-2.0 * std::numbers::pi * spec.cutoff_hz * dt_s);
  else h_ = spec.impulse_response(dt_s);
  history_.assign(h_.size(), 0.0);
}

double LowPassFilter::step(double x) {
  if (!started_) {
    std::fill(history_.begin(), history_.end(), x);
    y_ = x;
    started_ = true;
  }
  if (h_.empty()) return y_ = a_ * y_ + (1.0 - a_) * x;
  std::rotate(history_.rbegin(), history_.rbegin() + 1, history_.rend());
  history_.front() = x;
  double y = 0.0;
  for (size_t j = 0; j < h_.size(); ++j) y += h_[j] * history_[j];
  return y;
}

ArraySimulator::ArraySimulator(SimulationSpec spec) : spec_(std::move(spec)), normal_(spec_.seed) {
  if (const std::string err = validate(spec_); !err.empty()) throw_bad_input(err);
  n_ = static_cast<int>(spec_.gyros.size());
  dt_s_ = 1.0 / spec_.rate_hz;
  total_ = static_cast<long long>(std::llround(spec_.duration_s * spec_.rate_hz));
  bank_ = bias_instability_bank(spec_.bias_corr_time_min_s, spec_.bias_corr_time_max_s);
  white_chol_ = correlation_cholesky(spec_.rho_white, n_);
  bias_chol_ = correlation_cholesky(spec_.rho_bias, n_);
  const size_t comps = bank_.corr_time_s.size();
  gm_phi_.resize(comps);
  gm_drive_.resize(3 * comps * static_cast<size_t>(n_));
  for (const GyroNoiseSpec& g : spec_.gyros) {
    chip_from_board_.push_back(chip_from_board(g));
    std::array<std::pair<size_t, double>, 3> reads{};
    for (int a = 0; a < 3; ++a)
      for (int c = 0; c < 3; ++c)
        if (g.mounting(a, c) != 0.0) reads[static_cast<size_t>(a)] = {static_cast<size_t>(c), g.mounting(a, c)};
    chip_axis_.push_back(reads);
  }
  if (spec_.thermal.enabled()) {
    // A cold start: every chip at the board's temperature, warming by its self-heating.
    chip_c_.assign(static_cast<size_t>(n_), spec_.thermal.temperature_c(0.0));
    element_c_ = chip_c_;
    reading_c_ = chip_c_;
    rising_.assign(static_cast<size_t>(n_), 0);
  }
  if (spec_.lowpass.enabled()) lowpass_.assign(3 * static_cast<size_t>(n_), LowPassFilter(spec_.lowpass, dt_s_));
  gm_state_.assign(3 * comps * static_cast<size_t>(n_), 0.0);
  rw_state_.assign(3 * static_cast<size_t>(n_), 0.0);
  for (size_t c = 0; c < comps; ++c) {
    gm_phi_[c] = std::exp(-dt_s_ / bank_.corr_time_s[c]);
    for (int i = 0; i < n_; ++i) {
      // Start each process in its stationary distribution.
      for (size_t a = 0; a < 3; ++a) {
        const size_t chip = chip_axis_[static_cast<size_t>(i)][a].first;
        const double sigma = bank_.sigma_per_unit_b * spec_.gyros[static_cast<size_t>(i)].bias_instability_deg_per_h[chip] *
                             kDegPerHourToDps;
        const size_t at = (a * comps + c) * static_cast<size_t>(n_) + static_cast<size_t>(i);
        gm_drive_[at] = sigma * std::sqrt(1.0 - gm_phi_[c] * gm_phi_[c]);
        gm_state_[at] = sigma * normal_.next();
      }
    }
  }
}

double ThermalProfile::temperature_c(double t_s) const {
  const double leg_s = std::abs(to_c - from_c) / rate_c_per_min * 60.0;
  switch (kind) {
    case Kind::kNone:
    case Kind::kSoak:
      return from_c;
    case Kind::kRamp:
      return leg_s == 0.0 || t_s >= leg_s ? to_c : from_c + (to_c - from_c) * std::max(0.0, t_s) / leg_s;
    case Kind::kCycle: {
      if (leg_s == 0.0 || t_s >= 2.0 * leg_s * cycles || t_s <= 0.0) return from_c;
      const double phase = std::fmod(t_s, 2.0 * leg_s);
      return phase < leg_s ? from_c + (to_c - from_c) * phase / leg_s : to_c - (to_c - from_c) * (phase - leg_s) / leg_s;
    }
    case Kind::kTable: {
      if (t_s <= table_t_s.front()) return table_temp_c.front();
      if (t_s >= table_t_s.back()) return table_temp_c.back();
      const size_t r = static_cast<size_t>(std::upper_bound(table_t_s.begin(), table_t_s.end(), t_s) - table_t_s.begin());
      const double f = (t_s - table_t_s[r - 1]) / (table_t_s[r] - table_t_s[r - 1]);
      return table_temp_c[r - 1] + f * (table_temp_c[r] - table_temp_c[r - 1]);
    }
  }
  return from_c;
}

void ArraySimulator::step_temperatures(double t_s) {
  const double board_c = spec_.thermal.temperature_c(t_s);
  auto alpha = [&](double lag_s) { return lag_s > 0.0 ? -std::expm1(-dt_s_ / lag_s) : 1.0; };
  for (size_t i = 0; i < static_cast<size_t>(n_); ++i) {
    const GyroThermalSpec& g = spec_.gyros[i].thermal;
    chip_c_[i] += alpha(g.lag_s) * (board_c + g.self_heating_c - chip_c_[i]);
    const double before = element_c_[i];
    element_c_[i] += alpha(g.element_lag_s) * (chip_c_[i] - element_c_[i]);
    if (element_c_[i] > before) rising_[i] = 1;
    else if (element_c_[i] < before) rising_[i] = -1;
    reading_c_[i] = std::round((chip_c_[i] + spec_.temperature_noise_c * normal_.next()) * 100.0) / 100.0;
  }
}

double ArraySimulator::truth_rate(double t_s, int axis) const {
  double rate = 0.0;
  double start = 0.0;
  for (const MotionSegment& seg : spec_.motion) {
    const bool last = &seg == &spec_.motion.back();
    const double duration = segment_duration(seg);
    if (duration == 0.0 || t_s < start + duration || last) {
      const bool driven = is_posed(seg.kind) ? positions_axis(seg, t_s - start) == axis : ((seg.axes_mask >> axis) & 1u) != 0;
      if (driven) rate = segment_rate(seg, t_s - start);
      break;
    }
    start += duration;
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
    throw_bad_input("measured_dps must hold 3 * N values");
  t_s = static_cast<double>(k_) * dt_s_;
  if (spec_.clock_jitter_s > 0.0) t_s += std::clamp(spec_.clock_jitter_s * normal_.next(), -0.45 * dt_s_, 0.45 * dt_s_);
  const size_t comps = bank_.corr_time_s.size();
  const size_t n = static_cast<size_t>(n_);
  std::array<double, kMaxGyros> e{}, white{}, drive{};
  for (int a = 0; a < 3; ++a) truth_dps[static_cast<size_t>(a)] = truth_rate(t_s, a);
  const Eigen::Map<const Eigen::Vector3d> truth(truth_dps.data());
  const bool thermal = spec_.thermal.enabled();
  if (thermal) step_temperatures(t_s);
  for (int a = 0; a < 3; ++a) {
    for (size_t i = 0; i < n; ++i) e[i] = normal_.next();
    correlate(white_chol_, n_, e.data(), white.data());
    double* gm = &gm_state_[static_cast<size_t>(a) * comps * n];
    const double* gm_drive = &gm_drive_[static_cast<size_t>(a) * comps * n];
    for (size_t c = 0; c < comps; ++c) {
      for (size_t i = 0; i < n; ++i) e[i] = normal_.next();
      correlate(bias_chol_, n_, e.data(), drive.data());
      for (size_t i = 0; i < n; ++i)
        gm[c * n + i] = gm_phi_[c] * gm[c * n + i] + gm_drive[c * n + i] * drive[i];
    }
    for (size_t i = 0; i < n; ++i) e[i] = normal_.next();
    correlate(bias_chol_, n_, e.data(), drive.data());
    for (size_t i = 0; i < n; ++i) {
      // The noise states are the board axis's; chip axis c reads board axis a with sign s, so
      // the correlations across gyros hold in the board frame, as the fusion models them.
      const GyroNoiseSpec& g = spec_.gyros[i];
      const auto [c, s] = chip_axis_[i][static_cast<size_t>(a)];
      double& rw = rw_state_[static_cast<size_t>(a) * n + i];
      double bias = g.bias_dps[c] + s * rw;
      for (size_t j = 0; j < comps; ++j) bias += s * gm[j * n + i];
      double rate = nonlinear_rate(g, c, chip_rate(chip_from_board_[i], c, truth));
      if (thermal) {
        const GyroThermalSpec& th = g.thermal;
        const double x = element_c_[i] - spec_.thermal_reference_c;
        bias += x * (th.bias_dps_per_c[c] + x * th.bias_dps_per_c2[c]) + 0.5 * th.hysteresis_dps[c] * rising_[i];
        rate *= 1.0 + th.scale_ppm_per_c[c] * 1e-6 * x;
      }
      double y = rate + bias + s * white_sigma_dps(g.arw_deg_per_sqrt_h[c], dt_s_) * white[i];
      if (!lowpass_.empty()) y = lowpass_[c * n + i].step(y);
      if (spec_.lsb_dps > 0.0) y = std::round(y / spec_.lsb_dps) * spec_.lsb_dps;
      measured_dps[c * n + i] = y;
      rw += rrw_dps_per_sqrt_s(g.rrw_deg_per_h_per_sqrt_h[c]) * std::sqrt(dt_s_) * drive[i];
    }
  }
  ++k_;
  return true;
}

namespace {
/// A board axis's variance from its chip axes': sum_c M(a, c)^2 v_c; a signed permutation
/// picks one chip axis exactly, a general matrix drops the cross-axis covariance.
double board_variance(const Mounting& m, int a, const std::array<double, 3>& chip_var) {
  double v = 0.0;
  for (int c = 0; c < 3; ++c) v += m(a, c) * m(a, c) * chip_var[static_cast<size_t>(c)];
  return v;
}

/// The chip-axis white variance, bias increment variance and initial bias variance of one gyro.
struct ChipAxisModel {
  std::array<double, 3> white_dps2{}, q_bias_dps2{}, p0_bias_dps2{};
};

ChipAxisModel chip_axis_model(const GyroNoiseSpec& g, const GaussMarkovBank& bank, double dt_s, double lsb_dps) {
  ChipAxisModel out;
  for (size_t c = 0; c < 3; ++c) {
    const double sw = white_sigma_dps(g.arw_deg_per_sqrt_h[c], dt_s);
    // Quantisation adds uniform noise of variance lsb^2 / 12.
    out.white_dps2[c] = sw * sw + lsb_dps * lsb_dps / 12.0;
    const double k = rrw_dps_per_sqrt_s(g.rrw_deg_per_h_per_sqrt_h[c]);
    double q = k * k * dt_s;
    double gm_var = 0.0;
    for (double t : bank.corr_time_s) {
      const double s = bank.sigma_per_unit_b * g.bias_instability_deg_per_h[c] * kDegPerHourToDps;
      q += s * s * (1.0 - std::exp(-2.0 * dt_s / t));  // GM increment variance per step
      gm_var += s * s;
    }
    out.q_bias_dps2[c] = q;
    out.p0_bias_dps2[c] = g.bias_dps[c] * g.bias_dps[c] + gm_var;
  }
  return out;
}

/// The polynomial part of the chips' thermal terms in the board frame: board axis a reads chip
/// axis c with sign s, so its coefficients are s times chip axis c's. The hysteresis and the
/// scale-factor change have no place in the model.
ThermalModel true_thermal_model(const SimulationSpec& spec) {
  ThermalModel t;
  t.reference_c = spec.thermal_reference_c;
  for (const GyroNoiseSpec& g : spec.gyros) {
    t.lag_s.push_back(g.thermal.element_lag_s);
    for (int a = 0; a < 3; ++a)
      for (int c = 0; c < 3; ++c)
        if (const double sign = g.mounting(a, c); sign != 0.0)
          t.coeff[static_cast<size_t>(a)].push_back(
              {sign * g.thermal.bias_dps_per_c[static_cast<size_t>(c)], sign * g.thermal.bias_dps_per_c2[static_cast<size_t>(c)], 0.0});
  }
  return t;
}

/// The rate model: a random walk whose increment variance matches the motion's.
void fit_rate_model(const ArraySimulator& sim, long long total, ArrayModel& m) {
  double sum_sq = 0.0;
  long long count = 0;
  const double dt = sim.dt_s();
  const long long stride = std::max(1LL, total / 200000);
  for (long long k = 0; k + stride < total; k += stride) {
    const double t = static_cast<double>(k) * dt;
    for (int a = 0; a < 3; ++a) {
      const double d = sim.truth_rate(t + dt, a) - sim.truth_rate(t, a);
      sum_sq += d * d;
      ++count;
    }
  }
  m.rate_ar_coeff = 1.0;
  m.q_rate_dps2 = std::max(count > 0 ? sum_sq / static_cast<double>(count) : 0.0, 1e-10);
  const double w0 = std::max({std::abs(sim.truth_rate(0.0, 0)), std::abs(sim.truth_rate(0.0, 1)), std::abs(sim.truth_rate(0.0, 2))});
  m.p0_rate_dps2 = 1.0 + w0 * w0;
}
}  // namespace

BoardModel ArraySimulator::true_model() const {
  ArrayModel common;
  common.dt_s = dt_s_;
  common.rho_white = spec_.rho_white;
  common.rho_bias = spec_.rho_bias;
  fit_rate_model(*this, total_, common);
  BoardModel b = BoardModel::uniform(common);
  for (const GyroNoiseSpec& g : spec_.gyros) {
    const ChipAxisModel chip = chip_axis_model(g, bank_, dt_s_, spec_.lsb_dps);
    for (int a = 0; a < 3; ++a) {
      ArrayModel& m = b.axis[static_cast<size_t>(a)];
      m.sigma_dps.push_back(std::sqrt(board_variance(g.mounting, a, chip.white_dps2)));
      m.q_bias_dps2.push_back(std::max(board_variance(g.mounting, a, chip.q_bias_dps2), 1e-14));
      m.p0_bias_dps2.push_back(std::max(board_variance(g.mounting, a, chip.p0_bias_dps2), 1e-8));
    }
  }
  if (spec_.thermal.enabled()) b.thermal = true_thermal_model(spec_);
  const bool aligned = std::all_of(spec_.gyros.begin(), spec_.gyros.end(), [](const GyroNoiseSpec& g) { return g.mounting == Mounting::Identity(); });
  if (!aligned)
    for (const GyroNoiseSpec& g : spec_.gyros) b.mounting.push_back(g.mounting);
  return b;
}

}  // namespace gyrofuse::core
