// On-board against reference: the report reruns the fusion the board announces in its
// housekeeping, in the board's arithmetic, and compares at the board's output instants. A
// correct firmware matches to the bit whatever its method; one that does not do what it claims
// is caught.
#include <gtest/gtest.h>
#include <unistd.h>

#include <Eigen/LU>
#include <filesystem>
#include <cmath>
#include <fstream>
#include <set>
#include <nlohmann/json.hpp>

#include "emulated_capture.hpp"
#include "gyrofuse/base/error.hpp"
#include "gyrofuse/link/decoder.hpp"
#include "process.hpp"

namespace fs = std::filesystem;
using namespace gyrofuse;
using nlohmann::json;

namespace {

fs::path scratch(const std::string& name) {
  const auto p = fs::temp_directory_path() / ("gyrofuse_onboard_" + std::to_string(::getpid()) + "_" + name);
  fs::remove_all(p);
  return p;
}

json report_of(const emulator::EmulatorOptions& board, const std::string& name, const std::string& spec = "",
               const std::set<int>& lost_seconds = {}) {
  const fs::path capture = scratch(name), out = scratch(name + "_report");
  test::write_emulated_capture(capture, board, lost_seconds);
  std::vector<std::string> args = {"report", capture.string(), "--out", out.string()};
  if (!spec.empty()) args.insert(args.end(), {"--spec", spec});
  const int code = test::wait_exit(test::spawn(args, scratch(name + ".log")));
  EXPECT_EQ(code, spec.empty() ? 0 : 1) << name;
  std::ifstream in(out / "summary.json");
  return json::parse(in);
}

}  // namespace

// GIVEN boards whose firmware runs blue, kf-dynamic or constant-gain kf-dynamic, and says so
// WHEN reported THEN the reference reruns that method in float32 and matches every output
// exactly.
TEST(Onboard, EachAnnouncedMethodIsRerunAndMatchesToTheBit) {
  const std::pair<core::FuserOptions, const char*> firmwares[] = {
      {{core::Method::kBlue, false}, "blue, float32 as the board"},
      {{core::Method::kKfDynamic, false}, "kf-dynamic, float32 as the board"},
      {{core::Method::kKfDynamic, true}, "kf-dynamic steady, float32 as the board"}};
  for (const auto& [fusion, label] : firmwares) {
    emulator::EmulatorOptions board = test::preset_board("l3g4200d-array", 30);
    board.onboard = fusion;
    const json s = report_of(board, std::string(core::method_name(fusion.method)) + (fusion.steady_state ? "_steady" : ""));
    EXPECT_EQ(s["onboard_vs_reference"]["reference"], label);
    EXPECT_EQ(s["onboard_vs_reference"]["samples"].get<int>(), 90);  // 30 frames x 3 axes
    EXPECT_EQ(s["onboard_vs_reference"]["max"]["value"].get<double>(), 0.0) << label;
  }
}

// GIVEN a firmware that announces kf-sequential but runs blue (a wrong build, a mis-set flag)
// WHEN checked out against a residual limit THEN the residual is of the size of the difference
// between the two filters, far above float rounding, and the verdict fails on it.
TEST(Onboard, AFirmwareThatDoesNotRunWhatItAnnouncesFails) {
  emulator::EmulatorOptions board = test::preset_board("l3g4200d-array", 30);
  board.onboard = {core::Method::kBlue, false};
  board.announced = core::FuserOptions{core::Method::kKfSequential, false};
  const fs::path spec = scratch("spec.toml");
  std::ofstream(spec) << "name = \"firmware check\"\n[limits.residual_rms_dps]\nmax = 1e-4\n";
  const json s = report_of(board, "lying", spec.string());
  EXPECT_EQ(s["onboard_vs_reference"]["reference"], "kf-sequential, float32 as the board");
  // blue carries the white noise of the array (0.3 deg/s for this preset), kf-sequential
  // filters it: their difference is a large fraction of that.
  EXPECT_GT(s["onboard_vs_reference"]["rms"]["value"].get<double>(), 0.05);
  EXPECT_EQ(s["verdict"]["result"], "FAIL");
  EXPECT_NE(s["verdict"]["reasons"][0].get<std::string>().find("residual_rms_dps"), std::string::npos);
}

// GIVEN a correct firmware behind a link that loses whole frames (seconds 20-21, 50 and 80)
// WHEN reported THEN the outputs after each loss are left out until the reference, which never
// saw the lost samples, agrees with the board again (for this kf-sequential, whose memory spans
// minutes, not within the capture); what is compared matches to float rounding, the time left
// out is stated, and the firmware check passes. A firmware that runs another method behind the
// same link still fails it.
TEST(Onboard, ALossyLinkIsToldApartFromAFirmwareThatComputesOtherwise) {
  const std::set<int> lost = {20, 21, 50, 80};
  const fs::path spec = scratch("lossy_spec.toml");
  std::ofstream(spec) << "name = \"firmware check\"\n[limits.residual_rms_dps]\nmax = 1e-4\n";
  emulator::EmulatorOptions board = test::preset_board("l3g4200d-array", 120);
  const fs::path capture = scratch("lossy"), out = scratch("lossy_report");
  test::write_emulated_capture(capture, board, lost);
  EXPECT_EQ(test::wait_exit(test::spawn({"report", capture.string(), "--out", out.string(), "--spec", spec.string()})), 0);
  std::ifstream in(out / "summary.json");
  const json s = json::parse(in);
  const json& o = s["onboard_vs_reference"];
  EXPECT_EQ(o["link_losses"].get<int>(), 3);
  const double left_out_s = o["time_left_out"]["value"].get<double>();
  EXPECT_GE(left_out_s, 5.0);    // at least the first loss's frames and the output after them
  EXPECT_LE(left_out_s, 100.0);  // from the first loss to the end
  const int outputs = 120 - static_cast<int>(lost.size());
  EXPECT_EQ(o["samples"].get<int>(), 3 * (outputs - static_cast<int>(std::lround(left_out_s - static_cast<double>(lost.size())))));
  EXPECT_LT(o["max"]["value"].get<double>(), 1e-5);
  EXPECT_EQ(s["verdict"]["result"], "PASS");

  board.onboard = {core::Method::kBlue, false};
  board.announced = core::FuserOptions{core::Method::kKfSequential, false};
  const json lying = report_of(board, "lossy_lying", spec.string(), lost);
  EXPECT_GT(lying["onboard_vs_reference"]["rms"]["value"].get<double>(), 0.05);
  EXPECT_EQ(lying["verdict"]["result"], "FAIL");
}

// GIVEN a two-sided board (four chips on the underside, per-axis noise) whose firmware fuses in
// its board frame and announces its per-axis model and mounting in housekeeping version 2 WHEN
// reported THEN the reference turns the chips as announced, reruns the board's kf-sequential to
// the bit, and finds no chip that moves otherwise than the model says.
TEST(Onboard, ATwoSidedBoardAnnouncesItsMountingAndIsRerunToTheBit) {
  emulator::EmulatorOptions board = test::preset_board("two-sided-array", 60);
  board.spec.rate_hz = 50.0;  // whole samples per 1 s frame
  board.lsb_dps = 0.061;
  const json s = report_of(board, "two_sided");
  EXPECT_EQ(s["onboard_vs_reference"]["samples"].get<int>(), 180);  // 60 frames x 3 axes
  EXPECT_EQ(s["onboard_vs_reference"]["max"]["value"].get<double>(), 0.0);
  EXPECT_EQ(s["model"]["mounting"], json({"+x+y+z", "+x+y+z", "+x+y+z", "+x+y+z", "-y-x-z", "-y-x-z", "-y-x-z", "-y-x-z"}));
  EXPECT_NE(s["model"]["axes"]["x"]["sigma_dps"], s["model"]["axes"]["y"]["sigma_dps"]);
  for (const auto& c : s["mounting_checks"]) EXPECT_FALSE(c["disagrees"].get<bool>()) << c.dump();
}

// GIVEN the two-sided board and a calibrated model of it (each mounting a general matrix, the
// inverse of the chip's true transfer matrix, as calibrate writes it) WHEN its capture is
// reported with that model THEN every method fuses in the calibrated frame, while the on-board
// rerun keeps the frame and model the board announces and still matches to the bit.
TEST(Onboard, ACalibratedModelDoesNotBreakTheToTheBitRerun) {
  emulator::EmulatorOptions board = test::preset_board("two-sided-array", 60);
  board.spec.rate_hz = 50.0;
  board.lsb_dps = 0.061;
  const fs::path capture = scratch("calibrated"), out = scratch("calibrated_report"), model = scratch("calibrated_model.json");
  test::write_emulated_capture(capture, board);
  core::ArraySimulator sim(board.spec);
  core::BoardModel calibrated = sim.true_model();
  calibrated.mounting.clear();
  for (int i = 0; i < sim.gyro_count(); ++i) calibrated.mounting.push_back(sim.transfer_matrix(i).partialPivLu().solve(Eigen::Matrix3d::Identity()));
  formats::write_model(model, calibrated, "calibrated");
  const int code = test::wait_exit(test::spawn({"report", capture.string(), "--model", model.string(), "--out", out.string()}, scratch("calibrated.log")));
  ASSERT_EQ(code, 0);
  const json s = json::parse(std::ifstream(out / "summary.json"));
  EXPECT_EQ(s["model"]["mounting"][0], "matrix");
  EXPECT_EQ(s["onboard_vs_reference"]["samples"].get<int>(), 180);
  EXPECT_EQ(s["onboard_vs_reference"]["max"]["value"].get<double>(), 0.0);
}

// GIVEN a board through a temperature ramp whose firmware subtracts the chips' thermal model
// before its float32 kf-sequential and announces it (housekeeping v3) WHEN reported THEN every
// method fuses the compensated readings, and the on-board rerun, compensated the same way,
// matches to the bit. A firmware that does not compensate is rerun without it, and matches too:
// the report's own thermal fit never enters the on-board check.
TEST(Onboard, AThermallyCompensatingFirmwareIsRerunToTheBit) {
  for (const bool compensating : {true, false}) {
    emulator::EmulatorOptions board = test::preset_board("l3g4200d-array", 120);
    board.spec.thermal = formats::parse_thermal_profile("ramp:10:40:15");
    board.onboard_thermal = compensating;
    const json s = report_of(board, compensating ? "thermal_firmware" : "plain_firmware");
    EXPECT_EQ(s["onboard_vs_reference"]["samples"].get<int>(), 360);  // 120 frames x 3 axes
    EXPECT_EQ(s["onboard_vs_reference"]["max"]["value"].get<double>(), 0.0) << compensating;
    const std::string source = s["thermal"]["compensation"].get<std::string>();
    EXPECT_NE(source.find(compensating ? "board housekeeping" : "the thermal fit to this capture"), std::string::npos) << source;
  }
}

// GIVEN an emulated board told its serial and firmware, whose part comes from its preset, and
// that announces itself 3 s late WHEN its bytes are decoded THEN housekeeping carries that
// identity, its first packet comes before the fourth science frame (uptime 3 s) and the next
// ones every 10 s after; a text longer than housekeeping's 16-byte field is refused.
TEST(Emulator, AnnouncesTheIdentityItIsGivenAndCanAnnounceItselfLate) {
  emulator::EmulatorOptions board = test::preset_board("mpu3300-array", 25);
  ASSERT_EQ(board.spec.gyro_part, "MPU-3300");
  board.serial = "GF-BENCH-0002";
  board.firmware = "fw 2.4.1";
  board.gyro_part = board.spec.gyro_part;
  board.housekeeping_delay_s = 3;
  std::vector<std::uint32_t> uptimes;
  std::vector<std::size_t> science_before;  // science frames decoded before each housekeeping packet
  std::size_t science = 0;
  link::Decoder decoder({[&](const link::ScienceFrame&, std::uint64_t) { ++science; },
                         [&](const link::Housekeeping& h, std::uint64_t) {
                           EXPECT_EQ(h.serial, "GF-BENCH-0002");
                           EXPECT_EQ(h.firmware, "fw 2.4.1");
                           EXPECT_EQ(h.gyro_part, "MPU-3300");
                           uptimes.push_back(h.uptime_s);
                           science_before.push_back(science);
                         },
                         {}});
  emulator::BoardEmulator emu(board);
  std::vector<std::uint8_t> second;
  while (emu.next_second(second)) {
    decoder.push(second);
    second.clear();
  }
  decoder.finish();
  EXPECT_EQ(uptimes, (std::vector<std::uint32_t>{3, 13, 23}));
  EXPECT_EQ(science_before, (std::vector<std::size_t>{3, 13, 23}));
  board.serial = "GF-BENCH-0002-EXTRA";
  EXPECT_THROW(emulator::BoardEmulator{board}, Error);
}
