#include "gyrofuse/reports/nightly.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <ctime>
#include <fstream>

#include "gyrofuse/render/figure.hpp"
#include "gyrofuse/render/renderer.hpp"
#include "gyrofuse/reports/html.hpp"
#include "gyrofuse/reports/junit.hpp"
#include "gyrofuse/reports/metrics.hpp"
#include "gyrofuse/base/atomic_file.hpp"
#include "gyrofuse/base/error.hpp"
#include "gyrofuse/base/utc.hpp"

namespace gyrofuse::reports {

namespace {
using nlohmann::json;

std::string board_of(const json& s) {
  if (s.contains("board") && s["board"].is_object() && s["board"]["serial"].is_string()) return s["board"]["serial"].get<std::string>();
  return "unknown board";
}
/// When the report's data begins, UTC: the capture's start, or for a day of a capture (a
/// window), the start plus the window's beginning.
std::string start_of(const json& s) {
  if (!s.contains("link") || !s["link"].is_object() || !s["link"]["start_utc"].is_string()) return "";
  const std::string start = s["link"]["start_utc"].get<std::string>();
  const json* window = s.contains("input") && s["input"].contains("window") ? &s["input"]["window"] : nullptr;
  const double start_s = parse_utc_s(start);
  if (!window || !window->is_object() || !(*window)["from_s"].is_number() || !std::isfinite(start_s)) return start;
  return format_utc(start_s + (*window)["from_s"].get<double>());
}
double metric_of(const json& metrics, const std::string& key) {
  if (!metrics.is_object() || !metrics.contains(key) || metrics[key]["value"].is_null()) return NAN;
  return metrics[key]["value"].get<double>();
}
json read_json(const std::filesystem::path& p) {
  std::ifstream in(p);
  if (!in) return json();
  return json::parse(in, nullptr, false);
}
}  // namespace

const std::vector<TrendMetric>& trend_metrics() {
  static const std::vector<TrendMetric> m = [] {
    std::vector<TrendMetric> out;
    for (const MetricDef& d : metric_registry())
      if (!d.trend_label.empty()) out.push_back({std::string(d.id), std::string(d.trend_label)});
    return out;
  }();
  return m;
}

std::string report_name(const std::string& capture_name) {
  std::string out;
  for (char c : capture_name) {
    if (c == '/') out += "__";
    else out += c;
  }
  return out.empty() ? "capture" : out;
}

std::vector<std::string> regressions(const json& summary, const json* previous, const json* baseline) {
  std::vector<std::string> out;
  const json& now = summary["metrics"];
  for (const TrendMetric& m : trend_metrics()) {
    const double v = metric_of(now, m.key);
    if (!std::isfinite(v)) continue;
    auto check = [&](const json& ref, const char* against) {
      const double r = metric_of(ref, m.key);
      // A floor keeps float-rounding residuals (1e-9 against 0) from flagging.
      if (!(std::isfinite(r) && v > r * (1.0 + kRegressionFraction) && v - r > 1e-7)) return;
      // From 0 the relative change is infinite: say that the metric is new instead.
      const std::string change = r > 0.0 ? fmt::format("{:+.0f} %", 100.0 * (v / r - 1.0)) : "new";
      out.push_back(fmt::format("{} worse than {}: {:.4g} against {:.4g} ({})", m.label, against, v, r, change));
    };
    if (previous) check((*previous)["metrics"], "the previous night");
    if (baseline) check(*baseline, "the baseline");
  }
  return out;
}

namespace {

using ByBoard = std::map<std::string, std::vector<const NightlyEntry*>>;
using Flags = std::map<const NightlyEntry*, std::vector<std::string>>;

/// Per board, oldest first, for previous-night comparisons and trends.
ByBoard group_by_board(const std::vector<NightlyEntry>& entries) {
  ByBoard by_board;
  for (const auto& e : entries)
    if (e.summary) by_board[board_of(*e.summary)].push_back(&e);
  for (auto& [board, list] : by_board)
    std::stable_sort(list.begin(), list.end(), [](const NightlyEntry* a, const NightlyEntry* b) {
      return std::make_pair(start_of(*a->summary), a->name) < std::make_pair(start_of(*b->summary), b->name);
    });
  return by_board;
}

Flags regression_flags(const ByBoard& by_board, const json& baselines) {
  Flags flags;
  for (const auto& [board, list] : by_board) {
    const json* base = baselines.is_object() && baselines.contains(board) ? &baselines[board]["metrics"] : nullptr;
    for (size_t i = 0; i < list.size(); ++i) flags[list[i]] = regressions(*list[i]->summary, i > 0 ? &*list[i - 1]->summary : nullptr, base);
  }
  return flags;
}

/// One board's trend of one metric, night by night, with its regressions marked; false when no
/// night measured it.
bool trend_figure(const std::string& board, const std::vector<const NightlyEntry*>& list, const TrendMetric& tm, const Flags& flags,
                  render::Figure& f) {
  f.title = fmt::format("{}: {} night by night", board, tm.label);
  f.x_label = "capture start (UTC), oldest to newest";
  for (const NightlyEntry* e : list) {
    const std::string start = start_of(*e->summary);
    f.x_categories.push_back(start.empty() ? e->name : start.substr(0, 16));
  }
  f.x_range = std::make_pair(-0.5, static_cast<double>(list.size()) - 0.5);
  f.y_label = tm.label;
  render::Line line{tm.label, {}, {}, render::palette::kBlue, 2.5f, 255};
  render::Markers points{"", {}, {}, render::palette::kBlue, 8.0f};
  render::Markers bad{"regression", {}, {}, render::palette::kVermillion, 12.0f};
  for (size_t i = 0; i < list.size(); ++i) {
    const double v = metric_of((*list[i]->summary)["metrics"], tm.key);
    line.x.push_back(static_cast<double>(i));
    line.y.push_back(v);
    if (!std::isfinite(v)) continue;
    points.x.push_back(static_cast<double>(i));
    points.y.push_back(v);
    const auto& fl = flags.at(list[i]);
    if (std::any_of(fl.begin(), fl.end(), [&](const std::string& s) { return s.rfind(tm.label, 0) == 0; })) {
      bad.x.push_back(static_cast<double>(i));
      bad.y.push_back(v);
    }
  }
  if (points.x.empty()) return false;
  // All trend metrics are non-negative: the axis starts at zero.
  const double top = *std::max_element(points.y.begin(), points.y.end());
  f.y_range = std::make_pair(0.0, top > 0.0 ? 1.15 * top : 1e-6);
  f.lines.push_back(std::move(line));
  f.markers.push_back(std::move(points));
  if (!bad.x.empty()) f.markers.push_back(std::move(bad));
  return true;
}

/// trend_B_M.png per board with two nights or more and metric; (board, file) in page order.
std::vector<std::pair<std::string, std::string>> render_trends(const std::filesystem::path& root, const ByBoard& by_board,
                                                               const Flags& flags) {
  render::Renderer renderer;
  std::vector<std::pair<std::string, std::string>> files;
  int board_index = 0;
  for (const auto& [board, list] : by_board) {
    for (size_t m = 0; list.size() >= 2 && m < trend_metrics().size(); ++m) {
      render::Figure f;
      if (!trend_figure(board, list, trend_metrics()[m], flags, f)) continue;
      const std::string file = fmt::format("trend_{}_{}.png", board_index, m);
      renderer.render(f, root / (file + ".partial"));
      std::filesystem::rename(root / (file + ".partial"), root / file);
      files.emplace_back(board, file);
    }
    ++board_index;
  }
  return files;
}

/// A FAIL's failed limits, each with its value and limit (summary.json verdict.reasons).
std::vector<std::string> failed_limits(const json& summary) {
  std::vector<std::string> out;
  if (summary["verdict"]["result"] != "FAIL" || !summary["verdict"]["reasons"].is_array()) return out;
  for (const auto& r : summary["verdict"]["reasons"])
    if (r.is_string()) out.push_back(r.get<std::string>());
  return out;
}

std::string index_row(const NightlyEntry& e, const std::vector<std::string>& flags) {
  if (!e.summary)
    return fmt::format("<tr><td>{}</td><td></td><td></td><td class=\"ERROR\">ERROR</td><td colspan=\"{}\">{}</td><td></td></tr>\n",
                       html_escape(e.name), trend_metrics().size(), html_escape(e.error));
  const json& s = *e.summary;
  const std::string verdict = s["verdict"]["result"].get<std::string>();
  std::string why;
  for (const auto& f : failed_limits(s)) why += "<br><span class=\"why\">" + html_escape(f) + "</span>";
  std::string row = fmt::format("<tr><td><a href=\"{}\">{}</a></td><td>{}</td><td>{}</td><td class=\"{}\">{}{}</td>",
                                html_escape(report_name(e.name) + "/index.html"), html_escape(e.name), html_escape(board_of(s)),
                                html_escape(start_of(s)), verdict == "NO SPEC" ? "" : html_escape(verdict), html_escape(verdict), why);
  for (const auto& tm : trend_metrics()) {
    const double v = metric_of(s["metrics"], tm.key);
    row += std::isfinite(v) ? fmt::format("<td>{:.4g}</td>", v) : "<td>&ndash;</td>";
  }
  std::string fl;
  for (const auto& f : flags) fl += html_escape(f) + "<br>";
  return row + "<td class=\"flag\">" + fl + "</td></tr>\n";
}

json listing_entry(const NightlyEntry& e, const std::vector<std::string>& flags) {
  if (!e.summary) return {{"capture", e.name}, {"result", "ERROR"}, {"error", e.error}};
  const json& s = *e.summary;
  return {{"capture", e.name}, {"board", board_of(s)}, {"start_utc", start_of(s)}, {"result", s["verdict"]["result"]},
          {"failed_limits", failed_limits(s)}, {"regressions", flags}, {"report", report_name(e.name) + "/index.html"}};
}

std::string index_head(size_t captures, const std::string& version) {
  std::string html = "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>gyrofuse nightly</title><style>"
                     "body{font-family:sans-serif;margin:2em;color:#222}table{border-collapse:collapse;width:100%}td,th{border:1px solid #bbb;"
                     "padding:3px 8px;overflow-wrap:anywhere}th{background:#eee}.PASS{background:#c8f0c8}.FAIL,.ERROR{background:#f6c6c6}"
                     ".why{font-size:85%}.flag{color:#b00;font-size:85%;min-width:14em}"
                     "img{max-width:100%;border:1px solid #ddd}</style></head><body>\n<h1>gyrofuse nightly</h1>\n";
  html += fmt::format("<p>{} captures, gyrofuse {}. Regressions: a metric more than {:.0f} % worse than the board's previous "
                      "night or its promoted baseline.</p>\n",
                      captures, html_escape(version), 100.0 * kRegressionFraction);
  html += "<table><tr><th>capture</th><th>board</th><th>start (UTC)</th><th>verdict</th>";
  for (const auto& tm : trend_metrics()) html += "<th>" + html_escape(tm.label) + "</th>";
  return html + "<th>flags</th></tr>\n";
}

}  // namespace

void write_nightly_index(const std::filesystem::path& root, const std::vector<NightlyEntry>& entries, const std::string& version) {
  const ByBoard by_board = group_by_board(entries);
  Flags flags = regression_flags(by_board, read_json(root / "baselines.json"));
  const auto trend_files = render_trends(root, by_board, flags);
  // Newest first; a failed capture (no start time) last.
  std::vector<const NightlyEntry*> rows;
  for (const auto& e : entries) rows.push_back(&e);
  std::stable_sort(rows.begin(), rows.end(), [](const NightlyEntry* a, const NightlyEntry* b) {
    return (a->summary ? start_of(*a->summary) : "") > (b->summary ? start_of(*b->summary) : "");
  });
  std::string html = index_head(entries.size(), version);
  json listing = json::array();
  for (const NightlyEntry* e : rows) {
    html += index_row(*e, flags[e]);
    listing.push_back(listing_entry(*e, flags[e]));
  }
  html += "</table>\n";
  std::string current;
  for (const auto& [board, file] : trend_files) {
    if (board != current) html += "<h2>Trends: " + html_escape(board) + "</h2>\n";
    current = board;
    html += "<p><img src=\"" + html_escape(file) + "\" alt=\"" + html_escape(file) + "\"></p>\n";
  }
  html += "</body></html>\n";
  write_file_atomically(root / "index.html", html);
  write_file_atomically(root / "nightly.json", json({{"tool_version", version}, {"captures", listing}}).dump(2) + "\n");
}

void write_nightly_junit(const std::filesystem::path& path, const std::vector<NightlyEntry>& entries) {
  std::vector<JunitSuite> suites;
  for (const auto& e : entries) suites.push_back(e.summary ? junit_suite(*e.summary, e.name) : junit_error_suite(e.name, e.error));
  write_junit(path, suites);
}

std::string promote_baseline(const std::filesystem::path& root, const std::string& capture_name) {
  const auto summary_path = root / report_name(capture_name) / "summary.json";
  const json s = read_json(summary_path);
  if (!s.is_object()) throw_bad_input(fmt::format("{}: no report for capture '{}' (run nightly first)", summary_path.string(), capture_name));
  json baselines = read_json(root / "baselines.json");
  if (!baselines.is_object()) baselines = json::object();
  const std::string board = board_of(s);
  baselines[board] = {{"capture", capture_name}, {"metrics", s["metrics"]}};
  write_file_atomically(root / "baselines.json", baselines.dump(2) + "\n");
  return board;
}

}  // namespace gyrofuse::reports
