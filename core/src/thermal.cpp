#include "gyrofuse/core/thermal.hpp"

#include "gyrofuse/core/simulator.hpp"

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <limits>
#include <sstream>
#include <utility>

#include "gyrofuse/base/error.hpp"
#include "gyrofuse/core/tasks.hpp"

namespace gyrofuse::core {

namespace {
constexpr double kNan = std::numeric_limits<double>::quiet_NaN();
constexpr int kParams = kMaxThermalDegree + 2;  ///< c0..c3 and h
constexpr int kHysteresis = kMaxThermalDegree + 1;
using ParamMatrix = Eigen::Matrix<double, kParams, kParams>;
using ParamVector = Eigen::Matrix<double, kParams, 1>;
}  // namespace

std::string validate(const ThermalModel& m, int gyros) {
  std::ostringstream err;
  if (!(std::isfinite(m.reference_c) && std::abs(m.reference_c) <= 200.0))
    err << "thermal.reference_c must be in [-200, 200] degC, got " << m.reference_c;
  else if (m.gyro_count() != gyros)
    err << "thermal.lag_s must list " << gyros << " gyros, got " << m.gyro_count();
  else if (std::any_of(m.lag_s.begin(), m.lag_s.end(), [](double v) { return !(std::isfinite(v) && v >= 0.0 && v <= 1e6); }))
    err << "thermal.lag_s must be in [0, 1e6] s";
  for (size_t a = 0; a < 3 && err.tellp() == 0 && m.has_scale(); ++a)
    if (static_cast<int>(m.scale_ppm_per_c[a].size()) != gyros)
      err << "thermal scale_ppm_per_c of axis " << "xyz"[a] << " must list " << gyros << " gyros, got " << m.scale_ppm_per_c[a].size();
    else if (std::any_of(m.scale_ppm_per_c[a].begin(), m.scale_ppm_per_c[a].end(), [](double v) { return !(std::isfinite(v) && std::abs(v) <= 1e4); }))
      err << "thermal scale_ppm_per_c of axis " << "xyz"[a] << " must be finite and within +-1e4";
  for (size_t a = 0; a < 3 && err.tellp() == 0; ++a) {
    if (static_cast<int>(m.coeff[a].size()) != gyros) {
      err << "thermal coefficients of axis " << "xyz"[a] << " must list " << gyros << " gyros, got " << m.coeff[a].size();
      break;
    }
    for (const auto& c : m.coeff[a])
      if (std::any_of(c.begin(), c.end(), [](double v) { return !(std::isfinite(v) && std::abs(v) <= 1e3); })) {
        err << "thermal coefficients of axis " << "xyz"[a] << " must be finite and within +-1e3";
        break;
      }
  }
  return err.str();
}

ThermalModel transformed(const ThermalModel& model, std::span<const Eigen::Matrix3d> frame) {
  if (static_cast<int>(frame.size()) != model.gyro_count()) throw_bad_input("thermal: one frame matrix per gyro is needed");
  ThermalModel out = model;
  for (size_t i = 0; i < frame.size(); ++i)
    for (size_t a = 0; a < 3; ++a)
      for (size_t k = 0; k < kMaxThermalDegree; ++k) {
        double c = 0.0;
        for (size_t b = 0; b < 3; ++b) c += frame[i](static_cast<Eigen::Index>(a), static_cast<Eigen::Index>(b)) * model.coeff[b][i][k];
        out.coeff[a][i][k] = c;
      }
  if (model.has_scale())
    for (size_t i = 0; i < frame.size(); ++i)
      for (size_t a = 0; a < 3; ++a) {
        Eigen::Index nominal = 0;
        frame[i].row(static_cast<Eigen::Index>(a)).cwiseAbs().maxCoeff(&nominal);
        out.scale_ppm_per_c[a][i] = model.scale_ppm_per_c[static_cast<size_t>(nominal)][i];
      }
  return out;
}

ThermalLag::ThermalLag(std::span<const double> lag_s, double dt_s)
    : element_c_(lag_s.size(), kNan), last_c_(lag_s.size(), kNan) {
  for (double lag : lag_s) alpha_.push_back(lag > 0.0 ? -std::expm1(-dt_s / lag) : 1.0);
}

std::span<const double> ThermalLag::step(std::span<const double> reading_c) {
  for (size_t i = 0; i < alpha_.size(); ++i) {
    const double r = reading_c[i];
    if (std::isfinite(r)) last_c_[i] = r;
    if (!std::isfinite(element_c_[i])) element_c_[i] = last_c_[i];
    else if (std::isfinite(last_c_[i])) element_c_[i] += alpha_[i] * (last_c_[i] - element_c_[i]);
  }
  return element_c_;
}

std::span<const double> ThermalLag::hold() { return step(std::span<const double>(last_c_)); }

void ThermalCompensator::apply(std::span<double> row, std::span<const double> temps_c, int axes) {
  const std::span<const double> element = lag_.step(temps_c);
  const size_t n = element.size();
  for (size_t i = 0; i < n; ++i) {
    if (!std::isfinite(element[i])) continue;
    const double t = static_cast<float>(element[i]);
    for (size_t a = 0; a < static_cast<size_t>(axes); ++a)
      row[a * n + i] = compensated_dps(model_, static_cast<int>(a), static_cast<int>(i), t, row[a * n + i]);
  }
}

void compensate_thermal(const ThermalModel& model, std::span<const double> temps_c, const std::array<std::span<double>, 3>& rates_dps,
                        double dt_s, int gyros) {
  const size_t n = static_cast<size_t>(gyros), samples = temps_c.size() / std::max<size_t>(n, 1);
  const size_t axes = rates_dps[1].empty() && rates_dps[2].empty() ? 1 : 3;
  if (model.gyro_count() != gyros || temps_c.size() != samples * n ||
      std::any_of(rates_dps.begin(), rates_dps.begin() + static_cast<std::ptrdiff_t>(axes), [&](std::span<double> r) { return r.size() != samples * n; }))
    throw_bad_input("compensate_thermal: the model, temperatures and rates must have the same gyros and samples");
  ThermalCompensator compensator(model, dt_s);
  std::vector<double> row(axes * n);
  for (size_t k = 0; k < samples; ++k) {
    for (size_t a = 0; a < axes; ++a) std::copy_n(rates_dps[a].begin() + static_cast<std::ptrdiff_t>(k * n), n, row.begin() + static_cast<std::ptrdiff_t>(a * n));
    compensator.apply(row, temps_c.subspan(k * n, n), static_cast<int>(axes));
    for (size_t a = 0; a < axes; ++a) std::copy_n(row.begin() + static_cast<std::ptrdiff_t>(a * n), n, rates_dps[a].begin() + static_cast<std::ptrdiff_t>(k * n));
  }
}

double ThermalChannelFit::coeff_1sigma(int k) const { return std::sqrt(std::max(0.0, cov(k, k))); }

std::pair<double, double> ThermalChannelFit::predict(double temp_c, double reference_c) const {
  const double x = temp_c - reference_c;
  ParamVector g = ParamVector::Zero();
  double p = 1.0, mean = 0.0;
  for (int k = 0; k <= degree; ++k, p *= x) {
    g(k) = p;
    mean += coeff[static_cast<size_t>(k)] * p;
  }
  return {mean, std::sqrt(std::max(0.0, (g.transpose() * cov * g)(0, 0)))};
}

namespace {
/// The largest of a value over the fitted gyros' axes; 0 when none was fitted.
template <typename Get>
double largest_over_fitted(const std::vector<ThermalGyroFit>& gyros, Get get) {
  double v = 0.0;
  for (const auto& g : gyros)
    if (g.fitted)
      for (const auto& a : g.axis) v = std::max(v, get(a));
  return v;
}
}  // namespace

double ThermalFit::max_sensitivity_dps_per_c() const {
  return largest_over_fitted(gyro, [](const ThermalChannelFit& a) { return a.sensitivity_dps_per_c; });
}
double ThermalFit::max_hysteresis_dps() const {
  return largest_over_fitted(gyro, [](const ThermalChannelFit& a) { return std::abs(a.hysteresis_dps); });
}
double ThermalFit::max_residual_dps() const {
  return largest_over_fitted(gyro, [](const ThermalChannelFit& a) { return a.residual_rms_dps; });
}

namespace {

/// Samples [first, last) of one window, and its mean rates per axis and gyro.
struct WindowSpan {
  size_t first = 0, last = 0;
  std::vector<double> rate_dps;  ///< [a * N + i]
};

/// The windows: each rest cut into whole windows from its start, rests that touch as one.
std::vector<WindowSpan> rest_windows(const ThermalSamples& in, const std::vector<StaticSegment>& rests, size_t width) {
  const size_t n = static_cast<size_t>(in.gyros);
  std::vector<WindowSpan> out;
  std::vector<double> rows;
  for (size_t r = 0; r < rests.size();) {
    const size_t first = rests[r].first;
    size_t last = rests[r].last;
    for (++r; r < rests.size() && rests[r].first == last; ++r) last = rests[r].last;
    for (size_t w = first; w + width <= last; w += width) {
      WindowSpan s{w, w + width, std::vector<double>(3 * n, 0.0)};  // an axis not given stays 0
      for (size_t a = 0; a < static_cast<size_t>(in.axes); ++a) {
        in.rows_dps(static_cast<int>(a), w, width, rows);
        for (size_t i = 0; i < n; ++i) {
          double sum = 0.0;
          size_t count = 0;
          for (size_t j = 0; j < width; ++j)
            if (const double v = rows[j * n + i]; std::isfinite(v)) sum += v, ++count;
          s.rate_dps[a * n + i] = 2 * count >= width ? sum / static_cast<double>(count) : kNan;
        }
      }
      out.push_back(std::move(s));
    }
  }
  return out;
}

/// One gyro's temperature readings in order of their samples, read a block at a time.
class TemperatureCursor {
 public:
  TemperatureCursor(const ThermalSamples& in, int gyro) : in_(in), gyro_(gyro) {}
  /// The reading of sample k, k not below the last one asked for.
  double at(size_t k) {
    if (k >= first_ + block_.size()) {
      first_ = k;
      in_.temperature_c(gyro_, k, std::min(kBlock, in_.count - k), block_);
    }
    return block_[k - first_];
  }

 private:
  static constexpr size_t kBlock = 65536;
  const ThermalSamples& in_;
  int gyro_;
  size_t first_ = 0;
  std::vector<double> block_;
};

/// Gyro i's windows with the element temperature for each of `lags`, in one pass over its
/// temperatures: a filter per lag, each with the arithmetic it has alone. Windows without a
/// reading or a rate are left out.
std::vector<std::vector<ThermalWindow>> gyro_windows(const ThermalSamples& in, const std::vector<WindowSpan>& spans, int i,
                                                     std::span<const double> lags, double dt_s) {
  const size_t n = static_cast<size_t>(in.gyros), gi = static_cast<size_t>(i), lag_count = lags.size();
  ThermalLag filter(lags, dt_s);
  TemperatureCursor temps(in, i);
  std::vector<double> reading(lag_count);
  const auto step = [&](size_t k) {
    std::fill(reading.begin(), reading.end(), temps.at(k));
    return filter.step(reading);
  };
  std::vector<std::vector<ThermalWindow>> out(lag_count);
  std::vector<double> sum(lag_count), first_half(lag_count), second_half(lag_count);
  size_t k = 0;
  for (const WindowSpan& s : spans) {
    for (; k < s.first; ++k) (void)step(k);
    std::fill(sum.begin(), sum.end(), 0.0);
    std::fill(first_half.begin(), first_half.end(), 0.0);
    std::fill(second_half.begin(), second_half.end(), 0.0);
    const size_t half = (s.last - s.first) / 2;
    for (; k < s.last; ++k) {
      const std::span<const double> e = step(k);
      std::vector<double>& part = k < s.first + half ? first_half : second_half;
      for (size_t l = 0; l < lag_count; ++l) sum[l] += e[l], part[l] += e[l];
    }
    for (size_t l = 0; l < lag_count; ++l) {
      ThermalWindow w;
      w.t_s = (static_cast<double>(s.first + s.last) / 2.0) * dt_s;
      w.element_c = sum[l] / static_cast<double>(s.last - s.first);
      for (size_t a = 0; a < 3; ++a) w.rate_dps[a] = s.rate_dps[a * n + gi];
      if (!std::isfinite(w.element_c) || !std::isfinite(w.rate_dps[0] + w.rate_dps[1] + w.rate_dps[2])) continue;
      // A window counts as rising or falling when its halves differ by 0.05 degC per minute.
      const double change = (second_half[l] - first_half[l]) / static_cast<double>(half);
      const double dead_band = 0.05 * (static_cast<double>(s.last - s.first) * dt_s / 60.0) / 2.0;
      w.direction = change > dead_band ? 1 : change < -dead_band ? -1 : 0;
      out[l].push_back(w);
    }
  }
  return out;
}

/// Allan variance of a series of window means (the residuals) over m consecutive windows.
double window_avar(const Eigen::VectorXd& e, Eigen::Index m) {
  double sum = 0.0;
  Eigen::Index count = 0;
  for (Eigen::Index k = 0; k + 2 * m <= e.size(); ++k, ++count) sum += std::pow(e.segment(k + m, m).mean() - e.segment(k, m).mean(), 2);
  return count > 0 ? 0.5 * sum / static_cast<double>(count) : kNan;
}

/// Covariance of two window means (length W, starts D >= W apart, or D = 0 for the variance)
/// of a first-order Gauss-Markov process of variance var and time constant T.
double gauss_markov_window_cov(double var, double t, double w, double d) {
  const double r = w / t;
  if (d == 0.0) return var * 2.0 * (r - 1.0 + std::exp(-r)) / (r * r);
  return var * std::exp(-(d - w) / t) * std::pow(-std::expm1(-r), 2) / (r * r);
}

/// The covariance of the windows' errors from the residuals' noise: white noise plus a bias
/// instability (IEEE Std 952 flicker floor, as the sum of Gauss-Markov processes of
/// bias_instability_bank over [W, the test's span], where a wander moves the fitted slope most)
/// whose levels fit the residuals' Allan variance over 1, 2, 4 and 8 windows,
/// AVAR(tau) = a / tau + (0.664 B)^2. Those short taus are where the polynomial absorbs little
/// of the wander; the long taus, which it absorbs, the model supplies.
Eigen::MatrixXd window_noise_covariance(const Eigen::VectorXd& e, const std::vector<ThermalWindow>& w, double window_s) {
  Eigen::Matrix<double, 4, 2> design;
  Eigen::Vector4d avar;
  for (int j = 0; j < 4; ++j) {
    const Eigen::Index m = Eigen::Index{1} << j;
    design(j, 0) = 1.0 / (static_cast<double>(m) * window_s);
    design(j, 1) = 1.0;
    avar(j) = window_avar(e, m);
  }
  Eigen::Vector2d level = Eigen::Vector2d::Zero();
  if (avar.allFinite()) level = (design.transpose() * design).ldlt().solve(design.transpose() * avar).cwiseMax(0.0);
  const Eigen::Index n = e.size();
  Eigen::MatrixXd sigma = Eigen::MatrixXd::Identity(n, n) * (level(0) / window_s);
  const double b = std::sqrt(level(1)) / 0.664;
  if (b > 0.0) {
    const double span = std::max(w.back().t_s - w.front().t_s, window_s);
    const GaussMarkovBank bank = bias_instability_bank(window_s, span);
    const double var = std::pow(bank.sigma_per_unit_b * b, 2);
    for (Eigen::Index j = 0; j < n; ++j)
      for (Eigen::Index k = 0; k < n; ++k) {
        const double d = std::abs(w[static_cast<size_t>(j)].t_s - w[static_cast<size_t>(k)].t_s);
        for (double t : bank.corr_time_s) sigma(j, k) += gauss_markov_window_cov(var, t, window_s, d < 0.5 * window_s ? 0.0 : d);
      }
  }
  return sigma;
}

/// Least squares of one degree (and the hysteresis column when `with_h`) in the scaled variable
/// u = x / scale; false when the normal matrix is singular or too few windows.
struct DegreeFit {
  Eigen::MatrixXd x, inv;  ///< the design and (X^T X)^-1
  Eigen::VectorXd beta, e;
  std::array<int, kParams> slot{};  ///< column -> c0..c3, h
  double rss = 0.0;
  int params = 0;
};
bool fit_degree(const std::vector<ThermalWindow>& w, int axis, int degree, bool with_h, double reference_c, double scale,
                DegreeFit& out) {
  const int p = degree + 1 + (with_h ? 1 : 0);
  const int rows = static_cast<int>(w.size());
  if (rows < p + 2) return false;
  out.x.resize(rows, p);
  Eigen::VectorXd y(rows);
  for (int r = 0; r < rows; ++r) {
    const double u = (w[static_cast<size_t>(r)].element_c - reference_c) / scale;
    double power = 1.0;
    for (int k = 0; k <= degree; ++k, power *= u) out.x(r, k) = power;
    if (with_h) out.x(r, p - 1) = 0.5 * w[static_cast<size_t>(r)].direction;
    y(r) = w[static_cast<size_t>(r)].rate_dps[static_cast<size_t>(axis)];
  }
  const Eigen::LDLT<Eigen::MatrixXd> ldlt(out.x.transpose() * out.x);
  if (ldlt.info() != Eigen::Success || !ldlt.isPositive() || ldlt.rcond() < 1e-12) return false;
  out.beta = ldlt.solve(out.x.transpose() * y);
  out.e = y - out.x * out.beta;
  out.inv = ldlt.solve(Eigen::MatrixXd::Identity(p, p));
  out.rss = out.e.squaredNorm();
  out.params = p;
  for (int k = 0; k <= degree; ++k) out.slot[static_cast<size_t>(k)] = k;
  if (with_h) out.slot[static_cast<size_t>(p - 1)] = kHysteresis;
  return true;
}

/// The coefficients' covariance in the fixed layout c0..c3, h: the sandwich
/// (X^T X)^-1 X^T S X (X^T X)^-1 with the windows' noise covariance S, never below the
/// least-squares s^2 (X^T X)^-1.
ParamMatrix coefficient_covariance(const DegreeFit& f, const std::vector<ThermalWindow>& w, double window_s) {
  const Eigen::MatrixXd sandwich = f.inv * f.x.transpose() * window_noise_covariance(f.e, w, window_s) * f.x * f.inv;
  const Eigen::VectorXd ols = f.inv.diagonal() * (f.rss / static_cast<double>(f.x.rows() - f.params));
  const double widen = std::max(1.0, (ols.array() / sandwich.diagonal().array().max(1e-300)).maxCoeff());
  ParamMatrix cov = ParamMatrix::Zero();
  for (int r = 0; r < f.params; ++r)
    for (int c = 0; c < f.params; ++c) cov(f.slot[static_cast<size_t>(r)], f.slot[static_cast<size_t>(c)]) = widen * sandwich(r, c);
  return cov;
}

/// Back from u = x / scale to x: c_k = beta_k / scale^k.
void unscale(ThermalChannelFit& f, const DegreeFit& d, const ParamMatrix& cov, double scale) {
  ParamVector beta = ParamVector::Zero(), factor = ParamVector::Ones();
  for (int r = 0; r < d.params; ++r) beta(d.slot[static_cast<size_t>(r)]) = d.beta(r);
  for (int k = 1; k <= kMaxThermalDegree; ++k) factor(k) = factor(k - 1) / scale;
  for (int k = 0; k <= kMaxThermalDegree; ++k) f.coeff[static_cast<size_t>(k)] = beta(k) * factor(k);
  f.cov = factor.asDiagonal() * cov * factor.asDiagonal();
  f.hysteresis_dps = beta(kHysteresis);
  f.hysteresis_1sigma_dps = std::sqrt(std::max(0.0, cov(kHysteresis, kHysteresis)));
}

/// One channel: the degree with the least BIC, then its statistics over the range.
ThermalChannelFit fit_channel(const std::vector<ThermalWindow>& w, int axis, const ThermalFitOptions& o, bool with_h, double lo,
                              double hi, bool with_covariance) {
  const double scale = std::max({std::abs(lo - o.reference_c), std::abs(hi - o.reference_c), 1.0});
  const double n = static_cast<double>(w.size());
  ThermalChannelFit best;
  best.bic.fill(std::numeric_limits<double>::infinity());
  DegreeFit chosen;
  bool any = false;
  for (int d = 0; d <= o.max_degree; ++d) {
    DegreeFit f;
    if (!fit_degree(w, axis, d, with_h, o.reference_c, scale, f)) continue;
    best.bic[static_cast<size_t>(d)] = n * std::log(std::max(f.rss, 1e-300) / n) + f.params * std::log(n);
    if (!any || best.bic[static_cast<size_t>(d)] < best.bic[static_cast<size_t>(best.degree)]) {
      best.degree = d;
      chosen = f;
      any = true;
    }
  }
  if (!any) return best;
  unscale(best, chosen, with_covariance ? coefficient_covariance(chosen, w, o.window_s) : ParamMatrix::Zero(), scale);
  double mean = 0.0;
  for (const auto& x : w) mean += x.rate_dps[static_cast<size_t>(axis)] / n;
  double raw = 0.0;
  for (const auto& x : w) raw += std::pow(x.rate_dps[static_cast<size_t>(axis)] - mean, 2);
  best.raw_rms_dps = std::sqrt(raw / n);
  best.residual_rms_dps = std::sqrt(chosen.rss / n);
  double bmin = std::numeric_limits<double>::infinity(), bmax = -bmin;
  for (int s = 0; s <= 200; ++s) {
    const double b = best.predict(lo + (hi - lo) * s / 200.0, o.reference_c).first;
    bmin = std::min(bmin, b);
    bmax = std::max(bmax, b);
  }
  best.sensitivity_dps_per_c = (bmax - bmin) / (hi - lo);
  return best;
}

/// Both directions seen in at least two windows each, so that the hysteresis is estimable.
bool both_directions(const std::vector<ThermalWindow>& w) {
  int up = 0, down = 0;
  for (const auto& x : w) up += x.direction > 0, down += x.direction < 0;
  return up >= 2 && down >= 2;
}

/// The axes' fits of one gyro for one lag (the first `axes`: 1 for single-axis gyros, else 3;
/// the others keep a zero fit); the summed RSS at the highest degree ranks lags.
ThermalGyroFit fit_gyro_at_lag(std::vector<ThermalWindow> windows, double lag_s, const ThermalFitOptions& o, bool with_covariance,
                               int axes) {
  ThermalGyroFit g;
  g.lag_s = lag_s;
  g.windows = std::move(windows);
  if (g.windows.empty()) return g;
  const auto [lo, hi] = std::minmax_element(g.windows.begin(), g.windows.end(),
                                            [](const ThermalWindow& a, const ThermalWindow& b) { return a.element_c < b.element_c; });
  g.min_c = lo->element_c;
  g.max_c = hi->element_c;
  if (g.max_c - g.min_c < o.min_range_c || static_cast<int>(g.windows.size()) < o.max_degree + 4) return g;
  const bool with_h = both_directions(g.windows);
  for (int a = 0; a < axes; ++a) g.axis[static_cast<size_t>(a)] = fit_channel(g.windows, a, o, with_h, g.min_c, g.max_c, with_covariance);
  g.fitted = true;
  return g;
}

double lag_score(const ThermalGyroFit& g) {
  if (!g.fitted) return std::numeric_limits<double>::infinity();
  double rss = 0.0;
  for (const auto& a : g.axis) rss += a.residual_rms_dps * a.residual_rms_dps;
  return rss;
}

/// -2 ln L of the three axes' residuals, each Gaussian with its own level: sum_a n ln(RSS_a / n).
double profile_deviance(const ThermalGyroFit& g) {
  const double n = static_cast<double>(g.windows.size());
  double d = 0.0;
  for (const auto& a : g.axis) d += n * std::log(std::max(a.residual_rms_dps * a.residual_rms_dps, 1e-300));
  return d;
}

/// The lags either side of a lag at which add_lag_uncertainty reads the profile deviance: the
/// centre (one-sided near 0) and a step of 1 s + 5 % each way.
struct LagStencil {
  double step, centre;
  explicit LagStencil(double lag_s) : step(1.0 + 0.05 * lag_s), centre(std::max(lag_s, step)) {}
};

/// Adds the estimated lag's uncertainty to the coefficients' (the delta method): the lag's
/// 1-sigma from the curvature of the profile deviance over the fits at the stencil's three
/// lags, where a change of 1 is one sigma, and each coefficient's derivative by the lag from
/// the fits either side. A lag and a hysteresis both part rising from falling temperatures, so
/// the hysteresis's 1-sigma grows the most.
void add_lag_uncertainty(ThermalGyroFit& g, const ThermalGyroFit& lo, const ThermalGyroFit& mid, const ThermalGyroFit& hi) {
  const double step = LagStencil(g.lag_s).step;
  if (!lo.fitted || !mid.fitted || !hi.fitted) return;
  const double curvature = (profile_deviance(hi) - 2.0 * profile_deviance(mid) + profile_deviance(lo)) / (step * step);
  if (!(curvature > 0.0)) return;
  g.lag_1sigma_s = std::sqrt(2.0 / curvature);
  for (size_t a = 0; a < 3; ++a) {
    ParamVector grad;
    for (int k = 0; k <= kMaxThermalDegree; ++k)
      grad(k) = (hi.axis[a].coeff[static_cast<size_t>(k)] - lo.axis[a].coeff[static_cast<size_t>(k)]) / (2.0 * step);
    grad(kHysteresis) = (hi.axis[a].hysteresis_dps - lo.axis[a].hysteresis_dps) / (2.0 * step);
    ThermalChannelFit& c = g.axis[a];
    c.cov += g.lag_1sigma_s * g.lag_1sigma_s * grad * grad.transpose();
    c.hysteresis_1sigma_dps = std::sqrt(std::max(0.0, c.cov(kHysteresis, kHysteresis)));
  }
}

/// Gyro i's fit: the given lag, or the best of a grid refined by halving around the best point.
/// Each stage's lags share one pass over the temperatures.
ThermalGyroFit fit_gyro(const ThermalSamples& in, const std::vector<WindowSpan>& spans, int i, double dt_s, const ThermalFitOptions& o) {
  // The lag search ranks by the residuals alone; only the lag chosen gets its covariance.
  const auto fits_at = [&](std::span<const double> lags, bool covariance_of_first) {
    std::vector<std::vector<ThermalWindow>> windows = gyro_windows(in, spans, i, lags, dt_s);
    std::vector<ThermalGyroFit> fits;
    for (size_t l = 0; l < lags.size(); ++l) fits.push_back(fit_gyro_at_lag(std::move(windows[l]), lags[l], o, covariance_of_first && l == 0, in.axes));
    return fits;
  };
  if (o.lag_s >= 0.0) return fits_at(std::span<const double>(&o.lag_s, 1), true).front();
  static constexpr double kGrid[] = {0, 5, 10, 20, 30, 45, 60, 90, 120, 180, 240, 300, 450, 600, 900, 1200, 1800};
  const std::vector<ThermalGyroFit> grid = fits_at(kGrid, false);
  double best_lag = 0.0, best_score = lag_score(grid[0]);
  size_t best_index = 0;
  for (size_t j = 1; j < std::size(kGrid); ++j)
    if (const double score = lag_score(grid[j]); score < best_score) best_lag = kGrid[j], best_score = score, best_index = j;
  double lo = kGrid[best_index == 0 ? 0 : best_index - 1];
  double hi = kGrid[std::min(best_index + 1, std::size(kGrid) - 1)];
  for (int step = 0; step < 5; ++step) {
    const double halves[] = {(lo + best_lag) / 2.0, (best_lag + hi) / 2.0};
    const std::vector<ThermalGyroFit> fits = fits_at(halves, false);
    for (size_t h = 0; h < 2; ++h)
      if (const double score = lag_score(fits[h]); score < best_score) best_lag = halves[h], best_score = score;
    const double width = (hi - lo) / 4.0;
    lo = std::max(0.0, best_lag - width);
    hi = best_lag + width;
  }
  const LagStencil stencil(best_lag);
  const double last[] = {best_lag, stencil.centre - stencil.step, stencil.centre + stencil.step, stencil.centre};
  const bool centred = stencil.centre == best_lag;
  std::vector<ThermalGyroFit> fits = fits_at(std::span<const double>(last, centred ? 3 : 4), true);
  ThermalGyroFit best = fits[0];
  add_lag_uncertainty(best, fits[1], centred ? fits[0] : fits[3], fits[2]);
  return best;
}

void add_warnings(const ThermalFit& fit, const ThermalFitOptions& o, std::vector<std::string>& out) {
  for (size_t i = 0; i < fit.gyro.size(); ++i) {
    const ThermalGyroFit& g = fit.gyro[i];
    std::ostringstream w;
    if (!g.fitted) {
      w << "gyro " << i + 1 << ": its temperature spans " << g.max_c - g.min_c << " degC over " << g.windows.size()
        << " rest windows; a thermal fit needs " << o.min_range_c << " degC and " << o.max_degree + 4 << " windows";
      out.push_back(w.str());
      continue;
    }
    if (!both_directions(g.windows)) {
      w << "gyro " << i + 1 << ": its temperature moves one way only; a bias drift over time cannot be told from the thermal "
        << "slope, so the fit's 1-sigma understates its error; cycle the temperature (docs/thermal.md)";
      out.push_back(w.str());
    }
    for (size_t a = 0; a < 3; ++a) {
      const ThermalChannelFit& c = g.axis[a];
      if (!(c.hysteresis_1sigma_dps > 0.0 && std::abs(c.hysteresis_dps) > 3.0 * c.hysteresis_1sigma_dps)) continue;
      std::ostringstream h;
      h << "gyro " << i + 1 << " axis " << "xyz"[a] << ": rising and falling temperatures differ by " << c.hysteresis_dps
        << " dps (1-sigma " << c.hysteresis_1sigma_dps << " dps) with the lag at " << g.lag_s << " s";
      out.push_back(h.str());
    }
  }
}

/// Runs of is_static as intervals [first, last).
std::vector<StaticSegment> runs_of(std::span<const std::uint8_t> is_static) {
  std::vector<StaticSegment> out;
  for (size_t k = 0; k < is_static.size();) {
    if (!is_static[k]) {
      ++k;
      continue;
    }
    const size_t first = k;
    while (k < is_static.size() && is_static[k]) ++k;
    out.push_back({first, k, NAN});
  }
  return out;
}

}  // namespace

ThermalFit fit_thermal(std::span<const double> temps_c, const std::array<std::span<const double>, 3>& rates_dps,
                       std::span<const std::uint8_t> is_static, double dt_s, int gyros, const ThermalFitOptions& o) {
  const size_t samples = is_static.size(), n = static_cast<size_t>(gyros);
  const int axes = rates_dps[1].empty() && rates_dps[2].empty() ? 1 : 3;
  if (gyros < 1 || temps_c.size() != samples * n ||
      std::any_of(rates_dps.begin(), rates_dps.begin() + axes, [&](std::span<const double> r) { return r.size() != samples * n; }))
    throw_bad_input("fit_thermal: the temperatures, rates (x, or x, y and z) and rest flags must cover the same samples of N gyros");
  ThermalSamples in{axes, gyros, samples, {}, {}};
  in.rows_dps = [&](int a, size_t first, size_t count, std::vector<double>& out) {
    const auto rows = rates_dps[static_cast<size_t>(a)].subspan(first * n, count * n);
    out.assign(rows.begin(), rows.end());
  };
  in.temperature_c = [&](int i, size_t first, size_t count, std::vector<double>& out) {
    out.resize(count);
    for (size_t k = 0; k < count; ++k) out[k] = temps_c[(first + k) * n + static_cast<size_t>(i)];
  };
  return fit_thermal(in, runs_of(is_static), dt_s, o);
}

ThermalFit fit_thermal(const ThermalSamples& in, const std::vector<StaticSegment>& rests, double dt_s, const ThermalFitOptions& o) {
  if (in.gyros < 1 || (in.axes != 1 && in.axes != 3) || !in.rows_dps || !in.temperature_c ||
      std::any_of(rests.begin(), rests.end(), [&](const StaticSegment& r) { return r.first > r.last || r.last > in.count; }))
    throw_bad_input("fit_thermal: the samples need 1 or 3 axes of N >= 1 gyros, both readers, and rests within them");
  if (!(dt_s > 0.0 && o.window_s >= dt_s && std::isfinite(o.window_s) && o.min_range_c > 0.0 && o.max_degree >= 0 &&
        o.max_degree <= kMaxThermalDegree && std::isfinite(o.lag_s) && std::isfinite(o.reference_c)))
    throw_bad_input("fit_thermal: the window must be at least one sample, the range > 0 and the degree 0..3");
  const size_t width = static_cast<size_t>(std::llround(o.window_s / dt_s));
  const std::vector<WindowSpan> spans = rest_windows(in, rests, width);
  ThermalFit fit;
  fit.axes = in.axes;
  fit.window_s = static_cast<double>(width) * dt_s;
  fit.model.reference_c = o.reference_c;
  fit.gyro.resize(static_cast<size_t>(in.gyros));
  std::vector<std::function<void()>> tasks;
  for (int i = 0; i < in.gyros; ++i) tasks.emplace_back([&, i] { fit.gyro[static_cast<size_t>(i)] = fit_gyro(in, spans, i, dt_s, o); });
  detail::run_tasks(tasks, 2);
  for (const ThermalGyroFit& g : fit.gyro) {
    fit.model.lag_s.push_back(g.fitted ? g.lag_s : 0.0);
    for (size_t a = 0; a < 3; ++a) {
      const auto& c = g.axis[a].coeff;
      fit.model.coeff[a].push_back(g.fitted ? std::array<double, kMaxThermalDegree>{c[1], c[2], c[3]}
                                            : std::array<double, kMaxThermalDegree>{});
    }
  }
  add_warnings(fit, o, fit.warnings);
  return fit;
}

}  // namespace gyrofuse::core
