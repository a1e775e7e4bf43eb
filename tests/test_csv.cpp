#include <gtest/gtest.h>

#include <algorithm>
#include <bit>
#include <charconv>
#include <fstream>
#include <cmath>
#include <random>
#include <sstream>

#include "gyrofuse/formats/csv.hpp"
#include "gyrofuse/formats/euroc.hpp"
#include "gyrofuse/pipeline/inputs.hpp"
#include "gyrofuse/base/error.hpp"
#include "gyrofuse/formats/model_json.hpp"

#include <fmt/format.h>

using namespace gyrofuse;

namespace {

formats::CsvReadOptions comma_separated() {
  formats::CsvReadOptions o;
  o.delimiter = ',';
  return o;
}
std::filesystem::path write_temp(const std::string& name, const std::string& text) {
  const auto p = std::filesystem::temp_directory_path() / ("gyrofuse_test_" + name);
  std::ofstream(p) << text;
  return p;
}
std::string error_of(const std::filesystem::path& p, formats::CsvReadOptions options = {}) {
  try {
    (void)formats::read_gyro_csv(p, options);
  } catch (const Error& e) {
    EXPECT_EQ(e.kind(), ErrorKind::kBadInput);
    return e.what();
  }
  return "";
}

TEST(Csv, ReadsThreeAxisTableInAxisGyroOrder) {
  const auto p = write_temp("ok.csv", "t_s,g1_x,g1_y,g1_z,g2_x,g2_y,g2_z\n0,1,2,3,4,5,6\n0.01,7,8,9,10,11,12\n");
  const GyroTable t = formats::read_gyro_csv(p);
  EXPECT_EQ(t.gyros, 2);
  EXPECT_EQ(t.axes, 3);
  ASSERT_EQ(t.samples(), 2u);
  EXPECT_EQ(t.axis_samples(1), (std::vector<double>{2, 5, 8, 11}));
  EXPECT_NEAR(t.period_s(), 0.01, 1e-15);
}

TEST(Csv, OnboardColumnsMayBeEmpty) {
  const auto p = write_temp("onboard.csv", "t_s,g1,g2,onboard_x,onboard_y,onboard_z\n0,1,2,,,\n1,3,4,0.5,0.6,0.7\n");
  const GyroTable t = formats::read_gyro_csv(p);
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
    formats::CsvWriter w(p, {"t_s", "g1", "g2", "g3"});
    w.row(values);
    w.close();
  }
  const GyroTable t = formats::read_gyro_csv(p);
  EXPECT_EQ(t.t_s[0], 0.1);
  EXPECT_EQ(t.rate_dps, (std::vector<double>{1.0 / 3.0, -2.718281828459045, 1e-300}));
}

std::string shortest(double v) {
  char buf[32];
  return std::string(buf, std::to_chars(buf, buf + sizeof buf, v).ptr);
}

std::string slurp(const std::filesystem::path& p) {
  std::ifstream in(p, std::ios::binary);
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

// Doubles chosen to stress the shortest round trip: subnormals, extremes, negative zero, values
// whose shortest form switches between fixed and exponent notation, and random bit patterns.
std::vector<double> awkward_doubles(size_t random_count) {
  std::vector<double> v = {0.0, -0.0, 5e-324, -2.2250738585072014e-308, 1.7976931348623157e308, 1e-5, 1e16,
                           123456789012345680.0, 0.1 + 0.2, -1.0 / 3.0, 0.000123, 1e21, 9007199254740993.0};
  std::mt19937_64 bits(7);
  while (v.size() < random_count) {
    const double d = std::bit_cast<double>(bits());
    if (std::isfinite(d)) v.push_back(d);
  }
  return v;
}

}  // namespace

TEST(Csv, WriterAndReaderRoundTripEveryDoubleBitForBit) {
  const std::vector<double> values = awkward_doubles(30000);
  const auto p = std::filesystem::temp_directory_path() / "gyrofuse_test_rt_bits.csv";
  {
    formats::CsvWriter w(p, {"t_s", "g1", "g2"});
    for (size_t k = 0; k + 1 < values.size(); k += 2) {
      const double row[] = {static_cast<double>(k), values[k], values[k + 1]};
      w.row(row);
    }
    w.close();
  }
  const GyroTable t = formats::read_gyro_csv(p);
  ASSERT_EQ(t.samples(), values.size() / 2);
  for (size_t k = 0; k < t.rate_dps.size(); ++k)
    ASSERT_EQ(std::bit_cast<std::uint64_t>(t.rate_dps[k]), std::bit_cast<std::uint64_t>(values[k])) << k;
}

// The writer lays out Dragonbox's digits itself; it must write exactly what fmt's "{}" writes
// (the files of earlier versions, and every tool reading them, saw that), on the awkward values
// and on a million random bit patterns, normal draws, rounded values and times.
TEST(Csv, WriterFormatsAsFmt) {
  std::vector<double> values = awkward_doubles(250000);
  std::mt19937_64 engine(3);
  std::normal_distribution<double> normal(0.0, 0.3);
  for (int k = 0; k < 250000; ++k) {
    values.push_back(normal(engine));
    values.push_back(std::round(normal(engine) * 1e6) / 1e6);
    values.push_back(0.01 * k);
  }
  for (double v : {1e16, 9.999999999999998e15, 1e-4, 9.99e-5, 1e100, -1e-100, 123456789012345678.0, 1.0 / 0.0, -1.0 / 0.0})
    values.push_back(v);
  const auto p = std::filesystem::temp_directory_path() / "gyrofuse_test_fmt.csv";
  {
    formats::CsvWriter w(p, {"v"});
    for (double v : values) w.row(std::span<const double>(&v, 1));
    w.close();
  }
  std::string expected = "v\n";
  for (double v : values) expected += fmt::format("{}\n", v);
  const std::string written = slurp(p);
  ASSERT_EQ(written.size(), expected.size());
  EXPECT_TRUE(written == expected);
}

// GIVEN a column that repeats its value (a converged sigma) with changes and empty cells in
// between, WHEN it is written, THEN every cell is the value of its own row.
TEST(Csv, RepeatedValuesAreWrittenAsTheirOwnRow) {
  const auto p = std::filesystem::temp_directory_path() / "gyrofuse_test_repeat.csv";
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const double column[] = {0.25, 0.25, nan, 0.25, 0.5, 0.5, -0.0, 0.0, 0.25};
  {
    formats::CsvWriter w(p, {"t_s", "g1", "onboard_x", "onboard_y", "onboard_z"});
    for (size_t k = 0; k < std::size(column); ++k) {
      const double row[] = {static_cast<double>(k), column[k], column[k], 1.0, column[k]};
      w.row(row);
    }
    w.close();
  }
  EXPECT_EQ(slurp(p), "t_s,g1,onboard_x,onboard_y,onboard_z\n0,0.25,0.25,1,0.25\n1,0.25,0.25,1,0.25\n2,,,1,\n"
                      "3,0.25,0.25,1,0.25\n4,0.5,0.5,1,0.5\n5,0.5,0.5,1,0.5\n6,-0,-0,1,-0\n7,0,0,1,0\n"
                      "8,0.25,0.25,1,0.25\n");
}

// A file of 20 MB, many times the reader's 1 MiB buffer and large enough to be read as two
// halves on two threads, with rows of varying length and CRLF endings: reading it in blocks of
// any size gives the rows of one whole read, and an error on its last line (in the second half)
// or a time that goes back across the halves names that line.
TEST(Csv, StreamsFilesLargerThanTheBufferAndNamesTheLastLine) {
  const auto p = std::filesystem::temp_directory_path() / "gyrofuse_test_large.csv";
  const std::vector<double> values = awkward_doubles(3 * 480000);
  std::ostringstream text;
  text << "t_s,g1_x,g1_y,g1_z,onboard_x,onboard_y,onboard_z\r\n";
  for (size_t k = 0; k < values.size() / 3; ++k) {
    text << shortest(0.01 * static_cast<double>(k)) << ',' << shortest(values[3 * k]) << ',' << shortest(values[3 * k + 1])
         << ',' << shortest(values[3 * k + 2]);
    text << (k % 10 == 9 ? ",0.5,-0.5,1e-3\r\n" : ", , ,\r\n");
  }
  std::ofstream(p, std::ios::binary) << text.str();
  ASSERT_GT(std::filesystem::file_size(p), 17u << 20);
  const GyroTable whole = formats::read_gyro_csv(p);
  ASSERT_EQ(whole.samples(), values.size() / 3);
  formats::GyroCsvReader reader(p);
  GyroTable blocks = reader.layout();
  GyroTable block = reader.layout();
  while (reader.read(block, 7919) > 0) {
    blocks.t_s.insert(blocks.t_s.end(), block.t_s.begin(), block.t_s.end());
    blocks.rate_dps.insert(blocks.rate_dps.end(), block.rate_dps.begin(), block.rate_dps.end());
    blocks.onboard_dps.insert(blocks.onboard_dps.end(), block.onboard_dps.begin(), block.onboard_dps.end());
    block.clear_rows();
  }
  EXPECT_EQ(blocks.t_s, whole.t_s);
  EXPECT_EQ(blocks.rate_dps, whole.rate_dps);
  ASSERT_EQ(blocks.onboard_dps.size(), whole.onboard_dps.size());
  EXPECT_EQ(whole.onboard_dps[9 * 3 + 2], 1e-3);
  EXPECT_TRUE(std::isnan(whole.onboard_dps[8 * 3]));
  for (size_t k = 0; k < values.size(); ++k) ASSERT_EQ(whole.rate_dps[k], values[k]) << k;  // [k][axis][gyro], N = 1

  const std::string bad = text.str() + "1e9,1,2,x3,,,\r\n";
  std::ofstream(p, std::ios::binary) << bad;
  const size_t last_line = values.size() / 3 + 2;
  EXPECT_NE(error_of(p).find(":" + std::to_string(last_line) + ": column 4 (g1_z): 'x3' is not a number"), std::string::npos)
      << error_of(p);
  // A time that goes back where the second half starts: the row after the middle byte.
  std::string back = text.str();
  const size_t middle = back.find('\n', back.size() / 2) + 1;
  back.replace(middle, back.find(',', middle) - middle, "0");
  std::ofstream(p, std::ios::binary) << back;
  const size_t middle_line = static_cast<size_t>(std::count(back.begin(), back.begin() + static_cast<long>(middle), '\n')) + 1;
  EXPECT_NE(error_of(p).find(":" + std::to_string(middle_line) + ": column 1 (t_s): time 0 does not increase"),
            std::string::npos)
      << error_of(p);
}

// Excel's "CSV UTF-8" starts with a byte-order mark; European spreadsheets separate with ';'
// and write a decimal comma; other tools write tabs.
TEST(Csv, ReadsSpreadsheetExports) {
  const GyroTable bom = formats::read_gyro_csv(write_temp("bom.csv", "\xEF\xBB\xBFt_s,g1,g2\n0,1.5,2\n0.01,3,4\n"));
  EXPECT_EQ(bom.rate_dps, (std::vector<double>{1.5, 2, 3, 4}));
  const GyroTable semi = formats::read_gyro_csv(write_temp("semi.csv", "t_s;g1;g2\r\n0;1,5;-2,25\r\n0,01;3;4e-3\r\n"));
  EXPECT_EQ(semi.rate_dps, (std::vector<double>{1.5, -2.25, 3, 4e-3}));
  EXPECT_EQ(semi.t_s[1], 0.01);
  const GyroTable tab = formats::read_gyro_csv(write_temp("tab.csv", "t_s\tg1\tg2\n0\t 1.5\t2\n1\t3\t4\n"));
  EXPECT_EQ(tab.rate_dps, (std::vector<double>{1.5, 2, 3, 4}));
  // Forced separator: the header then does not parse, and the message says which was used.
  const std::string forced = error_of(write_temp("forced.csv", "t_s;g1\n0;1\n"), comma_separated());
  EXPECT_NE(forced.find("column 1 must be t_s (or t_ms, t_us, t_ns), found 't_s;g1' (columns separated by ',')"), std::string::npos) << forced;
  EXPECT_NE(error_of(write_temp("semi_bad.csv", "t_s;g1;g2\n0;1,5;abc\n")).find(":2: column 3 (g2): 'abc' is not a number"),
            std::string::npos);
  EXPECT_NE(error_of(write_temp("comma_in_comma.csv", "t_s,g1\n0,1,5\n")).find(":2: ragged row: 3 columns"),
            std::string::npos);
}

TEST(ModelJson, RoundTripAndStrictKeys) {
  core::ArrayModel m;
  m.sigma_dps = {0.5, 0.6};
  m.q_bias_dps2 = {1e-8, 2e-8};
  m.p0_bias_dps2 = {0.01, 0.02};
  m.rho_white = 0.1;
  const auto p = std::filesystem::temp_directory_path() / "gyrofuse_test_model.json";
  formats::write_model(p, core::BoardModel::uniform(m), "test");
  const core::ArrayModel back = formats::read_model(p).axis[core::kAxisZ];
  EXPECT_EQ(back.sigma_dps, m.sigma_dps);
  EXPECT_EQ(back.rho_white, 0.1);

  auto message = [](const std::string& text) {
    try {
      (void)formats::read_model(write_temp("m.json", text));
    } catch (const Error& e) {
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
  // A number beyond double's range is bad input naming the file, not another exception (a
  // fuzzing find: the JSON library reports it as out_of_range, not as a parse error).
  std::string huge = base;
  huge.replace(huge.find("0.01,"), 4, "1.2e444");
  EXPECT_NE(message("{" + huge + "}").find("m.json: invalid JSON"), std::string::npos) << message("{" + huge + "}");
}

// GIVEN a recording in counts with a jittered nanosecond clock (t_ns, int16 counts) WHEN it is
// read with the gyro's LSB THEN the rates are counts x LSB and the times ns x 1e-9, exactly as
// computed here; a column that names another unit than --time-unit says is refused.
TEST(Csv, CountsAndNanosecondTimesAreScaledAsTheyAreRead) {
  constexpr double kLsb = 0.00875;
  std::mt19937_64 engine(9);
  std::uniform_int_distribution<int> counts(-32768, 32767), jitter_ns(-200000, 200000);
  std::string text = "t_ns,g1_x,g1_y,g1_z\n";
  std::vector<long long> t_ns;
  std::vector<int> raw;
  for (int k = 0; k < 500; ++k) {
    t_ns.push_back(1'700'000'000'000'000'000LL + 15'650'000LL * k + jitter_ns(engine));  // 15.65 ms nominal
    text += std::to_string(t_ns.back());
    for (int a = 0; a < 3; ++a) {
      raw.push_back(counts(engine));
      text += "," + std::to_string(raw.back());
    }
    text += "\n";
  }
  formats::CsvReadOptions options;
  options.lsb_dps = kLsb;
  const GyroTable t = formats::read_gyro_csv(write_temp("counts_ns.csv", text), options);
  ASSERT_EQ(t.samples(), 500u);
  for (size_t k = 0; k < t.samples(); ++k) EXPECT_EQ(t.t_s[k], static_cast<double>(t_ns[k]) * 1e-9) << k;
  for (size_t c = 0; c < raw.size(); ++c) EXPECT_EQ(t.rate_dps[c], static_cast<double>(raw[c]) * kLsb) << c;
  EXPECT_NEAR(t.period_s(), 0.01565, 0.0003);  // the median of jittered intervals
  options.time_unit_s = 1e-3;
  EXPECT_NE(error_of(write_temp("counts_ns.csv", text), options).find(":1: column 1 is t_ns, but --time-unit says 0.001 s"),
            std::string::npos);
  options.lsb_dps = -1.0;
  EXPECT_NE(error_of(write_temp("counts_ns.csv", text), options).find("must be positive"), std::string::npos);
}

// GIVEN a EuRoC / Kalibr imu0.csv (ns time stamps, rad/s gyro, m/s^2 accelerometer) WHEN it is
// loaded as an input THEN it is one 3-axis gyro in deg/s on seconds, the accelerometer dropped;
// a ragged row names its line.
TEST(Csv, EurocImuFilesAreOneThreeAxisGyro) {
  const std::string header = "#timestamp [ns],w_RS_S_x [rad s^-1],w_RS_S_y [rad s^-1],w_RS_S_z [rad s^-1],"
                             "a_RS_S_x [m s^-2],a_RS_S_y [m s^-2],a_RS_S_z [m s^-2]\n";
  const auto p = write_temp("imu0.csv", header +
                                            "1403636579758555392,-0.099134701513277898,0.14032447186034408,0.029321531433504733,"
                                            "8.1476917083333333,-0.37592158333333331,-2.4026292499999999\n"
                                            "1403636579763555584,-0.099134701513277898,0.13404128655304564,0.026527896039603346,"
                                            "8.033280791666666,-0.40861041666666664,-2.4026292499999999\n");
  ASSERT_TRUE(formats::is_euroc_imu(p));
  const GyroTable t = pipeline::load_gyro_input(p);
  EXPECT_EQ(t.gyros, 1);
  EXPECT_EQ(t.axes, 3);
  ASSERT_EQ(t.samples(), 2u);
  EXPECT_EQ(t.t_s[0], 1403636579758555392.0 * 1e-9);
  EXPECT_EQ(t.rate_dps[1], 0.14032447186034408 * (180.0 / M_PI));
  EXPECT_NEAR(t.t_s[1] - t.t_s[0], 0.005, 1e-6);  // 200 Hz
  const auto ragged = write_temp("imu0_bad.csv", header + "1403636579758555392,0.1,0.2,0.3,1,2\n");
  try {
    (void)pipeline::load_gyro_input(ragged);
    FAIL() << "accepted a ragged row";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("imu0_bad.csv:2: ragged row: 6 columns, expected 7"), std::string::npos) << e.what();
  }
  EXPECT_FALSE(formats::is_euroc_imu(write_temp("plain.csv", "t_s,g1\n0,1\n")));
}

// GIVEN two EuRoC files of one rig (200 Hz, the second's stamps 1 ms late and one of its rows
// missing) WHEN the second joins the first THEN they are one 2-gyro array on the rows both have,
// each value from its own file; files that share no clock are refused, naming both.
TEST(Csv, SeveralEurocFilesJoinAsOneArrayAlignedByTime) {
  const std::string header = "#timestamp [ns],w_RS_S_x [rad s^-1],w_RS_S_y [rad s^-1],w_RS_S_z [rad s^-1],"
                             "a_RS_S_x [m s^-2],a_RS_S_y [m s^-2],a_RS_S_z [m s^-2]\n";
  std::string a = header, b = header, far = header;
  for (long k = 0; k < 10; ++k) {
    const long t_ns = 1000000000L + k * 5000000L;
    a += fmt::format("{},{},{},{},0,0,9.81\n", t_ns, 0.01 * k, 0.02 * k, 0.03 * k);
    if (k != 4) b += fmt::format("{},{},{},{},0,0,9.81\n", t_ns + 1000000L, -0.01 * k, -0.02 * k, -0.03 * k);
    far += fmt::format("{},0,0,0,0,0,9.81\n", t_ns + 2500000000L);
  }
  const auto pa = write_temp("imu0_a.csv", a), pb = write_temp("imu1_b.csv", b), pfar = write_temp("imu2_far.csv", far);
  formats::CsvReadOptions options;
  options.joined_inputs = {pb};
  const GyroTable t = pipeline::load_gyro_input(pa, options);
  EXPECT_EQ(t.gyros, 2);
  ASSERT_EQ(t.samples(), 9u);  // row 4 has no partner
  EXPECT_EQ(t.t_s[4], (1000000000.0 + 5 * 5000000.0) * 1e-9);  // the first file's stamps
  const double deg = 180.0 / M_PI;
  for (size_t row = 0; row < 9; ++row) {
    const double k = static_cast<double>(row < 4 ? row : row + 1);
    for (size_t axis = 0; axis < 3; ++axis) {
      EXPECT_DOUBLE_EQ(t.rate_dps[(row * 3 + axis) * 2 + 0], 0.01 * static_cast<double>(axis + 1) * k * deg);
      EXPECT_DOUBLE_EQ(t.rate_dps[(row * 3 + axis) * 2 + 1], -0.01 * static_cast<double>(axis + 1) * k * deg);
    }
  }
  options.joined_inputs = {pfar};
  try {
    (void)pipeline::load_gyro_input(pa, options);
    FAIL() << "joined files 2.5 s apart";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("imu2_far.csv: only 0 of the 10 rows of " + pa.string()), std::string::npos) << e.what();
  }
}

// A file refused for its header leaves no descriptor open (a fuzzing find: 10 million bad files
// exhausted the process's descriptors).
TEST(Csv, ARefusedFileLeavesNoDescriptorOpen) {
  auto open_descriptors = [] {
    return std::distance(std::filesystem::directory_iterator("/proc/self/fd"), std::filesystem::directory_iterator{});
  };
  const auto bad = write_temp("bad_header.csv", "time,g1\n0,1\n");
  const auto before = open_descriptors();
  for (int k = 0; k < 200; ++k) EXPECT_FALSE(error_of(bad).empty());
  EXPECT_EQ(open_descriptors(), before);
}

// GIVEN a day's worth of 100 Hz stamps with 0.4 ms of jitter (as a host-stamped USB stream has)
// and a gap WHEN the sample period is taken THEN it is the true period to 1e-8, where the median
// interval is off by about sigma / sqrt(n), and the grid places every row on its own slot; stamps
// without jitter keep their median exactly.
TEST(SamplePeriod, JitteredStampsGiveTheTruePeriodAndAGridWithoutCollisions) {
  std::mt19937_64 rng(5);
  std::normal_distribution<double> jitter(0.0, 4e-4);
  GyroTable t;
  t.gyros = 1;
  for (std::size_t k = 0; k < 2'000'000; ++k) {
    if (k == 1000) k += 500;  // a 5 s gap
    t.t_s.push_back(static_cast<double>(k) * 0.01 + jitter(rng));
    t.rate_dps.push_back(0.0);
  }
  const double median = median_period_s(t.t_s), period = t.period_s();
  EXPECT_GT(std::abs(median - 0.01), 1e-8);  // the median alone misses by more
  EXPECT_NEAR(period, 0.01, 1e-10);
  const GyroTable::Grid grid = t.grid(period);
  for (std::size_t r = 1; r < t.samples(); ++r) ASSERT_LT(grid.slot_of(r - 1), grid.slot_of(r)) << r;
  EXPECT_EQ(grid.slots, 2'000'000u);  // the last stamp's slot + 1, the gap's 500 slots empty
  std::vector<double> exact;
  for (std::size_t k = 0; k < 1000; ++k) exact.push_back(static_cast<double>(k) * 0.016);
  EXPECT_EQ(sample_period_s(exact), median_period_s(exact));
}
