// gyrofuse: the command line. The only place where errors become exit codes.
#include <fmt/format.h>
#include <malloc.h>

#include <cstdio>
#include <new>
#include <system_error>

#include "app.hpp"
#include "gyrofuse/base/error.hpp"

namespace {

/// The analysis steps allocate and free working series of tens of MB many times over. glibc
/// would map each with mmap and unmap it when freed, and every first touch of a fresh page is a
/// fault the kernel zero-fills: a tenth of identify's time. Freed memory is kept for reuse
/// instead, which costs a day's report about 50 MB of peak memory.
void keep_freed_memory() {
  mallopt(M_MMAP_THRESHOLD, 32 << 20);  // glibc's maximum
  mallopt(M_TRIM_THRESHOLD, 1 << 30);
}

}  // namespace

int main(int argc, char** argv) {
  using namespace gyrofuse::app;
  keep_freed_memory();
  CLI::App app{"gyrofuse: ground support for MEMS gyroscope-array flight boards", "gyrofuse"};
  app.set_version_flag("--version", std::string("gyrofuse ") + kVersion);
  app.require_subcommand(1);
  app.footer(
      "Exit codes: 0 ok, 1 checkout verdict FAIL, 2 usage error, 3 bad input data or configuration, 4 link or "
      "device error, 5 environment (an output that cannot be written, a missing tool, a process that cannot start, "
      "memory exhausted), 70 internal error (a bug: please report it).");
  Runner run;
  add_core_commands(app, run);
  add_link_commands(app, run);
  add_report_commands(app, run);
  add_nightly_command(app, run);
  add_docs_commands(app, run);
  try {
    app.parse(argc, argv);
    return run ? run() : kOk;
  } catch (const CLI::ParseError& e) {
    const int code = app.exit(e);
    return code == 0 ? kOk : kUsage;
  } catch (const gyrofuse::Error& e) {
    std::fprintf(stderr, "gyrofuse: error: %s\n", e.what());
    return exit_code(e.kind());
  } catch (const std::bad_alloc&) {
    std::fprintf(stderr, "gyrofuse: error: out of memory\n");
    return kEnvironment;
  } catch (const std::system_error& e) {  // the operating system refused (filesystem, threads)
    std::fprintf(stderr, "gyrofuse: error: %s\n", e.what());
    return kEnvironment;
  } catch (const std::exception& e) {
    std::fprintf(stderr,
                 "gyrofuse: internal error: %s\nThis is a bug in gyrofuse: please report it with the command line and "
                 "its input.\n",
                 e.what());
    return kInternal;
  }
}
