#include "gyrofuse/base/error.hpp"

namespace gyrofuse {

void throw_bad_input(const std::string& message) { throw Error(ErrorKind::kBadInput, message); }
void throw_environment(const std::string& message) { throw Error(ErrorKind::kEnvironment, message); }
void rethrow_with_context(const Error& error, const std::string& context) {
  throw Error(error.kind(), context + ": " + error.what());
}

}  // namespace gyrofuse
