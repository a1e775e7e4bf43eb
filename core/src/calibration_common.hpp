#pragma once
// What the calibrations share (private to core/): the rests and moving runs of a reference, the
// bias between rests, each chip axis's figures against its nominal board axis, and the nominal
// mounting of a fit (docs/calibration.md).
#include <Eigen/LU>
#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <optional>
#include <span>
#include <string>
#include <vector>

#include "gyrofuse/core/calibration.hpp"

namespace gyrofuse::core::calibration_detail {

inline constexpr double kNan = std::numeric_limits<double>::quiet_NaN();

/// A run of consecutive samples [begin, end), at rest or moving.
struct Run {
  std::size_t begin = 0, end = 0;
  bool rest = false;
};

/// The samples split into rests and moving runs, each rest trimmed by `settle` samples at both
/// ends (a rest that keeps nothing is dropped).
inline std::vector<Run> split_runs(std::span<const double> ref, double threshold, std::size_t settle) {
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
  RestBias(std::span<const double> samples, std::size_t width, const std::vector<Run>& runs) : within_ss_(width, 0.0) {
    for (const Run& r : runs) {
      if (!r.rest) continue;
      centre_.push_back(0.5 * static_cast<double>(r.begin + r.end - 1));
      count_.push_back(static_cast<double>(r.end - r.begin));
      std::vector<double> mean(width, 0.0);
      for (std::size_t k = r.begin; k < r.end; ++k)
        for (std::size_t c = 0; c < width; ++c) mean[c] += samples[k * width + c];
      for (double& m : mean) m /= count_.back();
      for (std::size_t k = r.begin; k < r.end; ++k)
        for (std::size_t c = 0; c < width; ++c) {
          const double d = samples[k * width + c] - mean[c];
          within_ss_[c] += d * d;
        }
      within_dof_ += count_.back() - 1.0;
      mean_.push_back(std::move(mean));
    }
  }
  /// The rests (index, weight) that the bias at sample k interpolates: one or two.
  struct Share {
    std::size_t rest = 0;
    double weight = 0.0;
  };
  [[nodiscard]] std::array<Share, 2> shares(double k) const {
    const auto hi = static_cast<std::size_t>(std::upper_bound(centre_.begin(), centre_.end(), k) - centre_.begin());
    if (hi == 0) return {Share{0, 1.0}, Share{0, 0.0}};
    if (hi == centre_.size()) return {Share{hi - 1, 1.0}, Share{hi - 1, 0.0}};
    const double w = (k - centre_[hi - 1]) / (centre_[hi] - centre_[hi - 1]);
    return {Share{hi - 1, 1.0 - w}, Share{hi, w}};
  }
  [[nodiscard]] double rest_samples(std::size_t rest) const { return count_[rest]; }
  /// A channel's sample variance about the rests' means, pooled over the rests: its white noise.
  [[nodiscard]] double white_variance(std::size_t channel) const { return within_dof_ > 0.0 ? within_ss_[channel] / within_dof_ : kNan; }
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
  std::vector<double> within_ss_;
  double within_dof_ = 0.0;
};

/// The nominal board axis of chip axis r under mounting M (rate_board = M rate_chip): the
/// largest entry of column r.
inline void nominal_axis(const Mounting& m, int r, ChipAxisCalibration& a) {
  Eigen::Index c = 0;
  m.col(r).cwiseAbs().maxCoeff(&c);
  a.board_axis = static_cast<int>(c);
  a.sign = m(c, r) < 0.0 ? -1.0 : 1.0;
}

/// Scale-factor error and misalignment of chip axis a (row a of K) against its nominal board axis,
/// with their 1 sigma by the delta method on the row's 3 x 3 covariance over the board axes;
/// NaN where a board axis it needs was not turned.
inline void axis_figures(const Eigen::Matrix3d& k_matrix, int a, const Eigen::Matrix3d& row_cov, const std::array<bool, 3>& turned,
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

}  // namespace gyrofuse::core::calibration_detail
