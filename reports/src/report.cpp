// write_report(): analyse, then the three views, each file under a temporary name first.
#include "gyrofuse/reports/report.hpp"

#include <algorithm>

#include "gyrofuse/base/atomic_file.hpp"

namespace gyrofuse::reports {

std::optional<formats::KalibrSet> kalibr_set(const ReportData& d) {
  if (d.table2.empty()) return std::nullopt;
  std::array<core::NoiseReadings, 3> fused;
  std::vector<std::array<core::NoiseReadings, 3>> gyros(static_cast<std::size_t>(d.model.gyro_count()));
  for (std::size_t a = 0; a < 3; ++a) {
    const std::size_t source = std::min(a, d.table2.size() - 1);  // a one-axis input serves every axis
    const Table2Row* blue = d.row(static_cast<int>(source), VariantId::kBlue);
    if (!blue) return std::nullopt;
    fused[a] = blue->stats.noise;
    for (const Table2Row& r : d.table2[source])
      if (r.kind == RowSource::kGyro && static_cast<std::size_t>(r.gyro) < gyros.size()) gyros[static_cast<std::size_t>(r.gyro)][a] = r.stats.noise;
  }
  const auto has_arw = [](const std::array<core::NoiseReadings, 3>& g) {
    return std::any_of(g.begin(), g.end(), [](const core::NoiseReadings& r) { return r.arw_deg_per_sqrt_h.has_value(); });
  };
  if (!has_arw(fused) || !std::all_of(gyros.begin(), gyros.end(), has_arw)) return std::nullopt;
  return formats::kalibr_set(d.model, fused, gyros);
}

ReportResult write_report(const ReportRequest& rq) {
  const ReportData data = analyse(rq);
  create_output_directory(rq.out_dir);
  if (rq.progress) rq.progress("render", "figures");
  const std::vector<Figure> figures = render_figures(data, rq.out_dir, rq.render_scale);
  if (rq.progress) rq.progress("write", "index.html, summary.json");
  nlohmann::json summary = summary_json(data);
  const std::string html = report_html(data, figures);
  for (const Figure& f : figures) std::filesystem::rename(rq.out_dir / (f.file + ".partial"), rq.out_dir / f.file);
  if (const auto k = kalibr_set(data))
    (void)formats::write_kalibr_imus(rq.out_dir / "imu.yaml", k->fused, k->gyros, 1.0 / data.model.dt_s(), "the report of " + data.input.path);
  write_file_atomically(rq.out_dir / "index.html", html);
  write_file_atomically(rq.out_dir / "summary.json", summary.dump(2) + "\n");
  return {std::move(summary), rq.out_dir / "index.html", data.verdict};
}

}  // namespace gyrofuse::reports
