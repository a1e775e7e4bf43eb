// Kalman fusers with a shaping state per gyro (docs/fusion.md, "Coloured noise").
#include "coloured_fusion.hpp"

#include <Eigen/Cholesky>
#include <algorithm>
#include <cmath>
#include <limits>
#include <string>

#include "gyrofuse/base/error.hpp"

namespace gyrofuse::core::detail {

namespace {

/// L^-1 of R = L L^T, checked: the whitening W with W R W^T = I.
Eigen::MatrixXd whitening(const Eigen::MatrixXd& r, const char* what) {
  const Eigen::LLT<Eigen::MatrixXd> llt(r);
  if (llt.info() != Eigen::Success) throw_bad_input(std::string(what) + " is not positive definite");
  return llt.matrixL().solve(Eigen::MatrixXd::Identity(r.rows(), r.cols()));
}

/// Shaping states per gyro: N for a coloured model, none for a white one.
Eigen::Index shaping_states(const ArrayModel& m) { return m.coloured() ? m.gyro_count() : 0; }

/// F, Q and P0 of the shaping states appended after `lead` states of the white design.
void append_shaping(const ArrayModel& m, const Eigen::VectorXd& f_lead, const Eigen::MatrixXd& q_lead,
                    const Eigen::MatrixXd& p0_lead, ColouredDesign& d) {
  const Eigen::Index lead = f_lead.size(), n = shaping_states(m), states = lead + n;
  d.f.resize(states);
  d.f.head(lead) = f_lead;
  d.q = Eigen::MatrixXd::Zero(states, states);
  d.q.topLeftCorner(lead, lead) = q_lead;
  d.p0 = Eigen::MatrixXd::Zero(states, states);
  d.p0.topLeftCorner(lead, lead) = p0_lead;
  if (n == 0) return;
  d.f.tail(n) = Eigen::Map<const Eigen::VectorXd>(m.ar_coeff.data(), n);
  d.q.bottomRightCorner(n, n) = coloured_drive_covariance(m);
  d.p0.bottomRightCorner(n, n) = coloured_noise_covariance(m);  // c starts stationary
}

Eigen::MatrixXd diagonal(const std::vector<double>& v) {
  return Eigen::Map<const Eigen::VectorXd>(v.data(), static_cast<Eigen::Index>(v.size())).asDiagonal();
}

}  // namespace

Eigen::MatrixXd difference_matrix(int n) {
  Eigen::MatrixXd d = Eigen::MatrixXd::Zero(n - 1, n);
  for (int j = 0; j + 1 < n; ++j) {
    d(j, j) = 1.0;
    d(j, j + 1) = -1.0;
  }
  return d;
}

ColouredDesign coloured_sequential_design(const ArrayModel& m) {
  const Eigen::Index n = m.gyro_count();
  Eigen::VectorXd f_lead = Eigen::VectorXd::Ones(n + 1);
  f_lead[0] = m.rate_ar_coeff;
  Eigen::MatrixXd q_lead = Eigen::MatrixXd::Zero(n + 1, n + 1), p0_lead = Eigen::MatrixXd::Zero(n + 1, n + 1);
  q_lead(0, 0) = m.q_rate_dps2;
  q_lead.bottomRightCorner(n, n) = bias_increment_covariance(m);
  p0_lead(0, 0) = m.p0_rate_dps2;
  p0_lead.bottomRightCorner(n, n) = diagonal(m.p0_bias_dps2);
  ColouredDesign d;
  append_shaping(m, f_lead, q_lead, p0_lead, d);
  Eigen::MatrixXd h = Eigen::MatrixXd::Zero(n, d.f.size());  // y = [1 | I | I] x + v
  h.col(0).setOnes();
  h.block(0, 1, n, n).setIdentity();
  if (m.coloured()) h.rightCols(n).setIdentity();
  const Eigen::MatrixXd w = whitening(white_noise_covariance(m), "measurement covariance R");
  d.h = w * h;
  d.wm = w;
  d.out_y = Eigen::VectorXd::Zero(n);
  d.out_x = Eigen::VectorXd::Unit(d.f.size(), 0);
  d.u = Eigen::VectorXd::Zero(n);
  return d;
}

ColouredDesign coloured_dynamic_design(const ArrayModel& m, const Eigen::VectorXd& w, const Eigen::VectorXd& g) {
  const Eigen::Index n = m.gyro_count();
  const Eigen::MatrixXd diff = difference_matrix(m.gyro_count());
  ColouredDesign d;
  append_shaping(m, Eigen::VectorXd::Ones(n - 1), diff * bias_increment_covariance(m) * diff.transpose(),
                 diff * diagonal(m.p0_bias_dps2) * diff.transpose(), d);
  Eigen::MatrixXd h = Eigen::MatrixXd::Zero(n - 1, d.f.size());  // z = D y = [I | D] x + D v
  h.leftCols(n - 1).setIdentity();
  if (m.coloured()) h.rightCols(n) = diff;
  const Eigen::MatrixXd r = white_noise_covariance(m);
  const Eigen::MatrixXd wz = whitening(diff * r * diff.transpose(), "D R D^T");
  d.h = wz * h;
  d.wm = wz * diff;
  d.out_y = w;
  d.out_x = Eigen::VectorXd::Zero(d.f.size());
  d.out_x.head(n - 1) = -g;
  if (m.coloured()) d.out_x.tail(n) = -w;
  d.u = wz * diff * r * w;  // cov(W D v, w^T v)
  d.direct_var = w.dot(r * w);
  return d;
}

template <typename S>
ColouredKfFuser<S>::ColouredKfFuser(const ColouredDesign& design, int axes, bool steady_state)
    : f_(design.f.cast<S>()), out_y_(design.out_y.cast<S>()), out_x_(design.out_x.cast<S>()),
      hu_((design.h.transpose() * design.u).cast<S>()), q_(design.q.cast<S>()), h_(design.h.cast<S>()),
      wm_(design.wm.cast<S>()), direct_var_(static_cast<S>(design.direct_var)), reads_samples_(design.direct_var > 0.0),
      axes_(axes) {
  const Eigen::Index n = f_.size();
  p_ = design.p0.cast<S>();
  l_ = po_ = Vec::Zero(n);
  gain_ = Mat::Zero(n, h_.rows());
  for (auto& x : x_) x = Vec::Zero(n);
  yw_ = Vec::Zero(h_.rows());
  carried_ = Vec::Zero(n);
  if (steady_state) settle();
}

/// P = F P F^T + Q (paper eq. 19), then each whitened reading as a scalar update (eq. 20-25):
/// L = P h^T, lambda = 1 / (h L + 1), P -= lambda L L^T; gain_ keeps lambda L per reading.
template <typename S>
void ColouredKfFuser<S>::covariance_step(bool measured) {
  const Eigen::Index n = f_.size();
  for (Eigen::Index c = 0; c < n; ++c)
    for (Eigen::Index r = c; r < n; ++r)
      p_(r, c) = p_(c, r) = f_[r] * p_(r, c) * f_[c] + q_(r, c);
  if (!measured) return;
  for (Eigen::Index i = 0; i < h_.rows(); ++i) {
    l_.noalias() = p_ * h_.row(i).transpose();
    const S lambda = S(1) / (h_.row(i).dot(l_) + S(1));
    gain_.col(i) = lambda * l_;
    p_.noalias() -= gain_.col(i) * l_.transpose();
  }
}

/// Runs the recursion until the gains settle (the filter's Riccati fixed point); the covariance
/// then stays as it is.
template <typename S>
void ColouredKfFuser<S>::settle() {
  constexpr long kMaxSteps = 20'000'000;
  Mat before = gain_;
  for (long k = 1; k <= kMaxSteps; ++k) {
    covariance_step(true);
    if (k % 1000 != 0) continue;
    const S change = (gain_ - before).cwiseAbs().maxCoeff();
    if (change <= S(1e-12) * gain_.cwiseAbs().maxCoeff() && std::isfinite(static_cast<double>(change))) {
      frozen_ = true;
      sigma_ = std::sqrt(output_variance());
      return;
    }
    before = gain_;
  }
  throw_bad_input("--steady-state: the filter with coloured noise did not settle within " + std::to_string(kMaxSteps) +
                  " steps (a mode the measurements cannot see is driven by process noise)");
}

/// var(e) = o^T P o + 2 o^T P H'^T u + var(out_y . v), o = out_x.
template <typename S>
S ColouredKfFuser<S>::output_variance() {
  po_.noalias() = p_ * out_x_;
  return std::max(S(0), out_x_.dot(po_) + S(2) * hu_.dot(po_) + direct_var_);
}

template <typename S>
void ColouredKfFuser<S>::step_axes(const std::span<const S>* y, RateEstimate<S>* out) {
  if (!frozen_) covariance_step(true);
  for (int a = 0; a < axes_; ++a) {
    Vec& x = x_[static_cast<size_t>(a)];
    const Eigen::Map<const Vec> ya(y[a].data(), wm_.cols());
    yw_.noalias() = wm_ * ya;
    x.array() *= f_.array();
    for (Eigen::Index i = 0; i < h_.rows(); ++i) x += gain_.col(i) * (yw_[i] - h_.row(i).dot(x));
    out[a] = {out_y_.dot(ya) + out_x_.dot(x), S(0)};
  }
  const S var = frozen_ ? sigma_ * sigma_ : output_variance();
  for (int a = 0; a < axes_; ++a) out[a].sigma_dps = frozen_ ? sigma_ : std::sqrt(var);
  if (window_on_) track_window(true, var);
}

template <typename S>
void ColouredKfFuser<S>::skip_axes(RateEstimate<S>* out) {
  if (!frozen_) covariance_step(false);
  for (int a = 0; a < axes_; ++a) x_[static_cast<size_t>(a)].array() *= f_.array();
  const S nan = std::numeric_limits<S>::quiet_NaN();
  const S sigma = reads_samples_ ? nan : std::sqrt(output_variance());
  for (int a = 0; a < axes_; ++a) out[a] = {reads_samples_ ? nan : out_x_.dot(x_[static_cast<size_t>(a)]), sigma};
  if (window_on_) track_window(false, nan);
}

template <typename S>
void ColouredKfFuser<S>::start_window() {
  window_on_ = true;
  window_valid_ = true;
  window_var_ = 0.0;
  carried_.setZero();
}

/// The error e_k = -o . x_err_k + out_y . v_k, and x_err_k = A_k x_err_{k-1} + (noise of step k)
/// with A_k = prod_i (I - lambda_i L_i h_i) F. With c_k = cov(x_err_k, sum of e_j, j < k):
/// c_k = A_k (c_{k-1} + cov(x_err_{k-1}, e_{k-1})), var(sum) grows by -2 o . c_k + var(e_k).
template <typename S>
void ColouredKfFuser<S>::track_window(bool measured, S output_var) {
  carried_.array() *= f_.array();
  if (!measured) {
    window_valid_ = false;
    return;
  }
  for (Eigen::Index i = 0; i < h_.rows(); ++i) carried_ -= gain_.col(i) * h_.row(i).dot(carried_);
  window_var_ += static_cast<double>(-S(2) * out_x_.dot(carried_) + output_var);
  l_ = out_x_ + hu_;
  carried_.noalias() -= p_ * l_;  // + cov(x_err_k, e_k) = -P (o + H'^T u)
}

template <typename S>
WindowVariance ColouredKfFuser<S>::window(long steps) const {
  const double n = static_cast<double>(steps);
  return {window_var_ / (n * n), window_valid_ && window_on_ && steps > 0};
}

template class ColouredKfFuser<double>;
template class ColouredKfFuser<float>;

}  // namespace gyrofuse::core::detail
