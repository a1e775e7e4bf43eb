// emulate, capture, decode: options, then one call each into serialio/ (and reports/ for --live).
#include <fmt/format.h>
#include <unistd.h>

#include <atomic>
#include <csignal>
#include <cstdio>

#include "app.hpp"
#include "gyrofuse/base/atomic_file.hpp"
#include "gyrofuse/link/capture.hpp"
#include "gyrofuse/link/protocol.hpp"
#include "gyrofuse/link/xtce.hpp"
#include "gyrofuse/pipeline/decode_export.hpp"
#include "gyrofuse/emulator/emulator.hpp"
#include "gyrofuse/base/error.hpp"
#include "gyrofuse/formats/model_json.hpp"
#include "gyrofuse/emulator/playback.hpp"

namespace gyrofuse::app {

namespace {

std::atomic<bool> g_stop{false};
extern "C" void on_signal(int) { g_stop.store(true); }

/// "T:D" -> (T, D) in seconds, for --pause-at and --disconnect-at.
std::pair<double, double> parse_at(const std::string& text, const std::string& option) {
  const size_t colon = text.find(':');
  if (colon == std::string::npos) throw CLI::ValidationError(option, fmt::format("'{}' must be T:D (seconds)", text));
  return {parse_duration_s(text.substr(0, colon), option), parse_duration_s(text.substr(colon + 1), option)};
}

emulator::EmulatorOptions emulator_options(const EmulateSettings& s) {
  emulator::EmulatorOptions eo;
  eo.spec = formats::read_simulation_spec(resolve_preset(s.preset));
  if (!s.duration.empty()) eo.spec.duration_s = parse_duration_s(s.duration, "--duration");
  if (s.seed) eo.spec.seed = *s.seed;
  if (!s.thermal.empty()) eo.spec.thermal = formats::parse_thermal_profile(s.thermal);
  if (s.onboard_thermal && !eo.spec.thermal.enabled())
    throw CLI::ValidationError("--onboard-thermal", "needs a thermal profile (--thermal, or the preset's)");
  eo.onboard_thermal = s.onboard_thermal;
  if (eo.spec.lsb_dps > 0.0) eo.lsb_dps = eo.spec.lsb_dps;
  eo.onboard = {*core::parse_method(s.onboard_method), s.onboard_steady};
  eo.faults = s.faults;
  if (!s.board_serial.empty()) eo.serial = s.board_serial;
  if (!s.firmware.empty()) eo.firmware = s.firmware;
  if (!s.gyro_part.empty()) eo.gyro_part = s.gyro_part;
  else if (!eo.spec.gyro_part.empty()) eo.gyro_part = eo.spec.gyro_part;
  eo.housekeeping_delay_s = s.housekeeping_delay_s;
  return eo;
}

emulator::PlaybackOptions playback_options(const EmulateSettings& s) {
  emulator::PlaybackOptions po;
  po.pty = s.pty;
  po.port = s.port;
  po.baud = s.baud;
  po.link = s.link;
  po.record = s.record;
  po.speed = s.speed;
  for (const auto& p : s.pauses) po.pauses_s.push_back(parse_at(p, "--pause-at"));
  for (const auto& d : s.disconnects) po.disconnects_s.push_back(parse_at(d, "--disconnect-at"));
  return po;
}

}  // namespace

void add_link_options(CLI::App& c, LinkOptions& o) {
  auto* port = c.add_option("--port", o.port, "Path, /dev/serial/by-id/..., or usb:VID:PID[:SERIAL] of a USB-serial adapter");
  auto* usb = c.add_option("--usb", o.usb, "VID:PID[:SERIAL] of a vendor-class bulk device (libusb)");
  port->excludes(usb);
  c.add_option("--baud", o.baud, "Baud rate, up to 4000000")->check(CLI::Range(50, 4000000))->capture_default_str();
}

void check_link_options(const LinkOptions& o) {
  if (o.port.empty() && o.usb.empty()) throw CLI::RequiredError("--port or --usb");
  std::string error;
  if (!o.usb.empty() && !link::parse_usb_id(o.usb, error)) throw CLI::ValidationError("--usb", error);
}

std::shared_ptr<link::LinkSource> link_source(const LinkOptions& o) {
  if (o.usb.empty()) return link::serial_source(link::PortSpec{o.port}, {o.baud});
  std::string error;
  return link::usb_source(*link::parse_usb_id(o.usb, error));
}

link::CaptureOptions capture_options_cli() {
  link::CaptureOptions o;
  o.stop = &g_stop;
  const bool tty = ::isatty(STDERR_FILENO) == 1;
  o.status = [tty](const link::CaptureStatus& s) {
    const std::string line =
        fmt::format("[capture] {:.0f} s | {} | frames {} | samples {} | CRC fail {} | gaps {} | unplugs {} | {:.0f} B/s{}",
                    s.elapsed_s, s.state, s.stats.frames_good, s.samples, s.stats.frames_rejected_crc, s.stats.sequence_gaps,
                    s.unplugs, s.bytes_per_s,
                    s.counters ? fmt::format(" | overruns {}", s.counters->overrun + s.counters->buffer_overrun) : "");
    if (tty) std::fprintf(stderr, "\r\033[K%s", line.c_str());
    else std::fprintf(stderr, "%s\n", line.c_str());
  };
  std::signal(SIGINT, on_signal);
  std::signal(SIGTERM, on_signal);
  // A file-size limit (RLIMIT_FSIZE) then fails the write with EFBIG, which the capture
  // handles, instead of killing the process.
  std::signal(SIGXFSZ, SIG_IGN);
  return o;
}

int print_capture_summary(const link::CaptureResult& r, const std::filesystem::path& out_dir) {
  if (::isatty(STDERR_FILENO) == 1) std::fprintf(stderr, "\n");
  fmt::print("captured {} bytes, {} good frames, {} CRC failures, {} gaps, {} unplugs -> {}\n", r.stats.bytes_total,
             r.stats.frames_good, r.stats.frames_rejected_crc, r.stats.sequence_gaps, r.unplugs, out_dir.string());
  if (r.bytes_not_stored == 0) return kOk;
  std::fprintf(stderr, "gyrofuse: error: %s; %llu bytes received were not stored (logged as gap events where writing resumed)\n",
               r.write_error.c_str(), static_cast<unsigned long long>(r.bytes_not_stored));
  return kLinkError;
}

namespace {

void add_emulate_command(CLI::App& app, Runner& run) {
  auto s = std::make_shared<EmulateSettings>();
  CLI::App* c = app.add_subcommand("emulate", "Play simulated protocol-v1 frames to a serial port or a new pseudo-terminal");
  c->add_option("--preset", s->preset, "Simulation preset or spec file")->capture_default_str();
  c->add_option("--duration", s->duration, "Simulated duration: seconds, or a number with s, m or h");
  c->add_option("--seed", s->seed, "Random seed");
  c->add_option("--speed", s->speed, "Playback speed: 1 real time, 10 ten times faster, 0 as fast as possible")
      ->check(CLI::Range(0.0, 1e6))
      ->capture_default_str();
  auto* port = c->add_option("--port", s->port, "Serial port to write to");
  auto* pty = c->add_flag("--pty", s->pty, "Create a pseudo-terminal and print its path");
  port->excludes(pty);
  c->add_option("--baud", s->baud, "Baud rate for --port")->capture_default_str();
  c->add_option("--link", s->link, "With --pty: keep this symlink pointing at the current pty (like /dev/serial/by-id)");
  c->add_option("--record", s->record, "Also write the clean byte stream, before faults, to this file");
  c->add_option("--onboard-method", s->onboard_method, "The firmware's fusion, run in float32 and announced in housekeeping")
      ->check(CLI::IsMember(method_choices()))
      ->capture_default_str();
  c->add_flag("--onboard-steady-state", s->onboard_steady, "The firmware runs constant gains (kf-sequential, kf-dynamic)");
  c->add_option("--thermal", s->thermal,
                "Board temperature: soak:T, ramp:FROM:TO:RATE (degC, degC/min), cycle:LO:HI:RATE:N or a t_s,temp_c CSV (docs/thermal.md)");
  c->add_flag("--onboard-thermal", s->onboard_thermal,
              "The firmware subtracts the chips' thermal model before fusing and announces it (housekeeping v3)");
  c->add_option("--bit-flip-rate", s->faults.bit_flip_rate, "Probability per byte of a flipped bit")->check(CLI::Range(0.0, 1.0));
  c->add_option("--drop-rate", s->faults.drop_rate, "Probability per byte of dropping it")->check(CLI::Range(0.0, 1.0));
  c->add_option("--insert-rate", s->faults.insert_rate, "Probability per byte of inserting a random byte")->check(CLI::Range(0.0, 1.0));
  c->add_option("--fault-seed", s->faults.seed, "Seed of the fault injection");
  c->add_option("--pause-at", s->pauses, "T:D: stop sending for D s after simulated second T");
  c->add_option("--disconnect-at", s->disconnects, "T:D (with --pty): close the pty at second T, open a new one D s later");
  const CLI::Validator text16(
      [](std::string& v) {
        return v.size() > link::kHousekeepingTextBytes ? fmt::format("at most {} bytes (housekeeping's field)", link::kHousekeepingTextBytes) : std::string();
      },
      "TEXT<=16");
  c->add_option("--board-serial", s->board_serial, "Serial number the board announces in housekeeping (default GF-EMU-0001)")->check(text16);
  c->add_option("--firmware", s->firmware, "Firmware version the board announces")->check(text16);
  c->add_option("--gyro-part", s->gyro_part, "Gyro part the board announces (default: the preset's gyro_part)")->check(text16);
  c->add_option("--housekeeping-delay", s->housekeeping_delay_s, "Whole seconds before the first housekeeping packet (a board that announces itself late)")
      ->check(CLI::Range(0, 86400));
  c->callback([s, &run] {
    if (!s->pty && s->port.empty()) throw CLI::RequiredError("--port or --pty");
    run = [s] {
      std::signal(SIGINT, on_signal);
      std::signal(SIGTERM, on_signal);
      const emulator::PlaybackResult r = emulator::play_board(playback_options(*s), emulator_options(*s), [](const std::string& path) {
        fmt::print("pty: {}\n", path);
        std::fflush(stdout);
      }, g_stop);
      if (r.bytes_dropped > 0)
        std::fprintf(stderr, "gyrofuse: emulate: %llu of %llu bytes dropped: nobody read the pty in time\n",
                     static_cast<unsigned long long>(r.bytes_dropped), static_cast<unsigned long long>(r.bytes_sent + r.bytes_dropped));
      return kOk;
    };
  });
}

void add_capture_command(CLI::App& app, Runner& run) {
  struct Opts : LinkOptions {
    std::string out, duration, live, volume = "1h";
    double live_interval_s = 10.0;
    bool keep_going = false, compress = false;
  };
  auto o = std::make_shared<Opts>();
  CLI::App* c = app.add_subcommand("capture", "Record a board over serial into a crash-safe raw archive");
  add_link_options(*c, *o);
  c->add_option("--out", o->out, "Capture directory")->required();
  c->add_option("--volume", o->volume,
                "Start the archive's next volume (raw.0001.gfa, ...) after this much receive time (1h, 30m) or size (512MiB), "
                "or 'none'")
      ->capture_default_str();
  c->add_flag("--compress", o->compress, "Compress each closed volume after raw.gfa with zstd (raw.0001.gfa.zst); readers take it as it is");
  c->add_option("--duration", o->duration, "Stop after this long, waiting through unplugs: seconds, or with s, m or h");
  add_live_options(*c, o->live, o->live_interval_s, "Keep a live page of the capture in DIR/index.html");
  c->add_flag("--keep-going", o->keep_going, "When the disk refuses a write (full), keep reading and retry every second instead of stopping");
  c->callback([o, &run] {
    check_link_options(*o);
    run = [o] {
      link::CaptureOptions co = capture_options_cli();
      co.source = link_source(*o);
      co.out_dir = o->out;
      co.duration_s = o->duration.empty() ? 0.0 : parse_duration_s(o->duration, "--duration");
      co.tool_version = kVersion;
      co.keep_going = o->keep_going;
      co.volume = parse_volume_limit(o->volume);
      co.volume.compress = o->compress;
      return print_capture_summary(reports::capture_with_live(co, live_options(o->live, o->live_interval_s)), co.out_dir);
    };
  });
}

void add_decode_command(CLI::App& app, Runner& run) {
  struct Opts {
    std::string capture, csv, json;
  };
  auto o = std::make_shared<Opts>();
  CLI::App* c = app.add_subcommand("decode", "Decode a capture's raw archive to the generic CSV and link statistics");
  c->add_option("CAPTURE", o->capture, "Capture directory")->required();
  c->add_option("--csv", o->csv, "Samples in deg/s, board time, on-board fused columns");
  c->add_option("--json", o->json, "Link statistics");
  c->callback([o, &run] {
    run = [o] {
      const pipeline::DecodeExport e = pipeline::export_capture(o->capture, o->csv, o->json);
      const link::LinkStats& s = e.decoded.stats;
      if (e.decoded.archive.truncated) std::fprintf(stderr, "gyrofuse: note: %s\n", e.decoded.archive.note.c_str());
      fmt::print("decoded {} samples from {} good frames ({} bytes; {} skipped, {} rejected, {} truncated)\n", e.samples,
                 s.frames_good, s.bytes_total, s.bytes_skipped, s.bytes_rejected, s.bytes_truncated);
      return kOk;
    };
  });
}

void add_compress_command(CLI::App& app, Runner& run) {
  auto dir = std::make_shared<std::string>();
  CLI::App* c = app.add_subcommand("compress", "Compress a capture's closed archive volumes with zstd, also while the capture runs");
  c->add_option("CAPTURE", *dir, "Capture directory")->required();
  c->callback([dir, &run] {
    run = [dir] {
      if (!link::is_capture_dir(*dir)) throw Error(ErrorKind::kBadInput, fmt::format("{}: not a capture directory (no {})", *dir, link::kArchiveName));
      const auto first = std::filesystem::path(*dir) / link::kArchiveName;
      const auto done = link::compress_closed_volumes(first);
      for (const auto& v : done) fmt::print("compressed {}\n", v.string());
      fmt::print("{} volume(s) compressed; raw.gfa{} stays as it is\n", done.size(),
                 link::archive_is_being_written(first) ? " and the volume being written" : "");
      return kOk;
    };
  });
}

void add_xtce_command(CLI::App& app, Runner& run) {
  auto out = std::make_shared<std::string>();
  CLI::App* c = app.add_subcommand("xtce", "Write the board protocol's packets as XTCE (CCSDS 660.0-B-2) for Yamcs");
  c->add_option("--out", *out, "XTCE document to write, e.g. gyrofuse.xtce.xml")->required();
  c->callback([out, &run] {
    run = [out] {
      write_file_atomically(*out, link::xtce_document(kVersion));
      fmt::print("wrote {}: the science (APID 0x100) and housekeeping (APID 0x101) packets\n", *out);
      return kOk;
    };
  });
}

}  // namespace

void add_link_commands(CLI::App& app, Runner& run) {
  add_emulate_command(app, run);
  add_capture_command(app, run);
  add_decode_command(app, run);
  add_compress_command(app, run);
  add_xtce_command(app, run);
}

}  // namespace gyrofuse::app
