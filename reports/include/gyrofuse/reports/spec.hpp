#pragma once
// spec.toml: checkout limits on the metrics of the registry (metrics.hpp, docs/reports.md).
#include <filesystem>
#include <map>
#include <optional>
#include <string>
#include <vector>

namespace gyrofuse::reports {

struct Limit {
  std::string metric;
  std::optional<double> min, max;
  long line = 0;  ///< line of the limit in spec.toml
};

struct Spec {
  std::filesystem::path path;
  std::string name;
  std::vector<Limit> limits;
};

/// Parses spec.toml. A syntax error, an unknown key, a wrong type or an empty limit is
/// io::Error(kBadInput) naming the file and the line.
[[nodiscard]] Spec read_spec(const std::filesystem::path& path);

struct Check {
  Limit limit;
  std::string unit;
  double value = 0.0;   ///< NaN: the metric could not be measured on this capture
  bool pass = false;
  double margin = 0.0;  ///< fraction of the limit left (negative: outside)
  std::string text;     ///< one line for people
};

struct Verdict {
  bool pass = true;
  std::vector<Check> checks;  ///< failed checks first, then by metric
};

/// Checks every limit against the measured metrics; a limit on a metric that could not be
/// measured fails (a checkout never passes on missing evidence).
[[nodiscard]] Verdict evaluate(const Spec& spec, const std::map<std::string, double>& metrics);

}  // namespace gyrofuse::reports
