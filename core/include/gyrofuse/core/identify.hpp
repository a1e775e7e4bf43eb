#pragma once
// Cross-gyro noise statistics and identification of the array model from a static capture
// (docs/allan.md, "identify").
#include <Eigen/Core>
#include <functional>
#include <span>
#include <string>
#include <vector>

#include "gyrofuse/core/allan.hpp"
#include "gyrofuse/core/model.hpp"

namespace gyrofuse::core {

/// White-noise covariance across gyros from first differences: for white noise
/// cov(y(k+1) - y(k)) = 2 R, while a slowly moving bias or a constant rate cancels.
/// samples_dps is sample-major (k*N + i); pairs touching a NaN are skipped.
struct WhiteNoiseStats {
  Eigen::MatrixXd covariance_dps2;
  Eigen::MatrixXd correlation;
  double rho_mean = 0.0;   ///< mean off-diagonal correlation
  long long pairs = 0;     ///< difference pairs used
};
[[nodiscard]] WhiteNoiseStats white_noise_statistics(std::span<const double> samples_dps, int n);

/// One channel (gyro and axis) of a static capture.
struct ChannelNoise {
  int gyro = 0;
  int axis = 0;
  AllanCurve curve;
  NoiseReadings readings;
};

struct IdentifiedModel {
  ArrayModel model;
  /// 1-sigma uncertainties of the model parameters, same keys and units.
  struct Uncertainty {
    std::vector<double> sigma_dps;
    std::vector<double> q_bias_dps2;
    double rho_white = 0.0;
    double rho_bias = 0.0;
    /// Per gyro: q_bias_dps2 is only an upper bound, because the capture is too short for its
    /// Allan deviation to flatten (no floor on some axis); its uncertainty is then 0.
    std::vector<bool> q_bias_is_upper_bound;
  } uncertainty;
  std::vector<ChannelNoise> channels;
};

/// A static capture as identify reads it, on demand, so that a caller holding the samples in a
/// compact form never expands all of them at once: one axis (for the white-noise covariance)
/// or one channel (for the Allan deviations) at a time, NaN in the gaps.
struct StaticSamples {
  int axes = 0, gyros = 0;
  size_t count = 0;                                                  ///< samples per channel
  std::function<std::vector<double>(int axis)> axis;                 ///< sample-major [k * N + i]
  std::function<std::vector<double>(int axis, int gyro)> channel;    ///< [k]
};

/// Identifies the model from a static capture. q_rate_dps2 is not observable from a static
/// test and is taken from the caller. What the data supports is identified and what it does not
/// is bounded: where a channel's Allan deviation is still falling at its longest tau, the bias
/// drift gets the upper bound that curve allows (marked in the uncertainty). Throws
/// std::invalid_argument only when even the white noise cannot be estimated, saying what
/// capture would be needed.
[[nodiscard]] IdentifiedModel identify_model(const StaticSamples& samples, double dt_s, double q_rate_dps2);

/// The same from whole axes in memory: axes[a] is sample-major (k*N + i) for axis a.
[[nodiscard]] IdentifiedModel identify_model(const std::vector<std::vector<double>>& axes, int n, double dt_s,
                                             double q_rate_dps2);

}  // namespace gyrofuse::core
