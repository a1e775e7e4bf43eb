#pragma once
#include <stdexcept>
#include <string>

namespace gyrofuse::io {

/// What went wrong, so that the application alone can map it to an exit code.
enum class ErrorKind {
  kBadInput,  ///< malformed or inconsistent data or configuration (exit 3)
  kLink,      ///< serial port, USB device or link failure (exit 4)
};

/// Thrown at the library boundary; the message names the file, line, column or byte offset.
class Error : public std::runtime_error {
 public:
  Error(ErrorKind kind, const std::string& message) : std::runtime_error(message), kind_(kind) {}
  [[nodiscard]] ErrorKind kind() const { return kind_; }

 private:
  ErrorKind kind_;
};

[[noreturn]] void throw_bad_input(const std::string& message);

}  // namespace gyrofuse::io
