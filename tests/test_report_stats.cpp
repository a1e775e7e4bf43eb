// The report's statistics (reports/statistics.hpp), its metric registry and analyse(), through
// their public headers. Expected values are closed forms or sums computed here independently.
#include <fmt/format.h>
#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <limits>
#include <optional>
#include <random>
#include <set>

#include <unistd.h>

#include "gyrofuse/core/simulator.hpp"
#include "gyrofuse/reports/metrics.hpp"
#include "gyrofuse/reports/nightly.hpp"
#include "gyrofuse/reports/report.hpp"
#include "gyrofuse/reports/statistics.hpp"
#include "gyrofuse/base/error.hpp"
#include "gyrofuse/formats/csv.hpp"
#include "gyrofuse/pipeline/inputs.hpp"
#include "gyrofuse/pipeline/sample_grid.hpp"
#include "model_data.hpp"

using namespace gyrofuse;
using reports::ErrorReference;

namespace {

ErrorReference constant_reference(double rate_dps, size_t slots, size_t settle) {
  ErrorReference r;
  r.constant_dps = rate_dps;
  reports::classify_slots(r, slots, settle);
  return r;
}

}  // namespace

TEST(ReportStats, ConstantReferenceIsStaticAfterTheFiltersSettle) {
  const ErrorReference r = constant_reference(0.5, 20, 5);
  for (size_t k = 0; k < 20; ++k) EXPECT_EQ(r.cls[k], k < 5 ? reports::kUnused : reports::kStatic) << k;
  EXPECT_EQ(r.static_slots(), 15u);
}

TEST(ReportStats, TruthIsDynamicUntilItHasHeldForTheSettleTime) {
  // GIVEN a truth that steps at slot 10 and has a hole at 15
  ErrorReference r;
  r.truth_dps.assign(30, 0.0);
  for (size_t k = 10; k < 30; ++k) r.truth_dps[k] = 20.0;
  r.truth_dps[15] = NAN;
  // WHEN the slots are classified with a 4-slot settle time
  reports::classify_slots(r, 30, 4);
  // THEN slots 4-9 are static, 10-13 dynamic (the filters lag), the hole unused, and the truth
  // must hold again for 4 slots after the hole (a NaN is a change)
  for (size_t k = 0; k < 4; ++k) EXPECT_EQ(r.cls[k], reports::kUnused) << k;
  for (size_t k = 4; k < 10; ++k) EXPECT_EQ(r.cls[k], reports::kStatic) << k;
  for (size_t k = 10; k < 14; ++k) EXPECT_EQ(r.cls[k], reports::kDynamic) << k;
  EXPECT_EQ(r.cls[14], reports::kStatic);
  EXPECT_EQ(r.cls[15], reports::kUnused);
  for (size_t k = 16; k < 20; ++k) EXPECT_EQ(r.cls[k], reports::kDynamic) << k;
  for (size_t k = 20; k < 30; ++k) EXPECT_EQ(r.cls[k], reports::kStatic) << k;
}

TEST(ReportStats, RmsSumsSplitStaticFromDynamicAndPoolOverSeries) {
  ErrorReference r;
  r.truth_dps = {0.0, 0.0, 0.0, 10.0, 10.0, 10.0};
  r.cls = {reports::kUnused, reports::kStatic, reports::kStatic, reports::kDynamic, reports::kDynamic, reports::kStatic};
  const double values[] = {100.0, 3.0, -4.0, 11.0, 7.0, NAN};  // unused and NaN slots do not count
  reports::RmsSums a;
  for (size_t k = 0; k < 6; ++k) a.add(values[k], r, k);
  EXPECT_DOUBLE_EQ(a.rms(reports::kStatic), std::sqrt((9.0 + 16.0) / 2.0));
  EXPECT_DOUBLE_EQ(a.rms(reports::kDynamic), std::sqrt((1.0 + 9.0) / 2.0));
  reports::RmsSums b;  // no dynamic slot: NaN, and pooling skips it
  b.add(2.0, r, 1);
  const std::vector<reports::RmsSums> both = {a, b};
  EXPECT_DOUBLE_EQ(reports::pooled_rms(both, reports::kStatic), std::sqrt((12.5 + 4.0) / 2.0));
  EXPECT_DOUBLE_EQ(reports::pooled_rms(both, reports::kDynamic), a.rms(reports::kDynamic));
  EXPECT_TRUE(std::isnan(b.rms(reports::kDynamic)));
}

TEST(ReportStats, ErrorStatsAreTheSampleBiasAndSigmaOfTheStaticError) {
  const size_t n = 4000;
  const ErrorReference r = constant_reference(1.25, n, 100);
  core::NormalSource normal(99);
  std::vector<double> series(n);
  for (double& v : series) v = 1.25 + 0.03 + 0.2 * normal.next();
  double sum = 0.0, ss = 0.0;
  for (size_t k = 100; k < n; ++k) sum += series[k] - 1.25;
  const double mean = sum / static_cast<double>(n - 100);
  for (size_t k = 100; k < n; ++k) ss += (series[k] - 1.25 - mean) * (series[k] - 1.25 - mean);
  const reports::ErrorStats s = reports::error_stats(series, r, 0.01);
  EXPECT_NEAR(s.bias_dps, mean, 1e-15);
  EXPECT_NEAR(s.sigma_dps, std::sqrt(ss / static_cast<double>(n - 101)), 1e-15);
  // The curve covers the static span only (the unused first 100 slots are trimmed).
  ASSERT_FALSE(s.curve.points.empty());
  EXPECT_DOUBLE_EQ(s.curve.points.front().tau_s, 0.01);
  EXPECT_LE(s.curve.points.back().tau_s, 0.01 * static_cast<double>(n - 100) / 2.0);
  // White noise of sigma 0.2 deg/s at 100 Hz: ARW = sigma sqrt(dt) 60 deg/sqrt(h), within 5 %.
  ASSERT_TRUE(s.noise.arw_deg_per_sqrt_h);
  EXPECT_NEAR(s.noise.arw_deg_per_sqrt_h->value, 0.2 * std::sqrt(0.01) * 60.0, 0.05 * 0.2 * std::sqrt(0.01) * 60.0);
}

TEST(ReportStats, TooFewStaticSamplesGiveNoStatistics) {
  const ErrorReference r = constant_reference(0.0, 5, 3);
  const std::vector<double> series{1.0, 2.0, 3.0, 4.0, 5.0};
  const reports::ErrorStats s = reports::error_stats(series, r, 0.01);
  EXPECT_TRUE(std::isnan(s.bias_dps));
  EXPECT_TRUE(std::isnan(s.sigma_dps));
  EXPECT_TRUE(s.curve.points.empty());
}

TEST(ReportStats, MedianIgnoresMissingValues) {
  EXPECT_DOUBLE_EQ(reports::median_finite({3.0, NAN, 1.0, 2.0}), 2.0);
  EXPECT_DOUBLE_EQ(reports::median_finite({4.0, 1.0, INFINITY, 2.0, 3.0}), 2.5);
  EXPECT_TRUE(std::isnan(reports::median_finite({NAN})));
}

TEST(ReportStats, ShortSeriesPassThroughTheEnvelope) {
  reports::Envelope env(5);
  for (double v : {1.0, std::nan(""), 3.0, 4.0, 5.0}) env.add(v);
  const std::vector<double> out = env.finish();
  ASSERT_EQ(out.size(), 5u);
  EXPECT_TRUE(std::isnan(out[1]));
  EXPECT_EQ(out[4], 5.0);
  const std::vector<double> t = reports::Envelope::times(5, 10.0, 0.5);
  EXPECT_EQ(t, (std::vector<double>{10.0, 10.5, 11.0, 11.5, 12.0}));
}

TEST(ReportStats, LongSeriesKeepEachBucketsMinimumAndMaximum) {
  // GIVEN a series 3 kBuckets long: buckets of 3 samples, with one bucket all NaN
  const size_t slots = 3 * reports::Envelope::kBuckets;
  reports::Envelope env(slots);
  for (size_t k = 0; k < slots; ++k) env.add(k / 3 == 7 ? NAN : std::sin(static_cast<double>(k)));
  const std::vector<double> out = env.finish();
  const std::vector<double> t = reports::Envelope::times(slots, 0.0, 1.0);
  // THEN two points per bucket, at its start and middle, holding its min and max
  ASSERT_EQ(out.size(), 2 * reports::Envelope::kBuckets);
  ASSERT_EQ(t.size(), out.size());
  for (size_t b : {0ul, 100ul, reports::Envelope::kBuckets - 1}) {
    const double s[] = {std::sin(3.0 * b), std::sin(3.0 * b + 1), std::sin(3.0 * b + 2)};
    EXPECT_EQ(out[2 * b], *std::min_element(s, s + 3));
    EXPECT_EQ(out[2 * b + 1], *std::max_element(s, s + 3));
    EXPECT_EQ(t[2 * b], 3.0 * b);
    EXPECT_EQ(t[2 * b + 1], 3.0 * b + 1.5);
  }
  EXPECT_TRUE(std::isnan(out[14]) && std::isnan(out[15]));
}

// GIVEN a week of 1 s outputs at irregular times (every seventh missing) WHEN enveloped THEN
// each bucket gives its minimum and maximum at their own times, in time order, so the largest
// residual of the week survives where it was; a short series passes through as it is.
TEST(ReportStats, TimedEnvelopeKeepsEachBucketsExtremesAtTheirTimes) {
  const std::size_t points = 604800;
  reports::TimedEnvelope env(points);
  std::vector<double> t, v;
  for (std::size_t k = 0; k < points; ++k) {
    if (k % 7 == 3) continue;
    t.push_back(static_cast<double>(k) + 0.25);
    v.push_back(k == 400000 ? 5.0 : std::sin(0.001 * static_cast<double>(k)));
    env.add(t.back(), v.back());
  }
  const reports::TimedEnvelope::Trace out = env.finish();
  const std::size_t bucket = reports::Envelope::bucket_size(points);
  ASSERT_EQ(out.t_s.size(), 2 * ((t.size() + bucket - 1) / bucket));
  ASSERT_LE(out.t_s.size(), 2 * reports::Envelope::kBuckets);
  EXPECT_TRUE(std::is_sorted(out.t_s.begin(), out.t_s.end()));
  for (std::size_t b : {0ul, 1234ul, (t.size() - 1) / bucket}) {
    const auto first = v.begin() + static_cast<std::ptrdiff_t>(b * bucket);
    const auto last = v.begin() + static_cast<std::ptrdiff_t>(std::min(t.size(), (b + 1) * bucket));
    const auto lo = std::min_element(first, last), hi = std::max_element(first, last);
    const bool lo_first = lo < hi;
    EXPECT_EQ(out.v[2 * b], lo_first ? *lo : *hi) << b;
    EXPECT_EQ(out.v[2 * b + 1], lo_first ? *hi : *lo) << b;
    EXPECT_EQ(out.t_s[2 * b], t[static_cast<std::size_t>((lo_first ? lo : hi) - v.begin())]) << b;
  }
  const auto peak = std::max_element(out.v.begin(), out.v.end());
  EXPECT_EQ(*peak, 5.0);
  EXPECT_EQ(out.t_s[static_cast<std::size_t>(peak - out.v.begin())], 400000.25);

  reports::TimedEnvelope few(3);
  few.add(1.0, 2.0);
  few.add(3.0, -1.0);
  const reports::TimedEnvelope::Trace same = few.finish();
  EXPECT_EQ(same.t_s, (std::vector<double>{1.0, 3.0}));
  EXPECT_EQ(same.v, (std::vector<double>{2.0, -1.0}));
}

TEST(MetricRegistry, EveryMetricHasOneIdAUnitAndAMeaning) {
  std::set<std::string_view> ids;
  for (const reports::MetricDef& m : reports::metric_registry()) {
    EXPECT_TRUE(ids.insert(m.id).second) << m.id;
    EXPECT_FALSE(m.unit.empty()) << m.id;
    EXPECT_FALSE(m.meaning.empty()) << m.id;
    EXPECT_EQ(reports::find_metric(m.id), &m);
  }
  EXPECT_EQ(reports::find_metric("no_such_metric"), nullptr);
  // Nightly trends exactly the registry's entries with a trend label.
  size_t labelled = 0;
  for (const auto& m : reports::metric_registry()) labelled += m.trend_label.empty() ? 0 : 1;
  ASSERT_EQ(reports::trend_metrics().size(), labelled);
  for (const auto& t : reports::trend_metrics()) EXPECT_EQ(reports::find_metric(t.key)->trend_label, t.label);
}

TEST(MetricRegistry, AnUnknownMetricInASpecNamesTheLineAndListsTheKnownOnes) {
  const auto path = std::filesystem::temp_directory_path() / "gyrofuse_unknown_metric.toml";
  std::ofstream(path) << "name = \"x\"\n[limits.fused_arw_deg_per_sqrt_h]\nmax = 1\n[limits.arw_typo]\nmax = 2\n";
  try {
    (void)reports::read_spec(path);
    FAIL() << "accepted an unknown metric";
  } catch (const Error& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find(path.string() + ":4"), std::string::npos) << what;
    EXPECT_NE(what.find("arw_typo"), std::string::npos) << what;
    EXPECT_NE(what.find(reports::metric_ids()), std::string::npos) << what;
  }
}

namespace {

/// A 3-axis table of N gyros drawn from the array model, axis a offset by a deg/s.
GyroTable model_table(const core::ArrayModel& m, long steps) {
  GyroTable t;
  t.gyros = m.gyro_count();
  t.axes = 3;
  std::vector<test::ModelData> axes;
  for (int a = 0; a < 3; ++a) axes.push_back(test::draw_from_model(m, steps, 500 + static_cast<std::uint64_t>(a), a));
  for (long k = 0; k < steps; ++k) {
    t.t_s.push_back(static_cast<double>(k) * m.dt_s);
    for (int a = 0; a < 3; ++a)
      for (int i = 0; i < t.gyros; ++i) t.rate_dps.push_back(axes[static_cast<size_t>(a)].samples_dps[static_cast<size_t>(k * t.gyros + i)]);
  }
  return t;
}

}  // namespace

TEST(Analyse, OutcomesAreKeyedByVariantAndMetricsReadThem) {
  core::ArrayModel m;
  m.dt_s = 0.01;
  m.sigma_dps = {0.2, 0.25, 0.3, 0.22};
  m.q_bias_dps2 = {1e-10, 1e-10, 1e-10, 1e-10};
  m.p0_bias_dps2 = {1e-8, 1e-8, 1e-8, 1e-8};
  m.rho_white = 0.0;
  m.q_rate_dps2 = 1e-10;
  m.p0_rate_dps2 = 1e-6;
  const GyroTable table = model_table(m, 6000);
  const auto csv = std::filesystem::temp_directory_path() / "gyrofuse_analyse_input.csv";
  std::ofstream(csv) << "hashed, not read\n";
  reports::ReportRequest rq;
  rq.input = csv;
  rq.samples = pipeline::SampleGrid::from_table(table, m.dt_s);
  rq.model = core::BoardModel::uniform(m);
  rq.model_source = "test";
  const reports::ReportData d = reports::analyse(rq);
  ASSERT_EQ(d.methods.size(), reports::report_variants().size());
  for (size_t i = 0; i < d.methods.size(); ++i) EXPECT_EQ(d.methods[i].id, reports::report_variants()[i].id);
  // The reference precision metric is the worst axis of the kf-sequential row of Table 2.
  double worst = 0.0;
  for (int a = 0; a < 3; ++a) worst = std::max(worst, d.row(a, reports::VariantId::kKfSequential)->stats.sigma_dps);
  EXPECT_EQ(d.metrics.at("fused_rate_precision_dps"), worst);
  // No link and no board output: those metrics do not apply, so they are absent.
  EXPECT_FALSE(d.metrics.contains("crc_failure_rate"));
  EXPECT_FALSE(d.metrics.contains("residual_rms_dps"));
  // The BLUE's static error on a constant rate is the BLUE bound (1 / sum sigma^-2)^0.5, to the
  // 5 % that 5000 samples allow (relative sigma error 1 / sqrt(2 * 5000) = 1 %, 5 sigma).
  double info = 0.0;
  for (double s : m.sigma_dps) info += 1.0 / (s * s);
  EXPECT_NEAR(d.row(0, reports::VariantId::kBlue)->stats.sigma_dps, std::sqrt(1.0 / info), 0.05 * std::sqrt(1.0 / info));
  // summary.json is a view of the same data.
  const nlohmann::json s = reports::summary_json(d);
  EXPECT_EQ(s["metrics"]["fused_rate_precision_dps"]["value"].get<double>(), worst);
  EXPECT_EQ(s["methods"].size() + s["methods_not_run"].size(), d.methods.size());
}

TEST(ReportStats, ClockStatsDescribeTheIntervalsAsTheyArrived) {
  const std::vector<double> t = {0.0, 0.010, 0.021, 0.030, 0.060};  // intervals 10, 11, 9, 30 ms
  const reports::ClockStats c = reports::clock_stats(t);
  EXPECT_EQ(c.intervals, 4u);
  EXPECT_NEAR(c.mean_s, 0.015, 1e-15);
  EXPECT_NEAR(c.max_s, 0.030, 1e-15);
  const double var = (0.005 * 0.005 + 0.004 * 0.004 + 0.006 * 0.006 + 0.015 * 0.015) / 3.0;
  EXPECT_NEAR(c.std_s, std::sqrt(var), 1e-15);
  EXPECT_EQ(c.gaps, 1u);  // over 1.5 x the median period of 10.5 ms
  EXPECT_TRUE(std::isnan(reports::clock_stats(std::vector<double>{1.0}).mean_s));
}

namespace {

/// Two samples of `gyros` three-axis gyros, `span_s` apart.
GyroTable two_samples(int gyros, double span_s) {
  GyroTable t;
  t.gyros = gyros;
  t.axes = 3;
  t.t_s = {0.0, span_s};
  t.rate_dps.assign(2 * t.row_width(), 0.5);
  return t;
}

}  // namespace

// GIVEN two samples 590 s apart WHEN gridded at 100 Hz THEN the 10 min gap allowance takes them
// (59,001 slots); GIVEN two samples 89 s apart with a period of 1 us (found by fuzzing a
// capture: 8.9e7 slots, 4.3 GB of doubles for 2 gyros) THEN the grid is refused before it is
// allocated, with a message naming the span and the period.
TEST(SampleGrid, AGapIsAllowedWithinAValueBudgetAndAnAbsurdPeriodIsRefused) {
  const pipeline::SampleGrid ok = pipeline::SampleGrid::from_table(two_samples(6, 590.0), 0.01);
  EXPECT_EQ(ok.slots(), 59001u);
  EXPECT_EQ(ok.samples(), 2u);
  try {
    (void)pipeline::SampleGrid::from_table(two_samples(2, 89.0), 1e-6);
    ADD_FAILURE() << "a grid of 8.9e7 slots was allocated for 2 samples";
  } catch (const Error& e) {
    EXPECT_EQ(e.kind(), ErrorKind::kBadInput);
    EXPECT_NE(std::string(e.what()).find("the samples span 89 s (89000001 slots of 1e-06 s) but only 2 arrived"), std::string::npos)
        << e.what();
  }
}

// GIVEN static segments that touch, straddle the 4096-slot index and end at the last slot WHEN
// held as a PiecewiseRate THEN every slot reads what a per-slot vector holds, and runs out of
// order are refused.
TEST(ReportStats, PiecewiseRateReadsAsAVectorOfSlots) {
  constexpr std::size_t kSlots = 20000;
  const std::vector<reports::PiecewiseRate::Run> runs{{5, 10, 0.5}, {10, 4100, -0.25}, {4100, 4100, 9.0}, {8191, 8193, 3.0},
                                                      {12000, kSlots, 0.125}};
  std::vector<double> slots(kSlots, NAN);
  for (const auto& r : runs) std::fill(slots.begin() + static_cast<std::ptrdiff_t>(r.first), slots.begin() + static_cast<std::ptrdiff_t>(r.last), r.rate_dps);
  const reports::PiecewiseRate piecewise(kSlots, runs);
  for (std::size_t k = 0; k < kSlots; ++k) {
    if (std::isnan(slots[k])) ASSERT_TRUE(std::isnan(piecewise.at(k))) << k;
    else ASSERT_EQ(piecewise.at(k), slots[k]) << k;
  }
  const std::vector<reports::PiecewiseRate::Run> overlapping{{0, 10, 1.0}, {5, 20, 2.0}};
  EXPECT_THROW(reports::PiecewiseRate(kSlots, overlapping), Error);
  const std::vector<reports::PiecewiseRate::Run> beyond{{0, kSlots + 1, 1.0}};
  EXPECT_THROW(reports::PiecewiseRate(kSlots, beyond), Error);
}

// Runs of every length, from one slot to several index blocks, some crossing the 4096-slot
// index boundaries: each slot reads its own class, and the counts are the runs' lengths.
TEST(ReportStats, SlotClassesReadAsABytePerSlot) {
  std::vector<std::uint8_t> bytes;
  std::mt19937 gen(4);
  std::uniform_int_distribution<int> cls(0, 2), length(1, 9000);
  while (bytes.size() < 60000) bytes.insert(bytes.end(), static_cast<std::size_t>(length(gen) % 3 == 0 ? 1 : length(gen)), static_cast<std::uint8_t>(cls(gen)));
  const reports::SlotClasses classes(bytes);
  ASSERT_EQ(classes.size(), bytes.size());
  for (std::size_t k = 0; k < bytes.size(); ++k) ASSERT_EQ(classes[k], bytes[k]) << k;
  for (std::uint8_t c = 0; c < 3; ++c) EXPECT_EQ(classes.count(c), static_cast<std::size_t>(std::count(bytes.begin(), bytes.end(), c)));
}

namespace {

/// A 3-axis CSV of two gyros, with temperatures and on-board columns, `rows` rows at 100 Hz with
/// the rows of 1000..1499 missing (a telemetry gap).
std::filesystem::path gapped_csv(std::size_t rows) {
  const auto p = std::filesystem::temp_directory_path() / ("gyrofuse_test_grid_" + std::to_string(::getpid()) + ".csv");
  formats::CsvWriter w(p, {"t_s", "g1_x", "g1_y", "g1_z", "g2_x", "g2_y", "g2_z", "temp_c_1", "temp_c_2", "onboard_x", "onboard_y",
                           "onboard_z"});
  for (std::size_t k = 0; k < rows; ++k) {
    if (k >= 1000 && k < 1500) continue;
    const double x = static_cast<double>(k);
    const double row[] = {0.01 * x, std::sin(x), std::cos(x), 0.5, -std::sin(0.3 * x), 0.125, 1e-3 * x, 20.0 + 1e-5 * x, 21.004, 0.1, 0.2,
                          k % 100 == 0 ? 0.3 : std::numeric_limits<double>::quiet_NaN()};
    w.row(row);
  }
  w.close();
  return p;
}

void expect_same_grid(const pipeline::SampleGrid& a, const pipeline::SampleGrid& b) {
  ASSERT_EQ(a.slots(), b.slots());
  ASSERT_EQ(a.samples(), b.samples());
  EXPECT_EQ(a.t0_s(), b.t0_s());
  EXPECT_EQ(a.dt_s(), b.dt_s());
  std::vector<double> ra(2), rb(2);
  for (std::size_t k = 0; k < a.slots(); ++k) {
    ASSERT_EQ(a.present(k), b.present(k)) << k;
    for (int axis = 0; axis < 3; ++axis) {
      a.read(k, axis, ra.data());
      b.read(k, axis, rb.data());
      for (int i = 0; i < 2; ++i) ASSERT_TRUE(ra[i] == rb[i] || (std::isnan(ra[i]) && std::isnan(rb[i]))) << k;
    }
    for (int i = 0; i < 2; ++i) {
      const double ta = a.temperature_c(k, i), tb = b.temperature_c(k, i);
      ASSERT_TRUE(ta == tb || (std::isnan(ta) && std::isnan(tb))) << k;
    }
  }
  ASSERT_EQ(a.onboard().size(), b.onboard().size());
  for (std::size_t j = 0; j < a.onboard().size(); ++j) {
    EXPECT_EQ(a.onboard()[j].slot, b.onboard()[j].slot);
    EXPECT_EQ(a.onboard()[j].rate_dps[0], b.onboard()[j].rate_dps[0]);
  }
}

}  // namespace

// GIVEN a CSV longer than the streaming block, with a gap, temperatures and on-board columns WHEN
// gridded by streaming it through a disk temporary THEN the grid equals the one built from the
// whole table in memory, slot by slot, and with a window the rows the window holds; a header-only
// file is refused naming it.
TEST(SampleGrid, AStreamedCsvEqualsItsTableInMemory) {
  const auto csv = gapped_csv(150000);
  const GyroTable table = formats::read_gyro_csv(csv);
  std::vector<double> t_s;
  expect_same_grid(pipeline::SampleGrid::from_csv(csv, {}, {}, t_s), pipeline::SampleGrid::from_table(table, table.period_s()));
  EXPECT_EQ(t_s, table.t_s);
  link::CaptureWindow window;
  window.from_s = 5.0;
  window.to_s = 900.0;
  GyroTable inside = table;
  inside.t_s.clear();
  inside.rate_dps.clear();
  inside.temperature_c.clear();
  inside.onboard_dps.clear();
  for (std::size_t k = 0; k < table.samples(); ++k) {
    if (!window.holds(table.t_s[k] - table.t_s.front())) continue;
    inside.t_s.push_back(table.t_s[k]);
    inside.rate_dps.insert(inside.rate_dps.end(), table.rate_dps.begin() + static_cast<std::ptrdiff_t>(6 * k),
                           table.rate_dps.begin() + static_cast<std::ptrdiff_t>(6 * k + 6));
    inside.temperature_c.insert(inside.temperature_c.end(), table.temperature_c.begin() + static_cast<std::ptrdiff_t>(2 * k),
                                table.temperature_c.begin() + static_cast<std::ptrdiff_t>(2 * k + 2));
    inside.onboard_dps.insert(inside.onboard_dps.end(), table.onboard_dps.begin() + static_cast<std::ptrdiff_t>(3 * k),
                              table.onboard_dps.begin() + static_cast<std::ptrdiff_t>(3 * k + 3));
  }
  expect_same_grid(pipeline::SampleGrid::from_csv(csv, {}, window, t_s), pipeline::SampleGrid::from_table(inside, inside.period_s()));
  {
    formats::CsvWriter w(csv, {"t_s", "g1"});
    w.close();
  }
  try {
    (void)pipeline::SampleGrid::from_csv(csv, {}, {}, t_s);
    ADD_FAILURE() << "a header-only CSV was gridded";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find(csv.string()), std::string::npos) << e.what();
  }
  std::filesystem::remove(csv);
}

namespace {

/// A 3-axis CSV of two gyros at 100 Hz whose rates are whole counts of 8.75 mdps (a board's
/// counts times its LSB), each row a different pattern of counts; `off` replaces one value.
std::filesystem::path counts_csv(std::size_t rows, std::optional<double> off = std::nullopt) {
  const auto p = std::filesystem::temp_directory_path() / ("gyrofuse_test_counts_" + std::to_string(::getpid()) + ".csv");
  formats::CsvWriter w(p, {"t_s", "g1_x", "g1_y", "g1_z", "g2_x", "g2_y", "g2_z"});
  for (std::size_t k = 0; k < rows; ++k) {
    std::array<double, 7> row{0.01 * static_cast<double>(k)};
    for (std::size_t v = 1; v < row.size(); ++v) row[v] = static_cast<double>(static_cast<long>((k * 37 + v * 101) % 4001) - 2000) * 0.00875;
    if (off && k == rows / 2) row[3] = *off;
    w.row(row);
  }
  w.close();
  return p;
}

}  // namespace

// GIVEN a CSV of whole counts of an LSB WHEN streamed THEN the grid keeps int16 counts of that
// LSB and reads back every value of the file exactly; GIVEN the same file with one value off the
// LSB, and one a count beyond int16's range THEN the grid keeps the values themselves, and reads
// them back exactly too.
TEST(SampleGrid, ACsvOfWholeCountsIsKeptAsCounts) {
  std::vector<double> t_s;
  for (const std::optional<double> off : {std::optional<double>(), std::optional<double>(0.0043), std::optional<double>(40000 * 0.00875)}) {
    const auto csv = counts_csv(70000, off);
    const GyroTable table = formats::read_gyro_csv(csv);
    const pipeline::SampleGrid grid = pipeline::SampleGrid::from_csv(csv, {}, {}, t_s);
    if (off) EXPECT_FALSE(grid.counts_lsb_dps().has_value());
    else EXPECT_EQ(grid.counts_lsb_dps(), std::optional<double>(0.00875));
    expect_same_grid(grid, pipeline::SampleGrid::from_table(table, table.period_s()));
    std::vector<double> row(2);
    grid.read(35000, 2, row.data());  // g1_z, the value `off` replaces
    EXPECT_EQ(row[0], off ? *off : static_cast<double>((35000 * 37 + 3 * 101) % 4001 - 2000) * 0.00875);
    std::filesystem::remove(csv);
  }
}

namespace {

/// A 3-axis CSV of two gyros at 100 Hz beyond GyroCsvReader::kSplitBytes, of whole counts of
/// 8.75 mdps, 1,000 rows missing at its middle. Each time is written to a fixed width, so that
/// a change of times leaves every row where it was; rows from line `step_back_line` on are
/// 20 s earlier (more than the gap), and `off` replaces a value in its last quarter. Each call
/// writes the same file.
std::filesystem::path halves_csv(std::size_t step_back_line, std::optional<double> off = std::nullopt) {
  constexpr std::size_t kRows = 320000;
  const auto p = std::filesystem::temp_directory_path() / ("gyrofuse_test_halves_" + std::to_string(::getpid()) + ".csv");
  std::ofstream out(p);
  out << "t_s,g1_x,g1_y,g1_z,g2_x,g2_y,g2_z\n";
  std::size_t line = 1;
  for (std::size_t k = 0; k < kRows; ++k) {
    if (k >= kRows / 2 - 500 && k < kRows / 2 + 500) continue;
    const std::size_t tick = 200000 + k - (++line >= step_back_line ? 2000 : 0);  // 1980.00 .. 5199.99 s
    out << fmt::format("{}.{:02}", tick / 100, tick % 100);
    for (std::size_t v = 1; v <= 6; ++v) {
      const double rate = k == 3 * kRows / 4 && off ? *off : static_cast<double>(static_cast<long>((k * 37 + v * 101) % 4001) - 2000) * 0.00875;
      out << ',' << fmt::format("{}", rate);
    }
    out << '\n';
  }
  return p;
}

/// The line of the first row that a reader split in half reads second, as GyroCsvReader::split_at
/// finds it: the first line start at or after the file's middle byte.
std::size_t second_half_line(const std::filesystem::path& csv) {
  std::ifstream in(csv, std::ios::binary);
  const std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  const std::size_t start = bytes.find('\n', bytes.size() / 2 - 1) + 1;
  return static_cast<std::size_t>(std::count(bytes.begin(), bytes.begin() + static_cast<std::ptrdiff_t>(start), '\n')) + 1;
}

}  // namespace

// GIVEN a CSV beyond the split size, on a machine where the test may use two processors WHEN
// gridded THEN its halves, parsed at once, place it in one pass on the grid of its table, kept as
// counts, the gap in the middle included; GIVEN a value off the LSB in the second half THEN the
// grid keeps the values themselves, read in two passes; GIVEN times that step back at the first
// row of the second half (each half increasing on its own) THEN the error names that row's line,
// as a read from the top does.
TEST(SampleGrid, ALargeCsvIsParsedAsTwoHalvesAtOnce) {
  std::vector<double> t_s;
  const auto csv = halves_csv(std::numeric_limits<std::size_t>::max());
  if (!formats::GyroCsvReader(csv).split_in_half()) GTEST_SKIP() << "this process may run on one processor only";
  const GyroTable table = formats::read_gyro_csv(csv);
  const pipeline::SampleGrid grid = pipeline::SampleGrid::from_csv(csv, {}, {}, t_s);
  EXPECT_EQ(grid.input_passes(), 1);
  EXPECT_EQ(grid.counts_lsb_dps(), std::optional<double>(0.00875));
  EXPECT_EQ(t_s, table.t_s);
  expect_same_grid(grid, pipeline::SampleGrid::from_table(table, table.period_s()));
  const std::size_t line = second_half_line(csv);

  const auto off = halves_csv(std::numeric_limits<std::size_t>::max(), 0.0043);
  const GyroTable off_table = formats::read_gyro_csv(off);
  const pipeline::SampleGrid off_grid = pipeline::SampleGrid::from_csv(off, {}, {}, t_s);
  EXPECT_EQ(off_grid.input_passes(), 2);
  EXPECT_FALSE(off_grid.counts_lsb_dps().has_value());
  expect_same_grid(off_grid, pipeline::SampleGrid::from_table(off_table, off_table.period_s()));

  const auto back = halves_csv(line);
  ASSERT_EQ(second_half_line(back), line);
  try {
    (void)pipeline::SampleGrid::from_csv(back, {}, {}, t_s);
    ADD_FAILURE() << "a time that steps back was gridded";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find(fmt::format("{}:{}: column 1 (t_s): time", back.string(), line)), std::string::npos) << e.what();
  }
  std::filesystem::remove(back);
}

// GIVEN the golden capture and a generic CSV WHEN each is read by input_grid THEN the capture is
// gridded from its archive, with its decode (link statistics, no table) and no row times, and
// the CSV is streamed, its grid equal to its table's and its rows' times kept for the clock
// statistics; a window applies to both.
TEST(SampleGrid, AnInputIsGriddedAsWhatItIs) {
  const std::filesystem::path capture = std::filesystem::path(GYROFUSE_SOURCE_DIR) / "tests/golden/capture";
  const pipeline::InputGrid from_archive = pipeline::input_grid(capture);
  ASSERT_TRUE(from_archive.capture.has_value());
  EXPECT_GT(from_archive.capture->stats.frames_good, 0u);
  EXPECT_EQ(from_archive.capture->table.samples(), 0u);
  EXPECT_TRUE(from_archive.t_s.empty());
  EXPECT_EQ(from_archive.grid.dt_s(), 0.01);
  link::CaptureWindow first_half;  // of the records' receive times
  first_half.to_s = 0.5 * from_archive.capture->timeline.last_s();
  const std::size_t half = pipeline::input_grid(capture, {}, first_half).grid.samples();
  EXPECT_GT(half, 0u);
  EXPECT_LT(half, from_archive.grid.samples());

  const auto csv = gapped_csv(150000);
  const GyroTable table = formats::read_gyro_csv(csv);
  const pipeline::InputGrid from_file = pipeline::input_grid(csv, {}, {});
  EXPECT_FALSE(from_file.capture.has_value());
  EXPECT_EQ(from_file.t_s, table.t_s);
  expect_same_grid(from_file.grid, pipeline::SampleGrid::from_table(table, table.period_s()));
  link::CaptureWindow window;
  window.from_s = 5.0;
  EXPECT_EQ(pipeline::input_grid(csv, {}, window).t_s.size(),
            static_cast<std::size_t>(std::count_if(table.t_s.begin(), table.t_s.end(), [&](double t) { return window.holds(t - table.t_s.front()); })));
  std::filesystem::remove(csv);
}
