// simulate, fuse, allan, identify: the core-engine subcommands.
#include <fmt/format.h>

#include <array>
#include <cmath>
#include <fstream>
#include <nlohmann/json.hpp>

#include "app.hpp"
#include "gyrofuse/core/allan.hpp"
#include "gyrofuse/core/fusion.hpp"
#include "gyrofuse/core/identify.hpp"
#include "gyrofuse/core/simulator.hpp"
#include "gyrofuse/serialio/error.hpp"
#include "gyrofuse/serialio/fuse_file.hpp"
#include "gyrofuse/serialio/model_json.hpp"

namespace gyrofuse::app {

namespace {

core::MotionKind motion_kind(const std::string& s) {
  if (s == "static") return core::MotionKind::kStatic;
  if (s == "steps") return core::MotionKind::kSteps;
  if (s == "sine") return core::MotionKind::kSine;
  if (s == "chirp") return core::MotionKind::kChirp;
  return core::MotionKind::kTable;
}

nlohmann::json reading_json(const std::optional<core::SlopeReading>& r) {
  if (!r) return nullptr;
  return {{"value", r->value},
          {"tau_lo_s", r->tau_lo_s},
          {"tau_hi_s", r->tau_hi_s},
          {"points", r->points},
          {"rel_uncertainty_1sigma", r->rel_uncertainty},
          {"upper_bound", r->upper_bound},
          {"from_total_deviation", r->from_total_deviation}};
}

nlohmann::json number_or_null(double v) { return std::isfinite(v) ? nlohmann::json(v) : nlohmann::json(nullptr); }

/// The factory validates the model against the options; its errors name the model file.
std::unique_ptr<core::FuserFactory> make_factory(const core::ArrayModel& model, core::FuserOptions opts,
                                                 const std::string& model_path) {
  try {
    return std::make_unique<core::FuserFactory>(model, opts);
  } catch (const std::invalid_argument& e) {
    throw io::Error(io::ErrorKind::kBadInput, fmt::format("{}: {}", model_path, e.what()));
  }
}

struct AllanOptions {
  std::string input, taus = "octave", json, csv;
  bool mdev = false, hdev = false;
  io::CsvReadOptions csv_options;
};

nlohmann::json value_or_null(const std::optional<core::SlopeReading>& s) {
  return s ? nlohmann::json(s->value) : nlohmann::json(nullptr);
}

/// One channel of the allan JSON (docs/allan.md, "JSON of gyrofuse allan").
nlohmann::json allan_channel_json(const std::string& name, const core::AllanCurve& curve) {
  const core::NoiseReadings r = core::read_noise_terms(curve);
  nlohmann::json ch;
  ch["name"] = name;
  for (const char* key : {"taus_s", "adev", "ci_lo", "ci_hi", "n_windows", "edf", "alpha", "totdev", "totdev_ci_lo",
                          "totdev_ci_hi", "totdev_edf"})
    ch[key] = nlohmann::json::array();
  for (const auto& p : curve.points) {
    ch["taus_s"].push_back(p.tau_s);
    ch["adev"].push_back(p.adev);
    ch["ci_lo"].push_back(p.ci_lo);
    ch["ci_hi"].push_back(p.ci_hi);
    ch["n_windows"].push_back(p.n_windows);
    ch["edf"].push_back(p.edf);
    ch["alpha"].push_back(p.alpha);
    ch["totdev"].push_back(number_or_null(p.totdev));
    ch["totdev_ci_lo"].push_back(number_or_null(p.totdev_ci_lo));
    ch["totdev_ci_hi"].push_back(number_or_null(p.totdev_ci_hi));
    ch["totdev_edf"].push_back(number_or_null(p.totdev_edf));
  }
  ch["confidence"] = curve.confidence;
  ch["arw_deg_per_sqrt_h"] = value_or_null(r.arw_deg_per_sqrt_h);
  ch["arw_dps_per_sqrt_hz"] = r.arw_deg_per_sqrt_h
                                  ? nlohmann::json(core::arw_to_density_dps_per_sqrt_hz(r.arw_deg_per_sqrt_h->value))
                                  : nlohmann::json(nullptr);
  ch["bias_instability_deg_per_h"] = value_or_null(r.bias_instability_deg_per_h);
  ch["bias_instability_tau_s"] = r.bias_instability_deg_per_h ? nlohmann::json(r.bias_instability_tau_s) : nlohmann::json(nullptr);
  ch["rrw_deg_per_h_per_sqrt_h"] = value_or_null(r.rrw_deg_per_h_per_sqrt_h);
  ch["quantization_deg"] = value_or_null(r.quantization_deg);
  ch["fits"] = {{"arw", reading_json(r.arw_deg_per_sqrt_h)},
                {"bias_instability", reading_json(r.bias_instability_deg_per_h)},
                {"rrw", reading_json(r.rrw_deg_per_h_per_sqrt_h)},
                {"quantization", reading_json(r.quantization_deg)}};
  if (!r.bias_instability_note.empty()) ch["bias_instability_note"] = r.bias_instability_note;
  ch["combined_fit"] = {{"quantization_deg", r.combined.quantization_deg},
                        {"arw_deg_per_sqrt_h", r.combined.arw_deg_per_sqrt_h},
                        {"bias_instability_deg_per_h", r.combined.bias_instability_deg_per_h},
                        {"rrw_deg_per_h_per_sqrt_h", r.combined.rrw_deg_per_h_per_sqrt_h}};
  return ch;
}

/// A deviation curve under its prefix: "mdev", "mdev_taus_s", "mdev_ci_lo", ...
void add_deviation_json(nlohmann::json& ch, const std::string& prefix, const core::DeviationCurve& c) {
  ch[prefix + "_taus_s"] = c.tau_s;
  ch[prefix] = c.dev;
  ch[prefix + "_ci_lo"] = c.ci_lo;
  ch[prefix + "_ci_hi"] = c.ci_hi;
  ch[prefix + "_edf"] = c.edf;
  ch[prefix + "_alpha"] = c.alpha;
  ch[prefix + "_n_windows"] = c.n_windows;
}

/// A channel's samples on the grid, NaN in the gaps: the table itself when it holds one
/// channel without gaps, else a copy into `buffer`.
std::span<const double> channel_series(const io::GyroTable& table, const io::GyroTable::Grid& grid, int gyro, int axis,
                                       std::vector<double>& buffer) {
  if (table.row_width() == 1 && grid.contiguous()) return table.rate_dps;
  table.gridded_channel(gyro, axis, grid, buffer);
  return buffer;
}

int run_allan(const AllanOptions& o) {
  const io::GyroTable table = load_input(o.input, o.csv_options);
  const double period = table.period_s();
  if (period <= 0.0) io::throw_bad_input(fmt::format("{}: at least 2 samples are needed", o.input));
  const core::TauGrid tau_grid = o.taus == "all"     ? core::TauGrid::kAll
                                 : o.taus == "dense" ? core::TauGrid::kDense
                                                     : core::TauGrid::kOctave;
  const io::GyroTable::Grid grid = table.grid(period);
  const auto names = io::channel_names(table.gyros, table.axes);
  nlohmann::json doc;
  doc["input"] = o.input;
  doc["tau0_s"] = period;
  doc["ci_method"] = core::kAllanCiMethod;
  doc["mdev_computed"] = o.mdev;
  doc["hdev_computed"] = o.hdev;
  doc["units"] = {{"adev", "deg/s"}, {"arw", "deg/sqrt(h)"}, {"arw_density", "deg/s/sqrt(Hz)"},
                  {"bias_instability", "deg/h"}, {"rrw", "deg/h/sqrt(h)"}, {"quantization", "deg"}};
  std::unique_ptr<io::CsvWriter> csv;
  if (!o.csv.empty())
    csv = std::make_unique<io::CsvWriter>(
        o.csv, std::vector<std::string>{"channel", "tau_s", "adev_dps", "ci_lo_dps", "ci_hi_dps", "n_windows", "edf"});
  nlohmann::json channels = nlohmann::json::array();
  std::vector<double> buffer;
  for (int a = 0; a < table.axes; ++a) {
    for (int i = 0; i < table.gyros; ++i) {
      const std::span<const double> series = channel_series(table, grid, i, a, buffer);
      const core::AllanCurve curve = core::overlapping_adev(series, period, tau_grid);
      if (csv)
        for (const auto& p : curve.points) {
          const double row[] = {static_cast<double>(channels.size()), p.tau_s, p.adev, p.ci_lo, p.ci_hi,
                                static_cast<double>(p.n_windows), p.edf};
          csv->row(row);
        }
      nlohmann::json ch = allan_channel_json(names[static_cast<size_t>(table.axes == 3 ? i * 3 + a : i)], curve);
      if (o.mdev) add_deviation_json(ch, "mdev", core::modified_adev(series, period, tau_grid));
      if (o.hdev) add_deviation_json(ch, "hdev", core::overlapping_hdev(series, period, tau_grid));
      channels.push_back(std::move(ch));
    }
  }
  doc["channels"] = std::move(channels);
  std::ofstream out(o.json);
  out << doc.dump(2) << '\n';
  if (!out) io::throw_bad_input(fmt::format("{}: write failed", o.json));
  if (csv) csv->close();
  return kOk;
}

}  // namespace

void add_core_commands(CLI::App& app, Runner& run) {
  // ------------------------------------------------------------------ simulate
  {
    struct Opts {
      std::string preset = "l3g4200d-array", out, truth, model_out, duration, motion, turntable, axes = "x";
      std::optional<std::uint64_t> seed;
      std::optional<double> rate_hz, amplitude_dps, frequency_hz, end_frequency_hz, latitude_deg;
    };
    auto o = std::make_shared<Opts>();
    CLI::App* c = app.add_subcommand("simulate", "Simulate an N-gyro, 3-axis array (docs/simulator.md)");
    c->add_option("--preset", o->preset, "Preset name in assets/presets or a spec JSON file")->capture_default_str();
    c->add_option("--out", o->out, "Generic CSV of the raw samples, dps")->required();
    c->add_option("--truth", o->truth, "Truth CSV: t_s,rate_dps_x,rate_dps_y,rate_dps_z");
    c->add_option("--model-out", o->model_out, "model.json of the true model");
    c->add_option("--duration", o->duration, "Duration: seconds, or a number with s, m or h");
    c->add_option("--seed", o->seed, "Random seed (reproducible on every platform)");
    c->add_option("--rate-hz", o->rate_hz, "Sample rate in Hz")->check(CLI::PositiveNumber);
    c->add_option("--motion", o->motion, "Replace the motion with one profile")
        ->check(CLI::IsMember({"static", "steps", "sine", "chirp", "table"}));
    c->add_option("--amplitude-dps", o->amplitude_dps, "Motion amplitude in deg/s");
    c->add_option("--frequency-hz", o->frequency_hz, "Sine frequency, or chirp start frequency, in Hz");
    c->add_option("--end-frequency-hz", o->end_frequency_hz, "Chirp end frequency in Hz");
    c->add_option("--turntable", o->turntable, "Turntable profile CSV t_s,rate_dps (with --motion table)");
    c->add_option("--axes", o->axes, "Axes the motion drives, letters of xyz")->capture_default_str();
    c->add_option("--earth-latitude-deg", o->latitude_deg, "Add the Earth rate at this latitude (x north, z down)");
    c->callback([o, &run] {
      run = [o] {
        core::SimulationSpec spec = io::read_simulation_spec(resolve_preset(o->preset));
        if (!o->duration.empty()) spec.duration_s = parse_duration_s(o->duration, "--duration");
        if (o->seed) spec.seed = *o->seed;
        if (o->rate_hz) spec.rate_hz = *o->rate_hz;
        if (o->latitude_deg) {
          spec.earth_rate = true;
          spec.latitude_deg = *o->latitude_deg;
        }
        if (!o->motion.empty()) {
          core::MotionSegment seg;
          seg.kind = motion_kind(o->motion);
          seg.amplitude_dps = o->amplitude_dps.value_or(10.0);
          seg.frequency_hz = o->frequency_hz.value_or(0.5);
          seg.end_frequency_hz = o->end_frequency_hz.value_or(5.0);
          seg.duration_s = seg.kind == core::MotionKind::kChirp ? spec.duration_s : 0.0;
          seg.axes_mask = 0;
          for (char a : o->axes) seg.axes_mask |= a == 'x' ? 1u : a == 'y' ? 2u : a == 'z' ? 4u : 8u;
          if (seg.axes_mask == 0 || seg.axes_mask > 7)
            throw CLI::ValidationError("--axes", "use the letters x, y, z");
          if (seg.kind == core::MotionKind::kTable) {
            if (o->turntable.empty()) throw CLI::ValidationError("--turntable", "--motion table needs --turntable");
            io::read_turntable_csv(o->turntable, seg);
          }
          spec.motion = {seg};
        }
        core::ArraySimulator sim(spec);
        const int n = sim.gyro_count();
        std::vector<std::string> header = {"t_s"};
        for (const auto& name : io::channel_names(n, 3)) header.push_back(name);
        io::CsvWriter out(o->out, header);
        std::unique_ptr<io::CsvWriter> truth;
        if (!o->truth.empty())
          truth = std::make_unique<io::CsvWriter>(o->truth, std::vector<std::string>{"t_s", "rate_dps_x", "rate_dps_y", "rate_dps_z"});
        std::vector<double> measured(static_cast<size_t>(3 * n)), row(static_cast<size_t>(3 * n + 1));
        std::array<double, 3> truth_dps{};
        double t = 0.0;
        while (sim.next(t, truth_dps, measured)) {
          row[0] = t;
          for (int i = 0; i < n; ++i)
            for (int a = 0; a < 3; ++a)
              row[static_cast<size_t>(1 + 3 * i + a)] = measured[static_cast<size_t>(a * n + i)];
          out.row(row);
          if (truth) {
            const double tr[4] = {t, truth_dps[0], truth_dps[1], truth_dps[2]};
            truth->row(tr);
          }
        }
        out.close();
        if (truth) truth->close();
        if (!o->model_out.empty()) io::write_model(o->model_out, sim.true_model(), "simulate: true model of " + o->preset);
        fmt::print("simulated {} samples of {} gyros x 3 axes at {} Hz -> {}\n", sim.sample_count(), n, spec.rate_hz,
                   o->out);
        return kOk;
      };
    });
  }

  // ------------------------------------------------------------------ fuse
  {
    struct Opts {
      std::string input, method = "kf-sequential", model, out, arith = "double";
      bool steady = false;
      io::CsvReadOptions csv;
    };
    auto o = std::make_shared<Opts>();
    CLI::App* c = app.add_subcommand("fuse", "Fuse the gyros of a CSV with one reference method (docs/fusion.md)");
    c->add_option("INPUT", o->input, "Generic CSV")->required();
    c->add_option("--method", o->method, "mean, blue, kf-sequential, kf-batch or kf-dynamic")
        ->check(CLI::IsMember({"mean", "blue", "kf-sequential", "kf-batch", "kf-dynamic"}))
        ->capture_default_str();
    c->add_option("--model", o->model, "model.json (docs/model-json.md)")->required();
    c->add_option("--out", o->out, "Output CSV t_s,rate_dps[_x|_y|_z],sigma_dps[...]")->required();
    c->add_option("--arith", o->arith, "double (reference) or float32 (as the board)")
        ->check(CLI::IsMember({"double", "float32"}))
        ->capture_default_str();
    c->add_flag("--steady-state", o->steady, "Constant gains (kf-sequential, kf-dynamic)");
    add_csv_options(*c, o->csv);
    c->callback([o, &run] {
      run = [o] {
        const core::ArrayModel model = io::read_model(o->model);
        const auto factory = make_factory(model, {*core::parse_method(o->method), o->steady}, o->model);
        const core::Arith arith = o->arith == "float32" ? core::Arith::kFloat32 : core::Arith::kDouble;
        auto check_gyros = [&](int gyros) {
          if (gyros != model.gyro_count())
            io::throw_bad_input(fmt::format("{}: {} gyros, but {} describes {}", o->input, gyros, o->model,
                                            model.gyro_count()));
        };
        if (input_is_directory(o->input)) {
          const io::GyroTable table = io::decode_capture(o->input).table;
          check_gyros(table.gyros);
          (void)io::fuse_table(table, *factory, arith, o->out, o->input);
        } else {
          io::GyroCsvReader reader(o->input, o->csv);
          check_gyros(reader.layout().gyros);
          (void)io::fuse_csv(reader, *factory, arith, o->out, o->input);
        }
        return kOk;
      };
    });
  }

  // ------------------------------------------------------------------ allan
  {
    auto o = std::make_shared<AllanOptions>();
    CLI::App* c = app.add_subcommand("allan", "Overlapping Allan deviation and IEEE 952 noise terms (docs/allan.md)");
    c->add_option("INPUT", o->input, "Generic CSV or capture directory")->required();
    c->add_option("--taus", o->taus, "tau grid: octave, dense (10 per decade) or all")
        ->check(CLI::IsMember({"octave", "dense", "all"}))
        ->capture_default_str();
    c->add_option("--json", o->json, "Output JSON")->required();
    c->add_option("--csv", o->csv, "Output CSV: channel,tau_s,adev_dps,ci_lo_dps,ci_hi_dps,n_windows,edf");
    c->add_flag("--mdev", o->mdev, "Also the modified Allan deviation (NIST SP 1065 eq. 15)");
    c->add_flag("--hdev", o->hdev, "Also the overlapping Hadamard deviation (NIST SP 1065 eq. 18)");
    add_csv_options(*c, o->csv_options);
    c->callback([o, &run] { run = [o] { return run_allan(*o); }; });
  }

  // ------------------------------------------------------------------ identify
  {
    struct Opts {
      std::string input, out;
      double q_rate_dps2 = 1e-10;
      io::CsvReadOptions csv;
    };
    auto o = std::make_shared<Opts>();
    CLI::App* c = app.add_subcommand("identify", "Identify model.json from a static capture (docs/allan.md)");
    c->add_option("INPUT", o->input, "Generic CSV of a static capture")->required();
    c->add_option("--out", o->out, "model.json to write")->required();
    c->add_option("--q-rate-dps2", o->q_rate_dps2,
                  "Rate random-walk variance per step for the fusion; a static test cannot observe it")
        ->check(CLI::NonNegativeNumber)
        ->capture_default_str();
    add_csv_options(*c, o->csv);
    c->callback([o, &run] {
      run = [o] {
        const io::GyroTable table = load_input(o->input, o->csv);
        const double period = table.period_s();
        if (period <= 0.0) io::throw_bad_input(fmt::format("{}: at least 2 samples are needed", o->input));
        const io::GyroTable::Grid grid = table.grid(period);
        std::vector<std::vector<double>> axes;
        for (int a = 0; a < table.axes; ++a) axes.push_back(table.gridded_axis(a, grid));
        core::IdentifiedModel id;
        try {
          id = core::identify_model(axes, table.gyros, period, o->q_rate_dps2);
        } catch (const std::invalid_argument& e) {
          io::throw_bad_input(fmt::format("{}: {}", o->input, e.what()));
        }
        io::write_model(o->out, id.model, "identify " + o->input, id.uncertainty);
        fmt::print("identified {} gyros from {} samples -> {}\n", table.gyros, table.samples(), o->out);
        return kOk;
      };
    });
  }
}

}  // namespace gyrofuse::app
