#pragma once
// Reference fusion of an N-gyro array, one axis at a time, push-based:
// construct a fuser, then call step() once per array sample in time order.
//
// Exact semantics (docs/fusion.md): x0 = 0, P0 from the model; for every sample k,
// predict (x = F x, P = F P F^T + Q) and then update with y(k). The output at k is
// the rate after the update together with its 1-sigma.
#include <Eigen/Core>
#include <memory>
#include <optional>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "gyrofuse/core/board.hpp"
#include "gyrofuse/core/model.hpp"

namespace gyrofuse::core {

enum class Method { kMean, kBlue, kKfSequential, kKfBatch, kKfDynamic };
inline constexpr Method kAllMethods[] = {Method::kMean, Method::kBlue, Method::kKfSequential,
                                         Method::kKfBatch, Method::kKfDynamic};

[[nodiscard]] std::string_view method_name(Method method);
[[nodiscard]] std::optional<Method> parse_method(std::string_view name);

/// Arithmetic of the filter: the double reference, or float32 to mimic the board firmware.
enum class Arith { kDouble, kFloat32 };

template <typename S>
struct RateEstimate {
  S rate_dps;
  S sigma_dps;  ///< 1-sigma of the rate error implied by the model
};

template <typename S>
class AxisFuser {
 public:
  virtual ~AxisFuser() = default;
  /// One array sample: N readings in dps taken at the same instant; all must be finite.
  virtual RateEstimate<S> step(std::span<const S> y_dps) = 0;
  /// A missing sample (telemetry gap): the filters predict through it; mean and BLUE give NaN.
  virtual RateEstimate<S> skip() = 0;
};

struct FuserOptions {
  Method method = Method::kKfSequential;
  /// Constant gains from the converged covariance (kf-sequential and kf-dynamic only).
  bool steady_state = false;
};

/// Constant-gain solution of the covariance recursion, computed in double.
struct SteadyStateGain {
  Eigen::MatrixXd gain;         ///< K, states x raw measurements (kf-dynamic: differences)
  double sigma_dps = 0.0;       ///< 1-sigma of the output, constant
  long iterations = 0;          ///< covariance steps until convergence
};

/// Validates the model and precomputes everything shared by the axes (weights, whitening,
/// steady-state gains), so the three axes share one solution. Throws Error(kBadInput)
/// with a message naming the parameter when the model or the options are unusable.
class FuserFactory {
 public:
  FuserFactory(ArrayModel model, FuserOptions options);
  ~FuserFactory();
  FuserFactory(const FuserFactory&) = delete;
  FuserFactory& operator=(const FuserFactory&) = delete;

  template <typename S>
  [[nodiscard]] std::unique_ptr<AxisFuser<S>> make() const;

  [[nodiscard]] const ArrayModel& model() const { return model_; }
  [[nodiscard]] const FuserOptions& options() const { return options_; }
  /// BLUE weights w = R^-1 1 / (1^T R^-1 1) (Vaccaro & Zaki), used by blue and kf-dynamic.
  [[nodiscard]] const Eigen::VectorXd& blue_weights() const { return blue_weights_; }
  /// Present only with steady_state and a white model (a coloured one settles in its fuser).
  [[nodiscard]] const SteadyStateGain* steady_state() const { return steady_.get(); }

 private:
  ArrayModel model_;
  FuserOptions options_;
  Eigen::VectorXd blue_weights_;
  std::shared_ptr<const SteadyStateGain> steady_;
};

/// One FuserFactory per board axis, from each axis's model. Axes with equal models share one
/// factory, so that their Kalman filters keep one covariance recursion (BoardFuser).
class BoardFactory {
 public:
  /// The first `axes` (1 to 3) board axes; throws Error(kBadInput) naming the axis.
  BoardFactory(const BoardModel& model, FuserOptions options, int axes = kBoardAxes);
  [[nodiscard]] const FuserFactory& axis(int a) const { return *axes_[static_cast<size_t>(a)]; }
  [[nodiscard]] std::span<const FuserFactory* const> axes() const { return axes_; }
  [[nodiscard]] double dt_s() const { return axes_.front()->model().dt_s; }
  [[nodiscard]] int gyro_count() const { return axes_.front()->model().gyro_count(); }

 private:
  std::vector<std::unique_ptr<FuserFactory>> owned_;
  std::vector<const FuserFactory*> axes_;
};

/// The BLUE's 1-sigma for a model, sqrt(w^T R w) = 1 / sqrt(1^T R^-1 1), in dps: the best any
/// static combination of the gyros reaches at the sample rate (Vaccaro & Zaki).
[[nodiscard]] double blue_sigma_dps(const ArrayModel& model);

/// Theoretical variance of the mean and of the BLUE with equal sigma and rho:
/// sigma^2 (1 + (N-1) rho) / N.
[[nodiscard]] double equicorrelated_mean_variance(double sigma_dps, double rho, int n);

/// Runs one axis through a fuser. samples_dps is sample-major: samples_dps[k*N + i].
/// A NaN anywhere in sample k marks it missing (skip()).
struct FusedSeries {
  std::vector<double> rate_dps;
  std::vector<double> sigma_dps;
};
[[nodiscard]] FusedSeries fuse_axis(const FuserFactory& factory, Arith arith,
                                    std::span<const double> samples_dps);

/// The fused output of one axis with the stated 1-sigma of its mean over each window of
/// `window_steps` samples (docs/fusion.md, "Means of outputs"): for mean and blue from the
/// model's lag covariances (window_mean_variance of their weights); for the Kalman filters from
/// the covariance of their output errors across the window, step by step as the filter runs,
/// so a transient is stated as it is. The filters run in their general form (ColouredKfFuser),
/// which equals the fast ones to rounding. NaN for a window with a gap; a partial last window
/// is not stated.
struct WindowedFusion {
  FusedSeries fused;
  std::vector<double> window_sigma_dps;  ///< window j covers samples [j * window_steps, (j + 1) * window_steps)
};
[[nodiscard]] WindowedFusion fuse_axis_windows(const FuserFactory& factory, std::span<const double> samples_dps,
                                               long window_steps);

/// fuse_axes, push-based: the axes (1 to 3) of one board stepped together, for callers that
/// stream samples instead of holding whole series. The time-varying Kalman filters run one
/// covariance recursion for all axes; the other methods run one fuser per axis. Every output
/// equals fuse_axis on that axis, bit for bit.
template <typename S>
class BoardFuser {
 public:
  BoardFuser(const FuserFactory& factory, int axes);
  /// One factory per axis (1 to 3); when all are one factory, the Kalman filters share the
  /// covariance recursion, else each axis runs its own fuser with its own model (kf-sequential
  /// of the board's N side by side, a reading at a time, each bit for bit as alone).
  explicit BoardFuser(std::span<const FuserFactory* const> axes);
  ~BoardFuser();
  BoardFuser(const BoardFuser&) = delete;
  BoardFuser& operator=(const BoardFuser&) = delete;
  /// y[a] are axis a's N readings, all finite; out[a] receives axis a's estimate.
  void step(const std::span<const S>* y, RateEstimate<S>* out);
  /// A sample missing on every axis: the filters predict through it.
  void skip(RateEstimate<S>* out);

 private:
  std::unique_ptr<AxisFuser<S>> shared_;                 ///< the multi-axis Kalman filter, or null
  std::vector<std::unique_ptr<AxisFuser<S>>> per_axis_;  ///< otherwise, one per axis
};

/// The axes of one board (up to 3) fused together. The time-varying Kalman filters run their
/// data-independent covariance recursion once per step for all axes (same model, same gaps);
/// every result equals fuse_axis on that axis, bit for bit.
[[nodiscard]] std::vector<FusedSeries> fuse_axes(const FuserFactory& factory, Arith arith,
                                                 const std::vector<std::span<const double>>& axes);

}  // namespace gyrofuse::core
