// spec.toml, the verdict, and gyrofuse checkout end to end over a pty.
#include <fcntl.h>
#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <ctime>
#include <filesystem>
#include <fstream>
#include <map>
#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include "gyrofuse/reports/spec.hpp"
#include "process.hpp"
#include "gyrofuse/base/error.hpp"

namespace fs = std::filesystem;
using namespace gyrofuse;
using test::spawn;
using test::wait_exit;

namespace {
fs::path write(const std::string& name, const std::string& text) {
  const auto p = fs::temp_directory_path() / ("gyrofuse_spec_" + std::to_string(::getpid()) + "_" + name);
  std::ofstream(p) << text;
  return p;
}
/// One XPath 1.0 string from an XML file, read by libxml2 (xmllint), not by gyrofuse.
std::string xpath(const fs::path& xml, const std::string& expr) {
  std::string out = test::shell("xmllint --xpath '" + expr + "' " + xml.string()).out;
  while (!out.empty() && out.back() == '\n') out.pop_back();
  return out;
}
std::string junit_case(const std::string& classname, const std::string& name, const std::string& rest) {
  return "//testcase[@classname=\"" + classname + "\" and @name=\"" + name + "\"]" + rest;
}
bool valid_junit(const fs::path& xml) {
  const fs::path xsd = fs::path(GYROFUSE_SOURCE_DIR) / "tests" / "junit" / "jenkins-junit.xsd";
  return test::shell("xmllint --noout --schema " + xsd.string() + " " + xml.string()).code == 0;
}
std::string error_of(const fs::path& p) {
  try {
    (void)reports::read_spec(p);
  } catch (const Error& e) {
    return e.what();
  }
  return "";
}
}  // namespace

TEST(Spec, ShippedSpecsParse) {
  for (const char* name : {"l3g4200d-board.toml", "mpu3300-board.toml"}) {
    const auto spec = reports::read_spec(fs::path(GYROFUSE_SOURCE_DIR) / "assets" / "specs" / name);
    EXPECT_GE(spec.limits.size(), 5u) << name;
  }
}

TEST(Spec, MalformedSpecsNameTheLine) {
  EXPECT_NE(error_of(write("a.toml", "name = \"x\"\n[limits.fused_rate_precision_dps]\nmax = 0.1\n[limits.made_up]\nmax = 1\n"))
                .find(":4: unknown metric 'made_up'"),
            std::string::npos);
  EXPECT_NE(error_of(write("b.toml", "name = \"x\"\n\n[limits\nmax = 1\n")).find(":3: invalid TOML"), std::string::npos);
  EXPECT_NE(error_of(write("c.toml", "[limits.max_gap_s]\nmaximum = 2\n")).find(":2: 'maximum' in limits.max_gap_s"),
            std::string::npos);
  EXPECT_NE(error_of(write("d.toml", "colour = 1\n")).find(":1: unknown key 'colour'"), std::string::npos);
  EXPECT_NE(error_of(write("e.toml", "[limits.max_gap_s]\nmax = \"two\"\n")).find(":2: limits.max_gap_s.max must be a finite number"),
            std::string::npos);
}

TEST(Spec, VerdictListsFailuresFirstWithMargins) {
  const auto spec = reports::read_spec(write("v.toml",
                                             "[limits.max_gap_s]\nmax = 2\n[limits.fused_rate_precision_dps]\nmax = 0.1\n"
                                             "[limits.fused_bias_instability_deg_per_h]\nmax = 3\n"));
  const auto v = reports::evaluate(spec, {{"max_gap_s", 1.0}, {"fused_rate_precision_dps", 0.15}});
  EXPECT_FALSE(v.pass);
  ASSERT_EQ(v.checks.size(), 3u);
  EXPECT_FALSE(v.checks[0].pass);
  EXPECT_FALSE(v.checks[1].pass);
  EXPECT_TRUE(v.checks[2].pass);
  EXPECT_NEAR(v.checks[2].margin, 0.5, 1e-12);  // 1 s against a 2 s limit
  bool missing_reported = false;
  for (const auto& c : v.checks) missing_reported |= c.text.find("not measured") != std::string::npos;
  EXPECT_TRUE(missing_reported);
  EXPECT_TRUE(reports::evaluate(spec, {{"max_gap_s", 2.0}, {"fused_rate_precision_dps", 0.1}, {"fused_bias_instability_deg_per_h", 2.9}}).pass);
}

// GIVEN limits of max = 0 and min = 0, which have no magnitude for a percentage WHEN a value
// exceeds, meets or keeps within one THEN the text says by how much in the metric's unit
// (not -3e302 %), and the margin is NaN, which summary.json writes as null.
TEST(Spec, AZeroLimitSaysByHowMuchItIsExceeded) {
  const auto spec = reports::read_spec(write("zero.toml", "[limits.frames_missing]\nmax = 0\n[limits.max_gap_s]\nmin = 0\nmax = 2\n"));
  const auto failed = reports::evaluate(spec, {{"frames_missing", 3.0}, {"max_gap_s", 0.5}});
  ASSERT_FALSE(failed.pass);
  EXPECT_NE(failed.checks[0].text.find("frames_missing = 3 frames (limit <= 0 frames, exceeded by 3 frames)"), std::string::npos)
      << failed.checks[0].text;
  EXPECT_TRUE(std::isnan(failed.checks[0].margin));
  EXPECT_NE(failed.checks[1].text.find("within it by 0.5 s"), std::string::npos) << failed.checks[1].text;
  const auto met = reports::evaluate(spec, {{"frames_missing", 0.0}, {"max_gap_s", 0.0}});
  EXPECT_TRUE(met.pass);
  for (const auto& c : met.checks) EXPECT_NE(c.text.find("at the limit"), std::string::npos) << c.text;
  EXPECT_EQ(reports::margin_phrase(std::nullopt, 0.1, 0.075, "deg/s"), "margin +25.0 %");
}

TEST(Spec, ALimitOutOfReachOfTheCaptureIsSkippedOnlyWhenAsked) {
  // GIVEN a bias-instability limit that needs 2 h of static data and a 400 s capture
  const auto spec = reports::read_spec(write("reach.toml",
                                             "[limits.fused_bias_instability_deg_per_h]\nmax = 3\nmin_static_s = 7200\n"
                                             "[limits.max_gap_s]\nmax = 2\n"));
  ASSERT_EQ(spec.limits.size(), 2u);
  const std::map<std::string, double> metrics = {{"max_gap_s", 0.5}};
  // WHEN a checkout judges it THEN it fails, saying how much static data it needs
  const auto strict = reports::evaluate(spec, metrics, {400.0, false});
  EXPECT_FALSE(strict.pass);
  EXPECT_EQ(strict.not_judged(), 0u);
  EXPECT_NE(strict.checks[0].text.find("needs 7200 s of static data, this capture has 400 s"), std::string::npos)
      << strict.checks[0].text;
  // WHEN the demo judges it THEN it is listed last as not checked and the verdict rests on the rest
  const auto lenient = reports::evaluate(spec, metrics, {400.0, true});
  EXPECT_TRUE(lenient.pass);
  EXPECT_EQ(lenient.not_judged(), 1u);
  EXPECT_FALSE(lenient.checks.back().judged);
  EXPECT_EQ(lenient.checks.back().limit.metric, "fused_bias_instability_deg_per_h");
  // A capture with enough static data is judged even when lenient: a missing value then fails.
  EXPECT_FALSE(reports::evaluate(spec, metrics, {7200.0, true}).pass);
  EXPECT_TRUE(reports::evaluate(spec, {{"max_gap_s", 0.5}, {"fused_bias_instability_deg_per_h", 2.0}}, {7200.0, true}).pass);
  EXPECT_NE(error_of(write("neg.toml", "[limits.max_gap_s]\nmax = 2\nmin_static_s = -1\n")).find(":3: limits.max_gap_s.min_static_s must be positive"),
            std::string::npos);
}

// A board over a pty: a spec it meets gives exit 0, a spec it cannot meet gives exit 1 with the
// failed limit in summary.json.
namespace {
/// The JUnit file of a checkout, read back by libxml2: valid against the Jenkins schema, one
/// gyrofuse.spec case per check with a failure exactly where the verdict failed (its value in
/// the message), and the link and on-board cases passing on a clean emulated link.
void expect_junit_matches(const fs::path& xml, const nlohmann::json& summary) {
  ASSERT_TRUE(valid_junit(xml)) << test::shell("xmllint --noout --schema " GYROFUSE_SOURCE_DIR "/tests/junit/jenkins-junit.xsd " + xml.string()).out;
  const auto& checks = summary["verdict"]["checks"];
  EXPECT_EQ(xpath(xml, "count(//testcase[@classname=\"gyrofuse.spec\"])"), std::to_string(checks.size()));
  for (const auto& c : checks) {
    const std::string metric = c["metric"].get<std::string>();
    SCOPED_TRACE(metric);
    const std::string failures = xpath(xml, "count(" + junit_case("gyrofuse.spec", metric, "/failure") + ")");
    EXPECT_EQ(failures, c["pass"].get<bool>() ? "0" : "1");
    if (c["pass"].get<bool>()) continue;
    const std::string message = xpath(xml, "string(" + junit_case("gyrofuse.spec", metric, "/failure/@message") + ")");
    EXPECT_NE(message.find(fmt::format("{} = {:.6g} {}", metric, c["value"]["value"].get<double>(), c["value"]["unit"].get<std::string>())),
              std::string::npos) << message;
  }
  for (const char* name : {"frames_rejected", "frames_missing"})
    EXPECT_EQ(xpath(xml, "count(" + junit_case("gyrofuse.link", name, "/*[self::failure or self::skipped]") + ")"), "0") << name;
  EXPECT_EQ(xpath(xml, "count(" + junit_case("gyrofuse.onboard", "residual_rms_dps", "/failure") + ")"), "0");
  EXPECT_EQ(xpath(xml, "string(/testsuites/@failures)"), summary["verdict"]["result"] == "PASS" ? "0" : "1");
}
}  // namespace

TEST(Checkout, PassAndFailOverAPty) {
  const fs::path base = fs::temp_directory_path() / ("gyrofuse_checkout_" + std::to_string(::getpid()));
  fs::remove_all(base);
  fs::create_directories(base);
  const auto lenient = write("pass.toml", "name = \"lenient\"\n[limits.fused_rate_precision_dps]\nmax = 0.5\n"
                                         "[limits.residual_rms_dps]\nmax = 1e-4\n[limits.crc_failure_rate]\nmax = 0\n"
                                         "[limits.frames_missing]\nmax = 0\n");
  const auto strict = write("fail.toml", "name = \"strict\"\n[limits.fused_rate_precision_dps]\nmax = 1e-6\n");
  int codes[2] = {-1, -1};
  const fs::path specs[2] = {lenient, strict};
  for (int i = 0; i < 2; ++i) {
    const fs::path link = base / ("tty" + std::to_string(i)), out = base / ("run" + std::to_string(i));
    // A board does not wait for a listener: the emulator keeps 8 board-seconds for a reader that
    // is late, 1.6 s at 5x, which a checkout starting on a loaded machine needs (at 25x, 0.3 s
    // was too little beside the parallel suite).
    const pid_t emu = spawn({"emulate", "--pty", "--link", link, "--duration", "25", "--speed", "5"});
    const pid_t chk = spawn({"checkout", "--port", link, "--duration", "7", "--out", out, "--spec", specs[i], "--junit", out / "junit.xml"});
    codes[i] = wait_exit(chk);
    wait_exit(emu);
    std::ifstream in(out / "report" / "summary.json");
    const auto summary = nlohmann::json::parse(in);
    EXPECT_EQ(summary["verdict"]["result"], i == 0 ? "PASS" : "FAIL");
    if (i == 1) {
      EXPECT_NE(summary["verdict"]["reasons"][0].get<std::string>().find("fused_rate_precision_dps"), std::string::npos);
    }
    EXPECT_EQ(summary["link"]["frames_good"].get<int>(), 28);  // 25 science + 3 housekeeping
    expect_junit_matches(out / "junit.xml", summary);
  }
  EXPECT_EQ(codes[0], 0);
  EXPECT_EQ(codes[1], 1);
  // The strict limit's failure names the value, the limit, the margin and the unit.
  const std::string message = xpath(base / "run1" / "junit.xml", "string(" + junit_case("gyrofuse.spec", "fused_rate_precision_dps", "/failure/@message") + ")");
  EXPECT_NE(message.find("limit <= 1e-06 deg/s, margin -"), std::string::npos) << message;
  EXPECT_EQ(xpath(base / "run0" / "junit.xml", "string(/testsuites/@failures)"), "0");
}

// GIVEN a board whose chips drift up to 0.03 deg/s/degC (the L3G4200D preset) through a
// temperature ramp, and a spec allowing 0.005 deg/s/degC WHEN checked out over a pty THEN the
// report fits the drift and the verdict fails on thermal_sensitivity_dps_per_c.
TEST(Checkout, AThermalCheckoutFailsOnTheThermalSensitivity) {
  const fs::path base = fs::temp_directory_path() / ("gyrofuse_thermal_checkout_" + std::to_string(::getpid()));
  fs::remove_all(base);
  fs::create_directories(base);
  const auto spec = write("thermal.toml", "name = \"thermal\"\n[limits.thermal_sensitivity_dps_per_c]\nmax = 0.005\n"
                                          "[limits.thermal_hysteresis_dps]\nmax = 1\n[limits.compensated_residual_dps]\nmax = 1\n");
  const fs::path link = base / "tty", out = base / "run";
  const pid_t emu = spawn({"emulate", "--pty", "--link", link, "--duration", "600", "--speed", "100", "--thermal", "ramp:15:45:4"});
  const int code = wait_exit(spawn({"checkout", "--port", link, "--duration", "9", "--out", out, "--spec", spec}));
  wait_exit(emu);
  EXPECT_EQ(code, 1);
  std::ifstream in(out / "report" / "summary.json");
  const auto summary = nlohmann::json::parse(in);
  ASSERT_EQ(summary["verdict"]["result"], "FAIL");
  ASSERT_EQ(summary["verdict"]["reasons"].size(), 1u) << summary["verdict"].dump();
  EXPECT_NE(summary["verdict"]["reasons"][0].get<std::string>().find("thermal_sensitivity_dps_per_c"), std::string::npos);
  const double sensitivity = summary["metrics"]["thermal_sensitivity_dps_per_c"]["value"].get<double>();
  EXPECT_GT(sensitivity, 0.005);
  EXPECT_LT(sensitivity, 0.06);  // twice the datasheet's bound
  EXPECT_TRUE(fs::exists(out / "report" / "thermal_bias_x.png"));
}

// GIVEN a capture still being written by a running emulation (10x real time) WHEN a window of
// it is reported, by seconds from the start and by UTC THEN the report holds only the window's
// samples and frames, with no frame refused at its edges, while the capture goes on; a window
// of one second of receive time holds one second of frames (10 at 10x, 100 samples each).
TEST(ReportWindow, AWindowOfACaptureThatIsStillBeingWritten) {
  const fs::path base = fs::temp_directory_path() / ("gyrofuse_window_" + std::to_string(::getpid()));
  fs::remove_all(base);
  fs::create_directories(base);
  const fs::path link = base / "tty", capture = base / "capture";
  const pid_t emu = spawn({"emulate", "--pty", "--link", link, "--duration", "600", "--speed", "10"});
  for (int i = 0; i < 100 && !fs::exists(link); ++i) ::usleep(50000);
  const pid_t cap = spawn({"capture", "--port", link, "--out", capture, "--duration", "8"});
  ::usleep(4000000);
  const int running = wait_exit(spawn({"report", capture, "--out", base / "running", "--from", "1", "--to", "1e6"}, base / "running.log"));
  int status = 0;
  EXPECT_EQ(::waitpid(cap, &status, WNOHANG), 0);  // the capture is still writing
  EXPECT_EQ(running, 0) << test::shell("cat " + (base / "running.log").string()).out;
  EXPECT_EQ(wait_exit(cap), 0);
  ::kill(emu, SIGTERM);
  wait_exit(emu);
  const auto summary = [&](const std::string& name) {
    std::ifstream in(base / name / "summary.json");
    return nlohmann::json::parse(in);
  };
  const nlohmann::json partial = summary("running");
  EXPECT_EQ(partial["input"]["window"]["from_s"], 1.0);
  EXPECT_EQ(partial["link"]["frames_rejected_crc"], 0);
  EXPECT_EQ(partial["link"]["sequence_gaps"], 0);
  EXPECT_GE(partial["link"]["frames_good"].get<int>(), 20);  // about 3 s at 10 frames a second

  std::ifstream meta_in(capture / "meta.json");
  const std::string start = nlohmann::json::parse(meta_in)["start_utc"];
  std::tm tm{};
  ASSERT_NE(::strptime(start.c_str(), "%Y-%m-%dT%H:%M:%SZ", &tm), nullptr) << start;
  const std::time_t two_later = ::timegm(&tm) + 2;
  char utc[32];
  std::strftime(utc, sizeof utc, "%Y-%m-%dT%H:%M:%SZ", std::gmtime(&two_later));
  ASSERT_EQ(wait_exit(spawn({"report", capture, "--out", base / "second", "--from", "2", "--to", "3"})), 0);
  ASSERT_EQ(wait_exit(spawn({"report", capture, "--out", base / "utc", "--from", utc, "--to", "3"})), 0);
  const nlohmann::json second = summary("second");
  const int samples = second["input"]["samples"].get<int>();
  EXPECT_GE(samples, 800);
  EXPECT_LE(samples, 1200);
  EXPECT_EQ(second["link"]["frames_rejected_crc"], 0);
  EXPECT_EQ(summary("utc")["input"]["samples"], samples);  // 2 s after start_utc is --from 2
  const int all = wait_exit(spawn({"report", capture, "--out", base / "late", "--from", "100"}, base / "late.log"));
  EXPECT_EQ(all, 3);
  EXPECT_NE(test::shell("cat " + (base / "late.log").string()).out.find("no science frame was received in the window [100, inf) s"),
            std::string::npos);
}
