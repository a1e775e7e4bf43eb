#include "gyrofuse/reports/junit.hpp"

#include <fmt/format.h>

#include <cmath>
#include <optional>

#include "gyrofuse/reports/html.hpp"
#include "gyrofuse/reports/spec.hpp"
#include "gyrofuse/base/atomic_file.hpp"

namespace gyrofuse::reports {

namespace {

using nlohmann::json;
using Outcome = JunitCase::Outcome;

double number_or_nan(const json& j) { return j.is_number() ? j.get<double>() : NAN; }

std::string limit_text(const json& limit, const std::string& unit) {
  const double lo = number_or_nan(limit["min"]), hi = number_or_nan(limit["max"]);
  if (std::isfinite(lo) && std::isfinite(hi)) return fmt::format("limit {:.6g} to {:.6g} {}", lo, hi, unit);
  if (std::isfinite(hi)) return fmt::format("limit <= {:.6g} {}", hi, unit);
  return fmt::format("limit >= {:.6g} {}", lo, unit);
}

JunitCase spec_case(const json& check) {
  const std::string metric = check["metric"].get<std::string>(), unit = check["value"]["unit"].get<std::string>();
  JunitCase c{"gyrofuse.spec", metric, Outcome::kPass, "", check["text"].get<std::string>()};
  if (check.contains("judged") && !check["judged"].get<bool>()) {
    c.outcome = Outcome::kSkipped;
    c.message = c.detail;
    return c;
  }
  if (check["pass"].get<bool>()) return c;
  c.outcome = Outcome::kFailure;
  const double value = number_or_nan(check["value"]["value"]);
  const std::string limit = limit_text(check["limit"], unit);
  auto bound = [&](const char* key) { return check["limit"][key].is_number() ? std::optional<double>(check["limit"][key].get<double>()) : std::nullopt; };
  c.message = std::isfinite(value) ? fmt::format("{} = {:.6g} {}, {}, {}", metric, value, unit, limit, margin_phrase(bound("min"), bound("max"), value, unit))
                                   : fmt::format("{} not measured, {}: {}", metric, limit, c.detail);
  return c;
}

std::vector<JunitCase> link_cases(const json& link) {
  const auto n = [&](const char* key) { return link[key].get<std::uint64_t>(); };
  const std::uint64_t rejected = n("frames_rejected_crc") + n("frames_rejected_header") + n("frames_rejected_length");
  JunitCase r{"gyrofuse.link", "frames_rejected", rejected ? Outcome::kFailure : Outcome::kPass, "", ""};
  r.detail = fmt::format("{} frames rejected ({} CRC, {} header, {} length) against {} good frames", rejected, n("frames_rejected_crc"),
                         n("frames_rejected_header"), n("frames_rejected_length"), n("frames_good"));
  if (rejected) r.message = r.detail + ", limit 0 frames";
  JunitCase m{"gyrofuse.link", "frames_missing", n("frames_missing") ? Outcome::kFailure : Outcome::kPass, "", ""};
  m.detail = fmt::format("{} frames missing in {} sequence gaps", n("frames_missing"), n("sequence_gaps"));
  if (n("frames_missing")) m.message = m.detail + ", limit 0 frames";
  return {r, m};
}

/// The spec's residual_rms_dps maximum, else the default.
double onboard_limit_dps(const json& summary) {
  if (summary["spec"].is_object())
    for (const auto& l : summary["spec"]["limits"])
      if (l["metric"] == "residual_rms_dps" && l["max"].is_number()) return l["max"].get<double>();
  return kOnboardResidualLimitDps;
}

JunitCase onboard_case(const json& summary) {
  JunitCase c{"gyrofuse.onboard", "residual_rms_dps", Outcome::kSkipped, "the capture has no on-board fused output", ""};
  const json& o = summary["onboard_vs_reference"];
  if (!o.is_object()) return c;
  if (o.contains("note")) {
    c.message = o["note"].get<std::string>();
    return c;
  }
  const double rms = number_or_nan(o["rms"]["value"]), limit = onboard_limit_dps(summary);
  c.detail = fmt::format("board's fusion against {} over {} outputs: residual RMS {:.6g} deg/s, max {:.6g} deg/s",
                         o["reference"].get<std::string>(), o["samples"].get<std::size_t>(), rms, number_or_nan(o["max"]["value"]));
  c.outcome = rms <= limit ? Outcome::kPass : Outcome::kFailure;  // NaN fails
  c.message = c.outcome == Outcome::kPass ? "" : fmt::format("residual_rms_dps = {:.6g} deg/s, limit <= {:.6g} deg/s, margin {:+.1f} %",
                                                              rms, limit, 100.0 * (1.0 - rms / limit));
  return c;
}

/// XML 1.0 text: markup escaped as for HTML, control characters XML cannot hold replaced by '?'.
std::string xml_escape(std::string_view s) {
  std::string clean(s);
  for (char& ch : clean)
    if (static_cast<unsigned char>(ch) < 0x20 && ch != '\t' && ch != '\n' && ch != '\r') ch = '?';
  return html_escape(clean);
}

std::string case_xml(const JunitCase& c) {
  std::string x = fmt::format("    <testcase classname=\"{}\" name=\"{}\" time=\"0\">\n", xml_escape(c.classname), xml_escape(c.name));
  const char* element = c.outcome == Outcome::kFailure ? "failure" : c.outcome == Outcome::kError ? "error"
                        : c.outcome == Outcome::kSkipped ? "skipped" : nullptr;
  if (element) x += fmt::format("      <{0} type=\"{1}\" message=\"{2}\">{2}</{0}>\n", element, xml_escape(c.classname), xml_escape(c.message));
  if (!c.detail.empty()) x += fmt::format("      <system-out>{}</system-out>\n", xml_escape(c.detail));
  return x + "    </testcase>\n";
}

std::size_t count(const JunitSuite& s, Outcome o) {
  std::size_t n = 0;
  for (const auto& c : s.cases) n += c.outcome == o ? 1 : 0;
  return n;
}

}  // namespace

JunitSuite junit_suite(const json& summary, const std::string& name) {
  JunitSuite s{name, "", {}};
  if (summary["link"].is_object()) s.timestamp = summary["link"]["start_utc"].get<std::string>();
  if (summary["verdict"].contains("checks"))
    for (const auto& check : summary["verdict"]["checks"]) s.cases.push_back(spec_case(check));
  if (summary["link"].is_object())
    for (auto& c : link_cases(summary["link"])) s.cases.push_back(std::move(c));
  s.cases.push_back(onboard_case(summary));
  return s;
}

JunitSuite junit_error_suite(const std::string& name, const std::string& error) {
  return {name, "", {{"gyrofuse.report", "report", Outcome::kError, error, ""}}};
}

std::string junit_xml(const std::vector<JunitSuite>& suites) {
  std::size_t tests = 0, failures = 0, errors = 0;
  std::string body;
  for (const JunitSuite& s : suites) {
    const std::size_t f = count(s, Outcome::kFailure), e = count(s, Outcome::kError);
    tests += s.cases.size();
    failures += f;
    errors += e;
    // The schema's timestamp has no zone: the capture's UTC start without its Z.
    const std::string ts = !s.timestamp.empty() && s.timestamp.back() == 'Z' ? s.timestamp.substr(0, s.timestamp.size() - 1) : s.timestamp;
    body += fmt::format("  <testsuite name=\"{}\" tests=\"{}\" failures=\"{}\" errors=\"{}\" skipped=\"{}\" time=\"0\"{}>\n",
                        xml_escape(s.name), s.cases.size(), f, e, count(s, Outcome::kSkipped),
                        ts.empty() ? "" : fmt::format(" timestamp=\"{}\"", xml_escape(ts)));
    for (const JunitCase& c : s.cases) body += case_xml(c);
    body += "  </testsuite>\n";
  }
  return fmt::format("<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n<testsuites name=\"gyrofuse\" tests=\"{}\" failures=\"{}\" "
                     "errors=\"{}\">\n{}</testsuites>\n",
                     tests, failures, errors, body);
}

void write_junit(const std::filesystem::path& path, const std::vector<JunitSuite>& suites) {
  write_file_atomically(path, junit_xml(suites));
}

}  // namespace gyrofuse::reports
