// The raw archive: what is written reads back exactly; a torn tail is tolerated and reported.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <limits>

#include "gyrofuse/link/archive.hpp"
#include "gyrofuse/link/capture.hpp"
#include "gyrofuse/base/error.hpp"

using namespace gyrofuse;

namespace {
std::filesystem::path fresh(const std::string& name) {
  const auto p = std::filesystem::temp_directory_path() / ("gyrofuse_archive_" + name);
  std::filesystem::remove(p);
  return p;
}
std::vector<std::uint8_t> bytes_of(int k, size_t n) {
  std::vector<std::uint8_t> v(n);
  for (size_t i = 0; i < n; ++i) v[i] = static_cast<std::uint8_t>(i * 31 + static_cast<size_t>(k));
  return v;
}

/// CRC-32 (ISO-HDLC, reflected 0xEDB88320) bit by bit: independent of the writer's zlib.
std::uint32_t crc32_bitwise(const std::vector<std::uint8_t>& bytes) {
  std::uint32_t c = 0xFFFFFFFFu;
  for (std::uint8_t b : bytes) {
    c ^= b;
    for (int k = 0; k < 8; ++k) c = (c >> 1) ^ (0xEDB88320u & (0u - (c & 1u)));
  }
  return ~c;
}

/// Rewrites the mono_ns of the record at `offset` (payload of `len` bytes) and its CRC.
void set_mono_ns(const std::filesystem::path& p, std::streamoff offset, size_t len, std::int64_t mono_ns) {
  std::fstream f(p, std::ios::in | std::ios::out | std::ios::binary);
  std::vector<std::uint8_t> rec(28 + len);
  f.seekg(offset);
  f.read(reinterpret_cast<char*>(rec.data()), static_cast<std::streamsize>(rec.size()));
  for (int i = 0; i < 8; ++i) rec[12 + static_cast<size_t>(i)] = static_cast<std::uint8_t>(static_cast<std::uint64_t>(mono_ns) >> (8 * i));
  const std::uint32_t crc = crc32_bitwise(rec);
  for (int i = 0; i < 4; ++i) rec.push_back(static_cast<std::uint8_t>(crc >> (8 * i)));
  f.seekp(offset);
  f.write(reinterpret_cast<const char*>(rec.data()), static_cast<std::streamsize>(rec.size()));
}
}  // namespace

TEST(Archive, RecordsReadBackInOrderWithTimes) {
  const auto p = fresh("rt.gfa");
  {
    link::ArchiveWriter w(p);
    ASSERT_TRUE(w.event("open", "\"port\":\"/dev/ttyUSB0\""));
    for (int k = 0; k < 50; ++k) ASSERT_TRUE(w.data(bytes_of(k, 100 + static_cast<size_t>(k))));
    ASSERT_TRUE(w.event("close"));
  }
  std::vector<std::uint8_t> all, expected;
  for (int k = 0; k < 50; ++k) {
    const auto b = bytes_of(k, 100 + static_cast<size_t>(k));
    expected.insert(expected.end(), b.begin(), b.end());
  }
  std::vector<std::string> events;
  std::int64_t last_mono = 0;
  const link::ArchiveSummary s = link::read_archive(p, [&](const link::ArchiveRecord& r) {
    EXPECT_GE(r.mono_ns, last_mono);
    last_mono = r.mono_ns;
    EXPECT_GT(r.utc_ns, 1'600'000'000LL * 1'000'000'000LL);
    if (r.type == link::RecordType::kData) all.insert(all.end(), r.payload.begin(), r.payload.end());
    else events.emplace_back(r.payload.begin(), r.payload.end());
  });
  EXPECT_FALSE(s.truncated);
  EXPECT_EQ(s.records, 52u);
  EXPECT_EQ(all, expected);
  ASSERT_EQ(events.size(), 2u);
  EXPECT_EQ(events[0], "{\"event\":\"open\",\"port\":\"/dev/ttyUSB0\"}");
}

TEST(Archive, TornTailStopsAtTheLastCompleteRecord) {
  const auto p = fresh("torn.gfa");
  {
    link::ArchiveWriter w(p);
    for (int k = 0; k < 10; ++k) ASSERT_TRUE(w.data(bytes_of(k, 1000)));
  }
  const auto full = std::filesystem::file_size(p);
  for (std::uintmax_t cut : {full - 1, full - 500, full - 1004 - 10}) {
    std::filesystem::resize_file(p, cut);
    std::uint64_t data = 0;
    const link::ArchiveSummary s = link::read_archive(p, [&](const link::ArchiveRecord& r) { data += r.payload.size(); });
    EXPECT_TRUE(s.truncated);
    EXPECT_NE(s.note.find("offset"), std::string::npos);
    EXPECT_EQ(data % 1000, 0u);
    EXPECT_GE(data, 8000u);
  }
}

TEST(Archive, CorruptRecordIsReportedWithItsOffset) {
  const auto p = fresh("bad.gfa");
  {
    link::ArchiveWriter w(p);
    for (int k = 0; k < 3; ++k) ASSERT_TRUE(w.data(bytes_of(k, 64)));
  }
  {
    std::fstream f(p, std::ios::in | std::ios::out | std::ios::binary);
    f.seekp(16 + (28 + 64 + 4) + 40);  // inside the second record's payload
    f.put('\x5a');
  }
  int records = 0;
  const link::ArchiveSummary s = link::read_archive(p, [&](const link::ArchiveRecord&) { ++records; });
  EXPECT_EQ(records, 1);
  EXPECT_TRUE(s.truncated);
  EXPECT_NE(s.note.find("offset 112: record CRC mismatch"), std::string::npos) << s.note;
}

TEST(Archive, NotAnArchiveIsABadInputError) {
  const auto p = fresh("not.gfa");
  std::ofstream(p) << "hello";
  EXPECT_THROW(link::read_archive(p, [](const link::ArchiveRecord&) {}), Error);
  EXPECT_THROW(link::read_archive(fresh("missing.gfa"), [](const link::ArchiveRecord&) {}), Error);
}

TEST(Archive, AppendingContinuesAnExistingArchive) {
  const auto p = fresh("append.gfa");
  ASSERT_TRUE(link::ArchiveWriter(p).data(bytes_of(1, 10)));
  ASSERT_TRUE(link::ArchiveWriter(p).data(bytes_of(2, 10)));
  int records = 0;
  (void)link::read_archive(p, [&](const link::ArchiveRecord&) { ++records; });
  EXPECT_EQ(records, 2);
}

// GIVEN a damaged archive whose two records carry receive times at the ends of the int64 range
// (found by fuzzing: their difference overflowed) WHEN its capture is scanned THEN the timeline
// gives the second record 2^64 - 6 ns after the first, with no overflow.
TEST(Archive, ReceiveTimesAtTheEndsOfTheirRangeGiveAFiniteTimeline) {
  const auto dir = std::filesystem::temp_directory_path() / "gyrofuse_archive_extreme_times";
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  const auto p = dir / link::kArchiveName;
  {
    link::ArchiveWriter w(p);
    for (int k = 0; k < 2; ++k) ASSERT_TRUE(w.data(bytes_of(k, 16)));
  }
  set_mono_ns(p, 16, 16, std::numeric_limits<std::int64_t>::min() + 5);
  set_mono_ns(p, 16 + 28 + 16 + 4, 16, std::numeric_limits<std::int64_t>::max());
  const link::DecodedCapture d = link::scan_capture(dir, [](const link::ScienceFrame&) {});
  ASSERT_EQ(d.timeline.t_s.size(), 2u);
  EXPECT_EQ(d.timeline.t_s[0], 0.0);
  EXPECT_DOUBLE_EQ(d.timeline.t_s[1], 18446744073.709551610);
}
