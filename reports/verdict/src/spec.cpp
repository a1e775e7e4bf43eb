#include "gyrofuse/reports/spec.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <cctype>
#include <cmath>
#include <toml++/toml.h>

#include "gyrofuse/reports/metrics.hpp"
#include "gyrofuse/base/error.hpp"

namespace gyrofuse::reports {

namespace {
[[noreturn]] void fail(const std::filesystem::path& path, const toml::source_region& where, const std::string& what) {
  throw_bad_input(fmt::format("{}:{}: {}", path.string(), where.begin.line, what));
}
}  // namespace

Spec read_spec(const std::filesystem::path& path) {
  toml::table root;
  try {
    root = toml::parse_file(path.string());
  } catch (const toml::parse_error& e) {
    throw_bad_input(fmt::format("{}:{}: invalid TOML: {}", path.string(), e.source().begin.line, e.description()));
  }
  Spec spec;
  spec.path = path;
  for (const auto& [key, node] : root) {
    const std::string k(key.str());
    if (k == "name" || k == "part") {
      if (!node.is_string()) fail(path, node.source(), fmt::format("'{}' must be a string", k));
      (k == "name" ? spec.name : spec.part) = node.as_string()->get();
    } else if (k == "limits") {
      if (!node.is_table()) fail(path, node.source(), "'limits' must be a table");
      for (const auto& [metric, limit] : *node.as_table()) {
        const std::string name(metric.str());
        if (!find_metric(name))
          fail(path, limit.source(), fmt::format("unknown metric '{}'; the known metrics are {} (docs/reports.md)", name, metric_ids()));
        if (!limit.is_table()) fail(path, limit.source(), fmt::format("'limits.{}' must be a table with min and/or max", name));
        Limit l;
        l.metric = name;
        l.line = static_cast<long>(limit.source().begin.line);
        for (const auto& [bound, value] : *limit.as_table()) {
          const std::string b(bound.str());
          if (b != "min" && b != "max" && b != "min_static_s")
            fail(path, value.source(), fmt::format("'{}' in limits.{}: only min, max and min_static_s are allowed", b, name));
          const auto v = value.value<double>();
          if (!v || !std::isfinite(*v)) fail(path, value.source(), fmt::format("limits.{}.{} must be a finite number", name, b));
          if (b == "min_static_s" && *v <= 0.0) fail(path, value.source(), fmt::format("limits.{}.min_static_s must be positive", name));
          (b == "min" ? l.min : b == "max" ? l.max : l.min_static_s) = *v;
        }
        if (!l.min && !l.max) fail(path, limit.source(), fmt::format("limits.{} has neither min nor max", name));
        if (l.min && l.max && *l.min > *l.max) fail(path, limit.source(), fmt::format("limits.{}: min > max", name));
        spec.limits.push_back(l);
      }
    } else {
      fail(path, node.source(), fmt::format("unknown key '{}' (expected name, part and [limits])", k));
    }
  }
  if (spec.limits.empty()) throw_bad_input(fmt::format("{}: no [limits] given", path.string()));
  return spec;
}

namespace {
std::string part_key(std::string_view part) {
  std::string key;
  for (const char c : part)
    if (std::isalnum(static_cast<unsigned char>(c))) key += static_cast<char>(std::toupper(static_cast<unsigned char>(c)));
  return key;
}
}  // namespace

bool same_part(std::string_view a, std::string_view b) { return part_key(a) == part_key(b); }

std::optional<std::filesystem::path> spec_for_part(const std::filesystem::path& dir, std::string_view part) {
  if (part_key(part).empty()) return std::nullopt;
  std::vector<std::filesystem::path> files;
  std::error_code ec;
  for (const auto& entry : std::filesystem::directory_iterator(dir, ec))
    if (entry.path().extension() == ".toml") files.push_back(entry.path());
  std::sort(files.begin(), files.end());
  for (const auto& f : files)
    if (const Spec spec = read_spec(f); !spec.part.empty() && same_part(spec.part, part)) return f;
  return std::nullopt;
}

namespace {

std::string bound_text(const Limit& l) {
  if (l.min && l.max) return fmt::format("[{:.4g}, {:.4g}]", *l.min, *l.max);
  return l.max ? fmt::format("<= {:.4g}", *l.max) : fmt::format(">= {:.4g}", *l.min);
}

/// The value's distance inside the limit (negative: outside), in the metric's unit.
double distance_inside(std::optional<double> min, std::optional<double> max, double value) {
  double d = INFINITY;
  if (max) d = std::min(d, *max - value);
  if (min) d = std::min(d, value - *min);
  return d;
}

/// Fraction of the limit left: the nearer bound's distance over its magnitude; NaN when a
/// bound is 0 (margin_phrase gives the distance instead).
double margin_of(std::optional<double> min, std::optional<double> max, double value) {
  if ((max && *max == 0.0) || (min && *min == 0.0)) return NAN;
  double margin = INFINITY;
  if (max) margin = std::min(margin, (*max - value) / std::abs(*max));
  if (min) margin = std::min(margin, (value - *min) / std::abs(*min));
  return margin;
}

Check check_limit(const Limit& l, double value, const EvaluationContext& ctx) {
  Check c;
  c.limit = l;
  const MetricDef* def = find_metric(l.metric);
  c.unit = def ? std::string(def->unit) : std::string();
  c.value = value;
  const bool out_of_reach = l.min_static_s && ctx.static_s < *l.min_static_s;
  if (out_of_reach && ctx.skip_out_of_reach) {
    c.judged = false;
    c.margin = NAN;
    c.text = fmt::format("{}: needs {:.0f} s of static data, this capture has {:.0f} s (limit on line {})", l.metric,
                         *l.min_static_s, ctx.static_s, l.line);
  } else if (!std::isfinite(value)) {
    c.margin = -INFINITY;
    c.text = out_of_reach ? fmt::format("{}: not measured: needs {:.0f} s of static data, this capture has {:.0f} s (limit on line {})",
                                        l.metric, *l.min_static_s, ctx.static_s, l.line)
                          : fmt::format("{}: not measured on this capture (limit on line {})", l.metric, l.line);
  } else {
    c.margin = margin_of(l.min, l.max, value);
    c.pass = (!l.max || value <= *l.max) && (!l.min || value >= *l.min);
    c.text = fmt::format("{} = {:.4g} {} (limit {} {}, {})", l.metric, value, c.unit, bound_text(l), c.unit,
                         margin_phrase(l.min, l.max, value, c.unit));
  }
  return c;
}

}  // namespace

std::string margin_phrase(std::optional<double> min, std::optional<double> max, double value, std::string_view unit) {
  const double margin = margin_of(min, max, value);
  if (std::isfinite(margin)) return fmt::format("margin {:+.1f} %", 100.0 * margin);
  const double d = distance_inside(min, max, value);
  if (d < 0.0) return fmt::format("exceeded by {:.4g} {}", -d, unit);
  return d == 0.0 ? std::string("at the limit") : fmt::format("within it by {:.4g} {}", d, unit);
}

std::size_t Verdict::not_judged() const {
  return static_cast<std::size_t>(std::count_if(checks.begin(), checks.end(), [](const Check& c) { return !c.judged; }));
}

Verdict evaluate(const Spec& spec, const std::map<std::string, double>& metrics, const EvaluationContext& ctx) {
  Verdict v;
  for (const Limit& l : spec.limits) {
    const auto it = metrics.find(l.metric);
    Check c = check_limit(l, it == metrics.end() ? NAN : it->second, ctx);
    if (c.judged) v.pass = v.pass && c.pass;
    v.checks.push_back(std::move(c));
  }
  auto rank = [](const Check& c) { return !c.judged ? 2 : c.pass ? 1 : 0; };
  std::stable_sort(v.checks.begin(), v.checks.end(), [&](const Check& a, const Check& b) { return rank(a) < rank(b); });
  return v;
}

}  // namespace gyrofuse::reports
