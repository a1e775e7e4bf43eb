// report and demo; the link-dependent subcommands are listed until the link lands.
#include <fmt/format.h>
#include <unistd.h>

#include <array>
#include <cstdio>

#include "app.hpp"
#include "gyrofuse/core/simulator.hpp"
#include "gyrofuse/reports/report.hpp"
#include "gyrofuse/serialio/error.hpp"
#include "gyrofuse/serialio/model_json.hpp"

namespace gyrofuse::app {

namespace {

/// Stage progress: one rewritten line on a terminal, plain log lines otherwise.
std::function<void(std::string_view, std::string_view)> stage_printer() {
  const bool tty = ::isatty(STDERR_FILENO) == 1;
  return [tty](std::string_view stage, std::string_view note) {
    if (tty)
      std::fprintf(stderr, "\r\033[K[report] %-10.*s %.*s", static_cast<int>(stage.size()), stage.data(),
                   static_cast<int>(note.size()), note.data());
    else
      std::fprintf(stderr, "[report] %.*s: %.*s\n", static_cast<int>(stage.size()), stage.data(),
                   static_cast<int>(note.size()), note.data());
    std::fflush(stderr);
  };
}

reports::ReportResult run_report(const std::filesystem::path& input, const std::filesystem::path& out,
                                 const std::string& truth, const std::string& model) {
  reports::ReportRequest rq;
  rq.input = input;
  rq.table = load_input(input);
  if (!truth.empty()) rq.truth = io::read_truth_csv(truth);
  if (!model.empty()) {
    rq.model = io::read_model(model);
    rq.model_source = "--model " + model;
  }
  rq.out_dir = out;
  rq.tool_version = kVersion;
  rq.progress = stage_printer();
  reports::ReportResult result = reports::write_report(rq);
  if (::isatty(STDERR_FILENO) == 1) std::fprintf(stderr, "\n");
  return result;
}

double method_value(const nlohmann::json& summary, const std::string& method, const char* key) {
  for (const auto& m : summary["methods"])
    if (m["method"] == method && !m[key]["value"].is_null()) return m[key]["value"].get<double>();
  return std::numeric_limits<double>::quiet_NaN();
}

void add_pending(CLI::App& app, const char* name, const char* what) {
  CLI::App* c = app.add_subcommand(name, std::string(what) + " (not in this build yet: needs the board link, issue #5)");
  c->allow_extras();
  c->callback([name] {
    throw CLI::ValidationError(name, "this subcommand is not available in this build yet (the board link, issue #5)");
  });
}

}  // namespace

void add_report_commands(CLI::App& app, Runner& run) {
  {
    struct Opts {
      std::string input, out, truth, model;
    };
    auto o = std::make_shared<Opts>();
    CLI::App* c = app.add_subcommand("report", "Reprocess a capture with every method and write an HTML/PNG/JSON report");
    c->add_option("INPUT", o->input, "Generic CSV")->required();
    c->add_option("--out", o->out, "Report directory")->required();
    c->add_option("--truth", o->truth, "Truth CSV t_s,rate_dps_x,rate_dps_y,rate_dps_z");
    c->add_option("--model", o->model, "model.json; identified from the data when absent");
    c->callback([o, &run] {
      run = [o] {
        const auto result = run_report(o->input, o->out, o->truth, o->model);
        fmt::print("report: {}\n", result.index_html.string());
        return kOk;
      };
    });
  }
  {
    auto out = std::make_shared<std::string>("demo-out");
    CLI::App* c = app.add_subcommand("demo", "Simulate a six-gyro L3G4200D board (static, then a turntable) and report it");
    c->add_option("--out", *out, "Output directory")->capture_default_str();
    c->callback([out, &run] {
      run = [out] {
        const std::filesystem::path dir(*out), capture = dir / "capture";
        std::filesystem::create_directories(capture);
        core::SimulationSpec spec = io::read_simulation_spec(resolve_preset("l3g4200d-array"));
        core::MotionSegment rest, table;
        rest.kind = core::MotionKind::kStatic;
        rest.duration_s = 300.0;
        table.kind = core::MotionKind::kTable;
        table.axes_mask = 1;
        io::read_turntable_csv(assets_dir() / "profiles" / "turntable-demo.csv", table);
        spec.motion = {rest, table};
        spec.duration_s = 400.0;
        core::ArraySimulator sim(spec);
        const int n = sim.gyro_count();
        std::vector<std::string> header = {"t_s"};
        for (const auto& name : io::channel_names(n, 3)) header.push_back(name);
        io::CsvWriter data(capture / "data.csv", header);
        io::CsvWriter truth(capture / "truth.csv", {"t_s", "rate_dps_x", "rate_dps_y", "rate_dps_z"});
        std::vector<double> m(static_cast<size_t>(3 * n)), row(static_cast<size_t>(3 * n + 1));
        std::array<double, 3> tr{};
        double t = 0;
        while (sim.next(t, tr, m)) {
          row[0] = t;
          for (int i = 0; i < n; ++i)
            for (int a = 0; a < 3; ++a) row[static_cast<size_t>(1 + 3 * i + a)] = m[static_cast<size_t>(a * n + i)];
          data.row(row);
          const double tv[4] = {t, tr[0], tr[1], tr[2]};
          truth.row(tv);
        }
        data.close();
        truth.close();
        io::write_model(capture / "model.json", sim.true_model(), "simulate: true model of l3g4200d-array (demo)");
        const auto result = run_report(capture / "data.csv", dir / "report", (capture / "truth.csv").string(),
                                       (capture / "model.json").string());
        fmt::print("demo report: {}\n", std::filesystem::absolute(result.index_html).string());
        fmt::print("  static RMS error (deg/s): raw {:.4f}, mean {:.4f}, kf-sequential {:.4f}, kf-dynamic {:.4f}\n",
                   result.summary["raw_rms_error"]["static"]["value"].get<double>(),
                   method_value(result.summary, "mean", "static_rms_error"),
                   method_value(result.summary, "kf-sequential", "static_rms_error"),
                   method_value(result.summary, "kf-dynamic", "static_rms_error"));
        fmt::print("  turntable RMS error (deg/s): raw {:.4f}, mean {:.4f}, kf-sequential {:.4f}, kf-dynamic {:.4f}\n",
                   result.summary["raw_rms_error"]["dynamic"]["value"].get<double>(),
                   method_value(result.summary, "mean", "dynamic_rms_error"),
                   method_value(result.summary, "kf-sequential", "dynamic_rms_error"),
                   method_value(result.summary, "kf-dynamic", "dynamic_rms_error"));
        return kOk;
      };
    });
  }
  add_pending(app, "checkout", "Capture a board, report it and give a PASS/FAIL verdict");
  add_pending(app, "nightly", "Report every new capture under a directory, with trends");
}

}  // namespace gyrofuse::app
