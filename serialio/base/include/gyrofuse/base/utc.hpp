#pragma once
// ISO-8601 UTC times, "2026-12-23T17:05:00Z", as the captures' meta.json, the reports and the
// command line write them. One parser and one formatter for every layer.
#include <string>
#include <string_view>

namespace gyrofuse {

/// "YYYY-MM-DDTHH:MM:SS[.fff]Z" as seconds since the epoch; NaN when the text is not that form.
[[nodiscard]] double parse_utc_s(std::string_view text);

/// Seconds since the epoch as "YYYY-MM-DDTHH:MM:SSZ" (the whole second at or before it).
[[nodiscard]] std::string format_utc(double epoch_s);

/// The UTC date "YYYY-MM-DD" of a time.
[[nodiscard]] std::string format_utc_date(double epoch_s);

}  // namespace gyrofuse
