// The gyrofuse command line as a user runs it: real processes, exit codes and messages.
#include <gtest/gtest.h>
#include <sys/wait.h>

#include <Eigen/Cholesky>
#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <map>
#include <sstream>
#include <memory>
#include <random>

#include <nlohmann/json.hpp>

#include "gyrofuse/formats/csv.hpp"

namespace {

struct Result {
  int code = -1;
  std::string output;
};

Result run_gyrofuse(const std::string& args) {
  const std::string cmd = std::string(GYROFUSE_EXE) + " " + args + " 2>&1";
  Result r;
  FILE* pipe = popen(cmd.c_str(), "r");
  std::array<char, 4096> buf{};
  while (pipe && fgets(buf.data(), buf.size(), pipe)) r.output += buf.data();
  const int status = pipe ? pclose(pipe) : -1;
  r.code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  return r;
}

std::string tmp(const std::string& name) { return (std::filesystem::temp_directory_path() / ("gyrofuse_cli_" + name)).string(); }

}  // namespace

TEST(Cli, HelpListsEverySubcommand) {
  const Result r = run_gyrofuse("--help");
  EXPECT_EQ(r.code, 0);
  for (const char* sub : {"simulate", "fuse", "allan", "identify", "emulate", "capture", "decode", "report", "checkout",
                          "nightly", "demo"})
    EXPECT_NE(r.output.find(sub), std::string::npos) << sub;
  EXPECT_NE(r.output.find("Exit codes"), std::string::npos);
  EXPECT_EQ(run_gyrofuse("fuse --help").code, 0);
}

TEST(Cli, VersionAndUsageErrors) {
  const Result v = run_gyrofuse("--version");
  EXPECT_EQ(v.code, 0);
  EXPECT_NE(v.output.find("gyrofuse 0."), std::string::npos);
  EXPECT_EQ(run_gyrofuse("").code, 2);
  EXPECT_EQ(run_gyrofuse("frobnicate").code, 2);
  const Result bad = run_gyrofuse("fuse x.csv --model m.json --out o.csv --method kalman");
  EXPECT_EQ(bad.code, 2);
  EXPECT_NE(bad.output.find("--method"), std::string::npos);
  const Result dur = run_gyrofuse("simulate --out " + tmp("d.csv") + " --duration 5 parsecs");
  EXPECT_EQ(dur.code, 2);
  const Result usb = run_gyrofuse("capture --usb 12G9:0001 --out " + tmp("usb"));
  EXPECT_EQ(usb.code, 2);
  EXPECT_NE(usb.output.find("--usb"), std::string::npos) << usb.output;
  EXPECT_NE(usb.output.find("vendor ID '12G9'"), std::string::npos) << usb.output;
  EXPECT_EQ(run_gyrofuse("capture --usb 1209:0001 --port /dev/null --out " + tmp("usb")).code, 2);  // one link only
}

TEST(Cli, SimulateFuseRoundTrip) {
  const std::string data = tmp("sim.csv"), truth = tmp("truth.csv"), model = tmp("model.json"), fused = tmp("fused.csv");
  const Result s = run_gyrofuse("simulate --duration 20s --seed 3 --motion sine --amplitude-dps 5 --frequency-hz 0.2 --out " + data +
                            " --truth " + truth + " --model-out " + model);
  ASSERT_EQ(s.code, 0) << s.output;
  const auto table = gyrofuse::formats::read_gyro_csv(data);
  EXPECT_EQ(table.gyros, 6);
  EXPECT_EQ(table.axes, 3);
  EXPECT_EQ(table.samples(), 2000u);
  for (const char* arith : {"double", "float32"}) {
    const Result f = run_gyrofuse("fuse " + data + " --method kf-dynamic --model " + model + " --arith " + arith + " --out " + fused);
    ASSERT_EQ(f.code, 0) << f.output;
    std::ifstream in(fused);
    std::string header;
    std::getline(in, header);
    EXPECT_EQ(header, "t_s,rate_dps_x,rate_dps_y,rate_dps_z,sigma_dps_x,sigma_dps_y,sigma_dps_z");
    size_t rows = 0;
    for (std::string line; std::getline(in, line);) ++rows;
    EXPECT_EQ(rows, 2000u);
  }
}

TEST(Cli, BadInputIsExitThreeWithWhereAndWhat) {
  const std::string bad = tmp("bad.csv"), model = tmp("model2.json");
  ASSERT_EQ(run_gyrofuse("simulate --duration 2 --out " + tmp("s2.csv") + " --model-out " + model).code, 0);
  // Six 3-axis gyros as the model, then a row one cell short.
  std::string header = "t_s", row = "0";
  for (const auto& name : gyrofuse::channel_names(6, 3)) {
    header += "," + name;
    row += ",1";
  }
  std::ofstream(bad) << header << "\n" << row << "\n" << row.substr(0, row.size() - 2) << "\n";
  const Result r = run_gyrofuse("fuse " + bad + " --model " + model + " --out " + tmp("o.csv"));
  EXPECT_EQ(r.code, 3);
  EXPECT_NE(r.output.find(bad + ":3: ragged row"), std::string::npos) << r.output;
  // A CSV of another array is refused at its header, before any row is read.
  std::ofstream(tmp("one_gyro.csv")) << "t_s,g1_x,g1_y,g1_z\n0,1,2,3\n0.01,1,2\n";
  const Result other = run_gyrofuse("fuse " + tmp("one_gyro.csv") + " --model " + model + " --out " + tmp("o.csv"));
  EXPECT_EQ(other.code, 3);
  EXPECT_NE(other.output.find("1 gyros, but " + model + " describes 6"), std::string::npos) << other.output;
  const Result m = run_gyrofuse("fuse " + tmp("s2.csv") + " --model " + bad + " --out " + tmp("o.csv"));
  EXPECT_EQ(m.code, 3);
  EXPECT_NE(m.output.find("invalid JSON"), std::string::npos) << m.output;
  const Result id = run_gyrofuse("identify " + tmp("s2.csv") + " --out " + tmp("id.json"));
  EXPECT_EQ(id.code, 3);
  EXPECT_NE(id.output.find("too short"), std::string::npos) << id.output;
  const Result missing = run_gyrofuse("allan /nonexistent.csv --json " + tmp("a.json"));
  EXPECT_EQ(missing.code, 3);
  EXPECT_NE(missing.output.find("/nonexistent.csv"), std::string::npos);
}

// GIVEN good input WHEN the output cannot be written (a directory under /proc, which no one can
// create, not even root) THEN exit 5, the environment, naming the path; not 3, which would
// blame the input.
TEST(Cli, AnOutputThatCannotBeWrittenIsExitFiveNamingThePath) {
  const std::string data = tmp("env.csv"), model = tmp("env_model.json");
  ASSERT_EQ(run_gyrofuse("simulate --duration 120 --seed 5 --out " + data + " --model-out " + model).code, 0);
  const Result report = run_gyrofuse("report " + data + " --model " + model + " --out /proc/x");
  EXPECT_EQ(report.code, 5) << report.output;
  EXPECT_NE(report.output.find("/proc/x: cannot create the output directory"), std::string::npos) << report.output;
  const Result fuse = run_gyrofuse("fuse " + data + " --model " + model + " --method blue --out /proc/x/fused.csv");
  EXPECT_EQ(fuse.code, 5) << fuse.output;
  EXPECT_NE(fuse.output.find("/proc/x/fused.csv"), std::string::npos) << fuse.output;
  const Result allan = run_gyrofuse("allan " + data + " --json /proc/x/allan.json");
  EXPECT_EQ(allan.code, 5) << allan.output;
  EXPECT_NE(allan.output.find("/proc/x/allan.json"), std::string::npos) << allan.output;
  // The same commands on input that is wrong still blame the input.
  const Result bad_model = run_gyrofuse("report " + data + " --model " + data + " --out " + tmp("env_report"));
  EXPECT_EQ(bad_model.code, 3) << bad_model.output;
}

TEST(Cli, AllanWritesTheDocumentedJson) {
  const std::string data = tmp("allan.csv"), json = tmp("allan.json");
  ASSERT_EQ(run_gyrofuse("simulate --duration 60 --out " + data).code, 0);
  auto text_of = [](const std::string& path) {
    std::ifstream in(path);
    return std::string((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  };
  const Result r = run_gyrofuse("allan " + data + " --json " + json + " --taus dense --mdev --hdev");
  ASSERT_EQ(r.code, 0) << r.output;
  const std::string text = text_of(json);
  for (const char* key : {"\"channels\"", "\"g1_x\"", "\"taus_s\"", "\"ci_lo\"", "\"n_windows\"", "\"arw_deg_per_sqrt_h\"",
                          "\"ci_method\"", "\"rrw_deg_per_h_per_sqrt_h\"", "\"mdev\"", "\"mdev_computed\": true",
                          "\"mdev_ci_lo\"", "\"hdev\"", "\"hdev_edf\"", "\"hdev_computed\": true", "\"alpha\"", "\"totdev\"",
                          "\"upper_bound\"", "Greenhall"})
    EXPECT_NE(text.find(key), std::string::npos) << key;
  // The total deviation is computed where the ADEV has fewer than 8 independent windows only.
  const auto doc = nlohmann::json::parse(text);
  const auto& ch = doc["channels"][0];
  ASSERT_EQ(ch["totdev"].size(), ch["taus_s"].size());
  EXPECT_TRUE(ch["totdev"][0].is_null());
  EXPECT_TRUE(ch["totdev"].back().is_number());
  // The CSV holds the same curves, one row per channel and tau, channel the index into
  // "channels", in full precision.
  ASSERT_EQ(run_gyrofuse("allan " + data + " --json " + json + " --csv " + tmp("allan_curves.csv")).code, 0);
  const auto octave = nlohmann::json::parse(text_of(json));
  std::ifstream curves(tmp("allan_curves.csv"));
  std::string line;
  std::getline(curves, line);
  EXPECT_EQ(line, "channel,tau_s,adev_dps,ci_lo_dps,ci_hi_dps,n_windows,edf");
  std::map<int, std::size_t> rows;
  while (std::getline(curves, line)) {
    std::vector<double> v;
    std::stringstream cells(line);
    for (std::string cell; std::getline(cells, cell, ',');) v.push_back(std::stod(cell));
    ASSERT_EQ(v.size(), 7u) << line;
    const auto& c = octave["channels"][static_cast<std::size_t>(v[0])];
    const std::size_t k = rows[static_cast<int>(v[0])]++;
    EXPECT_EQ(v[1], c["taus_s"][k].get<double>());
    EXPECT_EQ(v[2], c["adev"][k].get<double>());
    EXPECT_EQ(v[3], c["ci_lo"][k].get<double>());
    EXPECT_EQ(v[4], c["ci_hi"][k].get<double>());
    EXPECT_EQ(v[5], c["n_windows"][k].get<double>());
  }
  ASSERT_EQ(rows.size(), octave["channels"].size());
  for (const auto& [channel, n] : rows) EXPECT_EQ(n, octave["channels"][static_cast<std::size_t>(channel)]["taus_s"].size());
  // The modified deviation costs as much as the ADEV itself: only on request.
  ASSERT_EQ(run_gyrofuse("allan " + data + " --json " + json).code, 0);
  const std::string plain = text_of(json);
  EXPECT_EQ(plain.find("\"mdev\""), std::string::npos);
  EXPECT_NE(plain.find("\"mdev_computed\": false"), std::string::npos);
}

// A spreadsheet export: byte-order mark, ';' separator, decimal comma. fuse and allan read it as
// the same data written plainly, to the byte.
TEST(Cli, SpreadsheetCsvGivesTheSameResultsAsThePlainCsv) {
  const std::string plain = tmp("plain.csv"), model = tmp("plain_model.json");
  ASSERT_EQ(run_gyrofuse("simulate --duration 20 --out " + plain + " --model-out " + model).code, 0);
  std::ifstream in(plain);
  std::string line, excel = "\xEF\xBB\xBF";
  while (std::getline(in, line)) {
    std::replace(line.begin(), line.end(), ',', ';');
    std::replace(line.begin(), line.end(), '.', ',');
    excel += line + "\r\n";
  }
  std::ofstream(tmp("excel.csv"), std::ios::binary) << excel;
  auto bytes = [](const std::string& path) {
    std::ifstream f(path, std::ios::binary);
    return std::string((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
  };
  for (const std::string& in_file : {plain, tmp("excel.csv")}) {
    const std::string tag = in_file == plain ? "p" : "e";
    const Result f = run_gyrofuse("fuse " + in_file + " --model " + model + " --out " + tmp("fused_" + tag + ".csv"));
    ASSERT_EQ(f.code, 0) << f.output;
    const Result a = run_gyrofuse("allan " + in_file + " --json " + tmp("allan_" + tag + ".json"));
    ASSERT_EQ(a.code, 0) << a.output;
  }
  const std::string fused = bytes(tmp("fused_p.csv"));
  ASSERT_GT(fused.size(), 1000u);
  EXPECT_EQ(bytes(tmp("fused_e.csv")), fused);
  std::string allan_e = bytes(tmp("allan_e.json"));
  const std::string allan_p = bytes(tmp("allan_p.json"));
  allan_e.replace(allan_e.find(tmp("excel.csv")), tmp("excel.csv").size(), plain);  // the "input" field
  EXPECT_EQ(allan_e, allan_p);
  const Result forced = run_gyrofuse("allan " + tmp("excel.csv") + " --delimiter , --json " + tmp("x.json"));
  EXPECT_EQ(forced.code, 3);
  EXPECT_NE(forced.output.find("(columns separated by ',')"), std::string::npos) << forced.output;
}

// GIVEN a static capture whose every gyro drifts by the same rate ramp (a thermal drift), WHEN it
// is reported, THEN the Allan figure adds the BLUE's Hadamard deviation and says why; without
// the ramp it does not.
TEST(Cli, ReportShowsTheHadamardDeviationWhereARampLiftsTheAllanCurve) {
  for (const double ramp_dps_per_s : {0.0, 2e-3}) {
    const std::string data = tmp("ramp.csv"), out = tmp("ramp_report");
    std::ofstream csv(data);
    csv << "t_s";
    for (const auto& name : gyrofuse::channel_names(6, 3)) csv << "," << name;
    csv << "\n";
    std::mt19937_64 engine(5);
    std::normal_distribution<double> noise(0.0, 0.3);
    for (int k = 0; k < 12000; ++k) {  // 20 min at 10 Hz
      const double t = k / 10.0;
      csv << t;
      for (int c = 0; c < 18; ++c) csv << "," << noise(engine) + ramp_dps_per_s * t;
      csv << "\n";
    }
    csv.close();
    // A model, since white noise alone shows no bias-instability floor to identify one from.
    const std::string model = tmp("ramp_model.json");
    std::ofstream(model) << R"({"dt_s":0.1,"sigma_dps":[0.3,0.3,0.3,0.3,0.3,0.3],"q_bias_dps2":[1e-8,1e-8,1e-8,1e-8,1e-8,1e-8],)"
                            R"("p0_bias_dps2":[0.01,0.01,0.01,0.01,0.01,0.01],"rho_white":0,"rho_bias":0,)"
                            R"("rate_ar_coeff":1,"q_rate_dps2":1e-6,"p0_rate_dps2":1})";
    std::filesystem::remove_all(out);
    const Result r = run_gyrofuse("report " + data + " --model " + model + " --out " + out);
    ASSERT_EQ(r.code, 0) << r.output;
    std::ifstream page(out + "/index.html");
    const std::string html((std::istreambuf_iterator<char>(page)), std::istreambuf_iterator<char>());
    EXPECT_EQ(html.find("Hadamard deviation leaves") != std::string::npos, ramp_dps_per_s > 0.0) << ramp_dps_per_s;
  }
}

namespace {
nlohmann::json read_json(const std::string& path) {
  std::ifstream in(path);
  return nlohmann::json::parse(in);
}

/// 1 / sqrt(1^T R^-1 1) for R = D C(rho) D, by an LDLT of R: an independent BLUE bound.
double blue_bound(const std::vector<double>& sigma_dps, double rho) {
  const auto n = static_cast<Eigen::Index>(sigma_dps.size());
  Eigen::MatrixXd r(n, n);
  for (Eigen::Index i = 0; i < n; ++i)
    for (Eigen::Index j = 0; j < n; ++j) r(i, j) = (i == j ? 1.0 : rho) * sigma_dps[static_cast<size_t>(i)] * sigma_dps[static_cast<size_t>(j)];
  const Eigen::VectorXd ones = Eigen::VectorXd::Ones(n);
  return 1.0 / std::sqrt(ones.dot(r.ldlt().solve(ones)));
}
}  // namespace

// GIVEN a multi-position recording of a two-sided board in counts (the two-sided-array preset:
// eight chips, four on the underside, per-axis noise, scale and alignment errors, a jittered
// clock) WHEN a newcomer runs identify --detect-mounting and then report with that model THEN
// the underside chips are named and mounted, and the report gives each axis's BLUE bound, which
// its BLUE reaches; without the model the report warns and names the four chips.
TEST(Cli, TwoSidedBoardIdentifyThenReportGivesTheBlueBoundOnEveryAxis) {
  const std::string csv = tmp("two_sided.csv"), truth_model = tmp("two_sided_true.json"), model = tmp("two_sided_model.json");
  ASSERT_EQ(run_gyrofuse("simulate --preset two-sided-array --out " + csv + " --model-out " + truth_model).code, 0);
  const Result id = run_gyrofuse("identify " + csv + " --out " + model + " --detect-mounting");
  ASSERT_EQ(id.code, 0) << id.output;
  EXPECT_NE(id.output.find("static segments: 20 "), std::string::npos) << id.output;
  for (int g = 5; g <= 8; ++g)
    EXPECT_NE(id.output.find("gyro " + std::to_string(g) + " disagrees with gyro 1: its axes read as -y-x-z"), std::string::npos) << id.output;
  const nlohmann::json m = read_json(model), t = read_json(truth_model);
  EXPECT_EQ(m["mounting"], t["mounting"]);

  const Result rep = run_gyrofuse("report " + csv + " --model " + model + " --out " + tmp("two_sided_report"));
  ASSERT_EQ(rep.code, 0) << rep.output;
  const nlohmann::json s = read_json(tmp("two_sided_report") + "/summary.json");
  for (const char* axis : {"x", "y", "z"}) {
    const double bound = s["theory"]["blue_bound_per_axis"][axis]["value"].get<double>();
    const double truth_bound = blue_bound(t["sigma_dps"][axis].get<std::vector<double>>(), t["rho_white"].get<double>());
    EXPECT_NEAR(bound / truth_bound, 1.0, 0.03) << axis;  // identified sigmas are within about 1 %
    for (const auto& row : s["table2"]) {
      if (row["axis"] != axis || row["source"] != "blue") continue;
      // Measured over 440 s: its own 1-sigma is about 1 %.
      EXPECT_NEAR(row["rate_precision_1sigma"]["value"].get<double>() / bound, 1.0, 0.06) << axis;
    }
  }
  for (const auto& c : s["mounting_checks"]) EXPECT_FALSE(c["disagrees"].get<bool>()) << c.dump();

  ASSERT_EQ(run_gyrofuse("report " + csv + " --out " + tmp("two_sided_unmounted")).code, 0);
  std::ifstream html(tmp("two_sided_unmounted") + "/index.html");
  const std::string page{std::istreambuf_iterator<char>(html), {}};
  EXPECT_NE(page.find("<b>Warning:</b> gyro(s) 5, 6, 7, 8 move otherwise than gyro 1"), std::string::npos);
}
