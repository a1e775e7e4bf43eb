#include "gyrofuse/reports/statistics.hpp"

#include <algorithm>
#include <limits>

#include "gyrofuse/base/error.hpp"

namespace gyrofuse::reports {

namespace {

constexpr double kNan = std::numeric_limits<double>::quiet_NaN();

/// fn(begin, end, j) over the runs j (slots starts[j] .. starts[j + 1], the last one to the end)
/// that overlap [first, first + count), clipped to it; index[i] is the run holding slot
/// i << shift.
template <typename Fn>
void for_each_run(const std::vector<std::size_t>& starts, const std::vector<std::size_t>& index, int shift, std::size_t first,
                  std::size_t count, Fn fn) {
  if (count == 0) return;
  std::size_t j = index[first >> shift];
  while (j + 1 < starts.size() && starts[j + 1] <= first) ++j;
  for (std::size_t at = first, end = first + count; at < end; ++j) {
    const std::size_t stop = j + 1 < starts.size() ? std::min(end, starts[j + 1]) : end;
    fn(at, stop, j);
    at = stop;
  }
}

}  // namespace

PiecewiseRate::PiecewiseRate(std::size_t slots, std::span<const Run> runs) {
  std::size_t end = 0;
  const auto piece = [&](std::size_t first, double rate) {
    starts_.push_back(first);
    rates_.push_back(rate);
  };
  piece(0, kNan);
  for (const Run& r : runs) {
    if (r.first < end || r.last < r.first || r.last > slots) throw_bad_input("piecewise rate: runs out of order or beyond the slots");
    if (r.first == r.last) continue;
    if (starts_.back() == r.first) rates_.back() = r.rate_dps;
    else piece(r.first, r.rate_dps);
    piece(r.last, kNan);
    end = r.last;
  }
  index_.resize((slots >> kIndexShift) + 1);
  std::size_t j = 0;
  for (std::size_t b = 0; b < index_.size(); ++b) {
    while (j + 1 < starts_.size() && starts_[j + 1] <= b << kIndexShift) ++j;
    index_[b] = j;
  }
}

void PiecewiseRate::read(std::size_t first, std::span<double> out) const {
  for_each_run(starts_, index_, kIndexShift, first, out.size(), [&](std::size_t begin, std::size_t end, std::size_t j) {
    std::fill(out.begin() + static_cast<std::ptrdiff_t>(begin - first), out.begin() + static_cast<std::ptrdiff_t>(end - first), rates_[j]);
  });
}

void SlotClasses::read(std::size_t first, std::span<std::uint8_t> out) const {
  for_each_run(starts_, index_, kIndexShift, first, out.size(), [&](std::size_t begin, std::size_t end, std::size_t j) {
    std::fill(out.begin() + static_cast<std::ptrdiff_t>(begin - first), out.begin() + static_cast<std::ptrdiff_t>(end - first), classes_[j]);
  });
}

void SlotClasses::push_back(std::uint8_t c) {
  if (classes_.empty() || classes_.back() != c) {
    starts_.push_back(size_);
    classes_.push_back(c);
  }
  if (size_ % (std::size_t{1} << kIndexShift) == 0) index_.push_back(starts_.size() - 1);
  ++size_;
}

std::size_t SlotClasses::count(std::uint8_t c) const {
  std::size_t n = 0;
  for (std::size_t j = 0; j < starts_.size(); ++j)
    if (classes_[j] == c) n += (j + 1 < starts_.size() ? starts_[j + 1] : size_) - starts_[j];
  return n;
}

std::size_t ErrorReference::static_slots() const { return cls.count(kStatic); }

void ErrorReference::read(std::size_t first, std::size_t count, std::vector<double>& rates_dps, std::vector<std::uint8_t>& classes) const {
  rates_dps.resize(count);
  classes.resize(count);
  if (!truth_dps.empty()) std::copy_n(truth_dps.begin() + static_cast<std::ptrdiff_t>(first), count, rates_dps.begin());
  else if (!segment_dps.empty()) segment_dps.read(first, rates_dps);
  else std::fill(rates_dps.begin(), rates_dps.end(), constant_dps);
  cls.read(first, classes);
}

void classify_slots(ErrorReference& ref, std::size_t slots, std::size_t settle_slots) {
  ref.cls = SlotClasses();
  std::size_t constant_since = 0;
  for (std::size_t k = 0; k < slots; ++k) {
    if (k > 0 && !(ref.at(k) == ref.at(k - 1))) constant_since = k;
    if (k < settle_slots || !std::isfinite(ref.at(k))) {
      ref.cls.push_back(kUnused);
      continue;
    }
    const bool settled = !ref.varies() || k - constant_since >= settle_slots;
    ref.cls.push_back(settled ? kStatic : ref.from_segments ? kUnused : kDynamic);
  }
}

double RmsSums::rms(SlotClass c) const {
  return count[c] ? std::sqrt(ss[c] / static_cast<double>(count[c])) : kNan;
}

double pooled_rms(std::span<const RmsSums> sums, SlotClass c) {
  double s = 0.0;
  int used = 0;
  for (const RmsSums& r : sums)
    if (const double v = r.rms(c); std::isfinite(v)) {
      s += v * v;
      ++used;
    }
  return used ? std::sqrt(s / used) : kNan;
}

namespace {

/// A series' error against its reference: the series minus the reference on the static
/// slots, NaN elsewhere.
class StaticErrors final : public core::StepReader<double> {
 public:
  StaticErrors(const core::StepReader<double>& series, const ErrorReference& ref) : series_(series), ref_(ref) {}
  [[nodiscard]] std::size_t size() const override { return series_.size(); }
  void read(std::size_t first, std::span<double> out) const override {
    series_.read(first, out);
    ref_.read(first, out.size(), ref_dps_, classes_);
    for (std::size_t j = 0; j < out.size(); ++j) {
      const double r = ref_dps_[j];
      out[j] = classes_[j] == kStatic && std::isfinite(out[j]) && std::isfinite(r) ? out[j] - r : kNan;
    }
  }

 private:
  const core::StepReader<double>& series_;
  const ErrorReference& ref_;
  mutable std::vector<double> ref_dps_;  // the reference's block: a reader is read by one thread
  mutable std::vector<std::uint8_t> classes_;
};

/// The sum and count of a series' finite errors, and the span [first, last) they lie in.
struct FiniteErrors {
  double sum_dps = 0.0;
  long long count = 0;
  std::size_t first = 0, last = 0;
};

FiniteErrors finite_errors(const core::StepReader<double>& errors) {
  return core::fold_steps(errors, FiniteErrors{0.0, 0, errors.size(), 0}, [](FiniteErrors f, std::size_t k, double e) {
    if (std::isfinite(e)) f = {f.sum_dps + e, f.count + 1, std::min(f.first, k), k + 1};
    return f;
  });
}

/// Sum of (e - mean)^2 over the finite errors e.
double squares_about(const core::StepReader<double>& errors, double mean_dps) {
  return core::fold_steps(errors, 0.0, [mean_dps](double sum, std::size_t, double e) {
    return std::isfinite(e) ? sum + (e - mean_dps) * (e - mean_dps) : sum;
  });
}

}  // namespace

ErrorStats error_stats(const core::StepReader<double>& series, const ErrorReference& ref, double dt_s, Deviations deviations,
                       const core::DoubleTapes& tapes, const core::DoubleTapes& error_tapes) {
  ErrorStats st;
  // Evaluated once: the passes below and the deviations' read the errors four to six times.
  const std::unique_ptr<core::StepTape<double>> tape = core::copy_to_tape<double>(StaticErrors(series, ref), error_tapes);
  const core::StepReader<double>& errors = *tape;
  const FiniteErrors finite = finite_errors(errors);
  const long long n = finite.count;
  if (n < 3) return st;
  st.bias_dps = finite.sum_dps / static_cast<double>(n);
  st.sigma_dps = std::sqrt(squares_about(errors, st.bias_dps) / static_cast<double>(n - 1));
  const std::size_t first = finite.first, last = finite.last;
  if (deviations == Deviations::kNone) return st;
  const core::StepRange<double> measured(errors, first, last - first);
  st.curve = core::overlapping_adev(measured, dt_s, core::TauGrid::kOctave, tapes);
  st.noise = core::read_noise_terms(st.curve);
  if (deviations == Deviations::kAllanAndHadamard && measured.size() >= 4)
    st.hadamard = core::overlapping_hdev(measured, dt_s, core::TauGrid::kOctave, tapes);
  return st;
}

ErrorStats error_stats(std::span<const double> series, const ErrorReference& ref, double dt_s, Deviations deviations) {
  return error_stats(core::SpanReader<double>(series), ref, dt_s, deviations, core::memory_double_tape, core::memory_double_tape);
}

bool hadamard_differs(const ErrorStats& st) {
  const auto& h = st.hadamard;
  for (std::size_t i = 0; i < h.tau_s.size() && i < st.curve.points.size(); ++i) {
    const core::AllanPoint& p = st.curve.points[i];
    if (p.tau_s == h.tau_s[i] && (h.dev[i] < p.ci_lo || h.dev[i] > p.ci_hi)) return true;
  }
  return false;
}

double median_finite(std::vector<double> v) {
  v.erase(std::remove_if(v.begin(), v.end(), [](double x) { return !std::isfinite(x); }), v.end());
  if (v.empty()) return kNan;
  std::sort(v.begin(), v.end());
  return v.size() % 2 ? v[v.size() / 2] : 0.5 * (v[v.size() / 2 - 1] + v[v.size() / 2]);
}

void Envelope::add(double v) {
  if (bucket_ == 1) {
    out_.push_back(v);
    return;
  }
  if (std::isfinite(v)) {
    lo_ = std::min(lo_, v);
    hi_ = std::max(hi_, v);
  }
  if (++filled_ == bucket_) flush();
}

std::vector<double> Envelope::finish() {
  if (filled_ > 0) flush();
  return std::move(out_);
}

std::vector<double> Envelope::times(std::size_t slots, double t0_s, double dt_s) {
  const std::size_t bucket = bucket_size(slots);
  std::vector<double> t;
  for (std::size_t k = 0; k < slots; k += bucket) {
    t.push_back(t0_s + static_cast<double>(k) * dt_s);
    if (bucket > 1)
      t.push_back(t0_s + (static_cast<double>(k) + 0.5 * static_cast<double>(std::min(bucket, slots - k))) * dt_s);
  }
  return t;
}

void Envelope::flush() {
  const bool any = lo_ <= hi_;
  out_.push_back(any ? lo_ : kNan);
  out_.push_back(any ? hi_ : kNan);
  lo_ = INFINITY;
  hi_ = -INFINITY;
  filled_ = 0;
}

void TimedEnvelope::add(double t_s, double v) {
  if (bucket_ == 1) {
    out_.t_s.push_back(t_s);
    out_.v.push_back(v);
    return;
  }
  if (std::isfinite(v) && v < lo_) lo_ = v, t_lo_ = t_s;
  if (std::isfinite(v) && v > hi_) hi_ = v, t_hi_ = t_s;
  if (++filled_ == bucket_) flush();
}

TimedEnvelope::Trace TimedEnvelope::finish() {
  if (filled_ > 0) flush();
  return std::move(out_);
}

void TimedEnvelope::flush() {
  if (lo_ <= hi_) {
    const bool lo_first = t_lo_ <= t_hi_;
    out_.t_s.push_back(lo_first ? t_lo_ : t_hi_);
    out_.v.push_back(lo_first ? lo_ : hi_);
    out_.t_s.push_back(lo_first ? t_hi_ : t_lo_);
    out_.v.push_back(lo_first ? hi_ : lo_);
  }
  lo_ = INFINITY;
  hi_ = -INFINITY;
  filled_ = 0;
}

}  // namespace gyrofuse::reports
