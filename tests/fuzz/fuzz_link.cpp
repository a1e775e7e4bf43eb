// libFuzzer target for the two parsers that face untrusted bytes: the streaming decoder and the
// raw-archive reader. The first input byte picks the target; the rest is the input. Invariants
// checked: no crash, no leak, no hang (ASan/UBSan + libFuzzer's timeouts), and the decoder's
// byte classes always add up to the total.
#include <unistd.h>

#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <string>

#include "gyrofuse/serialio/archive.hpp"
#include "gyrofuse/serialio/decoder.hpp"
#include "gyrofuse/serialio/error.hpp"

namespace {

void fuzz_decoder(const std::uint8_t* data, size_t size) {
  gyrofuse::io::Decoder d;
  // Split the input at a data-dependent point so chunk boundaries are fuzzed too.
  const size_t cut = size ? data[0] % (size + 1) : 0;
  d.push({data, cut});
  d.push({data + cut, size - cut});
  d.finish();
  const auto& s = d.stats();
  if (s.bytes_total != s.bytes_in_good_frames + s.bytes_skipped + s.bytes_rejected + s.bytes_truncated || s.bytes_total != size)
    std::abort();
}

void fuzz_archive(const std::uint8_t* data, size_t size) {
  static const std::string path = (std::filesystem::temp_directory_path() / ("gyrofuse_fuzz_" + std::to_string(::getpid()) + ".gfa")).string();
  {
    std::ofstream out(path, std::ios::binary | std::ios::trunc);
    out.write("GYROFUSE-RAW-v1\n", 16);  // a valid header, so the records get fuzzed
    out.write(reinterpret_cast<const char*>(data), static_cast<std::streamsize>(size));
  }
  try {
    std::uint64_t seen = 0;
    (void)gyrofuse::io::read_archive(path, [&](const gyrofuse::io::ArchiveRecord& r) { seen += r.payload.size(); });
    if (seen > size) std::abort();
  } catch (const gyrofuse::io::Error&) {
  }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, size_t size) {
  if (size == 0) return 0;
  if (data[0] & 1) fuzz_archive(data + 1, size - 1);
  else fuzz_decoder(data + 1, size - 1);
  return 0;
}
