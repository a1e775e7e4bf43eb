#include "gyrofuse/reports/html.hpp"

#include "gyrofuse/base/markup.hpp"

namespace gyrofuse::reports {

std::string html_escape(std::string_view text) { return markup_escape(text); }

}  // namespace gyrofuse::reports
