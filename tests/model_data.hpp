#pragma once
// Test data drawn exactly from the array model of paper eq. (1)-(4), independent of the
// simulator: x0 ~ N(0, P0); for each k, x = F x + w, y = H x + v.
#include <Eigen/Cholesky>
#include <vector>

#include "gyrofuse/core/model.hpp"
#include "gyrofuse/core/simulator.hpp"

namespace gyrofuse::test {

struct ModelData {
  std::vector<double> rate_dps;     ///< truth omega(k)
  std::vector<double> samples_dps;  ///< y(k), sample-major [k * N + i]
  std::vector<double> bias_dps;     ///< b(k), sample-major; drawn for coloured models only
};

inline Eigen::MatrixXd chol(const Eigen::MatrixXd& a) {
  if (a.isZero(0.0)) return Eigen::MatrixXd::Zero(a.rows(), a.cols());
  Eigen::LLT<Eigen::MatrixXd> llt(a);
  return llt.matrixL();
}

inline ModelData draw_from_model(const core::ArrayModel& m, long steps, std::uint64_t seed,
                                 double rate_offset_dps = 0.0) {
  const int n = m.gyro_count();
  core::NormalSource normal(seed);
  const Eigen::MatrixXd lr = chol(core::white_noise_covariance(m));
  const Eigen::MatrixXd lq = chol(core::bias_increment_covariance(m));
  auto draw = [&](const Eigen::MatrixXd& l) {
    Eigen::VectorXd e(n);
    for (int i = 0; i < n; ++i) e[i] = normal.next();
    return Eigen::VectorXd(l * e);
  };
  double omega = std::sqrt(m.p0_rate_dps2) * normal.next() + rate_offset_dps;
  Eigen::VectorXd b(n);
  for (int i = 0; i < n; ++i) b[i] = std::sqrt(m.p0_bias_dps2[static_cast<size_t>(i)]) * normal.next();
  // The coloured part c(k+1) = phi c(k) + u, started stationary; a white model draws nothing more.
  const Eigen::MatrixXd lu = chol(core::coloured_drive_covariance(m));
  Eigen::VectorXd c = Eigen::VectorXd::Zero(n);
  if (m.coloured()) c = draw(chol(core::coloured_noise_covariance(m)));
  ModelData d;
  d.rate_dps.reserve(static_cast<size_t>(steps));
  d.samples_dps.reserve(static_cast<size_t>(steps * n));
  for (long k = 0; k < steps; ++k) {
    omega = m.rate_ar_coeff * omega + std::sqrt(m.q_rate_dps2) * normal.next();
    b += draw(lq);
    const Eigen::VectorXd v = draw(lr);
    if (m.coloured()) {
      if (k > 0) c = c.cwiseProduct(Eigen::Map<const Eigen::VectorXd>(m.ar_coeff.data(), n)) + draw(lu);
      for (int i = 0; i < n; ++i) d.bias_dps.push_back(b[i]);
    }
    d.rate_dps.push_back(omega);
    for (int i = 0; i < n; ++i) d.samples_dps.push_back(omega + b[i] + v[i] + c[i]);
  }
  return d;
}

inline core::ArrayModel six_gyro_model(double rho_white = 0.0) {
  core::ArrayModel m;
  m.dt_s = 0.01;
  m.sigma_dps = {0.55, 0.6, 0.65, 0.58, 0.62, 0.6};
  m.q_bias_dps2 = {1e-8, 2e-8, 1.5e-8, 1e-8, 3e-8, 2e-8};
  m.p0_bias_dps2 = {0.01, 0.02, 0.01, 0.015, 0.01, 0.02};
  m.rho_white = rho_white;
  m.rho_bias = 0.3;
  m.rate_ar_coeff = 0.999;
  m.q_rate_dps2 = 1e-4;
  m.p0_rate_dps2 = 1.0;
  return m;
}

/// An array of n gyros in the style of six_gyro_model, for sizes other than the board's.
inline core::ArrayModel gyro_model(int n, double rho_white = 0.0) {
  core::ArrayModel m = six_gyro_model(rho_white);
  m.sigma_dps.clear();
  m.q_bias_dps2.clear();
  m.p0_bias_dps2.clear();
  for (int i = 0; i < n; ++i) {
    m.sigma_dps.push_back(0.55 + 0.02 * i);
    m.q_bias_dps2.push_back(1e-8 * (1 + i % 3));
    m.p0_bias_dps2.push_back(0.01 * (1 + i % 2));
  }
  return m;
}

inline double rms(const std::vector<double>& a, const std::vector<double>& b, size_t from = 0) {
  double s = 0.0;
  for (size_t k = from; k < a.size(); ++k) s += (a[k] - b[k]) * (a[k] - b[k]);
  return std::sqrt(s / static_cast<double>(a.size() - from));
}

}  // namespace gyrofuse::test
