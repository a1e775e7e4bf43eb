// The installed tree and the Debian package run on their own: installed into a temporary prefix
// and unpacked into an empty root, each runs the demo from another folder to its PASS verdict,
// with every library found and VTK from inside the tree; the bash completion offers every
// command and option that `gyrofuse --help` lists. Needs the build's install rules and cpack
// (tests/CMakeLists.txt passes the build directory).
#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <regex>
#include <set>
#include <sstream>
#include <nlohmann/json.hpp>

#include "process.hpp"

namespace fs = std::filesystem;
using nlohmann::json;
using namespace gyrofuse;

namespace {

fs::path scratch(const std::string& name) {
  const fs::path p = fs::temp_directory_path() / ("gyrofuse_install_" + std::to_string(::getpid()) + "_" + name);
  fs::remove_all(p);
  fs::create_directories(p);
  return p;
}

/// The demo of an installed gyrofuse, run from an unrelated folder: its verdict, and the libraries
/// ldd resolves (every one found, VTK from inside the tree).
void expect_runs_on_its_own(const fs::path& bin, const fs::path& tree, const std::string& name) {
  const test::ShellResult ldd = test::shell("ldd " + bin.string());
  ASSERT_EQ(ldd.code, 0) << ldd.out;
  EXPECT_EQ(ldd.out.find("not found"), std::string::npos) << ldd.out;
  std::istringstream lines(ldd.out);
  int vtk = 0;
  for (std::string line; std::getline(lines, line);)
    if (line.find("libvtk") != std::string::npos) {
      ++vtk;
      EXPECT_NE(line.find(tree.string()), std::string::npos) << line;
    }
  EXPECT_GT(vtk, 10);
  const fs::path out = scratch(name + "_demo");
  const test::ShellResult demo = test::shell("cd / && " + bin.string() + " demo --out " + out.string());
  ASSERT_EQ(demo.code, 0) << demo.out;
  const json s = json::parse(std::ifstream(out / "report" / "summary.json"));
  EXPECT_EQ(s["verdict"]["result"], "PASS");
  EXPECT_NE(s["spec"]["path"].get<std::string>().find(tree.string()), std::string::npos) << s["spec"].dump();
}

}  // namespace

TEST(Install, TheInstalledTreeRunsTheDemoFromAnyPrefix) {
  const fs::path prefix = scratch("prefix");
  const test::ShellResult r = test::shell("cmake --install " + std::string(GYROFUSE_BUILD_DIR) + " --prefix " + prefix.string());
  ASSERT_EQ(r.code, 0) << r.out;
  for (const char* f : {"share/man/man1/gyrofuse.1", "share/bash-completion/completions/gyrofuse", "share/gyrofuse/specs/l3g4200d-board.toml",
                        "share/doc/gyrofuse/README.md", "lib/gyrofuse/libgyrofuse_render.so"})
    EXPECT_TRUE(fs::is_regular_file(prefix / f)) << f;
  expect_runs_on_its_own(prefix / "bin" / "gyrofuse", prefix, "prefix");
}

TEST(Install, TheDebianPackageUnpackedIntoAnEmptyRootRunsTheDemo) {
  const fs::path work = scratch("deb"), root = scratch("deb_root");
  const test::ShellResult pack = test::shell("cpack --config " + std::string(GYROFUSE_BUILD_DIR) + "/CPackConfig.cmake -B " + work.string());
  ASSERT_EQ(pack.code, 0) << pack.out;
  fs::path deb;
  for (const auto& e : fs::directory_iterator(work))
    if (e.path().extension() == ".deb") deb = e.path();
  ASSERT_FALSE(deb.empty()) << pack.out;
  EXPECT_TRUE(std::regex_match(deb.filename().string(), std::regex(R"(gyrofuse_[0-9]+\.[0-9]+\.[0-9]+(\+g[0-9a-f]+)?_amd64\.deb)"))) << deb;
  const test::ShellResult info = test::shell("dpkg-deb -f " + deb.string() + " Depends");
  EXPECT_NE(info.out.find("libosmesa6"), std::string::npos) << info.out;
  EXPECT_EQ(info.out.find("vtk"), std::string::npos) << info.out;  // VTK is inside, no Debian package
  ASSERT_EQ(test::shell("dpkg-deb -x " + deb.string() + " " + root.string()).code, 0);
  expect_runs_on_its_own(root / "usr" / "bin" / "gyrofuse", root, "deb");
}

namespace {

/// The words `gyrofuse ARGS --help` lists: its commands (two-space indented names) or options.
std::set<std::string> listed(const std::string& args, bool commands) {
  const test::ShellResult h = test::shell(std::string(GYROFUSE_EXE) + " " + args + " --help");
  std::set<std::string> out;
  std::istringstream lines(h.out);
  const std::regex option(R"((^|[ ,])(--[a-z][a-z0-9-]*))");
  bool in_commands = false;
  for (std::string line; std::getline(lines, line);) {
    if (line.rfind("Subcommands:", 0) == 0) in_commands = true;
    std::smatch m;
    if (commands && in_commands && std::regex_search(line, m, std::regex(R"(^  ([a-z][a-z-]*) )"))) out.insert(m[1]);
    if (!commands)
      for (std::sregex_iterator it(line.begin(), line.end(), option), end; it != end; ++it)
        if (line.rfind("  -", 0) == 0) out.insert((*it)[2]);
  }
  return out;
}

/// What the completion offers for COMP_WORDS, through bash itself.
std::set<std::string> completed(const fs::path& script, const std::string& words, int cword) {
  const test::ShellResult r = test::shell("bash -c 'source " + script.string() + "; COMP_WORDS=(" + words + "); COMP_CWORD=" +
                                          std::to_string(cword) + "; _gyrofuse; printf \"%s\\n\" \"${COMPREPLY[@]}\"'");
  std::set<std::string> out;
  std::istringstream lines(r.out);
  for (std::string line; std::getline(lines, line);)
    if (!line.empty()) out.insert(line);
  return out;
}

}  // namespace

TEST(Install, TheBashCompletionOffersEveryCommandAndOption) {
  const fs::path script = fs::path(GYROFUSE_BUILD_DIR) / "app" / "gyrofuse.bash";
  const std::set<std::string> commands = listed("", true);
  ASSERT_GT(commands.size(), 10u);
  const std::set<std::string> offered = completed(script, "gyrofuse \"\"", 1);
  for (const std::string& c : commands) EXPECT_TRUE(offered.count(c)) << c;
  for (const std::string& c : commands) {
    const std::set<std::string> options = listed(c, false), given = completed(script, "gyrofuse " + c + " --", 2);
    ASSERT_FALSE(options.empty()) << c;
    for (const std::string& o : options) EXPECT_TRUE(given.count(o)) << c << " " << o;
  }
}
