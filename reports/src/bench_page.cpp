// What a bench leaves for people and machines: bench.json, the side-by-side index.html, the
// live page while it captures, and a JUnit suite per board.
#include <fmt/chrono.h>
#include <fmt/format.h>

#include <algorithm>
#include <chrono>
#include <cmath>

#include "gyrofuse/base/atomic_file.hpp"
#include "gyrofuse/reports/bench.hpp"
#include "gyrofuse/reports/html.hpp"
#include "gyrofuse/reports/junit.hpp"
#include "gyrofuse/reports/spec.hpp"

namespace gyrofuse::reports {

namespace {

namespace fs = std::filesystem;
using nlohmann::json;

constexpr const char* kStyle =
    "<style>body{font-family:sans-serif;margin:2em;color:#222}table{border-collapse:collapse;width:100%}"
    "td,th{border:1px solid #bbb;padding:3px 8px;overflow-wrap:anywhere;vertical-align:top}th{background:#eee}"
    ".PASS{background:#c8f0c8}.FAIL,.ERROR,.NO_FRAMES{background:#f6c6c6}.margin,.why{font-size:85%}</style>";

std::string board_name(const BenchBoard& b) { return b.serial.empty() ? b.link.name : b.serial; }
std::string link_text(const BenchLink& l) { return l.port.empty() ? "usb:" + l.usb : l.port; }

/// How the link ended: connected to the end, lost for good at a time, or never there.
std::string link_state(const BenchBoard& b) {
  if (!b.capture_error.empty()) return b.capture_error;
  if (!b.capture.connected_at_end) return fmt::format("lost at {:.1f} s and not back", b.capture.last_data_s);
  return b.capture.unplugs > 0 ? fmt::format("connected, {} unplugs", b.capture.unplugs) : "connected";
}

json board_json(const BenchBoard& b, const fs::path& out) {
  json verdict = b.summary ? (*b.summary)["verdict"]
                           : json{{"result", b.result()}, {"reasons", json::array({b.capture_error.empty() ? b.report_error : b.capture_error})}};
  const bool has_report = b.summary.has_value();
  return {{"serial", b.serial.empty() ? json(nullptr) : json(b.serial)},
          {"name", b.link.name},
          {"link", link_text(b.link)},
          {"link_state", link_state(b)},
          {"dir", fs::relative(b.dir, out).string()},
          {"frames_good", b.capture.stats.frames_good},
          {"spec", b.spec.path.empty() ? json(nullptr) : json(b.spec.path.string())},
          {"spec_note", b.spec.note},
          {"verdict", verdict},
          {"report", has_report ? json(fs::relative(b.dir / "report" / "index.html", out).string()) : json(nullptr)}};
}

/// Every limit any board was judged on, in the order they first appear.
std::vector<std::string> limit_columns(const std::vector<BenchBoard>& boards) {
  std::vector<std::string> metrics;
  for (const BenchBoard& b : boards) {
    if (!b.summary || !(*b.summary)["verdict"].contains("checks")) continue;
    for (const json& c : (*b.summary)["verdict"]["checks"]) {
      const std::string m = c["metric"].get<std::string>();
      if (std::find(metrics.begin(), metrics.end(), m) == metrics.end()) metrics.push_back(m);
    }
  }
  return metrics;
}

std::optional<double> bound(const json& limit, const char* key) {
  return limit[key].is_number() ? std::optional<double>(limit[key].get<double>()) : std::nullopt;
}

std::string check_cell(const BenchBoard& b, const std::string& metric) {
  if (!b.summary || !(*b.summary)["verdict"].contains("checks")) return "<td></td>";
  for (const json& c : (*b.summary)["verdict"]["checks"]) {
    if (c["metric"] != metric) continue;
    const std::string unit = c["value"]["unit"].get<std::string>();
    if (!c["value"]["value"].is_number()) return "<td class=\"FAIL\">not measured</td>";
    const double v = c["value"]["value"].get<double>();
    const bool judged = !c.contains("judged") || c["judged"].get<bool>();
    return fmt::format("<td class=\"{}\">{:.4g} {}<br><span class=\"margin\">{}</span></td>", !judged ? "" : c["pass"].get<bool>() ? "PASS" : "FAIL",
                       v, html_escape(unit), html_escape(judged ? margin_phrase(bound(c["limit"], "min"), bound(c["limit"], "max"), v, unit) : "not checked"));
  }
  return "<td>no limit</td>";
}

std::string board_row(const BenchBoard& b, const std::vector<std::string>& metrics, const fs::path& out) {
  std::string result = b.result(), css = result;
  std::replace(css.begin(), css.end(), ' ', '_');
  const std::string name = b.summary ? fmt::format("<a href=\"{}\">{}</a>", html_escape(fs::relative(b.dir / "report" / "index.html", out).string()),
                                                   html_escape(board_name(b)))
                                     : html_escape(board_name(b));
  std::string why;
  if (b.summary && result == "FAIL")
    for (const json& r : (*b.summary)["verdict"]["reasons"]) why += "<br><span class=\"why\">" + html_escape(r.get<std::string>()) + "</span>";
  if (!b.summary) why = "<br><span class=\"why\">" + html_escape(b.capture_error.empty() ? b.report_error : b.capture_error) + "</span>";
  std::string row = fmt::format("<tr><td>{}</td><td>{}<br><span class=\"why\">{}</span></td><td class=\"{}\">{}{}</td><td>{}</td>", name,
                                html_escape(link_text(b.link)), html_escape(link_state(b)), css, html_escape(result), why,
                                b.capture.stats.frames_good);
  for (const std::string& m : metrics) row += check_cell(b, m);
  return row + "<td class=\"why\">" + html_escape(b.spec.note) + "</td></tr>\n";
}

std::string bench_html(const BenchResult& r, const fs::path& out, const std::string& version) {
  const std::vector<std::string> metrics = limit_columns(r.boards);
  std::string h = "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>gyrofuse bench</title>";
  h += kStyle;
  h += fmt::format("</head><body>\n<h1>gyrofuse bench: {} boards</h1>\n<p>gyrofuse {}. Each limit: the value, and its margin "
                   "(the fraction of the limit left; negative: outside it).</p>\n<table><tr><th>board (serial)</th><th>link</th>"
                   "<th>verdict</th><th>good frames</th>",
                   r.boards.size(), html_escape(version));
  for (const std::string& m : metrics) h += "<th>" + html_escape(m) + "</th>";
  h += "<th>spec</th></tr>\n";
  for (const BenchBoard& b : r.boards) h += board_row(b, metrics, out);
  return h + "</table>\n</body></html>\n";
}

/// FAIL, NO FRAMES, PASS when every board passed, else NO SPEC (some board had no verdict).
std::string overall_result(const BenchResult& r) {
  if (r.any_failed()) return "FAIL";
  if (r.any_without_frames()) return "NO FRAMES";
  const bool all_pass = std::all_of(r.boards.begin(), r.boards.end(), [](const BenchBoard& b) { return b.result() == "PASS"; });
  return all_pass ? "PASS" : "NO SPEC";
}

}  // namespace

void write_bench_page(BenchResult& r, const fs::path& out, const std::string& version) {
  json boards = json::array();
  for (const BenchBoard& b : r.boards) boards.push_back(board_json(b, out));
  r.bench_json = out / "bench.json";
  r.index_html = out / "index.html";
  write_file_atomically(r.bench_json,
                        json({{"tool_version", version},
                              {"result", overall_result(r)},
                              {"capture", {{"wall", {{"value", r.capture_s}, {"unit", "s"}}}, {"cpu", {{"value", r.capture_cpu_s}, {"unit", "s"}}}}},
                              {"boards", boards}})
                            .dump(2) + "\n");
  write_file_atomically(r.index_html, bench_html(r, out, version));
}

std::string bench_live_html(const std::vector<BenchLink>& links, const std::vector<link::CaptureStatus>& latest,
                            const std::vector<double>& frame_rate_hz, double refresh_s) {
  const auto now = std::chrono::system_clock::to_time_t(std::chrono::system_clock::now());
  std::string h = fmt::format("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><meta http-equiv=\"refresh\" content=\"{:.0f}\">"
                              "<title>gyrofuse bench live</title>{}</head><body>\n<h1>gyrofuse bench live: {} links</h1>\n"
                              "<p>Written {:%Y-%m-%dT%H:%M:%S}Z; it reloads every {:.0f} s.</p>\n<table><tr><th>link</th><th>board (serial)</th>"
                              "<th>state</th><th>elapsed (s)</th><th>frame rate (frames/s)</th><th>good frames</th><th>samples</th>"
                              "<th>CRC failures</th><th>sequence gaps</th><th>frames missing</th><th>unplugs</th><th>rate (B/s)</th></tr>\n",
                              refresh_s, kStyle, links.size(), fmt::gmtime(now), refresh_s);
  for (std::size_t i = 0; i < links.size(); ++i) {
    const link::CaptureStatus& s = latest[i];
    const bool connected = s.state.rfind("connected", 0) == 0;
    h += fmt::format("<tr><td>{}</td><td>{}</td><td class=\"{}\">{}</td><td>{:.0f}</td><td>{:.2f}</td><td>{}</td><td>{}</td><td>{}</td>"
                     "<td>{}</td><td>{}</td><td>{}</td><td>{:.0f}</td></tr>\n",
                     html_escape(links[i].name), html_escape(s.board_serial.empty() ? "not announced yet" : s.board_serial),
                     connected ? "PASS" : "FAIL", html_escape(s.state), s.elapsed_s, frame_rate_hz[i], s.stats.frames_good, s.samples,
                     s.stats.frames_rejected_crc, s.stats.sequence_gaps, s.stats.frames_missing, s.unplugs, s.bytes_per_s);
  }
  return h + "</table>\n</body></html>\n";
}

void write_bench_junit(const fs::path& path, const BenchResult& r) {
  std::vector<JunitSuite> suites;
  for (const BenchBoard& b : r.boards)
    suites.push_back(b.summary ? junit_suite(*b.summary, board_name(b))
                               : junit_error_suite(board_name(b), b.capture_error.empty() ? b.report_error : b.capture_error));
  write_junit(path, suites);
}

}  // namespace gyrofuse::reports
