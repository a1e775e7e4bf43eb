#pragma once
// JUnit XML for CI servers and test benches (Jenkins, GitLab): one <testsuite> per report, with
// a test case per spec limit, the link's health and the on-board comparison (docs/reports.md,
// "JUnit XML").
#include <filesystem>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

namespace gyrofuse::reports {

struct JunitCase {
  enum class Outcome { kPass, kFailure, kError, kSkipped };
  std::string classname;  ///< gyrofuse.spec, gyrofuse.link, gyrofuse.onboard or gyrofuse.report
  std::string name;
  Outcome outcome = Outcome::kPass;
  std::string message;  ///< why it failed or was skipped: value, limit, margin, with units
  std::string detail;   ///< the report's own line (<system-out>)
};

struct JunitSuite {
  std::string name;       ///< the capture's name
  std::string timestamp;  ///< capture start, ISO 8601 UTC; empty when unknown
  std::vector<JunitCase> cases;
};

/// On-board residual RMS limit of the gyrofuse.onboard case when the spec sets none, deg/s: the
/// shipped specs' residual_rms_dps. A float32 firmware of the reference stays near 1e-7 deg/s.
inline constexpr double kOnboardResidualLimitDps = 1e-4;

/// The cases of one report, read from its summary.json:
/// - gyrofuse.spec: each limit; a failure names the value, the limit, the margin and the unit, a
///   limit out of reach of the capture is skipped;
/// - gyrofuse.link (captures only): frames_rejected and frames_missing, failed when non-zero;
/// - gyrofuse.onboard: the residual RMS of the board's fusion against the reference, failed
///   above the spec's residual_rms_dps (else kOnboardResidualLimitDps), skipped without an
///   on-board stream.
[[nodiscard]] JunitSuite junit_suite(const nlohmann::json& summary, const std::string& name);

/// A capture whose report could not be made: one gyrofuse.report case with an <error>.
[[nodiscard]] JunitSuite junit_error_suite(const std::string& name, const std::string& error);

/// <testsuites> with every suite, in the structure of the Jenkins JUnit schema
/// (tests/junit/jenkins-junit.xsd).
[[nodiscard]] std::string junit_xml(const std::vector<JunitSuite>& suites);

/// junit_xml written atomically; throws Error naming the file.
void write_junit(const std::filesystem::path& path, const std::vector<JunitSuite>& suites);

}  // namespace gyrofuse::reports
