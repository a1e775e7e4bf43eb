#include "gyrofuse/reports/report.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <fstream>
#include <limits>
#include <map>
#include <mutex>
#include <thread>

#include "gyrofuse/core/allan.hpp"
#include "gyrofuse/core/fusion.hpp"
#include "gyrofuse/core/identify.hpp"
#include "gyrofuse/render/figures.hpp"
#include "gyrofuse/render/renderer.hpp"
#include "gyrofuse/reports/html.hpp"
#include "gyrofuse/serialio/error.hpp"

namespace gyrofuse::reports {

namespace {

using nlohmann::json;
constexpr double kNan = std::numeric_limits<double>::quiet_NaN();
constexpr const char* kAxisNames[3] = {"x", "y", "z"};

struct Variant {
  core::Method method;
  bool steady;
  std::string name;
  std::string complexity;  ///< multiply-adds per step for N gyros, n = N + 1 states
  /// Its outputs go into Table 2, so the report keeps them for the Allan deviation.
  [[nodiscard]] bool keeps_series() const { return !steady && method != core::Method::kKfBatch; }
};

const Variant kVariants[] = {
    {core::Method::kMean, false, "mean", "O(N)"},
    {core::Method::kBlue, false, "blue", "O(N)"},
    {core::Method::kKfSequential, false, "kf-sequential", "O(N n^2), scalar updates, no matrix inverse"},
    {core::Method::kKfBatch, false, "kf-batch", "O(n^3), LDLT of the N x N innovation covariance"},
    {core::Method::kKfDynamic, false, "kf-dynamic", "O(N^3), N-1 scalar difference updates"},
    {core::Method::kKfSequential, true, "kf-sequential steady", "(N+1) N, constant gains"},
    {core::Method::kKfDynamic, true, "kf-dynamic steady", "O(N^2), constant gains"},
};

json metric(double value, const char* unit) {
  return {{"value", std::isfinite(value) ? json(value) : json(nullptr)}, {"unit", unit}};
}

std::string num(double v, int digits = 4) {
  if (!std::isfinite(v)) return "&ndash;";
  return fmt::format("{:.{}g}", v, digits);
}

/// Class of a slot for the error statistics.
enum SlotClass : std::uint8_t { kUnused = 0, kStatic = 1, kDynamic = 2 };

/// What one axis's errors are measured against: the truth, or the constant rate of a static
/// test; and which slots count as static or dynamic.
struct ErrorReference {
  std::vector<double> truth_dps;   ///< per slot, NaN where absent; empty: the constant
  double constant_dps = 0.0;
  std::vector<std::uint8_t> cls;   ///< SlotClass per slot
  [[nodiscard]] double at(size_t k) const { return truth_dps.empty() ? constant_dps : truth_dps[k]; }
};

/// Sums of squared errors over the static and the dynamic slots of one series.
struct RmsSums {
  double ss[3] = {0.0, 0.0, 0.0};
  long long count[3] = {0, 0, 0};
  void add(double value, const ErrorReference& ref, size_t k) {
    const std::uint8_t c = ref.cls[k];
    const double r = ref.at(k);
    if (c == kUnused || !std::isfinite(value) || !std::isfinite(r)) return;
    ss[c] += (value - r) * (value - r);
    ++count[c];
  }
  [[nodiscard]] double rms(SlotClass c) const { return count[c] ? std::sqrt(ss[c] / static_cast<double>(count[c])) : kNan; }
};

/// sqrt of the mean square of finite per-series RMS values (axes, or gyros and axes).
double pooled(const std::vector<RmsSums>& sums, SlotClass c) {
  double s = 0.0;
  int used = 0;
  for (const RmsSums& r : sums)
    if (const double v = r.rms(c); std::isfinite(v)) {
      s += v * v;
      ++used;
    }
  return used ? std::sqrt(s / used) : kNan;
}

struct Stats {
  double bias = kNan, sigma = kNan;
  core::NoiseReadings noise;
  core::AllanCurve curve;
  core::DeviationCurve hadamard;  ///< with `hadamard` only
};

enum class Deviations { kNone, kAllan, kAllanAndHadamard };

/// Bias, 1-sigma and the deviations asked for of a series' static error. Takes the series by
/// value and turns it into the error in place: one series of memory, not two.
Stats error_stats(std::vector<double> series, const ErrorReference& ref, double dt,
                  Deviations deviations = Deviations::kAllan) {
  Stats st;
  double sum = 0.0;
  long long n = 0;
  for (size_t k = 0; k < series.size(); ++k) {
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
  st.bias = sum / static_cast<double>(n);
  double var = 0.0;
  for (double e : series)
    if (std::isfinite(e)) var += (e - st.bias) * (e - st.bias);
  st.sigma = std::sqrt(var / static_cast<double>(n - 1));
  if (deviations == Deviations::kNone) return st;
  // Trim leading and trailing NaN so the Allan grid covers the measured span.
  size_t first = 0, last = series.size();
  while (first < last && std::isnan(series[first])) ++first;
  while (last > first && std::isnan(series[last - 1])) --last;
  const auto measured = std::span<const double>(series).subspan(first, last - first);
  st.curve = core::overlapping_adev(measured, dt);
  st.noise = core::read_noise_terms(st.curve);
  if (deviations == Deviations::kAllanAndHadamard && measured.size() >= 4) st.hadamard = core::overlapping_hdev(measured, dt);
  return st;
}

/// Whether the Hadamard deviation leaves the ADEV's interval at some tau (a rate ramp, such as a
/// thermal bias drift, lifts the ADEV but cancels in the HDEV).
bool hadamard_differs(const Stats& st) {
  const auto& h = st.hadamard;
  for (size_t i = 0; i < h.tau_s.size() && i < st.curve.points.size(); ++i) {
    const core::AllanPoint& p = st.curve.points[i];
    if (p.tau_s == h.tau_s[i] && (h.dev[i] < p.ci_lo || h.dev[i] > p.ci_hi)) return true;
  }
  return false;
}

/// Traces for the time-series figure, reduced to the minimum and the maximum of each of at most
/// kBuckets buckets (2 points each), so that a day of 100 Hz data costs kilobytes and the
/// renderer's per-column min/max envelope is unchanged. Short series pass through as they are.
class Envelope {
 public:
  static constexpr size_t kBuckets = 4096;
  explicit Envelope(size_t slots) : bucket_(bucket_size(slots)) {}
  void add(double v) {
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
  std::vector<double> finish() {
    if (filled_ > 0) flush();
    return std::move(out_);
  }
  /// The times that go with finish(): each bucket's start and middle.
  static std::vector<double> times(size_t slots, double t0_s, double dt_s) {
    const size_t bucket = bucket_size(slots);
    std::vector<double> t;
    for (size_t k = 0; k < slots; k += bucket) {
      t.push_back(t0_s + static_cast<double>(k) * dt_s);
      if (bucket > 1) t.push_back(t0_s + (static_cast<double>(k) + 0.5 * static_cast<double>(std::min(bucket, slots - k))) * dt_s);
    }
    return t;
  }

 private:
  static size_t bucket_size(size_t slots) { return slots <= 2 * kBuckets ? 1 : (slots + kBuckets - 1) / kBuckets; }
  void flush() {
    const bool any = lo_ <= hi_;
    out_.push_back(any ? lo_ : kNan);
    out_.push_back(any ? hi_ : kNan);
    lo_ = INFINITY;
    hi_ = -INFINITY;
    filled_ = 0;
  }
  size_t bucket_;
  size_t filled_ = 0;
  double lo_ = INFINITY, hi_ = -INFINITY;
  std::vector<double> out_;
};

/// Runs every slot of the grid through one method, a chunk at a time, and hands each chunk of
/// outputs (rates[k * axes + a]) to `consume`. Bit-exact with core::fuse_axes on the gridded
/// axes. Returns the time spent inside the fuser, in ns, so reading the grid and the statistics
/// do not count as the method's cost.
template <typename S>
double fuse_grid(const core::FuserFactory& factory, const io::SampleGrid& g,
                 const std::function<void(size_t first, size_t count, const double* rates)>& consume) {
  constexpr size_t kChunk = 4096;
  const size_t axes = static_cast<size_t>(g.axes()), n = static_cast<size_t>(g.gyros());
  core::BoardFuser<S> fuser(factory, g.axes());
  std::vector<S> y(kChunk * axes * n);
  std::vector<double> readings(n), rates(kChunk * axes);
  std::array<std::span<const S>, 3> ys;
  std::array<core::RateEstimate<S>, 3> est{};
  double ns = 0.0;
  for (size_t first = 0; first < g.slots(); first += kChunk) {
    const size_t count = std::min(kChunk, g.slots() - first);
    for (size_t k = 0; k < count; ++k)
      for (size_t a = 0; a < axes; ++a) {
        g.read(first + k, static_cast<int>(a), readings.data());
        for (size_t i = 0; i < n; ++i) y[(k * axes + a) * n + i] = static_cast<S>(readings[i]);
      }
    const auto start = std::chrono::steady_clock::now();
    for (size_t k = 0; k < count; ++k) {
      if (g.present(first + k)) {
        for (size_t a = 0; a < axes; ++a) ys[a] = std::span<const S>(&y[(k * axes + a) * n], n);
        fuser.step(ys.data(), est.data());
      } else {
        fuser.skip(est.data());
      }
      for (size_t a = 0; a < axes; ++a) rates[k * axes + a] = static_cast<double>(est[a].rate_dps);
    }
    ns += std::chrono::duration<double, std::nano>(std::chrono::steady_clock::now() - start).count();
    consume(first, count, rates.data());
  }
  return ns;
}

double value_or_nan(const std::optional<core::SlopeReading>& r) { return r ? r->value : kNan; }

void write_atomically(const std::filesystem::path& path, const std::string& text) {
  const auto tmp = path.string() + ".partial";
  {
    std::ofstream out(tmp, std::ios::binary);
    out << text;
    if (!out) io::throw_bad_input(fmt::format("{}: write failed", tmp));
  }
  std::filesystem::rename(tmp, path);
}

double median(std::vector<double> v) {
  v.erase(std::remove_if(v.begin(), v.end(), [](double x) { return !std::isfinite(x); }), v.end());
  if (v.empty()) return kNan;
  std::sort(v.begin(), v.end());
  return v.size() % 2 ? v[v.size() / 2] : 0.5 * (v[v.size() / 2 - 1] + v[v.size() / 2]);
}

}  // namespace

ReportResult write_report(const ReportRequest& rq) {
  std::mutex progress_mutex;  // two lanes report progress
  auto progress = [&](std::string_view stage, std::string_view note) {
    const std::lock_guard lock(progress_mutex);
    if (rq.progress) rq.progress(stage, note);
  };
  const io::SampleGrid& g = rq.samples;
  const int n = g.gyros();
  const int axes = g.axes();
  const size_t slots = g.slots();
  const std::string input = rq.input.string();
  if (g.samples() < 10) io::throw_bad_input(fmt::format("{}: {} samples are too few for a report", input, g.samples()));

  // ------------------------------------------------------------------ model
  core::ArrayModel model;
  std::string model_source = rq.model_source;
  if (rq.model) {
    model = *rq.model;
  } else {
    progress("identify", "no model given: identifying it from the data");
    // Straight from the grid, one axis or channel at a time (a day of one axis is 415 MB).
    core::StaticSamples samples;
    samples.axes = axes;
    samples.gyros = n;
    samples.count = slots;
    samples.axis = [&](int a) { return g.axis_samples(a); };
    samples.channel = [&](int a, int i) {
      std::vector<double> c(slots);
      for (size_t k = 0; k < slots; ++k) c[k] = g.value_dps(k, a, i);
      return c;
    };
    try {
      model = core::identify_model(samples, g.dt_s(), 1e-10).model;
    } catch (const std::invalid_argument& e) {
      io::throw_bad_input(fmt::format("{}: no model was given and identifying one failed: {} (pass --model)", input, e.what()));
    }
    model_source = "identified from this capture (gyrofuse identify)";
  }
  if (model.gyro_count() != n)
    io::throw_bad_input(fmt::format("model ({}): {} gyros, the data has {}", model_source, model.gyro_count(), n));
  if (std::abs(g.dt_s() - model.dt_s) > 0.01 * model.dt_s)
    io::throw_bad_input(fmt::format("{}: sample period {} s differs from the model's dt_s = {} s", input, g.dt_s(), model.dt_s));

  // ------------------------------------------------------------------ error references
  // Truth rows go, in order, with the samples that arrived; without a truth the reference is
  // the constant rate of a static test, each axis's mean over every gyro and sample.
  std::vector<ErrorReference> ref(static_cast<size_t>(axes));
  if (rq.truth) {
    if (rq.truth->t_s.size() != g.samples())
      io::throw_bad_input(fmt::format("truth: {} rows, but {} has {} samples", rq.truth->t_s.size(), input, g.samples()));
    for (auto& r : ref) r.truth_dps.assign(slots, kNan);
    size_t row = 0;
    for (size_t k = 0; k < slots; ++k) {
      if (!g.present(k)) continue;
      if (std::abs(rq.truth->t_s[row] - g.time_s(k)) > 0.25 * g.dt_s())
        io::throw_bad_input(fmt::format("truth: row {} has t_s = {}, but sample {} of {} is at {}", row + 2, rq.truth->t_s[row], row + 1,
                                        input, g.time_s(k)));
      for (int a = 0; a < axes; ++a) ref[static_cast<size_t>(a)].truth_dps[k] = rq.truth->rate_dps[row * 3 + static_cast<size_t>(a)];
      ++row;
    }
  } else {
    std::vector<double> readings(static_cast<size_t>(n));
    for (int a = 0; a < axes; ++a) {
      long double sum = 0.0L;
      for (size_t k = 0; k < slots; ++k)
        if (g.present(k)) {
          g.read(k, a, readings.data());
          for (double v : readings) sum += v;
        }
      ref[static_cast<size_t>(a)].constant_dps = static_cast<double>(sum / static_cast<long double>(g.samples() * static_cast<size_t>(n)));
    }
  }
  // Static: the truth has not changed for 10 s (constant rate, Earth rate included), so a
  // filter's lag after a move counts as dynamic error, where it belongs.
  const size_t warmup = static_cast<size_t>(std::ceil(10.0 / model.dt_s));  // filters settle
  for (auto& r : ref) {
    r.cls.assign(slots, kUnused);
    size_t constant_since = 0;
    for (size_t k = 0; k < slots; ++k) {
      if (k > 0 && !(r.at(k) == r.at(k - 1))) constant_since = k;
      if (k < warmup || !std::isfinite(r.at(k))) continue;
      r.cls[k] = (r.truth_dps.empty() || k - constant_since >= warmup) ? kStatic : kDynamic;
    }
  }

  // ------------------------------------------------------------------ fuse
  // Every method over the grid, one at a time per lane; only the outputs Table 2 needs are
  // kept, one method's worth, so memory stays at the grid plus three series. Two lanes use the
  // two cores: lane B runs the methods that keep no series (kf-batch, the steady-state variants,
  // the on-board comparison) while lane A does the single gyros and the Table 2 methods.
  render::TimeSeriesInput ts;  // the x-axis traces, filled by lane A
  ts.axis_name = "x";
  ts.t_s = Envelope::times(slots, g.t0_s(), g.dt_s());
  struct Outcome {
    bool ran = false;
    std::string not_run;  ///< why an optional variant did not run (no steady state, too few gyros)
    double ns_per_step = kNan, static_rms = kNan, dynamic_rms = kNan;
    std::vector<Stats> table2;  ///< per axis, for the Table 2 methods
  };
  std::vector<Outcome> outcomes(std::size(kVariants));
  std::vector<double> histogram_err;
  auto run_variant = [&](size_t index) {
    const Variant& v = kVariants[index];
    progress("fuse", v.name);
    std::unique_ptr<core::FuserFactory> factory;
    try {
      factory = std::make_unique<core::FuserFactory>(model, core::FuserOptions{v.method, v.steady});
    } catch (const std::invalid_argument& e) {
      if (v.steady || v.method == core::Method::kKfDynamic) {  // optional variants: say why, go on
        outcomes[index].not_run = e.what();
        return;
      }
      io::throw_bad_input(fmt::format("model ({}): {}", model_source, e.what()));
    }
    const bool in_table2 = v.keeps_series();
    const bool is_mean = v.method == core::Method::kMean, is_reference = v.method == core::Method::kKfSequential && !v.steady;
    std::vector<std::vector<double>> series(in_table2 ? static_cast<size_t>(axes) : 0, std::vector<double>(in_table2 ? slots : 0));
    std::vector<RmsSums> sums(static_cast<size_t>(axes));
    Envelope env(slots);
    const double ns = fuse_grid<double>(*factory, g, [&](size_t first, size_t count, const double* rates) {
      for (size_t j = 0; j < count; ++j) {
        const size_t k = first + j;
        for (size_t a = 0; a < static_cast<size_t>(axes); ++a) {
          const double rate = rates[j * static_cast<size_t>(axes) + a];
          sums[a].add(rate, ref[a], k);
          if (in_table2) series[a][k] = rate;
        }
        if (is_mean || is_reference) env.add(rates[j * static_cast<size_t>(axes)]);
        if (is_reference && ref[0].cls[k] == kStatic) histogram_err.push_back(rates[j * static_cast<size_t>(axes)] - ref[0].at(k));
      }
    });
    if (is_mean) ts.mean_dps = env.finish();
    if (is_reference) ts.reference_dps = env.finish();
    Outcome& o = outcomes[index];
    o.ran = true;
    o.ns_per_step = ns / static_cast<double>(slots * static_cast<size_t>(axes));
    o.static_rms = pooled(sums, kStatic);
    o.dynamic_rms = pooled(sums, kDynamic);
    if (in_table2) {
      progress("statistics", v.name + ": errors, Allan deviations, noise terms");
      // The Hadamard deviation of the BLUE's x axis joins the Allan figure where it differs.
      for (int a = 0; a < axes; ++a)
        o.table2.push_back(error_stats(std::move(series[static_cast<size_t>(a)]), ref[static_cast<size_t>(a)], model.dt_s,
                                       v.method == core::Method::kBlue && a == 0 ? Deviations::kAllanAndHadamard
                                                                                  : Deviations::kAllan));
    }
  };
  json onboard = nullptr;
  std::vector<double> resid_t, resid_x;
  auto compare_onboard = [&] {
    // On-board against reference: the method the board announces (kf-sequential when it says
    // nothing), rerun in the board's arithmetic, at the instants the board reported its fused
    // rate (each frame's last sample).
    if (g.has_onboard() && !g.onboard().empty()) {
      const bool f32 = !rq.board || rq.board->float32;
      const core::FuserOptions board_fusion = rq.board ? rq.board->fusion : core::FuserOptions{};
      const std::string label = fmt::format("{}{}, {}", core::method_name(board_fusion.method), board_fusion.steady_state ? " steady" : "",
                                            f32 ? "float32 as the board" : "double");
      progress("fuse", label + ": the board's fusion again, against its output");
      std::unique_ptr<core::FuserFactory> factory;
      try {
        factory = std::make_unique<core::FuserFactory>(model, board_fusion);
      } catch (const std::invalid_argument& e) {
        onboard = {{"reference", label}, {"samples", 0}, {"note", fmt::format("cannot rerun the board's fusion: {}", e.what())}};
        return;
      }
      const core::FuserFactory& f = *factory;
      std::vector<double> residuals;
      const std::vector<io::OnboardOutput>& board = g.onboard();
      size_t next = 0;
      auto compare = [&](size_t first, size_t count, const double* rates) {
        for (; next < board.size() && board[next].slot < first + count; ++next) {
          const io::OnboardOutput& o = board[next];
          for (int a = 0; a < axes; ++a) {
            const double ob = o.rate_dps[static_cast<size_t>(a)];
            if (!std::isfinite(ob)) continue;
            const double r = ob - rates[(o.slot - first) * static_cast<size_t>(axes) + static_cast<size_t>(a)];
            residuals.push_back(std::abs(r));
            if (a == 0) {
              resid_t.push_back(g.time_s(o.slot));
              resid_x.push_back(r);
            }
          }
        }
      };
      if (f32) (void)fuse_grid<float>(f, g, compare);
      else (void)fuse_grid<double>(f, g, compare);
      if (!residuals.empty()) {
        double ss = 0.0;
        for (double r : residuals) ss += r * r;
        std::vector<double> sorted = residuals;
        std::sort(sorted.begin(), sorted.end());
        onboard = {{"reference", label},
                   {"samples", residuals.size()},
                   {"rms", metric(std::sqrt(ss / static_cast<double>(residuals.size())), "deg/s")},
                   {"max", metric(sorted.back(), "deg/s")},
                   {"p99", metric(sorted[static_cast<size_t>(0.99 * static_cast<double>(sorted.size() - 1))], "deg/s")}};
      }
    }
  };
  // Lane A's results exist before lane B starts, so nothing between the start and the join can
  // throw past a joinable thread.
  std::exception_ptr lane_a_error, lane_b_error;
  std::vector<RmsSums> raw_sums;
  double rho_est = 0.0;
  std::vector<std::vector<std::pair<std::string, Stats>>> t2(static_cast<size_t>(axes));
  std::thread lane_b([&] {
    try {
      for (size_t i = 0; i < std::size(kVariants); ++i)
        if (!kVariants[i].keeps_series()) run_variant(i);
      compare_onboard();
    } catch (...) {
      lane_b_error = std::current_exception();
    }
  });
  try {
    // ------------------------------------------------------------------ single gyros
    progress("statistics", "single gyros: errors, Allan deviations, noise terms");
    for (int a = 0; a < axes; ++a)
      for (int i = 0; i < n; ++i) {
        const ErrorReference& r = ref[static_cast<size_t>(a)];
        std::vector<double> series(slots);
        RmsSums sums;
        Envelope env(slots);
        for (size_t k = 0; k < slots; ++k) {
          series[k] = g.value_dps(k, a, i);
          sums.add(series[k], r, k);
          if (a == 0) env.add(series[k]);
        }
        raw_sums.push_back(sums);
        if (a == 0) ts.raw_dps.push_back(env.finish());
        t2[static_cast<size_t>(a)].emplace_back(fmt::format("gyro {}", i + 1), error_stats(std::move(series), r, model.dt_s));
      }

    // White-noise correlation from first differences over static slots: at most 2^20 of them
    // per axis, which fixes rho to about 0.001 and bounds the memory.
    for (int a = 0; a < axes; ++a) {
      constexpr size_t kRhoSlots = size_t{1} << 20;
      std::vector<double> still;
      std::vector<double> readings(static_cast<size_t>(n));
      size_t used = 0, previous = 0;
      for (size_t k = 0; k < slots && used < kRhoSlots; ++k) {
        if (ref[static_cast<size_t>(a)].cls[k] != kStatic || !g.present(k)) continue;
        if (used > 0 && k != previous + 1) still.insert(still.end(), static_cast<size_t>(n), kNan);  // no difference across a hole
        g.read(k, a, readings.data());
        still.insert(still.end(), readings.begin(), readings.end());
        previous = k;
        ++used;
      }
      try {
        rho_est += core::white_noise_statistics(still, n).rho_mean / axes;
      } catch (const std::invalid_argument&) {
      }
    }
    for (size_t i = 0; i < std::size(kVariants); ++i)
      if (kVariants[i].keeps_series()) run_variant(i);
  } catch (...) {
    lane_a_error = std::current_exception();
  }
  lane_b.join();
  if (lane_a_error) std::rethrow_exception(lane_a_error);
  if (lane_b_error) std::rethrow_exception(lane_b_error);

  const double raw_static = pooled(raw_sums, kStatic), raw_dynamic = pooled(raw_sums, kDynamic);
  json methods = json::array(), methods_not_run = json::array();
  std::vector<render::MethodRms> bars;
  const Outcome& mean_outcome = outcomes[0];
  for (size_t i = 0; i < std::size(kVariants); ++i) {
    const Variant& v = kVariants[i];
    const Outcome& o = outcomes[i];
    if (!o.not_run.empty()) methods_not_run.push_back({{"method", v.name}, {"reason", o.not_run}});
    if (!o.ran) continue;
    methods.push_back({{"method", v.name},
                       {"complexity", v.complexity},
                       {"time_per_step_ns", metric(o.ns_per_step, "ns")},
                       {"static_rms_error", metric(o.static_rms, "deg/s")},
                       {"dynamic_rms_error", metric(o.dynamic_rms, "deg/s")},
                       {"static_pct_of_raw", metric(100.0 * o.static_rms / raw_static, "%")},
                       {"dynamic_pct_of_raw", metric(100.0 * o.dynamic_rms / raw_dynamic, "%")},
                       {"static_pct_of_mean", metric(100.0 * o.static_rms / mean_outcome.static_rms, "%")},
                       {"dynamic_pct_of_mean", metric(100.0 * o.dynamic_rms / mean_outcome.dynamic_rms, "%")}});
    bars.push_back({v.name, 100.0 * o.static_rms / raw_static, 100.0 * o.dynamic_rms / raw_dynamic});
    for (size_t a = 0; a < o.table2.size(); ++a) t2[a].emplace_back(v.name, o.table2[a]);
  }

  // The board's own fused output in Table 2: it comes once per frame (each frame's last sample),
  // so its bias and 1-sigma are those of that 1 Hz series against the same reference. No Allan
  // terms: 1 Hz samples of a filtered output alias its noise, and their curve would not compare
  // with the full-rate curves of the other rows.
  if (g.has_onboard() && g.onboard().size() >= 3) {
    const std::vector<io::OnboardOutput>& board = g.onboard();
    std::vector<size_t> steps;
    for (size_t j = 1; j < board.size(); ++j) steps.push_back(board[j].slot - board[j - 1].slot);
    std::nth_element(steps.begin(), steps.begin() + static_cast<std::ptrdiff_t>(steps.size() / 2), steps.end());
    const size_t every = std::max<size_t>(1, steps[steps.size() / 2]);  // slots per frame
    const size_t first = board.front().slot, count = (board.back().slot - first) / every + 1;
    for (int a = 0; a < axes; ++a) {
      const ErrorReference& r = ref[static_cast<size_t>(a)];
      ErrorReference at_frames;
      at_frames.constant_dps = r.constant_dps;
      at_frames.cls.assign(count, kUnused);
      if (!r.truth_dps.empty()) at_frames.truth_dps.assign(count, kNan);
      std::vector<double> series(count, kNan);
      for (const io::OnboardOutput& o : board) {
        if ((o.slot - first) % every != 0) continue;  // off the frame rhythm (a shorter frame)
        const size_t j = (o.slot - first) / every;
        series[j] = o.rate_dps[static_cast<size_t>(a)];
        at_frames.cls[j] = r.cls[o.slot];
        if (!r.truth_dps.empty()) at_frames.truth_dps[j] = r.truth_dps[o.slot];
      }
      t2[static_cast<size_t>(a)].emplace_back(fmt::format("on-board ({:g} Hz)", 1.0 / (static_cast<double>(every) * g.dt_s())),
                                              error_stats(std::move(series), at_frames, static_cast<double>(every) * g.dt_s(), Deviations::kNone));
    }
  }

  // Table 2 of the paper, per axis: each gyro, the mean, the reference methods and the board.
  json table2 = json::array();
  std::vector<double> single_sigma;
  for (int i = 0; i < n; ++i) single_sigma.push_back(t2[0][static_cast<size_t>(i)].second.sigma);
  const double median_sigma = median(single_sigma);
  const double blue_bound_ratio = std::sqrt(static_cast<double>(n) / (1.0 + (n - 1) * rho_est));
  for (int a = 0; a < axes; ++a) {
    std::vector<double> bi, arw, sig;
    for (int i = 0; i < n; ++i) {
      const Stats& s = t2[static_cast<size_t>(a)][static_cast<size_t>(i)].second;
      bi.push_back(value_or_nan(s.noise.bias_instability_deg_per_h));
      arw.push_back(value_or_nan(s.noise.arw_deg_per_sqrt_h));
      sig.push_back(s.sigma);
    }
    const double m_bi = median(bi), m_arw = median(arw), m_sig = median(sig);
    for (const auto& [name, s] : t2[static_cast<size_t>(a)]) {
      const double b = value_or_nan(s.noise.bias_instability_deg_per_h), w = value_or_nan(s.noise.arw_deg_per_sqrt_h);
      table2.push_back({{"axis", kAxisNames[a]},
                        {"source", name},
                        {"bias", metric(s.bias, "deg/s")},
                        {"rate_precision_1sigma", metric(s.sigma, "deg/s")},
                        {"bias_instability", metric(b, "deg/h")},
                        {"bias_instability_upper_bound",
                         s.noise.bias_instability_deg_per_h && s.noise.bias_instability_deg_per_h->upper_bound},
                        {"arw", metric(w, "deg/sqrt(h)")},
                        {"rrw", metric(value_or_nan(s.noise.rrw_deg_per_h_per_sqrt_h), "deg/h/sqrt(h)")},
                        {"precision_improvement_vs_median_gyro", metric(m_sig / s.sigma, "x")},
                        {"bias_instability_improvement_vs_median_gyro", metric(m_bi / b, "x")},
                        {"arw_improvement_vs_median_gyro", metric(m_arw / w, "x")}});
    }
  }

  // ------------------------------------------------------------------ render
  std::filesystem::create_directories(rq.out_dir);
  progress("render", "figures");
  render::RenderOptions render_options;
  render_options.scale = rq.render_scale;
  render::Renderer renderer(render_options);
  struct FigureOut {
    std::string file, caption;
  };
  std::vector<FigureOut> figures;
  {
    if (rq.truth) {
      Envelope env(slots);
      for (size_t k = 0; k < slots; ++k) env.add(ref[0].at(k));
      ts.truth_dps = env.finish();
    }
    for (const io::OnboardOutput& o : g.onboard())
      if (std::isfinite(o.rate_dps[0])) {
        ts.onboard_t_s.push_back(g.time_s(o.slot));
        ts.onboard_dps.push_back(o.rate_dps[0]);
      }
    renderer.render(render::time_series_figure(ts), rq.out_dir / "timeseries_x.png.partial");
    figures.push_back({"timeseries_x.png", "Raw gyros (grey), their mean and the reference fusion on axis x: the fused trace should "
                                           "follow the truth or the motion with far less scatter than any single gyro."});
  }
  {
    std::vector<render::AllanSeries> series;
    const auto& rows = t2[0];
    const render::Rgb colors[] = {render::palette::kOrange, render::palette::kSkyBlue, render::palette::kBlue, render::palette::kGreen};
    size_t color = 0;
    for (size_t r = 0; r < rows.size(); ++r) {
      if (rows[r].second.curve.points.empty()) continue;  // no curve (the board's 1 Hz output)
      render::AllanSeries s;
      const bool gyro = r < static_cast<size_t>(n);
      s.label = gyro ? (r == 0 ? "single gyros" : "") : rows[r].first;
      s.color = gyro ? render::palette::kGrey : colors[color++ % std::size(colors)];
      s.emphasise = !gyro;
      for (const auto& p : rows[r].second.curve.points) {
        s.tau_s.push_back(p.tau_s);
        s.adev_dps.push_back(p.adev);
        s.ci_lo_dps.push_back(p.ci_lo);
        s.ci_hi_dps.push_back(p.ci_hi);
      }
      series.push_back(std::move(s));
    }
    render::AllanFit fit;
    // IEEE 952 lines of the BLUE output: an instantaneous combination keeps the meaning of a
    // sensor's Allan curve, while a Kalman output is low-pass filtered and its curve below the
    // filter's time constant is no noise term (it would read as a spurious rate random walk).
    const Stats& refstats = rows[static_cast<size_t>(n) + 1].second;  // blue
    if (refstats.noise.arw_deg_per_sqrt_h) fit.arw_deg_per_sqrt_h = refstats.noise.arw_deg_per_sqrt_h->value;
    if (refstats.noise.bias_instability_deg_per_h) {
      fit.bias_instability_deg_per_h = refstats.noise.bias_instability_deg_per_h->value;
      fit.bias_instability_is_bound = refstats.noise.bias_instability_deg_per_h->upper_bound;
    }
    const bool with_hadamard = hadamard_differs(refstats);
    if (with_hadamard) {
      render::AllanSeries h;
      h.label = "blue, Hadamard deviation";
      h.color = render::palette::kVermillion;
      h.tau_s = refstats.hadamard.tau_s;
      h.adev_dps = refstats.hadamard.dev;
      h.ci_lo_dps = refstats.hadamard.ci_lo;
      h.ci_hi_dps = refstats.hadamard.ci_hi;
      series.push_back(std::move(h));
    }
    if (refstats.noise.rrw_deg_per_h_per_sqrt_h) fit.rrw_deg_per_h_per_sqrt_h = refstats.noise.rrw_deg_per_h_per_sqrt_h->value;
    renderer.render(render::allan_figure(series, fit, "Allan deviation of the static error, axis x (68 % intervals on fused outputs)"),
                    rq.out_dir / "allan_x.png.partial");
    figures.push_back({"allan_x.png", std::string("Allan deviation of each gyro and of the fused outputs: fused curves should sit "
                                                  "well below the grey single-gyro curves; the fitted lines give N, B and K of the "
                                                  "BLUE output (a Kalman output is low-pass filtered, so its short-tau curve is no "
                                                  "noise term).") +
                                      (with_hadamard ? " The BLUE's Hadamard deviation leaves its Allan deviation's interval: a "
                                                       "rate ramp (a bias drifting with temperature, say) lifts the Allan curve, "
                                                       "and the Hadamard curve, blind to it, shows the noise beneath."
                                                     : "")});
  }
  if (!resid_t.empty()) {
    double peak = 0.0;
    for (double r : resid_x) peak = std::max(peak, std::abs(r));
    constexpr double kBandDps = 1e-4;  // shown until a spec gives the limit; float32 rounding is far below
    renderer.render(render::residual_figure(resid_t, resid_x, kBandDps, "x"), rq.out_dir / "residual_x.png.partial");
    figures.push_back({"residual_x.png", fmt::format("On-board minus reference fusion on axis x at the board's 1 s outputs (largest "
                                                     "{:.2g} deg/s): a correct firmware stays inside the band, near float rounding.",
                                                     peak)});
  }
  if (rq.link && !rq.link->timeline.t_s.empty()) {
    const io::LinkTimeline& tl = rq.link->timeline;
    render::LinkHealthInput lh;
    lh.t_s = tl.t_s;
    for (size_t k = 0; k < tl.t_s.size(); ++k) {
      lh.frames_good.push_back(static_cast<double>(tl.frames_good[k]));
      lh.frames_rejected.push_back(static_cast<double>(tl.frames_rejected[k]));
      lh.sequence_gaps.push_back(static_cast<double>(tl.sequence_gaps[k]));
    }
    lh.events = tl.events;
    renderer.render(render::link_health_figure(lh), rq.out_dir / "link_health.png.partial");
    figures.push_back({"link_health.png", "Frames per second along the capture, with rejected frames, sequence gaps and link events: "
                                          "a healthy link is a flat line with no red, no gaps and a single open."});
  }
  renderer.render(render::comparison_figure(bars), rq.out_dir / "comparison.png.partial");
  figures.push_back({"comparison.png", "RMS error of each method as % of the raw gyro RMS, static and dynamic side by side "
                                       "(the paper's Table 1): lower is better; the Kalman filters lead in the static test."});
  {
    renderer.render(render::histogram_figure(histogram_err, "reference fusion error, axis x", "deg/s"), rq.out_dir / "histogram_x.png.partial");
    figures.push_back({"histogram_x.png", "Distribution of the reference fusion's static error on axis x: it should be centred on "
                                          "zero and close to the fitted normal curve."});
  }

  // ------------------------------------------------------------------ verdict
  // Metrics a spec can limit; "fused" is the reference kf-sequential, worst axis.
  std::map<std::string, double> metrics;
  auto worst = [&](const std::string& source, auto get) {
    double w = -INFINITY;
    for (int a = 0; a < axes; ++a)
      for (const auto& [name, st] : t2[static_cast<size_t>(a)])
        if (name == source) {
          const double v = get(st);
          if (!std::isfinite(v)) return kNan;
          w = std::max(w, v);
        }
    return std::isfinite(w) ? w : kNan;
  };
  // Noise terms of the fused array are read on the BLUE output (see the Allan figure); the
  // precision is the reference kf-sequential's.
  metrics["fused_arw_deg_per_sqrt_h"] = worst("blue", [](const Stats& st) { return value_or_nan(st.noise.arw_deg_per_sqrt_h); });
  metrics["fused_bias_instability_deg_per_h"] =
      worst("blue", [](const Stats& st) { return value_or_nan(st.noise.bias_instability_deg_per_h); });
  metrics["fused_rrw_deg_per_h_per_sqrt_h"] =
      worst("blue", [](const Stats& st) { return value_or_nan(st.noise.rrw_deg_per_h_per_sqrt_h); });
  metrics["fused_rate_precision_dps"] = worst("kf-sequential", [](const Stats& st) { return st.sigma; });
  {
    double w = -INFINITY;
    for (int a = 0; a < axes; ++a) {
      std::vector<double> sig;
      for (int i = 0; i < n; ++i) sig.push_back(t2[static_cast<size_t>(a)][static_cast<size_t>(i)].second.sigma);
      w = std::max(w, median(sig));
    }
    metrics["raw_rate_precision_dps"] = std::isfinite(w) ? w : kNan;
  }
  if (!onboard.is_null() && onboard.contains("rms")) {
    metrics["residual_rms_dps"] = onboard["rms"]["value"].get<double>();
    metrics["residual_max_dps"] = onboard["max"]["value"].get<double>();
    metrics["residual_p99_dps"] = onboard["p99"]["value"].get<double>();
  }
  metrics["max_gap_s"] = g.max_gap_s();
  if (rq.link) {
    const auto& ls = rq.link->stats;
    const double tried = static_cast<double>(ls.frames_good + ls.frames_rejected_crc);
    metrics["crc_failure_rate"] = tried > 0 ? static_cast<double>(ls.frames_rejected_crc) / tried : 0.0;
    metrics["frames_missing"] = static_cast<double>(ls.frames_missing);
  }
  std::optional<Verdict> verdict;
  if (rq.spec) verdict = evaluate(*rq.spec, metrics);

  // ------------------------------------------------------------------ write
  progress("write", "index.html, summary.json");
  json summary;
  summary["tool"] = {{"name", "gyrofuse"}, {"version", rq.tool_version}};
  summary["input"] = {{"path", input}, {"sha256", sha256_file(rq.input)}, {"samples", g.samples()},
                      {"gyros", n}, {"axes", axes}, {"duration", metric(static_cast<double>(slots) * g.dt_s(), "s")},
                      {"gaps_samples", slots - g.samples()}, {"samples_off_grid", g.samples_off_grid()}};
  summary["model"] = {{"source", model_source}, {"dt_s", model.dt_s}, {"sigma_dps", model.sigma_dps}, {"q_bias_dps2", model.q_bias_dps2},
                      {"rho_white", model.rho_white}, {"rho_bias", model.rho_bias}, {"rate_ar_coeff", model.rate_ar_coeff},
                      {"q_rate_dps2", model.q_rate_dps2}, {"p0_rate_dps2", model.p0_rate_dps2}, {"p0_bias_dps2", model.p0_bias_dps2}};
  summary["error_reference"] = rq.truth ? "truth" : "constant-rate assumption of a static test";
  summary["onboard_vs_reference"] = onboard;
  if (rq.board) summary["board"] = {{"serial", rq.board->serial}, {"firmware", rq.board->firmware}, {"gyro_part", rq.board->gyro_part},
                                    {"onboard_arith", rq.board->float32 ? "float32" : "double"}};
  if (rq.link) {
    const auto& ls = rq.link->stats;
    summary["link"] = {{"start_utc", rq.link->start_utc}, {"bytes_total", ls.bytes_total}, {"frames_good", ls.frames_good},
                       {"frames_rejected_crc", ls.frames_rejected_crc}, {"frames_rejected_header", ls.frames_rejected_header},
                       {"frames_rejected_length", ls.frames_rejected_length}, {"sequence_gaps", ls.sequence_gaps},
                       {"frames_missing", ls.frames_missing}, {"unplugs", rq.link->unplugs},
                       {"crc_failure_rate", metric(ls.frames_good + ls.frames_rejected_crc
                                                       ? static_cast<double>(ls.frames_rejected_crc) / static_cast<double>(ls.frames_good + ls.frames_rejected_crc)
                                                       : 0.0, "fraction")}};
  }
  json metric_json = json::object();
  for (const auto& [name, value] : metrics) metric_json[name] = metric(value, spec_metrics().at(name).c_str());
  summary["metrics"] = metric_json;
  if (rq.spec) {
    json limits = json::array();
    for (const Limit& l : rq.spec->limits)
      limits.push_back({{"metric", l.metric}, {"min", l.min ? json(*l.min) : json(nullptr)}, {"max", l.max ? json(*l.max) : json(nullptr)},
                        {"unit", spec_metrics().at(l.metric)}, {"line", l.line}});
    summary["spec"] = {{"path", rq.spec->path.string()}, {"name", rq.spec->name}, {"limits", limits}};
    json reasons = json::array(), checks = json::array();
    for (const Check& c : verdict->checks) {
      if (!c.pass) reasons.push_back(c.text);
      checks.push_back({{"metric", c.limit.metric}, {"pass", c.pass}, {"value", metric(c.value, c.unit.c_str())},
                        {"margin", std::isfinite(c.margin) ? json(c.margin) : json(nullptr)}, {"text", c.text}});
    }
    if (reasons.empty()) reasons.push_back("every limit holds");
    summary["verdict"] = {{"result", verdict->pass ? "PASS" : "FAIL"}, {"reasons", reasons}, {"checks", checks}};
  } else {
    summary["spec"] = nullptr;
    summary["verdict"] = {{"result", "NO SPEC"}, {"reasons", json::array({"no spec was given, so no limits were checked"})}};
  }
  summary["raw_rms_error"] = {{"static", metric(raw_static, "deg/s")}, {"dynamic", metric(raw_dynamic, "deg/s")}};
  summary["methods"] = methods;
  summary["methods_not_run"] = methods_not_run;
  summary["table2"] = table2;
  summary["theory"] = {{"rho_white_estimated", rho_est},
                       {"blue_bound_sigma_improvement", metric(blue_bound_ratio, "x")},
                       {"median_gyro_sigma", metric(median_sigma, "deg/s")}};

  std::string html;
  html += "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>gyrofuse report: " + html_escape(input) +
          "</title>\n<style>body{font-family:sans-serif;margin:2em;max-width:1700px;color:#222}table{border-collapse:collapse;"
          "margin:1em 0}td,th{border:1px solid #bbb;padding:3px 8px;text-align:right}th{background:#eee}td:first-child,"
          "th:first-child{text-align:left}.verdict{font-size:1.4em;font-weight:bold;padding:.4em;display:inline-block}"
          ".NOSPEC{background:#eee}.PASS{background:#c8f0c8}.FAIL{background:#f6c6c6}figure{margin:1em 0}img{max-width:100%;"
          "border:1px solid #ddd}figcaption{color:#444}</style></head><body>\n";
  html += "<h1>gyrofuse report</h1>\n<p>Input <code>" + html_escape(input) + "</code>, SHA-256 <code>" +
          html_escape(summary["input"]["sha256"].get<std::string>()) + "</code><br>" +
          fmt::format("{} gyros &times; {} axes, {} samples at {} Hz, duration {:.1f} s, {} missing samples", n, axes,
                      g.samples(), num(1.0 / model.dt_s), static_cast<double>(slots) * g.dt_s(),
                      slots - g.samples()) +
          (rq.board ? "<br>Board: serial <b>" + html_escape(rq.board->serial) + "</b>, firmware " + html_escape(rq.board->firmware) +
                          ", gyros " + html_escape(rq.board->gyro_part) : std::string()) +
          (rq.link ? fmt::format("<br>Capture started {} UTC. Link: {} good frames, {} CRC failures, {} sequence gaps ({} frames missing), "
                                 "{} unplugs, {} bytes",
                                 html_escape(rq.link->start_utc), rq.link->stats.frames_good, rq.link->stats.frames_rejected_crc,
                                 rq.link->stats.sequence_gaps, rq.link->stats.frames_missing, rq.link->unplugs, rq.link->stats.bytes_total)
                   : std::string()) +
          "<br>Model: " + html_escape(model_source) + "<br>Errors against: " +
          html_escape(summary["error_reference"].get<std::string>()) + "<br>gyrofuse " + html_escape(rq.tool_version) + "</p>\n";
  if (verdict) {
    const char* result = verdict->pass ? "PASS" : "FAIL";
    html += fmt::format("<p class=\"verdict {0}\">Verdict: {0}</p><p>Spec {1} ({2})</p>\n<table><tr><th>check</th><th>result</th></tr>\n",
                        result, html_escape(rq.spec->name), html_escape(rq.spec->path.string()));
    for (const Check& c : verdict->checks)
      html += fmt::format("<tr><td>{}</td><td>{}</td></tr>\n", html_escape(c.text), c.pass ? "pass" : "<b>FAIL</b>");
    html += "</table>\n";
  } else {
    html += "<p class=\"verdict NOSPEC\">Verdict: NO SPEC</p><p>No spec was given, so no limits were checked.</p>\n";
  }
  html += "<h2>Methods (the paper's Table 1, for this data)</h2>\n<table><tr><th>method</th><th>complexity</th><th>time per step (ns)</th>"
          "<th>static RMS error (deg/s)</th><th>dynamic RMS error (deg/s)</th><th>static % of raw</th><th>dynamic % of raw</th>"
          "<th>static % of mean</th><th>dynamic % of mean</th></tr>\n";
  html += fmt::format("<tr><td>raw gyros</td><td></td><td></td><td>{}</td><td>{}</td><td>100</td><td>100</td><td></td><td></td></tr>\n",
                      num(raw_static), num(raw_dynamic));
  for (const auto& m : methods) {
    auto v = [&](const char* key) { return m[key]["value"].is_null() ? kNan : m[key]["value"].get<double>(); };
    html += fmt::format("<tr><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>\n",
                        html_escape(m["method"].get<std::string>()), html_escape(m["complexity"].get<std::string>()),
                        num(v("time_per_step_ns"), 3), num(v("static_rms_error")), num(v("dynamic_rms_error")),
                        num(v("static_pct_of_raw"), 3), num(v("dynamic_pct_of_raw"), 3), num(v("static_pct_of_mean"), 3),
                        num(v("dynamic_pct_of_mean"), 3));
  }
  html += "</table>\n";
  for (const auto& m : methods_not_run)
    html += "<p>Not run: " + html_escape(m["method"].get<std::string>()) + ": " + html_escape(m["reason"].get<std::string>()) + "</p>\n";
  html += fmt::format("<p>Estimated white-noise correlation &rho; = {:.3f}; the BLUE bound on the precision gain over one gyro is "
                      "&radic;(N / (1 + (N&minus;1)&rho;)) = {:.2f}&times;.</p>\n",
                      rho_est, blue_bound_ratio);
  for (int a = 0; a < axes; ++a) {
    html += fmt::format("<h2>Noise terms, axis {} (the paper's Table 2, for this board)</h2>\n", kAxisNames[a]);
    const auto& still = ref[static_cast<size_t>(a)].cls;
    if (std::count(still.begin(), still.end(), kStatic) < 3)
      html += "<p>No static segment on this axis (the truth never stays constant for 10 s), so the noise terms "
              "cannot be read; see the methods table for the dynamic errors.</p>\n";
    html += "<table><tr><th>source</th><th>bias (deg/s)</th><th>rate precision 1&sigma; (deg/s)</th><th>bias instability (deg/h)</th>"
            "<th>ARW (deg/&radic;h)</th><th>RRW (deg/h/&radic;h)</th><th>precision gain (&times;)</th><th>bias-instability gain (&times;)</th></tr>\n";
    for (const auto& row : table2) {
      if (row["axis"] != kAxisNames[a]) continue;
      auto v = [&](const char* key) { return row[key]["value"].is_null() ? kNan : row[key]["value"].get<double>(); };
      html += fmt::format("<tr><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>\n",
                          html_escape(row["source"].get<std::string>()), num(v("bias")), num(v("rate_precision_1sigma")),
                          (row["bias_instability_upper_bound"].get<bool>() ? "&le; " : "") + num(v("bias_instability")),
                          num(v("arw")), num(v("rrw")),
                          num(v("precision_improvement_vs_median_gyro"), 3), num(v("bias_instability_improvement_vs_median_gyro"), 3));
    }
    html += "</table>\n";
  }
  if (g.has_onboard())
    html += "<p>The on-board row is the board's own fused output, sent once per frame: its bias and 1&sigma; are "
            "comparable with the other rows; it has no Allan terms, since samples once per frame of a filtered output "
            "alias its noise.</p>\n";
  if (!onboard.is_null() && onboard.contains("note"))
    html += fmt::format("<h2>On-board against reference</h2>\n<p>Reference: {}. {}.</p>\n", html_escape(onboard["reference"].get<std::string>()),
                        html_escape(onboard["note"].get<std::string>()));
  else if (!onboard.is_null())
    html += fmt::format("<h2>On-board against reference</h2>\n<p>Reference: {}. Over {} board outputs: residual RMS {} deg/s, "
                        "99th percentile {} deg/s, maximum {} deg/s.</p>\n",
                        html_escape(onboard["reference"].get<std::string>()), onboard["samples"].get<size_t>(),
                        num(onboard["rms"]["value"].get<double>(), 3), num(onboard["p99"]["value"].get<double>(), 3),
                        num(onboard["max"]["value"].get<double>(), 3));
  html += "<h2>Figures</h2>\n";
  for (const auto& f : figures)
    html += "<figure><img src=\"" + html_escape(f.file) + "\" alt=\"" + html_escape(f.file) + "\"><figcaption>" +
            html_escape(f.caption) + "</figcaption></figure>\n";
  html += "</body></html>\n";

  for (const auto& f : figures) std::filesystem::rename(rq.out_dir / (f.file + ".partial"), rq.out_dir / f.file);
  write_atomically(rq.out_dir / "index.html", html);
  write_atomically(rq.out_dir / "summary.json", summary.dump(2) + "\n");
  return {summary, rq.out_dir / "index.html", verdict};
}

}  // namespace gyrofuse::reports
