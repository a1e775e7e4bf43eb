#include "gyrofuse/core/identify.hpp"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <memory>
#include <sstream>
#include <span>
#include <utility>

#include "gyrofuse/core/smoother.hpp"
#include "gyrofuse/base/error.hpp"
#include "gyrofuse/core/tasks.hpp"
#include "row_blocks.hpp"

namespace gyrofuse::core {

WhiteNoiseStats white_noise_statistics(std::span<const double> y, int n) {
  return white_noise_statistics(detail::rows_of(y, static_cast<size_t>(n)), y.size() / static_cast<size_t>(n), n);
}

WhiteNoiseStats white_noise_statistics(const RowBlocks& block, size_t rows, int n) {
  const size_t nn = static_cast<size_t>(n);
  // At most kMaxGyros on the stack: the loop runs once per sample.
  using Vector = Eigen::Matrix<double, Eigen::Dynamic, 1, 0, kMaxGyros, 1>;
  using Matrix = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, 0, kMaxGyros, kMaxGyros>;
  Vector mean = Vector::Zero(n), d(n), delta(n);
  Matrix m2 = Matrix::Zero(n, n);
  long long pairs = 0;
  detail::for_each_row_pair(block, rows, nn, [&](std::span<const double> before, std::span<const double> row) {
    bool ok = true;
    for (size_t i = 0; i < nn && ok; ++i) {
      d[static_cast<Eigen::Index>(i)] = row[i] - before[i];
      ok = std::isfinite(d[static_cast<Eigen::Index>(i)]);
    }
    if (!ok) return;
    ++pairs;  // Welford update of mean and co-moment
    delta = d - mean;
    mean += delta / static_cast<double>(pairs);
    m2.noalias() += delta * (d - mean).transpose();
  });
  WhiteNoiseStats s;
  s.pairs = pairs;
  if (pairs < 2) throw_bad_input("white-noise statistics need at least 3 consecutive samples");
  s.covariance_dps2 = Eigen::MatrixXd(m2) / (2.0 * static_cast<double>(pairs - 1));
  const Eigen::VectorXd sd = s.covariance_dps2.diagonal().cwiseSqrt();
  s.correlation = s.covariance_dps2.array() / (sd * sd.transpose()).array();
  double acc = 0.0;
  for (int i = 0; i < n; ++i)
    for (int j = 0; j < n; ++j)
      if (i != j) acc += s.correlation(i, j);
  s.rho_mean = n > 1 ? acc / (n * (n - 1)) : 0.0;
  return s;
}

namespace {

/// Threads identify shares its per-axis work among: one per axis at most.
constexpr unsigned kAxisThreads = kBoardAxes;

/// One channel's bias drift as a random walk, from its Allan readings.
struct BiasDrift {
  double q_dps2 = 0.0;   ///< increment variance per step
  double rel_uncertainty = 0.0;
  double floor_dps2 = 0.0;  ///< variance of the bias at the floor, for P0
  double tau_b_s = 0.0;
  bool upper_bound = false;
};

/// The random walk matched to the flicker floor at tau_B, plus the rate random walk:
/// q = dt (3 (0.664 B)^2 / tau_B + K^2), B and K in dps units (IEEE Std 952 Annex C: the
/// flicker floor is 0.664 B). With no floor read, the curve's upper 68 % bound at its longest
/// tau bounds the floor from above (a floor would sit at or below the curve), so the same
/// formula at that tau bounds q.
BiasDrift bias_drift(const ChannelNoise& ch, double dt_s) {
  BiasDrift d;
  const double k_dps = ch.readings.rrw_deg_per_h_per_sqrt_h ? ch.readings.rrw_deg_per_h_per_sqrt_h->value / 216000.0 : 0.0;
  double floor_dps = 0.0;
  if (ch.readings.bias_instability_deg_per_h) {
    floor_dps = 0.664 * ch.readings.bias_instability_deg_per_h->value / 3600.0;
    d.tau_b_s = ch.readings.bias_instability_tau_s;
    d.rel_uncertainty = 2.0 * ch.readings.bias_instability_deg_per_h->rel_uncertainty;
    d.upper_bound = ch.readings.bias_instability_deg_per_h->upper_bound;
  } else {
    const AllanPoint& last = ch.curve.points.back();
    floor_dps = last.ci_hi;
    d.tau_b_s = last.tau_s;
    d.upper_bound = true;
  }
  d.q_dps2 = dt_s * (3.0 * floor_dps * floor_dps / d.tau_b_s + k_dps * k_dps);
  d.floor_dps2 = floor_dps * floor_dps;
  return d;
}

/// A StaticSamples axis as rows in blocks.
RowBlocks axis_rows(const StaticSamples& samples, int axis) {
  return [&samples, axis](size_t first, size_t count, std::vector<double>& out) { samples.block(axis, first, count, out); };
}

/// Samples first .. first + count - 1 of gyro i's channel of a sample-major axis [k * n + i],
/// into `out` (resized).
void gather_channel(std::span<const double> axis, size_t n, size_t i, size_t first, size_t count, std::vector<double>& out) {
  out.resize(count);
  for (size_t k = 0; k < count; ++k) out[k] = axis[(first + k) * n + i];
}

/// rho_bias's terms: the Allan covariance of each pair of gyros at the mean bias-instability
/// tau, minus its white part R_ij tau0 / tau, over the pair's drift deviations (Vaccaro & Zaki
/// 2017), all pairs in one pass over the axis.
struct BiasCorrelation {
  double sum = 0.0;  ///< of the pairs' correlations
  int terms = 0;
  double edf = 1.0;  ///< averages of that tau in the capture
};

BiasCorrelation bias_correlation(const StaticSamples& still, int a, const Eigen::MatrixXd& r, const std::vector<double>& tau_b, double dt_s) {
  const auto nn = static_cast<Eigen::Index>(still.gyros);
  BiasCorrelation out;
  double tb = 0.0;
  for (double t : tau_b) tb += t / static_cast<double>(nn);
  const long long mb = std::max(1LL, std::llround(tb / dt_s));
  const Eigen::MatrixXd drift = allan_covariances(axis_rows(still, a), still.count, still.gyros, mb) - r / static_cast<double>(mb);
  for (Eigen::Index i = 0; i < nn; ++i)
    for (Eigen::Index j = i + 1; j < nn; ++j)
      if (drift(i, i) > 0.0 && drift(j, j) > 0.0) {
        out.sum += drift(i, j) / std::sqrt(drift(i, i) * drift(j, j));
        ++out.terms;
      }
  out.edf = std::max(1.0, static_cast<double>(still.count) / static_cast<double>(mb));
  return out;
}

/// Refuses only what cannot give even the white noise, saying what capture would be needed.
void check_identifiable(const StaticSamples& samples, double dt_s) {
  if (samples.gyros < 1 || samples.gyros > kMaxGyros) throw_bad_input("identify: gyro count must be 1..16");
  if (samples.axes < 1 || samples.axes > kBoardAxes) throw_bad_input("identify: 1 to 3 axes");
  constexpr size_t kMinSamples = 1000;
  if (samples.count >= kMinSamples) return;
  std::ostringstream e;
  e << "identify: " << samples.count << " samples (" << samples.count * dt_s << " s) are too short: the white noise "
    << "needs at least " << kMinSamples << " samples (" << kMinSamples * dt_s << " s at this rate), and the "
    << "bias instability a capture long enough for the Allan deviation to pass its minimum (typically hours)";
  throw_bad_input(e.str());
}

/// The chip axis that board axis a of a mounting reads alone (a signed permutation's row),
/// or -1 when the row mixes axes.
int only_chip_axis(const Mounting& m, int a) {
  int only = -1;
  for (int c = 0; c < kBoardAxes; ++c)
    if (m(a, c) != 0.0) {
      if (only >= 0) return -1;
      only = c;
    }
  return only;
}

/// The readings in the board frame, computed from the chips' channels as they are read.
StaticSamples in_board_frame(const StaticSamples& chip, const std::vector<Mounting>& mounting) {
  if (std::all_of(mounting.begin(), mounting.end(), [](const Mounting& m) { return m == Mounting::Identity(); })) return chip;
  if (chip.axes != kBoardAxes) throw_bad_input("identify: a mounting needs all three axes");
  StaticSamples b = chip;
  b.channel = [chip, mounting](int a, int i, size_t first, size_t count, std::vector<double>& out) {
    thread_local std::vector<double> chip_axis;  // one chip channel at a time
    const Mounting& m = mounting[static_cast<size_t>(i)];
    if (const int c = only_chip_axis(m, a); c >= 0) {
      chip.channel(c, i, first, count, out);
      if (m(a, c) != 1.0)
        for (double& v : out) v *= m(a, c);
      return;
    }
    out.assign(count, 0.0);
    for (int c = 0; c < kBoardAxes; ++c) {
      if (m(a, c) == 0.0) continue;
      chip.channel(c, i, first, count, chip_axis);
      for (size_t k = 0; k < out.size(); ++k) out[k] += m(a, c) * chip_axis[k];
    }
  };
  b.block = [chip, mounting](int a, size_t first, size_t count, std::vector<double>& out) {
    thread_local std::vector<double> chip_axis;  // one chip axis at a time
    const auto n = static_cast<size_t>(chip.gyros);
    out.assign(count * n, 0.0);
    for (int c = 0; c < kBoardAxes; ++c) {
      if (std::all_of(mounting.begin(), mounting.end(), [&](const Mounting& m) { return m(a, c) == 0.0; })) continue;
      chip.block(c, first, count, chip_axis);
      for (size_t i = 0; i < n; ++i)
        if (const double m = mounting[i](a, c); m != 0.0)
          for (size_t j = 0; j < count; ++j) out[j * n + i] += m * chip_axis[j * n + i];
    }
  };
  return b;
}

/// One axis's array mean per sample (NaN where a reading is), computed from the rows as read.
class AxisMean final : public StepReader<double> {
 public:
  AxisMean(const StaticSamples& board, int axis) : board_(board), axis_(axis) {}
  [[nodiscard]] size_t size() const override { return board_.count; }
  void read(size_t first, std::span<double> out) const override {
    const auto n = static_cast<size_t>(board_.gyros);
    board_.block(axis_, first, out.size(), rows_);
    for (size_t k = 0; k < out.size(); ++k) {
      double s = 0.0;
      for (size_t i = 0; i < n; ++i) s += rows_[k * n + i];
      out[k] = s / static_cast<double>(n);
    }
  }

 private:
  const StaticSamples& board_;
  int axis_;
  mutable std::vector<double> rows_;
};

/// The samples in both lists of sorted, disjoint intervals [first, last).
std::vector<StaticSegment> intersection(const std::vector<StaticSegment>& a, const std::vector<StaticSegment>& b) {
  std::vector<StaticSegment> out;
  for (size_t i = 0, j = 0; i < a.size() && j < b.size();) {
    const size_t first = std::max(a[i].first, b[j].first), last = std::min(a[i].last, b[j].last);
    if (first < last) out.push_back({first, last, NAN});
    if (a[i].last < b[j].last) ++i;
    else ++j;
  }
  return out;
}

}  // namespace

std::vector<StaticSegment> rests_of_all_axes(const StaticSamples& board, double dt_s, const SegmentOptions& o) {
  std::vector<std::vector<StaticSegment>> rests(static_cast<size_t>(board.axes));
  std::vector<std::function<void()>> tasks;
  for (int a = 0; a < board.axes; ++a)
    tasks.emplace_back([&board, &rests, dt_s, &o, a] {
      // Segments that touch are one rest: the mean steps that split them are the bias wandering
      // (a pose cannot change without a turn, which fails the windows' sigma test).
      std::vector<StaticSegment>& axis = rests[static_cast<size_t>(a)];
      for (const StaticSegment& seg : find_static_segments(AxisMean(board, a), dt_s, o)) {
        if (!axis.empty() && axis.back().last == seg.first) axis.back().last = seg.last;
        else axis.push_back({seg.first, seg.last, NAN});
      }
    });
  detail::run_tasks(tasks, kAxisThreads);
  std::vector<StaticSegment> still{{0, board.count, NAN}};
  for (const std::vector<StaticSegment>& axis : rests) still = intersection(still, axis);
  return still;
}

namespace {

/// Where the board rests on every axis (rests_of_all_axes), as runs of at least min_length_s.
std::vector<StaticSegment> common_static_segments(const StaticSamples& board, double dt_s, const SegmentOptions& o) {
  std::vector<StaticSegment> still = rests_of_all_axes(board, dt_s, o);
  const auto min_samples = static_cast<size_t>(std::ceil(o.min_length_s / dt_s));
  std::erase_if(still, [&](const StaticSegment& s) { return s.last - s.first < min_samples; });
  return still;
}

/// Sets to NaN the values of samples first .. first + count - 1 (`stride` values each) that lie
/// in none of the segments (sorted, apart).
void mask_outside(const std::vector<StaticSegment>& segments, size_t first, size_t count, size_t stride, std::vector<double>& v) {
  auto seg = std::upper_bound(segments.begin(), segments.end(), first, [](size_t k, const StaticSegment& s) { return k < s.last; });
  for (size_t k = first; k < first + count; ++k) {
    while (seg != segments.end() && seg->last <= k) ++seg;
    if (seg == segments.end() || k < seg->first) std::fill_n(v.begin() + static_cast<std::ptrdiff_t>((k - first) * stride), stride, NAN);
  }
}

/// The samples outside the segments read as gaps (NaN).
StaticSamples within(const StaticSamples& board, const std::vector<StaticSegment>& segments) {
  StaticSamples m = board;
  m.channel = [board, segments](int a, int i, size_t first, size_t count, std::vector<double>& v) {
    board.channel(a, i, first, count, v);
    mask_outside(segments, first, count, 1, v);
  };
  m.block = [board, segments](int a, size_t first, size_t count, std::vector<double>& v) {
    board.block(a, first, count, v);
    mask_outside(segments, first, count, static_cast<size_t>(board.gyros), v);
  };
  return m;
}

/// One axis's model and uncertainty from its static samples.
struct AxisIdentification {
  ArrayModel model;
  IdentifiedModel::Uncertainty uncertainty;
  std::vector<ChannelNoise> channels;
};

/// Channel means, Allan readings and bias drift of one axis's gyros.
struct AxisDrift {
  std::vector<double> means, q, q_rel, floor_dps2, tau_b;
  std::vector<bool> bounded;
  std::vector<ChannelNoise> channels;
};

/// Mean of a channel's finite samples (0 when it has none), read in blocks.
double channel_mean(const StepReader<double>& channel) {
  const auto [sum, finite] = fold_steps(channel, std::pair<double, size_t>{0.0, 0}, [](std::pair<double, size_t> acc, size_t, double v) {
    return std::isfinite(v) ? std::pair<double, size_t>{acc.first + v, acc.second + 1} : acc;
  });
  return finite ? sum / static_cast<double>(finite) : 0.0;
}

AxisDrift axis_drift(const StaticSamples& still, int a, double dt_s, const DoubleTapes& tapes) {
  AxisDrift d;
  for (int i = 0; i < still.gyros; ++i) {
    const auto channel = copy_to_tape(ChannelSeries(still, a, i), tapes);
    d.means.push_back(channel_mean(*channel));
    ChannelNoise ch;
    ch.gyro = i;
    ch.axis = a;
    ch.curve = overlapping_adev(*channel, dt_s, TauGrid::kOctave, tapes);
    ch.readings = read_noise_terms(ch.curve);
    const BiasDrift drift = bias_drift(ch, dt_s);
    d.q.push_back(drift.q_dps2);
    d.q_rel.push_back(drift.rel_uncertainty);
    d.bounded.push_back(drift.upper_bound);
    d.floor_dps2.push_back(drift.floor_dps2);
    d.tau_b.push_back(drift.tau_b_s);
    d.channels.push_back(std::move(ch));
  }
  return d;
}

/// paper eq. (26)-(27) per axis: sigma and rho_white from first differences, the bias drift
/// from each channel's Allan deviation, rho_bias from the Allan covariances. still_axis: axis
/// a of the rests, sample-major, NaN outside them.
/// The coloured part from each gyro's fit, when any gyro of the axis has one: sigma_dps becomes
/// the white part, and a white gyro among coloured ones gets ar_sigma 0 (docs/allan.md,
/// "Coloured noise").
void add_coloured(const SampleNoise& noise, ArrayModel& m, IdentifiedModel::Uncertainty& u) {
  if (std::none_of(noise.coloured.begin(), noise.coloured.end(), [](const ColouredNoise& c) { return c.coloured; })) return;
  for (std::size_t i = 0; i < noise.coloured.size(); ++i) {
    const ColouredNoise& c = noise.coloured[i];
    m.ar_sigma_dps.push_back(c.coloured ? c.ar_sigma_dps : 0.0);
    m.ar_coeff.push_back(c.coloured ? c.ar_coeff : 0.0);
    u.ar_sigma_dps.push_back(c.coloured ? c.ar_sigma_1sigma_dps : 0.0);
    u.ar_coeff.push_back(c.coloured ? c.ar_coeff_1sigma : 0.0);
    if (!c.coloured) continue;
    m.sigma_dps[i] = c.white_sigma_dps;
    u.sigma_dps[i] = c.white_sigma_1sigma_dps;
  }
}

AxisIdentification identify_axis(const StaticSamples& still, int a, double dt_s, double q_rate_dps2, const DoubleTapes& tapes) {
  const int gyros = still.gyros;
  AxisIdentification out;
  ArrayModel& m = out.model;
  m.dt_s = dt_s;
  m.rate_ar_coeff = 1.0;
  m.q_rate_dps2 = q_rate_dps2;
  const WhiteNoiseStats white = white_noise_statistics(axis_rows(still, a), still.count, gyros);
  m.rho_white = gyros > 1 ? white.rho_mean : 0.0;
  AxisDrift d = axis_drift(still, a, dt_s, tapes);
  double grand = 0.0;
  for (double v : d.means) grand += v / static_cast<double>(gyros);
  for (size_t i = 0; i < static_cast<size_t>(gyros); ++i) {
    const double sigma = std::sqrt(white.covariance_dps2(static_cast<Eigen::Index>(i), static_cast<Eigen::Index>(i)));
    m.sigma_dps.push_back(sigma);
    m.q_bias_dps2.push_back(d.q[i]);
    m.p0_bias_dps2.push_back(std::max(std::pow(d.means[i] - grand, 2) + d.floor_dps2[i], 1e-8));
    out.uncertainty.sigma_dps.push_back(sigma / std::sqrt(2.0 * static_cast<double>(white.pairs)));
    out.uncertainty.q_bias_dps2.push_back(d.bounded[i] ? 0.0 : d.q_rel[i] * d.q[i]);
    out.uncertainty.q_bias_is_upper_bound.push_back(d.bounded[i]);
  }
  m.p0_rate_dps2 = 1.0 + grand * grand;
  const BiasCorrelation bc = gyros > 1 ? bias_correlation(still, a, white.covariance_dps2, d.tau_b, dt_s) : BiasCorrelation{};
  const double lo = gyros > 1 ? -1.0 / (gyros - 1) + 1e-3 : -1.0;
  m.rho_bias = bc.terms > 0 ? std::clamp(bc.sum / bc.terms, lo, 0.999) : 0.0;
  out.uncertainty.rho_white = (1.0 - m.rho_white * m.rho_white) / std::sqrt(static_cast<double>(white.pairs));
  out.uncertainty.rho_bias = (1.0 - m.rho_bias * m.rho_bias) / std::sqrt(bc.edf);
  out.channels = std::move(d.channels);
  return out;
}

/// The BLUE of one axis over the rests with the axis's identified weights, read as one channel.
ChannelNoise fused_channel(const StaticSamples& still, int a, const ArrayModel& m, double dt_s, const DoubleTapes& tapes) {
  constexpr size_t kTaken = 65536;  ///< steps of the BLUE moved to its tape at a time
  BlueBuilder blue(m);
  blue.reserve(kTaken);
  const std::unique_ptr<StepTape<double>> z = tapes(still.count);
  size_t written = 0;
  const auto take = [&] {
    const std::vector<double> steps = blue.take_steps();
    z->write(written, steps);
    written += steps.size();
  };
  detail::for_each_row(axis_rows(still, a), still.count, static_cast<size_t>(still.gyros), [&](std::span<const double> row) {
    blue.add(row);
    if (blue.steps() - written == kTaken) take();
  });
  take();
  ChannelNoise ch;
  ch.gyro = -1;
  ch.axis = a;
  ch.curve = overlapping_adev(*z, dt_s, TauGrid::kOctave, tapes);
  ch.readings = read_noise_terms(ch.curve);
  return ch;
}

/// The detected permutations composed with the given mounting, for the gyros they determine.
std::vector<Mounting> corrected_mounting(const std::vector<MountingCheck>& checks, std::vector<Mounting> mounting) {
  if (checks.empty()) return mounting;
  mounting.resize(checks.size(), Mounting::Identity());
  for (const MountingCheck& c : checks)
    if (c.determined) mounting[static_cast<size_t>(c.gyro)] = c.detected * mounting[static_cast<size_t>(c.gyro)];
  return mounting;
}

/// Each axis's hat, within-rest noise, model and fused channel, as tasks shared among the
/// cores: the model and the noise first, then the fused channel, which needs both. A one-axis
/// input serves every axis.
void identify_axes(const StaticSamples& board, const StaticSamples& still, double dt_s, const IdentifyOptions& o, IdentifiedModel& out) {
  const auto axes = static_cast<size_t>(board.axes);
  std::array<AxisIdentification, kBoardAxes> ids;
  std::vector<std::function<void()>> first, second;  // longest first, for an even share
  for (size_t a = 0; a < axes; ++a)
    first.emplace_back([&, a] { ids[a] = identify_axis(still, static_cast<int>(a), dt_s, o.q_rate_dps2, o.tapes); });
  for (size_t a = 0; a < axes; ++a)
    first.emplace_back([&, a] { out.hat[a] = detail::n_cornered_hat(axis_rows(board, static_cast<int>(a)), board.count, board.gyros); });
  for (size_t a = 0; a < axes; ++a)
    first.emplace_back([&, a] { out.sample_noise[a] = sample_noise(board, out.segments, static_cast<int>(a), dt_s, o.tapes); });
  detail::run_tasks(first, kAxisThreads);
  for (size_t a = 0; a < axes; ++a)
    second.emplace_back([&, a] {
      add_coloured(out.sample_noise[a], ids[a].model, ids[a].uncertainty);
      out.fused[a] = fused_channel(still, static_cast<int>(a), ids[a].model, dt_s, o.tapes);
    });
  detail::run_tasks(second, kAxisThreads);
  for (size_t a = 0; a < static_cast<size_t>(kBoardAxes); ++a) {
    const size_t source = std::min(a, axes - 1);
    if (source == a) {
      for (auto& ch : ids[a].channels) out.channels.push_back(std::move(ch));
      out.model.axis[a] = std::move(ids[a].model);
      out.uncertainty[a] = std::move(ids[a].uncertainty);
    } else {
      out.model.axis[a] = out.model.axis[source];
      out.uncertainty[a] = out.uncertainty[source];
      out.sample_noise[a] = out.sample_noise[source];
      out.fused[a] = out.fused[source];
    }
  }
}

}  // namespace

IdentifiedModel identify_model(const StaticSamples& chip, double dt_s, const IdentifyOptions& o) {
  check_identifiable(chip, dt_s);
  if (!o.mounting.empty() && static_cast<int>(o.mounting.size()) != chip.gyros)
    throw_bad_input("identify: the mounting lists " + std::to_string(o.mounting.size()) + " gyros, the capture has " + std::to_string(chip.gyros));
  IdentifiedModel out;
  out.mounting_checks = check_mounting(in_board_frame(chip, o.mounting));
  std::vector<Mounting> mounting = o.mounting;
  if (o.detect_mounting && !out.mounting_checks.empty()) mounting = corrected_mounting(out.mounting_checks, mounting);
  const StaticSamples board = in_board_frame(chip, mounting);
  // The segments come from the corrected frame in any case: a flipped chip would hide the
  // turns from its axis's array mean.
  out.segments = common_static_segments(in_board_frame(chip, corrected_mounting(out.mounting_checks, o.mounting)), dt_s, o.segments);
  for (const StaticSegment& s : out.segments) out.static_s += static_cast<double>(s.last - s.first) * dt_s;
  if (out.segments.empty()) {
    std::ostringstream e;
    e << "identify: the board never rests for " << o.segments.min_length_s
      << " s on end; the white noise needs static segments of at least that length, 1000 samples in all";
    throw_bad_input(e.str());
  }
  const StaticSamples still = within(board, out.segments);
  identify_axes(board, still, dt_s, o, out);
  if (std::any_of(mounting.begin(), mounting.end(), [](const Mounting& m) { return m != Mounting::Identity(); })) out.model.mounting = mounting;
  if (const std::string err = validate(out.model); !err.empty()) throw_bad_input("identify: " + err);
  return out;
}

IdentifiedModel identify_model(const std::vector<std::vector<double>>& axes, int n, double dt_s, const IdentifyOptions& o) {
  if (n < 1 || n > kMaxGyros) throw_bad_input("identify: gyro count must be 1..16");
  const size_t nn = static_cast<size_t>(n);
  StaticSamples samples;
  samples.axes = static_cast<int>(axes.size());
  samples.gyros = n;
  samples.count = axes.empty() ? 0 : axes.front().size() / nn;
  samples.channel = [&axes, nn](int a, int i, size_t first, size_t count, std::vector<double>& c) {
    gather_channel(axes[static_cast<size_t>(a)], nn, static_cast<size_t>(i), first, count, c);
  };
  samples.block = [&axes, nn](int a, size_t first, size_t count, std::vector<double>& out) {
    const auto from = axes[static_cast<size_t>(a)].begin() + static_cast<std::ptrdiff_t>(first * nn);
    out.assign(from, from + static_cast<std::ptrdiff_t>(count * nn));
  };
  return identify_model(samples, dt_s, o);
}

}  // namespace gyrofuse::core
