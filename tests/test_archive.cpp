// The raw archive: what is written reads back exactly; a torn tail is tolerated and reported.
#include <gtest/gtest.h>

#include <algorithm>
#include <filesystem>
#include <functional>
#include <fstream>
#include <cmath>
#include <limits>
#include <set>
#include <string>
#include <vector>

#include <unistd.h>

#include "gyrofuse/link/archive.hpp"
#include "gyrofuse/link/capture.hpp"
#include "gyrofuse/base/error.hpp"
#include "gyrofuse/pipeline/sample_grid.hpp"
#include "gyrofuse/reports/html.hpp"
#include "emulated_capture.hpp"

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
/// An empty directory for an archive of several volumes; its raw.gfa.
std::filesystem::path fresh_dir(const std::string& name) {
  const auto d = std::filesystem::temp_directory_path() / ("gyrofuse_volumes_" + name);
  std::filesystem::remove_all(d);
  std::filesystem::create_directories(d);
  return d / link::kArchiveName;
}

/// Records 0..count-1 of `size` bytes each, through a writer with `limit`.
void write_records(const std::filesystem::path& first, int count, size_t size, link::VolumeLimit limit,
                   std::function<link::ArchiveWriter::Stamp()> clock = {}) {
  link::ArchiveWriter w(first, std::move(clock), limit);
  for (int k = 0; k < count; ++k) ASSERT_TRUE(w.data(bytes_of(k, size))) << w.write_error();
}

/// Which record (by its first byte's k) each volume holds, from read_archive_volumes.
std::vector<std::vector<int>> records_by_volume(const std::filesystem::path& first, link::ArchiveSummary& summary) {
  std::vector<std::vector<int>> out;
  summary = link::read_archive_volumes(first, [&](const link::ArchiveRecord& r) {
    if (out.size() <= r.volume) out.resize(r.volume + 1);
    out[r.volume].push_back(r.payload[0]);
  });
  return out;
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
// gives the second record 2^64 - 6 ns after the first, with no overflow, in bins that stay
// within their bound.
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
  EXPECT_EQ(d.timeline.records(), 2u);
  EXPECT_DOUBLE_EQ(d.timeline.last_s(), 18446744073.709551610);
  EXPECT_LE(d.timeline.bins().size(), link::LinkTimeline::kMaxBins);
  EXPECT_GE(d.timeline.bin_width_s() * static_cast<double>(d.timeline.bins().size()), d.timeline.last_s());
}

// GIVEN 20,000 s of a link at 10 frames a second, 3 s without a record, a second with 5
// rejected frames and a sequence gap WHEN its records go on a timeline THEN it keeps at most
// kMaxBins bins of a power-of-two width, and each bin's counts and its fewest and most frames
// of a whole second equal those counted second by second.
TEST(LinkTimeline, BinsHoldTheCountsOfTheirSeconds) {
  constexpr std::uint64_t kSeconds = 20000, kOutageFrom = 5000, kOutageTo = 5003, kRejectedAt = 7000, kGapAt = 9000;
  link::LinkTimeline tl;
  std::vector<std::uint64_t> good(kSeconds), rejected(kSeconds), gaps(kSeconds);
  std::uint64_t total_good = 0, total_rejected = 0, total_gaps = 0;
  for (std::uint64_t k = 0; k < 10 * kSeconds; ++k) {
    const std::uint64_t second = k / 10;
    if (second >= kOutageFrom && second < kOutageTo) continue;
    const std::uint64_t bad = second == kRejectedAt && k % 10 < 5 ? 1 : 0;
    const std::uint64_t gap = second == kGapAt && k % 10 == 0 ? 1 : 0;
    total_good += 1 - bad, total_rejected += bad, total_gaps += gap;
    good[second] += 1 - bad, rejected[second] += bad, gaps[second] += gap;
    tl.add(0.1 * static_cast<double>(k) + 0.01, total_good, total_rejected, total_gaps);
  }
  ASSERT_LE(tl.bins().size(), link::LinkTimeline::kMaxBins);
  const auto width = static_cast<std::uint64_t>(tl.bin_width_s());
  EXPECT_EQ(width, 8u);  // the smallest power of two that fits 20,000 s in 4096 bins
  ASSERT_EQ(tl.bins().size(), kSeconds / width);
  for (std::size_t b = 0; b < tl.bins().size(); ++b) {
    const link::LinkTimeline::Bin& bin = tl.bins()[b];
    std::uint64_t g = 0, r = 0, q = 0, fewest = link::LinkTimeline::kNoSecond, most = 0, most_rejected = 0;
    for (std::uint64_t s = b * width; s < (b + 1) * width; ++s) {
      g += good[s], r += rejected[s], q += gaps[s];
      if (s + 1 == kSeconds) continue;  // the last second is never closed: it may be partial
      fewest = std::min(fewest, good[s]);
      most = std::max(most, good[s]);
      most_rejected = std::max(most_rejected, rejected[s]);
    }
    EXPECT_EQ(bin.frames_good, g) << b;
    EXPECT_EQ(bin.frames_rejected, r) << b;
    EXPECT_EQ(bin.sequence_gaps, q) << b;
    EXPECT_EQ(bin.fewest_good_per_s, fewest) << b;
    EXPECT_EQ(bin.most_good_per_s, most) << b;
    EXPECT_EQ(bin.most_rejected_per_s, most_rejected) << b;
  }
  EXPECT_EQ(tl.bins()[kOutageFrom / width].fewest_good_per_s, 0u);
  EXPECT_EQ(tl.bins()[kRejectedAt / width].most_rejected_per_s, 5u);
  EXPECT_EQ(tl.records(), 10 * (kSeconds - (kOutageTo - kOutageFrom)));
}

// GIVEN a writer with a 4 KiB volume limit WHEN 100 records of 100 bytes are written THEN the
// archive is four volumes of at most 4 KiB, each a whole archive, and reading the folder gives
// every record once, in order, with bytes_written the files' total.
TEST(ArchiveVolumes, ASizeLimitSplitsTheArchiveAndTheFolderReadsAsOne) {
  const auto first = fresh_dir("size");
  std::uint64_t written = 0;
  {
    link::ArchiveWriter w(first, {}, {0.0, 4096});
    for (int k = 0; k < 100; ++k) ASSERT_TRUE(w.data(bytes_of(k, 100)));
    written = w.bytes_written();
  }
  const auto volumes = link::archive_volumes(first);
  ASSERT_EQ(volumes.size(), 4u);  // 30 records of 132 bytes after a 16-byte header: 3,976; a 31st would make 4,108
  EXPECT_EQ(volumes[1].filename(), "raw.0001.gfa");
  std::uint64_t total = 0;
  for (const auto& v : volumes) {
    EXPECT_LE(std::filesystem::file_size(v), 4096u) << v;
    total += std::filesystem::file_size(v);
    EXPECT_FALSE(link::read_archive(v, [](const link::ArchiveRecord&) {}).truncated) << v;
  }
  EXPECT_EQ(written, total);
  link::ArchiveSummary s;
  const auto by_volume = records_by_volume(first, s);
  std::vector<int> all;
  for (const auto& v : by_volume) all.insert(all.end(), v.begin(), v.end());
  std::vector<int> expected(100);
  for (int k = 0; k < 100; ++k) expected[static_cast<size_t>(k)] = bytes_of(k, 1)[0];
  EXPECT_EQ(all, expected);
  EXPECT_EQ(s.records, 100u);
  EXPECT_EQ(s.volumes, 4u);
  EXPECT_FALSE(s.truncated);
}

// GIVEN records stamped 10 s apart and a 60 s limit WHEN written THEN each volume spans 60 s of
// receive time: six records.
TEST(ArchiveVolumes, ATimeLimitStartsTheNextVolumeByReceiveTime) {
  const auto first = fresh_dir("time");
  std::int64_t t = 0;
  write_records(first, 20, 50, {60.0, 0}, [&] { return link::ArchiveWriter::Stamp{(t += 10) * 1'000'000'000, 0}; });
  link::ArchiveSummary s;
  const auto by_volume = records_by_volume(first, s);
  ASSERT_EQ(by_volume.size(), 4u);
  EXPECT_EQ(by_volume[0].size(), 6u);
  EXPECT_EQ(by_volume[1].size(), 6u);
  EXPECT_EQ(by_volume[3].size(), 2u);
}

// GIVEN three volumes WHEN the middle one has a corrupt record and the last a bad file header in
// turn THEN the others read whole, the damaged one up to the damage, and the note names the
// volume and the offset.
TEST(ArchiveVolumes, ADamagedVolumeCostsOnlyItsOwnRecords) {
  const auto first = fresh_dir("damaged");
  write_records(first, 90, 100, {0.0, 4096});
  const auto volumes = link::archive_volumes(first);
  ASSERT_EQ(volumes.size(), 3u);
  {
    std::fstream f(volumes[1], std::ios::in | std::ios::out | std::ios::binary);
    f.seekp(16 + 132 * 5 + 60);  // inside the sixth record's payload
    f.put('\x5a');
  }
  link::ArchiveSummary s;
  auto by_volume = records_by_volume(first, s);
  ASSERT_EQ(by_volume.size(), 3u);
  EXPECT_EQ(by_volume[0].size(), 30u);
  EXPECT_EQ(by_volume[1].size(), 5u);
  EXPECT_EQ(by_volume[2].size(), 30u);
  EXPECT_TRUE(s.truncated);
  EXPECT_NE(s.note.find("raw.0001.gfa: offset 676: record CRC mismatch"), std::string::npos) << s.note;
  {
    std::fstream f(volumes[2], std::ios::in | std::ios::out | std::ios::binary);
    f.put('X');
  }
  by_volume = records_by_volume(first, s);
  EXPECT_EQ(by_volume[0].size(), 30u);
  EXPECT_EQ(by_volume.size(), 2u);
  EXPECT_NE(s.note.find("raw.0002.gfa: offset 0: not a gyrofuse raw archive"), std::string::npos) << s.note;
}

// GIVEN an archive of three volumes WHEN a capture goes on in it THEN it appends to the last
// volume; while it writes, a second writer is refused, whichever volume the first one is on.
TEST(ArchiveVolumes, AppendingGoesOnInTheLastVolumeAndTheLockHoldsAcrossVolumes) {
  const auto first = fresh_dir("append");
  write_records(first, 70, 100, {0.0, 4096});
  ASSERT_EQ(link::archive_volumes(first).size(), 3u);
  const auto before = std::filesystem::file_size(link::volume_path(first, 2));
  {
    link::ArchiveWriter w(first, {}, {0.0, 4096});
    EXPECT_EQ(w.volume(), 2u);
    ASSERT_TRUE(w.data(bytes_of(70, 100)));
    EXPECT_EQ(std::filesystem::file_size(link::volume_path(first, 2)), before + 132);
    EXPECT_THROW(link::ArchiveWriter second(first), Error);
  }
  link::ArchiveSummary s;
  (void)records_by_volume(first, s);
  EXPECT_EQ(s.records, 71u);
}

// GIVEN a capture of one volume and the same board captured in 16 KiB volumes WHEN both are
// scanned THEN they decode the same frames, and the report's input identity (SHA-256) is the
// file's own for one volume and covers every volume for several: changing the last one changes it.
TEST(ArchiveVolumes, ACaptureInVolumesDecodesAsOneAndIsIdentifiedByAllOfThem) {
  const auto dir = std::filesystem::temp_directory_path() / "gyrofuse_volumes_capture";
  std::filesystem::remove_all(dir);
  const emulator::EmulatorOptions board = test::preset_board("l3g4200d-array", 60.0);
  test::write_emulated_capture(dir / "one", board);
  test::write_emulated_capture(dir / "split", board, {}, {0.0, 16384});
  const auto volumes = link::archive_volumes(dir / "split" / link::kArchiveName);
  ASSERT_GE(volumes.size(), 5u);
  std::size_t frames_one = 0, frames_split = 0;
  const link::DecodedCapture one = link::scan_capture(dir / "one", [&](const link::ScienceFrame&) { ++frames_one; });
  const link::DecodedCapture split = link::scan_capture(dir / "split", [&](const link::ScienceFrame&) { ++frames_split; });
  EXPECT_EQ(frames_split, frames_one);
  EXPECT_EQ(split.stats.frames_good, one.stats.frames_good);
  EXPECT_EQ(split.stats.frames_rejected_crc + split.stats.frames_rejected_header, 0u);
  EXPECT_EQ(split.archive.volumes, volumes.size());
  const auto one_raw = dir / "one" / link::kArchiveName, split_raw = dir / "split" / link::kArchiveName;
  EXPECT_EQ(reports::input_sha256(one_raw), reports::sha256_file(one_raw));
  const std::string identity = reports::input_sha256(split_raw);
  EXPECT_EQ(identity, reports::sha256_files(volumes));
  EXPECT_NE(identity, reports::sha256_file(split_raw));
  std::ofstream(volumes.back(), std::ios::app) << 'x';
  EXPECT_NE(reports::input_sha256(split_raw), identity);
}

// GIVEN an archive of four volumes WHEN its closed volumes are compressed THEN raw.gfa stays,
// the others become raw.<k>.gfa.zst, the folder reads the same records and the input identity
// is unchanged; while a writer holds the archive, its volume is left alone.
TEST(ArchiveVolumes, CompressedVolumesReadAsTheyAreAndKeepTheIdentity) {
  const auto first = fresh_dir("zstd");
  write_records(first, 100, 100, {0.0, 4096});
  link::ArchiveSummary plain;
  const auto before = records_by_volume(first, plain);
  const std::string identity = reports::input_sha256(first);
  {
    link::ArchiveWriter writing(first, {}, {0.0, 4096});  // a capture that goes on: volume 3 is open
    const auto done = link::compress_closed_volumes(first);
    ASSERT_EQ(done.size(), 2u);
    EXPECT_EQ(done[0].filename(), "raw.0001.gfa.zst");
    EXPECT_TRUE(std::filesystem::exists(link::volume_path(first, 3)));
  }
  ASSERT_EQ(link::compress_closed_volumes(first).size(), 1u);
  const auto volumes = link::archive_volumes(first);
  ASSERT_EQ(volumes.size(), 4u);
  EXPECT_EQ(volumes[0], first);
  for (std::size_t k = 1; k < volumes.size(); ++k) EXPECT_EQ(volumes[k].extension(), ".zst") << volumes[k];
  EXPECT_LT(std::filesystem::file_size(volumes[1]), 4096u / 2);  // the records' bytes repeat with period 256
  link::ArchiveSummary packed;
  EXPECT_EQ(records_by_volume(first, packed), before);
  EXPECT_EQ(packed.records, plain.records);
  EXPECT_FALSE(packed.truncated);
  EXPECT_EQ(reports::input_sha256(first), identity);
}

// GIVEN a compressed volume that is damaged (its last 100 bytes cut off) WHEN read THEN the other
// volumes read whole, and the note names the volume and zstd's reason; a compression that
// stopped before removing the original leaves both, and the original is read.
TEST(ArchiveVolumes, ADamagedCompressedVolumeCostsOnlyItsOwnRecords) {
  const auto first = fresh_dir("zstd_damaged");
  write_records(first, 90, 100, {0.0, 4096});
  const std::filesystem::path copy = link::volume_path(first, 2).string() + ".keep";
  std::filesystem::copy_file(link::volume_path(first, 2), copy);
  ASSERT_EQ(link::compress_closed_volumes(first).size(), 2u);
  const std::filesystem::path packed = link::volume_path(first, 1).string() + ".zst";
  std::filesystem::resize_file(packed, std::filesystem::file_size(packed) - 100);
  link::ArchiveSummary s;
  const auto by_volume = records_by_volume(first, s);
  ASSERT_EQ(by_volume.size(), 3u);
  EXPECT_EQ(by_volume[0].size(), 30u);
  EXPECT_LT(by_volume[1].size(), 30u);
  EXPECT_EQ(by_volume[2].size(), 30u);
  EXPECT_TRUE(s.truncated);
  EXPECT_NE(s.note.find("raw.0001.gfa.zst"), std::string::npos) << s.note;
  std::filesystem::rename(copy, link::volume_path(first, 2));  // as if the removal had not happened
  EXPECT_EQ(link::archive_volumes(first)[2], link::volume_path(first, 2));
}

namespace {

/// Every sample of decode_capture's table read back from the capture's grid at its slot.
void expect_grid_holds_the_table(const std::filesystem::path& dir, std::size_t slots) {
  link::DecodedCapture info;
  const pipeline::SampleGrid grid = pipeline::SampleGrid::from_capture(dir, info);
  const link::DecodedCapture decoded = link::decode_capture(dir);
  const GyroTable& t = decoded.table;
  ASSERT_EQ(grid.slots(), slots);
  ASSERT_EQ(grid.samples(), t.samples());
  std::vector<double> row(static_cast<std::size_t>(t.gyros));
  for (std::size_t k = 0; k < t.samples(); ++k) {
    const auto slot = static_cast<std::size_t>(std::llround((t.t_s[k] - grid.t0_s()) / grid.dt_s()));
    ASSERT_TRUE(grid.present(slot)) << k;
    for (int a = 0; a < 3; ++a) {
      grid.read(slot, a, row.data());
      for (std::size_t i = 0; i < row.size(); ++i) ASSERT_EQ(row[i], t.rate_dps[(k * 3 + static_cast<std::size_t>(a)) * row.size() + i]) << k;
    }
  }
}

}  // namespace

// GIVEN a capture of 700 s WHEN gridded (in one pass, the grid growing) THEN it holds every
// sample decode_capture decodes; GIVEN the same board with 648 s lost after its first two (a jump
// further ahead than two seconds of samples fill, so the grid is read in two passes) THEN the
// same, on 70,000 slots of which the 5,200 received are present.
TEST(ArchiveVolumes, ACapturesGridHoldsEverySampleItDecodes) {
  const auto dir = std::filesystem::temp_directory_path() / ("gyrofuse_grid_capture_" + std::to_string(::getpid()));
  std::filesystem::remove_all(dir);
  const emulator::EmulatorOptions board = test::preset_board("l3g4200d-array", 700.0);
  test::write_emulated_capture(dir / "whole", board);
  expect_grid_holds_the_table(dir / "whole", 70000);
  std::set<int> lost;
  for (int s = 2; s < 650; ++s) lost.insert(s);
  test::write_emulated_capture(dir / "jump", board, lost);
  expect_grid_holds_the_table(dir / "jump", 70000);
  std::filesystem::remove_all(dir);
}
