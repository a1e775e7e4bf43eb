#pragma once
// Cross-gyro noise statistics, mounting checks and identification of the array model from the
// static segments of a capture (docs/allan.md, "identify").
#include <Eigen/Core>
#include <array>
#include <functional>
#include <optional>
#include <span>
#include <string>
#include <vector>

#include "gyrofuse/core/allan.hpp"
#include "gyrofuse/core/board.hpp"
#include "gyrofuse/core/model.hpp"
#include "gyrofuse/core/segments.hpp"

namespace gyrofuse::core {

/// White-noise covariance across gyros from first differences: for white noise
/// cov(y(k+1) - y(k)) = 2 R, while a slowly moving bias or a constant rate cancels.
/// samples_dps is sample-major (k*N + i); pairs touching a NaN are skipped.
struct WhiteNoiseStats {
  Eigen::MatrixXd covariance_dps2;
  Eigen::MatrixXd correlation;
  double rho_mean = 0.0;   ///< mean off-diagonal correlation
  long long pairs = 0;     ///< difference pairs used
};
[[nodiscard]] WhiteNoiseStats white_noise_statistics(std::span<const double> samples_dps, int n);
/// The same of `count` rows read a block at a time: memory holds one block.
[[nodiscard]] WhiteNoiseStats white_noise_statistics(const RowBlocks& rows, std::size_t count, int n);

/// One channel (gyro and axis) of a static capture.
struct ChannelNoise {
  int gyro = 0;
  int axis = 0;
  AllanCurve curve;
  NoiseReadings readings;
};

/// The N-cornered hat on one axis: each gyro's white noise from the variances of the pairwise
/// differences y_i - y_j, in which the true rate cancels, so the board may move. The
/// differences see only what the gyros do not share: with a white-noise correlation rho the
/// estimate is of sigma_i^2 - rho sigma_i sigma_j terms, and the common-mode part needs a
/// static segment (docs/allan.md, "N-cornered hat").
struct HatEstimate {
  std::vector<double> sigma_dps;          ///< per gyro; empty for fewer than 3 gyros
  std::vector<double> sigma_1sigma_dps;   ///< 1-sigma of each estimate
  long long pairs = 0;                    ///< first differences per gyro pair
};
/// samples_dps is sample-major (k*N + i), board frame, NaN in gaps. Each pair's variance is
/// that of the first differences of y_i - y_j within 5 sigma (MAD) of their median, so the
/// short stretches where scale-factor errors keep the rate from cancelling do not count; the
/// N(N-1)/2 variances S_ij = s_i^2 + s_j^2 are solved for s_i^2 by least squares.
[[nodiscard]] HatEstimate n_cornered_hat(std::span<const double> samples_dps, int n);

/// How a gyro's axes map onto the reference gyro's (gyro 0), from the correlation of their
/// motion: the signed permutation P with P y_i closest to y_0 (docs/fusion.md, "Mounting").
struct MountingCheck {
  int gyro = 0;
  Mounting detected = Mounting::Identity();  ///< board-frame reading y_i needs P y_i
  std::array<double, kBoardAxes> correlation{};  ///< of each axis of P y_i with y_0's
  bool determined = false;  ///< every axis moved enough to tell (correlation >= 0.5)
};

/// Each gyro's samples as they scatter within the rests of one axis: the per-sample 1-sigma
/// about each rest's mean and the lag-1 autocorrelation r1. sigma_dps of the model is the
/// first-difference level, sqrt(var(y(k+1) - y(k)) / 2) = sigma_sample sqrt(1 - r1): the
/// per-sample sigma only for white samples (docs/allan.md, "Correlated samples").
/// The 1-sigma of 1 s means is what averages scatter by, the level the ARW describes; for
/// correlated samples it is not sigma_sample / sqrt(samples per second). The output step is
/// the samples' grid (counts times an LSB), 0 when they lie on none; its share of the white
/// variance is step^2 / 12 (IEEE Std 952 Annex C, quantisation noise).
/// One channel's noise within the rests as white plus an AR(1) part, n = v + c, the model's
/// coloured noise (docs/allan.md, "Coloured noise"). Fitted to three moments: about each rest's
/// mean the per-sample variance g0 = s_v^2 + s_c^2 and the lag-1 covariance g1 = s_c^2 phi, and
/// half the variance of differences of consecutive 1 s means, which a slow bias drift does not
/// reach. Whether there is an AR part at all is read from differences, which a drift does not
/// reach either: A1 = var(y(k+1) - y(k)) / 2 and A2 = var(y(k+2) - y(k)) / 2 differ by
/// s_c^2 phi (1 - phi). 1-sigmas by the delete-one jackknife over 20 stretches of the rests.
struct ColouredNoise {
  /// The AR part is significant: (A2 - A1) / A1 above 0.02 and 8 / sqrt(samples). White samples,
  /// and negatively correlated ones (A2 < A1), are not coloured.
  bool coloured = false;
  /// The samples' correlation is shorter than an AR(1) that carries all of the noise: the fit
  /// keeps the per-sample and the 1 s levels and leaves the white part at its floor (1 % of sigma).
  bool at_floor = false;
  double white_sigma_dps = 0.0, white_sigma_1sigma_dps = 0.0;
  double ar_sigma_dps = 0.0, ar_sigma_1sigma_dps = 0.0;
  double ar_coeff = 0.0, ar_coeff_1sigma = 0.0;
  double sample_sigma_dps = 0.0, sample_sigma_1sigma_dps = 0.0;    ///< sqrt(g0), stated by the fit
  double mean_1s_sigma_dps = 0.0, mean_1s_sigma_1sigma_dps = 0.0;  ///< of 1 s means, stated by the fit
};

/// The fit of one channel (samples in time order, NaN in gaps) within the rests, dt_s apart.
[[nodiscard]] ColouredNoise fit_coloured_noise(std::span<const double> y, const std::vector<StaticSegment>& rests, double dt_s);
/// The same of a channel read in blocks: three passes over each rest, a window of 4096 blocks at a time.
[[nodiscard]] ColouredNoise fit_coloured_noise(const StepReader<double>& y, const std::vector<StaticSegment>& rests, double dt_s);

struct SampleNoise {
  std::vector<double> sigma_sample_dps;
  std::vector<double> lag1_correlation;
  std::vector<double> sigma_1s_mean_dps;  ///< NaN when the rests hold fewer than two whole seconds
  std::vector<double> output_step_dps;
  std::vector<ColouredNoise> coloured;
};

/// The grid a channel's samples lie on: the smallest nonzero difference between neighbours
/// that recurs (0.1 % of them), when at least 99 % of the nonzero differences are whole
/// multiples of it (to 1e-6 relative); 0 otherwise (the samples are not quantised, or were
/// turned or compensated). Reads the first million differences.
[[nodiscard]] double output_step_dps(std::span<const double> samples_dps);
[[nodiscard]] double output_step_dps(const StepReader<double>& samples_dps);

struct IdentifiedModel {
  BoardModel model;  ///< per board axis
  /// The thermal fit the noise was identified after, when asked for (model.thermal is its model).
  std::optional<ThermalFit> thermal_fit;
  /// 1-sigma uncertainties of one axis's model parameters, same keys and units.
  struct Uncertainty {
    std::vector<double> sigma_dps;
    std::vector<double> q_bias_dps2;
    double rho_white = 0.0;
    double rho_bias = 0.0;
    /// Per gyro: q_bias_dps2 is only an upper bound, because the capture is too short for its
    /// Allan deviation to flatten (no floor); its uncertainty is then 0.
    std::vector<bool> q_bias_is_upper_bound;
    std::vector<double> ar_sigma_dps;  ///< per gyro, for a coloured model only
    std::vector<double> ar_coeff;
  };
  std::array<Uncertainty, kBoardAxes> uncertainty;
  std::vector<ChannelNoise> channels;      ///< board frame
  /// Per board axis, the BLUE w^T y of the identified model over the rests (gyro = -1): the
  /// fused output as one virtual gyro, white in its noise as no filter's output is.
  std::array<ChannelNoise, kBoardAxes> fused;
  std::vector<StaticSegment> segments;     ///< where the board rested (identified from these)
  double static_s = 0.0;                   ///< their total length
  std::array<HatEstimate, kBoardAxes> hat;  ///< from the whole capture, motion included
  std::array<SampleNoise, kBoardAxes> sample_noise;  ///< within the rests
  std::vector<MountingCheck> mounting_checks;  ///< per gyro, of the board-frame readings
};

struct IdentifyOptions {
  double q_rate_dps2 = 1e-10;     ///< not observable from a static test: the caller's
  std::vector<Mounting> mounting;  ///< applied to the readings first; empty: chips aligned
  /// Writes the detected signed permutation of each gyro whose motion determines it into the
  /// model's mounting (composed with `mounting`); otherwise they are only reported.
  bool detect_mounting = false;
  SegmentOptions segments;
  /// Where the Allan deviations keep their integrals and the fused channel its series: memory
  /// by default; a caller with days of samples passes tapes on disk.
  DoubleTapes tapes = reused_memory_tape<double>;
};

/// A capture as identify reads it, on demand, so that a caller holding the samples in a
/// compact form never expands all of them at once: a block of one channel (for the Allan
/// deviations) or of one axis's rows (every other statistic, in passes) at a time, NaN in the
/// gaps. Axes are the chips'. Each reader fills the caller's buffer (resized to fit), so that
/// a buffer reused across reads costs no fresh pages. Not for concurrent reads.
struct StaticSamples {
  int axes = 0, gyros = 0;
  size_t count = 0;  ///< samples per channel
  /// Samples first .. first + count - 1 of one gyro's channel [k], into `out` (resized).
  std::function<void(int axis, int gyro, size_t first, size_t count, std::vector<double>& out)> channel;
  /// Samples first .. first + count - 1 of one axis, sample-major [j * N + i], into `out`
  /// (resized): a pass over the capture a block at a time holds one block.
  std::function<void(int axis, size_t first, size_t count, std::vector<double>& out)> block;
};

/// One channel of StaticSamples as a series read in blocks.
class ChannelSeries final : public StepReader<double> {
 public:
  ChannelSeries(const StaticSamples& samples, int axis, int gyro) : samples_(samples), axis_(axis), gyro_(gyro) {}
  [[nodiscard]] size_t size() const override { return samples_.count; }
  void read(size_t first, std::span<double> out) const override {
    samples_.channel(axis_, gyro_, first, out.size(), buffer_);
    std::copy(buffer_.begin(), buffer_.end(), out.begin());
  }
  [[nodiscard]] std::span<const double> view(size_t first, size_t count, std::vector<double>& buffer) const override {
    samples_.channel(axis_, gyro_, first, count, buffer);
    return buffer;
  }

 private:
  const StaticSamples& samples_;
  int axis_, gyro_;
  mutable std::vector<double> buffer_;
};

/// Per gyro of one axis, from board-frame samples and the rests: the scatter about each rest's
/// mean (n - rests degrees of freedom), the lag-1 autocorrelation within rests, the scatter of
/// the rests' whole 1 s means about their rest's mean, and the output step. Each channel is
/// copied once to a tape made by `tapes`, which the statistics read a window at a time.
[[nodiscard]] SampleNoise sample_noise(const StaticSamples& board, const std::vector<StaticSegment>& rests, int axis, double dt_s,
                                       const DoubleTapes& tapes);

/// Where the board rests on every axis, read in passes: the static segments of each axis's array
/// mean (find_static_segments), touching ones merged, intersected across the axes. Sorted,
/// disjoint intervals [first, last) that never touch.
[[nodiscard]] std::vector<StaticSegment> rests_of_all_axes(const StaticSamples& board, double dt_s, const SegmentOptions& options = {});

/// The mounting check of every gyro against gyro 0, from board-frame samples (3 axes); empty
/// for one gyro or fewer than 3 axes.
[[nodiscard]] std::vector<MountingCheck> check_mounting(const StaticSamples& board_frame);

/// Identifies the model of every board axis from the static segments of a capture (found in
/// the data; windows never span a segment boundary). What the data supports is identified and
/// what it does not is bounded: where a channel's Allan deviation is still falling at its
/// longest tau, the bias drift gets the upper bound that curve allows (marked in the
/// uncertainty). Throws Error(kBadInput) only when even the white noise cannot be
/// estimated, saying what capture would be needed.
[[nodiscard]] IdentifiedModel identify_model(const StaticSamples& samples, double dt_s, const IdentifyOptions& options);

/// The same from whole axes in memory: axes[a] is sample-major (k*N + i) for chip axis a.
[[nodiscard]] IdentifiedModel identify_model(const std::vector<std::vector<double>>& axes, int n, double dt_s,
                                             const IdentifyOptions& options);

}  // namespace gyrofuse::core
