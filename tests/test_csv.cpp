#include <gtest/gtest.h>

#include <fstream>

#include "gyrofuse/serialio/csv.hpp"
#include "gyrofuse/serialio/error.hpp"
#include "gyrofuse/serialio/model_json.hpp"

using namespace gyrofuse;

namespace {
std::filesystem::path write_temp(const std::string& name, const std::string& text) {
  const auto p = std::filesystem::temp_directory_path() / ("gyrofuse_test_" + name);
  std::ofstream(p) << text;
  return p;
}
std::string error_of(const std::filesystem::path& p) {
  try {
    (void)io::read_gyro_csv(p);
  } catch (const io::Error& e) {
    EXPECT_EQ(e.kind(), io::ErrorKind::kBadInput);
    return e.what();
  }
  return "";
}
}  // namespace

TEST(Csv, ReadsThreeAxisTableInAxisGyroOrder) {
  const auto p = write_temp("ok.csv", "t_s,g1_x,g1_y,g1_z,g2_x,g2_y,g2_z\n0,1,2,3,4,5,6\n0.01,7,8,9,10,11,12\n");
  const io::GyroTable t = io::read_gyro_csv(p);
  EXPECT_EQ(t.gyros, 2);
  EXPECT_EQ(t.axes, 3);
  ASSERT_EQ(t.samples(), 2u);
  EXPECT_EQ(t.axis_samples(1), (std::vector<double>{2, 5, 8, 11}));
  EXPECT_NEAR(t.period_s(), 0.01, 1e-15);
}

TEST(Csv, OnboardColumnsMayBeEmpty) {
  const auto p = write_temp("onboard.csv", "t_s,g1,g2,onboard_x,onboard_y,onboard_z\n0,1,2,,,\n1,3,4,0.5,0.6,0.7\n");
  const io::GyroTable t = io::read_gyro_csv(p);
  EXPECT_TRUE(t.has_onboard);
  EXPECT_TRUE(std::isnan(t.onboard_dps[0]));
  EXPECT_EQ(t.onboard_dps[4], 0.6);
}

TEST(Csv, MalformedInputNamesLineAndColumn) {
  EXPECT_NE(error_of(write_temp("r.csv", "t_s,g1,g2\n0,1,2\n1,3\n")).find(":3: ragged row"), std::string::npos);
  EXPECT_NE(error_of(write_temp("x.csv", "t_s,g1,g2\n0,1,abc\n")).find(":2: column 3 (g2): 'abc' is not a number"),
            std::string::npos);
  EXPECT_NE(error_of(write_temp("n.csv", "t_s,g1,g2\n0,1,nan\n")).find(":2: column 3 (g2): 'nan' is not finite"),
            std::string::npos);
  EXPECT_NE(error_of(write_temp("t.csv", "t_s,g1\n0,1\n1,2\n0.5,3\n")).find(":4: column 1 (t_s): time 0.5 does not increase"),
            std::string::npos);
  EXPECT_NE(error_of(write_temp("h.csv", "time,g1\n0,1\n")).find(":1: column 1 must be t_s"), std::string::npos);
  EXPECT_NE(error_of(write_temp("g.csv", "t_s,g1,g3\n0,1,2\n")).find("column 3 is 'g3', expected 'g2'"), std::string::npos);
  EXPECT_NE(error_of(write_temp("e.csv", "")).find("empty file"), std::string::npos);
  EXPECT_NE(error_of("/nonexistent/x.csv").find("cannot open"), std::string::npos);
}

TEST(Csv, WriterRoundTripsDoublesExactly) {
  const auto p = std::filesystem::temp_directory_path() / "gyrofuse_test_rt.csv";
  const double values[] = {0.1, 1.0 / 3.0, -2.718281828459045, 1e-300};
  {
    io::CsvWriter w(p, {"t_s", "g1", "g2", "g3"});
    w.row(values);
    w.close();
  }
  const io::GyroTable t = io::read_gyro_csv(p);
  EXPECT_EQ(t.t_s[0], 0.1);
  EXPECT_EQ(t.rate_dps, (std::vector<double>{1.0 / 3.0, -2.718281828459045, 1e-300}));
}

TEST(ModelJson, RoundTripAndStrictKeys) {
  core::ArrayModel m;
  m.sigma_dps = {0.5, 0.6};
  m.q_bias_dps2 = {1e-8, 2e-8};
  m.p0_bias_dps2 = {0.01, 0.02};
  m.rho_white = 0.1;
  const auto p = std::filesystem::temp_directory_path() / "gyrofuse_test_model.json";
  io::write_model(p, m, "test");
  const core::ArrayModel back = io::read_model(p);
  EXPECT_EQ(back.sigma_dps, m.sigma_dps);
  EXPECT_EQ(back.rho_white, 0.1);

  auto message = [](const std::string& text) {
    try {
      (void)io::read_model(write_temp("m.json", text));
    } catch (const io::Error& e) {
      return std::string(e.what());
    }
    return std::string();
  };
  const std::string base = R"("dt_s":0.01,"sigma_dps":[0.5,0.6],"q_bias_dps2":[1e-8,1e-8],"rho_white":0,"rho_bias":0,)"
                           R"("rate_ar_coeff":1,"q_rate_dps2":0,"p0_rate_dps2":1,"p0_bias_dps2":[0.01,0.01])";
  EXPECT_EQ(message("{" + base + "}"), "");
  EXPECT_NE(message("{" + base + R"(,"sigma":1})").find("unknown key 'sigma'"), std::string::npos);
  EXPECT_NE(message(R"({"dt_s":0.01})").find("missing key 'sigma_dps'"), std::string::npos);
  EXPECT_NE(message("{" + base.substr(0, 20)).find("invalid JSON"), std::string::npos);
  std::string wrong = base;
  wrong.replace(wrong.find("[1e-8,1e-8]"), 11, "[1e-8]");
  EXPECT_NE(message("{" + wrong + "}").find("q_bias_dps2 has 1 entries"), std::string::npos);
}
