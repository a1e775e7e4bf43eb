#include "gyrofuse/core/fusion.hpp"

#include <Eigen/Cholesky>
#include <Eigen/LU>
#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>

namespace gyrofuse::core {

namespace {

constexpr int kMaxStates = kMaxGyros + 1;

template <typename S>
using StateVector = Eigen::Matrix<S, Eigen::Dynamic, 1, 0, kMaxStates, 1>;
template <typename S>
using StateMatrix = Eigen::Matrix<S, Eigen::Dynamic, Eigen::Dynamic, 0, kMaxStates, kMaxStates>;

/// The sequential filters' covariance: fixed 17 x 17 storage with a compile-time column
/// stride, of which the top-left n x n lower triangle is used.
template <typename S>
using Covariance = Eigen::Matrix<S, kMaxStates, kMaxStates>;

// State layout of kf-sequential and kf-batch: x = [omega, b_1 .. b_N].
constexpr int kRate = 0;
constexpr int kBias0 = 1;

/// System model with a diagonal transition: x(k+1) = F x(k) + w, cov(w) = Q (paper eq. 3-4).
template <typename S>
struct DiagonalSystem {
  StateVector<S> f;  ///< diagonal of F
  StateMatrix<S> q;

  /// Paper eq. (18)-(19): x = F x; P = F P F^T + Q, on the lower triangle of P.
  template <typename Matrix>
  void predict(StateVector<S>& x, Matrix& p) const {
    predict_state(x);
    predict_covariance(p);
  }
  void predict_state(StateVector<S>& x) const {
    for (Eigen::Index r = 0; r < f.size(); ++r) x[r] *= f[r];
  }
  template <typename Matrix>
  void predict_covariance(Matrix& p) const {
    const int n = static_cast<int>(f.size());
    for (int c = 0; c < n; ++c)
      for (int r = c; r < n; ++r) p(r, c) = f[r] * p(r, c) * f[c] + q(r, c);
  }
};

/// One scalar measurement y_i = h x + v, var(v) = r, with h stored sparsely.
template <typename S>
struct ScalarRow {
  std::array<int, kMaxStates> index{};
  std::array<S, kMaxStates> value{};
  int nonzeros = 0;
  S r = S(1);
  bool unit_pair = false;  ///< h = e_0 + e_j with j > 0
};

/// Measurement model of scalar rows after whitening: y' = W y with W R W^T = diag(r).
/// With a diagonal R, W = I and the rows keep their own variances; otherwise
/// R = L L^T (Cholesky) and W = L^-1 applied by forward substitution, so r_i = 1.
template <typename S>
struct WhitenedMeasurement {
  std::vector<ScalarRow<S>> rows;
  StateMatrix<S> lower;  ///< L of R = L L^T; empty when R is diagonal
  bool whiten = false;

  /// Forward substitution y'_i = (y_i - sum_{j<i} L_ij y'_j) / L_ii, in that order.
  void transform(std::span<const S> y, std::array<S, kMaxGyros>& out) const {
    const int m = static_cast<int>(rows.size());
    for (int i = 0; i < m; ++i) {
      S acc = y[static_cast<size_t>(i)];
      if (whiten) {
        for (int j = 0; j < i; ++j) acc -= lower(i, j) * out[static_cast<size_t>(j)];
        acc /= lower(i, i);
      }
      out[static_cast<size_t>(i)] = acc;
    }
  }
};

/// Builds the whitened scalar rows of z = H x + v, cov(v) = R (H dense, double).
template <typename S>
WhitenedMeasurement<S> make_measurement(const Eigen::MatrixXd& h, const Eigen::MatrixXd& r) {
  WhitenedMeasurement<S> meas;
  const int m = static_cast<int>(h.rows());
  const bool diagonal = r.isDiagonal(0.0);
  Eigen::MatrixXd hw = h;
  if (!diagonal) {
    Eigen::LLT<Eigen::MatrixXd> llt(r);
    if (llt.info() != Eigen::Success)
      throw std::invalid_argument("measurement covariance R is not positive definite");
    Eigen::MatrixXd l = llt.matrixL();
    hw = l.triangularView<Eigen::Lower>().solve(h);
    meas.lower = l.cast<S>();
    meas.whiten = true;
  }
  for (int i = 0; i < m; ++i) {
    ScalarRow<S> row;
    for (int c = 0; c < hw.cols(); ++c) {
      if (hw(i, c) != 0.0) {
        row.index[static_cast<size_t>(row.nonzeros)] = c;
        row.value[static_cast<size_t>(row.nonzeros)] = static_cast<S>(hw(i, c));
        ++row.nonzeros;
      }
    }
    row.r = diagonal ? static_cast<S>(r(i, i)) : S(1);
    row.unit_pair = row.nonzeros == 2 && row.index[0] == 0 && row.index[1] > 0 && row.value[0] == S(1) && row.value[1] == S(1);
    meas.rows.push_back(row);
  }
  return meas;
}

/// Element (r, c) of a symmetric matrix kept as its lower triangle.
template <typename S>
S lower(const Covariance<S>& p, int r, int c) {
  return r >= c ? p(r, c) : p(c, r);
}

/// Paper eq. (22)-(25), one scalar measurement; the only inverse is the scalar lambda.
///   L = P h^T, lambda = 1 / (h L + r), x += lambda L (y - h x), P -= lambda L L^T.
/// Eq. (25) as printed, P -= lambda L lambda^T, is a typo: the rank-one downdate needs L L^T.
/// P is kept as its lower triangle, so it stays exactly symmetric and the downdate runs down
/// contiguous columns.
/// The covariance terms depend on P alone, so several state vectors (the three axes of one
/// board, same model, same gaps) share them: y[a] updates x[a] for a < states.
template <typename S>
void scalar_update(const ScalarRow<S>& row, const S* y, StateVector<S>* x, int states, Covariance<S>& p) {
  const int n = static_cast<int>(x[0].size());
  std::array<S, kMaxStates> l;
  if (row.unit_pair) {
    // h = e_0 + e_j (a gyro reads rate + its bias): L = P[:, 0] + P[:, j]. Skipping the
    // multiplications by 1 changes no bit.
    const int j = row.index[1];
    const S* col0 = p.data();
    const S* colj = p.data() + static_cast<size_t>(j) * kMaxStates;
    for (int r = 0; r < j; ++r) l[static_cast<size_t>(r)] = col0[r] + p(j, r);
    for (int r = j; r < n; ++r) l[static_cast<size_t>(r)] = col0[r] + colj[r];
  } else {
    for (int r = 0; r < n; ++r) {
      S acc = S(0);
      for (int t = 0; t < row.nonzeros; ++t)
        acc += lower(p, r, row.index[static_cast<size_t>(t)]) * row.value[static_cast<size_t>(t)];
      l[static_cast<size_t>(r)] = acc;
    }
  }
  S hl = S(0);
  for (int t = 0; t < row.nonzeros; ++t) hl += row.value[static_cast<size_t>(t)] * l[static_cast<size_t>(row.index[static_cast<size_t>(t)])];
  const S lambda = S(1) / (hl + row.r);
  for (int a = 0; a < states; ++a) {
    S hx = S(0);
    for (int t = 0; t < row.nonzeros; ++t)
      hx += row.value[static_cast<size_t>(t)] * x[a][static_cast<Eigen::Index>(row.index[static_cast<size_t>(t)])];
    const S gain_innov = lambda * (y[a] - hx);
    for (int r = 0; r < n; ++r) x[a][r] += l[static_cast<size_t>(r)] * gain_innov;
  }
  S* column = p.data();
  for (int c = 0; c < n; ++c, column += kMaxStates) {
    const S lc = lambda * l[static_cast<size_t>(c)];
    for (int r = c; r < n; ++r) column[r] -= lc * l[static_cast<size_t>(r)];
  }
}

/// Sequential Kalman filter over a diagonal system and whitened scalar rows.
template <typename S>
struct SequentialCore {
  static constexpr int kMaxAxes = 3;
  DiagonalSystem<S> system;
  WhitenedMeasurement<S> measurement;
  std::array<StateVector<S>, kMaxAxes> x;  ///< one state per axis; only x[0] for one axis
  int axes = 1;
  Covariance<S> p = Covariance<S>::Zero();

  void init(int states, int n_axes, const Eigen::MatrixXd& p0) {
    axes = n_axes;
    for (auto& v : x) v = StateVector<S>::Zero(states);
    p.topLeftCorner(p0.rows(), p0.cols()) = p0.cast<S>();
  }

  /// y[a] holds axis a's readings (the measurement's own count).
  void step(const std::span<const S>* y) {
    for (int a = 0; a < axes; ++a) system.predict_state(x[static_cast<size_t>(a)]);
    system.predict_covariance(p);
    std::array<std::array<S, kMaxGyros>, kMaxAxes> yw{};
    for (int a = 0; a < axes; ++a) measurement.transform(y[a], yw[static_cast<size_t>(a)]);
    std::array<S, kMaxAxes> yi{};
    for (size_t i = 0; i < measurement.rows.size(); ++i) {
      for (int a = 0; a < axes; ++a) yi[static_cast<size_t>(a)] = yw[static_cast<size_t>(a)][i];
      scalar_update(measurement.rows[i], yi.data(), x.data(), axes, p);
    }
  }
  void skip() {
    for (int a = 0; a < axes; ++a) system.predict_state(x[static_cast<size_t>(a)]);
    system.predict_covariance(p);
  }
};

// ---------------------------------------------------------------- model matrices (double)

Eigen::MatrixXd full_h(int n) {  // H = [1 | I_N]
  Eigen::MatrixXd h = Eigen::MatrixXd::Zero(n, n + 1);
  h.col(kRate).setOnes();
  h.rightCols(n).setIdentity();
  return h;
}

Eigen::MatrixXd full_q(const ArrayModel& m) {  // Q = blkdiag(q_rate, Q_b)
  const int n = m.gyro_count();
  Eigen::MatrixXd q = Eigen::MatrixXd::Zero(n + 1, n + 1);
  q(kRate, kRate) = m.q_rate_dps2;
  q.block(kBias0, kBias0, n, n) = bias_increment_covariance(m);
  return q;
}

Eigen::MatrixXd full_p0(const ArrayModel& m) {
  const int n = m.gyro_count();
  Eigen::MatrixXd p = Eigen::MatrixXd::Zero(n + 1, n + 1);
  p(kRate, kRate) = m.p0_rate_dps2;
  for (int i = 0; i < n; ++i) p(kBias0 + i, kBias0 + i) = m.p0_bias_dps2[static_cast<size_t>(i)];
  return p;
}

Eigen::VectorXd full_f(const ArrayModel& m) {
  Eigen::VectorXd f = Eigen::VectorXd::Ones(m.gyro_count() + 1);
  f[kRate] = m.rate_ar_coeff;
  return f;
}

/// D: the N-1 independent adjacent differences z_j = y_j - y_{j+1}. The paper's cyclic
/// D of eq. (30) adds the row y_N - y_1, which is minus the sum of the others (rank N-1).
Eigen::MatrixXd difference_matrix(int n) {
  Eigen::MatrixXd d = Eigen::MatrixXd::Zero(n - 1, n);
  for (int j = 0; j + 1 < n; ++j) {
    d(j, j) = 1.0;
    d(j, j + 1) = -1.0;
  }
  return d;
}

/// Solves A X = B for symmetric positive-definite A with LDLT, checking the factorisation.
Eigen::MatrixXd spd_solve(const Eigen::MatrixXd& a, const Eigen::MatrixXd& b, const char* what) {
  Eigen::LDLT<Eigen::MatrixXd> ldlt(a);
  if (ldlt.info() != Eigen::Success || !ldlt.isPositive())
    throw std::invalid_argument(std::string(what) + " is not positive definite");
  return ldlt.solve(b);
}

/// Weights u with u^T 1 = 1 that fix the unobservable common mode of the bias in
/// kf-dynamic: the minimum-variance combination of the bias drift, Q_b^-1 1 / (1^T Q_b^-1 1);
/// equal weights when the drift covariance is singular (for example q_bias = 0).
Eigen::VectorXd common_mode_weights(const ArrayModel& m) {
  const int n = m.gyro_count();
  const Eigen::MatrixXd qb = bias_increment_covariance(m);
  Eigen::LDLT<Eigen::MatrixXd> ldlt(qb);
  const Eigen::VectorXd ones = Eigen::VectorXd::Ones(n);
  if (ldlt.info() == Eigen::Success && ldlt.isPositive() && qb.diagonal().minCoeff() > 0.0 &&
      ldlt.vectorD().minCoeff() > 1e-12 * ldlt.vectorD().maxCoeff()) {
    Eigen::VectorXd u = ldlt.solve(ones);
    return u / u.sum();
  }
  return ones / n;
}

/// Everything kf-dynamic needs, in double. State delta = D b (the bias differences).
struct DynamicDesign {
  Eigen::MatrixXd d;    ///< (N-1) x N differences
  Eigen::MatrixXd q;    ///< D Q_b D^T
  Eigen::MatrixXd p0;   ///< D P0_b D^T
  Eigen::MatrixXd rz;   ///< D R D^T
  Eigen::VectorXd g;    ///< b_hat = G delta_hat, output = w^T y - g^T delta_hat, g = G^T w
  Eigen::VectorXd v;    ///< Rz^-1 D R w, for the output variance
  double white_var = 0; ///< w^T R w
};

DynamicDesign dynamic_design(const ArrayModel& m, const Eigen::VectorXd& w) {
  const int n = m.gyro_count();
  DynamicDesign dd;
  dd.d = difference_matrix(n);
  const Eigen::MatrixXd r = white_noise_covariance(m);
  dd.q = dd.d * bias_increment_covariance(m) * dd.d.transpose();
  Eigen::MatrixXd p0b = Eigen::MatrixXd::Zero(n, n);
  for (int i = 0; i < n; ++i) p0b(i, i) = m.p0_bias_dps2[static_cast<size_t>(i)];
  dd.p0 = dd.d * p0b * dd.d.transpose();
  dd.rz = dd.d * r * dd.d.transpose();
  // G = (I - 1 u^T) D^+ is a right inverse of D (D G = I) with u^T G = 0, so the
  // common mode u^T b_hat is pinned to zero: its prior mean, and unobservable.
  const Eigen::VectorXd u = common_mode_weights(m);
  const Eigen::MatrixXd dpinv =
      dd.d.transpose() * spd_solve(dd.d * dd.d.transpose(), Eigen::MatrixXd::Identity(n - 1, n - 1),
                                   "D D^T");
  const Eigen::MatrixXd g =
      (Eigen::MatrixXd::Identity(n, n) - Eigen::VectorXd::Ones(n) * u.transpose()) * dpinv;
  dd.g = g.transpose() * w;
  dd.v = spd_solve(dd.rz, dd.d * r * w, "D R D^T");
  dd.white_var = w.dot(r * w);
  return dd;
}

/// Output variance of kf-dynamic, excluding the unobservable common mode u^T b:
/// e = g^T (delta - delta_hat) + w^T n with cov(delta - delta_hat, n) = -P+ Rz^-1 D R, so
/// var(e) = g^T P+ (g - 2 v) + w^T R w.
template <typename S, typename Vec, typename Mat>
S dynamic_output_variance(const Vec& g, const Vec& g_minus_2v, S white_var, const Mat& p_post, Eigen::Index n) {
  S var = white_var;
  for (Eigen::Index c = 0; c < n; ++c) {
    S acc = S(0);
    for (Eigen::Index r = 0; r < n; ++r) acc += g[r] * (r >= c ? p_post(r, c) : p_post(c, r));
    var += acc * g_minus_2v[c];
  }
  return std::max(var, S(0));
}

template <typename S>
StateMatrix<S> cast_matrix(const Eigen::MatrixXd& a) {
  return a.cast<S>();
}

// ---------------------------------------------------------------- fusers

template <typename S>
class MeanFuser final : public AxisFuser<S> {
 public:
  MeanFuser(int n, double sigma) : n_(n), sigma_(static_cast<S>(sigma)) {}
  RateEstimate<S> step(std::span<const S> y) override {
    S sum = S(0);
    for (int i = 0; i < n_; ++i) sum += y[static_cast<size_t>(i)];
    return {sum / static_cast<S>(n_), sigma_};
  }
  RateEstimate<S> skip() override { return {std::numeric_limits<S>::quiet_NaN(), sigma_}; }

 private:
  int n_;
  S sigma_;
};

template <typename S>
class BlueFuser final : public AxisFuser<S> {
 public:
  BlueFuser(const Eigen::VectorXd& w, double sigma) : w_(w.cast<S>()), sigma_(static_cast<S>(sigma)) {}
  RateEstimate<S> step(std::span<const S> y) override {
    S sum = S(0);
    for (Eigen::Index i = 0; i < w_.size(); ++i) sum += w_[i] * y[static_cast<size_t>(i)];
    return {sum, sigma_};
  }
  RateEstimate<S> skip() override { return {std::numeric_limits<S>::quiet_NaN(), sigma_}; }

 private:
  Eigen::Matrix<S, Eigen::Dynamic, 1, 0, kMaxGyros, 1> w_;
  S sigma_;
};

/// Fusers whose covariance recursion serves several axes at once: the three axes of a board
/// share the model and the gaps, so P, L and lambda are computed once per step.
template <typename S>
class MultiAxisFuser : public AxisFuser<S> {
 public:
  /// y[a] are axis a's N readings; out[a] receives its estimate.
  virtual void step_axes(const std::span<const S>* y, RateEstimate<S>* out) = 0;
  virtual void skip_axes(RateEstimate<S>* out) = 0;
  RateEstimate<S> step(std::span<const S> y) final {
    RateEstimate<S> out;
    step_axes(&y, &out);
    return out;
  }
  RateEstimate<S> skip() final {
    RateEstimate<S> out;
    skip_axes(&out);
    return out;
  }
};

/// kf-sequential: paper section 2.1, eq. (18)-(25).
template <typename S>
class SequentialKfFuser final : public MultiAxisFuser<S> {
 public:
  SequentialKfFuser(const ArrayModel& m, int axes) {
    const int n = m.gyro_count();
    core_.system.f = full_f(m).cast<S>();
    core_.system.q = cast_matrix<S>(full_q(m));
    core_.measurement = make_measurement<S>(full_h(n), white_noise_covariance(m));
    core_.init(n + 1, axes, full_p0(m));
  }
  void step_axes(const std::span<const S>* y, RateEstimate<S>* out) override {
    core_.step(y);
    output(out);
  }
  void skip_axes(RateEstimate<S>* out) override {
    core_.skip();
    output(out);
  }

 private:
  void output(RateEstimate<S>* out) const {
    const S sigma = std::sqrt(core_.p(kRate, kRate));
    for (int a = 0; a < core_.axes; ++a) out[a] = {core_.x[static_cast<size_t>(a)][kRate], sigma};
  }
  SequentialCore<S> core_;
};

/// kf-batch: the same model with the batch gain of paper eq. (11), solved with LDLT.
template <typename S>
class BatchKfFuser final : public MultiAxisFuser<S> {
  using MeasMatrix = Eigen::Matrix<S, Eigen::Dynamic, Eigen::Dynamic, 0, kMaxGyros, kMaxStates>;
  using InnovMatrix = Eigen::Matrix<S, Eigen::Dynamic, Eigen::Dynamic, 0, kMaxGyros, kMaxGyros>;
  using MeasVector = Eigen::Matrix<S, Eigen::Dynamic, 1, 0, kMaxGyros, 1>;

 public:
  BatchKfFuser(const ArrayModel& m, int axes) : axes_(axes) {
    const int n = m.gyro_count();
    system_.f = full_f(m).cast<S>();
    system_.q = cast_matrix<S>(full_q(m));
    h_ = full_h(n).cast<S>();
    r_ = white_noise_covariance(m).cast<S>();
    for (auto& x : x_) x = StateVector<S>::Zero(n + 1);
    p_ = cast_matrix<S>(full_p0(m));
  }
  void step_axes(const std::span<const S>* y, RateEstimate<S>* out) override {
    predict();
    const MeasMatrix hp = h_ * p_;
    const InnovMatrix s = hp * h_.transpose() + r_;
    const Eigen::LDLT<InnovMatrix> ldlt(s);
    if (ldlt.info() != Eigen::Success || !ldlt.isPositive())
      throw std::runtime_error("kf-batch: innovation covariance lost positive definiteness");
    const MeasMatrix kt = ldlt.solve(hp);  // K^T = S^-1 H P
    for (int a = 0; a < axes_; ++a) {
      const MeasVector yv = Eigen::Map<const MeasVector>(y[a].data(), static_cast<Eigen::Index>(y[a].size()));
      x_[static_cast<size_t>(a)] += kt.transpose() * (yv - h_ * x_[static_cast<size_t>(a)]);
    }
    p_ -= hp.transpose() * kt;
    p_ = (S(0.5) * (p_ + p_.transpose())).eval();
    output(out);
  }
  void skip_axes(RateEstimate<S>* out) override {
    predict();
    output(out);
  }

 private:
  /// The shared predict fills the lower triangle; the dense batch algebra needs all of P.
  void predict() {
    for (int a = 0; a < axes_; ++a) system_.predict_state(x_[static_cast<size_t>(a)]);
    system_.predict_covariance(p_);
    p_.template triangularView<Eigen::StrictlyUpper>() = p_.transpose();
  }
  void output(RateEstimate<S>* out) const {
    const S sigma = std::sqrt(p_(kRate, kRate));
    for (int a = 0; a < axes_; ++a) out[a] = {x_[static_cast<size_t>(a)][kRate], sigma};
  }
  int axes_;
  DiagonalSystem<S> system_;
  MeasMatrix h_;
  InnovMatrix r_;
  std::array<StateVector<S>, 3> x_;
  StateMatrix<S> p_;
};

/// kf-dynamic: paper section 2.2, eq. (28)-(32). Differences z = D y cancel the rate, so the
/// filter needs no motion model; it estimates the bias differences delta = D b and outputs
/// w^T (y - b_hat) with b_hat = G delta_hat.
template <typename S>
class DynamicKfFuser final : public MultiAxisFuser<S> {
 public:
  DynamicKfFuser(const ArrayModel& m, const Eigen::VectorXd& w, const DynamicDesign& dd, int axes)
      : w_(w.cast<S>()), g_(dd.g.cast<S>()), g_minus_2v_((dd.g - 2.0 * dd.v).cast<S>()),
        white_var_(static_cast<S>(dd.white_var)) {
    const int n = m.gyro_count();
    core_.system.f = StateVector<S>::Ones(n - 1);
    core_.system.q = cast_matrix<S>(dd.q);
    core_.measurement = make_measurement<S>(Eigen::MatrixXd::Identity(n - 1, n - 1), dd.rz);
    core_.init(n - 1, axes, dd.p0);
  }
  void step_axes(const std::span<const S>* y, RateEstimate<S>* out) override {
    const size_t n = static_cast<size_t>(w_.size());
    std::array<std::array<S, kMaxGyros>, 3> z{};
    std::array<std::span<const S>, 3> zs;
    for (int a = 0; a < core_.axes; ++a) {
      for (size_t j = 0; j + 1 < n; ++j) z[static_cast<size_t>(a)][j] = y[a][j] - y[a][j + 1];
      zs[static_cast<size_t>(a)] = std::span<const S>(z[static_cast<size_t>(a)].data(), n - 1);
    }
    core_.step(zs.data());
    const S sigma = std::sqrt(dynamic_output_variance(g_, g_minus_2v_, white_var_, core_.p, static_cast<Eigen::Index>(n - 1)));
    for (int a = 0; a < core_.axes; ++a) {
      const auto& x = core_.x[static_cast<size_t>(a)];
      S rate = S(0);
      for (size_t i = 0; i < n; ++i) rate += w_[static_cast<Eigen::Index>(i)] * y[a][i];
      for (size_t j = 0; j + 1 < n; ++j) rate -= g_[static_cast<Eigen::Index>(j)] * x[static_cast<Eigen::Index>(j)];
      out[a] = {rate, sigma};
    }
  }
  void skip_axes(RateEstimate<S>* out) override {
    core_.skip();
    for (int a = 0; a < core_.axes; ++a) out[a] = {std::numeric_limits<S>::quiet_NaN(), std::numeric_limits<S>::quiet_NaN()};
  }

 private:
  using GyroVector = Eigen::Matrix<S, Eigen::Dynamic, 1, 0, kMaxGyros, 1>;
  GyroVector w_;
  GyroVector g_;
  GyroVector g_minus_2v_;
  S white_var_;
  SequentialCore<S> core_;
};

/// Constant-gain filter: x = F x; x += K (y - H x). With K of size (N+1) x N this is
/// (N+1) N multiply-adds per step and no covariance work.
template <typename S>
class SteadyStateKfFuser final : public AxisFuser<S> {
 public:
  SteadyStateKfFuser(const ArrayModel& m, const SteadyStateGain& ss)
      : n_(m.gyro_count()), a_(static_cast<S>(m.rate_ar_coeff)), k_(ss.gain.cast<S>()),
        sigma_(static_cast<S>(ss.sigma_dps)), x_(StateVector<S>::Zero(n_ + 1)) {}
  RateEstimate<S> step(std::span<const S> y) override {
    x_[kRate] *= a_;
    std::array<S, kMaxGyros> innov{};
    for (int i = 0; i < n_; ++i)
      innov[static_cast<size_t>(i)] = y[static_cast<size_t>(i)] - x_[kRate] - x_[kBias0 + i];
    for (int r = 0; r <= n_; ++r) {
      S acc = S(0);
      for (int i = 0; i < n_; ++i) acc += k_(r, i) * innov[static_cast<size_t>(i)];
      x_[r] += acc;
    }
    return {x_[kRate], sigma_};
  }
  RateEstimate<S> skip() override {
    x_[kRate] *= a_;
    return {x_[kRate], std::numeric_limits<S>::quiet_NaN()};
  }

 private:
  int n_;
  S a_;
  Eigen::Matrix<S, Eigen::Dynamic, Eigen::Dynamic, 0, kMaxStates, kMaxGyros> k_;
  S sigma_;
  StateVector<S> x_;
};

template <typename S>
class SteadyStateDynamicFuser final : public AxisFuser<S> {
 public:
  SteadyStateDynamicFuser(const Eigen::VectorXd& w, const DynamicDesign& dd, const SteadyStateGain& ss)
      : n_(static_cast<int>(w.size())), w_(w.cast<S>()), g_(dd.g.cast<S>()), k_(ss.gain.cast<S>()),
        sigma_(static_cast<S>(ss.sigma_dps)), x_(StateVector<S>::Zero(n_ - 1)) {}
  RateEstimate<S> step(std::span<const S> y) override {
    std::array<S, kMaxGyros> innov{};
    for (int j = 0; j + 1 < n_; ++j)
      innov[static_cast<size_t>(j)] = y[static_cast<size_t>(j)] - y[static_cast<size_t>(j) + 1] - x_[j];
    for (int r = 0; r + 1 < n_; ++r) {
      S acc = S(0);
      for (int j = 0; j + 1 < n_; ++j) acc += k_(r, j) * innov[static_cast<size_t>(j)];
      x_[r] += acc;
    }
    S out = S(0);
    for (int i = 0; i < n_; ++i) out += w_[i] * y[static_cast<size_t>(i)];
    for (int j = 0; j + 1 < n_; ++j) out -= g_[j] * x_[j];
    return {out, sigma_};
  }
  RateEstimate<S> skip() override {
    return {std::numeric_limits<S>::quiet_NaN(), std::numeric_limits<S>::quiet_NaN()};
  }

 private:
  int n_;
  Eigen::Matrix<S, Eigen::Dynamic, 1, 0, kMaxGyros, 1> w_;
  Eigen::Matrix<S, Eigen::Dynamic, 1, 0, kMaxGyros, 1> g_;
  Eigen::Matrix<S, Eigen::Dynamic, Eigen::Dynamic, 0, kMaxGyros, kMaxGyros> k_;
  S sigma_;
  StateVector<S> x_;
};

/// Solves the filter DARE P = F P F^T - F P H^T (H P H^T + R)^-1 H P F^T + Q for the prior
/// covariance with the structure-preserving doubling algorithm (Chu, Fan & Lin 2005), which
/// converges quadratically: with A = F^T, G = H^T R^-1 H and X_0 = Q,
///   W = I + G_k X_k,  A_{k+1} = A_k W^-1 A_k,  G_{k+1} = G_k + A_k W^-1 G_k A_k^T,
///   X_{k+1} = X_k + A_k^T X_k W^-1 A_k.
/// Every inverse is a checked LU solve. Throws std::invalid_argument when it does not settle.
Eigen::MatrixXd solve_dare(const Eigen::VectorXd& f, const Eigen::MatrixXd& q, const Eigen::MatrixXd& h,
                           const Eigen::MatrixXd& r, long& iterations) {
  const Eigen::Index n = f.size();
  Eigen::MatrixXd a = f.asDiagonal();  // F is diagonal, so A = F^T = F
  Eigen::MatrixXd g = h.transpose() * spd_solve(r, h, "R");
  Eigen::MatrixXd x = q;
  const Eigen::MatrixXd eye = Eigen::MatrixXd::Identity(n, n);
  for (int k = 1; k <= 100; ++k) {
    const Eigen::PartialPivLU<Eigen::MatrixXd> lu(eye + g * x);
    if (!(std::abs(lu.determinant()) > 1e-300)) break;
    const Eigen::MatrixXd w_a = lu.solve(a);
    const Eigen::MatrixXd w_g = lu.solve(g);
    const Eigen::MatrixXd x_next = x + a.transpose() * x * w_a;
    g = g + a * w_g * a.transpose();
    a = a * w_a;
    const double change = (x_next - x).cwiseAbs().maxCoeff();
    x = 0.5 * (x_next + x_next.transpose());
    if (!x.allFinite()) break;
    if (change <= 1e-14 * x.cwiseAbs().maxCoeff()) {
      iterations = k;
      return x;
    }
  }
  throw std::invalid_argument(
      "--steady-state: the Riccati equation has no stabilising solution for this model (a mode that the "
      "measurements cannot see is driven by process noise)");
}

}  // namespace

std::string_view method_name(Method method) {
  switch (method) {
    case Method::kMean: return "mean";
    case Method::kBlue: return "blue";
    case Method::kKfSequential: return "kf-sequential";
    case Method::kKfBatch: return "kf-batch";
    case Method::kKfDynamic: return "kf-dynamic";
  }
  return "?";
}

std::optional<Method> parse_method(std::string_view name) {
  for (Method m : kAllMethods)
    if (method_name(m) == name) return m;
  return std::nullopt;
}

double equicorrelated_mean_variance(double sigma_dps, double rho, int n) {
  return sigma_dps * sigma_dps * (1.0 + (n - 1) * rho) / n;
}

FuserFactory::FuserFactory(ArrayModel model, FuserOptions options)
    : model_(std::move(model)), options_(options) {
  if (const std::string err = validate(model_); !err.empty())
    throw std::invalid_argument("model: " + err);
  const int n = model_.gyro_count();
  const Eigen::MatrixXd r = white_noise_covariance(model_);
  const Eigen::VectorXd r_inv_ones = spd_solve(r, Eigen::VectorXd::Ones(n), "R");
  blue_weights_ = r_inv_ones / r_inv_ones.sum();
  if (options_.method == Method::kKfDynamic && n < 2)
    throw std::invalid_argument("--method kf-dynamic needs at least 2 gyros (differences)");
  if (!options_.steady_state) return;

  // Without process noise on every bias the covariance decays to zero as 1/k: no steady state.
  const bool bias_noise = std::all_of(model_.q_bias_dps2.begin(), model_.q_bias_dps2.end(), [](double q) { return q > 0.0; });
  if ((options_.method == Method::kKfSequential || options_.method == Method::kKfDynamic) && !bias_noise)
    throw std::invalid_argument(
        "--steady-state needs q_bias_dps2 > 0 for every gyro: without process noise the covariance decays to "
        "zero and never settles");
  // y_i = omega + b_i cannot tell the rate from a common bias shift [1, -1, ..., -1]. With
  // a = 1 that mode does not decay and its variance grows without bound: no steady state.
  if (options_.method == Method::kKfSequential && std::abs(model_.rate_ar_coeff) >= 1.0)
    throw std::invalid_argument(
        "--steady-state for kf-sequential needs |rate_ar_coeff| < 1: with a random-walk rate the common mode "
        "of rate and bias is unobservable and its variance grows without bound");
  auto ss = std::make_shared<SteadyStateGain>();
  if (options_.method == Method::kKfSequential) {
    const Eigen::MatrixXd h = full_h(n);
    const Eigen::MatrixXd prior =
        solve_dare(full_f(model_), full_q(model_), h, r, ss->iterations);
    const Eigen::MatrixXd hp = h * prior;
    const Eigen::MatrixXd kt = spd_solve(hp * h.transpose() + r, hp, "H P H^T + R");
    ss->gain = kt.transpose();
    const Eigen::MatrixXd post = prior - hp.transpose() * kt;
    ss->sigma_dps = std::sqrt(post(kRate, kRate));
  } else if (options_.method == Method::kKfDynamic) {
    const DynamicDesign dd = dynamic_design(model_, blue_weights_);
    const Eigen::MatrixXd eye = Eigen::MatrixXd::Identity(n - 1, n - 1);
    const Eigen::MatrixXd prior = solve_dare(Eigen::VectorXd::Ones(n - 1), dd.q, eye, dd.rz, ss->iterations);
    const Eigen::MatrixXd kt = spd_solve(prior + dd.rz, prior, "P + D R D^T");
    ss->gain = kt.transpose();
    const Eigen::MatrixXd post = prior - prior * kt;
    const Eigen::VectorXd gm2v = dd.g - 2.0 * dd.v;
    ss->sigma_dps = std::sqrt(dynamic_output_variance(dd.g, gm2v, dd.white_var, post, post.rows()));
  } else {
    throw std::invalid_argument("--steady-state applies to kf-sequential and kf-dynamic only, not " +
                                std::string(method_name(options_.method)));
  }
  steady_ = std::move(ss);
}

FuserFactory::~FuserFactory() = default;

template <typename S>
std::unique_ptr<AxisFuser<S>> FuserFactory::make() const {
  const int n = model_.gyro_count();
  const Eigen::MatrixXd r = white_noise_covariance(model_);
  switch (options_.method) {
    case Method::kMean:
      return std::make_unique<MeanFuser<S>>(n, std::sqrt(r.sum()) / n);
    case Method::kBlue:
      return std::make_unique<BlueFuser<S>>(blue_weights_, std::sqrt(blue_weights_.dot(r * blue_weights_)));
    case Method::kKfSequential:
      if (steady_) return std::make_unique<SteadyStateKfFuser<S>>(model_, *steady_);
      return std::make_unique<SequentialKfFuser<S>>(model_, 1);
    case Method::kKfBatch:
      return std::make_unique<BatchKfFuser<S>>(model_, 1);
    case Method::kKfDynamic: {
      const DynamicDesign dd = dynamic_design(model_, blue_weights_);
      if (steady_) return std::make_unique<SteadyStateDynamicFuser<S>>(blue_weights_, dd, *steady_);
      return std::make_unique<DynamicKfFuser<S>>(model_, blue_weights_, dd, 1);
    }
  }
  throw std::logic_error("unknown fusion method");
}

template std::unique_ptr<AxisFuser<double>> FuserFactory::make<double>() const;
template std::unique_ptr<AxisFuser<float>> FuserFactory::make<float>() const;

namespace {
template <typename S>
FusedSeries run_axis(AxisFuser<S>& fuser, int n, std::span<const double> samples) {
  const size_t count = samples.size() / static_cast<size_t>(n);
  FusedSeries out;
  out.rate_dps.resize(count);
  out.sigma_dps.resize(count);
  std::array<S, kMaxGyros> y{};
  for (size_t k = 0; k < count; ++k) {
    bool missing = false;
    for (int i = 0; i < n; ++i) {
      const double v = samples[k * static_cast<size_t>(n) + static_cast<size_t>(i)];
      missing = missing || std::isnan(v);
      y[static_cast<size_t>(i)] = static_cast<S>(v);
    }
    const RateEstimate<S> e =
        missing ? fuser.skip() : fuser.step(std::span<const S>(y.data(), static_cast<size_t>(n)));
    out.rate_dps[k] = static_cast<double>(e.rate_dps);
    out.sigma_dps[k] = static_cast<double>(e.sigma_dps);
  }
  return out;
}
}  // namespace

namespace {
template <typename S>
std::unique_ptr<MultiAxisFuser<S>> make_multi(const FuserFactory& f, int axes) {
  const ArrayModel& m = f.model();
  switch (f.options().method) {
    case Method::kKfSequential: return std::make_unique<SequentialKfFuser<S>>(m, axes);
    case Method::kKfBatch: return std::make_unique<BatchKfFuser<S>>(m, axes);
    case Method::kKfDynamic:
      return std::make_unique<DynamicKfFuser<S>>(m, f.blue_weights(), dynamic_design(m, f.blue_weights()), axes);
    default: return nullptr;
  }
}

template <typename S>
std::vector<FusedSeries> run_axes(BoardFuser<S>& fuser, int n, const std::vector<std::span<const double>>& axes) {
  const size_t count = axes[0].size() / static_cast<size_t>(n);
  const size_t na = axes.size();
  std::vector<FusedSeries> out(na);
  for (auto& o : out) {
    o.rate_dps.resize(count);
    o.sigma_dps.resize(count);
  }
  std::array<std::array<S, kMaxGyros>, 3> y{};
  std::array<std::span<const S>, 3> ys;
  std::array<RateEstimate<S>, 3> est{};
  for (size_t k = 0; k < count; ++k) {
    bool missing = false;
    for (size_t a = 0; a < na; ++a)
      for (int i = 0; i < n; ++i) {
        const double v = axes[a][k * static_cast<size_t>(n) + static_cast<size_t>(i)];
        missing = missing || std::isnan(v);
        y[a][static_cast<size_t>(i)] = static_cast<S>(v);
      }
    for (size_t a = 0; a < na; ++a) ys[a] = std::span<const S>(y[a].data(), static_cast<size_t>(n));
    if (missing) fuser.skip(est.data());
    else fuser.step(ys.data(), est.data());
    for (size_t a = 0; a < na; ++a) {
      out[a].rate_dps[k] = static_cast<double>(est[a].rate_dps);
      out[a].sigma_dps[k] = static_cast<double>(est[a].sigma_dps);
    }
  }
  return out;
}

/// The shared covariance needs every axis to miss the same samples.
bool same_gaps(int n, const std::vector<std::span<const double>>& axes) {
  for (size_t a = 1; a < axes.size(); ++a) {
    if (axes[a].size() != axes[0].size()) return false;
    for (size_t k = 0; k < axes[0].size(); k += static_cast<size_t>(n)) {
      bool m0 = false, ma = false;
      for (int i = 0; i < n; ++i) {
        m0 = m0 || std::isnan(axes[0][k + static_cast<size_t>(i)]);
        ma = ma || std::isnan(axes[a][k + static_cast<size_t>(i)]);
      }
      if (m0 != ma) return false;
    }
  }
  return true;
}
}  // namespace

std::vector<FusedSeries> fuse_axes(const FuserFactory& factory, Arith arith, const std::vector<std::span<const double>>& axes) {
  const int n = factory.model().gyro_count();
  const bool shared = !factory.options().steady_state && !axes.empty() && axes.size() <= 3 &&
                      (factory.options().method == Method::kKfSequential || factory.options().method == Method::kKfBatch ||
                       factory.options().method == Method::kKfDynamic) &&
                      axes[0].size() % static_cast<size_t>(n) == 0 && same_gaps(n, axes);
  if (!shared) {
    std::vector<FusedSeries> out;
    for (const auto& a : axes) out.push_back(fuse_axis(factory, arith, a));
    return out;
  }
  const int count = static_cast<int>(axes.size());
  if (arith == Arith::kFloat32) {
    BoardFuser<float> fuser(factory, count);
    return run_axes(fuser, n, axes);
  }
  BoardFuser<double> fuser(factory, count);
  return run_axes(fuser, n, axes);
}

template <typename S>
BoardFuser<S>::BoardFuser(const FuserFactory& factory, int axes) {
  if (axes < 1 || axes > 3) throw std::invalid_argument("BoardFuser: " + std::to_string(axes) + " axes; it takes 1 to 3");
  if (!factory.options().steady_state) shared_ = make_multi<S>(factory, axes);
  if (!shared_)
    for (int a = 0; a < axes; ++a) per_axis_.push_back(factory.make<S>());
}

template <typename S>
BoardFuser<S>::~BoardFuser() = default;

template <typename S>
void BoardFuser<S>::step(const std::span<const S>* y, RateEstimate<S>* out) {
  if (shared_) {
    static_cast<MultiAxisFuser<S>&>(*shared_).step_axes(y, out);
    return;
  }
  for (size_t a = 0; a < per_axis_.size(); ++a) out[a] = per_axis_[a]->step(y[a]);
}

template <typename S>
void BoardFuser<S>::skip(RateEstimate<S>* out) {
  if (shared_) {
    static_cast<MultiAxisFuser<S>&>(*shared_).skip_axes(out);
    return;
  }
  for (size_t a = 0; a < per_axis_.size(); ++a) out[a] = per_axis_[a]->skip();
}

template class BoardFuser<float>;
template class BoardFuser<double>;

FusedSeries fuse_axis(const FuserFactory& factory, Arith arith, std::span<const double> samples_dps) {
  const int n = factory.model().gyro_count();
  if (samples_dps.size() % static_cast<size_t>(n) != 0)
    throw std::invalid_argument("fuse_axis: sample count is not a multiple of the gyro count");
  if (arith == Arith::kFloat32) {
    auto fuser = factory.make<float>();
    return run_axis(*fuser, n, samples_dps);
  }
  auto fuser = factory.make<double>();
  return run_axis(*fuser, n, samples_dps);
}

}  // namespace gyrofuse::core
