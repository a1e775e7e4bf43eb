#include "gyrofuse/core/model.hpp"

#include <cmath>
#include <sstream>

namespace gyrofuse::core {

bool correlation_is_valid(double rho, int n) {
  // Eigenvalues of C(rho): 1 - rho (n-1 times) and 1 + (n-1) rho.
  if (!std::isfinite(rho)) return false;
  if (n == 1) return std::abs(rho) <= 1.0;
  return rho < 1.0 && 1.0 + (n - 1) * rho > 0.0;
}

namespace {
void validate_coloured(const ArrayModel& m, std::ostringstream& err) {
  const size_t n = m.sigma_dps.size();
  if (m.ar_sigma_dps.size() != n || m.ar_coeff.size() != n) {
    err << "ar_sigma_dps and ar_coeff must both list " << n << " gyros (one per gyro), got " << m.ar_sigma_dps.size()
        << " and " << m.ar_coeff.size();
    return;
  }
  for (size_t i = 0; i < n; ++i) {
    if (!std::isfinite(m.ar_sigma_dps[i]) || m.ar_sigma_dps[i] < 0.0) {
      err << "ar_sigma_dps[" << i << "] must be >= 0, got " << m.ar_sigma_dps[i];
      return;
    }
    if (!std::isfinite(m.ar_coeff[i]) || std::abs(m.ar_coeff[i]) >= 1.0) {
      err << "ar_coeff[" << i << "] must be in (-1, 1) (a stationary AR(1)), got " << m.ar_coeff[i];
      return;
    }
  }
}
}  // namespace

std::string validate(const ArrayModel& m) {
  std::ostringstream err;
  const int n = m.gyro_count();
  auto positive_finite = [](double v) { return std::isfinite(v) && v > 0.0; };
  auto nonneg_finite = [](double v) { return std::isfinite(v) && v >= 0.0; };
  if (n < 1 || n > kMaxGyros) {
    err << "sigma_dps must list 1.." << kMaxGyros << " gyros, got " << n;
  } else if (static_cast<int>(m.q_bias_dps2.size()) != n) {
    err << "q_bias_dps2 has " << m.q_bias_dps2.size() << " entries, sigma_dps has " << n;
  } else if (static_cast<int>(m.p0_bias_dps2.size()) != n) {
    err << "p0_bias_dps2 has " << m.p0_bias_dps2.size() << " entries, sigma_dps has " << n;
  } else if (!positive_finite(m.dt_s) || m.dt_s > 3600.0) {
    err << "dt_s must be in (0, 3600] s, got " << m.dt_s;
  } else if (!std::isfinite(m.rate_ar_coeff) || std::abs(m.rate_ar_coeff) > 1.0) {
    err << "rate_ar_coeff must be in [-1, 1], got " << m.rate_ar_coeff;
  } else if (!nonneg_finite(m.q_rate_dps2)) {
    err << "q_rate_dps2 must be >= 0, got " << m.q_rate_dps2;
  } else if (!positive_finite(m.p0_rate_dps2)) {
    err << "p0_rate_dps2 must be > 0, got " << m.p0_rate_dps2;
  } else if (!correlation_is_valid(m.rho_white, n)) {
    err << "rho_white = " << m.rho_white << " does not give a positive-definite correlation for "
        << n << " gyros (need -1/(N-1) < rho < 1)";
  } else if (!correlation_is_valid(m.rho_bias, n)) {
    err << "rho_bias = " << m.rho_bias << " does not give a positive-definite correlation for "
        << n << " gyros (need -1/(N-1) < rho < 1)";
  } else {
    for (int i = 0; i < n; ++i) {
      if (!positive_finite(m.sigma_dps[i])) {
        err << "sigma_dps[" << i << "] must be > 0, got " << m.sigma_dps[i];
        break;
      }
      if (!nonneg_finite(m.q_bias_dps2[i])) {
        err << "q_bias_dps2[" << i << "] must be >= 0, got " << m.q_bias_dps2[i];
        break;
      }
      if (!positive_finite(m.p0_bias_dps2[i])) {
        err << "p0_bias_dps2[" << i << "] must be > 0, got " << m.p0_bias_dps2[i];
        break;
      }
    }
  }
  if (err.tellp() == 0 && (!m.ar_sigma_dps.empty() || !m.ar_coeff.empty())) validate_coloured(m, err);
  return err.str();
}

namespace {
Eigen::MatrixXd correlated(const std::vector<double>& var, double rho) {
  const int n = static_cast<int>(var.size());
  Eigen::MatrixXd c(n, n);
  for (int i = 0; i < n; ++i)
    for (int j = 0; j < n; ++j)
      c(i, j) = (i == j) ? var[i] : rho * std::sqrt(var[i] * var[j]);
  return c;
}
}  // namespace

Eigen::MatrixXd white_noise_covariance(const ArrayModel& m) {
  std::vector<double> var(m.sigma_dps.size());
  for (size_t i = 0; i < var.size(); ++i) var[i] = m.sigma_dps[i] * m.sigma_dps[i];
  return correlated(var, m.rho_white);
}

Eigen::MatrixXd bias_increment_covariance(const ArrayModel& m) {
  return correlated(m.q_bias_dps2, m.rho_bias);
}

Eigen::MatrixXd coloured_drive_covariance(const ArrayModel& m) {
  const size_t n = m.sigma_dps.size();
  if (!m.coloured()) return Eigen::MatrixXd::Zero(static_cast<Eigen::Index>(n), static_cast<Eigen::Index>(n));
  std::vector<double> q(n);
  for (size_t i = 0; i < n; ++i) q[i] = m.ar_sigma_dps[i] * m.ar_sigma_dps[i] * (1.0 - m.ar_coeff[i] * m.ar_coeff[i]);
  return correlated(q, m.rho_white);
}

Eigen::MatrixXd coloured_noise_covariance(const ArrayModel& m) {
  Eigen::MatrixXd c = coloured_drive_covariance(m);
  if (!m.coloured()) return c;
  for (Eigen::Index i = 0; i < c.rows(); ++i)
    for (Eigen::Index j = 0; j < c.cols(); ++j)
      c(i, j) = i == j ? m.ar_sigma_dps[static_cast<size_t>(i)] * m.ar_sigma_dps[static_cast<size_t>(i)]
                       : c(i, j) / (1.0 - m.ar_coeff[static_cast<size_t>(i)] * m.ar_coeff[static_cast<size_t>(j)]);
  return c;
}

Eigen::MatrixXd sample_noise_covariance(const ArrayModel& m) {
  Eigen::MatrixXd r = white_noise_covariance(m);
  if (m.coloured()) r += coloured_noise_covariance(m);
  return r;
}

namespace {
/// sum_{L=1}^{n-1} (n - L) phi^L = phi (n (1 - phi) - (1 - phi^n)) / (1 - phi)^2.
double weighted_lag_sum(double phi, long n) {
  if (phi == 0.0 || n < 2) return 0.0;
  const double dn = static_cast<double>(n);
  return phi * (dn * (1.0 - phi) - (1.0 - std::pow(phi, dn))) / ((1.0 - phi) * (1.0 - phi));
}
}  // namespace

double window_mean_variance(const ArrayModel& m, const Eigen::VectorXd& w, long steps) {
  const double n = static_cast<double>(steps);
  double var = w.dot(white_noise_covariance(m) * w) / n;
  if (!m.coloured()) return var;
  const Eigen::MatrixXd c = coloured_noise_covariance(m);
  for (Eigen::Index i = 0; i < w.size(); ++i)
    for (Eigen::Index j = 0; j < w.size(); ++j) {
      // sum over k, l of phi_j^(l-k) for l >= k and phi_i^(k-l) for k > l
      const double pairs = n + weighted_lag_sum(m.ar_coeff[static_cast<size_t>(i)], steps) +
                           weighted_lag_sum(m.ar_coeff[static_cast<size_t>(j)], steps);
      var += w[i] * w[j] * c(i, j) * pairs / (n * n);
    }
  return var;
}

}  // namespace gyrofuse::core
