#include "gyrofuse/core/fusion.hpp"

#include <Eigen/Cholesky>
#include <Eigen/LU>
#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>
#include <utility>

#include "coloured_fusion.hpp"
#include "gyrofuse/base/error.hpp"

namespace gyrofuse::core {

namespace {

constexpr int kMaxStates = kMaxGyros + 1;

/// The flight board's array size. Its filters are compiled with fixed sizes (loops of known
/// length, fixed-size Eigen products, no blocked GEMM) from the same source as the
/// Eigen::Dynamic instantiation that serves every other N: the same operations in the same order.
constexpr int kBoardGyros = 6;

/// Storage bound of a compile-time size that may be Eigen::Dynamic.
constexpr int bound(int dim, int cap) { return dim == Eigen::Dynamic ? cap : dim; }
/// dim + delta for a compile-time size that may be Eigen::Dynamic.
constexpr int offset(int dim, int delta) { return dim == Eigen::Dynamic ? Eigen::Dynamic : dim + delta; }

template <typename S, int Dim = Eigen::Dynamic>
using StateVector = Eigen::Matrix<S, Dim, 1, 0, bound(Dim, kMaxStates), 1>;
template <typename S, int Dim = Eigen::Dynamic>
using StateMatrix = Eigen::Matrix<S, Dim, Dim, 0, bound(Dim, kMaxStates), bound(Dim, kMaxStates)>;

/// The sequential filters' covariance: storage with a compile-time column stride (17 for any
/// N, Dim for a fixed size), of which the top-left n x n lower triangle is used.
template <typename S, int Dim = Eigen::Dynamic>
using Covariance = Eigen::Matrix<S, bound(Dim, kMaxStates), bound(Dim, kMaxStates)>;

// State layout of kf-sequential and kf-batch: x = [omega, b_1 .. b_N].
constexpr int kRate = 0;
constexpr int kBias0 = 1;

/// Calls f(i) for i = 0 .. count-1. With a compile-time Count the indices are
/// std::integral_constant, so the loops inside f get constant bounds and unroll; with
/// Eigen::Dynamic it is a plain loop over count.
template <int Count, typename F>
void for_each_index(int count, F&& f) {
  if constexpr (Count == Eigen::Dynamic) {
    for (int i = 0; i < count; ++i) f(i);
  } else {
    [&]<int... I>(std::integer_sequence<int, I...>) { (f(std::integral_constant<int, I>{}), ...); }(
        std::make_integer_sequence<int, Count>{});
  }
}

/// System model with a diagonal transition: x(k+1) = F x(k) + w, cov(w) = Q (paper eq. 3-4).
template <typename S, int Dim = Eigen::Dynamic>
struct DiagonalSystem {
  StateVector<S, Dim> f;  ///< diagonal of F
  StateMatrix<S, Dim> q;  ///< exactly symmetric: the upper triangle mirrors the lower

  void set(const Eigen::VectorXd& f_in, const Eigen::MatrixXd& q_in) {
    f = f_in.cast<S>();
    q = q_in.cast<S>();
    q.template triangularView<Eigen::StrictlyUpper>() = q.transpose();
  }
  /// Paper eq. (18)-(19): x = F x; P = F P F^T + Q.
  void predict_state(StateVector<S, Dim>& x) const {
    for (Eigen::Index r = 0; r < f.size(); ++r) x[r] *= f[r];
  }
  /// P_rc = (f_r P_rc) f_c + Q_rc on the lower triangle (r >= c); the upper one is not touched.
  template <typename Matrix>
  void predict_lower(Matrix& p) const {
    const int n = static_cast<int>(f.size());
    for_each_index<Dim>(n, [&](auto col_index) {
      const int col = static_cast<int>(col_index);
      for (int r = col; r < n; ++r) p(r, col) = f[r] * p(r, col) * f[col] + q(r, col);
    });
  }
};

/// A sequential filter's model after whitening, in double (docs/fusion.md, "Whitened
/// coordinates"). With R = L L^T (Cholesky), W = L^-1 and the state x' = T x, whitened reading
/// i, y'_i = (W y)_i, observes y'_i = s_i x'_0 + x'_{First + i} + v_i with var(v_i) = 1: one
/// state, plus the rate state scaled by s_i when the readings carry the rate (First > 0).
struct WhitenedDesign {
  Eigen::VectorXd f;   ///< diagonal of F' = T F T^-1
  Eigen::VectorXd s;   ///< s_i, the rate state's weight in reading i (kf-sequential: W 1)
  Eigen::MatrixXd q;   ///< T Q T^T
  Eigen::MatrixXd p0;  ///< T P0 T^T
  Eigen::MatrixXd l;   ///< L, lower triangular
  Eigen::MatrixXd w;   ///< W = L^-1, lower triangular: y' = W y
};

/// Paper eq. (18)-(25) after whitening: reading i is the scalar measurement
/// h = s_i e_0 + e_j (j = First + i; h = e_j when First = 0) with r = 1, so
/// L = P h^T = s_i P e_0 + P e_j, lambda = 1 / (h L + 1), x += lambda L (y'_i - h x),
/// P -= lambda L L^T. The only inverse is the scalar lambda. Eq. (25) as printed,
/// P -= lambda L lambda^T, is a typo: the rank-one downdate needs L L^T.
/// P is kept as its lower triangle (the upper one is never read); element (r >= c) is
/// downdated by (lambda L_c) L_r, so P stays exactly symmetric.
///
/// The covariance terms depend on P alone, so the three axes of one board (same model, same
/// gaps) share them and update one state vector each. Dim is the state size when it is known at
/// compile time; First is the state the first whitened reading observes; MaxAxes (1 or 3)
/// bounds the axes, so that the one-axis form has no axis loop.
template <typename S, int Dim, int First, int MaxAxes>
struct SequentialCore {
  static constexpr int kMaxAxes = MaxAxes;
  static constexpr int kMeas = Dim == Eigen::Dynamic ? Eigen::Dynamic : Dim - First;
  static constexpr bool kReadsRate = First > 0;  ///< readings carry the rate state x'_0
  DiagonalSystem<S, Dim> system;  ///< F' and Q'
  Eigen::Matrix<S, kMeas, 1, 0, bound(kMeas, kMaxGyros), 1> s;
  Eigen::Matrix<S, kMeas, kMeas, Eigen::RowMajor, bound(kMeas, kMaxGyros), bound(kMeas, kMaxGyros)> w;
  std::array<StateVector<S, Dim>, kMaxAxes> x;  ///< one state per axis; only x[0] for one axis
  int axes = 1;
  Covariance<S, Dim> p = Covariance<S, Dim>::Zero();

  SequentialCore(const WhitenedDesign& d, int n_axes)
      : s(d.s.cast<S>()), w(d.w.cast<S>()), axes(n_axes) {
    system.set(d.f, d.q);
    const Eigen::Index n = d.q.rows();
    p.topLeftCorner(n, n) = d.p0.cast<S>();
    for (auto& v : x) v = StateVector<S, Dim>::Zero(n);
  }
  int states() const { return static_cast<int>(system.f.size()); }
  int measurements() const { return static_cast<int>(w.rows()); }
  int axis_count() const { return MaxAxes == 1 ? 1 : axes; }

  /// y[a] holds axis a's readings (the measurement's own count).
  void step(const std::span<const S>* y) {
    begin_step(y);
    for_each_index<kMeas>(measurements(), [&](auto i) { update(static_cast<int>(i), yw_); });
  }
  /// step() in two parts, for filters stepped side by side (InterleavedFuser): the predict and
  /// the whitened readings, then reading i's update.
  void begin_step(const std::span<const S>* y) {
    predict();
    for (int a = 0; a < axis_count(); ++a) whiten(y[a], yw_[static_cast<size_t>(a)]);
  }
  void update_reading(int i) { update(i, yw_); }
  void skip() { predict(); }

 private:
  void predict() {
    for (int a = 0; a < axis_count(); ++a) system.predict_state(x[static_cast<size_t>(a)]);
    system.predict_lower(p);
  }
  /// y'_i = sum_{j <= i} W_ij y_j, j ascending: rows independent, no division.
  void whiten(std::span<const S> y, std::array<S, kMaxGyros>& out) const {
    for (int i = 0; i < measurements(); ++i) {
      S acc = S(0);
      for (int j = 0; j <= i; ++j) acc += w(i, j) * y[static_cast<size_t>(j)];
      out[static_cast<size_t>(i)] = acc;
    }
  }
  /// Whitened reading i, which observes state j = First + i.
  void update(int i, const std::array<std::array<S, kMaxGyros>, kMaxAxes>& yw) {
    const int n = states();
    const int j = First + i;
    std::array<S, kMaxStates> l;  // L = P h^T; P e_j read from the lower triangle
    if constexpr (kReadsRate) {
      const S si = s[i];
      for (int r = 0; r < j; ++r) l[static_cast<size_t>(r)] = si * p(r, 0) + p(j, r);
      for (int r = j; r < n; ++r) l[static_cast<size_t>(r)] = si * p(r, 0) + p(r, j);
    } else {
      for (int r = 0; r < j; ++r) l[static_cast<size_t>(r)] = p(j, r);
      for (int r = j; r < n; ++r) l[static_cast<size_t>(r)] = p(r, j);
    }
    const auto h_dot = [&](const auto& v) {
      if constexpr (kReadsRate) return s[i] * v[0] + v[j];
      else return v[j];
    };
    const S lambda = S(1) / (h_dot(l) + S(1));
    for (int a = 0; a < axis_count(); ++a) {
      auto& xa = x[static_cast<size_t>(a)];
      const S gain_innov = lambda * (yw[static_cast<size_t>(a)][static_cast<size_t>(i)] - h_dot(xa));
      for (int r = 0; r < n; ++r) xa[r] += l[static_cast<size_t>(r)] * gain_innov;
    }
    std::array<S, kMaxStates> lambda_l;
    for (int r = 0; r < n; ++r) lambda_l[static_cast<size_t>(r)] = lambda * l[static_cast<size_t>(r)];
    for_each_index<Dim>(n, [&](auto col_index) {
      const int col = static_cast<int>(col_index);
      for (int r = col; r < n; ++r) p(r, col) -= lambda_l[static_cast<size_t>(col)] * l[static_cast<size_t>(r)];
    });
  }
  std::array<std::array<S, kMaxGyros>, kMaxAxes> yw_;  ///< this step's whitened readings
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

using detail::difference_matrix;

/// Solves A X = B for symmetric positive-definite A with LDLT, checking the factorisation.
Eigen::MatrixXd spd_solve(const Eigen::MatrixXd& a, const Eigen::MatrixXd& b, const char* what) {
  Eigen::LDLT<Eigen::MatrixXd> ldlt(a);
  if (ldlt.info() != Eigen::Success || !ldlt.isPositive())
    throw_bad_input(std::string(what) + " is not positive definite");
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

/// Cholesky factor L of a covariance, A = L L^T, checked.
Eigen::MatrixXd cholesky_lower(const Eigen::MatrixXd& a, const char* what) {
  const Eigen::LLT<Eigen::MatrixXd> llt(a);
  if (llt.info() != Eigen::Success) throw_bad_input(std::string(what) + " is not positive definite");
  return llt.matrixL();
}

/// (A + A^T) / 2: exactly symmetric, so the filters' P starts symmetric bit for bit.
Eigen::MatrixXd symmetric_part(const Eigen::MatrixXd& a) { return 0.5 * (a + a.transpose()); }

/// kf-sequential after whitening. With R = L L^T and W = L^-1, T = blkdiag(1, W) maps
/// x = [omega, b] to x' = [omega, W b], so W y = (W 1) omega + x'_{1..N} + unit white noise.
/// T is block diagonal, so F' = F stays diagonal, and omega and P_00 are unchanged.
WhitenedDesign sequential_design(const ArrayModel& m) {
  const int n = m.gyro_count();
  WhitenedDesign d;
  d.l = cholesky_lower(white_noise_covariance(m), "measurement covariance R");
  d.w = d.l.triangularView<Eigen::Lower>().solve(Eigen::MatrixXd::Identity(n, n));
  d.s = d.w * Eigen::VectorXd::Ones(n);
  d.f = full_f(m);
  Eigen::MatrixXd t = Eigen::MatrixXd::Zero(n + 1, n + 1);
  t(kRate, kRate) = 1.0;
  t.bottomRightCorner(n, n) = d.w;
  d.q = symmetric_part(t * full_q(m) * t.transpose());
  d.p0 = symmetric_part(t * full_p0(m) * t.transpose());
  return d;
}

/// kf-dynamic after whitening: z = delta + D n, cov(D n) = R_z = L L^T, state
/// delta' = L^-1 delta observed directly (s = 0), F = I.
WhitenedDesign dynamic_whitened_design(const DynamicDesign& dd) {
  const Eigen::Index k = dd.rz.rows();
  WhitenedDesign d;
  d.l = cholesky_lower(dd.rz, "D R D^T");
  d.w = d.l.triangularView<Eigen::Lower>().solve(Eigen::MatrixXd::Identity(k, k));
  d.f = Eigen::VectorXd::Ones(k);
  d.s = Eigen::VectorXd::Zero(k);
  d.q = symmetric_part(d.w * dd.q * d.w.transpose());
  d.p0 = symmetric_part(d.w * dd.p0 * d.w.transpose());
  return d;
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

using detail::MultiAxisFuser;

/// kf-sequential: paper section 2.1, eq. (18)-(25), run in whitened coordinates
/// (sequential_design); the rate state and its variance are those of x = [omega, b].
/// Dim = N + 1 states, or Eigen::Dynamic; MaxAxes 1 or 3.
template <typename S, int Dim = Eigen::Dynamic, int MaxAxes = 3>
class SequentialKfFuser final : public MultiAxisFuser<S> {
 public:
  static constexpr int kReadings = SequentialCore<S, Dim, kBias0, MaxAxes>::kMeas;
  SequentialKfFuser(const ArrayModel& m, int axes) : core_(sequential_design(m), axes) {}
  void step_axes(const std::span<const S>* y, RateEstimate<S>* out) override {
    core_.step(y);
    output(out);
  }
  void skip_axes(RateEstimate<S>* out) override {
    core_.skip();
    output(out);
  }
  /// step_axes in parts (InterleavedFuser): begin, update each reading, output.
  void begin(const std::span<const S>* y) { core_.begin_step(y); }
  void update(int i) { core_.update_reading(i); }
  void output(RateEstimate<S>* out) const {
    const S sigma = std::sqrt(core_.p(kRate, kRate));
    for (int a = 0; a < core_.axis_count(); ++a) out[a] = {core_.x[static_cast<size_t>(a)][kRate], sigma};
  }

 private:
  SequentialCore<S, Dim, kBias0, MaxAxes> core_;
};

/// kf-batch: the same model with the batch gain of paper eq. (11), K = P H^T S^-1 with
/// S = H P H^T + R factorised by Eigen's LDLT (checked: every pivot > 0) and generic dense
/// products: it does not exploit H = [1 | I]. Meas = N and Dim = N + 1, or both Eigen::Dynamic.
template <typename S, int Meas = Eigen::Dynamic, int Dim = Eigen::Dynamic>
class BatchKfFuser final : public MultiAxisFuser<S> {
  using MeasMatrix = Eigen::Matrix<S, Meas, Dim, 0, bound(Meas, kMaxGyros), bound(Dim, kMaxStates)>;
  using InnovMatrix = Eigen::Matrix<S, Meas, Meas, 0, bound(Meas, kMaxGyros), bound(Meas, kMaxGyros)>;
  using MeasVector = Eigen::Matrix<S, Meas, 1, 0, bound(Meas, kMaxGyros), 1>;

 public:
  BatchKfFuser(const ArrayModel& m, int axes) : axes_(axes) {
    const int n = m.gyro_count();
    system_.set(full_f(m), full_q(m));
    h_ = full_h(n).cast<S>();
    r_ = white_noise_covariance(m).cast<S>();
    for (auto& x : x_) x = StateVector<S, Dim>::Zero(n + 1);
    p_ = full_p0(m).cast<S>();
  }
  void step_axes(const std::span<const S>* y, RateEstimate<S>* out) override {
    predict();
    const MeasMatrix hp = h_ * p_;
    const InnovMatrix s = hp * h_.transpose() + r_;
    const Eigen::LDLT<InnovMatrix> ldlt(s);
    if (ldlt.info() != Eigen::Success || !(ldlt.vectorD().minCoeff() > S(0)))
      throw std::runtime_error("kf-batch: innovation covariance lost positive definiteness");
    // S = Pi^T L D L^T Pi, so with U = L^-1 Pi H P: K nu = U^T D^-1 L^-1 Pi nu and
    // K S K^T = U^T D^-1 U. One triangular solve (column by column) serves the gain and P.
    MeasMatrix u = ldlt.transpositionsP() * hp;
    for (Eigen::Index col = 0; col < u.cols(); ++col) {
      auto column = u.col(col);
      ldlt.matrixL().solveInPlace(column);
    }
    const MeasMatrix d_inv_u = ldlt.vectorD().cwiseInverse().asDiagonal() * u;
    for (int a = 0; a < axes_; ++a) {
      const MeasVector yv = Eigen::Map<const MeasVector>(y[a].data(), static_cast<Eigen::Index>(y[a].size()));
      MeasVector v = ldlt.transpositionsP() * (yv - h_ * x_[static_cast<size_t>(a)]);
      ldlt.matrixL().solveInPlace(v);
      x_[static_cast<size_t>(a)].noalias() += d_inv_u.transpose() * v;
    }
    p_.noalias() -= u.transpose().lazyProduct(d_inv_u);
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
    system_.predict_lower(p_);
    p_.template triangularView<Eigen::StrictlyUpper>() = p_.transpose();
  }
  void output(RateEstimate<S>* out) const {
    const S sigma = std::sqrt(p_(kRate, kRate));
    for (int a = 0; a < axes_; ++a) out[a] = {x_[static_cast<size_t>(a)][kRate], sigma};
  }
  int axes_;
  DiagonalSystem<S, Dim> system_;
  MeasMatrix h_;
  InnovMatrix r_;
  std::array<StateVector<S, Dim>, 3> x_;
  StateMatrix<S, Dim> p_;
};

/// kf-dynamic: paper section 2.2, eq. (28)-(32). Differences z = D y cancel the rate, so the
/// filter needs no motion model; it estimates the bias differences delta = D b and outputs
/// w^T (y - b_hat) with b_hat = G delta_hat. It runs in whitened coordinates
/// (dynamic_whitened_design). Dim = N - 1 states, or Eigen::Dynamic; MaxAxes 1 or 3.
template <typename S, int Dim = Eigen::Dynamic, int MaxAxes = 3>
class DynamicKfFuser final : public MultiAxisFuser<S> {
 public:
  DynamicKfFuser(const Eigen::VectorXd& w, const DynamicDesign& dd, int axes)
      : DynamicKfFuser(w, dd, dynamic_whitened_design(dd), axes) {}
  void step_axes(const std::span<const S>* y, RateEstimate<S>* out) override {
    const size_t n = static_cast<size_t>(w_.size());
    std::array<std::array<S, kMaxGyros>, MaxAxes> z;
    std::array<std::span<const S>, MaxAxes> zs;
    for (int a = 0; a < core_.axis_count(); ++a) {
      for (size_t j = 0; j + 1 < n; ++j) z[static_cast<size_t>(a)][j] = y[a][j] - y[a][j + 1];
      zs[static_cast<size_t>(a)] = std::span<const S>(z[static_cast<size_t>(a)].data(), n - 1);
    }
    core_.step(zs.data());
    const S sigma = std::sqrt(dynamic_output_variance(g_, g_minus_2v_, white_var_, core_.p, static_cast<Eigen::Index>(n - 1)));
    for (int a = 0; a < core_.axis_count(); ++a) {
      const auto& x = core_.x[static_cast<size_t>(a)];
      S rate = S(0);
      for (size_t i = 0; i < n; ++i) rate += w_[static_cast<Eigen::Index>(i)] * y[a][i];
      for (size_t j = 0; j + 1 < n; ++j) rate -= g_[static_cast<Eigen::Index>(j)] * x[static_cast<Eigen::Index>(j)];
      out[a] = {rate, sigma};
    }
  }
  void skip_axes(RateEstimate<S>* out) override {
    core_.skip();
    for (int a = 0; a < core_.axis_count(); ++a) out[a] = {std::numeric_limits<S>::quiet_NaN(), std::numeric_limits<S>::quiet_NaN()};
  }

 private:
  /// With delta = L delta' the output weights become g' = L^T g, and v' = L^T v.
  DynamicKfFuser(const Eigen::VectorXd& w, const DynamicDesign& dd, const WhitenedDesign& wd, int axes)
      : w_(w.cast<S>()), g_((wd.l.transpose() * dd.g).cast<S>()),
        g_minus_2v_((wd.l.transpose() * (dd.g - 2.0 * dd.v)).cast<S>()), white_var_(static_cast<S>(dd.white_var)),
        core_(wd, axes) {}
  using GyroVector = Eigen::Matrix<S, Eigen::Dynamic, 1, 0, kMaxGyros, 1>;
  GyroVector w_;
  GyroVector g_;
  GyroVector g_minus_2v_;
  S white_var_;
  SequentialCore<S, Dim, 0, MaxAxes> core_;
};

/// Up to three axes of the board, each a one-axis SequentialKfFuser with its own model, stepped
/// a reading at a time side by side. Each axis's update is a chain of dependent operations (a
/// division per reading), which one filter alone leaves the processor waiting on; three
/// independent chains in turn keep it busy. Each axis's arithmetic is its own fuser's, bit for
/// bit.
template <typename S, typename Fuser>
class InterleavedFuser final : public MultiAxisFuser<S> {
 public:
  explicit InterleavedFuser(std::vector<std::unique_ptr<Fuser>> axes) : axes_(std::move(axes)) {}
  void step_axes(const std::span<const S>* y, RateEstimate<S>* out) override {
    for (size_t a = 0; a < axes_.size(); ++a) axes_[a]->begin(&y[a]);
    for_each_index<Fuser::kReadings>(Fuser::kReadings, [&](auto i) {
      for (const auto& axis : axes_) axis->update(static_cast<int>(i));
    });
    for (size_t a = 0; a < axes_.size(); ++a) axes_[a]->output(&out[a]);
  }
  void skip_axes(RateEstimate<S>* out) override {
    for (size_t a = 0; a < axes_.size(); ++a) axes_[a]->skip_axes(&out[a]);
  }

 private:
  std::vector<std::unique_ptr<Fuser>> axes_;
};

/// Constant-gain filter: x = F x; x += K (y - H x). With K of size (N+1) x N this is
/// (N+1) N multiply-adds per step and no covariance work. N gyros, or Eigen::Dynamic.
template <typename S, int N = Eigen::Dynamic>
class SteadyStateKfFuser final : public AxisFuser<S> {
 public:
  SteadyStateKfFuser(const ArrayModel& m, const SteadyStateGain& ss)
      : a_(static_cast<S>(m.rate_ar_coeff)), k_(ss.gain.cast<S>()), sigma_(static_cast<S>(ss.sigma_dps)),
        x_(StateVector<S, offset(N, 1)>::Zero(m.gyro_count() + 1)) {}
  RateEstimate<S> step(std::span<const S> y) override {
    const int n = static_cast<int>(k_.cols());
    x_[kRate] *= a_;
    std::array<S, kMaxGyros> innov;
    for (int i = 0; i < n; ++i)
      innov[static_cast<size_t>(i)] = y[static_cast<size_t>(i)] - x_[kRate] - x_[kBias0 + i];
    for (int r = 0; r <= n; ++r) {
      S acc = S(0);
      for (int i = 0; i < n; ++i) acc += k_(r, i) * innov[static_cast<size_t>(i)];
      x_[r] += acc;
    }
    return {x_[kRate], sigma_};
  }
  RateEstimate<S> skip() override {
    x_[kRate] *= a_;
    return {x_[kRate], std::numeric_limits<S>::quiet_NaN()};
  }

 private:
  S a_;
  Eigen::Matrix<S, offset(N, 1), N, 0, bound(offset(N, 1), kMaxStates), bound(N, kMaxGyros)> k_;
  S sigma_;
  StateVector<S, offset(N, 1)> x_;
};

/// N gyros, or Eigen::Dynamic.
template <typename S, int N = Eigen::Dynamic>
class SteadyStateDynamicFuser final : public AxisFuser<S> {
 public:
  SteadyStateDynamicFuser(const Eigen::VectorXd& w, const DynamicDesign& dd, const SteadyStateGain& ss)
      : w_(w.cast<S>()), g_(dd.g.cast<S>()), k_(ss.gain.cast<S>()), sigma_(static_cast<S>(ss.sigma_dps)),
        x_(StateVector<S, offset(N, -1)>::Zero(w.size() - 1)) {}
  RateEstimate<S> step(std::span<const S> y) override {
    const int n = static_cast<int>(w_.size());
    std::array<S, kMaxGyros> innov;
    for (int j = 0; j + 1 < n; ++j)
      innov[static_cast<size_t>(j)] = y[static_cast<size_t>(j)] - y[static_cast<size_t>(j) + 1] - x_[j];
    for (int r = 0; r + 1 < n; ++r) {
      S acc = S(0);
      for (int j = 0; j + 1 < n; ++j) acc += k_(r, j) * innov[static_cast<size_t>(j)];
      x_[r] += acc;
    }
    S out = S(0);
    for (int i = 0; i < n; ++i) out += w_[i] * y[static_cast<size_t>(i)];
    for (int j = 0; j + 1 < n; ++j) out -= g_[j] * x_[j];
    return {out, sigma_};
  }
  RateEstimate<S> skip() override {
    return {std::numeric_limits<S>::quiet_NaN(), std::numeric_limits<S>::quiet_NaN()};
  }

 private:
  static constexpr int kDiffs = offset(N, -1);
  Eigen::Matrix<S, N, 1, 0, bound(N, kMaxGyros), 1> w_;
  Eigen::Matrix<S, kDiffs, 1, 0, bound(kDiffs, kMaxGyros), 1> g_;
  Eigen::Matrix<S, kDiffs, kDiffs, 0, bound(kDiffs, kMaxGyros), bound(kDiffs, kMaxGyros)> k_;
  S sigma_;
  StateVector<S, kDiffs> x_;
};

/// Solves the filter DARE P = F P F^T - F P H^T (H P H^T + R)^-1 H P F^T + Q for the prior
/// covariance with the structure-preserving doubling algorithm (Chu, Fan & Lin 2005), which
/// converges quadratically: with A = F^T, G = H^T R^-1 H and X_0 = Q,
///   W = I + G_k X_k,  A_{k+1} = A_k W^-1 A_k,  G_{k+1} = G_k + A_k W^-1 G_k A_k^T,
///   X_{k+1} = X_k + A_k^T X_k W^-1 A_k.
/// Every inverse is a checked LU solve. Throws Error(kBadInput) when it does not settle.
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
  throw_bad_input(
      "--steady-state: the Riccati equation has no stabilising solution for this model (a mode that the "
      "measurements cannot see is driven by process noise)");
}

/// The Kalman filters in their general form, with a shaping state per gyro for a coloured model
/// (none for a white one); kf-batch runs the sequential form, which gives the same estimate.
template <typename S>
std::unique_ptr<detail::ColouredKfFuser<S>> make_coloured(const FuserFactory& f, int axes, bool steady_state) {
  const ArrayModel& m = f.model();
  if (f.options().method == Method::kKfDynamic) {
    const DynamicDesign dd = dynamic_design(m, f.blue_weights());
    return std::make_unique<detail::ColouredKfFuser<S>>(detail::coloured_dynamic_design(m, f.blue_weights(), dd.g), axes,
                                                        steady_state);
  }
  return std::make_unique<detail::ColouredKfFuser<S>>(detail::coloured_sequential_design(m), axes, steady_state);
}

/// The time-varying Kalman filters, for 1 to 3 axes sharing one covariance recursion; fixed
/// sizes, and a one-axis form, for the board's N. nullptr for the other methods.
template <typename S>
std::unique_ptr<MultiAxisFuser<S>> make_multi(const FuserFactory& f, int axes) {
  const ArrayModel& m = f.model();
  const bool board = m.gyro_count() == kBoardGyros;
  const Method method = f.options().method;
  if (m.coloured() && (method == Method::kKfSequential || method == Method::kKfBatch || method == Method::kKfDynamic))
    return make_coloured<S>(f, axes, false);
  switch (method) {
    case Method::kKfSequential:
      if (board && axes == 1) return std::make_unique<SequentialKfFuser<S, kBoardGyros + 1, 1>>(m, axes);
      if (board) return std::make_unique<SequentialKfFuser<S, kBoardGyros + 1>>(m, axes);
      return std::make_unique<SequentialKfFuser<S>>(m, axes);
    case Method::kKfBatch:
      if (board) return std::make_unique<BatchKfFuser<S, kBoardGyros, kBoardGyros + 1>>(m, axes);
      return std::make_unique<BatchKfFuser<S>>(m, axes);
    case Method::kKfDynamic: {
      const DynamicDesign dd = dynamic_design(m, f.blue_weights());
      if (board && axes == 1) return std::make_unique<DynamicKfFuser<S, kBoardGyros - 1, 1>>(f.blue_weights(), dd, axes);
      if (board) return std::make_unique<DynamicKfFuser<S, kBoardGyros - 1>>(f.blue_weights(), dd, axes);
      return std::make_unique<DynamicKfFuser<S>>(f.blue_weights(), dd, axes);
    }
    default: return nullptr;
  }
}

/// kf-sequential, time-varying, white and of the board's N, on two or three axes with models
/// of their own: the axes' filters stepped side by side; nullptr otherwise. (kf-dynamic gains
/// nothing so: its five readings observe one state each, and its chains are short.)
template <typename S>
std::unique_ptr<MultiAxisFuser<S>> make_interleaved(std::span<const FuserFactory* const> axes) {
  const auto fits = [](const FuserFactory* f) {
    return f->options().method == Method::kKfSequential && !f->options().steady_state && !f->model().coloured() &&
           f->model().gyro_count() == kBoardGyros;
  };
  if (axes.size() < 2 || !std::all_of(axes.begin(), axes.end(), fits)) return nullptr;
  using Fuser = SequentialKfFuser<S, kBoardGyros + 1, 1>;
  std::vector<std::unique_ptr<Fuser>> each;
  for (const FuserFactory* f : axes) each.push_back(std::make_unique<Fuser>(f->model(), 1));
  return std::make_unique<InterleavedFuser<S, Fuser>>(std::move(each));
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
    throw_bad_input("model: " + err);
  const int n = model_.gyro_count();
  const Eigen::MatrixXd r = white_noise_covariance(model_);
  const Eigen::VectorXd r_inv_ones = spd_solve(sample_noise_covariance(model_), Eigen::VectorXd::Ones(n), "R");
  blue_weights_ = r_inv_ones / r_inv_ones.sum();
  if (options_.method == Method::kKfDynamic && n < 2)
    throw_bad_input("--method kf-dynamic needs at least 2 gyros (differences)");
  if (!options_.steady_state) return;

  // Without process noise on every bias the covariance decays to zero as 1/k: no steady state.
  const bool bias_noise = std::all_of(model_.q_bias_dps2.begin(), model_.q_bias_dps2.end(), [](double q) { return q > 0.0; });
  if ((options_.method == Method::kKfSequential || options_.method == Method::kKfDynamic) && !bias_noise)
    throw_bad_input(
        "--steady-state needs q_bias_dps2 > 0 for every gyro: without process noise the covariance decays to "
        "zero and never settles");
  // y_i = omega + b_i cannot tell the rate from a common bias shift [1, -1, ..., -1]. With
  // a = 1 that mode does not decay and its variance grows without bound: no steady state.
  if (options_.method == Method::kKfSequential && std::abs(model_.rate_ar_coeff) >= 1.0)
    throw_bad_input(
        "--steady-state for kf-sequential needs |rate_ar_coeff| < 1: with a random-walk rate the common mode "
        "of rate and bias is unobservable and its variance grows without bound");
  if (model_.coloured() && (options_.method == Method::kKfSequential || options_.method == Method::kKfDynamic))
    return;  // the shaped filter settles its own covariance (ColouredKfFuser)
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
    throw_bad_input("--steady-state applies to kf-sequential and kf-dynamic only, not " +
                                std::string(method_name(options_.method)));
  }
  steady_ = std::move(ss);
}

FuserFactory::~FuserFactory() = default;

template <typename S>
std::unique_ptr<AxisFuser<S>> FuserFactory::make() const {
  const int n = model_.gyro_count();
  const Eigen::MatrixXd r = sample_noise_covariance(model_);
  const bool coloured_steady = options_.steady_state && model_.coloured();
  switch (options_.method) {
    case Method::kMean:
      return std::make_unique<MeanFuser<S>>(n, std::sqrt(r.sum()) / n);
    case Method::kBlue:
      return std::make_unique<BlueFuser<S>>(blue_weights_, std::sqrt(blue_weights_.dot(r * blue_weights_)));
    case Method::kKfSequential:
      if (coloured_steady) return make_coloured<S>(*this, 1, true);
      if (!steady_) return make_multi<S>(*this, 1);
      if (n == kBoardGyros) return std::make_unique<SteadyStateKfFuser<S, kBoardGyros>>(model_, *steady_);
      return std::make_unique<SteadyStateKfFuser<S>>(model_, *steady_);
    case Method::kKfBatch:
      return make_multi<S>(*this, 1);
    case Method::kKfDynamic: {
      if (coloured_steady) return make_coloured<S>(*this, 1, true);
      if (!steady_) return make_multi<S>(*this, 1);
      const DynamicDesign dd = dynamic_design(model_, blue_weights_);
      if (n == kBoardGyros) return std::make_unique<SteadyStateDynamicFuser<S, kBoardGyros>>(blue_weights_, dd, *steady_);
      return std::make_unique<SteadyStateDynamicFuser<S>>(blue_weights_, dd, *steady_);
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
  if (axes < 1 || axes > 3) throw_bad_input("BoardFuser: " + std::to_string(axes) + " axes; it takes 1 to 3");
  if (!factory.options().steady_state) shared_ = make_multi<S>(factory, axes);
  if (!shared_)
    for (int a = 0; a < axes; ++a) per_axis_.push_back(factory.make<S>());
}

template <typename S>
BoardFuser<S>::BoardFuser(std::span<const FuserFactory* const> axes) {
  if (axes.empty() || axes.size() > 3) throw_bad_input("BoardFuser: " + std::to_string(axes.size()) + " axes; it takes 1 to 3");
  const bool one_factory = std::all_of(axes.begin(), axes.end(), [&](const FuserFactory* f) { return f == axes.front(); });
  if (one_factory && !axes.front()->options().steady_state) shared_ = make_multi<S>(*axes.front(), static_cast<int>(axes.size()));
  else if (!one_factory) shared_ = make_interleaved<S>(axes);
  if (!shared_)
    for (const FuserFactory* f : axes) per_axis_.push_back(f->make<S>());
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

double blue_sigma_dps(const ArrayModel& model) {
  const Eigen::VectorXd w = FuserFactory(model, {Method::kBlue, false}).blue_weights();
  return std::sqrt(w.dot(sample_noise_covariance(model) * w));
}

BoardFactory::BoardFactory(const BoardModel& model, FuserOptions options, int axes) {
  if (axes < 1 || axes > kBoardAxes) throw_bad_input("BoardFactory: " + std::to_string(axes) + " axes; it takes 1 to 3");
  for (int a = 0; a < axes; ++a) {
    const ArrayModel& m = model.axis[static_cast<size_t>(a)];
    const auto same = std::find_if(owned_.begin(), owned_.end(), [&](const auto& f) { return f->model() == m; });
    if (same != owned_.end()) {
      axes_.push_back(same->get());
      continue;
    }
    try {
      owned_.push_back(std::make_unique<FuserFactory>(m, options));
    } catch (const Error& e) {
      rethrow_with_context(e, std::string("axis ") + "xyz"[a]);
    }
    axes_.push_back(owned_.back().get());
  }
}

namespace {
/// Mean and blue: a static combination w, stationary.
WindowedFusion static_windows(const FuserFactory& factory, std::span<const double> samples_dps, long window_steps) {
  const int n = factory.model().gyro_count();
  const Eigen::VectorXd w = factory.options().method == Method::kMean ? Eigen::VectorXd::Constant(n, 1.0 / n)
                                                                        : factory.blue_weights();
  const double sigma = std::sqrt(window_mean_variance(factory.model(), w, window_steps));
  WindowedFusion out{fuse_axis(factory, Arith::kDouble, samples_dps), {}};
  const size_t steps = static_cast<size_t>(window_steps);
  for (size_t first = 0; first + steps <= out.fused.rate_dps.size(); first += steps) {
    const auto begin = out.fused.rate_dps.begin() + static_cast<std::ptrdiff_t>(first);
    const bool gap = std::any_of(begin, begin + window_steps, [](double v) { return std::isnan(v); });
    out.window_sigma_dps.push_back(gap ? std::numeric_limits<double>::quiet_NaN() : sigma);
  }
  return out;
}
}  // namespace

WindowedFusion fuse_axis_windows(const FuserFactory& factory, std::span<const double> samples_dps, long window_steps) {
  const int n = factory.model().gyro_count();
  if (window_steps < 1) throw_bad_input("fuse_axis_windows: a window needs at least one step");
  if (samples_dps.size() % static_cast<size_t>(n) != 0)
    throw_bad_input("fuse_axis_windows: sample count is not a multiple of the gyro count");
  const Method method = factory.options().method;
  if (method == Method::kMean || method == Method::kBlue) return static_windows(factory, samples_dps, window_steps);
  const auto filter = make_coloured<double>(factory, 1, factory.options().steady_state);
  const size_t count = samples_dps.size() / static_cast<size_t>(n), steps = static_cast<size_t>(window_steps);
  WindowedFusion out;
  out.fused.rate_dps.resize(count);
  out.fused.sigma_dps.resize(count);
  for (size_t k = 0; k < count; ++k) {
    if (k % steps == 0) filter->start_window();
    const std::span<const double> y = samples_dps.subspan(k * static_cast<size_t>(n), static_cast<size_t>(n));
    RateEstimate<double> e;
    if (std::any_of(y.begin(), y.end(), [](double v) { return std::isnan(v); })) filter->skip_axes(&e);
    else filter->step_axes(&y, &e);
    out.fused.rate_dps[k] = e.rate_dps;
    out.fused.sigma_dps[k] = e.sigma_dps;
    if (k % steps == steps - 1) {
      const detail::WindowVariance v = filter->window(window_steps);
      out.window_sigma_dps.push_back(v.valid ? std::sqrt(v.var_dps2) : std::numeric_limits<double>::quiet_NaN());
    }
  }
  return out;
}

FusedSeries fuse_axis(const FuserFactory& factory, Arith arith, std::span<const double> samples_dps) {
  const int n = factory.model().gyro_count();
  if (samples_dps.size() % static_cast<size_t>(n) != 0)
    throw_bad_input("fuse_axis: sample count is not a multiple of the gyro count");
  if (arith == Arith::kFloat32) {
    auto fuser = factory.make<float>();
    return run_axis(*fuser, n, samples_dps);
  }
  auto fuser = factory.make<double>();
  return run_axis(*fuser, n, samples_dps);
}

}  // namespace gyrofuse::core
