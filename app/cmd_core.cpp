// simulate, fuse, allan, identify: options, then one call each into serialio/ or reports/.
#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <tuple>

#include "app.hpp"
#include "gyrofuse/core/allan.hpp"
#include "gyrofuse/core/fusion.hpp"
#include "gyrofuse/core/simulator.hpp"
#include "gyrofuse/reports/allan_report.hpp"
#include "gyrofuse/base/error.hpp"
#include "gyrofuse/pipeline/disk_tape.hpp"
#include "gyrofuse/pipeline/fuse_file.hpp"
#include "gyrofuse/pipeline/inputs.hpp"
#include "gyrofuse/formats/kalibr.hpp"
#include "gyrofuse/formats/model_json.hpp"

namespace gyrofuse::app {

namespace {

struct SimulateOptions {
  std::string preset = "l3g4200d-array", out, truth, model_out, calibration_out, duration, motion, turntable, axes, thermal;
  std::optional<std::uint64_t> seed;
  std::optional<double> rate_hz, amplitude_dps, frequency_hz, end_frequency_hz, latitude_deg;
};

core::MotionKind motion_kind(const std::string& s) {
  if (s.starts_with("positions")) return core::MotionKind::kPositions;
  if (s.starts_with("turns")) return core::MotionKind::kTurns;
  if (s == "static") return core::MotionKind::kStatic;
  if (s == "steps") return core::MotionKind::kSteps;
  if (s == "sine") return core::MotionKind::kSine;
  if (s == "chirp") return core::MotionKind::kChirp;
  return core::MotionKind::kTable;
}

/// "positions:POSES:DWELL[:TURN]", durations as --duration takes them (turn 2 s by default).
void parse_positions(const std::string& text, core::MotionSegment& seg) {
  std::vector<std::string> part;
  for (size_t at = 0; at <= text.size();) {
    const size_t colon = std::min(text.find(':', at), text.size());
    part.push_back(text.substr(at, colon - at));
    at = colon + 1;
  }
  if (part.size() < 3 || part.size() > 4)
    throw CLI::ValidationError("--motion", "positions takes positions:POSES:DWELL[:TURN], e.g. positions:20:23s");
  std::size_t used = 0;
  int poses = 0;
  try {
    poses = std::stoi(part[1], &used);
  } catch (const std::exception&) {
    used = 0;
  }
  if (used == 0 || used != part[1].size() || poses < 1 || poses > 100000)
    throw CLI::ValidationError("--motion", "positions: POSES must be a whole number in 1..100000, got '" + part[1] + "'");
  seg.poses = poses;
  seg.dwell_s = parse_duration_s(part[2], "--motion positions DWELL");
  if (part.size() == 4) seg.turn_s = parse_duration_s(part[3], "--motion positions TURN");
}

/// "turns:ANGLE[:COUNT]": COUNT hand turns (24 by default) of exactly ANGLE degrees between rests
/// of 15 s (long enough for identify's 10 s rests), 2 s each, about the axes in turn, each one way
/// and then back.
void parse_turns(const std::string& text, core::MotionSegment& seg) {
  const std::size_t colon = text.find(':', 6);
  const std::string angle = text.size() > 6 ? text.substr(6, colon == std::string::npos ? std::string::npos : colon - 6) : "";
  const std::string count = colon == std::string::npos ? "24" : text.substr(colon + 1);
  std::size_t used_angle = 0, used_count = 0;
  double deg = 0.0;
  int turns = 0;
  try {
    deg = std::stod(angle, &used_angle);
    turns = std::stoi(count, &used_count);
  } catch (const std::exception&) {
    used_angle = 0;
  }
  if (text.size() < 7 || text[5] != ':' || used_angle != angle.size() || used_count != count.size() || !(std::abs(deg) > 0.0 && std::abs(deg) <= 360.0) ||
      turns < 1 || turns > 10000)
    throw CLI::ValidationError("--motion", "turns takes turns:ANGLE[:COUNT], ANGLE in (0, 360] deg and COUNT 1..10000, e.g. turns:90:24");
  seg.turn_deg = deg;
  seg.poses = turns + 1;
  seg.dwell_s = 15.0;
  seg.turn_s = 2.0;
}

/// --motion and its parameters as the one segment of the simulation.
core::MotionSegment motion_segment(const SimulateOptions& o, double duration_s) {
  core::MotionSegment seg;
  seg.kind = motion_kind(o.motion);
  seg.amplitude_dps = o.amplitude_dps.value_or(10.0);
  seg.frequency_hz = o.frequency_hz.value_or(0.5);
  seg.end_frequency_hz = o.end_frequency_hz.value_or(5.0);
  seg.duration_s = seg.kind == core::MotionKind::kChirp ? duration_s : 0.0;
  seg.axes_mask = 0;
  const std::string axes = !o.axes.empty() ? o.axes : core::is_posed(seg.kind) ? "xyz" : "x";
  for (char a : axes) seg.axes_mask |= a == 'x' ? 1u : a == 'y' ? 2u : a == 'z' ? 4u : 8u;
  if (seg.axes_mask == 0 || seg.axes_mask > 7) throw CLI::ValidationError("--axes", "use the letters x, y, z");
  if (seg.kind == core::MotionKind::kPositions) parse_positions(o.motion, seg);
  if (seg.kind == core::MotionKind::kTurns) parse_turns(o.motion, seg);
  if (seg.kind == core::MotionKind::kTable) {
    if (o.turntable.empty()) throw CLI::ValidationError("--turntable", "--motion table needs --turntable");
    formats::read_turntable_csv(o.turntable, seg);
  }
  return seg;
}

/// "rate-steps[:AXES]": the rate-table programme about each axis in turn (all three by default).
std::vector<core::MotionSegment> rate_steps(const std::string& motion) {
  const std::string axes = motion.size() > 11 ? motion.substr(11) : "xyz";
  unsigned mask = 0;
  for (char a : axes) mask |= a == 'x' ? 1u : a == 'y' ? 2u : a == 'z' ? 4u : 8u;
  if (mask == 0 || mask > 7 || (motion.size() > 10 && motion[10] != ':'))
    throw CLI::ValidationError("--motion", "rate-steps takes rate-steps[:AXES], AXES letters of xyz, e.g. rate-steps:xy");
  return core::rate_step_programme(mask);
}

core::SimulationSpec simulation_spec(const SimulateOptions& o) {
  core::SimulationSpec spec = formats::read_simulation_spec(resolve_preset(o.preset));
  if (!o.duration.empty()) spec.duration_s = parse_duration_s(o.duration, "--duration");
  if (o.seed) spec.seed = *o.seed;
  if (o.rate_hz) spec.rate_hz = *o.rate_hz;
  if (o.latitude_deg) {
    spec.earth_rate = true;
    spec.latitude_deg = *o.latitude_deg;
  }
  if (o.motion.starts_with("rate-steps")) {
    spec.motion = rate_steps(o.motion);
    if (o.duration.empty()) spec.duration_s = core::programme_duration(spec.motion);
  } else if (!o.motion.empty()) {
    spec.motion = {motion_segment(o, spec.duration_s)};
  }
  if (!o.thermal.empty()) spec.thermal = formats::parse_thermal_profile(o.thermal);
  // A positions programme lasts as long as its poses unless --duration says otherwise.
  if (!o.motion.empty() && core::is_posed(spec.motion.front().kind) && o.duration.empty())
    spec.duration_s = core::segment_duration(spec.motion.front());
  return spec;
}

void add_simulate_command(CLI::App& app, Runner& run) {
  auto o = std::make_shared<SimulateOptions>();
  CLI::App* c = app.add_subcommand("simulate", "Simulate an N-gyro, 3-axis array (docs/simulator.md)");
  c->add_option("--preset", o->preset, "Preset name in assets/presets or a spec JSON file")->capture_default_str();
  c->add_option("--out", o->out, "Generic CSV of the raw samples, dps")->required();
  c->add_option("--truth", o->truth, "Truth CSV: t_s,rate_dps_x,rate_dps_y,rate_dps_z");
  c->add_option("--model-out", o->model_out, "model.json of the true model");
  c->add_option("--calibration-out", o->calibration_out,
                "JSON of each gyro's true transfer matrix (chip output per board rate), what calibrate estimates");
  c->add_option("--duration", o->duration, "Duration: seconds, or a number with s, m or h");
  c->add_option("--seed", o->seed, "Random seed (reproducible on every platform)");
  c->add_option("--rate-hz", o->rate_hz, "Sample rate in Hz")->check(CLI::PositiveNumber);
  c->add_option("--motion", o->motion,
                "Replace the motion with one profile: static, steps, sine, chirp, table, positions:POSES:DWELL[:TURN] "
                "(rests of DWELL with 90 deg turns of TURN, default 2 s, between, about x, y, z in turn), or rate-steps[:AXES] "
                "(a rate table: plateaus of +-5..300 deg/s with rests, about each axis in turn), or turns:ANGLE[:COUNT] (hand turns "
                "of exactly ANGLE deg, 24 by default, between 15 s rests, about x, y, z in turn, one way and back; docs/calibration.md)")
      ->check([](const std::string& v) {
        const bool known = v == "static" || v == "steps" || v == "sine" || v == "chirp" || v == "table" || v.starts_with("positions:") ||
                           v.starts_with("rate-steps") || v.starts_with("turns:");
        return known ? std::string()
                     : "'" + v + "' is not one of static, steps, sine, chirp, table, positions:POSES:DWELL[:TURN], rate-steps[:AXES], "
                       "turns:ANGLE[:COUNT]";
      });
  c->add_option("--amplitude-dps", o->amplitude_dps, "Motion amplitude in deg/s");
  c->add_option("--frequency-hz", o->frequency_hz, "Sine frequency, or chirp start frequency, in Hz");
  c->add_option("--end-frequency-hz", o->end_frequency_hz, "Chirp end frequency in Hz");
  c->add_option("--turntable", o->turntable, "Turntable profile CSV t_s,rate_dps (with --motion table)");
  c->add_option("--axes", o->axes, "Axes the motion drives, letters of xyz: x by default; positions turns about each in turn, xyz by default");
  c->add_option("--earth-latitude-deg", o->latitude_deg, "Add the Earth rate at this latitude (x north, z down)");
  c->add_option("--thermal", o->thermal,
                "Board temperature: soak:T, ramp:FROM:TO:RATE (degC, degC/min), cycle:LO:HI:RATE:N or a t_s,temp_c CSV; the CSV gains "
                "temp_c_1..N (docs/thermal.md)");
  c->callback([o, &run] {
    run = [o] {
      const core::SimulationSpec spec = simulation_spec(*o);
      const std::size_t samples = pipeline::write_simulation(
          spec, {o->out, o->truth, o->model_out, "simulate: true model of " + o->preset, o->calibration_out});
      fmt::print("simulated {} samples of {} gyros x 3 axes at {} Hz -> {}\n", samples, spec.gyros.size(), spec.rate_hz, o->out);
      return kOk;
    };
  });
}

/// The ground smoothers (whole input, both sides of every sample) or one causal method.
template <typename Opts>
int run_fuse(const Opts& o) {
  const bool ground = o.method == "smoother" || o.method == "smoother-fixed";
  if (ground && (o.steady || o.fit_rate_model || o.arith != "double"))
    throw_bad_input("--method " + o.method + " fits its own rate model in double; "
                        "--steady-state, --fit-rate-model and --arith float32 do not apply");
  if (ground) {
    const auto method = o.method == "smoother" ? core::GroundMethod::kSmoother : core::GroundMethod::kSmootherFixed;
    (void)pipeline::smooth_input(o.input, o.model, method, o.out, o.csv);
    return kOk;
  }
  const core::Arith arith = o.arith == "float32" ? core::Arith::kFloat32 : core::Arith::kDouble;
  const pipeline::FuseFileResult r = pipeline::fuse_input(o.input, o.model, {*core::parse_method(o.method), o.steady}, arith, o.out, o.csv, o.fit_rate_model);
  for (std::size_t a = 0; a < r.rate_fits.size(); ++a)
    fmt::print("axis {}: q_rate fitted = {:.4g} deg^2/s^2 per step (1 sigma x/÷ {:.3f}){}\n", "xyz"[a], r.rate_fits[a].value,
               std::exp(r.rate_fits[a].ln_sigma), r.rate_fits[a].at_bound ? ", at the search bound" : "");
  return kOk;
}

void add_fuse_command(CLI::App& app, Runner& run) {
  struct Opts {
    std::string input, method = "kf-sequential", model, out, arith = "double";
    bool steady = false, fit_rate_model = false;
    formats::CsvReadOptions csv;
  };
  auto o = std::make_shared<Opts>();
  CLI::App* c = app.add_subcommand("fuse", "Fuse the gyros of a CSV with one reference method (docs/fusion.md)");
  c->add_option("INPUT", o->input, "Generic CSV or capture directory")->required();
  c->add_option("--method", o->method, "Fusion method (docs/fusion.md)")->check(CLI::IsMember(method_choices()))->capture_default_str();
  c->add_option("--model", o->model, "model.json (docs/model-json.md)")->required();
  c->add_option("--out", o->out, "Output CSV t_s,rate_dps[_x|_y|_z],sigma_dps[...]")->required();
  c->add_option("--arith", o->arith, "double (reference) or float32 (as the board)")
      ->check(CLI::IsMember({"double", "float32"}))
      ->capture_default_str();
  c->add_flag("--steady-state", o->steady, "Constant gains (kf-sequential, kf-dynamic)");
  c->add_flag("--fit-rate-model", o->fit_rate_model,
              "kf-sequential, kf-batch: fit each axis's q_rate to the input by maximum likelihood first");
  add_csv_options(*c, o->csv);
  c->callback([o, &run] {
    run = [o] { return run_fuse(*o); };
  });
}

void add_allan_command(CLI::App& app, Runner& run) {
  struct Opts {
    reports::AllanRequest rq;
    std::string taus = "octave";
  };
  auto o = std::make_shared<Opts>();
  CLI::App* c = app.add_subcommand("allan", "Overlapping Allan deviation and IEEE 952 noise terms (docs/allan.md)");
  c->add_option("INPUT", o->rq.input, "Generic CSV or capture directory")->required();
  c->add_option("--taus", o->taus, "tau grid: octave, dense (10 per decade) or all")
      ->check(CLI::IsMember({"octave", "dense", "all"}))
      ->capture_default_str();
  c->add_option("--json", o->rq.json_out, "Output JSON")->required();
  c->add_option("--csv", o->rq.csv_out, "Output CSV: channel,tau_s,adev_dps,ci_lo_dps,ci_hi_dps,n_windows,edf");
  c->add_flag("--mdev", o->rq.mdev, "Also the modified Allan deviation (NIST SP 1065 eq. 15)");
  c->add_flag("--hdev", o->rq.hdev, "Also the overlapping Hadamard deviation (NIST SP 1065 eq. 18)");
  add_csv_options(*c, o->rq.csv);
  c->callback([o, &run] {
    run = [o] {
      o->rq.taus = o->taus == "all" ? core::TauGrid::kAll : o->taus == "dense" ? core::TauGrid::kDense : core::TauGrid::kOctave;
      reports::write_allan(o->rq);
      return kOk;
    };
  });
}

/// The samples' output step: one line when every channel has the same, else one per channel.
void print_output_steps(const core::IdentifiedModel& id) {
  std::vector<std::tuple<int, std::size_t, double>> steps;  // axis, gyro, step
  for (int a = 0; a < core::kBoardAxes; ++a) {
    const auto& s = id.sample_noise[static_cast<size_t>(a)].output_step_dps;
    for (std::size_t i = 0; i < s.size(); ++i)
      if (s[i] > 0.0) steps.emplace_back(a, i, s[i]);
  }
  if (steps.empty()) return;
  const double first = std::get<2>(steps.front());
  const std::size_t channels = static_cast<std::size_t>(core::kBoardAxes) * id.model.axis[0].sigma_dps.size();
  const bool shared = steps.size() == channels &&
                      std::all_of(steps.begin(), steps.end(), [first](const auto& t) { return std::abs(std::get<2>(t) - first) <= 1e-9 * first; });
  if (shared) {
    fmt::print("output step: {:.6g} deg/s on every channel; its share of sigma_dps is step/sqrt(12) = {:.4g} deg/s "
               "(model.json noise_at_sample_rate)\n", first, first / std::sqrt(12.0));
    return;
  }
  for (const auto& [a, i, step] : steps)
    fmt::print("output step: axis {} gyro {}: {:.6g} deg/s, its share of sigma_dps step/sqrt(12) = {:.4g} deg/s\n", "xyz"[a], i + 1,
               step, step / std::sqrt(12.0));
}

/// The 1-sigma of the BLUE's 1 s means from the model's lag covariances (docs/fusion.md,
/// "Means of outputs").
double blue_1s_mean_sigma_dps(const core::ArrayModel& m) {
  const Eigen::VectorXd w = core::FuserFactory(m, {core::Method::kBlue, false}).blue_weights();
  return std::sqrt(core::window_mean_variance(m, w, std::max(1L, std::lround(1.0 / m.dt_s))));
}

/// Each gyro whose samples are correlated: the white and AR(1) parts the model now carries, and
/// the per-sample and 1 s-mean levels they state against what the rests show.
void print_coloured_noise(const core::IdentifiedModel& id) {
  for (int a = 0; a < core::kBoardAxes; ++a) {
    const core::SampleNoise& s = id.sample_noise[static_cast<size_t>(a)];
    for (size_t i = 0; i < s.coloured.size(); ++i) {
      const core::ColouredNoise& c = s.coloured[i];
      if (!c.coloured) continue;
      fmt::print("coloured noise: axis {} gyro {}: lag-1 r = {:.3f}; white {:.4g} deg/s + AR(1) {:.4g} deg/s, phi {:.3f} +- {:.3f}{}; "
                 "states 1 sigma {:.4g} deg/s per sample (scatter {:.4g}) and {:.4g} +- {:.2g} deg/s of 1 s means (scatter {:.4g})\n",
                 "xyz"[a], i + 1, s.lag1_correlation[i], c.white_sigma_dps, c.ar_sigma_dps, c.ar_coeff, c.ar_coeff_1sigma,
                 c.at_floor ? " (shorter memory than an AR(1): white part at its floor)" : "", c.sample_sigma_dps,
                 s.sigma_sample_dps[i], c.mean_1s_sigma_dps, c.mean_1s_sigma_1sigma_dps, s.sigma_1s_mean_dps[i]);
    }
  }
}

/// What identify found, for the terminal: the segments it used, what is only bounded, the
/// mounting checks and the N-cornered hat.
void print_identification(const core::IdentifiedModel& id, bool detect_mounting) {
  fmt::print("static segments: {} ({:.1f} s) used; windows never span a segment boundary\n", id.segments.size(), id.static_s);
  fmt::print("BLUE bound, 1 sigma at the sample rate: x {:.4g}, y {:.4g}, z {:.4g} deg/s; of its 1 s means: x {:.4g}, y {:.4g}, "
             "z {:.4g} deg/s\n",
             core::blue_sigma_dps(id.model.axis[0]), core::blue_sigma_dps(id.model.axis[1]), core::blue_sigma_dps(id.model.axis[2]),
             blue_1s_mean_sigma_dps(id.model.axis[0]), blue_1s_mean_sigma_dps(id.model.axis[1]),
             blue_1s_mean_sigma_dps(id.model.axis[2]));
  for (int a = 0; a < core::kBoardAxes; ++a) {
    const auto& bound = id.uncertainty[static_cast<size_t>(a)].q_bias_is_upper_bound;
    if (const auto n = std::count(bound.begin(), bound.end(), true); n > 0)
      fmt::print("note: axis {}: the bias drift (q_bias_dps2) of {} gyro(s) is an upper bound, marked in uncertainty_1sigma: the "
                 "Allan deviation has not flattened within the static segments; longer rests would read it\n", "xyz"[a], n);
  }
  for (const core::MountingCheck& m : id.mounting_checks) {
    if (m.detected == core::Mounting::Identity()) continue;
    fmt::print("{}: gyro {} disagrees with gyro 1: its axes read as {} (correlation {:.2f}, {:.2f}, {:.2f}){}\n",
               detect_mounting && m.determined ? "mounting" : "warning", m.gyro + 1, core::mounting_name(m.detected),
               m.correlation[0], m.correlation[1], m.correlation[2],
               !m.determined           ? "; the motion does not determine every axis, so it is left as it is"
               : detect_mounting       ? "; written into the model's mounting"
                                       : "; rerun with --detect-mounting to write it into the model");
  }
  print_coloured_noise(id);
  print_output_steps(id);
  if (id.hat[0].sigma_dps.empty()) return;
  fmt::print("N-cornered hat (motion included; sees only what the gyros do not share, the common mode needs the static segments):\n");
  for (int a = 0; a < core::kBoardAxes; ++a) {
    const core::HatEstimate& h = id.hat[static_cast<size_t>(a)];
    std::string line;
    for (size_t i = 0; i < h.sigma_dps.size(); ++i)
      line += fmt::format(" {:.4f}+-{:.4f}", h.sigma_dps[i], h.sigma_1sigma_dps[i]);
    fmt::print("  axis {} sigma_dps:{}\n", "xyz"[a], line);
  }
}

/// The thermal fit per gyro and axis, and its warnings.
void print_thermal_fit(const core::ThermalFit& fit) {
  fmt::print("thermal fit on {:.0f} s window averages of the rests (b(T) = c0 + c1 x + c2 x^2 + c3 x^3, x = T - {} degC):\n",
             fit.window_s, fit.model.reference_c);
  for (size_t i = 0; i < fit.gyro.size(); ++i) {
    const core::ThermalGyroFit& g = fit.gyro[i];
    if (!g.fitted) continue;
    for (size_t a = 0; a < static_cast<size_t>(fit.axes); ++a) {
      const core::ThermalChannelFit& c = g.axis[a];
      fmt::print("  gyro {} {}: degree {}, c1 {:.4g}+-{:.2g} dps/degC, sensitivity {:.4g} dps/degC over {:.1f}..{:.1f} degC, "
                 "hysteresis {:.3g}+-{:.2g} dps, residual {:.3g} dps (from {:.3g}), lag {:.0f} s\n",
                 i + 1, "xyz"[a], c.degree, c.coeff[1], c.coeff_1sigma(1), c.sensitivity_dps_per_c, g.min_c, g.max_c, c.hysteresis_dps,
                 c.hysteresis_1sigma_dps, c.residual_rms_dps, c.raw_rms_dps, g.lag_s);
    }
  }
  for (const std::string& w : fit.warnings) fmt::print("warning: {}\n", w);
}

void add_identify_command(CLI::App& app, Runner& run) {
  struct Opts {
    std::string input, out, mounting_model, kalibr, thermal_lag = "auto";
    core::IdentifyOptions identify;
    formats::CsvReadOptions csv;
    bool thermal = false;
    core::ThermalFitOptions thermal_fit;
  };
  auto o = std::make_shared<Opts>();
  o->identify.tapes = pipeline::bounded_tapes<double>(pipeline::kIntegralMemorySteps);
  CLI::App* c = app.add_subcommand("identify", "Identify model.json from the static segments of a capture (docs/allan.md)");
  c->add_option("INPUT", o->input, "Generic CSV, EuRoC imu0.csv or capture directory")->required();
  c->add_option("--out", o->out, "model.json to write")->required();
  c->add_option("--q-rate-dps2", o->identify.q_rate_dps2, "Rate random-walk variance per step for the fusion; a static test cannot observe it")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  c->add_option("--mounting-from", o->mounting_model, "model.json whose gyro mounting to apply to the readings first");
  c->add_flag("--detect-mounting", o->identify.detect_mounting,
              "Write the signed permutation of each gyro whose motion disagrees with gyro 1 into the model's mounting");
  c->add_option("--kalibr", o->kalibr,
                 "Also write Kalibr's imu.yaml of the fused output to this file, and <stem>_gyro<i>.yaml of each gyro beside it");
  c->add_flag("--thermal", o->thermal,
              "Fit each gyro axis's bias against its chip's temperature on the rests first (INPUT needs temp_c_1..N; docs/thermal.md)");
  c->add_option("--thermal-window", o->thermal_fit.window_s, "With --thermal: seconds per window average")
      ->check(CLI::Range(0.01, 86400.0))
      ->capture_default_str();
  c->add_option("--thermal-lag", o->thermal_lag,
                "With --thermal: the sense element's lag behind the reading, in s, or auto (estimated per gyro)")
      ->capture_default_str();
  add_csv_options(*c, o->csv);
  c->callback([o, &run] {
    // 0 ignores the lag, which a duration may not be.
    o->thermal_fit.lag_s = o->thermal_lag == "auto"                         ? -1.0
                           : o->thermal_lag == "0" || o->thermal_lag == "0s" ? 0.0
                                                                            : parse_duration_s(o->thermal_lag, "--thermal-lag");
    run = [o] {
      if (!o->mounting_model.empty()) o->identify.mounting = formats::read_model(o->mounting_model).mounting;
      const core::IdentifiedModel id = pipeline::identify_input(o->input, o->csv, o->identify, o->thermal ? &o->thermal_fit : nullptr);
      formats::write_identified_model(o->out, id, "identify " + o->input);
      fmt::print("identified {} gyros -> {}\n", id.model.gyro_count(), o->out);
      if (!o->kalibr.empty()) {
        const formats::KalibrSet k = formats::kalibr_set(id);
        const auto files = formats::write_kalibr_imus(o->kalibr, k.fused, k.gyros, 1.0 / id.model.dt_s(), "identify " + o->input);
        fmt::print("Kalibr imu.yaml: {} (fused output) and {} per gyro\n", files.front().string(), files.size() - 1);
      }
      print_identification(id, o->identify.detect_mounting);
      if (o->identify.detect_mounting && id.mounting_checks.empty())
        fmt::print("note: --detect-mounting compares each gyro's three axes with gyro 1's; this input has one axis per gyro "
                   "(or one gyro), so there is no mounting to detect\n");
      if (id.thermal_fit) print_thermal_fit(*id.thermal_fit);
      return kOk;
    };
  });
}

}  // namespace

void add_core_commands(CLI::App& app, Runner& run) {
  add_simulate_command(app, run);
  add_fuse_command(app, run);
  add_allan_command(app, run);
  add_identify_command(app, run);
  add_calibrate_command(app, run);
}

}  // namespace gyrofuse::app
