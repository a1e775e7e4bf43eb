// gyrofuse nightly --scheduler slurm on a real single-node Slurm (tests/slurm_cluster.hpp):
// the same index as the local run, Slurm's reason for a task that failed, was cancelled or ran
// out of time, and a resumed batch that submits only what is missing.
#include <gtest/gtest.h>
#include <sys/stat.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <regex>

#include "gyrofuse/reports/slurm.hpp"
#include "gyrofuse/base/error.hpp"
#include "slurm_cluster.hpp"

namespace fs = std::filesystem;
using nlohmann::json;
using gyrofuse::test::shell;
using gyrofuse::test::SlurmCluster;

namespace {

json read(const fs::path& p) {
  std::ifstream in(p);
  return json::parse(in);
}

std::map<std::string, json> by_capture(const fs::path& reports) {
  std::map<std::string, json> out;
  const json listing = read(reports / "nightly.json");
  for (const auto& c : listing["captures"]) out[c["capture"].get<std::string>()] = c;
  return out;
}

/// Four copies of the golden capture on four nights, and one that is not an archive.
fs::path make_captures(const fs::path& base) {
  const fs::path root = base / "captures";
  const fs::path golden = fs::path(GYROFUSE_SOURCE_DIR) / "tests" / "golden" / "capture";
  for (int night = 1; night <= 4; ++night) {
    const fs::path dir = root / ("night" + std::to_string(night));
    fs::create_directories(root);
    fs::copy(golden, dir, fs::copy_options::recursive);
    json meta = read(dir / "meta.json");
    meta["start_utc"] = "2026-12-1" + std::to_string(night) + "T22:00:00Z";
    std::ofstream(dir / "meta.json") << meta.dump(2);
  }
  fs::create_directories(root / "broken");
  std::ofstream(root / "broken" / "raw.gfa") << "this is not an archive";
  return root;
}

struct Submitted {
  int code = -1;
  std::string out, array_job, index_job;
  fs::path plan;
};

Submitted nightly_slurm(const fs::path& captures, const fs::path& reports, const std::string& extra) {
  const std::string spec = std::string(GYROFUSE_SOURCE_DIR) + "/assets/specs/l3g4200d-board.toml";
  const auto r = shell(std::string(GYROFUSE_EXE) + " nightly --scheduler slurm --captures " + captures.string() + " --out " +
                       reports.string() + " --spec " + spec + " " + extra);
  Submitted s{r.code, r.out, "", "", ""};
  std::smatch m;
  if (std::regex_search(r.out, m, std::regex(R"(array job (\d+) \(\d+ tasks\), index job (\d+) \(afterany:\d+\); plan (\S+))"))) {
    s.array_job = m[1];
    s.index_job = m[2];
    s.plan = m[3].str();
  }
  return s;
}

std::vector<std::string> plan_tasks(const Submitted& s) { return read(s.plan / "plan.json")["tasks"].get<std::vector<std::string>>(); }

class NightlySlurm : public ::testing::Test {
 protected:
  void SetUp() override {
    ASSERT_TRUE(cluster_.ready()) << "single-node Slurm did not start (cmake/deps.sh installs it): " << cluster_.error();
    base_ = fs::temp_directory_path() / ("gyrofuse_nightly_slurm_" + std::to_string(::getpid()));
    fs::remove_all(base_);
    captures_ = make_captures(base_);
  }
  void TearDown() override { fs::remove_all(base_); }

  SlurmCluster cluster_;
  fs::path base_, captures_;
};

}  // namespace

TEST_F(NightlySlurm, GivesTheLocalRunsIndexAndSlurmsReasonForAFailedTask) {
  // GIVEN the same captures reported locally and through a Slurm job array
  const std::string spec = std::string(GYROFUSE_SOURCE_DIR) + "/assets/specs/l3g4200d-board.toml";
  const auto local = shell(std::string(GYROFUSE_EXE) + " nightly --captures " + captures_.string() + " --out " +
                           (base_ / "local").string() + " --spec " + spec + " --jobs 2 --junit " + (base_ / "local.xml").string());
  ASSERT_EQ(local.code, 3) << local.out;  // the broken capture
  const Submitted s = nightly_slurm(captures_, base_ / "slurm", "--wait --junit " + (base_ / "slurm.xml").string());
  // THEN --wait exits with the batch's status, after both jobs, and the indexes agree
  ASSERT_EQ(s.code, 3) << s.out;
  ASSERT_FALSE(s.array_job.empty()) << s.out;
  EXPECT_EQ(plan_tasks(s).size(), 5u);
  const auto want = by_capture(base_ / "local"), got = by_capture(base_ / "slurm");
  ASSERT_EQ(got.size(), 5u);
  for (const auto& [name, entry] : want) {
    SCOPED_TRACE(name);
    ASSERT_TRUE(got.count(name));
    EXPECT_EQ(got.at(name)["result"], entry["result"]);
    if (entry["result"] == "ERROR") continue;
    EXPECT_EQ(got.at(name)["regressions"], entry["regressions"]);
    EXPECT_EQ(read(base_ / "slurm" / name / "summary.json")["metrics"], read(base_ / "local" / name / "summary.json")["metrics"]);
    EXPECT_EQ(read(base_ / "slurm" / name / "summary.json")["verdict"], read(base_ / "local" / name / "summary.json")["verdict"]);
  }
  // AND the JUnit files agree but for the failed task's message (sorted by name: the first suite)
  const auto junit_local = shell("xmllint --xpath '/testsuites/testsuite[position()>1]' " + (base_ / "local.xml").string());
  const auto junit_slurm = shell("xmllint --xpath '/testsuites/testsuite[position()>1]' " + (base_ / "slurm.xml").string());
  EXPECT_EQ(junit_local.code, 0);
  EXPECT_EQ(junit_slurm.out, junit_local.out);
  // AND the failed task is listed with Slurm's state and reason and the report's own error
  const std::string error = got.at("broken")["error"].get<std::string>();
  EXPECT_NE(error.find("Slurm task " + s.array_job + "_0 FAILED (NonZeroExitCode)"), std::string::npos) << error;
  EXPECT_NE(error.find("not a gyrofuse raw archive"), std::string::npos) << error;
  EXPECT_FALSE(fs::exists(base_ / "slurm" / "night1.partial"));
}

TEST_F(NightlySlurm, AResumedBatchSubmitsOnlyWhatIsMissingAndCancelledTasksAreListed) {
  const Submitted first = nightly_slurm(captures_, base_ / "slurm", "--wait");
  ASSERT_EQ(first.code, 3) << first.out;
  const auto kept = fs::last_write_time(base_ / "slurm" / "night1" / "summary.json");
  const auto before = by_capture(base_ / "slurm");

  // GIVEN two reports lost and a capture whose archive is a FIFO (its report waits forever)
  fs::remove_all(base_ / "slurm" / "night2");
  fs::remove_all(base_ / "slurm" / "night3");
  fs::create_directories(captures_ / "stuck");
  ASSERT_EQ(::mkfifo((captures_ / "stuck" / "raw.gfa").c_str(), 0644), 0);
  // WHEN the batch runs again, held, night2's task is cancelled before it starts and the stuck
  // one while it runs
  const Submitted resumed = nightly_slurm(captures_, base_ / "slurm", "--sbatch-arg=--hold");
  ASSERT_EQ(resumed.code, 0) << resumed.out;  // returns once submitted
  ASSERT_FALSE(resumed.index_job.empty()) << resumed.out;
  // THEN only what is missing is submitted, sorted by name
  ASSERT_EQ(plan_tasks(resumed), (std::vector<std::string>{"broken", "night2", "night3", "stuck"}));
  // AND a submission that overlaps it leaves them to it
  const Submitted overlapping = nightly_slurm(captures_, base_ / "slurm", "");
  EXPECT_EQ(overlapping.code, 0) << overlapping.out;
  EXPECT_TRUE(overlapping.array_job.empty()) << overlapping.out;
  EXPECT_NE(overlapping.out.find("4 captures left to an earlier batch still in flight"), std::string::npos) << overlapping.out;
  ASSERT_EQ(shell("scancel " + resumed.array_job + "_1").code, 0);
  ASSERT_EQ(shell("scontrol release " + resumed.array_job + " " + resumed.index_job).code, 0);
  const std::string stuck_task = resumed.array_job + "_3";
  ASSERT_TRUE(SlurmCluster::wait_for([&] { return shell("squeue -h -r -j " + stuck_task + " -o %T").out.rfind("RUNNING", 0) == 0; }, 60.0));
  ASSERT_EQ(shell("scancel " + stuck_task).code, 0);
  ASSERT_TRUE(SlurmCluster::wait_for([&] { return fs::exists(resumed.plan / "outcome.json"); }, 120.0))
      << shell("squeue -t all; cat " + (resumed.plan / "index.out").string()).out;
  // AND the index lists each with what Slurm knows of it
  const auto got = by_capture(base_ / "slurm");
  EXPECT_EQ(got.at("night3")["result"], before.at("night3")["result"]);
  EXPECT_TRUE(fs::exists(base_ / "slurm" / "night3" / "summary.json"));
  const std::string stuck = got.at("stuck")["error"].get<std::string>();
  EXPECT_NE(stuck.find("Slurm task " + stuck_task + " CANCELLED"), std::string::npos) << stuck;
  EXPECT_NE(stuck.find("slurmstepd"), std::string::npos) << stuck;
  const std::string night2 = got.at("night2")["error"].get<std::string>();
  EXPECT_NE(night2.find("Slurm task " + resumed.array_job + "_1 has no record in Slurm"), std::string::npos) << night2;
  EXPECT_NE(night2.find("the task never ran"), std::string::npos) << night2;
  EXPECT_NE(got.at("broken")["error"].get<std::string>().find("FAILED (NonZeroExitCode)"), std::string::npos);
  EXPECT_EQ(fs::last_write_time(base_ / "slurm" / "night1" / "summary.json"), kept);  // not reported again
  EXPECT_EQ(read(resumed.plan / "outcome.json")["errors"], 3);
}

// Slurm's shortest time limit is one minute, and it checks limits every 30 s or so: this test
// waits about 90 s, mostly asleep.
TEST_F(NightlySlurm, ATaskOverItsTimeLimitIsListedWithSlurmsReason) {
  // GIVEN a capture whose report never ends (its archive is a FIFO nobody writes)
  const fs::path root = base_ / "slow";
  fs::create_directories(root / "stuck");
  ASSERT_EQ(::mkfifo((root / "stuck" / "raw.gfa").c_str(), 0644), 0);
  // WHEN it is reported through Slurm with a one-minute limit
  const Submitted s = nightly_slurm(root, base_ / "slow_reports", "--time-limit 1 --wait");
  // THEN the batch ends with the task listed as timed out, in Slurm's words
  ASSERT_EQ(s.code, 3) << s.out;
  const std::string error = by_capture(base_ / "slow_reports").at("stuck")["error"].get<std::string>();
  EXPECT_NE(error.find("Slurm task " + s.array_job + "_0 TIMEOUT (TimeLimit)"), std::string::npos) << error;
  EXPECT_NE(error.find("DUE TO TIME LIMIT"), std::string::npos) << error;
}

TEST(NightlySlurmOptions, AnAbsurdTimeLimitOrMemoryIsRefusedBeforeAnythingIsSubmitted) {
  const std::string base = std::string(GYROFUSE_EXE) + " nightly --scheduler slurm --captures /tmp --out /tmp/x ";
  const auto t = shell(base + "--time-limit 0");
  EXPECT_EQ(t.code, 2) << t.out;
  EXPECT_NE(t.out.find("--time-limit '0'"), std::string::npos) << t.out;
  const auto m = shell(base + "--mem lots");
  EXPECT_EQ(m.code, 2) << m.out;
  EXPECT_NE(m.out.find("--mem 'lots'"), std::string::npos) << m.out;
}

TEST(NightlySlurmOptions, SlurmsTimeAndMemoryFormsAreAcceptedAndOthersNamed) {
  using gyrofuse::reports::check_slurm_options;
  using gyrofuse::reports::SlurmOptions;
  for (const char* t : {"30", "30:00", "1:00:00", "2-12", "2-12:30", "2-12:30:00", "UNLIMITED"})
    EXPECT_NO_THROW(check_slurm_options(SlurmOptions{"", t, "", {}})) << t;
  for (const char* m : {"4096", "512M", "4G", "1T"}) EXPECT_NO_THROW(check_slurm_options(SlurmOptions{"", "", m, {}})) << m;
  for (const char* t : {"0", "00:00", "0-0", "1h", "-5", "1:2:3:4", "12-"}) {
    try {
      check_slurm_options(SlurmOptions{"", t, "", {}});
      ADD_FAILURE() << t << " accepted";
    } catch (const gyrofuse::Error& e) {
      EXPECT_NE(std::string(e.what()).find(std::string("--time-limit '") + t + "'"), std::string::npos) << e.what();
    }
  }
  for (const char* m : {"0", "4 G", "4GB", "-1G", "G"})
    EXPECT_THROW(check_slurm_options(SlurmOptions{"", "", m, {}}), gyrofuse::Error) << m;
}
