#pragma once
// Temperature: the bias of each gyro axis against its chip's temperature, fitted from a thermal
// test and subtracted before fusion (docs/thermal.md). Board frame throughout, as the array
// model: the coefficients of board axis a of gyro i describe the chip axis that reads it.
#include <Eigen/Core>
#include <array>
#include <cstddef>
#include <cstdint>
#include <functional>
#include <span>
#include <string>
#include <utility>
#include <vector>

#include "gyrofuse/core/segments.hpp"

namespace gyrofuse::core {

inline constexpr int kMaxThermalDegree = 3;

/// b_a,i(T) - b_a,i(T0) = sum_k c_k (T_e - T0)^k, k = 1..3, with T_e the temperature the sense
/// element has: the chip's reading passed through a first-order lag of lag_s (0: the reading).
/// The constant b(T0) is the ordinary bias, which every method estimates or the rests give.
struct ThermalModel {
  double reference_c = 25.0;  ///< T0
  std::vector<double> lag_s;  ///< per gyro, >= 0
  /// [axis][gyro]: c1 in dps/degC, c2 in dps/degC^2, c3 in dps/degC^3.
  std::array<std::vector<std::array<double, kMaxThermalDegree>>, 3> coeff{};
  /// [axis][gyro]: the scale factor's temperature coefficient s in ppm/degC, the reading being
  /// (1 + s (T_e - T0) 1e-6) times the rate at T0 (calibrate on a rate table at several
  /// temperatures, docs/calibration.md); empty: none.
  std::array<std::vector<double>, 3> scale_ppm_per_c{};

  [[nodiscard]] bool empty() const { return lag_s.empty(); }
  [[nodiscard]] bool has_scale() const { return !scale_ppm_per_c[0].empty(); }
  [[nodiscard]] int gyro_count() const { return static_cast<int>(lag_s.size()); }
  bool operator==(const ThermalModel&) const = default;
};

/// Empty when usable for `gyros` gyros, else a message naming the key.
[[nodiscard]] std::string validate(const ThermalModel& model, int gyros);

/// The same model in another frame: gyro i's coefficients of axis a become
/// sum_b frame[i](a, b) c_b, for each power; the lags stay. With a mounting M this is chip to
/// board frame, and with its inverse board to chip. A scale coefficient is a property of the
/// axis that reads the rate, so axis a takes that of its nominal axis, the largest |frame(a, b)|.
[[nodiscard]] ThermalModel transformed(const ThermalModel& model, std::span<const Eigen::Matrix3d> frame);

/// b(T_e) - b(T0) of board axis `axis` of gyro `gyro`, in dps. Inline: a compensated reading
/// pays it on every read.
[[nodiscard]] inline double thermal_bias_dps(const ThermalModel& model, int axis, int gyro, double element_temp_c) {
  const auto& c = model.coeff[static_cast<std::size_t>(axis)][static_cast<std::size_t>(gyro)];
  const double x = element_temp_c - model.reference_c;
  return x * (c[0] + x * (c[1] + x * c[2]));  // Horner
}
/// A board-axis reading with its temperature removed: (reading - (b(T_e) - b(T0))) / (1 + s x
/// 1e-6), x = T_e - T0, s the scale coefficient (1 without one); dps.
[[nodiscard]] inline double compensated_dps(const ThermalModel& model, int axis, int gyro, double element_temp_c, double reading_dps) {
  const double bias_free = reading_dps - thermal_bias_dps(model, axis, gyro, element_temp_c);
  if (!model.has_scale()) return bias_free;
  const double s = model.scale_ppm_per_c[static_cast<std::size_t>(axis)][static_cast<std::size_t>(gyro)];
  return bias_free / (1.0 + s * 1e-6 * (element_temp_c - model.reference_c));
}

/// The first-order lag of each gyro's sense element behind its temperature reading, stepped once
/// per sample: T_e += (1 - exp(-dt / lag)) (T - T_e), started at the first reading. A NaN
/// reading holds T_e. The same arithmetic runs in the reference and in the emulated firmware.
class ThermalLag {
 public:
  ThermalLag(std::span<const double> lag_s, double dt_s);
  /// One sample's readings in degC; returns each gyro's element temperature.
  std::span<const double> step(std::span<const double> reading_c);
  /// A sample without a reading (a telemetry gap): the lag goes on towards the last reading.
  std::span<const double> hold();

 private:
  std::vector<double> alpha_, element_c_, last_c_;
  bool started_ = false;
};

/// Compensates rows of board-frame readings as they stream (compensated_dps), one lag step per
/// sample.
class ThermalCompensator {
 public:
  ThermalCompensator(const ThermalModel& model, double dt_s) : model_(model), lag_(model.lag_s, dt_s) {}
  /// row is [a * N + i] for the board axes a = 0..axes-1; temps_c holds the row's N readings.
  /// T_e is rounded to float before the polynomial, as SampleGrid stores it.
  void apply(std::span<double> row, std::span<const double> temps_c, int axes);
  /// A sample without a row (a telemetry gap).
  void skip() { (void)lag_.hold(); }

 private:
  ThermalModel model_;
  ThermalLag lag_;
};

/// Compensates every reading (compensated_dps); single-axis gyros give x alone (y and z empty).
/// temps_c is sample-major [k * N + i] (NaN without a
/// reading), rates_dps[a] board axis a [k * N + i] on a grid of dt_s. T_e is rounded to float
/// before the polynomial, as SampleGrid stores it, so that every path subtracts the same value.
void compensate_thermal(const ThermalModel& model, std::span<const double> temps_c,
                        const std::array<std::span<double>, 3>& rates_dps, double dt_s, int gyros);

struct ThermalFitOptions {
  double window_s = 60.0;      ///< the fit runs on window averages of this length
  double min_range_c = 5.0;    ///< a smaller range of a gyro's temperature gives no fit
  int max_degree = kMaxThermalDegree;
  /// The lag of the sense element behind the reading: < 0 estimated per gyro (the default),
  /// 0 ignored, > 0 given.
  double lag_s = -1.0;
  double reference_c = 25.0;
};

/// One window average of a static stretch.
struct ThermalWindow {
  double t_s = 0.0;          ///< the window's middle
  double element_c = 0.0;    ///< mean element temperature
  int direction = 0;         ///< +1 rising, -1 falling, 0 steady
  std::array<double, 3> rate_dps{};  ///< mean rate per board axis
};

/// One channel's polynomial, b(T) = c0 + c1 x + ... + cd x^d + h d/2 with x = T - T0, fitted by
/// least squares to the window averages; h is the hysteresis (rising minus falling).
struct ThermalChannelFit {
  int degree = 0;
  std::array<double, kMaxThermalDegree + 1> coeff{};  ///< c0 in dps, then dps/degC^k
  Eigen::Matrix<double, kMaxThermalDegree + 2, kMaxThermalDegree + 2> cov =
      Eigen::Matrix<double, kMaxThermalDegree + 2, kMaxThermalDegree + 2>::Zero();  ///< c0..c3, h
  std::array<double, kMaxThermalDegree + 1> bic{};     ///< the criterion per degree (lower wins)
  double hysteresis_dps = 0.0, hysteresis_1sigma_dps = 0.0;
  double sensitivity_dps_per_c = 0.0;  ///< (max b - min b) / (T_max - T_min) over the range
  double raw_rms_dps = 0.0;            ///< window averages about their mean
  double residual_rms_dps = 0.0;       ///< window averages about the fit
  [[nodiscard]] double coeff_1sigma(int k) const;
  /// The fit at T without the hysteresis term, and its 1-sigma.
  [[nodiscard]] std::pair<double, double> predict(double temp_c, double reference_c) const;
};

struct ThermalGyroFit {
  bool fitted = false;       ///< false: too small a range, or too few windows
  double lag_s = 0.0;
  double lag_1sigma_s = 0.0;        ///< when estimated; its share is in every coefficient's covariance
  double min_c = 0.0, max_c = 0.0;  ///< range of the window temperatures
  std::vector<ThermalWindow> windows;
  std::array<ThermalChannelFit, 3> axis{};
};

struct ThermalFit {
  ThermalModel model;            ///< what compensation subtracts (zeros where not fitted)
  int axes = 3;                  ///< 1 for single-axis gyros: only axis x is fitted
  std::vector<ThermalGyroFit> gyro;
  double window_s = 0.0;
  std::vector<std::string> warnings;
  [[nodiscard]] double max_sensitivity_dps_per_c() const;
  [[nodiscard]] double max_hysteresis_dps() const;
  [[nodiscard]] double max_residual_dps() const;
};

/// Fits each gyro axis's bias against its chip's temperature; single-axis gyros give x alone (y
/// and z empty), and their fit lands on axis x. temps_c is sample-major
/// [k * N + i] (NaN without a reading), rates_dps[a] the board axis a [k * N + i] (NaN in
/// gaps), is_static[k] marks the rests; only windows entirely at rest count. The degree is the
/// one with the least BIC = n ln(RSS / n) + p ln n (Schwarz 1978). The covariance is the
/// sandwich (X^T X)^-1 X^T S X (X^T X)^-1 with S the windows' noise covariance, white noise plus
/// a bias instability whose levels come from the residuals' Allan variance over 1-4 windows:
/// windows minutes apart share the chip's slow bias wander, which the residuals alone
/// understate because the polynomial absorbs its slowest part. Throws Error(kBadInput) on
/// inconsistent sizes or options.
[[nodiscard]] ThermalFit fit_thermal(std::span<const double> temps_c, const std::array<std::span<const double>, 3>& rates_dps,
                                     std::span<const std::uint8_t> is_static, double dt_s, int gyros,
                                     const ThermalFitOptions& options = {});

/// A thermal test as fit_thermal reads it, in passes, so that a caller holding days of samples
/// in a compact form never expands them: the board-frame rates without thermal compensation,
/// and each chip's temperature reading. Each reader fills the caller's buffer (resized to fit).
/// Safe for concurrent reads: the gyros are fitted side by side.
struct ThermalSamples {
  int axes = 3;  ///< 1 for single-axis gyros
  int gyros = 0;
  std::size_t count = 0;  ///< samples per channel
  /// Samples first .. first + count - 1 of board axis a, sample-major [j * N + i], NaN in gaps.
  std::function<void(int axis, std::size_t first, std::size_t count, std::vector<double>& out)> rows_dps;
  /// Samples first .. first + count - 1 of gyro i's temperature reading in degC, NaN without one.
  std::function<void(int gyro, std::size_t first, std::size_t count, std::vector<double>& out)> temperature_c;
};

/// fit_thermal of samples read in passes, the rests given as sorted, disjoint intervals
/// [first, last) (touching ones are one rest): a pass over each axis for the windows' mean
/// rates, and one over a gyro's temperatures per lag it tries. Memory holds the windows, not the
/// samples. The same fit, to the bit, as of the samples in memory. Throws Error(kBadInput) on
/// inconsistent sizes or options.
[[nodiscard]] ThermalFit fit_thermal(const ThermalSamples& samples, const std::vector<StaticSegment>& rests, double dt_s,
                                     const ThermalFitOptions& options = {});

}  // namespace gyrofuse::core
