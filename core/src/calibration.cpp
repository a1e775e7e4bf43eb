// Rate-transfer calibration against a reference rate (IEEE Std 952-1997 Annex B), with the
// scale factor's temperature term (docs/calibration.md).
#include "gyrofuse/core/calibration.hpp"

#include <Eigen/Cholesky>
#include <Eigen/LU>
#include <algorithm>
#include <cmath>
#include <limits>
#include <optional>
#include <string>
#include <tuple>
#include <utility>

#include "calibration_common.hpp"
#include "gyrofuse/base/error.hpp"

namespace gyrofuse::core {

namespace {

using namespace calibration_detail;

/// A plateau: a stretch of constant reference on one board axis, with the mean of the bias-free
/// output of every channel over it (its temperature term removed).
struct Plateau {
  int axis = 0;
  double rate_dps = 0.0, samples = 0.0;
  std::vector<double> mean_output;  ///< per channel, bias removed
  std::array<RestBias::Share, 2> rests{};  ///< the rests its bias interpolates, at its centre
};

/// The scale factor's temperature term of each channel, K(r, n) s x omega_n with x = T - T0 and n
/// the channel's nominal board axis, partialled out of the shared design (Frisch-Waugh-Lovell):
/// with u = x omega_n, u~ = u - W beta for beta = G^-1 W'u, the coefficient is
/// gamma = u~'e / u~'u~ for the residual e of the fit without it, and K's coefficients move by
/// -beta gamma, which is the joint least squares exactly. Its 1 sigma is the cluster-robust one
/// over the moving segments, (J - 1) / J sum_j (u~_j'e_j)^2 / (u~'u~)^2.
class ThermalScaleTerm {
 public:
  ThermalScaleTerm(std::span<const double> temp_c, std::size_t gyros, double reference_c)
      : temp_(temp_c), gyros_(gyros), reference_c_(reference_c) {}

  /// The channels' nominal board axes (-1: not turned, no term) and the gyros whose temperature
  /// spans min_range_c over the moving samples.
  void choose(std::vector<int> nominal_axis, const std::vector<Run>& runs, double min_range_c, std::size_t p) {
    nominal_ = std::move(nominal_axis);
    const std::size_t width = nominal_.size();
    active_.assign(gyros_, false);
    for (std::size_t i = 0; i < gyros_ && !temp_.empty(); ++i) {
      double lo = INFINITY, hi = -INFINITY;
      for (const Run& r : runs) {
        if (r.rest) continue;
        for (std::size_t k = r.begin; k < r.end; ++k)
          if (const double t = temp_[k * gyros_ + i]; std::isfinite(t)) lo = std::min(lo, t), hi = std::max(hi, t);
      }
      active_[i] = hi - lo >= min_range_c;
    }
    cross_.assign(width, Eigen::VectorXd::Zero(static_cast<Eigen::Index>(p)));
    beta_ = cross_;
    uu_.assign(width, 0.0);
    uz_ = gamma_ = den_ = meat_ = cluster_ = uu_;
  }
  [[nodiscard]] bool any() const { return std::find(active_.begin(), active_.end(), true) != active_.end(); }
  /// u of channel ch at sample k for the reference rate omega_n; 0 without a term.
  [[nodiscard]] double u(std::size_t k, std::size_t ch, double omega_n) const {
    const std::size_t i = ch % gyros_;
    if (temp_.empty() || !active_[i] || nominal_[ch] < 0) return 0.0;
    const double t = temp_[k * gyros_ + i];
    return std::isfinite(t) ? (t - reference_c_) * omega_n : 0.0;
  }
  [[nodiscard]] int nominal(std::size_t ch) const { return nominal_[ch]; }
  void accumulate(std::size_t ch, const Eigen::VectorXd& w, double u, double z) {
    cross_[ch].noalias() += w * u;
    uu_[ch] += u * u;
    uz_[ch] += u * z;
  }
  /// gamma per channel, and K's coefficients (p x channels) moved to the joint solution.
  void partial_out(const Eigen::LDLT<Eigen::MatrixXd>& ldlt, Eigen::MatrixXd& coef) {
    for (std::size_t ch = 0; ch < uu_.size(); ++ch) {
      if (!(uu_[ch] > 0.0)) continue;
      beta_[ch] = ldlt.solve(cross_[ch]);
      const double den = uu_[ch] - cross_[ch].dot(beta_[ch]);
      if (!(den > 1e-9 * uu_[ch])) continue;  // the term lies in the design's span: not separable
      const auto col = static_cast<Eigen::Index>(ch);
      gamma_[ch] = (uz_[ch] - cross_[ch].dot(coef.col(col))) / den;
      den_[ch] = den;
      coef.col(col) -= beta_[ch] * gamma_[ch];
    }
  }
  [[nodiscard]] double gamma(std::size_t ch) const { return gamma_[ch]; }
  /// One sample's score u~ e into its cluster's sum.
  void add_score(std::size_t ch, const Eigen::VectorXd& w, double u, double e) {
    if (den_[ch] > 0.0) cluster_[ch] += (u - beta_[ch].dot(w)) * e;
  }
  void end_cluster() {
    for (std::size_t ch = 0; ch < cluster_.size(); ++ch) meat_[ch] += cluster_[ch] * cluster_[ch];
    std::fill(cluster_.begin(), cluster_.end(), 0.0);
  }
  /// s and its 1 sigma in ppm/degC for channel ch of scale k; NaN without a term. Fewer than
  /// three clusters: the white 1 sigma from the residual variance var_e.
  [[nodiscard]] std::pair<double, double> figures(std::size_t ch, double k, double clusters, double var_e) const {
    if (!(den_[ch] > 0.0)) return {kNan, kNan};
    const double var = clusters > 2.0 ? meat_[ch] * (clusters - 1.0) / clusters / (den_[ch] * den_[ch]) : var_e / den_[ch];
    return {gamma_[ch] / k * 1e6, std::sqrt(var) / std::abs(k) * 1e6};
  }

 private:
  std::span<const double> temp_;
  std::size_t gyros_;
  double reference_c_;
  std::vector<int> nominal_;
  std::vector<bool> active_;
  std::vector<Eigen::VectorXd> cross_, beta_;
  std::vector<double> uu_, uz_, gamma_, den_, meat_, cluster_;
};

/// The fit of one rate-table run, in the passes it needs: the design and right-hand sides over
/// the moving samples, the solve, then the residuals for the cluster-robust covariance and the
/// plateaus.
class RateTableFit {
 public:
  RateTableFit(std::span<const double> samples, int gyros, double dt_s, std::span<const double> ref,
               const std::vector<Mounting>& base, const RateTableOptions& o, std::span<const double> temp_c)
      : y_(samples), ref_(ref), gyros_(static_cast<std::size_t>(gyros)), width_(3 * gyros_), options_(o),
        runs_(split_runs(ref, o.rest_threshold_dps, static_cast<std::size_t>(std::lround(o.settle_s / dt_s)))),
        bias_(samples, width_, runs_), min_plateau_(static_cast<std::size_t>(std::lround(1.0 / dt_s))),
        thermal_(temp_c, gyros_, o.reference_c) {
    for (std::size_t i = 0; i < gyros_; ++i) {
      const Mounting m = base.empty() ? Mounting::Identity() : base[i];
      const Eigen::FullPivLU<Eigen::Matrix3d> lu(m);
      if (!lu.isInvertible()) throw_bad_input("calibrate: gyro " + std::to_string(i + 1) + "'s base mounting is singular");
      base_mounting_.push_back(m);
      base_transfer_.push_back(lu.inverse());
    }
  }

  ArrayCalibration run() {
    choose_axes();
    accumulate();
    solve();
    residuals();
    return result();
  }

 private:
  [[nodiscard]] std::size_t samples() const { return ref_.size() / 3; }
  [[nodiscard]] std::size_t p() const { return turned_.size(); }
  [[nodiscard]] double y(std::size_t k, std::size_t ch) const { return y_[k * width_ + ch]; }
  [[nodiscard]] double omega(std::size_t k, int axis) const { return ref_[k * 3 + static_cast<std::size_t>(axis)]; }

  /// The output of channel ch at sample k without its bias and without what the axes that were
  /// not turned contribute through the base transfer matrix.
  [[nodiscard]] double z(std::size_t k, std::size_t ch) const {
    const std::size_t a = ch / gyros_, i = ch % gyros_;
    double v = y(k, ch) - bias_.at(k, ch);
    for (int c = 0; c < 3; ++c)
      if (!out_.board_axis_turned[static_cast<std::size_t>(c)]) v -= base_transfer_[i](static_cast<Eigen::Index>(a), c) * omega(k, c);
    return v;
  }

  void choose_axes() {
    if (bias_.rests() == 0) throw_bad_input("calibrate: the reference never rests, so no bias can be taken from rests");
    std::array<double, 3> ss{0.0, 0.0, 0.0};
    for (const Run& r : runs_) {
      if (r.rest) continue;
      ++out_.moving_segments;
      out_.moving_samples += static_cast<long long>(r.end - r.begin);
      for (std::size_t k = r.begin; k < r.end; ++k)
        for (int c = 0; c < 3; ++c) ss[static_cast<std::size_t>(c)] += omega(k, c) * omega(k, c);
    }
    if (out_.moving_samples == 0) throw_bad_input("calibrate: the reference never moves");
    for (int c = 0; c < 3; ++c) {
      const double rms = std::sqrt(ss[static_cast<std::size_t>(c)] / static_cast<double>(out_.moving_samples));
      out_.board_axis_turned[static_cast<std::size_t>(c)] = rms > options_.min_excitation_dps;
      if (rms > options_.min_excitation_dps) turned_.push_back(c);
    }
    if (turned_.empty()) throw_bad_input("calibrate: no board axis is turned faster than the excitation threshold");
    std::vector<int> nominal(width_, -1);
    for (std::size_t ch = 0; ch < width_; ++ch) {
      ChipAxisCalibration c;
      nominal_axis(base_mounting_[ch % gyros_], static_cast<int>(ch / gyros_), c);
      if (out_.board_axis_turned[static_cast<std::size_t>(c.board_axis)]) nominal[ch] = c.board_axis;
    }
    thermal_.choose(std::move(nominal), runs_, options_.min_temperature_range_c, p());
    out_.rests = static_cast<int>(bias_.rests());
    if (bias_.rests() == 1) out_.warnings.push_back("one rest only: the bias is taken as constant over the run");
  }

  void accumulate() {
    gram_ = Eigen::MatrixXd::Zero(static_cast<Eigen::Index>(p()), static_cast<Eigen::Index>(p()));
    rhs_ = Eigen::MatrixXd::Zero(static_cast<Eigen::Index>(p()), static_cast<Eigen::Index>(width_));
    Eigen::VectorXd w(static_cast<Eigen::Index>(p()));
    for (const Run& r : runs_) {
      if (r.rest) continue;
      for (std::size_t k = r.begin; k < r.end; ++k) {
        for (std::size_t j = 0; j < p(); ++j) w(static_cast<Eigen::Index>(j)) = omega(k, turned_[j]);
        gram_.noalias() += w * w.transpose();
        for (std::size_t ch = 0; ch < width_; ++ch) {
          const double zk = z(k, ch);
          rhs_.col(static_cast<Eigen::Index>(ch)) += w * zk;
          if (const double u = thermal_u(k, ch); u != 0.0) thermal_.accumulate(ch, w, u, zk);
        }
      }
    }
  }

  void solve() {
    ldlt_.compute(gram_);
    const double scale = gram_.diagonal().maxCoeff();
    if (ldlt_.info() != Eigen::Success || !(ldlt_.vectorD().minCoeff() > 1e-12 * scale))
      throw_bad_input("calibrate: the turned axes are not independent in the reference (a singular design)");
    coef_ = ldlt_.solve(rhs_);
    bread_ = ldlt_.solve(Eigen::MatrixXd::Identity(gram_.rows(), gram_.cols()));
    thermal_.partial_out(ldlt_, coef_);
  }

  /// The temperature term's regressor of channel ch at sample k (ThermalScaleTerm).
  [[nodiscard]] double thermal_u(std::size_t k, std::size_t ch) const {
    const int n = thermal_.nominal(ch);
    return n < 0 ? 0.0 : thermal_.u(k, ch, omega(k, n));
  }

  /// The residuals' cluster sums (one cluster per moving run), their RMS, and the plateaus.
  void residuals() {
    meat_.assign(width_, Eigen::MatrixXd::Zero(static_cast<Eigen::Index>(p()), static_cast<Eigen::Index>(p())));
    rss_.assign(width_, 0.0);
    Eigen::VectorXd w(static_cast<Eigen::Index>(p()));
    for (const Run& r : runs_) {
      if (r.rest) continue;
      Eigen::MatrixXd sums = Eigen::MatrixXd::Zero(static_cast<Eigen::Index>(p()), static_cast<Eigen::Index>(width_));
      Eigen::MatrixXd cluster_gram = Eigen::MatrixXd::Zero(static_cast<Eigen::Index>(p()), static_cast<Eigen::Index>(p()));
      for (std::size_t k = r.begin; k < r.end; ++k) {
        for (std::size_t j = 0; j < p(); ++j) w(static_cast<Eigen::Index>(j)) = omega(k, turned_[j]);
        cluster_gram.noalias() += w * w.transpose();
        for (std::size_t ch = 0; ch < width_; ++ch) {
          const double u = thermal_u(k, ch);
          const double e = z(k, ch) - coef_.col(static_cast<Eigen::Index>(ch)).dot(w) - thermal_.gamma(ch) * u;
          sums.col(static_cast<Eigen::Index>(ch)) += w * e;
          rss_[ch] += e * e;
          thermal_.add_score(ch, w, u, e);
        }
      }
      add_cluster(sums, cluster_gram);
      thermal_.end_cluster();
      find_plateaus(r);
    }
  }

  /// One cluster's score sums into the meat, each undone from the fit's pull first (the
  /// jackknife form CR3: X_g'(I - H_gg)^-1 e_g = (I - G_g G^-1)^-1 X_g' e_g). A run at 300 deg/s
  /// carries most of an axis's weight, so its residuals are shrunk by the fit; without this the
  /// sandwich understates the scale factor's 1 sigma. A cluster the fit rests on alone (leverage
  /// 1) is kept as it is, with a warning.
  void add_cluster(const Eigen::MatrixXd& sums, const Eigen::MatrixXd& cluster_gram) {
    const Eigen::MatrixXd pull = Eigen::MatrixXd::Identity(cluster_gram.rows(), cluster_gram.cols()) - ldlt_.solve(cluster_gram).transpose();
    const Eigen::FullPivLU<Eigen::MatrixXd> lu(pull);
    const bool invertible = lu.isInvertible() && std::abs(lu.determinant()) > 1e-9;
    if (!invertible) out_.warnings.push_back("a moving segment carries an axis alone: its uncertainty may be understated");
    for (std::size_t ch = 0; ch < width_; ++ch) {
      const Eigen::VectorXd s = invertible ? Eigen::VectorXd(lu.solve(sums.col(static_cast<Eigen::Index>(ch)))) : Eigen::VectorXd(sums.col(static_cast<Eigen::Index>(ch)));
      meat_[ch].noalias() += s * s.transpose();
    }
  }

  /// Stretches of at least 1 s of constant reference on exactly one board axis.
  void find_plateaus(const Run& r) {
    const auto single_axis = [&](std::size_t k) {
      int axis = -1;
      for (int c = 0; c < 3; ++c)
        if (std::abs(omega(k, c)) >= options_.rest_threshold_dps) axis = axis < 0 ? c : 3;
      return axis;
    };
    for (std::size_t k = r.begin; k < r.end;) {
      std::size_t end = k + 1;
      const double tol = 1e-3 + 1e-4 * std::abs(omega(k, 0)) + 1e-4 * std::abs(omega(k, 1)) + 1e-4 * std::abs(omega(k, 2));
      while (end < r.end && std::abs(omega(end, 0) - omega(k, 0)) + std::abs(omega(end, 1) - omega(k, 1)) +
                                    std::abs(omega(end, 2) - omega(k, 2)) < tol)
        ++end;
      const int axis = single_axis(k);
      if (end - k >= min_plateau_ && axis >= 0 && axis < 3 && out_.board_axis_turned[static_cast<std::size_t>(axis)])
        add_plateau(k, end, axis);
      k = end;
    }
  }

  void add_plateau(std::size_t begin, std::size_t end, int axis) {
    Plateau pl{axis, 0.0, static_cast<double>(end - begin), std::vector<double>(width_, 0.0)};
    for (std::size_t k = begin; k < end; ++k) {
      pl.rate_dps += omega(k, axis);
      for (std::size_t ch = 0; ch < width_; ++ch) pl.mean_output[ch] += z(k, ch) - thermal_.gamma(ch) * thermal_u(k, ch);
    }
    pl.rate_dps /= pl.samples;
    for (double& m : pl.mean_output) m /= pl.samples;
    pl.rests = bias_.shares(0.5 * static_cast<double>(begin + end - 1));
    plateaus_.push_back(std::move(pl));
  }

  /// The p x p covariance of channel ch's coefficients: the cluster-robust sandwich (CR3, with
  /// the jackknife's (J - 1) / J), or the white one when there are too few clusters.
  [[nodiscard]] Eigen::MatrixXd covariance(std::size_t ch) const {
    const double clusters = out_.moving_segments, pp = static_cast<double>(p());
    if (clusters > pp + 1) return bread_ * meat_[ch] * bread_ * ((clusters - 1.0) / clusters);
    return bread_ * (rss_[ch] / std::max(1.0, static_cast<double>(out_.moving_samples) - pp));
  }

  [[nodiscard]] ArrayCalibration result();
  void chip_axis_figures(std::size_t i, int a, GyroCalibration& g, const Eigen::MatrixXd& cov);
  void plateau_figures(std::size_t ch, ChipAxisCalibration& c, double k_nominal) const;
  void even_terms(std::size_t ch, ChipAxisCalibration& c, double k_nominal) const;
  [[nodiscard]] double shared_bias(const Plateau& p, const Plateau& q) const;

  std::span<const double> y_, ref_;
  std::size_t gyros_, width_;
  RateTableOptions options_;
  std::vector<Run> runs_;
  RestBias bias_;
  std::size_t min_plateau_;
  std::vector<Mounting> base_mounting_;
  std::vector<Eigen::Matrix3d> base_transfer_;
  std::vector<int> turned_;
  Eigen::MatrixXd gram_, rhs_, coef_;
  Eigen::MatrixXd bread_;  ///< G^-1, the sandwich's bread
  Eigen::LDLT<Eigen::MatrixXd> ldlt_;
  std::vector<Eigen::MatrixXd> meat_;
  std::vector<double> rss_;
  std::vector<Plateau> plateaus_;
  ThermalScaleTerm thermal_;
  ArrayCalibration out_;
};

ArrayCalibration RateTableFit::result() {
  out_.plateaus = static_cast<int>(plateaus_.size());
  out_.scale_thermal_fitted = thermal_.any();
  out_.reference_c = options_.reference_c;
  out_.full_scale_dps = options_.full_scale_dps;
  if (!(out_.full_scale_dps > 0.0))
    for (double v : ref_) out_.full_scale_dps = std::max(out_.full_scale_dps, std::abs(v));
  for (const Run& r : runs_)
    if (r.rest) out_.rest_samples += static_cast<long long>(r.end - r.begin);
  for (std::size_t i = 0; i < gyros_; ++i) {
    GyroCalibration g;
    g.transfer = base_transfer_[i];
    for (int a = 0; a < 3; ++a) {
      const std::size_t ch = static_cast<std::size_t>(a) * gyros_ + i;
      const Eigen::MatrixXd cov = covariance(ch);
      for (std::size_t j = 0; j < p(); ++j) {
        g.transfer(a, turned_[j]) = coef_(static_cast<Eigen::Index>(j), static_cast<Eigen::Index>(ch));
        g.transfer_1sigma(a, turned_[j]) = std::sqrt(cov(static_cast<Eigen::Index>(j), static_cast<Eigen::Index>(j)));
      }
      chip_axis_figures(i, a, g, cov);
    }
    const Eigen::FullPivLU<Eigen::Matrix3d> lu(g.transfer);
    if (!lu.isInvertible()) throw_bad_input("calibrate: gyro " + std::to_string(i + 1) + "'s fitted transfer matrix is singular");
    g.mounting = lu.inverse();
    out_.gyro.push_back(std::move(g));
  }
  return out_;
}

/// One chip axis's figures: scale and misalignment from its row, bias from the rests, the
/// plateaus' nonlinearity and asymmetry.
void RateTableFit::chip_axis_figures(std::size_t i, int a, GyroCalibration& g, const Eigen::MatrixXd& cov) {
  ChipAxisCalibration& c = g.axis[static_cast<std::size_t>(a)];
  const std::size_t ch = static_cast<std::size_t>(a) * gyros_ + i;
  Eigen::Matrix3d row_cov = Eigen::Matrix3d::Zero();
  for (std::size_t j = 0; j < p(); ++j)
    for (std::size_t l = 0; l < p(); ++l) row_cov(turned_[j], turned_[l]) = cov(static_cast<Eigen::Index>(j), static_cast<Eigen::Index>(l));
  axis_figures(g.transfer, a, row_cov, out_.board_axis_turned, base_mounting_[i], c);
  c.residual_rms_dps = std::sqrt(rss_[ch] / static_cast<double>(out_.moving_samples));
  bias_.summary(ch, c.bias_dps, c.bias_1sigma_dps);
  plateau_figures(ch, c, g.transfer(a, c.board_axis));
  const double var_e = rss_[ch] / std::max(1.0, static_cast<double>(out_.moving_samples) - static_cast<double>(p()) - 1.0);
  std::tie(c.scale_ppm_per_c, c.scale_ppm_per_c_1sigma) =
      thermal_.figures(ch, g.transfer(a, c.board_axis), out_.moving_segments, var_e);
}

/// Nonlinearity (IEEE 1431: the largest deviation of a plateau's mean output from the fitted
/// line, ppm of the full-scale output) of one chip axis over its nominal axis's plateaus, and the
/// even terms of its deviations (curvature and asymmetry).
void RateTableFit::plateau_figures(std::size_t ch, ChipAxisCalibration& c, double k_nominal) const {
  double worst = -1.0;
  for (const Plateau& pl : plateaus_) {
    if (pl.axis != c.board_axis || !c.determined) continue;
    double fitted = 0.0;
    for (std::size_t j = 0; j < p(); ++j)
      if (turned_[j] == pl.axis) fitted = coef_(static_cast<Eigen::Index>(j), static_cast<Eigen::Index>(ch)) * pl.rate_dps;
    const double deviation = pl.mean_output[ch] - fitted;
    c.plateau_residuals.push_back({pl.rate_dps, deviation, pl.samples});
    worst = std::max(worst, std::abs(deviation));
  }
  c.nonlinearity_ppm_fs = worst < 0.0 ? kNan : worst / (out_.full_scale_dps * std::abs(k_nominal)) * 1e6;
  even_terms(ch, c, k_nominal);
}

/// The plateau deviations d = A r^2 + B |r|, fitted by least squares weighted by the plateaus'
/// samples. A chip axis reading k r (1 + q k r 1e-6 + sgn(k r) a / 2 1e-6) deviates from its line
/// by q k^2 r^2 1e-6 + a |k| |r| / 2 1e-6 on symmetric plateaus, whatever its sign, so
/// q = A / k^2 1e6 (ppm per deg/s) and a = 2 B / |k| 1e6 (ppm, (k+ - k-) / k for positive and
/// negative chip input). Both are even in r and fitted together, or each would take the other's
/// share. Their covariance is the sandwich with the deviations' covariance under white noise of
/// the channel's variance s^2 (pooled within the rests): s^2 / n_p for a plateau's mean, and the
/// bias interpolated from the rests either side, sum_j w_pj w_qj s^2 / n_j, which a plateau shares
/// with its neighbours; scaled by the reduced chi-square of the fit when that exceeds 1 (noise
/// the white model leaves out). NaN with fewer than 3 plateaus or plateaus on one side only.
void RateTableFit::even_terms(std::size_t ch, ChipAxisCalibration& c, double k_nominal) const {
  c.scale_quadratic_ppm_per_dps = c.scale_quadratic_1sigma_ppm_per_dps = c.asymmetry_ppm = c.asymmetry_1sigma_ppm = kNan;
  std::vector<const Plateau*> on_axis;
  for (const Plateau& pl : plateaus_)
    if (pl.axis == c.board_axis) on_axis.push_back(&pl);
  const auto m = static_cast<Eigen::Index>(on_axis.size());
  const bool both_sides = std::any_of(on_axis.begin(), on_axis.end(), [](const Plateau* p) { return p->rate_dps > 0.0; }) &&
                          std::any_of(on_axis.begin(), on_axis.end(), [](const Plateau* p) { return p->rate_dps < 0.0; });
  if (m < 3 || !both_sides || !c.determined) return;
  Eigen::MatrixXd x(m, 2), sigma(m, m);
  Eigen::VectorXd d(m), w(m);
  const double s2 = bias_.white_variance(ch);
  for (Eigen::Index p = 0; p < m; ++p) {
    const double r = on_axis[static_cast<std::size_t>(p)]->rate_dps;
    x.row(p) << r * r, std::abs(r);
    d(p) = c.plateau_residuals[static_cast<std::size_t>(p)].residual_dps;
    w(p) = on_axis[static_cast<std::size_t>(p)]->samples;
    for (Eigen::Index q = 0; q < m; ++q) sigma(p, q) = s2 * shared_bias(*on_axis[static_cast<std::size_t>(p)], *on_axis[static_cast<std::size_t>(q)]);
    sigma(p, p) += s2 / w(p);
  }
  const Eigen::Matrix2d g = x.transpose() * w.asDiagonal() * x;
  const Eigen::LDLT<Eigen::Matrix2d> ldlt(g);
  if (ldlt.info() != Eigen::Success || !(ldlt.vectorD().minCoeff() > 1e-12 * ldlt.vectorD().maxCoeff())) return;
  const Eigen::Vector2d ab = ldlt.solve(x.transpose() * w.asDiagonal() * d);
  const Eigen::MatrixXd h = ldlt.solve(x.transpose() * w.asDiagonal());  // 2 x m: ab = h d
  Eigen::Matrix2d cov = h * sigma * h.transpose();
  const Eigen::VectorXd e = d - x * ab;
  const Eigen::LDLT<Eigen::MatrixXd> sigma_ldlt(sigma);
  if (sigma_ldlt.info() == Eigen::Success && m > 2) cov *= std::max(1.0, e.dot(sigma_ldlt.solve(e)) / static_cast<double>(m - 2));
  const double k2 = k_nominal * k_nominal, k = std::abs(k_nominal);
  c.scale_quadratic_ppm_per_dps = ab(0) / k2 * 1e6;
  c.scale_quadratic_1sigma_ppm_per_dps = std::sqrt(std::max(0.0, cov(0, 0))) / k2 * 1e6;
  c.asymmetry_ppm = 2.0 * ab(1) / k * 1e6;
  c.asymmetry_1sigma_ppm = 2.0 * std::sqrt(std::max(0.0, cov(1, 1))) / k * 1e6;
}

/// The covariance of two plateaus' interpolated biases per unit white variance: sum over the
/// rests they share of w_p w_q / n_rest.
double RateTableFit::shared_bias(const Plateau& p, const Plateau& q) const {
  double v = 0.0;
  for (const RestBias::Share& a : p.rests)
    for (const RestBias::Share& b : q.rests)
      if (a.rest == b.rest) v += a.weight * b.weight / bias_.rest_samples(a.rest);
  return v;
}

}  // namespace

ArrayCalibration calibrate_rate_table(std::span<const double> samples, int gyros, double dt_s, std::span<const double> reference_dps,
                                      const std::vector<Mounting>& base, const RateTableOptions& options,
                                      std::span<const double> element_temp_c) {
  if (gyros < 1 || !(dt_s > 0.0) || reference_dps.size() % 3 != 0 || samples.size() != reference_dps.size() * static_cast<std::size_t>(gyros))
    throw_bad_input("calibrate: the samples and the reference must have one row each per sample time, 3 axes per gyro");
  if (!base.empty() && base.size() != static_cast<std::size_t>(gyros))
    throw_bad_input("calibrate: the base model's mounting lists " + std::to_string(base.size()) + " gyros, the samples " +
                    std::to_string(gyros));
  if (!element_temp_c.empty() && element_temp_c.size() != reference_dps.size() / 3 * static_cast<std::size_t>(gyros))
    throw_bad_input("calibrate: the temperatures must have one reading per gyro and sample");
  return with_nominal_mounting(base, gyros, [&](const std::vector<Mounting>& nominal, bool) {
    return RateTableFit(samples, gyros, dt_s, reference_dps, nominal, options, element_temp_c).run();
  });
}

}  // namespace gyrofuse::core
