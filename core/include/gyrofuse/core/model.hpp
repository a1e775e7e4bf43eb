#pragma once
// The gyro-array model of paper eq. (1)-(4), per axis:
//   y_i(k) = omega(k) + b_i(k) + n_i(k)
//   omega(k+1) = a * omega(k) + w_omega,  var(w_omega) = q_rate
//   b(k+1) = b(k) + w_b,                  cov(w_b) = Q_b  (structure of paper eq. 26)
//   cov(n) = R = D_sigma C(rho_white) D_sigma
#include <Eigen/Core>
#include <string>
#include <vector>

namespace gyrofuse::core {

inline constexpr int kMaxGyros = 16;

/// Every parameter of the array model; units are in the names (dps = degree per second).
struct ArrayModel {
  double dt_s = 0.01;                ///< sample period
  std::vector<double> sigma_dps;     ///< white-noise 1-sigma per gyro, at the sample rate
  std::vector<double> q_bias_dps2;   ///< bias random-walk increment variance per step
  double rho_white = 0.0;            ///< correlation of white noise across gyros
  double rho_bias = 0.0;             ///< correlation of bias increments across gyros
  double rate_ar_coeff = 1.0;        ///< a in omega(k+1) = a omega(k) + w
  double q_rate_dps2 = 0.0;          ///< var(w_omega) per step
  double p0_rate_dps2 = 1.0;         ///< initial variance of omega
  std::vector<double> p0_bias_dps2;  ///< initial variance of each bias (P0 is diagonal)

  [[nodiscard]] int gyro_count() const { return static_cast<int>(sigma_dps.size()); }
  bool operator==(const ArrayModel&) const = default;
};

/// Returns an empty string when the model is usable, else a message naming the key.
[[nodiscard]] std::string validate(const ArrayModel& model);

/// True when C(rho) = (1-rho) I + rho 1 1^T is positive definite for n gyros.
[[nodiscard]] bool correlation_is_valid(double rho, int n);

/// R = D_sigma C(rho_white) D_sigma, in dps^2.
[[nodiscard]] Eigen::MatrixXd white_noise_covariance(const ArrayModel& model);

/// Q_b[i][j] = rho_bias sqrt(q_i q_j), q_i on the diagonal, in dps^2 (paper eq. 26).
[[nodiscard]] Eigen::MatrixXd bias_increment_covariance(const ArrayModel& model);

}  // namespace gyrofuse::core
