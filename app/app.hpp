#pragma once
// Internal interfaces of the gyrofuse command line.
#include <CLI/CLI.hpp>
#include <filesystem>
#include <functional>
#include <string>
#include <vector>

#include <atomic>
#include <optional>

#include "gyrofuse/base/error.hpp"
#include "gyrofuse/emulator/emulator.hpp"
#include "gyrofuse/formats/csv.hpp"
#include "gyrofuse/link/archive.hpp"
#include "gyrofuse/link/capture.hpp"
#include "gyrofuse/reports/workflows.hpp"

namespace gyrofuse::app {

/// Documented exit codes (README, "Exit codes").
enum ExitCode : int {
  kOk = 0,
  kVerdictFail = 1,
  kUsage = 2,
  kBadInput = 3,
  kLinkError = 4,
  kEnvironment = 5,
  kInternal = 70,  ///< EX_SOFTWARE of sysexits.h
};

/// The exit code of an error of this kind (README.md, "Exit codes").
[[nodiscard]] constexpr int exit_code(ErrorKind kind) {
  switch (kind) {
    case ErrorKind::kBadInput: return kBadInput;
    case ErrorKind::kLink: return kLinkError;
    case ErrorKind::kEnvironment: return kEnvironment;
  }
  return kInternal;
}

/// A subcommand's body; it returns the exit code. Errors are thrown and mapped in main().
using Runner = std::function<int()>;

void add_core_commands(CLI::App& app, Runner& run);
void add_calibrate_command(CLI::App& app, Runner& run);
void add_report_commands(CLI::App& app, Runner& run);
void add_checkout_command(CLI::App& app, Runner& run);
void add_link_commands(CLI::App& app, Runner& run);
void add_nightly_command(CLI::App& app, Runner& run);
/// Hidden: man-page and bash-completion, generated from the definitions of the others; added last.
void add_docs_commands(CLI::App& app, Runner& run);

/// --delimiter for the commands that read a generic CSV.
void add_csv_options(CLI::App& command, formats::CsvReadOptions& options);

/// "90", "90s", "15m", "2h" -> seconds; throws CLI::ValidationError naming the option.
[[nodiscard]] double parse_duration_s(const std::string& text, const std::string& option);

/// --volume: "1h" or "30m" (receive time), "512MiB", "2GiB" or "64KiB" (bytes), or "none".
[[nodiscard]] link::VolumeLimit parse_volume_limit(const std::string& text);

/// assets/ directory: $GYROFUSE_ASSETS, else share/gyrofuse beside an installed executable
/// (bin/../share/gyrofuse), else the source tree's assets/.
[[nodiscard]] std::filesystem::path assets_dir();

/// Resolves a preset name (l3g4200d-array) or a path to a simulation spec.
[[nodiscard]] std::filesystem::path resolve_preset(const std::string& name_or_path);

inline constexpr const char* kVersion = GYROFUSE_VERSION;

/// Options of gyrofuse emulate that do not describe the simulation.
struct EmulateSettings {
  std::string preset = "l3g4200d-array", duration, port, link, record;
  std::optional<std::uint64_t> seed;
  double speed = 1.0;
  int baud = 921600;
  bool pty = false;
  std::string onboard_method = "kf-sequential";  ///< the firmware's fusion
  bool onboard_steady = false;
  std::string thermal;           ///< thermal profile (docs/thermal.md); empty: the preset's
  bool onboard_thermal = false;  ///< the firmware compensates temperature
  emulator::Faults faults;
  std::vector<std::string> pauses, disconnects;
  std::string board_serial, firmware, gyro_part;  ///< empty: the emulator's, and the preset's part
  int housekeeping_delay_s = 0;
};
/// --port, --usb and --baud, shared by capture and checkout.
struct LinkOptions {
  std::string port, usb;
  int baud = 921600;
};
void add_link_options(CLI::App& command, LinkOptions& options);
/// Exactly one of --port and --usb, and a well-formed VID:PID[:SERIAL].
void check_link_options(const LinkOptions& options);
/// The serial or libusb source the options name.
[[nodiscard]] std::shared_ptr<link::LinkSource> link_source(const LinkOptions& options);

/// Capture options with a live status line on stderr that stop on SIGINT/SIGTERM.
[[nodiscard]] link::CaptureOptions capture_options_cli();
/// "captured ... bytes, ... frames -> DIR" after a capture; kLinkError, with the cause, when
/// bytes were not stored (--keep-going through a full disk), else kOk.
int print_capture_summary(const link::CaptureResult& result, const std::filesystem::path& out_dir);

/// --live DIR and --live-interval S of capture and checkout; nullopt without a directory.
[[nodiscard]] std::optional<reports::LiveOptions> live_options(const std::string& dir, double interval_s);
void add_live_options(CLI::App& command, std::string& dir, double& interval_s, const std::string& dir_help);

/// Stage progress with the time since the report began: one rewritten line on a terminal; in a
/// pipe (a log, CI) one line as each stage first starts, so that a report stays a few lines.
[[nodiscard]] reports::ProgressFn stage_printer();
void end_progress_line();
/// "verdict: PASS|FAIL" and every check, on stdout.
void print_verdict(const reports::Verdict& verdict);
/// Exit code of a report with or without a verdict.
[[nodiscard]] int verdict_code(const reports::ReportResult& result);
/// --junit FILE: the report's cases as one suite.
void write_junit_if_asked(const std::string& path, const reports::ReportResult& result, const std::string& suite);
void add_junit_option(CLI::App& command, std::string& path);

/// The --method choices: every core::Method by name.
[[nodiscard]] std::vector<std::string> method_choices();

}  // namespace gyrofuse::app
