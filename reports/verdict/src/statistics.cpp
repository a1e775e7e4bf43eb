#include "gyrofuse/reports/statistics.hpp"

#include <algorithm>
#include <limits>

#include "gyrofuse/base/error.hpp"

namespace gyrofuse::reports {

namespace {
constexpr double kNan = std::numeric_limits<double>::quiet_NaN();
}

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

std::size_t ErrorReference::static_slots() const {
  return static_cast<std::size_t>(std::count(cls.begin(), cls.end(), kStatic));
}

void classify_slots(ErrorReference& ref, std::size_t slots, std::size_t settle_slots) {
  ref.cls.assign(slots, kUnused);
  std::size_t constant_since = 0;
  for (std::size_t k = 0; k < slots; ++k) {
    if (k > 0 && !(ref.at(k) == ref.at(k - 1))) constant_since = k;
    if (k < settle_slots || !std::isfinite(ref.at(k))) continue;
    const bool settled = !ref.varies() || k - constant_since >= settle_slots;
    ref.cls[k] = settled ? kStatic : ref.from_segments ? kUnused : kDynamic;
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

ErrorStats error_stats(std::vector<double> series, const ErrorReference& ref, double dt_s, Deviations deviations) {
  ErrorStats st;
  double sum = 0.0;
  long long n = 0;
  for (std::size_t k = 0; k < series.size(); ++k) {
    const double r = ref.at(k);
    if (ref.cls[k] == kStatic && std::isfinite(series[k]) && std::isfinite(r)) {
      series[k] -= r;
      sum += series[k];
      ++n;
    } else {
      series[k] = kNan;
    }
  }
  if (n < 3) return st;
  st.bias_dps = sum / static_cast<double>(n);
  double var = 0.0;
  for (double e : series)
    if (std::isfinite(e)) var += (e - st.bias_dps) * (e - st.bias_dps);
  st.sigma_dps = std::sqrt(var / static_cast<double>(n - 1));
  if (deviations == Deviations::kNone) return st;
  // Trim leading and trailing NaN so the Allan grid covers the measured span.
  std::size_t first = 0, last = series.size();
  while (first < last && std::isnan(series[first])) ++first;
  while (last > first && std::isnan(series[last - 1])) --last;
  const auto measured = std::span<const double>(series).subspan(first, last - first);
  st.curve = core::overlapping_adev(measured, dt_s);
  st.noise = core::read_noise_terms(st.curve);
  if (deviations == Deviations::kAllanAndHadamard && measured.size() >= 4) st.hadamard = core::overlapping_hdev(measured, dt_s);
  return st;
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

}  // namespace gyrofuse::reports
