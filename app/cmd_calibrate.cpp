// gyrofuse calibrate: each gyro's scale factors and misalignment from a rate-table run and its
// reference (docs/calibration.md).
#include <fmt/format.h>

#include <cmath>

#include "app.hpp"
#include "gyrofuse/formats/calibration_json.hpp"
#include "gyrofuse/pipeline/calibrate_file.hpp"

namespace gyrofuse::app {

namespace {

std::string with_sigma(double value, double sigma, const char* format) {
  if (!std::isfinite(value)) return "not determined";
  return fmt::format(fmt::runtime(format), value, sigma);
}

/// The scale factors' temperature coefficients, one line per gyro.
void print_scale_thermal(const core::ArrayCalibration& cal) {
  fmt::print("scale factor against temperature (ppm/degC, 1s), T0 = {:g} degC:\n", cal.reference_c);
  for (std::size_t i = 0; i < cal.gyro.size(); ++i) {
    std::string line = fmt::format("{:>4}", i + 1);
    for (const core::ChipAxisCalibration& c : cal.gyro[i].axis)
      line += fmt::format(" {:>24}", with_sigma(c.scale_ppm_per_c, c.scale_ppm_per_c_1sigma, "{:+.2f} ({:.2f})"));
    fmt::print("{}\n", line);
  }
}

/// One line per gyro and chip axis: scale-factor error, misalignment, nonlinearity, asymmetry.
void print_calibration(const core::ArrayCalibration& cal) {
  constexpr const char* kAxis[] = {"x", "y", "z"};
  fmt::print("{} rests, {} moving segments (turns), {} plateaus", cal.rests, cal.moving_segments, cal.plateaus);
  if (cal.plateaus > 0) fmt::print("; full scale {:g} deg/s", cal.full_scale_dps);
  fmt::print("\n");
  const auto or_na = [](double v) { return std::isfinite(v) ? fmt::format("{:.1f}", v) : std::string("n/a"); };
  fmt::print("{:>4} {:>5} {:>6} {:>24} {:>22} {:>22} {:>15} {:>14} {:>24}\n", "gyro", "chip", "board", "scale error (ppm, 1s)",
             "tilt A (mrad, 1s)", "tilt B (mrad, 1s)", "nonlin (ppm FS)", "asym (ppm, 1s)", "quadratic (ppm/(deg/s))");
  for (std::size_t i = 0; i < cal.gyro.size(); ++i)
    for (std::size_t a = 0; a < 3; ++a) {
      const core::ChipAxisCalibration& c = cal.gyro[i].axis[a];
      std::string tilt[2];
      for (std::size_t s = 0; s < 2; ++s)
        tilt[s] = std::string("to ") + kAxis[c.misalignment_towards[s]] + " " +
                  with_sigma(c.misalignment_mrad[s], c.misalignment_1sigma_mrad[s], "{:+.3f} ({:.3f})");
      fmt::print("{:>4} {:>5} {:>6} {:>24} {:>22} {:>22} {:>15} {:>14} {:>24}\n", i + 1, kAxis[a],
                 std::string(c.sign < 0 ? "-" : "+") + kAxis[c.board_axis],
                 with_sigma(c.scale_factor_error_ppm, c.scale_factor_error_1sigma_ppm, "{:+.1f} ({:.1f})"), tilt[0], tilt[1],
                 or_na(c.nonlinearity_ppm_fs),
                 std::isfinite(c.asymmetry_ppm) ? with_sigma(c.asymmetry_ppm, c.asymmetry_1sigma_ppm, "{:+.0f} ({:.0f})") : std::string("n/a"),
                 std::isfinite(c.scale_quadratic_ppm_per_dps)
                     ? with_sigma(c.scale_quadratic_ppm_per_dps, c.scale_quadratic_1sigma_ppm_per_dps, "{:+.3f} ({:.3f})")
                     : std::string("n/a"));
    }
  if (cal.scale_thermal_fitted) print_scale_thermal(cal);
  for (const std::string& w : cal.warnings) fmt::print("warning: {}\n", w);
}

}  // namespace

void add_calibrate_command(CLI::App& app, Runner& run) {
  struct Opts {
    pipeline::CalibrateRequest request;
    std::string out, axis = "x";
  };
  auto o = std::make_shared<Opts>();
  CLI::App* c = app.add_subcommand("calibrate",
                                   "Fit each gyro's scale factors, misalignment, nonlinearity and asymmetry to a rate-table run and its "
                                   "reference; write model.json with the mounting that undoes them (docs/calibration.md)");
  c->add_option("INPUT", o->request.input, "Generic CSV (3 axes per gyro) or capture directory of the rate-table run")->required();
  CLI::Option* truth = c->add_option("--truth", o->request.truth, "The table's board-frame rate: t_s,rate_dps_x,rate_dps_y,rate_dps_z");
  CLI::Option* turns = c->add_option("--turn-angle-deg", o->request.turn_angle_deg,
                                     "No rate table: INPUT holds hand turns of exactly this angle between rests (a cube turned against a "
                                     "stop about each axis, both ways)")
                           ->check(CLI::Range(-360.0, 360.0));
  CLI::Option* table = c->add_option("--table", o->request.table_profile,
                                     "A table turning about one board axis (--axis) at this profile's rates, t_s,rate_dps, its t_s from "
                                     "INPUT's first sample (as simulate --turntable reads it)");
  c->add_option("--axis", o->axis, "With --table: the board axis the table turns about, x, y or z")
      ->check(CLI::IsMember({"x", "y", "z"}))
      ->capture_default_str();
  CLI::Option* relative = c->add_flag("--relative", o->request.relative,
                                      "No reference at all: fit each gyro against the others over INPUT's motion (about every axis); "
                                      "the array's common-mode scale is not observable and stays the nominal mounting's");
  relative->excludes(truth)->excludes(turns)->excludes(table);
  truth->excludes(turns);
  table->excludes(truth)->excludes(turns);
  c->add_option("--out", o->out, "model.json to write")->required();
  c->add_option("--model", o->request.base_model,
                "Base model.json: its noise terms are kept and its mounting gives each chip axis's nominal board axis; without it "
                "the noise is identified from the run's rests");
  c->add_option("--full-scale-dps", o->request.options.full_scale_dps, "Full scale for the nonlinearity, deg/s (default: the largest table rate)")
      ->check(CLI::PositiveNumber);
  add_csv_options(*c, o->request.csv);
  c->callback([o, &run, truth, turns, table, relative] {
    if (truth->count() + turns->count() + table->count() + relative->count() != 1)
      throw CLI::ValidationError("--truth",
                                 "give --truth (a rate-table run and its reference), --table with --axis (a one-axis table profile), "
                                 "--turn-angle-deg (hand turns) or --relative (motion, no reference)");
    o->request.table_axis = o->axis == "x" ? 0 : o->axis == "y" ? 1 : 2;
    run = [o] {
      const pipeline::CalibrateResult r = pipeline::calibrate_input(o->request);
      const std::string against = o->request.relative                ? std::string("the rest of the array")
                                  : o->request.turn_angle_deg         ? fmt::format("turns of {:g} deg", *o->request.turn_angle_deg)
                                  : !o->request.table_profile.empty() ? o->request.table_profile.string() + " about " + o->axis
                                                                      : o->request.truth.string();
      formats::write_calibrated_model(o->out, r.model, r.calibration,
                                      "calibrate " + o->request.input.string() + " against " + against + "; noise: " + r.noise_source);
      fmt::print("calibrated {} gyros against {} over {:.1f} s -> {}\n", r.calibration.gyro.size(), against, r.reference_overlap_s, o->out);
      print_calibration(r.calibration);
      return kOk;
    };
  });
}

}  // namespace gyrofuse::app
