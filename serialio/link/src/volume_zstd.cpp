#include "volume_zstd.hpp"

#include <fcntl.h>
#include <fmt/format.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>

#include "gyrofuse/base/error.hpp"

namespace gyrofuse::link::detail {

ZstdReadBuf::ZstdReadBuf(const std::filesystem::path& path)
    : file_(path, std::ios::binary), stream_(ZSTD_createDStream()), in_(ZSTD_DStreamInSize()), out_(ZSTD_DStreamOutSize()) {
  ZSTD_initDStream(stream_);
  input_.src = in_.data();
  setg(out_.data(), out_.data(), out_.data());
}

ZstdReadBuf::~ZstdReadBuf() { ZSTD_freeDStream(stream_); }

ZstdReadBuf::int_type ZstdReadBuf::underflow() {
  while (error_.empty()) {
    if (input_.pos == input_.size) {
      file_.read(in_.data(), static_cast<std::streamsize>(in_.size()));
      input_ = {in_.data(), static_cast<std::size_t>(file_.gcount()), 0};
      if (input_.size == 0) return traits_type::eof();
    }
    ZSTD_outBuffer output{out_.data(), out_.size(), 0};
    const std::size_t rc = ZSTD_decompressStream(stream_, &output, &input_);
    if (ZSTD_isError(rc)) {
      error_ = std::string("zstd: ") + ZSTD_getErrorName(rc);
      return traits_type::eof();
    }
    if (output.pos > 0) {
      setg(out_.data(), out_.data(), out_.data() + output.pos);
      return traits_type::to_int_type(out_[0]);
    }
  }
  return traits_type::eof();
}

namespace {

/// Streams `in` through a compression context into the open descriptor `fd`.
void compress_stream(std::ifstream& in, int fd, const std::filesystem::path& target) {
  ZSTD_CCtx* ctx = ZSTD_createCCtx();
  ZSTD_CCtx_setParameter(ctx, ZSTD_c_compressionLevel, 3);
  std::vector<char> input(ZSTD_CStreamInSize()), output(ZSTD_CStreamOutSize());
  bool last = false;
  while (!last) {
    in.read(input.data(), static_cast<std::streamsize>(input.size()));
    const auto got = static_cast<std::size_t>(in.gcount());
    last = got < input.size();
    ZSTD_inBuffer src{input.data(), got, 0};
    bool finished = false;
    while (!finished) {
      ZSTD_outBuffer dst{output.data(), output.size(), 0};
      const std::size_t rc = ZSTD_compressStream2(ctx, &dst, &src, last ? ZSTD_e_end : ZSTD_e_continue);
      if (ZSTD_isError(rc)) {
        ZSTD_freeCCtx(ctx);
        throw_bad_input(fmt::format("{}: zstd: {}", target.string(), ZSTD_getErrorName(rc)));
      }
      if (::write(fd, output.data(), dst.pos) != static_cast<ssize_t>(dst.pos)) {
        const int err = errno;
        ZSTD_freeCCtx(ctx);
        throw_bad_input(fmt::format("{}: cannot write: {}", target.string(), std::strerror(err)));
      }
      finished = last ? rc == 0 : src.pos == src.size;
    }
  }
  ZSTD_freeCCtx(ctx);
}

}  // namespace

void compress_file(const std::filesystem::path& source, const std::filesystem::path& target) {
  std::ifstream in(source, std::ios::binary);
  if (!in) throw_bad_input(fmt::format("{}: cannot open to compress", source.string()));
  const int fd = ::open(target.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd < 0) throw_bad_input(fmt::format("{}: cannot create: {}", target.string(), std::strerror(errno)));
  try {
    compress_stream(in, fd, target);
    if (::fsync(fd) != 0) throw_bad_input(fmt::format("{}: fsync failed: {}", target.string(), std::strerror(errno)));
  } catch (...) {
    ::close(fd);
    std::filesystem::remove(target);
    throw;
  }
  ::close(fd);
}

}  // namespace gyrofuse::link::detail
