// Calibration from known turns between rests, no rate table (docs/calibration.md).
#include "gyrofuse/core/calibration.hpp"

#include <Eigen/Cholesky>
#include <Eigen/LU>
#include <algorithm>
#include <cmath>
#include <limits>
#include <optional>
#include <string>
#include <tuple>
#include <utility>

#include "calibration_common.hpp"
#include "gyrofuse/base/error.hpp"

namespace gyrofuse::core {

namespace {

using namespace calibration_detail;

/// The fit of known turns between rests: the rests on the array's mean rate magnitude, each turn
/// summed less its interpolated bias, its board axis read by the array, the columns of K as
/// means over the turns about their axes.
class TurnFit {
 public:
  /// `gyro_one_frame`: the nominal mounting is a guess, so the turns' axes are read on gyro 1
  /// alone (chips on the underside would cancel in an array mean taken as aligned).
  TurnFit(std::span<const double> samples, int gyros, double dt_s, const std::vector<Mounting>& nominal, const TurnOptions& o,
          bool gyro_one_frame)
      : y_(samples), gyros_(static_cast<std::size_t>(gyros)), width_(3 * gyros_), dt_s_(dt_s), nominal_(nominal), options_(o),
        gyro_one_frame_(gyro_one_frame) {}

  ArrayCalibration run() {
    find_rests();
    const RestBias bias(y_, width_, runs_);
    integrate_turns(bias);
    ArrayCalibration out = fit();
    out.rests = static_cast<int>(bias.rests());
    out.moving_segments = static_cast<int>(turns_.size());
    for (const Run& r : runs_) out.rest_samples += r.rest ? static_cast<long long>(r.end - r.begin) : 0;
    for (std::size_t i = 0; i < gyros_; ++i)
      for (std::size_t a = 0; a < 3; ++a) bias.summary(a * gyros_ + i, out.gyro[i].axis[a].bias_dps, out.gyro[i].axis[a].bias_1sigma_dps);
    return out;
  }

 private:
  struct Turn {
    std::size_t begin = 0, end = 0;
    std::vector<double> angle_deg;  ///< per channel, bias removed
    int axis = 0;
    double sign = 1.0;
  };
  [[nodiscard]] std::size_t samples() const { return y_.size() / width_; }
  [[nodiscard]] double time_s(std::size_t k) const { return static_cast<double>(k) * dt_s_; }

  void find_rests() {
    std::vector<double> magnitude(samples(), 0.0);
    for (std::size_t k = 0; k < samples(); ++k) {
      for (std::size_t i = 0; i < gyros_; ++i) {
        double ss = 0.0;
        for (std::size_t a = 0; a < 3; ++a) ss += y_[k * width_ + a * gyros_ + i] * y_[k * width_ + a * gyros_ + i];
        magnitude[k] += std::sqrt(ss) / static_cast<double>(gyros_);
      }
    }
    const std::vector<StaticSegment> rests = find_static_segments(magnitude, dt_s_, options_.rests);
    if (rests.size() < 2) throw_bad_input("calibrate: fewer than two rests were found, so there is no turn between rests");
    magnitude_ = std::move(magnitude);
    for (const StaticSegment& r : rests) runs_.push_back({r.first, r.last, true});
    if (motion_between(0, runs_.front().begin, runs_.front()))
      throw_bad_input(fmt_time("the motion before ", time_s(runs_.front().begin), " s does not start from a rest"));
    if (const auto m = motion_between(runs_.back().end, samples(), runs_.back()))
      throw_bad_input(fmt_time("the turn starting at ", time_s(m->first), " s does not come to rest before the end"));
  }

  /// The first and last sample in [begin, end) whose array rate magnitude leaves the level of
  /// the rest `beside` by more than 6 of its sigma: the motion itself, without the rest the
  /// detector's windows leave in a gap.
  [[nodiscard]] std::optional<std::pair<std::size_t, std::size_t>> motion_between(std::size_t begin, std::size_t end, const Run& beside) const {
    double mean = 0.0, ss = 0.0;
    for (std::size_t k = beside.begin; k < beside.end; ++k) mean += magnitude_[k];
    mean /= static_cast<double>(beside.end - beside.begin);
    for (std::size_t k = beside.begin; k < beside.end; ++k) ss += (magnitude_[k] - mean) * (magnitude_[k] - mean);
    const double limit = 6.0 * std::sqrt(ss / static_cast<double>(beside.end - beside.begin));
    std::optional<std::pair<std::size_t, std::size_t>> motion;
    for (std::size_t k = begin; k < end; ++k)
      if (std::abs(magnitude_[k] - mean) > limit) motion = std::pair{motion ? motion->first : k, k + 1};
    return motion;
  }

  static std::string fmt_time(const char* before, double t_s, const char* after) {
    char text[48];
    std::snprintf(text, sizeof text, "%.2f", t_s);
    return std::string("calibrate: ") + before + text + after;
  }

  void integrate_turns(const RestBias& bias) {
    const auto pad = static_cast<std::size_t>(std::lround(0.25 / dt_s_));  // the turn's first and last quarter second
    for (std::size_t j = 0; j + 1 < runs_.size(); ++j) {
      const auto motion = motion_between(runs_[j].end, runs_[j + 1].begin, runs_[j]);
      if (!motion) continue;  // one rest that the detector split
      Turn t{std::max(runs_[j].end, motion->first > pad ? motion->first - pad : 0), std::min(runs_[j + 1].begin, motion->second + pad),
             std::vector<double>(width_, 0.0)};
      for (std::size_t k = t.begin; k < t.end; ++k)
        for (std::size_t ch = 0; ch < width_; ++ch) t.angle_deg[ch] += (y_[k * width_ + ch] - bias.at(k, ch)) * dt_s_;
      read_axis(t);
      turns_.push_back(std::move(t));
    }
  }

  /// The turn's board axis and sign: the array's mean angle in the nominal board frame, which
  /// must be turn_angle_deg about one axis.
  void read_axis(Turn& t) const {
    Eigen::Vector3d board = Eigen::Vector3d::Zero();
    const std::size_t readers = gyro_one_frame_ ? 1 : gyros_;
    for (std::size_t i = 0; i < readers; ++i) {
      const Eigen::Vector3d chip(t.angle_deg[i], t.angle_deg[gyros_ + i], t.angle_deg[2 * gyros_ + i]);
      board += nominal_[i] * chip / static_cast<double>(readers);
    }
    Eigen::Index c = 0;
    board.cwiseAbs().maxCoeff(&c);
    const double theta = std::abs(options_.turn_angle_deg), tol = options_.angle_tolerance * theta;
    const double off_axis = std::sqrt(board.squaredNorm() - board(c) * board(c));
    if (std::abs(std::abs(board(c)) - theta) > tol || off_axis > tol) {
      char text[160];
      std::snprintf(text, sizeof text, "the turn from %.2f to %.2f s turned (%.1f, %.1f, %.1f) deg, not %.1f deg about one axis",
                    time_s(t.begin), time_s(t.end), board(0), board(1), board(2), options_.turn_angle_deg);
      throw_bad_input(std::string("calibrate: ") + text);
    }
    t.axis = static_cast<int>(c);
    t.sign = board(c) * options_.turn_angle_deg < 0.0 ? -1.0 : 1.0;
  }

  /// Column c of K: the mean of sign Theta / theta over the turns about c, its 1 sigma their
  /// scatter; the scale apart for the positive and negative turns gives the asymmetry.
  [[nodiscard]] ArrayCalibration fit() const {
    ArrayCalibration out;
    out.method = CalibrationMethod::kTurns;
    std::array<int, 3> count{0, 0, 0};
    for (const Turn& t : turns_) ++count[static_cast<std::size_t>(t.axis)];
    for (std::size_t c = 0; c < 3; ++c) out.board_axis_turned[c] = count[c] >= 2;
    for (std::size_t c = 0; c < 3; ++c)
      if (count[c] == 1) out.warnings.push_back(std::string("one turn about board ") + "xyz"[c] + ": no uncertainty, so not determined");
    for (std::size_t i = 0; i < gyros_; ++i) out.gyro.push_back(fit_gyro(i, out.board_axis_turned));
    return out;
  }

  /// Turn j's estimate of K(a, c) for its axis c: sign Theta / theta.
  [[nodiscard]] double column_estimate(const Turn& t, std::size_t ch) const { return t.sign * t.angle_deg[ch] / options_.turn_angle_deg; }

  /// Row a of K: each turned column the mean of its turns' estimates; the per-turn variance
  /// pooled over the columns (the turns' noise does not depend on their axis), so that each
  /// column's 1 sigma rests on every turn, not on its own few.
  void fit_row(std::size_t ch, const std::array<bool, 3>& turned, Eigen::Matrix3d& k, Eigen::Matrix3d& k_sigma, int a,
               Eigen::Matrix3d& row_cov) const {
    std::array<double, 3> sum{0.0, 0.0, 0.0}, n{0.0, 0.0, 0.0};
    for (const Turn& t : turns_) {
      sum[static_cast<std::size_t>(t.axis)] += column_estimate(t, ch);
      n[static_cast<std::size_t>(t.axis)] += 1.0;
    }
    double ss = 0.0, dof = 0.0;
    for (const Turn& t : turns_) {
      const auto c = static_cast<std::size_t>(t.axis);
      if (!turned[c]) continue;
      ss += std::pow(column_estimate(t, ch) - sum[c] / n[c], 2);
      dof += 1.0;
    }
    for (std::size_t c = 0; c < 3; ++c) dof -= turned[c] ? 1.0 : 0.0;
    const double per_turn_var = ss / std::max(1.0, dof);
    row_cov.setZero();
    for (std::size_t c = 0; c < 3; ++c) {
      if (!turned[c]) continue;
      const auto col = static_cast<Eigen::Index>(c);
      k(a, col) = sum[c] / n[c];
      row_cov(col, col) = per_turn_var / n[c];
      k_sigma(a, col) = std::sqrt(row_cov(col, col));
    }
  }

  /// The scale apart for the turns of positive and of negative chip input about the nominal
  /// axis, ppm, and its 1 sigma from the pooled per-turn variance (the column's variance times its
  /// turns).
  void asymmetry(std::size_t ch, double k, double column_var, ChipAxisCalibration& axis) const {
    std::array<double, 2> sum{0.0, 0.0}, n{0.0, 0.0};
    for (const Turn& t : turns_) {
      if (t.axis != axis.board_axis) continue;
      const auto side = static_cast<std::size_t>(t.sign * axis.sign > 0.0 ? 0 : 1);  // positive chip input first
      sum[side] += column_estimate(t, ch);
      n[side] += 1.0;
    }
    axis.asymmetry_ppm = axis.asymmetry_1sigma_ppm = kNan;
    if (!axis.determined || n[0] == 0 || n[1] == 0) return;
    const double per_turn_var = column_var * (n[0] + n[1]);
    axis.asymmetry_ppm = (sum[0] / n[0] - sum[1] / n[1]) / k * 1e6;
    axis.asymmetry_1sigma_ppm = std::sqrt(per_turn_var * (1.0 / n[0] + 1.0 / n[1])) / std::abs(k) * 1e6;
  }

  [[nodiscard]] GyroCalibration fit_gyro(std::size_t i, const std::array<bool, 3>& turned) const {
    GyroCalibration g;
    const Eigen::FullPivLU<Eigen::Matrix3d> base(nominal_[i]);
    g.transfer = base.inverse();
    for (int a = 0; a < 3; ++a) {
      const std::size_t ch = static_cast<std::size_t>(a) * gyros_ + i;
      Eigen::Matrix3d row_cov;
      fit_row(ch, turned, g.transfer, g.transfer_1sigma, a, row_cov);
      ChipAxisCalibration& axis = g.axis[static_cast<std::size_t>(a)];
      axis_figures(g.transfer, a, row_cov, turned, nominal_[i], axis);
      asymmetry(ch, g.transfer(a, axis.board_axis), row_cov(axis.board_axis, axis.board_axis), axis);
      axis.nonlinearity_ppm_fs = axis.scale_quadratic_ppm_per_dps = axis.scale_quadratic_1sigma_ppm_per_dps = kNan;
      axis.scale_ppm_per_c = axis.scale_ppm_per_c_1sigma = kNan;
      axis.residual_rms_dps = kNan;
    }
    const Eigen::FullPivLU<Eigen::Matrix3d> lu(g.transfer);
    if (!lu.isInvertible()) throw_bad_input("calibrate: gyro " + std::to_string(i + 1) + "'s fitted transfer matrix is singular");
    g.mounting = lu.inverse();
    return g;
  }

  std::span<const double> y_;
  std::size_t gyros_, width_;
  double dt_s_;
  std::vector<Mounting> nominal_;
  TurnOptions options_;
  bool gyro_one_frame_;
  std::vector<Run> runs_;
  std::vector<double> magnitude_;  ///< the array's mean rate magnitude per sample, deg/s
  std::vector<Turn> turns_;
};

}  // namespace

ArrayCalibration calibrate_turns(std::span<const double> samples, int gyros, double dt_s, const std::vector<Mounting>& base,
                                 const TurnOptions& options) {
  if (gyros < 1 || !(dt_s > 0.0) || samples.empty() || samples.size() % (3 * static_cast<std::size_t>(gyros)) != 0)
    throw_bad_input("calibrate: the samples must have 3 axes per gyro");
  if (!base.empty() && base.size() != static_cast<std::size_t>(gyros))
    throw_bad_input("calibrate: the base model's mounting lists " + std::to_string(base.size()) + " gyros, the samples " +
                    std::to_string(gyros));
  if (!(std::abs(options.turn_angle_deg) > 0.0 && std::abs(options.turn_angle_deg) <= 360.0))
    throw_bad_input("calibrate: the turn angle must be in (0, 360] deg");
  return with_nominal_mounting(base, gyros, [&](const std::vector<Mounting>& nominal, bool guess) {
    return TurnFit(samples, gyros, dt_s, nominal, options, guess).run();
  });
}

}  // namespace gyrofuse::core
