// write_report(): analyse, then the three views, each file under a temporary name first.
#include "gyrofuse/reports/report.hpp"

#include <fmt/format.h>

#include <fstream>

#include "gyrofuse/serialio/error.hpp"

namespace gyrofuse::reports {

namespace {

void write_atomically(const std::filesystem::path& path, const std::string& text) {
  const auto tmp = path.string() + ".partial";
  {
    std::ofstream out(tmp, std::ios::binary);
    out << text;
    if (!out) io::throw_bad_input(fmt::format("{}: write failed", tmp));
  }
  std::filesystem::rename(tmp, path);
}

}  // namespace

ReportResult write_report(const ReportRequest& rq) {
  const ReportData data = analyse(rq);
  std::filesystem::create_directories(rq.out_dir);
  if (rq.progress) rq.progress("render", "figures");
  const std::vector<Figure> figures = render_figures(data, rq.out_dir, rq.render_scale);
  if (rq.progress) rq.progress("write", "index.html, summary.json");
  nlohmann::json summary = summary_json(data);
  const std::string html = report_html(data, figures);
  for (const Figure& f : figures) std::filesystem::rename(rq.out_dir / (f.file + ".partial"), rq.out_dir / f.file);
  write_atomically(rq.out_dir / "index.html", html);
  write_atomically(rq.out_dir / "summary.json", summary.dump(2) + "\n");
  return {std::move(summary), rq.out_dir / "index.html", data.verdict};
}

}  // namespace gyrofuse::reports
