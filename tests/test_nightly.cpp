// gyrofuse nightly over a root of captures: a corrupt one is listed and the batch goes on, a
// second run is idempotent, regressions against the previous night are flagged, baselines are
// promoted explicitly.
#include <gtest/gtest.h>
#include <unistd.h>

#include <cmath>
#include <cstdlib>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <map>
#include <string>
#include <vector>
#include <nlohmann/json.hpp>

#include "emulated_capture.hpp"
#include "gyrofuse/base/utc.hpp"
#include "gyrofuse/reports/html.hpp"
#include "gyrofuse/reports/nightly.hpp"
#include "process.hpp"

namespace fs = std::filesystem;
using nlohmann::json;

namespace {
int run_gyrofuse(const std::string& args) {
  const int status = std::system((std::string(GYROFUSE_EXE) + " " + args + " > /dev/null 2>&1").c_str());
  return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}
void set_start(const fs::path& capture, const std::string& utc) {
  std::ifstream in(capture / "meta.json");
  json meta = json::parse(in);
  meta["start_utc"] = utc;
  std::ofstream(capture / "meta.json") << meta.dump(2);
}
json read(const fs::path& p) {
  std::ifstream in(p);
  return json::parse(in);
}
}  // namespace

// GIVEN ISO-8601 UTC times as meta.json, the reports and --from/--to write them WHEN parsed and
// formatted THEN they round-trip (fractional seconds kept in the parse, whole seconds written),
// against epoch seconds worked out by hand, and anything else is NaN.
TEST(Utc, ParsesAndFormatsTheOneFormEveryLayerWrites) {
  EXPECT_EQ(gyrofuse::parse_utc_s("1970-01-01T00:00:00Z"), 0.0);
  EXPECT_EQ(gyrofuse::parse_utc_s("2026-12-23T17:05:00Z"), 1798045500.0);  // 20810 days + 17:05
  EXPECT_DOUBLE_EQ(gyrofuse::parse_utc_s("2026-12-23T17:05:00.25Z"), 1798045500.25);
  EXPECT_EQ(gyrofuse::format_utc(1798045500.75), "2026-12-23T17:05:00Z");
  EXPECT_EQ(gyrofuse::format_utc_date(1798045500.0), "2026-12-23");
  EXPECT_EQ(gyrofuse::format_utc(gyrofuse::parse_utc_s("2024-02-29T23:59:59Z")), "2024-02-29T23:59:59Z");
  for (const char* bad : {"2026-12-23T17:05:00", "2026-12-23 17:05:00Z", "yesterday", "2026-12-23T17:05:61Z", ""})
    EXPECT_TRUE(std::isnan(gyrofuse::parse_utc_s(bad))) << bad;
}

TEST(Nightly, BatchWithTrendsRegressionsAndACorruptCapture) {
  const fs::path base = fs::temp_directory_path() / ("gyrofuse_nightly_" + std::to_string(::getpid()));
  const fs::path root = base / "captures", out = base / "reports";
  fs::remove_all(base);
  fs::create_directories(root);
  // Night 1: a quiet board (MPU-3300 figures); night 2: the same board, noisier (L3G4200D).
  const fs::path golden = fs::path(GYROFUSE_SOURCE_DIR) / "tests" / "golden" / "capture";
  {
    const fs::path link = base / "tty";
    const std::string emu = std::string(GYROFUSE_EXE) + " emulate --preset mpu3300-array --pty --link " + link.string() +
                            " --duration 20 --speed 20 > /dev/null 2>&1 &";
    ASSERT_EQ(std::system(emu.c_str()), 0);
    ASSERT_EQ(run_gyrofuse("capture --port " + link.string() + " --out " + (root / "night1" / "board").string() + " --duration 3"), 0);
  }
  fs::create_directories(root / "night2");
  fs::copy(golden, root / "night2" / "board");
  set_start(root / "night1" / "board", "2026-12-12T22:00:00Z");
  set_start(root / "night2" / "board", "2026-12-13T22:00:00Z");
  fs::create_directories(root / "night2" / "broken");
  std::ofstream(root / "night2" / "broken" / "raw.gfa") << "this is not an archive";
  fs::create_directories(out / "night2__board.partial");  // what a killed run leaves behind

  EXPECT_EQ(run_gyrofuse("nightly --captures " + root.string() + " --out " + out.string() + " --jobs 2 --junit " +
                         (base / "junit.xml").string()),
            3);  // one error
  const json listing = read(out / "nightly.json");
  ASSERT_EQ(listing["captures"].size(), 3u);
  std::map<std::string, json> by;
  for (const auto& c : listing["captures"]) by[c["capture"].get<std::string>()] = c;
  EXPECT_EQ(by["night2/broken"]["result"], "ERROR");
  EXPECT_NE(by["night2/broken"]["error"].get<std::string>().find("not a gyrofuse raw archive"), std::string::npos);
  EXPECT_EQ(by["night1/board"]["regressions"].size(), 0u);
  ASSERT_GE(by["night2/board"]["regressions"].size(), 1u);
  EXPECT_NE(by["night2/board"]["regressions"][0].get<std::string>().find("previous night"), std::string::npos);
  EXPECT_TRUE(fs::exists(out / "night2__board" / "summary.json"));
  EXPECT_FALSE(fs::exists(out / "night2__board.partial"));
  EXPECT_TRUE(fs::exists(out / "trend_0_0.png"));
  // JUnit: a suite per capture, valid against the Jenkins schema; the broken capture an <error>.
  const std::string xsd = std::string(GYROFUSE_SOURCE_DIR) + "/tests/junit/jenkins-junit.xsd";
  EXPECT_EQ(gyrofuse::test::shell("xmllint --noout --schema " + xsd + " " + (base / "junit.xml").string()).code, 0);
  const auto xpath = [&](const std::string& e) { return gyrofuse::test::shell("xmllint --xpath '" + e + "' " + (base / "junit.xml").string()).out; };
  EXPECT_EQ(xpath("count(//testsuite)"), "3\n");
  EXPECT_NE(xpath("string(//testsuite[@name=\"night2/broken\"]/testcase/error/@message)").find("not a gyrofuse raw archive"), std::string::npos);
  // The schema can fail: a test case without its name is refused.
  std::ofstream(base / "bad.xml") << "<testsuites><testsuite name=\"x\" tests=\"1\" failures=\"0\" errors=\"0\"><testcase/></testsuite></testsuites>";
  EXPECT_NE(gyrofuse::test::shell("xmllint --noout --schema " + xsd + " " + (base / "bad.xml").string()).code, 0);

  // Idempotent: nothing is reported again.
  const auto stamp = fs::last_write_time(out / "night1__board" / "summary.json");
  EXPECT_EQ(run_gyrofuse("nightly --captures " + root.string() + " --out " + out.string()), 3);
  EXPECT_EQ(fs::last_write_time(out / "night1__board" / "summary.json"), stamp);

  // Promote night 2 as the baseline: night 2 no longer regresses against it.
  EXPECT_EQ(run_gyrofuse("nightly --out " + out.string() + " --promote-baseline night2/board"), 0);
  EXPECT_EQ(read(out / "baselines.json")["GF-EMU-0001"]["capture"], "night2/board");
  EXPECT_EQ(run_gyrofuse("nightly --out " + out.string() + " --promote-baseline no/such"), 3);
}

namespace {
/// A report's summary.json as the index reads it: board, start, verdict and the trend metrics.
json night_summary(const std::string& start, double value, const std::string& verdict, const std::vector<std::string>& reasons) {
  json s = {{"board", {{"serial", "GF-TEST-7"}}}, {"link", {{"start_utc", start}}},
            {"verdict", {{"result", verdict}, {"reasons", reasons}}}, {"metrics", json::object()}};
  for (const auto& m : gyrofuse::reports::trend_metrics()) s["metrics"][m.key] = {{"value", value}, {"unit", "x"}};
  return s;
}
}  // namespace

// GIVEN a metric that was 0 the night before WHEN it is worse tonight THEN the flag says "new",
// not an infinite percentage.
TEST(Nightly, ARegressionFromZeroIsNew) {
  const json previous = night_summary("2026-12-12T22:00:00Z", 0.0, "PASS", {});
  const json now = night_summary("2026-12-13T22:00:00Z", 0.002, "PASS", {});
  const auto flags = gyrofuse::reports::regressions(now, &previous, nullptr);
  ASSERT_EQ(flags.size(), gyrofuse::reports::trend_metrics().size());
  for (const auto& f : flags) {
    EXPECT_NE(f.find("0.002 against 0 (new)"), std::string::npos) << f;
    EXPECT_EQ(f.find("inf"), std::string::npos) << f;
  }
  const json doubled = night_summary("2026-12-14T22:00:00Z", 0.004, "PASS", {});
  EXPECT_NE(gyrofuse::reports::regressions(doubled, &now, nullptr)[0].find("(+100 %)"), std::string::npos);
}

// GIVEN a night that FAILs two limits WHEN the index is written THEN its row and nightly.json
// name each failed limit with its value and limit, and a PASS names none.
TEST(Nightly, TheIndexNamesTheLimitsAFailBroke) {
  const fs::path root = fs::temp_directory_path() / ("gyrofuse_nightly_fail_" + std::to_string(::getpid()));
  fs::remove_all(root);
  fs::create_directories(root);
  const std::vector<std::string> broken = {"fused_arw_deg_per_sqrt_h = 0.31 deg/sqrt(h) (limit <= 0.2 deg/sqrt(h), margin -55.0 %)",
                                           "max_gap_s = 4 s (limit <= 2 s, margin -100.0 %)"};
  std::vector<gyrofuse::reports::NightlyEntry> entries(2);
  entries[0].name = "night1/board";
  entries[0].summary = night_summary("2026-12-12T22:00:00Z", 0.1, "PASS", {"every limit holds"});
  entries[1].name = "night2/board";
  entries[1].summary = night_summary("2026-12-13T22:00:00Z", 0.1, "FAIL", broken);
  gyrofuse::reports::write_nightly_index(root, entries, "test");
  std::ifstream in(root / "index.html");
  const std::string html((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  for (const auto& b : broken) EXPECT_NE(html.find(gyrofuse::reports::html_escape(b)), std::string::npos) << b;
  EXPECT_EQ(html.find("every limit holds"), std::string::npos);
  const json listing = read(root / "nightly.json");
  std::map<std::string, json> by;
  for (const auto& c : listing["captures"]) by[c["capture"].get<std::string>()] = c;
  EXPECT_EQ(by["night2/board"]["failed_limits"], json(broken));
  EXPECT_TRUE(by["night1/board"]["failed_limits"].empty());
  fs::remove_all(root);
}

// ---------------------------------------------------------------- the batch's parts, as a library

TEST(NightlyBatch, JobPoolReportsEveryExitCodeAndKeepsEachLog) {
  const fs::path dir = fs::temp_directory_path() / ("gyrofuse_jobs_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  fs::create_directories(dir);
  std::vector<gyrofuse::reports::Job> jobs;
  for (int i = 0; i < 5; ++i)
    jobs.push_back({{"/bin/sh", "-c", "echo job " + std::to_string(i) + "; exit " + std::to_string(i)}, dir / (std::to_string(i) + ".log")});
  jobs.push_back({{"/bin/sh", "-c", "kill -9 $$"}, dir / "killed.log"});
  jobs.push_back({{(dir / "no-such-program").string()}, dir / "missing.log"});
  std::map<size_t, int> codes;
  gyrofuse::reports::run_jobs(jobs, 2, [&](size_t index, int code) { EXPECT_TRUE(codes.emplace(index, code).second); });
  ASSERT_EQ(codes.size(), jobs.size());
  for (int i = 0; i < 5; ++i) {
    EXPECT_EQ(codes[static_cast<size_t>(i)], i);
    std::ifstream log(dir / (std::to_string(i) + ".log"));
    std::string line;
    std::getline(log, line);
    EXPECT_EQ(line, "job " + std::to_string(i));
  }
  EXPECT_EQ(codes[5], gyrofuse::reports::kJobKilled);
  EXPECT_EQ(codes[6], 127);
}

TEST(NightlyBatch, AReportIsUpToDateOnlyForTheSameArchiveBytesAndToolVersion) {
  const fs::path dir = fs::temp_directory_path() / ("gyrofuse_fresh_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  fs::create_directories(dir / "report");
  const fs::path archive = dir / "raw.gfa";
  std::ofstream(archive) << "archive bytes";
  namespace r = gyrofuse::reports;
  EXPECT_FALSE(r::up_to_date_summary(dir / "report", archive, "1.0"));  // no summary.json: partial or missing
  const json summary = {{"tool", {{"version", "1.0"}}}, {"input", {{"sha256", r::sha256_file(archive)}}}};
  std::ofstream(dir / "report" / "summary.json") << summary.dump();
  ASSERT_TRUE(r::up_to_date_summary(dir / "report", archive, "1.0"));
  EXPECT_EQ(*r::up_to_date_summary(dir / "report", archive, "1.0"), summary);
  EXPECT_FALSE(r::up_to_date_summary(dir / "report", archive, "1.1"));  // another tool version
  std::ofstream(archive, std::ios::app) << "more";
  EXPECT_FALSE(r::up_to_date_summary(dir / "report", archive, "1.0"));  // the archive grew
  std::ofstream(dir / "report" / "summary.json") << "{ not json";
  EXPECT_FALSE(r::up_to_date_summary(dir / "report", archive, "1.0"));
}

// GIVEN a soak capture whose receive times span three and a half UTC days (one second of frames
// stamped every hour, from 06:00 three days ago to 05:00 today) WHEN nightly runs THEN each UTC
// day is its own entry (capture@YYYY-MM-DD) reporting only that day's frames, trended across
// the days; while a capture still holds the archive's lock, today is not reported; a second run
// finds every day up to date.
TEST(Nightly, ASoakIsReportedOneUtcDayAtATime) {
  namespace r = gyrofuse::reports;
  const fs::path root = fs::temp_directory_path() / ("gyrofuse_soak_" + std::to_string(::getpid()));
  fs::remove_all(root);
  const fs::path capture = root / "captures" / "soak";
  fs::create_directories(capture);
  const std::int64_t today = static_cast<std::int64_t>(std::time(nullptr)) / 86400 * 86400;
  const std::int64_t start = today - 3 * 86400 + 6 * 3600;
  std::int64_t hour = 0;
  {
    gyrofuse::link::ArchiveWriter archive(capture / gyrofuse::link::kArchiveName, [&] {
      const std::int64_t at_s = start + 3600 * hour;
      return gyrofuse::link::ArchiveWriter::Stamp{at_s * 1'000'000'000, at_s * 1'000'000'000};
    });
    ASSERT_TRUE(archive.event("open", "\"port\":\"emulator\""));
    gyrofuse::emulator::BoardEmulator emu(gyrofuse::test::preset_board("l3g4200d-array", 72));
    std::vector<std::uint8_t> second;
    for (; emu.next_second(second); ++hour) {
      ASSERT_TRUE(archive.data(second));
      second.clear();
    }
  }
  char utc[32];
  const std::time_t start_t = static_cast<std::time_t>(start);
  std::strftime(utc, sizeof utc, "%Y-%m-%dT%H:%M:%SZ", std::gmtime(&start_t));
  std::ofstream(capture / "meta.json") << json({{"start_utc", utc}}).dump();
  const auto day_of = [](std::int64_t epoch_s) {
    char text[16];
    const std::time_t t = static_cast<std::time_t>(epoch_s);
    std::strftime(text, sizeof text, "%Y-%m-%d", std::gmtime(&t));
    return std::string(text);
  };
  {
    const gyrofuse::link::ArchiveWriter holder(capture / gyrofuse::link::kArchiveName);  // a capture still writing it
    const auto entries = r::find_captures(root / "captures", root / "reports");
    ASSERT_EQ(entries.size(), 3u);
    EXPECT_EQ(entries.back().name, "soak@" + day_of(today - 86400));
  }
  const auto entries = r::find_captures(root / "captures", root / "reports");
  ASSERT_EQ(entries.size(), 4u);
  ASSERT_EQ(run_gyrofuse("nightly --captures " + (root / "captures").string() + " --out " + (root / "reports").string()), 0);
  const int frames[] = {18, 24, 24, 6};  // 06:00-24:00, two whole days, 00:00-05:00
  for (int d = 0; d < 4; ++d) {
    const std::string name = "soak@" + day_of(today - (3 - d) * 86400);
    SCOPED_TRACE(name);
    const json s = read(root / "reports" / r::report_name(name) / "summary.json");
    EXPECT_EQ(s["input"]["samples"].get<int>(), 100 * frames[d]);
    // A later day starts after the firmware's filter ran: a loss of its own, so the firmware
    // is compared only where the reference agrees with it again, never on a cold start.
    const json& o = s["onboard_vs_reference"];
    EXPECT_EQ(o["link_losses"].get<int>() >= 1, d > 0);
    EXPECT_TRUE(o["samples"] == 0 || o["max"]["value"].get<double>() < 1e-5) << o.dump();
  }
  const json listing = read(root / "reports" / "nightly.json");
  ASSERT_EQ(listing["captures"].size(), 4u);
  EXPECT_EQ(listing["captures"][0]["capture"], "soak@" + day_of(today));  // newest first, by the day's start
  EXPECT_EQ(listing["captures"][3]["capture"], "soak@" + day_of(today - 3 * 86400));
  const std::string log = (root / "second.log").string();
  ASSERT_EQ(std::system((std::string(GYROFUSE_EXE) + " nightly --captures " + (root / "captures").string() + " --out " +
                         (root / "reports").string() + " > " + log + " 2>&1").c_str()), 0);
  std::ifstream in(log);
  const std::string second_run((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  EXPECT_NE(second_run.find("0 to report"), std::string::npos) << second_run;
}
