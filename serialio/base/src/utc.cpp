#include "gyrofuse/base/utc.hpp"

#include <cmath>
#include <cstdio>
#include <ctime>

namespace gyrofuse {

double parse_utc_s(std::string_view text) {
  const std::string s(text);
  std::tm tm{};
  int used = 0;
  double second = 0.0;
  if (std::sscanf(s.c_str(), "%4d-%2d-%2dT%2d:%2d:%lf%n", &tm.tm_year, &tm.tm_mon, &tm.tm_mday, &tm.tm_hour, &tm.tm_min, &second,
                  &used) != 6 ||
      s.substr(static_cast<std::size_t>(used)) != "Z" || !(second >= 0.0 && second < 61.0))
    return NAN;
  tm.tm_year -= 1900;
  tm.tm_mon -= 1;
  const double whole = std::floor(second);
  tm.tm_sec = static_cast<int>(whole);
  return static_cast<double>(::timegm(&tm)) + (second - whole);
}

namespace {
std::string format(double epoch_s, const char* layout) {
  const auto t = static_cast<std::time_t>(std::floor(epoch_s));
  std::tm tm{};
  ::gmtime_r(&t, &tm);
  char text[32];
  std::strftime(text, sizeof text, layout, &tm);
  return text;
}
}  // namespace

std::string format_utc(double epoch_s) { return format(epoch_s, "%Y-%m-%dT%H:%M:%SZ"); }

std::string format_utc_date(double epoch_s) { return format(epoch_s, "%Y-%m-%d"); }

}  // namespace gyrofuse
