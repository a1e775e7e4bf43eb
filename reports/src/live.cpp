#include "gyrofuse/reports/live.hpp"

#include <fcntl.h>
#include <fmt/chrono.h>
#include <fmt/format.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <csignal>
#include <deque>
#include <fstream>

#include "gyrofuse/core/running_allan.hpp"
#include "gyrofuse/render/figures.hpp"
#include "gyrofuse/render/renderer.hpp"
#include "gyrofuse/reports/html.hpp"
#include "gyrofuse/reports/statistics.hpp"
#include "gyrofuse/base/atomic_file.hpp"
#include "gyrofuse/link/capture.hpp"

extern char** environ;

namespace gyrofuse::reports {

namespace {

namespace fs = std::filesystem;
constexpr const char* kAxisNames[3] = {"x", "y", "z"};

/// What the page shows, gathered in one pass over the archive.
struct LiveData {
  int gyros = 0;
  double period_s = 0.0, first_t_s = NAN, last_t_s = NAN;
  std::size_t samples = 0;
  std::deque<double> t_s;                    ///< the window's samples
  std::deque<std::vector<double>> rates_dps; ///< [a * gyros + i] per sample
  std::deque<std::pair<double, std::array<double, 3>>> onboard;
  std::vector<core::RunningAllan> allan;     ///< [a * gyros + i]
  link::DecodedCapture decoded;
  std::size_t volumes = 1, volumes_read = 1;  ///< the archive's, and the last ones read
};

void add_sample(LiveData& d, const link::ScienceFrame& f, int j, double t_s, double window_s) {
  if (d.gyros == 0) {
    d.gyros = f.n_gyros;
    d.period_s = f.period_us * 1e-6;
    d.first_t_s = t_s;
    d.allan.assign(static_cast<std::size_t>(3 * d.gyros), core::RunningAllan(d.period_s));
  }
  // A gap restarts the running averages, so none spans it.
  const bool gap = std::isfinite(d.last_t_s) && t_s - d.last_t_s > 1.5 * d.period_s;
  std::vector<double> row(static_cast<std::size_t>(3 * d.gyros));
  for (int a = 0; a < 3; ++a)
    for (int i = 0; i < d.gyros; ++i) {
      const std::size_t c = static_cast<std::size_t>(a * d.gyros + i);
      row[c] = f.rate_dps(j, i, a);
      if (gap) d.allan[c].push(NAN);
      d.allan[c].push(row[c]);
    }
  d.t_s.push_back(t_s);
  d.rates_dps.push_back(std::move(row));
  if (j == f.m_samples - 1) d.onboard.push_back({t_s, {f.fused_dps[0], f.fused_dps[1], f.fused_dps[2]}});
  while (!d.t_s.empty() && d.t_s.front() < t_s - window_s) {
    d.t_s.pop_front();
    d.rates_dps.pop_front();
  }
  while (!d.onboard.empty() && d.onboard.front().first < t_s - window_s) d.onboard.pop_front();
  d.last_t_s = t_s;
  ++d.samples;
}

/// The last two volumes of the archive (all of one that has no volumes), so that a refresh costs
/// the same on the seventh day of a capture as in its second hour: volumes are numbered without
/// gaps, so the position is the number.
LiveData read_capture(const LivePageOptions& o) {
  LiveData d;
  d.volumes = std::max<std::size_t>(1, link::archive_volumes(o.capture_dir / link::kArchiveName).size());
  link::CaptureWindow window;
  window.from_volume = static_cast<std::uint32_t>(d.volumes > 2 ? d.volumes - 2 : 0);
  d.volumes_read = d.volumes - window.from_volume;
  d.decoded = link::scan_samples(
      o.capture_dir, [&](const link::ScienceFrame& f, int j, double t_s) { add_sample(d, f, j, t_s, o.window_s); }, window);
  return d;
}

render::Figure trace_figure(const LiveData& d, int axis) {
  render::TimeSeriesInput ts;
  ts.axis_name.push_back(kAxisNames[axis][0]);
  ts.t_s.assign(d.t_s.begin(), d.t_s.end());
  for (int i = 0; i < d.gyros; ++i) {
    std::vector<double> g;
    for (const auto& row : d.rates_dps) g.push_back(row[static_cast<std::size_t>(axis * d.gyros + i)]);
    ts.raw_dps.push_back(std::move(g));
  }
  for (const auto& [t, v] : d.onboard) {
    ts.onboard_t_s.push_back(t);
    ts.onboard_dps.push_back(v[static_cast<std::size_t>(axis)]);
  }
  return render::time_series_figure(ts);
}

render::Figure allan_live_figure(const LiveData& d) {
  const render::Rgb colors[3] = {render::palette::kBlue, render::palette::kOrange, render::palette::kGreen};
  std::vector<render::AllanSeries> series;
  for (int a = 0; a < 3; ++a)
    for (int i = 0; i < d.gyros; ++i) {
      render::AllanSeries s;
      s.label = i == 0 ? fmt::format("axis {}, every gyro", kAxisNames[a]) : "";
      s.color = colors[a];
      for (const auto& p : d.allan[static_cast<std::size_t>(a * d.gyros + i)].curve()) {
        s.tau_s.push_back(p.tau_s);
        s.adev_dps.push_back(p.adev);
        // 68 % interval for white rate noise: differences / chi2 dof (IEEE 952 Annex C).
        const double rel = 1.0 / std::sqrt(2.0 * static_cast<double>(p.differences));
        s.ci_lo_dps.push_back(p.adev * (1.0 - rel));
        s.ci_hi_dps.push_back(p.adev * (1.0 + rel));
      }
      series.push_back(std::move(s));
    }
  return render::allan_figure(series, {}, "Running Allan deviation of the capture so far (non-overlapping, octave tau)");
}

struct ChannelStats {
  double mean_dps = NAN, sigma_dps = NAN;
};

ChannelStats window_stats(const LiveData& d, std::size_t channel) {
  ChannelStats s;
  const double n = static_cast<double>(d.rates_dps.size());
  if (d.rates_dps.size() < 2) return s;
  double sum = 0.0, ss = 0.0;
  for (const auto& row : d.rates_dps) sum += row[channel];
  s.mean_dps = sum / n;
  for (const auto& row : d.rates_dps) ss += (row[channel] - s.mean_dps) * (row[channel] - s.mean_dps);
  s.sigma_dps = std::sqrt(ss / (n - 1.0));
  return s;
}

/// Why a gyro stands out from the array on an axis, or "" (docs/reports.md, "Live page"):
/// constant output, a 1-sigma over 3 times the array's median, or a mean more than 10 median
/// sigmas from the array's median mean (a stuck bias, or a chip mounted the other way in motion).
std::string anomaly(const ChannelStats& s, double median_mean, double median_sigma) {
  if (!std::isfinite(s.sigma_dps)) return "";
  if (s.sigma_dps == 0.0) return "constant output";
  if (median_sigma > 0.0 && s.sigma_dps > 3.0 * median_sigma) return "noisy: 1σ over 3× the array's median";
  if (median_sigma > 0.0 && std::abs(s.mean_dps - median_mean) > 10.0 * median_sigma)
    return "offset: mean over 10 median σ from the array's";
  return "";
}

std::string sanity_table(const LiveData& d) {
  std::string h = "<h2>Gyros over the last window</h2>\n<table><tr><th>gyro</th>";
  for (const char* a : kAxisNames) h += fmt::format("<th>mean {0} (deg/s)</th><th>1&sigma; {0} (deg/s)</th>", a);
  h += "<th>flags</th></tr>\n";
  std::vector<std::vector<ChannelStats>> stats(3);
  std::vector<double> median_mean(3), median_sigma(3);
  for (int a = 0; a < 3; ++a) {
    std::vector<double> means, sigmas;
    for (int i = 0; i < d.gyros; ++i) {
      stats[static_cast<std::size_t>(a)].push_back(window_stats(d, static_cast<std::size_t>(a * d.gyros + i)));
      means.push_back(stats[static_cast<std::size_t>(a)].back().mean_dps);
      sigmas.push_back(stats[static_cast<std::size_t>(a)].back().sigma_dps);
    }
    median_mean[static_cast<std::size_t>(a)] = median_finite(means);
    median_sigma[static_cast<std::size_t>(a)] = median_finite(sigmas);
  }
  for (int i = 0; i < d.gyros; ++i) {
    std::string row = fmt::format("<tr><td>gyro {}</td>", i + 1), flags;
    for (std::size_t a = 0; a < 3; ++a) {
      const ChannelStats& s = stats[a][static_cast<std::size_t>(i)];
      row += fmt::format("<td>{:.4f}</td><td>{:.4f}</td>", s.mean_dps, s.sigma_dps);
      if (const std::string why = anomaly(s, median_mean[a], median_sigma[a]); !why.empty())
        flags += fmt::format("{}{}: {}", flags.empty() ? "" : "; ", kAxisNames[a], why);
    }
    h += row + "<td class=\"flag\">" + html_escape(flags) + "</td></tr>\n";
  }
  return h + "</table>\n";
}

std::string link_table(const LiveData& d) {
  const link::LinkStats& s = d.decoded.stats;
  int unplugs = 0;
  for (const auto& [t, name] : d.decoded.timeline.events) unplugs += name == "unplug" ? 1 : 0;
  const std::string last_event = d.decoded.timeline.events.empty() ? "none" : d.decoded.timeline.events.back().second;
  const std::string scope =
      d.volumes_read == d.volumes ? ""
                                  : fmt::format("<p>Of the archive's last {} volumes (of {}): the link counts and the Allan deviation "
                                                "cover them, so that each refresh reads a bounded part of a long capture.</p>\n",
                                                d.volumes_read, d.volumes);
  return fmt::format("<h2>Link</h2>\n{}<table><tr><th>good frames</th><th>CRC failures</th><th>rejected (header, length)</th>"
                     "<th>sequence gaps</th><th>frames missing</th><th>unplugs</th><th>last link event</th><th>bytes</th></tr>\n"
                     "<tr><td>{}</td><td>{}</td><td>{}, {}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr></table>\n",
                     scope, s.frames_good, s.frames_rejected_crc, s.frames_rejected_header, s.frames_rejected_length, s.sequence_gaps,
                     s.frames_missing, unplugs, html_escape(last_event), s.bytes_total);
}

std::string page(const LivePageOptions& o, const LiveData& d, const std::vector<std::string>& figures) {
  const auto now = std::chrono::system_clock::to_time_t(std::chrono::system_clock::now());
  std::string h = fmt::format(
      "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><meta http-equiv=\"refresh\" content=\"{:.0f}\">"
      "<title>gyrofuse live: {}</title><style>body{{font-family:sans-serif;margin:2em;color:#222}}table{{border-collapse:"
      "collapse;margin:1em 0}}td,th{{border:1px solid #bbb;padding:3px 8px;text-align:right}}th{{background:#eee}}"
      ".flag{{color:#b00;text-align:left}}img{{max-width:100%;border:1px solid #ddd}}</style></head><body>\n"
      "<h1>gyrofuse live</h1>\n<p>Capture <code>{}</code>. Page written {:%Y-%m-%dT%H:%M:%S}Z from the archive so far; "
      "it reloads every {:.0f} s.</p>\n",
      o.refresh_s, html_escape(o.capture_dir.string()), html_escape(o.capture_dir.string()), fmt::gmtime(now), o.refresh_s);
  h += link_table(d);
  if (d.samples == 0) return h + "<p>No science frame yet.</p>\n</body></html>\n";
  h += fmt::format("<p>{} gyros, {} samples over {:.1f} s of board time (to board time {:.2f} s).</p>\n", d.gyros, d.samples,
                   d.last_t_s - d.first_t_s, d.last_t_s);
  h += sanity_table(d);
  for (const std::string& f : figures) h += "<p><img src=\"" + html_escape(f) + "\" alt=\"" + html_escape(f) + "\"></p>\n";
  return h + "</body></html>\n";
}

}  // namespace

void write_live_page(const LivePageOptions& o) {
  const LiveData d = read_capture(o);
  create_output_directory(o.live_dir);
  std::vector<std::string> figures;
  if (d.samples > 0) {
    render::Renderer renderer;
    for (int a = 0; a < 3; ++a) {
      figures.push_back(fmt::format("live_{}.png", kAxisNames[a]));
      renderer.render(trace_figure(d, a), o.live_dir / (figures.back() + ".partial"));
    }
    figures.push_back("live_allan.png");
    renderer.render(allan_live_figure(d), o.live_dir / (figures.back() + ".partial"));
    for (const std::string& f : figures) fs::rename(o.live_dir / (f + ".partial"), o.live_dir / f);
  }
  write_file_atomically(o.live_dir / "index.html", page(o, d, figures));
}

LiveRefresher::LiveRefresher(std::vector<std::string> argv, double interval_s, fs::path log)
    : argv_(std::move(argv)), interval_s_(interval_s), log_(std::move(log)), thread_([this] { loop(); }) {}

LiveRefresher::~LiveRefresher() {
  stop_ = true;
  thread_.join();
}

namespace {

pid_t spawn_logged(const std::vector<std::string>& argv, const fs::path& log) {
  posix_spawn_file_actions_t actions;
  posix_spawn_file_actions_init(&actions);
  posix_spawn_file_actions_addopen(&actions, 1, log.c_str(), O_WRONLY | O_CREAT | O_APPEND, 0644);
  posix_spawn_file_actions_adddup2(&actions, 1, 2);
  std::vector<std::string> args = argv;
  std::vector<char*> cargv;
  for (auto& a : args) cargv.push_back(a.data());
  cargv.push_back(nullptr);
  pid_t pid = -1;
  if (posix_spawn(&pid, cargv[0], &actions, nullptr, cargv.data(), environ) != 0) pid = -1;
  posix_spawn_file_actions_destroy(&actions);
  return pid;
}

void note(const fs::path& log, const std::string& line) { std::ofstream(log, std::ios::app) << "[live] " << line << '\n'; }

}  // namespace

void LiveRefresher::loop() {
  using clock = std::chrono::steady_clock;
  auto due = clock::now();
  pid_t child = -1;
  auto reap = [&](int options) {
    int status = 0;
    if (child < 0 || ::waitpid(child, &status, options) != child) return;
    if (!WIFEXITED(status) || WEXITSTATUS(status) != 0) {
      ++failures_;
      note(log_, WIFSIGNALED(status) ? fmt::format("page refresh killed by signal {}; the capture goes on", WTERMSIG(status))
                                     : fmt::format("page refresh failed (exit {}); the capture goes on", WEXITSTATUS(status)));
    }
    child = -1;
  };
  while (!stop_) {
    reap(WNOHANG);
    if (child < 0 && clock::now() >= due) {
      child = spawn_logged(argv_, log_);
      ++runs_;
      if (child < 0) {
        ++failures_;
        note(log_, "cannot start the page refresh: " + argv_[0]);
      }
      due = clock::now() + std::chrono::duration_cast<clock::duration>(std::chrono::duration<double>(interval_s_));
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  for (int i = 0; i < 600 && child >= 0; ++i) {  // 30 s for the last refresh to finish
    reap(WNOHANG);
    if (child >= 0) std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  if (child >= 0) ::kill(child, SIGKILL);
  reap(0);
}

}  // namespace gyrofuse::reports
