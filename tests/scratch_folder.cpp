// Every test process works in a scratch folder of its own under $TMPDIR, removed when its tests
// end: the inputs, captures and reports the tests write (and the disk temporaries of the
// commands they start, which inherit TMPDIR) do not pile up across runs. A process that
// crashes leaves its folder, named gyrofuse_test_*, for a look.
#include <gtest/gtest.h>

#include <cstdlib>
#include <filesystem>
#include <optional>
#include <stdexcept>
#include <string>
#include <system_error>

namespace {

class ScratchFolder final : public ::testing::Environment {
 public:
  void SetUp() override {
    std::string pattern = (std::filesystem::temp_directory_path() / "gyrofuse_test_XXXXXX").string();
    if (!::mkdtemp(pattern.data())) throw std::runtime_error("cannot make a scratch folder from " + pattern);
    folder_ = pattern;
    if (const char* outer = std::getenv("TMPDIR")) outer_ = outer;
    ::setenv("TMPDIR", folder_.c_str(), 1);
  }
  void TearDown() override {
    if (outer_) ::setenv("TMPDIR", outer_->c_str(), 1);
    else ::unsetenv("TMPDIR");
    std::error_code ignored;
    std::filesystem::remove_all(folder_, ignored);
  }

 private:
  std::filesystem::path folder_;
  std::optional<std::string> outer_;
};

[[maybe_unused]] ::testing::Environment* const kScratch = ::testing::AddGlobalTestEnvironment(new ScratchFolder);

}  // namespace
