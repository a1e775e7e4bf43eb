#pragma once
// The project's one error type. Libraries throw it at their boundaries and never exit; the
// application alone maps its kind to an exit code (README.md, "Exit codes"). Any other
// exception reaching the application is a bug (exit 70).
#include <stdexcept>
#include <string>

namespace gyrofuse {

/// What went wrong, so that the application alone can map it to an exit code.
enum class ErrorKind {
  kBadInput,     ///< malformed, inconsistent or absurd data, configuration or parameters (exit 3)
  kLink,         ///< serial port, USB device or link failure; a capture's archive refusing bytes (exit 4)
  kEnvironment,  ///< the machine, not the input: an output that cannot be written, a missing tool,
                 ///< a process that cannot be started, memory exhausted (exit 5)
};

/// Thrown at a library boundary; the message names the file, line, column, key or byte offset.
class Error : public std::runtime_error {
 public:
  Error(ErrorKind kind, const std::string& message) : std::runtime_error(message), kind_(kind) {}
  [[nodiscard]] ErrorKind kind() const { return kind_; }

 private:
  ErrorKind kind_;
};

[[noreturn]] void throw_bad_input(const std::string& message);
[[noreturn]] void throw_environment(const std::string& message);
/// Throws `error` again, of the same kind, as "context: message": how a layer that knows the file
/// or the axis names it in an error from a layer that does not (core).
[[noreturn]] void rethrow_with_context(const Error& error, const std::string& context);

}  // namespace gyrofuse
