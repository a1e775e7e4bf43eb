#include <fmt/format.h>
#include <openssl/evp.h>

#include <fstream>
#include <memory>
#include <span>
#include <vector>

#include "gyrofuse/reports/html.hpp"
#include "gyrofuse/base/error.hpp"
#include "gyrofuse/link/archive.hpp"
#include "gyrofuse/link/capture.hpp"

namespace gyrofuse::reports {

namespace {

/// SHA-256 fed in chunks.
class Sha256 {
 public:
  Sha256() : ctx_(EVP_MD_CTX_new(), &EVP_MD_CTX_free) {
    if (!ctx_ || EVP_DigestInit_ex(ctx_.get(), EVP_sha256(), nullptr) != 1) throw std::runtime_error("SHA-256 is not available from OpenSSL");
  }
  void add(std::span<const char> bytes) { EVP_DigestUpdate(ctx_.get(), bytes.data(), bytes.size()); }
  void add_file(const std::filesystem::path& path) {
    std::ifstream in(path, std::ios::binary);
    if (!in) throw_bad_input(fmt::format("{}: cannot open for hashing", path.string()));
    std::vector<char> buf(1 << 16);
    while (in) {
      in.read(buf.data(), static_cast<std::streamsize>(buf.size()));
      if (in.gcount() > 0) add(std::span<const char>(buf.data(), static_cast<std::size_t>(in.gcount())));
    }
  }
  [[nodiscard]] std::string hex() {
    unsigned char digest[EVP_MAX_MD_SIZE];
    unsigned int len = 0;
    EVP_DigestFinal_ex(ctx_.get(), digest, &len);
    std::string out;
    for (unsigned int i = 0; i < len; ++i) out += fmt::format("{:02x}", digest[i]);
    return out;
  }

 private:
  std::unique_ptr<EVP_MD_CTX, decltype(&EVP_MD_CTX_free)> ctx_;
};

}  // namespace

std::string sha256_file(const std::filesystem::path& path) { return sha256_files({path}); }

std::string sha256_files(const std::vector<std::filesystem::path>& paths) {
  Sha256 sha;
  for (const std::filesystem::path& path : paths) sha.add_file(path);
  return sha.hex();
}

std::string input_sha256(const std::filesystem::path& input) {
  if (input.filename() != link::kArchiveName) return sha256_file(input);
  const std::vector<std::filesystem::path> volumes = link::archive_volumes(input);
  if (volumes.empty()) return sha256_file(input);
  Sha256 sha;
  for (const std::filesystem::path& v : volumes) link::read_volume_bytes(v, [&](std::span<const char> chunk) { sha.add(chunk); });
  return sha.hex();
}

}  // namespace gyrofuse::reports
