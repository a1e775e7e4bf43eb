// write_report(): analyse, then the three views, each file under a temporary name first.
#include "gyrofuse/reports/report.hpp"

#include "gyrofuse/serialio/atomic_file.hpp"

namespace gyrofuse::reports {

ReportResult write_report(const ReportRequest& rq) {
  const ReportData data = analyse(rq);
  std::filesystem::create_directories(rq.out_dir);
  if (rq.progress) rq.progress("render", "figures");
  const std::vector<Figure> figures = render_figures(data, rq.out_dir, rq.render_scale);
  if (rq.progress) rq.progress("write", "index.html, summary.json");
  nlohmann::json summary = summary_json(data);
  const std::string html = report_html(data, figures);
  for (const Figure& f : figures) std::filesystem::rename(rq.out_dir / (f.file + ".partial"), rq.out_dir / f.file);
  io::write_file_atomically(rq.out_dir / "index.html", html);
  io::write_file_atomically(rq.out_dir / "summary.json", summary.dump(2) + "\n");
  return {std::move(summary), rq.out_dir / "index.html", data.verdict};
}

}  // namespace gyrofuse::reports
