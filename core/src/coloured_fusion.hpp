#pragma once
// The Kalman fusers for coloured noise (docs/fusion.md, "Coloured noise"), internal to core/:
// each gyro's noise n_i = v_i + c_i gains a shaping state c_i(k+1) = phi_i c_i(k) + u_i, so the
// filter whitens it exactly instead of treating filtered samples as independent.
#include <Eigen/Core>
#include <array>
#include <memory>
#include <span>

#include "gyrofuse/core/fusion.hpp"

namespace gyrofuse::core::detail {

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

/// D: the N-1 independent adjacent differences z_j = y_j - y_{j+1}. The paper's cyclic
/// D of eq. (30) adds the row y_N - y_1, which is minus the sum of the others (rank N-1).
[[nodiscard]] Eigen::MatrixXd difference_matrix(int n);

/// A fuser's linear model with the shaping states, in double. The readings enter whitened,
/// y' = W M y (M = I for kf-sequential, the differences D for kf-dynamic), as unit-variance
/// scalar measurements h_i x (rows of H' = W H). The output is out_y . y + out_x . x_hat; its
/// error is -out_x . x_err + out_y . v, and cov(x_err after the update, out_y . v) = -P H'^T u.
struct ColouredDesign {
  Eigen::VectorXd f;        ///< diagonal of F
  Eigen::MatrixXd q;        ///< Q
  Eigen::MatrixXd p0;       ///< P0
  Eigen::MatrixXd h;        ///< H', measurements x states
  Eigen::MatrixXd wm;       ///< W M, measurements x gyros
  Eigen::VectorXd out_y;    ///< per gyro
  Eigen::VectorXd out_x;    ///< per state
  Eigen::VectorXd u;        ///< per measurement; 0 when the output reads no raw noise
  double direct_var = 0.0;  ///< var(out_y . v)
};

/// kf-sequential (and kf-batch, the same estimate): x = [omega, b_1..b_N, c_1..c_N],
/// y_i = omega + b_i + c_i + v_i (paper eq. 1-4 with the shaping states).
[[nodiscard]] ColouredDesign coloured_sequential_design(const ArrayModel& model);
/// kf-dynamic: x = [delta = D b, c_1..c_N], z = D y = delta + D c + D v (paper eq. 28-32 with the
/// shaping states); the output w^T y - g^T delta_hat - w^T c_hat, g from the white design.
[[nodiscard]] ColouredDesign coloured_dynamic_design(const ArrayModel& model, const Eigen::VectorXd& w,
                                                     const Eigen::VectorXd& g);

/// Stated mean of the output over a window, tracked alongside the filter.
struct WindowVariance {
  double var_dps2 = 0.0;
  bool valid = false;  ///< false when the window held a gap
};

/// The time-varying (or, with steady_state, constant-gain) filter of a design for 1 to 3 axes.
/// With steady_state the covariance recursion runs to convergence first; throws Error(kBadInput)
/// when it does not settle.
template <typename S>
class ColouredKfFuser final : public MultiAxisFuser<S> {
 public:
  ColouredKfFuser(const ColouredDesign& design, int axes, bool steady_state);
  void step_axes(const std::span<const S>* y, RateEstimate<S>* out) override;
  void skip_axes(RateEstimate<S>* out) override;
  /// Starts a window at the next step: the variance of the mean of the output errors from here on.
  void start_window();
  /// The window so far, over `steps` outputs.
  [[nodiscard]] WindowVariance window(long steps) const;

 private:
  using Vec = Eigen::Matrix<S, Eigen::Dynamic, 1>;
  using Mat = Eigen::Matrix<S, Eigen::Dynamic, Eigen::Dynamic>;
  void covariance_step(bool measured);
  void settle();
  [[nodiscard]] S output_variance();
  /// var(e_k) of this step's output; ignored for a step without a measurement.
  void track_window(bool measured, S output_var);

  // the design in the filter's arithmetic
  Vec f_, out_y_, out_x_, hu_;  ///< hu_ = H'^T u
  Mat q_, h_, wm_;
  S direct_var_;
  bool reads_samples_;  ///< the output reads the raw samples (kf-dynamic), not only the state
  int axes_;
  bool frozen_ = false;
  Mat p_;
  Mat gain_;  ///< lambda_i L_i of this step, one column per measurement
  std::array<Vec, 3> x_;
  Vec yw_, l_, po_;  ///< scratch
  S sigma_ = S(0);
  // window: carried = c_k + cov(x_err_k, e_k), cov(e_k, sum of earlier errors) = -out_x . carried
  Vec carried_;
  double window_var_ = 0.0;
  bool window_on_ = false, window_valid_ = true;
};

}  // namespace gyrofuse::core::detail
