#pragma once
// Text inside markup: the one escape HTML pages and XML documents (the XTCE export) share.
#include <string>
#include <string_view>

namespace gyrofuse {

/// Escapes text for XML and HTML element content and attribute values (& < > " ').
[[nodiscard]] std::string markup_escape(std::string_view text);

}  // namespace gyrofuse
