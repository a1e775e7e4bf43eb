#pragma once
// spec.toml: checkout limits on the metrics of the registry (metrics.hpp, docs/reports.md).
#include <cmath>
#include <filesystem>
#include <map>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

namespace gyrofuse::reports {

struct Limit {
  std::string metric;
  std::optional<double> min, max;
  /// Seconds of static data the metric needs to be measured at all (bias instability needs the
  /// Allan floor: hours); a capture with less has the limit out of reach.
  std::optional<double> min_static_s;
  long line = 0;  ///< line of the limit in spec.toml
};

struct Spec {
  std::filesystem::path path;
  std::string name;
  std::string part;  ///< the announced gyro part the spec is for (`part`); empty: any
  std::vector<Limit> limits;
};

/// How far a value is inside (+) or outside (-) its limit, for people: "margin +25.3 %" of the
/// nearer bound's magnitude; against a bound of 0, which has no magnitude to take a fraction of,
/// the distance itself: "exceeded by 3 frames", "at the limit" or "within it by 0.2 s".
[[nodiscard]] std::string margin_phrase(std::optional<double> min, std::optional<double> max, double value, std::string_view unit);

/// Parses spec.toml. A syntax error, an unknown key, a wrong type or an empty limit is
/// Error(kBadInput) naming the file and the line.
[[nodiscard]] Spec read_spec(const std::filesystem::path& path);

/// Whether two gyro part names are the same part: letters and digits compared without case,
/// so "MPU-3300", "mpu3300" and "MPU 3300" match.
[[nodiscard]] bool same_part(std::string_view a, std::string_view b);

/// The spec in `dir` (*.toml, by name) whose `part` is `part`; nullopt when none is, or when
/// `part` is empty. A spec there that does not parse is Error(kBadInput), as read_spec.
[[nodiscard]] std::optional<std::filesystem::path> spec_for_part(const std::filesystem::path& dir, std::string_view part);

struct Check {
  Limit limit;
  std::string unit;
  double value = 0.0;   ///< NaN: the metric could not be measured on this capture
  bool pass = false;
  bool judged = true;   ///< false: out of reach and left out of the verdict (EvaluationContext)
  double margin = 0.0;  ///< fraction of the limit left (negative: outside); NaN against a bound of 0
  std::string text;     ///< one line for people
};

struct Verdict {
  bool pass = true;
  std::vector<Check> checks;  ///< failed checks first, then the judged ones, then the others
  [[nodiscard]] std::size_t not_judged() const;
};

/// What a verdict knows of the capture beyond its metrics.
struct EvaluationContext {
  double static_s = INFINITY;  ///< seconds of static data the capture holds
  /// A limit whose min_static_s exceeds static_s: false (checkout, report) fails it like any
  /// metric that was not measured; true (the demo, which is short by design) lists it as not
  /// checked and leaves it out of the verdict.
  bool skip_out_of_reach = false;
};

/// Checks every limit against the measured metrics; a limit on a metric that could not be
/// measured fails (a checkout never passes on missing evidence), unless the context skips it
/// as out of reach.
[[nodiscard]] Verdict evaluate(const Spec& spec, const std::map<std::string, double>& metrics,
                               const EvaluationContext& context = {});

}  // namespace gyrofuse::reports
