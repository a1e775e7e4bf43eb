#pragma once
// zstd for closed archive volumes (docs/protocol.md, "Volumes"), internal to link/: a stream
// buffer that decompresses a raw.<k>.gfa.zst as it is read, and the compression itself.
#include <zstd.h>

#include <filesystem>
#include <fstream>
#include <streambuf>
#include <string>
#include <vector>

namespace gyrofuse::link::detail {

inline constexpr const char* kZstdExtension = ".zst";

/// Reads a zstd file as the bytes it holds; a damaged frame ends the stream and leaves error().
class ZstdReadBuf final : public std::streambuf {
 public:
  explicit ZstdReadBuf(const std::filesystem::path& path);
  ~ZstdReadBuf() override;
  ZstdReadBuf(const ZstdReadBuf&) = delete;
  ZstdReadBuf& operator=(const ZstdReadBuf&) = delete;
  [[nodiscard]] bool is_open() const { return file_.is_open(); }
  /// Empty, or zstd's reason the stream ended early.
  [[nodiscard]] const std::string& error() const { return error_; }

 protected:
  int_type underflow() override;

 private:
  std::ifstream file_;
  ZSTD_DStream* stream_ = nullptr;
  std::vector<char> in_, out_;
  ZSTD_inBuffer input_{nullptr, 0, 0};
  std::string error_;
};

/// Writes `source` compressed to `target` (level 3), synced; throws Error(kBadInput) naming the
/// file on any failure, leaving `target` absent.
void compress_file(const std::filesystem::path& source, const std::filesystem::path& target);

}  // namespace gyrofuse::link::detail
