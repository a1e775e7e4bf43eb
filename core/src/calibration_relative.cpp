// Calibration relative to the array in motion, with no reference (docs/calibration.md, "In motion,
// relative to the array").
#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <Eigen/LU>
#include <algorithm>
#include <cmath>
#include <string>
#include <vector>

#include "calibration_common.hpp"
#include "gyrofuse/base/error.hpp"
#include "gyrofuse/core/calibration.hpp"

namespace gyrofuse::core {

namespace {

using namespace calibration_detail;

/// One gyro's least squares against a regressor per sample: y_chip = K omega + b over the moved
/// board axes and a constant, with the cluster-robust covariance over fixed blocks.
class BlockFit {
 public:
  BlockFit(std::vector<int> moved, std::size_t block) : moved_(std::move(moved)), block_(block) {
    const auto q = static_cast<Eigen::Index>(moved_.size() + 1);
    gram_ = Eigen::MatrixXd::Zero(q, q);
    rhs_ = Eigen::MatrixXd::Zero(q, 3);
  }
  [[nodiscard]] Eigen::VectorXd design(const Eigen::Vector3d& omega) const {
    Eigen::VectorXd w(static_cast<Eigen::Index>(moved_.size() + 1));
    for (std::size_t j = 0; j < moved_.size(); ++j) w(static_cast<Eigen::Index>(j)) = omega(moved_[j]);
    w(w.size() - 1) = 1.0;
    return w;
  }
  void accumulate(const Eigen::VectorXd& w, const Eigen::Vector3d& y) {
    gram_.noalias() += w * w.transpose();
    rhs_.noalias() += w * y.transpose();
  }
  /// Solves the normal equations (LDLT, checked); false for a singular design, or one whose
  /// moved axes' motions are nearly proportional (their correlation matrix's smallest eigenvalue
  /// under 1e-3: a sine about all axes at once), which would fit noise.
  bool solve() {
    ldlt_.compute(gram_);
    if (ldlt_.info() != Eigen::Success || !(ldlt_.vectorD().minCoeff() > 1e-12 * gram_.diagonal().maxCoeff())) return false;
    if (!distinct_motions()) return false;
    coef_ = ldlt_.solve(rhs_);
    meat_.assign(3, Eigen::MatrixXd::Zero(gram_.rows(), gram_.cols()));
    score_ = Eigen::MatrixXd::Zero(gram_.rows(), 3);
    return true;
  }
  [[nodiscard]] bool distinct_motions() const {
    const Eigen::Index p = gram_.rows() - 1;
    const double n = gram_(p, p);
    const Eigen::VectorXd mean = gram_.col(p).head(p) / n;
    const Eigen::MatrixXd cov = gram_.topLeftCorner(p, p) / n - mean * mean.transpose();
    const Eigen::VectorXd scale = cov.diagonal().cwiseSqrt().cwiseInverse();
    const Eigen::MatrixXd corr = scale.asDiagonal() * cov * scale.asDiagonal();
    return Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd>(corr, Eigen::EigenvaluesOnly).eigenvalues().minCoeff() > 1e-3;
  }

  /// One sample's residual into its block's score; the block closes every `block_` samples.
  void add_residual(std::size_t k, const Eigen::VectorXd& w, const Eigen::Vector3d& y) {
    const Eigen::Vector3d e = y - coef_.transpose() * w;
    score_.noalias() += w * e.transpose();
    rss_ += e.cwiseProduct(e);
    ++count_;
    if ((k + 1) % block_ == 0) close_block();
  }
  void close_block() {
    for (Eigen::Index r = 0; r < 3; ++r) meat_[static_cast<std::size_t>(r)].noalias() += score_.col(r) * score_.col(r).transpose();
    score_.setZero();
    ++blocks_;
  }
  /// Row r of K over the board axes (the moved ones fitted, the others from `base`), its 3 x 3
  /// covariance (CR1), and the residual RMS.
  void row(int r, Eigen::Matrix3d& k, Eigen::Matrix3d& cov, double& rms) const {
    const Eigen::MatrixXd bread = ldlt_.solve(Eigen::MatrixXd::Identity(gram_.rows(), gram_.cols()));
    const double j = static_cast<double>(blocks_);
    const Eigen::MatrixXd c = bread * meat_[static_cast<std::size_t>(r)] * bread * (j > 1.0 ? j / (j - 1.0) : 1.0);
    cov.setZero();
    for (std::size_t a = 0; a < moved_.size(); ++a) {
      k(r, moved_[a]) = coef_(static_cast<Eigen::Index>(a), r);
      for (std::size_t b = 0; b < moved_.size(); ++b) cov(moved_[a], moved_[b]) = c(static_cast<Eigen::Index>(a), static_cast<Eigen::Index>(b));
    }
    rms = std::sqrt(rss_(r) / std::max<double>(1.0, static_cast<double>(count_)));
  }

 private:
  std::vector<int> moved_;
  std::size_t block_;
  Eigen::MatrixXd gram_, rhs_, coef_, score_;
  Eigen::LDLT<Eigen::MatrixXd> ldlt_;
  std::vector<Eigen::MatrixXd> meat_;
  Eigen::Vector3d rss_ = Eigen::Vector3d::Zero();
  std::size_t count_ = 0, blocks_ = 0;
};

/// The samples as chip vectors: y(k, i) is gyro i's three chip axes at sample k.
class ArraySamples {
 public:
  ArraySamples(std::span<const double> samples, std::size_t gyros) : y_(samples), n_(gyros) {}
  [[nodiscard]] std::size_t count() const { return y_.size() / (3 * n_); }
  [[nodiscard]] std::size_t gyros() const { return n_; }
  [[nodiscard]] Eigen::Vector3d y(std::size_t k, std::size_t i) const {
    return {y_[(k * 3) * n_ + i], y_[(k * 3 + 1) * n_ + i], y_[(k * 3 + 2) * n_ + i]};
  }

 private:
  std::span<const double> y_;
  std::size_t n_;
};

/// The relative fit, gyro by gyro, against the leave-one-out mean of the nominal readings.
class RelativeFit {
 public:
  RelativeFit(const ArraySamples& s, std::vector<Mounting> nominal, std::size_t block, double min_excitation_dps)
      : s_(s), nominal_(std::move(nominal)), block_(block) {
    choose_axes(min_excitation_dps);
  }

  ArrayCalibration run() {
    ArrayCalibration out;
    out.method = CalibrationMethod::kRelative;
    out.board_axis_turned = turned_;
    out.moving_samples = static_cast<long long>(s_.count());
    for (std::size_t i = 0; i < s_.gyros(); ++i) out.gyro.push_back(fit_gyro(i));
    return out;
  }

 private:
  /// The array's nominal board-frame sum at sample k, and the mean of the others' for gyro i.
  [[nodiscard]] Eigen::Vector3d sum(std::size_t k) const {
    Eigen::Vector3d total = Eigen::Vector3d::Zero();
    for (std::size_t j = 0; j < s_.gyros(); ++j) total += nominal_[j] * s_.y(k, j);
    return total;
  }
  [[nodiscard]] Eigen::Vector3d others(std::size_t k, std::size_t i) const {
    return (sum(k) - nominal_[i] * s_.y(k, i)) / static_cast<double>(s_.gyros() - 1);
  }

  void choose_axes(double min_excitation_dps) {
    Eigen::Vector3d mean = Eigen::Vector3d::Zero(), ss = Eigen::Vector3d::Zero();
    const double n = static_cast<double>(s_.count()), gyros = static_cast<double>(s_.gyros());
    for (std::size_t k = 0; k < s_.count(); ++k) mean += sum(k) / gyros / n;
    for (std::size_t k = 0; k < s_.count(); ++k) ss += (sum(k) / gyros - mean).cwiseAbs2();
    for (int c = 0; c < 3; ++c) {
      turned_[static_cast<std::size_t>(c)] = std::sqrt(ss(c) / n) > min_excitation_dps;
      if (turned_[static_cast<std::size_t>(c)]) moved_.push_back(c);
    }
    if (moved_.empty()) throw_bad_input("calibrate --relative: the array does not move faster than the excitation threshold on any axis");
  }

  [[nodiscard]] GyroCalibration fit_gyro(std::size_t i) const {
    BlockFit fit(moved_, block_);
    for (std::size_t k = 0; k < s_.count(); ++k) fit.accumulate(fit.design(others(k, i)), s_.y(k, i));
    if (!fit.solve())
      throw_bad_input("calibrate --relative: the array's motions about the moved axes are nearly proportional (a sine about all axes at "
                      "once, say), so their columns cannot be told apart: turn about each axis on its own");
    for (std::size_t k = 0; k < s_.count(); ++k) fit.add_residual(k, fit.design(others(k, i)), s_.y(k, i));
    GyroCalibration g;
    const Eigen::FullPivLU<Eigen::Matrix3d> base(nominal_[i]);
    g.transfer = base.inverse();
    for (int a = 0; a < 3; ++a) {
      Eigen::Matrix3d cov;
      ChipAxisCalibration& c = g.axis[static_cast<std::size_t>(a)];
      fit.row(a, g.transfer, cov, c.residual_rms_dps);
      for (int b = 0; b < 3; ++b) g.transfer_1sigma(a, b) = std::sqrt(std::max(0.0, cov(b, b)));
      axis_figures(g.transfer, a, cov, turned_, nominal_[i], c);
      c.nonlinearity_ppm_fs = c.asymmetry_ppm = c.asymmetry_1sigma_ppm = c.scale_quadratic_ppm_per_dps = c.scale_quadratic_1sigma_ppm_per_dps = kNan;
      c.scale_ppm_per_c = c.scale_ppm_per_c_1sigma = c.bias_dps = c.bias_1sigma_dps = kNan;
    }
    const Eigen::FullPivLU<Eigen::Matrix3d> lu(g.transfer);
    if (!lu.isInvertible()) throw_bad_input("calibrate --relative: gyro " + std::to_string(i + 1) + "'s fitted transfer matrix is singular");
    g.mounting = lu.inverse();
    return g;
  }

  const ArraySamples& s_;
  std::vector<Mounting> nominal_;
  std::size_t block_;
  std::array<bool, 3> turned_{false, false, false};
  std::vector<int> moved_;
};

/// Each chip's nominal mounting without a base: the signed permutation nearest its fit against
/// gyro 1's readings (gyro 1 is the board frame).
std::vector<Mounting> nominal_against_gyro_one(const ArraySamples& s, std::size_t block) {
  std::vector<Mounting> nominal{Mounting::Identity()};
  const std::vector<int> all{0, 1, 2};
  for (std::size_t i = 1; i < s.gyros(); ++i) {
    BlockFit fit(all, block);
    for (std::size_t k = 0; k < s.count(); ++k) fit.accumulate(fit.design(s.y(k, 0)), s.y(k, i));
    if (!fit.solve()) throw_bad_input("calibrate --relative: gyro 1 does not move about every axis, so no mounting can be found against it (pass --model)");
    Eigen::Matrix3d k = Eigen::Matrix3d::Identity(), cov;
    double rms = 0.0;
    for (int a = 0; a < 3; ++a) fit.row(a, k, cov, rms);
    nominal.push_back(nearest_signed_permutation(k).value_or(Mounting::Identity()));
  }
  return nominal;
}

}  // namespace

ArrayCalibration calibrate_relative(std::span<const double> samples, int gyros, double dt_s, const std::vector<Mounting>& base,
                                    const RelativeOptions& options) {
  if (gyros < 2) throw_bad_input("calibrate --relative: needs at least 2 gyros (each is fitted against the others)");
  if (!(dt_s > 0.0) || samples.empty() || samples.size() % (3 * static_cast<std::size_t>(gyros)) != 0)
    throw_bad_input("calibrate --relative: the samples must have 3 axes per gyro");
  if (!base.empty() && base.size() != static_cast<std::size_t>(gyros))
    throw_bad_input("calibrate --relative: the base model's mounting lists " + std::to_string(base.size()) + " gyros, the samples " +
                    std::to_string(gyros));
  if (!(options.block_s > 0.0 && options.min_excitation_dps >= 0.0)) throw_bad_input("calibrate --relative: block_s must be > 0");
  const ArraySamples s(samples, static_cast<std::size_t>(gyros));
  const auto block = std::max<std::size_t>(1, static_cast<std::size_t>(std::lround(options.block_s / dt_s)));
  const std::vector<Mounting> nominal = base.empty() ? nominal_against_gyro_one(s, block) : base;
  return RelativeFit(s, nominal, block, options.min_excitation_dps).run();
}

}  // namespace gyrofuse::core
