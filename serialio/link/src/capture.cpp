#include "gyrofuse/link/capture.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <fstream>
#include <limits>
#include <nlohmann/json.hpp>
#include <thread>

#include "gyrofuse/base/error.hpp"

namespace gyrofuse::link {

namespace {

std::string utc_now() {
  const auto now = std::chrono::system_clock::now();
  const std::time_t t = std::chrono::system_clock::to_time_t(now);
  std::tm tm{};
  gmtime_r(&t, &tm);
  char buf[32];
  std::strftime(buf, sizeof buf, "%Y-%m-%dT%H:%M:%SZ", &tm);
  return buf;
}

std::string json_string(const std::string& s) { return nlohmann::json(s).dump(); }

/// An object's members as the archive's event fields: its JSON without the braces.
std::string json_fields(const nlohmann::json& object) {
  const std::string text = object.dump();
  return text.size() > 2 ? text.substr(1, text.size() - 2) : std::string();
}

void write_meta(const std::filesystem::path& dir, const nlohmann::json& meta) {
  const auto tmp = dir / (std::string(kMetaName) + ".partial");
  {
    std::ofstream out(tmp);
    out << meta.dump(2) << '\n';
  }
  std::filesystem::rename(tmp, dir / kMetaName);
}


}  // namespace

nlohmann::json to_json(const LinkStats& s) {
  return {{"bytes_total", s.bytes_total},
          {"bytes_in_good_frames", s.bytes_in_good_frames},
          {"bytes_skipped", s.bytes_skipped},
          {"bytes_rejected", s.bytes_rejected},
          {"bytes_truncated", s.bytes_truncated},
          {"frames_good", s.frames_good},
          {"frames_science", s.frames_science},
          {"frames_housekeeping", s.frames_housekeeping},
          {"frames_rejected_crc", s.frames_rejected_crc},
          {"frames_rejected_header", s.frames_rejected_header},
          {"frames_rejected_length", s.frames_rejected_length},
          {"frames_unknown_apid", s.frames_unknown_apid},
          {"sequence_gaps", s.sequence_gaps},
          {"frames_missing", s.frames_missing}};
}

bool is_capture_dir(const std::filesystem::path& path) {
  std::error_code ec;
  return std::filesystem::is_directory(path, ec) && std::filesystem::exists(path / kArchiveName, ec);
}

namespace {

/// The archive's path in a capture directory, created as needed: a directory that cannot be
/// created is the capture's storage failing, Error(kLink), as a full disk is.
std::filesystem::path archive_in(const std::filesystem::path& dir) {
  std::error_code ec;
  std::filesystem::create_directories(dir, ec);
  if (ec) throw Error(ErrorKind::kLink, fmt::format("{}: cannot create the capture directory: {}", dir.string(), ec.message()));
  return dir / kArchiveName;
}

/// One capture: the link read into the archive, with the live decode of what was stored.
class Recorder {
 public:
  explicit Recorder(const CaptureOptions& o)
      : o_(o),
        archive_(archive_in(o.out_dir), {}, o.volume),
        live_({[this](const ScienceFrame& f, std::uint64_t) { samples_ += f.m_samples; },
               [this](const Housekeeping& h, std::uint64_t) { board_ = h; }, {}}) {}

  CaptureResult run();
  [[nodiscard]] const std::optional<Housekeeping>& board() const { return board_; }

 private:
  using clock = std::chrono::steady_clock;
  double elapsed() const { return std::chrono::duration<double>(clock::now() - start_).count(); }
  bool done() const {
    return stopped_ || (o_.stop && o_.stop->load()) || (o_.duration_s > 0.0 && elapsed() >= o_.duration_s);
  }
  void read_until_unplugged(ByteLink& port);
  void store(std::span<const std::uint8_t> chunk);
  void store_event(const std::string& event, const std::string& fields);
  void refused(std::uint64_t bytes);
  void retry_storing();
  void report(bool force);
  void finish();

  const CaptureOptions& o_;
  ArchiveWriter archive_;
  Decoder live_;
  CaptureResult result_;
  std::optional<Housekeeping> board_;
  std::uint64_t samples_ = 0;
  clock::time_point start_ = clock::now(), last_status_ = clock::now(), last_retry_{};
  std::uint64_t bytes_at_status_ = 0, not_stored_since_gap_ = 0;
  bool storing_ = true, stopped_ = false;
  std::string state_ = "waiting";
  std::optional<SerialCounters> counters_;
};

void Recorder::report(bool force) {
  if (!o_.status || (!force && clock::now() - last_status_ < std::chrono::milliseconds(500))) return;
  const double dt = std::chrono::duration<double>(clock::now() - last_status_).count();
  const std::string state = storing_ ? state_
                                     : fmt::format("NOT STORING ({}): {} bytes lost so far; {}", archive_.write_error(),
                                                   result_.bytes_not_stored, state_);
  o_.status({state, live_.stats(), samples_, dt > 0 ? (live_.stats().bytes_total - bytes_at_status_) / dt : 0.0, result_.unplugs,
             elapsed(), counters_, board_ ? board_->serial : std::string()});
  last_status_ = clock::now();
  bytes_at_status_ = live_.stats().bytes_total;
}

/// The disk refused a record: keep what is synced; stop, or go on without storing.
void Recorder::refused(std::uint64_t bytes) {
  if (result_.write_error.empty()) result_.write_error = archive_.write_error();
  result_.bytes_not_stored += bytes;
  not_stored_since_gap_ += bytes;
  storing_ = false;
  last_retry_ = clock::now();
  if (!o_.keep_going) stopped_ = true;
}

/// With keep_going, every retry_interval_s: a "gap" event that says how much was lost; when the
/// disk takes it, storing resumes.
void Recorder::retry_storing() {
  if (clock::now() - last_retry_ < std::chrono::duration<double>(o_.retry_interval_s)) return;
  last_retry_ = clock::now();
  if (!archive_.event("gap", fmt::format("\"bytes_not_stored\":{},\"cause\":{}", not_stored_since_gap_,
                                        json_string(archive_.write_error()))))
    return;
  storing_ = true;
  not_stored_since_gap_ = 0;
}

void Recorder::store(std::span<const std::uint8_t> chunk) {
  if (!storing_) retry_storing();
  if (!storing_ || !archive_.data(chunk)) return refused(chunk.size());
  live_.push(chunk);  // the live statistics are those of the archive
}

void Recorder::store_event(const std::string& event, const std::string& fields) {
  if (!storing_) retry_storing();
  if (storing_ && !archive_.event(event, fields)) refused(0);
}

void Recorder::read_until_unplugged(ByteLink& port) {
  std::vector<std::uint8_t> buf(1 << 16);
  const std::string path = port.where();
  const auto base = port.counters();
  while (!done()) {
    const ReadResult r = port.read(buf, 100);
    if (r.status == ReadStatus::kData) {
      store({buf.data(), r.bytes});
      result_.last_data_s = elapsed();
    } else if (r.status != ReadStatus::kTimeout) {
      store_event(r.status == ReadStatus::kHangup ? "unplug" : "error",
                  fmt::format("\"path\":{},\"cause\":{}", json_string(path), json_string(r.message)));
      ++result_.unplugs;
      result_.connected_at_end = false;
      state_ = "waiting: " + path + ": " + r.message;
      break;
    }
    if (const auto c = port.counters(); c && base)
      counters_ = SerialCounters{c->overrun - base->overrun, c->buffer_overrun - base->buffer_overrun, c->frame - base->frame,
                                 c->parity - base->parity};
    if (storing_ && !archive_.sync_if_due()) refused(0);
    report(false);
  }
  if (counters_ && (counters_->overrun || counters_->buffer_overrun))
    store_event("overrun", fmt::format("\"overrun\":{},\"buffer_overrun\":{}", counters_->overrun, counters_->buffer_overrun));
}

CaptureResult Recorder::run() {
  if (!o_.source) throw Error(ErrorKind::kLink, "capture: no link source given");
  LinkSource& source = *o_.source;
  double backoff_s = 0.1;
  while (!done()) {
    std::string error;
    std::unique_ptr<ByteLink> port = source.connect(error);
    if (!port) {
      state_ = "waiting: " + error;
      report(false);
      source.wait_for_device(backoff_s, [this] { return done(); });
      backoff_s = std::min(2.0, backoff_s * 2.0);
      continue;
    }
    backoff_s = 0.1;
    store_event(result_.ever_connected ? "replug" : "open",
                fmt::format("\"port\":{},\"path\":{}", json_string(source.name()), json_string(port->where())));
    store_event("settings", json_fields(source.settings()));
    result_.ever_connected = true;
    state_ = "connected " + port->where();
    result_.connected_at_end = true;
    read_until_unplugged(*port);
  }
  finish();
  return result_;
}

void Recorder::finish() {
  store_event("close", fmt::format("\"elapsed_s\":{:.3f}", elapsed()));
  if (storing_ && !archive_.sync()) refused(0);
  live_.finish();
  result_.stats = live_.stats();
  result_.board = board_;
  report(true);
}

/// t_ns - t0_ns in s: exact for every archive a writer made; a damaged archive may hold any
/// int64, whose difference would overflow, so those are subtracted as doubles.
double elapsed_s(std::int64_t t_ns, std::int64_t t0_ns) {
  constexpr std::int64_t kMin = std::numeric_limits<std::int64_t>::min(), kMax = std::numeric_limits<std::int64_t>::max();
  const bool fits = t0_ns >= 0 ? t_ns >= kMin + t0_ns : t_ns <= kMax + t0_ns;
  return fits ? static_cast<double>(t_ns - t0_ns) * 1e-9 : (static_cast<double>(t_ns) - static_cast<double>(t0_ns)) * 1e-9;
}

nlohmann::json start_meta(const CaptureOptions& o) {
  return {{"tool", "gyrofuse"}, {"tool_version", o.tool_version}, {"port", o.source ? o.source->name() : ""},
          {"link", o.source ? o.source->settings() : nlohmann::json()}, {"start_utc", utc_now()}, {"board", nullptr}};
}

}  // namespace

CaptureResult run_capture(const CaptureOptions& o) {
  Recorder recorder(o);
  nlohmann::json meta = start_meta(o);
  write_meta(o.out_dir, meta);
  const CaptureResult result = recorder.run();
  meta["end_utc"] = utc_now();
  if (const auto& b = recorder.board()) meta["board"] = {{"serial", b->serial}, {"firmware", b->firmware}, {"gyro_part", b->gyro_part}};
  meta["live_stats"] = to_json(result.stats);
  meta["unplugs"] = result.unplugs;
  if (result.bytes_not_stored > 0) meta["bytes_not_stored"] = result.bytes_not_stored;
  write_meta(o.out_dir, meta);
  if (!result.ever_connected)
    throw Error(ErrorKind::kLink, fmt::format("{}: the device never appeared; the empty capture is in {}", o.source->name(),
                                              o.out_dir.string()));
  if (result.bytes_not_stored > 0 && !o.keep_going)
    throw Error(ErrorKind::kLink, fmt::format("{}; the capture stopped: {} bytes received were not stored; the archive holds "
                                              "and has synced every byte before that",
                                              result.write_error, result.bytes_not_stored));
  return result;
}

void LinkTimeline::add(double t_s, std::uint64_t frames_good, std::uint64_t frames_rejected, std::uint64_t sequence_gaps) {
  last_s_ = std::max(last_s_, t_s);
  const auto second = static_cast<std::uint64_t>(last_s_);
  cover(second);
  if (records_ > 0 && second != second_) close_second(second);
  second_ = second;
  Bin& b = bin_of(second);
  b.frames_good += frames_good - good_;
  b.frames_rejected += frames_rejected - rejected_;
  b.sequence_gaps += sequence_gaps - gaps_;
  good_in_second_ += frames_good - good_;
  rejected_in_second_ += frames_rejected - rejected_;
  good_ = frames_good;
  rejected_ = frames_rejected;
  gaps_ = sequence_gaps;
  ++records_;
}

void LinkTimeline::cover(std::uint64_t second) {
  for (; second / width_s_ >= kMaxBins; width_s_ *= 2) {
    std::vector<Bin> wider((bins_.size() + 1) / 2);
    for (std::size_t k = 0; k < bins_.size(); ++k) {
      Bin& w = wider[k / 2];
      const Bin& b = bins_[k];
      w.frames_good += b.frames_good;
      w.frames_rejected += b.frames_rejected;
      w.sequence_gaps += b.sequence_gaps;
      w.fewest_good_per_s = std::min(w.fewest_good_per_s, b.fewest_good_per_s);
      w.most_good_per_s = std::max(w.most_good_per_s, b.most_good_per_s);
      w.most_rejected_per_s = std::max(w.most_rejected_per_s, b.most_rejected_per_s);
    }
    bins_ = std::move(wider);
  }
  if (bins_.size() <= second / width_s_) bins_.resize(second / width_s_ + 1);
}

void LinkTimeline::close_second(std::uint64_t next_second) {
  Bin& b = bin_of(second_);
  b.fewest_good_per_s = std::min(b.fewest_good_per_s, good_in_second_);
  b.most_good_per_s = std::max(b.most_good_per_s, good_in_second_);
  b.most_rejected_per_s = std::max(b.most_rejected_per_s, rejected_in_second_);
  good_in_second_ = rejected_in_second_ = 0;
  // The seconds in between received nothing: no good frame in them.
  if (next_second > second_ + 1)
    for (std::uint64_t k = (second_ + 1) / width_s_; k <= (next_second - 1) / width_s_; ++k) bins_[k].fewest_good_per_s = 0;
}

DecodedCapture scan_capture(const std::filesystem::path& dir, const std::function<void(const ScienceFrame&)>& on_frame,
                            const CaptureWindow& window) {
  const auto archive_path = dir / kArchiveName;
  if (!std::filesystem::exists(archive_path))
    throw Error(ErrorKind::kBadInput, fmt::format("{}: not a capture directory (no {})", dir.string(), kArchiveName));
  DecodedCapture out;
  Decoder decoder({[&](const ScienceFrame& f, std::uint64_t) { on_frame(f); },
                   [&](const Housekeeping& h, std::uint64_t) { out.housekeeping = h; }, {}});
  std::optional<std::int64_t> t0;
  std::uint64_t seen = 0;
  out.archive = read_archive_volumes(archive_path, [&](const ArchiveRecord& r) {
    if (++seen > window.max_records) return;
    if (!t0) t0 = r.mono_ns;
    const double t = elapsed_s(r.mono_ns, *t0);
    if (!window.whole() && !window.holds(t)) return;  // a damaged archive may step back in time
    if (r.type == RecordType::kData) {
      decoder.push(r.payload);
      const LinkStats& s = decoder.stats();
      out.timeline.add(t, s.frames_good, s.frames_rejected_crc + s.frames_rejected_header + s.frames_rejected_length, s.sequence_gaps);
    } else {
      out.events.emplace_back(reinterpret_cast<const char*>(r.payload.data()), r.payload.size());
      const auto j = nlohmann::json::parse(out.events.back(), nullptr, false);
      out.timeline.events.emplace_back(t, j.is_object() && j.contains("event") && j["event"].is_string() ? j["event"].get<std::string>() : "?");
    }
  }, window.from_volume);
  decoder.finish();
  out.stats = decoder.stats();
  out.first_refusal = decoder.first_refusal();
  return out;
}

DecodedCapture scan_samples(const std::filesystem::path& dir,
                            const std::function<void(const ScienceFrame&, int j, double t_s)>& on_sample, const CaptureWindow& window) {
  int gyros = 0;
  double last_t = -INFINITY;
  std::uint64_t out_of_order = 0;
  DecodedCapture out = scan_capture(dir, [&](const ScienceFrame& f) {
    if (gyros == 0) gyros = f.n_gyros;
    if (f.n_gyros != gyros) return;  // a different board layout mid-capture
    for (int j = 0; j < f.m_samples; ++j) {
      const double ts = f.sample_time_s(j);
      if (!(ts > last_t + 1e-9)) {
        ++out_of_order;
        continue;
      }
      last_t = ts;
      on_sample(f, j, ts);
    }
  }, window);
  out.samples_out_of_order = out_of_order;
  return out;
}

namespace {

/// A table of the capture's layout without rows: 3 axes, the on-board columns, temperatures.
GyroTable capture_layout() {
  GyroTable t;
  t.axes = 3;
  t.has_onboard = true;
  t.has_temperature = true;
  return t;
}

/// Sample j of a frame as the table's next row, at board time t_s.
void append_sample(GyroTable& t, const ScienceFrame& f, int j, double t_s) {
  t.gyros = f.n_gyros;
  t.t_s.push_back(t_s);
  for (int a = 0; a < 3; ++a)
    for (int i = 0; i < f.n_gyros; ++i) t.rate_dps.push_back(f.rate_dps(j, i, a));
  for (int a = 0; a < 3; ++a) t.onboard_dps.push_back(j == f.m_samples - 1 ? static_cast<double>(f.fused_dps[static_cast<size_t>(a)]) : NAN);
  for (int i = 0; i < f.n_gyros; ++i) t.temperature_c.push_back(f.temperature_c(i));
}

}  // namespace

DecodedCapture decode_capture(const std::filesystem::path& dir) {
  GyroTable t = capture_layout();
  DecodedCapture out = scan_samples(dir, [&](const ScienceFrame& f, int j, double ts) { append_sample(t, f, j, ts); });
  out.table = std::move(t);
  if (out.table.t_s.empty()) throw_no_frames(dir, out);
  return out;
}

DecodedCapture decode_capture_blocks(const std::filesystem::path& dir, std::size_t rows, const std::function<void(const GyroTable&)>& on_block) {
  GyroTable block = capture_layout();
  std::size_t total = 0;
  DecodedCapture out = scan_samples(dir, [&](const ScienceFrame& f, int j, double ts) {
    append_sample(block, f, j, ts);
    ++total;
    if (block.samples() < rows) return;
    on_block(block);
    block.clear_rows();
  });
  if (block.samples() > 0) on_block(block);
  if (total == 0) throw_no_frames(dir, out);
  return out;
}

void throw_no_frames(const std::filesystem::path& dir, const DecodedCapture& d) {
  const LinkStats& s = d.stats;
  std::string causes;
  for (const auto& [count, what] : {std::pair{s.frames_rejected_header, "at the header"}, {s.frames_rejected_length, "at the length check"},
                                    {s.frames_rejected_crc, "at the CRC"}, {s.frames_unknown_apid, "for an unknown APID"}})
    if (count > 0) causes += fmt::format("{}{} refused {}", causes.empty() ? "" : ", ", count, what);
  std::string why;
  if (d.first_refusal)
    why = fmt::format(": {}; the first, at byte {}, needs {}", causes, d.first_refusal->offset, d.first_refusal->why);
  else if (s.frames_housekeeping > 0)
    why = fmt::format(": only {} housekeeping frame(s)", s.frames_housekeeping);
  else
    why = ": no sync marker 1A CF FC 1D with a valid frame";
  throw Error(ErrorKind::kBadInput, fmt::format("{}: no science frame decoded from {} bytes{}{}", dir.string(), s.bytes_total, why,
                                                d.archive.truncated ? " (" + d.archive.note + ")" : ""));
}

}  // namespace gyrofuse::link
