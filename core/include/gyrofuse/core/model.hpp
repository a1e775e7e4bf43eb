#pragma once
// The gyro-array model of paper eq. (1)-(4), per axis:
//   y_i(k) = omega(k) + b_i(k) + n_i(k)
//   omega(k+1) = a * omega(k) + w_omega,  var(w_omega) = q_rate
//   b(k+1) = b(k) + w_b,                  cov(w_b) = Q_b  (structure of paper eq. 26)
//   n_i(k) = v_i(k) + c_i(k), v white with cov R = D_sigma C(rho_white) D_sigma, and c the
//   coloured part of a gyro that filters its samples (none in the paper's model):
//   c_i(k+1) = phi_i c_i(k) + u_i(k), stationary 1-sigma ar_sigma_i (docs/fusion.md, "Coloured noise")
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
  /// The coloured part of each gyro's noise: its stationary 1-sigma and AR(1) coefficient phi.
  /// Both empty (white noise, as in the paper) or both N long.
  std::vector<double> ar_sigma_dps;
  std::vector<double> ar_coeff;

  [[nodiscard]] int gyro_count() const { return static_cast<int>(sigma_dps.size()); }
  [[nodiscard]] bool coloured() const { return !ar_sigma_dps.empty(); }
  bool operator==(const ArrayModel&) const = default;
};

/// Returns an empty string when the model is usable, else a message naming the key.
[[nodiscard]] std::string validate(const ArrayModel& model);

/// True when C(rho) = (1-rho) I + rho 1 1^T is positive definite for n gyros.
[[nodiscard]] bool correlation_is_valid(double rho, int n);

/// R = D_sigma C(rho_white) D_sigma, in dps^2: the white part of the noise.
[[nodiscard]] Eigen::MatrixXd white_noise_covariance(const ArrayModel& model);

/// cov(u) of the coloured part's drive: C(rho_white)_ij sqrt(q_i q_j), q_i = ar_sigma_i^2 (1 - phi_i^2),
/// in dps^2; zero for a white model. rho_white correlates the drives as it does the white part.
[[nodiscard]] Eigen::MatrixXd coloured_drive_covariance(const ArrayModel& model);

/// Stationary cov(c): Q_c,ij / (1 - phi_i phi_j), a Schur product of positive semi-definite
/// matrices, so positive semi-definite for any phi; its diagonal is ar_sigma^2. Zero when white.
[[nodiscard]] Eigen::MatrixXd coloured_noise_covariance(const ArrayModel& model);

/// cov(n(k)) = R + cov(c), in dps^2: what single samples scatter by.
[[nodiscard]] Eigen::MatrixXd sample_noise_covariance(const ArrayModel& model);

/// var(w^T mean of n(k) over `steps` consecutive samples), in dps^2, from the lag covariances
/// cov(n_i(k), n_j(k + L)) = R_ij [L = 0] + cov(c)_ij phi_j^L: the level a window's mean of a
/// static combination w of the gyros scatters by (the ARW's level for long windows).
[[nodiscard]] double window_mean_variance(const ArrayModel& model, const Eigen::VectorXd& w, long steps);

/// Q_b[i][j] = rho_bias sqrt(q_i q_j), q_i on the diagonal, in dps^2 (paper eq. 26).
[[nodiscard]] Eigen::MatrixXd bias_increment_covariance(const ArrayModel& model);

}  // namespace gyrofuse::core
