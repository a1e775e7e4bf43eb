#include "gyrofuse/reports/spec.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <toml++/toml.h>

#include "gyrofuse/reports/metrics.hpp"
#include "gyrofuse/serialio/error.hpp"

namespace gyrofuse::reports {

namespace {
[[noreturn]] void fail(const std::filesystem::path& path, const toml::source_region& where, const std::string& what) {
  io::throw_bad_input(fmt::format("{}:{}: {}", path.string(), where.begin.line, what));
}
}  // namespace

Spec read_spec(const std::filesystem::path& path) {
  toml::table root;
  try {
    root = toml::parse_file(path.string());
  } catch (const toml::parse_error& e) {
    io::throw_bad_input(fmt::format("{}:{}: invalid TOML: {}", path.string(), e.source().begin.line, e.description()));
  }
  Spec spec;
  spec.path = path;
  for (const auto& [key, node] : root) {
    const std::string k(key.str());
    if (k == "name") {
      if (!node.is_string()) fail(path, node.source(), "'name' must be a string");
      spec.name = node.as_string()->get();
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
          if (b != "min" && b != "max") fail(path, value.source(), fmt::format("'{}' in limits.{}: only min and max are allowed", b, name));
          const auto v = value.value<double>();
          if (!v || !std::isfinite(*v)) fail(path, value.source(), fmt::format("limits.{}.{} must be a finite number", name, b));
          (b == "min" ? l.min : l.max) = *v;
        }
        if (!l.min && !l.max) fail(path, limit.source(), fmt::format("limits.{} has neither min nor max", name));
        if (l.min && l.max && *l.min > *l.max) fail(path, limit.source(), fmt::format("limits.{}: min > max", name));
        spec.limits.push_back(l);
      }
    } else {
      fail(path, node.source(), fmt::format("unknown key '{}' (expected name and [limits])", k));
    }
  }
  if (spec.limits.empty()) io::throw_bad_input(fmt::format("{}: no [limits] given", path.string()));
  return spec;
}

Verdict evaluate(const Spec& spec, const std::map<std::string, double>& metrics) {
  Verdict v;
  for (const Limit& l : spec.limits) {
    Check c;
    c.limit = l;
    const MetricDef* def = find_metric(l.metric);
    c.unit = def ? std::string(def->unit) : std::string();
    const auto it = metrics.find(l.metric);
    c.value = it == metrics.end() ? NAN : it->second;
    if (!std::isfinite(c.value)) {
      c.pass = false;
      c.margin = -INFINITY;
      c.text = fmt::format("{}: not measured on this capture (limit on line {})", l.metric, l.line);
    } else {
      double margin = INFINITY;
      if (l.max) margin = std::min(margin, (*l.max - c.value) / std::max(std::abs(*l.max), 1e-300));
      if (l.min) margin = std::min(margin, (c.value - *l.min) / std::max(std::abs(*l.min), 1e-300));
      c.margin = margin;
      c.pass = (!l.max || c.value <= *l.max) && (!l.min || c.value >= *l.min);
      const std::string bound = l.min && l.max ? fmt::format("[{:.4g}, {:.4g}]", *l.min, *l.max)
                                : l.max ? fmt::format("<= {:.4g}", *l.max) : fmt::format(">= {:.4g}", *l.min);
      c.text = fmt::format("{} = {:.4g} {} (limit {} {}, margin {:+.1f} %)", l.metric, c.value, c.unit, bound, c.unit, 100.0 * margin);
    }
    v.pass = v.pass && c.pass;
    v.checks.push_back(c);
  }
  std::stable_sort(v.checks.begin(), v.checks.end(), [](const Check& a, const Check& b) { return !a.pass && b.pass; });
  return v;
}

}  // namespace gyrofuse::reports
