#include "gyrofuse/core/calibration.hpp"

#include <Eigen/Cholesky>
#include <Eigen/LU>
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <optional>
#include <string>
#include <utility>

#include "gyrofuse/base/error.hpp"

namespace gyrofuse::core {

namespace {

constexpr double kNan = std::numeric_limits<double>::quiet_NaN();

/// A run of consecutive samples [begin, end), at rest or moving.
struct Run {
  std::size_t begin = 0, end = 0;
  bool rest = false;
};

/// The samples split into rests and moving runs, each rest trimmed by `settle` samples at both
/// ends (a rest that keeps nothing is dropped).
std::vector<Run> split_runs(std::span<const double> ref, double threshold, std::size_t settle) {
  const std::size_t n = ref.size() / 3;
  std::vector<Run> runs;
  for (std::size_t k = 0; k < n;) {
    const auto at_rest = [&](std::size_t j) {
      return std::abs(ref[j * 3]) < threshold && std::abs(ref[j * 3 + 1]) < threshold && std::abs(ref[j * 3 + 2]) < threshold;
    };
    const bool rest = at_rest(k);
    std::size_t end = k;
    while (end < n && at_rest(end) == rest) ++end;
    Run r{k, end, rest};
    if (rest) {
      r.begin = std::min(end, k + settle);
      r.end = end > settle ? std::max(r.begin, end - settle) : r.begin;
    }
    if (r.end > r.begin) runs.push_back(r);
    k = end;
  }
  return runs;
}

/// The bias the rests give, per channel, interpolated linearly between rest centres (held
/// beyond the first and the last).
class RestBias {
 public:
  RestBias(std::span<const double> samples, std::size_t width, const std::vector<Run>& runs) {
    for (const Run& r : runs) {
      if (!r.rest) continue;
      centre_.push_back(0.5 * static_cast<double>(r.begin + r.end - 1));
      count_.push_back(static_cast<double>(r.end - r.begin));
      std::vector<double> mean(width, 0.0);
      for (std::size_t k = r.begin; k < r.end; ++k)
        for (std::size_t c = 0; c < width; ++c) mean[c] += samples[k * width + c];
      for (double& m : mean) m /= count_.back();
      mean_.push_back(std::move(mean));
    }
  }
  [[nodiscard]] std::size_t rests() const { return mean_.size(); }
  [[nodiscard]] double at(std::size_t k, std::size_t channel) const {
    const double t = static_cast<double>(k);
    const auto hi = static_cast<std::size_t>(std::upper_bound(centre_.begin(), centre_.end(), t) - centre_.begin());
    if (hi == 0) return mean_.front()[channel];
    if (hi == centre_.size()) return mean_.back()[channel];
    const double w = (t - centre_[hi - 1]) / (centre_[hi] - centre_[hi - 1]);
    return (1.0 - w) * mean_[hi - 1][channel] + w * mean_[hi][channel];
  }
  /// The duration-weighted mean of the rest means and its 1 sigma from their scatter (a
  /// drifting bias makes the rests differ by more than their white noise).
  void summary(std::size_t channel, double& mean, double& sigma) const {
    double w = 0.0, m = 0.0;
    for (std::size_t j = 0; j < mean_.size(); ++j) {
      w += count_[j];
      m += count_[j] * mean_[j][channel];
    }
    mean = m / w;
    double ss = 0.0;
    for (const auto& r : mean_) ss += (r[channel] - mean) * (r[channel] - mean);
    const double j = static_cast<double>(mean_.size());
    sigma = j > 1 ? std::sqrt(ss / (j - 1) / j) : kNan;
  }

 private:
  std::vector<double> centre_, count_;
  std::vector<std::vector<double>> mean_;
};

/// The nominal board axis of chip axis r under mounting M (rate_board = M rate_chip): the
/// largest entry of column r.
void nominal_axis(const Mounting& m, int r, ChipAxisCalibration& a) {
  Eigen::Index c = 0;
  m.col(r).cwiseAbs().maxCoeff(&c);
  a.board_axis = static_cast<int>(c);
  a.sign = m(c, r) < 0.0 ? -1.0 : 1.0;
}

/// Scale-factor error and misalignment of chip axis a (row a of K) against its nominal board axis,
/// with their 1 sigma by the delta method on the row's 3 x 3 covariance over the board axes;
/// NaN where a board axis it needs was not turned.
void axis_figures(const Eigen::Matrix3d& k_matrix, int a, const Eigen::Matrix3d& row_cov, const std::array<bool, 3>& turned,
                  const Mounting& nominal, ChipAxisCalibration& c) {
  nominal_axis(nominal, a, c);
  const int n = c.board_axis;
  c.determined = turned[static_cast<std::size_t>(n)];
  const double k = k_matrix(a, n);
  c.scale_factor_error_ppm = c.determined ? (c.sign * k - 1.0) * 1e6 : kNan;
  c.scale_factor_error_1sigma_ppm = c.determined ? std::sqrt(row_cov(n, n)) * 1e6 : kNan;
  int slot = 0;
  for (int other = 0; other < 3; ++other) {
    if (other == n) continue;
    const auto s = static_cast<std::size_t>(slot++);
    c.misalignment_towards[s] = other;
    if (!c.determined || !turned[static_cast<std::size_t>(other)]) {
      c.misalignment_mrad[s] = c.misalignment_1sigma_mrad[s] = kNan;
      continue;
    }
    const double theta = k_matrix(a, other) / k;
    const double var = (row_cov(other, other) - 2.0 * theta * row_cov(other, n) + theta * theta * row_cov(n, n)) / (k * k);
    c.misalignment_mrad[s] = theta * 1e3;
    c.misalignment_1sigma_mrad[s] = std::sqrt(std::max(0.0, var)) * 1e3;
  }
}

/// A plateau: a stretch of constant reference on one board axis, with the mean of the bias-free
/// output of every channel over it.
struct Plateau {
  int axis = 0;
  double rate_dps = 0.0, samples = 0.0;
  std::vector<double> mean_output;  ///< per channel, bias removed
};

}  // namespace

namespace {

/// The fit of one rate-table run, in the passes it needs: the design and right-hand sides over
/// the moving samples, the solve, then the residuals for the cluster-robust covariance and the
/// plateaus.
class RateTableFit {
 public:
  RateTableFit(std::span<const double> samples, int gyros, double dt_s, std::span<const double> ref,
               const std::vector<Mounting>& base, const RateTableOptions& o)
      : y_(samples), ref_(ref), gyros_(static_cast<std::size_t>(gyros)), width_(3 * gyros_), options_(o),
        runs_(split_runs(ref, o.rest_threshold_dps, static_cast<std::size_t>(std::lround(o.settle_s / dt_s)))),
        bias_(samples, width_, runs_), min_plateau_(static_cast<std::size_t>(std::lround(1.0 / dt_s))) {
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
        for (std::size_t ch = 0; ch < width_; ++ch) rhs_.col(static_cast<Eigen::Index>(ch)) += w * z(k, ch);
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
          const double e = z(k, ch) - coef_.col(static_cast<Eigen::Index>(ch)).dot(w);
          sums.col(static_cast<Eigen::Index>(ch)) += w * e;
          rss_[ch] += e * e;
        }
      }
      add_cluster(sums, cluster_gram);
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
      for (std::size_t ch = 0; ch < width_; ++ch) pl.mean_output[ch] += z(k, ch);
    }
    pl.rate_dps /= pl.samples;
    for (double& m : pl.mean_output) m /= pl.samples;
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
  ArrayCalibration out_;
};

ArrayCalibration RateTableFit::result() {
  out_.plateaus = static_cast<int>(plateaus_.size());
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
}

/// Nonlinearity (IEEE 1431: the largest deviation of a plateau's mean output from the fitted
/// line, ppm of the full-scale output) and asymmetry (the scale of the positive plateaus against
/// the negative ones, ppm of the scale) of one chip axis over its nominal axis's plateaus.
void RateTableFit::plateau_figures(std::size_t ch, ChipAxisCalibration& c, double k_nominal) const {
  double worst = -1.0, num[2] = {0.0, 0.0}, den[2] = {0.0, 0.0};
  for (const Plateau& pl : plateaus_) {
    if (pl.axis != c.board_axis || !c.determined) continue;
    double fitted = 0.0;
    for (std::size_t j = 0; j < p(); ++j)
      if (turned_[j] == pl.axis) fitted = coef_(static_cast<Eigen::Index>(j), static_cast<Eigen::Index>(ch)) * pl.rate_dps;
    const double deviation = pl.mean_output[ch] - fitted;
    worst = std::max(worst, std::abs(deviation));
    const int side = pl.rate_dps > 0.0 ? 0 : 1;
    num[side] += pl.samples * pl.rate_dps * deviation;
    den[side] += pl.samples * pl.rate_dps * pl.rate_dps;
  }
  c.nonlinearity_ppm_fs = worst < 0.0 ? kNan : worst / (out_.full_scale_dps * std::abs(k_nominal)) * 1e6;
  c.asymmetry_ppm = den[0] > 0.0 && den[1] > 0.0 ? (num[0] / den[0] - num[1] / den[1]) / k_nominal * 1e6 : kNan;
}

/// The fit of known turns between rests: the rests on the array's mean rate magnitude, each turn
/// summed less its interpolated bias, its board axis read by the array, the columns of K as
/// means over the turns about their axes.
class TurnFit {
 public:
  /// `gyro_one_frame`: the nominal mounting is a guess, so the turns' axes are read on gyro 1
  /// alone (chips on the underside would cancel in an array mean taken as aligned).
  TurnFit(std::span<const double> samples, int gyros, double dt_s, const std::vector<Mounting>& nominal, const TurnOptions& o,
          bool gyro_one_frame)
      : y_(samples), gyros_(static_cast<std::size_t>(gyros)), width_(3 * gyros_), dt_s_(dt_s), nominal_(nominal), options_(o),
        gyro_one_frame_(gyro_one_frame) {}

  ArrayCalibration run() {
    find_rests();
    const RestBias bias(y_, width_, runs_);
    integrate_turns(bias);
    ArrayCalibration out = fit();
    out.rests = static_cast<int>(bias.rests());
    out.moving_segments = static_cast<int>(turns_.size());
    for (const Run& r : runs_) out.rest_samples += r.rest ? static_cast<long long>(r.end - r.begin) : 0;
    for (std::size_t i = 0; i < gyros_; ++i)
      for (std::size_t a = 0; a < 3; ++a) bias.summary(a * gyros_ + i, out.gyro[i].axis[a].bias_dps, out.gyro[i].axis[a].bias_1sigma_dps);
    return out;
  }

 private:
  struct Turn {
    std::size_t begin = 0, end = 0;
    std::vector<double> angle_deg;  ///< per channel, bias removed
    int axis = 0;
    double sign = 1.0;
  };
  [[nodiscard]] std::size_t samples() const { return y_.size() / width_; }
  [[nodiscard]] double time_s(std::size_t k) const { return static_cast<double>(k) * dt_s_; }

  void find_rests() {
    std::vector<double> magnitude(samples(), 0.0);
    for (std::size_t k = 0; k < samples(); ++k) {
      for (std::size_t i = 0; i < gyros_; ++i) {
        double ss = 0.0;
        for (std::size_t a = 0; a < 3; ++a) ss += y_[k * width_ + a * gyros_ + i] * y_[k * width_ + a * gyros_ + i];
        magnitude[k] += std::sqrt(ss) / static_cast<double>(gyros_);
      }
    }
    const std::vector<StaticSegment> rests = find_static_segments(magnitude, dt_s_, options_.rests);
    if (rests.size() < 2) throw_bad_input("calibrate: fewer than two rests were found, so there is no turn between rests");
    magnitude_ = std::move(magnitude);
    for (const StaticSegment& r : rests) runs_.push_back({r.first, r.last, true});
    if (motion_between(0, runs_.front().begin, runs_.front()))
      throw_bad_input(fmt_time("the motion before ", time_s(runs_.front().begin), " s does not start from a rest"));
    if (const auto m = motion_between(runs_.back().end, samples(), runs_.back()))
      throw_bad_input(fmt_time("the turn starting at ", time_s(m->first), " s does not come to rest before the end"));
  }

  /// The first and last sample in [begin, end) whose array rate magnitude leaves the level of
  /// the rest `beside` by more than 6 of its sigma: the motion itself, without the rest the
  /// detector's windows leave in a gap.
  [[nodiscard]] std::optional<std::pair<std::size_t, std::size_t>> motion_between(std::size_t begin, std::size_t end, const Run& beside) const {
    double mean = 0.0, ss = 0.0;
    for (std::size_t k = beside.begin; k < beside.end; ++k) mean += magnitude_[k];
    mean /= static_cast<double>(beside.end - beside.begin);
    for (std::size_t k = beside.begin; k < beside.end; ++k) ss += (magnitude_[k] - mean) * (magnitude_[k] - mean);
    const double limit = 6.0 * std::sqrt(ss / static_cast<double>(beside.end - beside.begin));
    std::optional<std::pair<std::size_t, std::size_t>> motion;
    for (std::size_t k = begin; k < end; ++k)
      if (std::abs(magnitude_[k] - mean) > limit) motion = std::pair{motion ? motion->first : k, k + 1};
    return motion;
  }

  static std::string fmt_time(const char* before, double t_s, const char* after) {
    char text[48];
    std::snprintf(text, sizeof text, "%.2f", t_s);
    return std::string("calibrate: ") + before + text + after;
  }

  void integrate_turns(const RestBias& bias) {
    const auto pad = static_cast<std::size_t>(std::lround(0.25 / dt_s_));  // the turn's first and last quarter second
    for (std::size_t j = 0; j + 1 < runs_.size(); ++j) {
      const auto motion = motion_between(runs_[j].end, runs_[j + 1].begin, runs_[j]);
      if (!motion) continue;  // one rest that the detector split
      Turn t{std::max(runs_[j].end, motion->first > pad ? motion->first - pad : 0), std::min(runs_[j + 1].begin, motion->second + pad),
             std::vector<double>(width_, 0.0)};
      for (std::size_t k = t.begin; k < t.end; ++k)
        for (std::size_t ch = 0; ch < width_; ++ch) t.angle_deg[ch] += (y_[k * width_ + ch] - bias.at(k, ch)) * dt_s_;
      read_axis(t);
      turns_.push_back(std::move(t));
    }
  }

  /// The turn's board axis and sign: the array's mean angle in the nominal board frame, which
  /// must be turn_angle_deg about one axis.
  void read_axis(Turn& t) const {
    Eigen::Vector3d board = Eigen::Vector3d::Zero();
    const std::size_t readers = gyro_one_frame_ ? 1 : gyros_;
    for (std::size_t i = 0; i < readers; ++i) {
      const Eigen::Vector3d chip(t.angle_deg[i], t.angle_deg[gyros_ + i], t.angle_deg[2 * gyros_ + i]);
      board += nominal_[i] * chip / static_cast<double>(readers);
    }
    Eigen::Index c = 0;
    board.cwiseAbs().maxCoeff(&c);
    const double theta = std::abs(options_.turn_angle_deg), tol = options_.angle_tolerance * theta;
    const double off_axis = std::sqrt(board.squaredNorm() - board(c) * board(c));
    if (std::abs(std::abs(board(c)) - theta) > tol || off_axis > tol) {
      char text[160];
      std::snprintf(text, sizeof text, "the turn from %.2f to %.2f s turned (%.1f, %.1f, %.1f) deg, not %.1f deg about one axis",
                    time_s(t.begin), time_s(t.end), board(0), board(1), board(2), options_.turn_angle_deg);
      throw_bad_input(std::string("calibrate: ") + text);
    }
    t.axis = static_cast<int>(c);
    t.sign = board(c) * options_.turn_angle_deg < 0.0 ? -1.0 : 1.0;
  }

  /// Column c of K: the mean of sign Theta / theta over the turns about c, its 1 sigma their
  /// scatter; the scale apart for the positive and negative turns gives the asymmetry.
  [[nodiscard]] ArrayCalibration fit() const {
    ArrayCalibration out;
    std::array<int, 3> count{0, 0, 0};
    for (const Turn& t : turns_) ++count[static_cast<std::size_t>(t.axis)];
    for (std::size_t c = 0; c < 3; ++c) out.board_axis_turned[c] = count[c] >= 2;
    for (std::size_t c = 0; c < 3; ++c)
      if (count[c] == 1) out.warnings.push_back(std::string("one turn about board ") + "xyz"[c] + ": no uncertainty, so not determined");
    for (std::size_t i = 0; i < gyros_; ++i) out.gyro.push_back(fit_gyro(i, out.board_axis_turned));
    return out;
  }

  /// Turn j's estimate of K(a, c) for its axis c: sign Theta / theta.
  [[nodiscard]] double column_estimate(const Turn& t, std::size_t ch) const { return t.sign * t.angle_deg[ch] / options_.turn_angle_deg; }

  /// Row a of K: each turned column the mean of its turns' estimates; the per-turn variance
  /// pooled over the columns (the turns' noise does not depend on their axis), so that each
  /// column's 1 sigma rests on every turn, not on its own few.
  void fit_row(std::size_t ch, const std::array<bool, 3>& turned, Eigen::Matrix3d& k, Eigen::Matrix3d& k_sigma, int a,
               Eigen::Matrix3d& row_cov) const {
    std::array<double, 3> sum{0.0, 0.0, 0.0}, n{0.0, 0.0, 0.0};
    for (const Turn& t : turns_) {
      sum[static_cast<std::size_t>(t.axis)] += column_estimate(t, ch);
      n[static_cast<std::size_t>(t.axis)] += 1.0;
    }
    double ss = 0.0, dof = 0.0;
    for (const Turn& t : turns_) {
      const auto c = static_cast<std::size_t>(t.axis);
      if (!turned[c]) continue;
      ss += std::pow(column_estimate(t, ch) - sum[c] / n[c], 2);
      dof += 1.0;
    }
    for (std::size_t c = 0; c < 3; ++c) dof -= turned[c] ? 1.0 : 0.0;
    const double per_turn_var = ss / std::max(1.0, dof);
    row_cov.setZero();
    for (std::size_t c = 0; c < 3; ++c) {
      if (!turned[c]) continue;
      const auto col = static_cast<Eigen::Index>(c);
      k(a, col) = sum[c] / n[c];
      row_cov(col, col) = per_turn_var / n[c];
      k_sigma(a, col) = std::sqrt(row_cov(col, col));
    }
  }

  /// The scale apart for the positive and the negative turns about the nominal axis, ppm.
  [[nodiscard]] double asymmetry_ppm(std::size_t ch, const ChipAxisCalibration& axis, double k) const {
    std::array<double, 2> sum{0.0, 0.0}, n{0.0, 0.0};
    for (const Turn& t : turns_) {
      if (t.axis != axis.board_axis) continue;
      const auto side = static_cast<std::size_t>(t.sign > 0.0 ? 0 : 1);
      sum[side] += column_estimate(t, ch);
      n[side] += 1.0;
    }
    return axis.determined && n[0] > 0 && n[1] > 0 ? (sum[0] / n[0] - sum[1] / n[1]) / k * 1e6 : kNan;
  }

  [[nodiscard]] GyroCalibration fit_gyro(std::size_t i, const std::array<bool, 3>& turned) const {
    GyroCalibration g;
    const Eigen::FullPivLU<Eigen::Matrix3d> base(nominal_[i]);
    g.transfer = base.inverse();
    for (int a = 0; a < 3; ++a) {
      const std::size_t ch = static_cast<std::size_t>(a) * gyros_ + i;
      Eigen::Matrix3d row_cov;
      fit_row(ch, turned, g.transfer, g.transfer_1sigma, a, row_cov);
      ChipAxisCalibration& axis = g.axis[static_cast<std::size_t>(a)];
      axis_figures(g.transfer, a, row_cov, turned, nominal_[i], axis);
      axis.asymmetry_ppm = asymmetry_ppm(ch, axis, g.transfer(a, axis.board_axis));
      axis.nonlinearity_ppm_fs = kNan;
      axis.residual_rms_dps = kNan;
    }
    const Eigen::FullPivLU<Eigen::Matrix3d> lu(g.transfer);
    if (!lu.isInvertible()) throw_bad_input("calibrate: gyro " + std::to_string(i + 1) + "'s fitted transfer matrix is singular");
    g.mounting = lu.inverse();
    return g;
  }

  std::span<const double> y_;
  std::size_t gyros_, width_;
  double dt_s_;
  std::vector<Mounting> nominal_;
  TurnOptions options_;
  bool gyro_one_frame_;
  std::vector<Run> runs_;
  std::vector<double> magnitude_;  ///< the array's mean rate magnitude per sample, deg/s
  std::vector<Turn> turns_;
};

/// The signed permutation nearest a fitted transfer matrix: each chip axis reads the board axis
/// of its row's largest entry, with that entry's sign. Empty when two chip axes claim one board
/// axis.
std::optional<Mounting> nearest_signed_permutation(const Eigen::Matrix3d& transfer) {
  Mounting m = Mounting::Zero();
  for (int r = 0; r < 3; ++r) {
    Eigen::Index c = 0;
    transfer.row(r).cwiseAbs().maxCoeff(&c);
    m(c, r) = transfer(r, c) < 0.0 ? -1.0 : 1.0;
  }
  if (!is_signed_permutation(m)) return std::nullopt;
  return m;
}

/// `fit` against the base mounting; without one, first against aligned chips (`guess`: the board
/// frame is gyro 1's), then against the
/// signed permutation nearest each gyro's fit (a chip on the underside reads -x, not x with a
/// scale error of -200 %).
template <typename Fit>
ArrayCalibration with_nominal_mounting(const std::vector<Mounting>& base, int gyros, const Fit& fit) {
  if (!base.empty()) return fit(base, false);
  const ArrayCalibration aligned = fit(std::vector<Mounting>(static_cast<std::size_t>(gyros), Mounting::Identity()), true);
  std::vector<Mounting> nominal;
  for (const GyroCalibration& g : aligned.gyro) nominal.push_back(nearest_signed_permutation(g.transfer).value_or(Mounting::Identity()));
  if (std::all_of(nominal.begin(), nominal.end(), [](const Mounting& m) { return m.isIdentity(); })) return aligned;
  ArrayCalibration again = fit(nominal, false);
  for (std::size_t i = 0; i < aligned.gyro.size(); ++i)
    if (!nearest_signed_permutation(aligned.gyro[i].transfer))
      again.warnings.push_back("gyro " + std::to_string(i + 1) + ": no signed permutation is near its fit; its nominal axes are taken as the chip's own");
  return again;
}

}  // namespace

ArrayCalibration calibrate_rate_table(std::span<const double> samples, int gyros, double dt_s, std::span<const double> reference_dps,
                                      const std::vector<Mounting>& base, const RateTableOptions& options) {
  if (gyros < 1 || !(dt_s > 0.0) || reference_dps.size() % 3 != 0 || samples.size() != reference_dps.size() * static_cast<std::size_t>(gyros))
    throw_bad_input("calibrate: the samples and the reference must have one row each per sample time, 3 axes per gyro");
  if (!base.empty() && base.size() != static_cast<std::size_t>(gyros))
    throw_bad_input("calibrate: the base model's mounting lists " + std::to_string(base.size()) + " gyros, the samples " +
                    std::to_string(gyros));
  return with_nominal_mounting(base, gyros, [&](const std::vector<Mounting>& nominal, bool) {
    return RateTableFit(samples, gyros, dt_s, reference_dps, nominal, options).run();
  });
}

ArrayCalibration calibrate_turns(std::span<const double> samples, int gyros, double dt_s, const std::vector<Mounting>& base,
                                 const TurnOptions& options) {
  if (gyros < 1 || !(dt_s > 0.0) || samples.empty() || samples.size() % (3 * static_cast<std::size_t>(gyros)) != 0)
    throw_bad_input("calibrate: the samples must have 3 axes per gyro");
  if (!base.empty() && base.size() != static_cast<std::size_t>(gyros))
    throw_bad_input("calibrate: the base model's mounting lists " + std::to_string(base.size()) + " gyros, the samples " +
                    std::to_string(gyros));
  if (!(std::abs(options.turn_angle_deg) > 0.0 && std::abs(options.turn_angle_deg) <= 360.0))
    throw_bad_input("calibrate: the turn angle must be in (0, 360] deg");
  return with_nominal_mounting(base, gyros, [&](const std::vector<Mounting>& nominal, bool guess) {
    return TurnFit(samples, gyros, dt_s, nominal, options, guess).run();
  });
}

}  // namespace gyrofuse::core
