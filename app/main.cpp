// gyrofuse: the command line. The only place where errors become exit codes.
#include <fmt/format.h>

#include <cstdio>

#include "app.hpp"
#include "gyrofuse/serialio/error.hpp"

int main(int argc, char** argv) {
  using namespace gyrofuse::app;
  CLI::App app{"gyrofuse: ground support for MEMS gyroscope-array flight boards", "gyrofuse"};
  app.set_version_flag("--version", std::string("gyrofuse ") + kVersion);
  app.require_subcommand(1);
  app.footer(
      "Exit codes: 0 ok, 1 checkout verdict FAIL, 2 usage error, 3 bad input data or config, 4 link or device error.");
  Runner run;
  add_core_commands(app, run);
  add_link_commands(app, run);
  add_report_commands(app, run);
  add_nightly_command(app, run);
  try {
    app.parse(argc, argv);
    return run ? run() : kOk;
  } catch (const CLI::ParseError& e) {
    const int code = app.exit(e);
    return code == 0 ? kOk : kUsage;
  } catch (const gyrofuse::io::Error& e) {
    std::fprintf(stderr, "gyrofuse: error: %s\n", e.what());
    return e.kind() == gyrofuse::io::ErrorKind::kLink ? kLinkError : kBadInput;
  } catch (const std::invalid_argument& e) {
    std::fprintf(stderr, "gyrofuse: error: %s\n", e.what());
    return kBadInput;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "gyrofuse: error: %s\n", e.what());
    return kBadInput;
  }
}
