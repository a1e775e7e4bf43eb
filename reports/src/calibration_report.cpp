// The report's calibration section: the rate transfer test (IEEE Std 952-1997 Annex B) on the
// capture's truth, or the calibration the model carries (docs/calibration.md).
#include <fmt/format.h>

#include <cmath>

#include "analysis.hpp"
#include "gyrofuse/base/error.hpp"

namespace gyrofuse::reports::detail {

namespace {

/// Beyond this many sample values the fit's copy of the capture is not made (3 axes, 6 gyros:
/// 37 h at 100 Hz, 512 MiB).
constexpr std::size_t kMaxFitValues = std::size_t{1} << 26;

/// The truth both rests and moves (a rate table's programme, not a static test or a manoeuvre
/// that never stops): otherwise the fit is not tried.
bool truth_rests_and_moves(std::span<const ErrorReference> refs, std::size_t slots, const core::RateTableOptions& o) {
  bool rests = false, moves = false;
  for (std::size_t k = 0; k < slots && !(rests && moves); ++k) {
    double largest = 0.0;
    for (const ErrorReference& r : refs) largest = std::max(largest, std::abs(r.at(k)));
    if (!std::isfinite(largest)) continue;
    rests = rests || largest <= o.rest_threshold_dps;
    moves = moves || largest > o.min_excitation_dps;
  }
  return rests && moves;
}

/// The chips' own outputs, as recorded (no mounting, no thermal compensation), and the
/// reference over the slots that hold both, in the calibrate_rate_table layout; the figures are
/// those `calibrate` gives. A gap's slots are left out.
core::ArrayCalibration fit_truth(const pipeline::SampleGrid& g, const core::BoardModel& model, std::span<const ErrorReference> refs) {
  const std::size_t n = static_cast<std::size_t>(g.gyros());
  std::vector<double> samples(g.samples() * 3 * n), reference;
  reference.reserve(g.samples() * 3);
  std::size_t rows = 0;
  const std::vector<core::Mounting> as_recorded;
  for (std::size_t k = 0; k < g.slots(); ++k) {
    if (!g.present(k) || !std::isfinite(refs[0].at(k) + refs[1].at(k) + refs[2].at(k))) continue;
    for (int a = 0; a < 3; ++a) g.read_in({as_recorded}, k, a, &samples[(rows * 3 + static_cast<std::size_t>(a)) * n]);
    for (const ErrorReference& r : refs) reference.push_back(r.at(k));
    ++rows;
  }
  samples.resize(rows * 3 * n);
  return core::calibrate_rate_table(samples, g.gyros(), g.dt_s(), reference, model.mounting);
}

/// Sums of each gyro's reading less the mean of the others, per gyro and board axis, over the
/// slots in motion, for the RMS about their mean.
class Disagreement {
 public:
  explicit Disagreement(std::size_t gyros) : sum_(3 * gyros, 0.0), ss_(3 * gyros, 0.0), n_(gyros) {}
  void add(const std::vector<double>& board) {  ///< [a * N + i]
    for (std::size_t a = 0; a < 3; ++a) {
      double total = 0.0;
      for (std::size_t i = 0; i < n_; ++i) total += board[a * n_ + i];
      for (std::size_t i = 0; i < n_; ++i) {
        const double d = board[a * n_ + i] - (total - board[a * n_ + i]) / static_cast<double>(n_ - 1);
        sum_[a * n_ + i] += d;
        ss_[a * n_ + i] += d * d;
      }
    }
    ++count_;
  }
  [[nodiscard]] double rms() const {
    if (count_ == 0) return NAN;
    double v = 0.0;
    const double c = static_cast<double>(count_);
    for (std::size_t j = 0; j < ss_.size(); ++j) v += ss_[j] / c - (sum_[j] / c) * (sum_[j] / c);
    return std::sqrt(std::max(0.0, v / static_cast<double>(ss_.size())));
  }

 private:
  std::vector<double> sum_, ss_;
  std::size_t n_, count_ = 0;
};

/// The disagreement in motion through the nominal and through the model's mounting, and at rest.
void add_disagreement(const pipeline::SampleGrid& g, const core::BoardModel& model, CalibrationSection& s) {
  const std::size_t n = static_cast<std::size_t>(g.gyros());
  if (n < 2 || g.axes() != 3 || model.mounting.size() != n) return;
  std::vector<core::Mounting> nominal;
  for (const core::Mounting& m : model.mounting) nominal.push_back(core::nearest_signed_permutation(m.transpose()).value_or(m));
  Disagreement before(n), after(n), at_rest(n);
  std::vector<double> x_nominal(3 * n), x_model(3 * n);
  for (std::size_t k = 0; k < g.slots(); ++k) {
    if (!g.present(k)) continue;
    for (int a = 0; a < 3; ++a) {
      g.read_in({nominal}, k, a, &x_nominal[static_cast<std::size_t>(a) * n]);
      g.read_in({model.mounting}, k, a, &x_model[static_cast<std::size_t>(a) * n]);
    }
    double mean_sq = 0.0;
    for (std::size_t a = 0; a < 3; ++a) {
      double mean = 0.0;
      for (std::size_t i = 0; i < n; ++i) mean += x_nominal[a * n + i] / static_cast<double>(n);
      mean_sq += mean * mean;
    }
    if (mean_sq <= 1.0) {  // the array at rest or nearly: 1 deg/s
      at_rest.add(x_model);
      continue;
    }
    before.add(x_nominal);
    after.add(x_model);
  }
  s.disagreement_nominal_dps = before.rms();
  s.disagreement_calibrated_dps = after.rms();
  s.disagreement_at_rest_dps = at_rest.rms();
}

}  // namespace

std::optional<CalibrationSection> calibration_section(const ReportRequest& rq, const core::BoardModel& model,
                                                      std::span<const ErrorReference> refs) {
  const pipeline::SampleGrid& g = rq.samples;
  CalibrationSection s;
  const bool fit_tried = rq.truth && g.axes() == 3 && refs.size() == 3 && truth_rests_and_moves(refs, g.slots(), {});
  if (fit_tried && g.samples() * 3 * static_cast<std::size_t>(g.gyros()) > kMaxFitValues) {
    s.note = fmt::format("the truth rests and moves, but {} samples are beyond the fit's {} values", g.samples(), kMaxFitValues);
  } else if (fit_tried) {
    try {
      s.fit = fit_truth(g, model, refs);
      s.source = "the rate transfer test on " + rq.truth_source;
      add_disagreement(g, model, s);
      return s;
    } catch (const Error& e) {
      s.note = fmt::format("the rate transfer fit to {} failed: {}", rq.truth_source, e.what());
    }
  }
  if (rq.model_calibration) {
    if (rq.model_calibration->gyro.size() != static_cast<std::size_t>(g.gyros()))
      throw_bad_input(fmt::format("{}: its calibration describes {} gyros, {} has {}", rq.model_source, rq.model_calibration->gyro.size(),
                                  rq.input.string(), g.gyros()));
    s.fit = *rq.model_calibration;
    s.source = "the calibration of " + rq.model_source;
  }
  if (!s.has_fit() && s.note.empty()) return std::nullopt;
  if (s.has_fit()) add_disagreement(g, model, s);
  return s;
}

}  // namespace gyrofuse::reports::detail
