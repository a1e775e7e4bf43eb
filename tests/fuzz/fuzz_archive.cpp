// libFuzzer target: a capture directory as `report` and `decode` read it: the raw archive
// (records with their own CRC-32) and the frames inside its data records, through
// decode_capture and SampleGrid::from_capture. Invariants: no crash, hang or sanitizer report;
// only Error(kBadInput) may be thrown; every table row has its width. The custom mutator
// mutates the frames inside the records and recomputes both CRCs most of the time.
#include <unistd.h>
#include <zlib.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>

#include "frame_mutator.hpp"
#include "gyrofuse/link/capture.hpp"
#include "gyrofuse/base/error.hpp"
#include "gyrofuse/pipeline/sample_grid.hpp"

namespace {

namespace fs = std::filesystem;
using namespace gyrofuse;

constexpr char kFileMagic[] = "GYROFUSE-RAW-v1\n";
constexpr size_t kRecordHead = 28;  // magic, type, 3 zero bytes, length, mono_ns, utc_ns (docs/protocol.md)

const fs::path& capture_dir() {
  static const fs::path dir = [] {
    const fs::path d = fs::temp_directory_path() / ("gyrofuse_fuzz_capture_" + std::to_string(::getpid()));
    fs::create_directories(d);
    return d;
  }();
  return dir;
}

/// The input is the archive's records (after the file header).
void check_capture(const std::uint8_t* data, size_t size) {
  {
    std::ofstream out(capture_dir() / link::kArchiveName, std::ios::binary | std::ios::trunc);
    out.write(kFileMagic, 16);
    out.write(reinterpret_cast<const char*>(data), static_cast<std::streamsize>(size));
  }
  try {
    const link::DecodedCapture d = link::decode_capture(capture_dir());
    if (d.table.rate_dps.size() != d.table.samples() * d.table.row_width()) std::abort();
    link::DecodedCapture info;
    const pipeline::SampleGrid g = pipeline::SampleGrid::from_capture(capture_dir(), info);
    if (g.samples() > g.slots()) std::abort();
  } catch (const Error& e) {
    if (e.kind() != ErrorKind::kBadInput) std::abort();
  }
}

std::uint32_t le32(const std::uint8_t* p) { return p[0] | (p[1] << 8) | (p[2] << 16) | (static_cast<std::uint32_t>(p[3]) << 24); }

/// Mutates the frames inside one data record, then fixes its length and CRC-32.
size_t mutate_records(std::uint8_t* data, size_t size, size_t max_size, unsigned seed) {
  std::vector<std::pair<size_t, size_t>> records;  // offset, payload length
  for (size_t o = 0; o + kRecordHead + 4 <= size;) {
    const size_t len = le32(data + o + 8);
    if (le32(data + o) != 0x43524647 || o + kRecordHead + len + 4 > size) break;
    if (data[o + 4] == 1) records.emplace_back(o, len);
    o += kRecordHead + len + 4;
  }
  if (records.empty()) return LLVMFuzzerMutate(data, size, max_size);
  const auto [at, len] = records[seed % records.size()];
  std::vector<std::uint8_t> payload(data + at + kRecordHead, data + at + kRecordHead + len);
  gyrofuse::fuzz::FrameMutator(seed).mutate(payload, max_size - (size - len));
  std::vector<std::uint8_t> out(data, data + at + kRecordHead);
  for (int i = 0; i < 4; ++i) out[at + 8 + static_cast<size_t>(i)] = static_cast<std::uint8_t>(payload.size() >> (8 * i));
  out.insert(out.end(), payload.begin(), payload.end());
  std::uint32_t crc = static_cast<std::uint32_t>(crc32(0L, out.data() + at, static_cast<uInt>(kRecordHead + payload.size())));
  if (seed % 7 == 0) crc ^= 1;  // now and then a torn record
  for (int i = 0; i < 4; ++i) out.push_back(static_cast<std::uint8_t>(crc >> (8 * i)));
  out.insert(out.end(), data + at + kRecordHead + len + 4, data + size);
  if (out.size() > max_size) return LLVMFuzzerMutate(data, size, max_size);
  std::copy(out.begin(), out.end(), data);
  return out.size();
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, size_t size) {
  check_capture(data, size);
  return 0;
}

extern "C" size_t LLVMFuzzerCustomMutator(std::uint8_t* data, size_t size, size_t max_size, unsigned seed) {
  if (seed % 5 == 0) return LLVMFuzzerMutate(data, size, max_size);
  return mutate_records(data, size, max_size, seed);
}
