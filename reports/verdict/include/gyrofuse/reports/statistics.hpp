#pragma once
// Error statistics of the report: what each slot's error is measured against, RMS sums over the
// static and dynamic slots, bias / 1-sigma / Allan terms of a static error, and the min/max
// envelope that keeps a day of samples plottable (docs/reports.md, "How errors are measured").
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <initializer_list>
#include <span>
#include <vector>

#include "gyrofuse/core/allan.hpp"

namespace gyrofuse::reports {

/// Class of a slot for the error statistics.
enum SlotClass : std::uint8_t { kUnused = 0, kStatic = 1, kDynamic = 2 };

/// A rate that is constant on runs of slots [first, last), NaN between and after them, held
/// as its runs: a day of static segments costs a few kB where a value per slot costs 69 MB.
/// at() is O(1) from an index of the run at every 4096th slot.
class PiecewiseRate {
 public:
  struct Run {
    std::size_t first = 0, last = 0;
    double rate_dps = 0.0;
  };
  PiecewiseRate() = default;
  /// Runs in increasing order, not overlapping, within `slots`.
  PiecewiseRate(std::size_t slots, std::span<const Run> runs);
  [[nodiscard]] bool empty() const { return starts_.empty(); }
  [[nodiscard]] double at(std::size_t k) const {
    std::size_t j = index_[k >> kIndexShift];
    while (j + 1 < starts_.size() && starts_[j + 1] <= k) ++j;
    return rates_[j];
  }
  /// at() of slots first .. first + out.size() - 1, a piece at a time.
  void read(std::size_t first, std::span<double> out) const;

 private:
  static constexpr int kIndexShift = 12;
  std::vector<std::size_t> starts_;  ///< pieces, the NaN ones between the runs included
  std::vector<double> rates_;
  std::vector<std::size_t> index_;   ///< the piece holding slot i << kIndexShift
};

/// The class of every slot held as its runs: a day of 100 Hz slots costs a few kB where a byte
/// per slot costs 8.6 MB an axis. Written in slot order; read in O(1) from an index of the run
/// at every 4096th slot.
class SlotClasses {
 public:
  SlotClasses() = default;
  SlotClasses(std::initializer_list<std::uint8_t> classes) : SlotClasses(std::span<const std::uint8_t>(classes.begin(), classes.size())) {}
  explicit SlotClasses(std::span<const std::uint8_t> classes) {
    for (std::uint8_t c : classes) push_back(c);
  }
  void push_back(std::uint8_t c);
  [[nodiscard]] std::size_t size() const { return size_; }
  [[nodiscard]] std::uint8_t operator[](std::size_t k) const {
    std::size_t j = index_[k >> kIndexShift];
    while (j + 1 < starts_.size() && starts_[j + 1] <= k) ++j;
    return classes_[j];
  }
  /// Slots of class c.
  [[nodiscard]] std::size_t count(std::uint8_t c) const;
  /// operator[] of slots first .. first + out.size() - 1, a run at a time.
  void read(std::size_t first, std::span<std::uint8_t> out) const;

 private:
  static constexpr int kIndexShift = 12;
  std::vector<std::size_t> starts_;     ///< first slot of each run
  std::vector<std::uint8_t> classes_;   ///< each run's class
  std::vector<std::size_t> index_;      ///< the run holding slot i << kIndexShift
  std::size_t size_ = 0;
};

/// What one axis's errors are measured against: the truth, or the constant rate of a static
/// test; and which slots count as static or dynamic.
struct ErrorReference {
  std::vector<double> truth_dps;  ///< per slot, NaN where absent; empty: segments or the constant
  double constant_dps = 0.0;
  SlotClasses cls;
  /// Each static segment's own rate and NaN between them (no truth in motion): the slots
  /// between are unused, never dynamic.
  bool from_segments = false;
  PiecewiseRate segment_dps;
  std::size_t segments = 0;  ///< with from_segments
  [[nodiscard]] double at(std::size_t k) const {
    if (!truth_dps.empty()) return truth_dps[k];
    return segment_dps.empty() ? constant_dps : segment_dps.at(k);
  }
  /// at() and cls[] of slots first .. first + count - 1, into the vectors (resized): what a
  /// pass over a block of slots reads, without a lookup per slot.
  void read(std::size_t first, std::size_t count, std::vector<double>& rates_dps, std::vector<std::uint8_t>& classes) const;
  /// Whether the reference changes from slot to slot (a truth or segments), not a constant.
  [[nodiscard]] bool varies() const { return !truth_dps.empty() || !segment_dps.empty(); }
  [[nodiscard]] std::size_t static_slots() const;
};

/// Classifies every slot of a reference: the first `settle_slots` are unused (the filters
/// settle); after that a slot is static when the truth has not changed for `settle_slots`
/// (a filter's lag after a move counts as dynamic error, except between static segments,
/// which are unused), and every slot of a constant reference is static. Slots whose
/// reference is not finite are unused.
void classify_slots(ErrorReference& ref, std::size_t slots, std::size_t settle_slots);

/// Sums of squared errors over the static and the dynamic slots of one series.
struct RmsSums {
  double ss[3] = {0.0, 0.0, 0.0};
  long long count[3] = {0, 0, 0};
  void add(double value_dps, const ErrorReference& ref, std::size_t k) {
    const std::uint8_t c = ref.cls[k];
    const double r = ref.at(k);
    if (c == kUnused || !std::isfinite(value_dps) || !std::isfinite(r)) return;
    ss[c] += (value_dps - r) * (value_dps - r);
    ++count[c];
  }
  /// add() of values_dps[j * stride] at the slots of a block that ErrorReference::read gave.
  void add(const double* values_dps, std::size_t stride, std::span<const double> ref_dps, std::span<const std::uint8_t> classes) {
    for (std::size_t j = 0; j < classes.size(); ++j) {
      const double v = values_dps[j * stride], r = ref_dps[j];
      if (classes[j] == kUnused || !std::isfinite(v) || !std::isfinite(r)) continue;
      ss[classes[j]] += (v - r) * (v - r);
      ++count[classes[j]];
    }
  }
  /// RMS error in deg/s over the slots of class c; NaN when there were none.
  [[nodiscard]] double rms(SlotClass c) const;
};

/// sqrt of the mean square of the finite per-series RMS values (axes, or gyros and axes); NaN
/// when none is finite.
[[nodiscard]] double pooled_rms(std::span<const RmsSums> sums, SlotClass c);

/// Statistics of one series' static error.
struct ErrorStats {
  double bias_dps = NAN, sigma_dps = NAN;
  core::NoiseReadings noise;
  core::AllanCurve curve;
  core::DeviationCurve hadamard;  ///< with Deviations::kAllanAndHadamard only
};

enum class Deviations { kNone, kAllan, kAllanAndHadamard };

/// Bias, 1-sigma (n - 1 in the denominator) and the deviations asked for of a series' error
/// over the static slots of `ref`, with tau0 = dt_s. The series is read once, in blocks, and its
/// errors go to a tape from `error_tapes`, which the statistics read four times (six with the
/// Hadamard deviation); the deviations' integral goes to `tapes`, so a week's series costs no
/// memory when both are on disk. Fewer than 3 static samples give NaN statistics and no curve.
[[nodiscard]] ErrorStats error_stats(const core::StepReader<double>& series_dps, const ErrorReference& ref, double dt_s,
                                     Deviations deviations, const core::DoubleTapes& tapes, const core::DoubleTapes& error_tapes);
/// The same of a series in memory.
[[nodiscard]] ErrorStats error_stats(std::span<const double> series_dps, const ErrorReference& ref, double dt_s,
                                     Deviations deviations = Deviations::kAllan);

/// Whether the Hadamard deviation leaves the ADEV's interval at some tau (a rate ramp, such as a
/// thermal bias drift, lifts the ADEV but cancels in the HDEV).
[[nodiscard]] bool hadamard_differs(const ErrorStats& stats);

/// Median of the finite values; NaN when there are none.
[[nodiscard]] double median_finite(std::vector<double> values);

/// Traces for the time-series figure, reduced to the minimum and the maximum of each of at most
/// kBuckets buckets (2 points each), so that a day of 100 Hz data costs kilobytes and the
/// renderer's per-column min/max envelope is unchanged. Series of at most 2 kBuckets samples
/// pass through as they are. A bucket with no finite value gives NaN, NaN.
class Envelope {
 public:
  static constexpr std::size_t kBuckets = 4096;
  explicit Envelope(std::size_t slots) : bucket_(bucket_size(slots)) {}
  void add(double v);
  [[nodiscard]] std::vector<double> finish();
  /// The times that go with finish(): each bucket's start and middle, in s.
  [[nodiscard]] static std::vector<double> times(std::size_t slots, double t0_s, double dt_s);
  static std::size_t bucket_size(std::size_t slots) { return slots <= 2 * kBuckets ? 1 : (slots + kBuckets - 1) / kBuckets; }

 private:
  void flush();
  std::size_t bucket_;
  std::size_t filled_ = 0;
  double lo_ = INFINITY, hi_ = -INFINITY;
  std::vector<double> out_;
};

/// Envelope of points with their own times (irregular, or with holes), such as the board's 1 s
/// outputs: each bucket of consecutive points keeps its minimum and its maximum at their own
/// times, in time order; at most `points` are added.
class TimedEnvelope {
 public:
  explicit TimedEnvelope(std::size_t points) : bucket_(Envelope::bucket_size(points)) {}
  void add(double t_s, double v);
  struct Trace {
    std::vector<double> t_s, v;
  };
  [[nodiscard]] Trace finish();

 private:
  void flush();
  std::size_t bucket_;
  std::size_t filled_ = 0;
  double t_lo_ = NAN, lo_ = INFINITY, t_hi_ = NAN, hi_ = -INFINITY;
  Trace out_;
};

}  // namespace gyrofuse::reports
