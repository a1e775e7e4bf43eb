#include "gyrofuse/serialio/error.hpp"

namespace gyrofuse::io {

void throw_bad_input(const std::string& message) { throw Error(ErrorKind::kBadInput, message); }

}  // namespace gyrofuse::io
