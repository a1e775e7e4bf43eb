#include "gyrofuse/pipeline/sample_grid.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <future>
#include <limits>
#include <optional>
#include <type_traits>

#include "gyrofuse/base/error.hpp"
#include "gyrofuse/formats/csv.hpp"
#include "gyrofuse/pipeline/disk_tape.hpp"
#include "slot_store.hpp"

namespace gyrofuse::pipeline {

namespace {

constexpr double kNan = std::numeric_limits<double>::quiet_NaN();

/// Gaps in a grid beyond its 75 % share cost at most this many values (256 MiB as doubles).
constexpr double kGapValueBudget = 1 << 25;

/// A grid may hold this many slots per sample (75 % gaps), and gap_slots more.
constexpr double kSlotsPerSample = 4.0;

/// The gaps a grid may hold beyond its 75 %: 10 min of them, within kGapValueBudget.
double gap_slots(double dt, size_t values_per_slot) { return std::min(600.0 / dt, kGapValueBudget / static_cast<double>(values_per_slot)); }

/// Slots for a span of t_first..t_last at dt; refuses a grid that would be mostly empty (a
/// board clock that jumped, a mistyped time column, an absurd period), which would cost memory
/// for nothing.
size_t slot_count(double t_first, double t_last, double dt, size_t samples, size_t values_per_slot, const std::string& what) {
  const double span = std::max(0.0, t_last - t_first);
  const double slots = std::round(span / dt) + 1.0;
  const double allowed = kSlotsPerSample * static_cast<double>(samples) + gap_slots(dt, values_per_slot);
  if (!(slots <= allowed))
    throw Error(ErrorKind::kBadInput, fmt::format("{}: the samples span {:.6g} s ({:.0f} slots of {} s) but only {} arrived: "
                                                  "the time jumps (a board clock reset?) or the period is wrong",
                                                  what, span, slots, dt, samples));
  return static_cast<size_t>(slots);
}

/// A table's temperature in the grid's 0.01 degC, as a capture's frames carry it.
double centi_c(double temperature_c) {
  const double c = std::round(temperature_c * 100.0);
  return std::abs(c) < 32768.0 ? c : -32768.0;
}

/// Whether a table's rates are whole counts of one LSB: the smallest non-zero |rate| of the
/// first block of rows that has one, and every rate c * lsb exactly for an int16 c (a NaN is
/// not).
class WholeCounts {
 public:
  /// A block of rows, before its rows are added: the LSB, unless an earlier block gave it.
  void choose(std::span<const double> rates_dps) {
    if (lsb_dps_ > 0.0) return;
    for (double v : rates_dps)
      if (v != 0.0 && std::isfinite(v)) lsb_dps_ = lsb_dps_ > 0.0 ? std::min(lsb_dps_, std::abs(v)) : std::abs(v);
  }
  /// Whether every rate added so far is whole.
  bool add(std::span<const double> rates_dps) {
    for (double v : rates_dps) whole_ = whole_ && (v == 0.0 || (lsb_dps_ > 0.0 && count(v, lsb_dps_) * lsb_dps_ == v));
    return whole_;
  }
  [[nodiscard]] std::optional<double> lsb_dps() const { return whole_ && lsb_dps_ > 0.0 ? std::optional<double>(lsb_dps_) : std::nullopt; }
  /// v / lsb rounded, clamped to int16's range (out of range then fails the exact test).
  static double count(double v, double lsb) { return std::clamp(std::nearbyint(v / lsb), -32768.0, 32767.0); }

 private:
  double lsb_dps_ = 0.0;
  bool whole_ = true;
};

}  // namespace

void SampleGrid::set_layout(int gyros, int axes, bool onboard, bool temperature) {
  gyros_ = gyros;
  axes_ = axes;
  has_onboard_ = onboard;
  has_temperature_ = temperature;
}

void SampleGrid::allocate(size_t slots, bool counts) {
  present_.assign(slots, false);
  const size_t width = (static_cast<size_t>(axes_) + 1) * static_cast<size_t>(gyros_);
  if (counts) counts_ = std::make_shared<SlotStore<std::int16_t>>(slots, width);
  else values_ = std::make_shared<SlotStore<double>>(slots, width);
}

template <typename T>
void SampleGrid::put(size_t s, const std::vector<T>& record) {
  present_[s] = true;
  ++samples_;
  if constexpr (std::is_same_v<T, std::int16_t>) counts_->write(s, record.data());
  else values_->write(s, record.data());
}


namespace {

/// A table's rows as records of [rates (axes * N)][temperatures (N)][on-board rates (3)].
size_t row_record_width(const GyroTable& layout) { return layout.row_width() + static_cast<size_t>(layout.gyros) + 3; }

void table_records(const GyroTable& t, size_t first, size_t count, std::vector<double>& out) {
  const size_t width = t.row_width(), n = static_cast<size_t>(t.gyros), record = row_record_width(t);
  out.assign(count * record, kNan);
  for (size_t j = 0; j < count; ++j) {
    const size_t k = first + j;
    double* r = out.data() + j * record;
    std::copy_n(t.rate_dps.begin() + static_cast<std::ptrdiff_t>(k * width), width, r);
    if (t.has_temperature) std::copy_n(t.temperature_c.begin() + static_cast<std::ptrdiff_t>(k * n), n, r + width);
    if (t.has_onboard) std::copy_n(t.onboard_dps.begin() + static_cast<std::ptrdiff_t>(k * 3), 3, r + width + n);
  }
}

}  // namespace

SampleGrid SampleGrid::from_rows(const GyroTable& layout, std::span<const double> t_s, double dt_s, const RowRecords& read,
                                  std::optional<double> counts_lsb_dps) {
  if (t_s.empty()) throw Error(ErrorKind::kBadInput, "no samples");
  if (!(dt_s > 0.0)) throw Error(ErrorKind::kBadInput, fmt::format("sample period {} s: must be positive", dt_s));
  SampleGrid g;
  g.set_layout(layout.gyros, layout.axes, layout.has_onboard, layout.has_temperature);
  g.t0_s_ = t_s.front();
  g.dt_s_ = dt_s;
  g.allocate(slot_count(t_s.front(), t_s.back(), dt_s, t_s.size(), layout.row_width(), "table"), counts_lsb_dps.has_value());
  g.lsb_dps_ = counts_lsb_dps.value_or(0.0);
  const size_t width = row_record_width(layout);
  std::vector<double> record, rows;
  std::vector<std::int16_t> counts;
  long long last = -1;
  constexpr size_t kRows = 65536;
  for (size_t first = 0; first < t_s.size(); first += kRows) {
    read(first, std::min(kRows, t_s.size() - first), rows);
    for (size_t k = first; k < std::min(first + kRows, t_s.size()); ++k) {
      const long long slot = std::llround((t_s[k] - g.t0_s_) / dt_s);
      if (slot <= last || slot >= static_cast<long long>(g.slots())) {
        ++g.off_grid_;
        continue;
      }
      last = slot;
      g.put_row(layout, rows.data() + (k - first) * width, static_cast<size_t>(slot), record, counts);
    }
  }
  g.finish_store();
  return g;
}

void SampleGrid::put_row(const GyroTable& layout, const double* r, size_t slot, std::vector<double>& record, std::vector<std::int16_t>& counts) {
  const size_t per_slot = layout.row_width(), n = static_cast<size_t>(gyros_);
  record.resize(per_slot + n);
  std::copy_n(r, per_slot, record.begin());
  for (size_t i = 0; i < n; ++i) record[per_slot + i] = layout.has_temperature ? centi_c(r[per_slot + i]) : kNoTemperature;
  if (counts_) {
    counts.resize(per_slot + n);
    for (size_t v = 0; v < per_slot; ++v) counts[v] = static_cast<std::int16_t>(WholeCounts::count(record[v], lsb_dps_));
    for (size_t i = 0; i < n; ++i) counts[per_slot + i] = static_cast<std::int16_t>(record[per_slot + i]);
    put(slot, counts);
  } else {
    put(slot, record);
  }
  if (layout.has_onboard) {
    OnboardOutput o{slot, {r[per_slot + n], r[per_slot + n + 1], r[per_slot + n + 2]}};
    if (std::any_of(o.rate_dps.begin(), o.rate_dps.end(), [](double v) { return std::isfinite(v); })) onboard_.push_back(o);
  }
}

void SampleGrid::make_room(size_t slot) {
  if (slot < present_.size()) return;
  present_.resize(slot + SlotStore<std::int16_t>::kBlockSlots, false);  // a store block's slots at a time
  if (counts_) counts_->grow(present_.size());
  else values_->grow(present_.size());
}

SampleGrid SampleGrid::from_table(const GyroTable& table, double dt_s) {
  return from_rows(table, table.t_s, dt_s, [&table](size_t first, size_t count, std::vector<double>& out) { table_records(table, first, count, out); });
}

SampleGrid SampleGrid::from_csv(const std::filesystem::path& csv, const formats::CsvReadOptions& options, const link::CaptureWindow& window,
                                std::vector<double>& t_s) {
  if (std::optional<SampleGrid> g = csv_in_one_pass(csv, options, window, t_s)) return std::move(*g);
  return csv_in_two_passes(csv, options, window, t_s);
}

namespace {

/// The rows of a block that a window holds (its times from the file's first row).
std::vector<size_t> rows_within(const GyroTable& block, const link::CaptureWindow& window, double t_first) {
  std::vector<size_t> rows;
  for (size_t k = 0; k < block.samples(); ++k)
    if (window.whole() || window.holds(block.t_s[k] - t_first)) rows.push_back(k);
  return rows;
}

/// Rows a CSV reader parses at a time.
constexpr size_t kCsvBlockRows = 65536;

}  // namespace

struct SampleGrid::CsvPass {
  std::optional<double> t_first;  ///< the file's first row, from which a window's times count
  double dt_s = 0.0;              ///< the first block's period
  double gap_slots = 0.0;
  WholeCounts whole;
  std::optional<size_t> base;     ///< the store slot of grid slot 0 (a tail's: its first slot's block)
  long long first = -1, last = -1;  ///< the first and last grid slot filled
  std::vector<double> t_s;        ///< the kept rows' times
  std::vector<double> record, one;
  std::vector<std::int16_t> counts;
  /// A pass that places rows as this one does (its origin, period and counts), none placed yet.
  [[nodiscard]] CsvPass placing_alike() const {
    CsvPass p;
    p.t_first = t_first;
    p.dt_s = dt_s;
    p.gap_slots = gap_slots;
    p.whole = whole;
    return p;
  }
};

struct SampleGrid::CsvTail {
  SampleGrid grid;
  CsvPass pass;
};

bool SampleGrid::start_csv(const GyroTable& block, const std::vector<size_t>& rows, CsvPass& pass) {
  std::vector<double> times;
  for (size_t k : rows) times.push_back(block.t_s[k]);
  pass.dt_s = times.size() > 1 ? sample_period_s(times) : 0.0;
  if (!(pass.dt_s > 0.0)) return false;
  pass.whole.choose(block.rate_dps);
  const size_t per_slot = block.row_width();
  for (size_t k : rows) pass.whole.add(std::span<const double>(block.rate_dps).subspan(k * per_slot, per_slot));
  t0_s_ = times.front();
  allocate(0, pass.whole.lsb_dps().has_value());
  lsb_dps_ = pass.whole.lsb_dps().value_or(0.0);
  pass.gap_slots = gap_slots(pass.dt_s, per_slot);
  return true;
}

bool SampleGrid::place_csv_rows(const GyroTable& block, const std::vector<size_t>& rows, CsvPass& pass, bool counts_checked) {
  const size_t per_slot = block.row_width();
  for (size_t k : rows) {
    if (counts_ && !counts_checked && !pass.whole.add(std::span<const double>(block.rate_dps).subspan(k * per_slot, per_slot))) return false;  // not counts after all
    pass.t_s.push_back(block.t_s[k]);
    const long long slot = std::llround((block.t_s[k] - t0_s_) / pass.dt_s);
    if (slot < 0) return false;  // a tail before the origin: out of order
    if (slot <= pass.last) {
      ++off_grid_;
      continue;
    }
    if (pass.first < 0) {
      pass.first = slot;
      if (!pass.base) pass.base = static_cast<size_t>(slot) / SlotStore<std::int16_t>::kBlockSlots * SlotStore<std::int16_t>::kBlockSlots;
    }
    if (static_cast<double>(slot - pass.first) + 1.0 > kSlotsPerSample * static_cast<double>(pass.t_s.size()) + pass.gap_slots) return false;
    pass.last = slot;
    const size_t at = static_cast<size_t>(slot) - *pass.base;
    make_room(at);
    table_records(block, k, 1, pass.one);
    put_row(block, pass.one.data(), at, pass.record, pass.counts);
  }
  return true;
}

SampleGrid SampleGrid::empty_like() const {
  SampleGrid g;
  g.set_layout(gyros_, axes_, has_onboard_, has_temperature_);
  g.t0_s_ = t0_s_;
  g.lsb_dps_ = lsb_dps_;
  g.allocate(0, counts_ != nullptr);
  return g;
}

std::optional<SampleGrid::CsvTail> SampleGrid::read_csv_tail(formats::GyroCsvReader& reader, const link::CaptureWindow& window, CsvTail tail) {
  GyroTable block = reader.layout();
  try {
    while (reader.read(block, kCsvBlockRows) > 0) {
      if (!tail.grid.place_csv_rows(block, rows_within(block, window, *tail.pass.t_first), tail.pass, false)) return std::nullopt;
      block.clear_rows();
    }
  } catch (const Error&) {
    return std::nullopt;
  }
  tail.grid.finish_store();
  return tail;
}

bool SampleGrid::join_csv_tail(CsvTail&& tail, CsvPass& pass) {
  const CsvPass& more = tail.pass;
  if (more.t_s.empty()) return true;
  if (!pass.t_s.empty() && !(more.t_s.front() > pass.t_s.back())) return false;  // the sequential read names the line
  if (!(more.first > pass.last)) return false;
  const size_t base = *more.base, first = static_cast<size_t>(more.first);
  const SampleGrid& g = tail.grid;
  present_.resize(std::max(present_.size(), base + g.present_.size()), false);
  for (size_t s = first - base; s < g.present_.size(); ++s)
    if (g.present_[s]) present_[base + s] = true;
  if (counts_) counts_->append(*g.counts_, base, first);
  else values_->append(*g.values_, base, first);
  samples_ += g.samples_;
  off_grid_ += g.off_grid_;
  for (OnboardOutput o : g.onboard_) {
    o.slot += base;
    onboard_.push_back(o);
  }
  pass.t_s.insert(pass.t_s.end(), more.t_s.begin(), more.t_s.end());
  pass.last = more.last;
  return true;
}

/// The head of the file is read here and, once the first block has set the grid up, the
/// second half of a large file on another thread (GyroCsvReader::split_in_half): the parse is
/// most of the time, and the halves' rows land on disjoint slots of the same grid.
std::optional<SampleGrid> SampleGrid::csv_in_one_pass(const std::filesystem::path& csv, const formats::CsvReadOptions& options,
                                                      const link::CaptureWindow& window, std::vector<double>& t_s) {
  formats::GyroCsvReader reader(csv, options);
  GyroTable block = reader.layout();
  SampleGrid g;
  g.set_layout(block.gyros, block.axes, block.has_onboard, block.has_temperature);
  CsvPass pass;
  pass.base = 0;
  const auto place_next_block = [&] {
    if (!pass.t_first) pass.t_first = block.t_s.front();
    const std::vector<size_t> rows = rows_within(block, window, *pass.t_first);
    const bool first = !g.counts_ && !g.values_ && !rows.empty();  // start_csv checks its counts
    const bool started = !first || g.start_csv(block, rows, pass);
    const bool placed = started && g.place_csv_rows(block, rows, pass, first);
    block.clear_rows();
    return placed;
  };
  while (!g.counts_ && !g.values_ && reader.read(block, kCsvBlockRows) > 0)
    if (!place_next_block()) return std::nullopt;
  std::unique_ptr<formats::GyroCsvReader> second;
  std::future<std::optional<CsvTail>> tail;
  if ((g.counts_ || g.values_) && (second = reader.split_in_half())) {
    tail = std::async(std::launch::async, read_csv_tail, std::ref(*second), std::cref(window), CsvTail{g.empty_like(), pass.placing_alike()});
  }
  while (reader.read(block, kCsvBlockRows) > 0)
    if (!place_next_block()) return std::nullopt;
  if (tail.valid()) {
    std::optional<CsvTail> rest = tail.get();
    g.finish_store();
    if (!rest || !g.join_csv_tail(std::move(*rest), pass)) return std::nullopt;
  }
  if (pass.t_s.size() < 2) return std::nullopt;  // the two passes name the fault
  g.dt_s_ = sample_period_s(pass.t_s);
  for (double t : pass.t_s)
    if (std::llround((t - g.t0_s_) / g.dt_s_) != std::llround((t - g.t0_s_) / pass.dt_s)) return std::nullopt;  // placed by another period
  (void)slot_count(pass.t_s.front(), pass.t_s.back(), g.dt_s_, pass.t_s.size(), block.row_width(), "table");  // the two passes' refusal
  g.present_.resize(static_cast<size_t>(pass.last) + 1);
  g.finish_store();
  t_s = std::move(pass.t_s);
  return g;
}

SampleGrid SampleGrid::csv_in_two_passes(const std::filesystem::path& csv, const formats::CsvReadOptions& options,
                                         const link::CaptureWindow& window, std::vector<double>& t_s) {
  formats::GyroCsvReader reader(csv, options);
  GyroTable block = reader.layout();
  const size_t width = row_record_width(block);
  DiskTape<double> records(0);
  std::vector<double> kept, one;
  t_s.clear();
  std::optional<double> t_first;
  WholeCounts whole;
  while (reader.read(block, kCsvBlockRows) > 0) {
    if (!t_first) t_first = block.t_s.front();
    whole.choose(block.rate_dps);
    kept.clear();
    for (size_t k : rows_within(block, window, *t_first)) {
      whole.add(std::span<const double>(block.rate_dps).subspan(k * block.row_width(), block.row_width()));
      table_records(block, k, 1, one);
      kept.insert(kept.end(), one.begin(), one.end());
      t_s.push_back(block.t_s[k]);
    }
    const size_t at = records.size();
    records.resize(at + kept.size());
    records.write(at, kept);
    block.clear_rows();
  }
  if (!t_first) throw_bad_input(fmt::format("{}: header only, no samples", csv.string()));
  if (t_s.size() < 2) throw_bad_input(fmt::format("{}: the window [{}, {}) s holds {} rows of the input", csv.string(), window.from_s, window.to_s, t_s.size()));
  SampleGrid g = from_rows(block, t_s, sample_period_s(t_s), [&](size_t first, size_t count, std::vector<double>& out) {
    out.resize(count * width);
    records.read(first * width, out);
  }, whole.lsb_dps());
  g.input_passes_ = 2;
  return g;
}

SampleGrid SampleGrid::from_capture(const std::filesystem::path& dir, link::DecodedCapture& info, const link::CaptureWindow& window) {
  if (std::optional<SampleGrid> g = capture_in_one_pass(dir, info, window)) return std::move(*g);
  return capture_in_two_passes(dir, info, window);
}

template <typename T>
void SampleGrid::put_frame_sample(const link::ScienceFrame& f, int j, size_t slot, std::vector<T>& record) {
  const size_t nn = static_cast<size_t>(gyros_);
  record.resize(4 * nn);
  if constexpr (std::is_same_v<T, std::int16_t>) {
    const std::int16_t* sample = f.raw_counts.data() + static_cast<size_t>(j) * nn * 3;  // [gyro][axis]
    for (size_t i = 0; i < nn; ++i)
      for (size_t a = 0; a < 3; ++a) record[a * nn + i] = sample[i * 3 + a];
  } else {
    for (size_t a = 0; a < 3; ++a)
      for (size_t i = 0; i < nn; ++i) record[a * nn + i] = f.rate_dps(j, static_cast<int>(i), static_cast<int>(a));
  }
  std::copy_n(f.temperature_centi_c.begin(), nn, record.begin() + static_cast<std::ptrdiff_t>(3 * nn));
  put(slot, record);
  if (j == f.m_samples - 1)
    onboard_.push_back({slot, {static_cast<double>(f.fused_dps[0]), static_cast<double>(f.fused_dps[1]), static_cast<double>(f.fused_dps[2])}});
}

std::optional<SampleGrid> SampleGrid::capture_in_one_pass(const std::filesystem::path& dir, link::DecodedCapture& info,
                                                          const link::CaptureWindow& window) {
  SampleGrid g;
  float lsb = 0.0f;
  size_t kept = 0;
  double gaps = 0.0;
  long long last = -1;
  bool two_passes = false;
  std::vector<std::int16_t> record;
  info = link::scan_samples(dir, [&](const link::ScienceFrame& f, int j, double t_s) {
    if (two_passes) return;
    if (kept++ == 0) {
      if (f.period_us == 0) return void(two_passes = true);
      g.set_layout(f.n_gyros, 3, true, true);
      g.t0_s_ = t_s;
      g.dt_s_ = f.period_us * 1e-6;
      lsb = f.lsb_dps;
      g.lsb_dps_ = static_cast<double>(lsb);
      g.allocate(0, true);
      gaps = gap_slots(g.dt_s_, static_cast<size_t>(3 * f.n_gyros));
    }
    const long long slot = std::llround((t_s - g.t0_s_) / g.dt_s_);
    if (f.lsb_dps != lsb || static_cast<double>(slot) + 1.0 > kSlotsPerSample * static_cast<double>(kept) + gaps) return void(two_passes = true);
    if (slot <= last) return void(++g.off_grid_);
    last = slot;
    g.make_room(static_cast<size_t>(slot));
    g.put_frame_sample(f, j, static_cast<size_t>(slot), record);
  }, window);
  if (two_passes || kept == 0) return std::nullopt;
  g.present_.resize(static_cast<size_t>(last) + 1);
  g.finish_store();
  g.off_grid_ += info.samples_out_of_order;
  info.samples_out_of_order = g.off_grid_;
  return g;
}

SampleGrid SampleGrid::capture_in_two_passes(const std::filesystem::path& dir, link::DecodedCapture& info, const link::CaptureWindow& window) {
  // Pass 1: the layout, over the samples decode keeps (scan_samples: one board layout, time
  // order). The first sample fixes N, the period and the grid origin.
  int n = 0;
  std::uint32_t period_us = 0;
  float lsb = 0.0f;
  bool one_lsb = true;
  double t_first = 0.0, t_last = 0.0;
  size_t kept = 0;
  const link::DecodedCapture layout = link::scan_samples(dir, [&](const link::ScienceFrame& f, int, double t_s) {
    if (kept++ == 0) {
      n = f.n_gyros;
      period_us = f.period_us;
      lsb = f.lsb_dps;
      t_first = t_s;
    }
    one_lsb = one_lsb && f.lsb_dps == lsb;
    t_last = t_s;  // increasing
  }, window);
  if (kept == 0 && !window.whole())
    throw Error(ErrorKind::kBadInput, fmt::format("{}: no science frame was received in the window [{}, {}) s from the capture's start",
                                                  dir.string(), window.from_s, window.to_s));
  if (kept == 0) link::throw_no_frames(dir, layout);
  if (period_us == 0) throw Error(ErrorKind::kBadInput, fmt::format("{}: the science frames give a sample period of 0 us", dir.string()));

  SampleGrid g;
  g.set_layout(n, 3, true, true);
  g.t0_s_ = t_first;
  g.dt_s_ = period_us * 1e-6;
  g.lsb_dps_ = static_cast<double>(lsb);
  const size_t arrived = kept + layout.samples_out_of_order;
  g.allocate(slot_count(t_first, t_last, g.dt_s_, arrived, static_cast<size_t>(3 * n), dir.string()), one_lsb);

  // Pass 2: the samples, each into its slot; one that rounds onto a slot already taken is dropped.
  // It reads the records pass 1 read and no later one: a capture still being written grows.
  link::CaptureWindow as_read = window;
  as_read.max_records = layout.archive.records;
  long long last = -1;
  std::vector<std::int16_t> counts;
  std::vector<double> values;
  info = link::scan_samples(dir, [&](const link::ScienceFrame& f, int j, double t_s) {
    const long long slot = std::llround((t_s - g.t0_s_) / g.dt_s_);
    if (slot <= last || slot >= static_cast<long long>(g.slots())) {
      ++g.off_grid_;
      return;
    }
    last = slot;
    if (one_lsb) g.put_frame_sample(f, j, static_cast<size_t>(slot), counts);
    else g.put_frame_sample(f, j, static_cast<size_t>(slot), values);
  }, as_read);
  g.finish_store();
  g.input_passes_ = 2;
  g.off_grid_ += info.samples_out_of_order;
  info.samples_out_of_order = g.off_grid_;
  return g;
}

double SampleGrid::raw_dps(size_t slot, int axis, int gyro) const {
  const size_t at = static_cast<size_t>(axis) * static_cast<size_t>(gyros_) + static_cast<size_t>(gyro);
  if (counts_) return counts_->record(slot)[at] * lsb_dps_;  // as ScienceFrame::rate_dps
  return values_->record(slot)[at];
}

void SampleGrid::read(size_t slot, int axis, double* out, bool compensated) const {
  const size_t n = static_cast<size_t>(gyros_);
  if (!present_[slot]) {
    std::fill_n(out, n, kNan);
    return;
  }
  if (!mounting_.empty() || (compensated && compensating())) {
    for (size_t i = 0; i < n; ++i) out[i] = value_dps(slot, axis, static_cast<int>(i), compensated);
    return;
  }
  const size_t at = static_cast<size_t>(axis) * n;
  if (counts_) {
    const SlotStore<std::int16_t>::Record counts = counts_->record(slot);
    for (size_t i = 0; i < n; ++i) out[i] = counts[at + i] * lsb_dps_;
    return;
  }
  const SlotStore<double>::Record values = values_->record(slot);
  for (size_t i = 0; i < n; ++i) out[i] = values[at + i];
}

void SampleGrid::read_rows(size_t first, size_t count, int axis, double* out, bool compensated) const {
  const bool with_thermal = compensated && compensating();
  if (mounting_.empty() && !with_thermal) return stored_rows(first, count, axis, out);
  const size_t n = static_cast<size_t>(gyros_);
  for (size_t done = 0; done < count; done += kElementChunk) {  // pieces bound the scratch buffers
    const size_t part = std::min(kElementChunk, count - done);
    board_rows(first + done, part, axis, out + done * n);
    if (with_thermal) compensate(first + done, part, axis, 0, gyros_, out + done * n);
  }
}

void SampleGrid::stored_rows(size_t first, size_t count, int axis, double* out) const {
  if (counts_) stored_rows(*counts_, lsb_dps_, first, count, axis, out);
  else stored_rows(*values_, 1.0, first, count, axis, out);
}

void SampleGrid::board_rows(size_t first, size_t count, int axis, double* out) const {
  if (mounting_.empty()) return stored_rows(first, count, axis, out);
  const size_t n = static_cast<size_t>(gyros_);
  thread_local std::array<std::vector<double>, 3> chip;
  for (size_t c = 0; c < 3; ++c) {
    chip[c].resize(count * n);
    stored_rows(first, count, static_cast<int>(c), chip[c].data());
  }
  for (size_t j = 0; j < count; ++j)
    for (size_t i = 0; i < n; ++i)
      out[j * n + i] = present_[first + j] ? core::board_axis(mounting_[i], axis, [&](int c) { return chip[static_cast<size_t>(c)][j * n + i]; }) : kNan;
}

void SampleGrid::compensate(size_t first, size_t count, int axis, int gyro, int width, double* values) const {
  const size_t n = static_cast<size_t>(gyros_), w = static_cast<size_t>(width);
  thread_local std::vector<float> element;
  element.resize(count * n);
  element_c_->read(first * n, element);
  for (size_t j = 0; j < count; ++j) {
    if (!present_[first + j]) continue;
    for (size_t v = 0; v < w; ++v) {
      const int i = gyro + static_cast<int>(v);
      if (const double e = element[j * n + static_cast<size_t>(i)]; std::isfinite(e))
        values[j * w + v] = core::compensated_dps(thermal_, axis, i, e, values[j * w + v]);
    }
  }
}

template <typename T>
void SampleGrid::stored_rows(const SlotStore<T>& store, double scale, size_t first, size_t count, int axis, double* out) const {
  const size_t n = static_cast<size_t>(gyros_), at = static_cast<size_t>(axis) * n;
  for (size_t done = 0; done < count;) {
    const size_t slot = first + done, run = std::min(count - done, SlotStore<T>::kBlockSlots - slot % SlotStore<T>::kBlockSlots);
    const typename SlotStore<T>::Record records = store.record(slot);  // consecutive slots lie side by side
    for (size_t i = 0; i < n; ++i) {
      const T* value = records.first + (at + i) * records.stride;
      for (size_t j = 0; j < run; ++j) out[(done + j) * n + i] = value[j] * scale;
    }
    for (size_t j = 0; j < run; ++j)
      if (!present_[slot + j]) std::fill_n(out + (done + j) * n, n, kNan);
    done += run;
  }
}

double SampleGrid::value_dps(size_t slot, int axis, int gyro, bool compensated) const {
  return value_in({mounting_, compensated ? &thermal_ : nullptr}, slot, axis, gyro);
}

double SampleGrid::value_in(const Reading& how, size_t slot, int axis, int gyro) const {
  if (!present_[slot]) return kNan;
  const double board = how.mounting.empty()
                           ? raw_dps(slot, axis, gyro)
                           : core::board_axis(how.mounting[static_cast<size_t>(gyro)], axis, [&](int c) { return raw_dps(slot, c, gyro); });
  if (!how.thermal || !compensating()) return board;
  const double element = element_c(slot, gyro);
  return std::isfinite(element) ? core::compensated_dps(*how.thermal, axis, gyro, element, board) : board;
}

double SampleGrid::element_c(size_t slot, int gyro) const {
  struct Chunk {
    std::uint64_t grid = 0;
    size_t index = 0;
    std::vector<float> element_c;
  };
  thread_local Chunk last;
  if (last.grid != element_id_ || last.index != slot / kElementChunk) {
    const size_t n = static_cast<size_t>(gyros_), first = slot / kElementChunk * kElementChunk;
    last.element_c.resize(std::min(kElementChunk, slots() - first) * n);
    element_c_->read(first * n, last.element_c);
    last.grid = element_id_;
    last.index = slot / kElementChunk;
  }
  return last.element_c[(slot % kElementChunk) * static_cast<size_t>(gyros_) + static_cast<size_t>(gyro)];
}

void SampleGrid::read_in(const Reading& how, size_t slot, int axis, double* out) const {
  if (!how.mounting.empty() && (axes_ != 3 || static_cast<int>(how.mounting.size()) != gyros_))
    throw_bad_input(fmt::format("a mounting for {} gyros needs 3 axes of {} gyros; the data has {} axes of {}", how.mounting.size(),
                                how.mounting.size(), axes_, gyros_));
  for (size_t i = 0; i < static_cast<size_t>(gyros_); ++i) out[i] = value_in(how, slot, axis, static_cast<int>(i));
}

double SampleGrid::temperature_c(size_t slot, int gyro) const {
  if (!has_temperature_ || !present_[slot]) return kNan;
  const size_t at = static_cast<size_t>(axes_ + 1) * static_cast<size_t>(gyros_) - static_cast<size_t>(gyros_) + static_cast<size_t>(gyro);
  const double c = counts_ ? counts_->record(slot)[at] : values_->record(slot)[at];
  return c == kNoTemperature ? kNan : c / 100.0;  // as ScienceFrame::temperature_c
}

void SampleGrid::temperatures_c(int gyro, size_t first, size_t count, std::vector<double>& out) const {
  out.resize(count);
  if (!has_temperature_) {
    std::fill(out.begin(), out.end(), kNan);
    return;
  }
  const size_t v = static_cast<size_t>(axes_) * static_cast<size_t>(gyros_) + static_cast<size_t>(gyro);
  const auto centi = [](auto c) { return c == kNoTemperature ? kNan : c / 100.0; };  // as temperature_c
  if (counts_) column(*counts_, v, first, out, centi);
  else column(*values_, v, first, out, centi);
}

core::ThermalSamples SampleGrid::thermal_samples() const {
  core::ThermalSamples samples;
  samples.axes = axes();
  samples.gyros = gyros();
  samples.count = slots();
  samples.rows_dps = [this](int a, size_t first, size_t count, std::vector<double>& out) {
    out.resize(count * static_cast<size_t>(gyros_));
    read_rows(first, count, a, out.data(), false);
  };
  samples.temperature_c = [this](int i, size_t first, size_t count, std::vector<double>& out) { temperatures_c(i, first, count, out); };
  return samples;
}

void SampleGrid::set_thermal(const core::ThermalModel& model) {
  thermal_ = model;
  element_c_.reset();
  if (model.empty()) return;
  if (!has_temperature()) throw_bad_input("the model has thermal coefficients, but the data carries no temperatures (temp_c_1..temp_c_N)");
  if (model.gyro_count() != gyros_)  // single-axis gyros compensate with the model's axis x
    throw_bad_input(fmt::format("the thermal model has {} gyros; the data has {} axes of {}", model.gyro_count(), axes_, gyros_));
  const size_t n = static_cast<size_t>(gyros_), steps = slots() * n;
  if (steps <= kIntegralMemorySteps) element_c_ = core::memory_float_tape(steps);
  else element_c_ = std::make_shared<DiskTape<float>>(steps);
  static std::atomic<std::uint64_t> grids{0};
  element_id_ = ++grids;
  core::ThermalLag lag(model.lag_s, dt_s_);
  std::vector<std::vector<double>> readings(n);
  std::vector<double> reading(n);
  std::vector<float> chunk;
  for (size_t first = 0; first < slots(); first += kElementChunk) {
    const size_t count = std::min(kElementChunk, slots() - first);
    for (size_t i = 0; i < n; ++i) temperatures_c(static_cast<int>(i), first, count, readings[i]);
    chunk.resize(count * n);
    for (size_t j = 0; j < count; ++j) {
      for (size_t i = 0; i < n; ++i) reading[i] = readings[i][j];
      const std::span<const double> e = lag.step(reading);
      std::copy(e.begin(), e.end(), chunk.begin() + static_cast<std::ptrdiff_t>(j * n));
    }
    element_c_->write(first * n, chunk);
  }
}

void SampleGrid::set_mounting(std::vector<core::Mounting> mounting) {
  if (!mounting.empty() && (axes_ != 3 || static_cast<int>(mounting.size()) != gyros_))
    throw_bad_input(fmt::format("a mounting for {} gyros needs 3 axes of {} gyros; the data has {} axes of {}", mounting.size(),
                                mounting.size(), axes_, gyros_));
  mounting_ = std::move(mounting);
}


core::StaticSamples SampleGrid::static_samples() const {
  core::StaticSamples samples;
  samples.axes = axes();
  samples.gyros = gyros();
  samples.count = slots();
  samples.channel = [this](int a, int i, size_t first, size_t count, std::vector<double>& c) { channel_samples(a, i, first, count, c); };
  samples.block = [this](int a, size_t first, size_t count, std::vector<double>& out) {
    const auto n = static_cast<size_t>(gyros_);
    out.resize(count * n);
    read_rows(first, count, a, out.data());
  };
  return samples;
}

void SampleGrid::channel_samples(int axis, int gyro, size_t first, size_t count, std::vector<double>& out) const {
  out.resize(count);
  if (mounting_.empty() && !compensating()) return stored_column(axis, gyro, first, out);
  for (size_t done = 0; done < count; done += kElementChunk) {  // pieces bound the scratch buffers
    const std::span<double> part = std::span<double>(out).subspan(done, std::min(kElementChunk, count - done));
    board_column(axis, gyro, first + done, part);
    if (compensating()) compensate(first + done, part.size(), axis, gyro, 1, part.data());
  }
}

void SampleGrid::stored_column(int axis, int gyro, size_t first, std::span<double> out) const {
  const size_t v = static_cast<size_t>(axis) * static_cast<size_t>(gyros_) + static_cast<size_t>(gyro);
  if (counts_) column(*counts_, v, first, out, [this](std::int16_t c) { return c * lsb_dps_; });
  else column(*values_, v, first, out, [](double value) { return value; });
}

void SampleGrid::board_column(int axis, int gyro, size_t first, std::span<double> out) const {
  if (mounting_.empty()) return stored_column(axis, gyro, first, out);
  thread_local std::array<std::vector<double>, 3> chip;
  for (size_t c = 0; c < 3; ++c) {
    chip[c].resize(out.size());
    stored_column(static_cast<int>(c), gyro, first, chip[c]);
  }
  const core::Mounting& m = mounting_[static_cast<size_t>(gyro)];
  for (size_t j = 0; j < out.size(); ++j)
    out[j] = present_[first + j] ? core::board_axis(m, axis, [&](int c) { return chip[static_cast<size_t>(c)][j]; }) : kNan;
}

template <typename T, typename Value>
void SampleGrid::column(const SlotStore<T>& store, size_t v, size_t first, std::span<double> out, Value value) const {
  thread_local std::vector<T> block(SlotStore<T>::kBlockSlots);
  for (size_t done = 0; done < out.size(); done += block.size()) {
    const size_t count = std::min(block.size(), out.size() - done);
    store.column(v, first + done, std::span<T>(block.data(), count));
    for (size_t j = 0; j < count; ++j) out[done + j] = present_[first + done + j] ? value(block[j]) : kNan;
  }
}

void SampleGrid::finish_store() {
  if (counts_) counts_->finish();
  if (values_) values_->finish();
}

std::vector<double> SampleGrid::axis_samples(int axis) const {
  const size_t n = static_cast<size_t>(gyros_);
  std::vector<double> out(slots() * n);
  for (size_t s = 0; s < slots(); ++s) read(s, axis, out.data() + s * n);
  return out;
}

double SampleGrid::max_gap_s() const {
  size_t run = 0, longest = 0;
  for (const auto p : present_) {
    run = p ? 0 : run + 1;
    longest = std::max(longest, run);
  }
  return static_cast<double>(longest) * dt_s_;
}

}  // namespace gyrofuse::pipeline
