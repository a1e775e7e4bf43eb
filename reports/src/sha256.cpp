#include <fmt/format.h>
#include <openssl/evp.h>

#include <fstream>
#include <memory>
#include <vector>

#include "gyrofuse/reports/html.hpp"
#include "gyrofuse/base/error.hpp"
#include "gyrofuse/link/archive.hpp"
#include "gyrofuse/link/capture.hpp"

namespace gyrofuse::reports {

std::string sha256_file(const std::filesystem::path& path) { return sha256_files({path}); }

std::string sha256_files(const std::vector<std::filesystem::path>& paths) {
  std::unique_ptr<EVP_MD_CTX, decltype(&EVP_MD_CTX_free)> ctx(EVP_MD_CTX_new(), &EVP_MD_CTX_free);
  if (!ctx || EVP_DigestInit_ex(ctx.get(), EVP_sha256(), nullptr) != 1)
    throw std::runtime_error("SHA-256 is not available from OpenSSL");
  std::vector<char> buf(1 << 16);
  for (const std::filesystem::path& path : paths) {
    std::ifstream in(path, std::ios::binary);
    if (!in) throw_bad_input(fmt::format("{}: cannot open for hashing", path.string()));
    while (in) {
      in.read(buf.data(), static_cast<std::streamsize>(buf.size()));
      if (in.gcount() > 0) EVP_DigestUpdate(ctx.get(), buf.data(), static_cast<size_t>(in.gcount()));
    }
  }
  unsigned char digest[EVP_MAX_MD_SIZE];
  unsigned int len = 0;
  EVP_DigestFinal_ex(ctx.get(), digest, &len);
  std::string hex;
  for (unsigned int i = 0; i < len; ++i) hex += fmt::format("{:02x}", digest[i]);
  return hex;
}

std::string input_sha256(const std::filesystem::path& input) {
  if (input.filename() != link::kArchiveName) return sha256_file(input);
  const std::vector<std::filesystem::path> volumes = link::archive_volumes(input);
  return volumes.empty() ? sha256_file(input) : sha256_files(volumes);
}

}  // namespace gyrofuse::reports
