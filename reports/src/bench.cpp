// A bench of several boards: the links captured side by side, the folders named after the
// boards, the reports made in parallel child processes.
#include "gyrofuse/reports/bench.hpp"

#include <fmt/format.h>
#include <sys/resource.h>

#include <algorithm>
#include <chrono>
#include <fstream>
#include <mutex>
#include <set>
#include <thread>
#include <toml++/toml.h>

#include "gyrofuse/base/atomic_file.hpp"
#include "gyrofuse/base/error.hpp"
#include "gyrofuse/reports/nightly.hpp"
#include "gyrofuse/reports/spec.hpp"
#include "nightly_jobs.hpp"

namespace gyrofuse::reports {

namespace {

namespace fs = std::filesystem;
using nlohmann::json;

[[noreturn]] void bench_error(const fs::path& path, const toml::source_region& where, const std::string& what) {
  throw_bad_input(fmt::format("{}:{}: {}", path.string(), where.begin.line, what));
}

std::string string_key(const fs::path& path, const toml::table& board, const char* key) {
  const toml::node* node = board.get(key);
  if (!node) return "";
  if (!node->is_string() || node->as_string()->get().empty()) bench_error(path, node->source(), fmt::format("'{}' must be a non-empty string", key));
  return node->as_string()->get();
}

BenchLink bench_link(const fs::path& path, const toml::table& board) {
  for (const auto& [key, node] : board)
    if (key != "port" && key != "usb" && key != "name" && key != "baud" && key != "spec")
      bench_error(path, node.source(), fmt::format("unknown key '{}' in [[board]] (expected port or usb, name, baud, spec)", key.str()));
  BenchLink l;
  l.port = string_key(path, board, "port");
  l.usb = string_key(path, board, "usb");
  l.name = string_key(path, board, "name");
  if (l.port.empty() == l.usb.empty()) bench_error(path, board.source(), "a [[board]] needs exactly one of 'port' and 'usb'");
  if (const toml::node* baud = board.get("baud")) {
    const auto b = baud->value<std::int64_t>();
    if (!b || *b < 50 || *b > 4000000) bench_error(path, baud->source(), "'baud' must be an integer from 50 to 4000000");
    l.baud = static_cast<int>(*b);
  }
  if (const std::string spec = string_key(path, board, "spec"); !spec.empty()) l.spec = path.parent_path() / spec;
  return l;
}

}  // namespace

std::vector<BenchLink> read_bench(const fs::path& path) {
  toml::table root;
  try {
    root = toml::parse_file(path.string());
  } catch (const toml::parse_error& e) {
    throw_bad_input(fmt::format("{}:{}: invalid TOML: {}", path.string(), e.source().begin.line, e.description()));
  }
  std::vector<BenchLink> links;
  for (const auto& [key, node] : root) {
    if (key != "board") bench_error(path, node.source(), fmt::format("unknown key '{}' (expected [[board]] tables)", key.str()));
    const toml::array* boards = node.as_array();
    if (!boards) bench_error(path, node.source(), "'board' must be [[board]] tables");
    for (const toml::node& b : *boards) {
      if (!b.is_table()) bench_error(path, b.source(), "'board' must be [[board]] tables");
      links.push_back(bench_link(path, *b.as_table()));
    }
  }
  if (links.empty()) throw_bad_input(fmt::format("{}: no [[board]] given", path.string()));
  return links;
}

std::string safe_file_name(const std::string& text) {
  std::string out;
  for (const char c : text) out += std::isalnum(static_cast<unsigned char>(c)) || c == '.' || c == '-' || c == '_' ? c : '_';
  return out.find_first_not_of('.') == std::string::npos ? std::string("board") : out;
}

namespace {

/// `wanted`, or wanted-2, wanted-3, ... whichever is not taken yet; marks it taken.
std::string unique_name(const std::string& wanted, std::set<std::string>& taken) {
  std::string name = wanted;
  for (int k = 2; taken.count(name); ++k) name = fmt::format("{}-{}", wanted, k);
  taken.insert(name);
  return name;
}

std::string default_link_name(const BenchLink& l) {
  if (!l.port.empty()) {
    const std::string file = fs::path(l.port).filename().string();
    return file.empty() ? l.port : file;
  }
  std::string name = "usb-" + l.usb;
  std::replace(name.begin(), name.end(), ':', '-');
  return name;
}

}  // namespace

void name_links(std::vector<BenchLink>& links) {
  std::set<std::string> taken;
  for (BenchLink& l : links) l.name = unique_name(safe_file_name(l.name.empty() ? default_link_name(l) : l.name), taken);
}

SpecChoice choose_spec(const SpecRule& rule, const fs::path& own, const std::optional<link::Housekeeping>& board) {
  if (!own.empty()) return {own, "the bench's spec for this board: " + own.string()};
  if (rule.none) return {{}, "no verdict asked (--spec none)"};
  if (!rule.spec.empty()) return {rule.spec, "--spec " + rule.spec.string()};
  if (!board || board->gyro_part.empty()) return {{}, "no spec given, and the board announced no gyro part"};
  if (const auto found = spec_for_part(rule.shipped_dir, board->gyro_part))
    return {*found, fmt::format("the shipped spec for the board's gyro part {}: {}", board->gyro_part, found->string())};
  return {{}, fmt::format("no spec given, and no shipped spec in {} is for the board's gyro part {}", rule.shipped_dir.string(),
                          board->gyro_part)};
}

std::string BenchBoard::result() const {
  if (summary) return summary->at("verdict").at("result").get<std::string>();
  const bool no_frames = !capture_error.empty() || report_error.find("no science frame") != std::string::npos;
  return no_frames ? "NO FRAMES" : "ERROR";
}

bool BenchResult::any_failed() const {
  return std::any_of(boards.begin(), boards.end(), [](const BenchBoard& b) { return b.result() == "FAIL" || b.result() == "ERROR"; });
}
bool BenchResult::any_without_frames() const {
  return std::any_of(boards.begin(), boards.end(), [](const BenchBoard& b) { return b.result() == "NO FRAMES"; });
}

namespace {

/// The latest status of every link, for the log lines and the live page.
class BenchMonitor {
 public:
  BenchMonitor(const BenchRequest& rq) : rq_(rq), latest_(rq.links.size()), rate_hz_(rq.links.size(), 0.0), frames_(rq.links.size(), 0) {
    for (std::size_t i = 0; i < latest_.size(); ++i) latest_[i].state = "waiting";
    if (rq.live_interval_s) create_output_directory(rq.out_dir / "live");
  }
  void update(std::size_t i, const link::CaptureStatus& s) {
    const std::lock_guard lock(mutex_);
    latest_[i] = s;
  }
  /// Until `done`: the live page every interval, a log line every 10 s.
  void watch(const std::atomic<bool>& done) {
    const double page_s = rq_.live_interval_s.value_or(0.0);
    double next_page = 0.0, next_log = 10.0;
    const auto start = std::chrono::steady_clock::now();
    for (double t = 0.0; !done.load(); t = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count()) {
      if (page_s > 0.0 && t >= next_page) {
        write_page(t - (next_page - page_s));
        next_page = t + page_s;
      }
      if (rq_.log && t >= next_log) {
        log_line(t);
        next_log += 10.0;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(200));
    }
    if (page_s > 0.0) write_page(page_s);
  }

 private:
  void write_page(double since_s) {
    const std::lock_guard lock(mutex_);
    for (std::size_t i = 0; i < latest_.size(); ++i) {
      rate_hz_[i] = since_s > 0.0 ? static_cast<double>(latest_[i].stats.frames_good - frames_[i]) / since_s : 0.0;
      frames_[i] = latest_[i].stats.frames_good;
    }
    write_file_atomically(rq_.out_dir / "live" / "index.html", bench_live_html(rq_.links, latest_, rate_hz_, *rq_.live_interval_s));
  }
  void log_line(double t) {
    const std::lock_guard lock(mutex_);
    std::string line = fmt::format("{:.0f} s", t);
    for (std::size_t i = 0; i < latest_.size(); ++i)
      line += fmt::format(" | {}{}: {} frames, {} CRC fail, {} unplugs", rq_.links[i].name,
                          latest_[i].board_serial.empty() ? "" : " (" + latest_[i].board_serial + ")", latest_[i].stats.frames_good,
                          latest_[i].stats.frames_rejected_crc, latest_[i].unplugs);
    rq_.log(line);
  }
  const BenchRequest& rq_;
  std::mutex mutex_;
  std::vector<link::CaptureStatus> latest_;
  std::vector<double> rate_hz_;
  std::vector<std::uint64_t> frames_;
};

/// User and system CPU time of this process (its threads, not its children), s.
double process_cpu_s() {
  rusage u{};
  ::getrusage(RUSAGE_SELF, &u);
  return static_cast<double>(u.ru_utime.tv_sec + u.ru_stime.tv_sec) + 1e-6 * static_cast<double>(u.ru_utime.tv_usec + u.ru_stime.tv_usec);
}

/// Every link in its own thread, each into OUT/<link name>/capture.
void capture_all(const BenchRequest& rq, std::vector<BenchBoard>& boards) {
  BenchMonitor monitor(rq);
  std::atomic<bool> all_done{false};
  std::vector<std::thread> threads;
  std::vector<link::CaptureOptions> options(boards.size(), rq.capture);
  for (std::size_t i = 0; i < boards.size(); ++i) {
    link::CaptureOptions& co = options[i];
    co.source = rq.sources[i];
    co.out_dir = boards[i].dir / "capture";
    co.tool_version = rq.tool_version;
    co.status = [&monitor, i](const link::CaptureStatus& s) { monitor.update(i, s); };
    threads.emplace_back([&co, &b = boards[i]] {
      try {
        b.capture = link::run_capture(co);
      } catch (const Error& e) {
        b.capture_error = e.what();
      }
    });
  }
  std::thread watcher([&] { monitor.watch(all_done); });
  for (auto& t : threads) t.join();
  all_done = true;
  watcher.join();
}

/// OUT/<link name> becomes OUT/<serial> for each board that announced one (safe as a file
/// name, with a suffix when two announce the same). A folder of that name from an earlier
/// checkout is replaced.
void name_by_serial(std::vector<BenchBoard>& boards, const fs::path& out) {
  std::set<std::string> taken;
  for (const BenchBoard& b : boards) taken.insert(b.link.name);
  for (BenchBoard& b : boards) {
    if (!b.capture.board || b.capture.board->serial.empty()) continue;
    b.serial = b.capture.board->serial;
    taken.erase(b.link.name);
    const std::string name = unique_name(safe_file_name(b.serial), taken);
    if (name == b.link.name) continue;
    fs::remove_all(out / name);
    fs::rename(b.dir, out / name);
    b.dir = out / name;
  }
}

void report_all(const BenchRequest& rq, std::vector<BenchBoard>& boards) {
  std::vector<Job> jobs;
  std::vector<std::size_t> index;
  for (std::size_t i = 0; i < boards.size(); ++i) {
    BenchBoard& b = boards[i];
    b.spec = choose_spec(rq.spec, b.link.spec, b.capture.board);
    if (!b.capture.ever_connected) continue;
    fs::remove_all(b.dir / "report");
    Job job{{rq.gyrofuse_exe.string(), "report", (b.dir / "capture").string(), "--out", (b.dir / "report").string()}, b.dir / "report.log"};
    if (!b.spec.path.empty()) job.argv.insert(job.argv.end(), {"--spec", b.spec.path.string()});
    jobs.push_back(std::move(job));
    index.push_back(i);
  }
  const int parallel = rq.jobs > 0 ? rq.jobs : static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  run_jobs(jobs, parallel, [&](std::size_t j, int code) {
    BenchBoard& b = boards[index[j]];
    std::ifstream in(b.dir / "report" / "summary.json");
    const json summary = in ? json::parse(in, nullptr, false) : json();
    // Everything after reads the verdict without looking again: a summary without one is no report.
    const bool has_verdict = summary.is_object() && summary.contains("verdict") && summary["verdict"].is_object() &&
                             summary["verdict"].contains("result") && summary["verdict"]["result"].is_string();
    if ((code == 0 || code == 1) && has_verdict) b.summary = summary;
    else b.report_error = last_error_line(b.dir / "report.log");
    if (rq.log) rq.log(fmt::format("{}: report {}", b.serial.empty() ? b.link.name : b.serial, b.result()));
  });
}

}  // namespace

BenchResult run_bench(const BenchRequest& rq) {
  for (const BenchLink& l : rq.links)
    if (!l.spec.empty()) (void)read_spec(l.spec);  // a bad spec fails before the capture
  if (!rq.spec.spec.empty()) (void)read_spec(rq.spec.spec);
  create_output_directory(rq.out_dir);
  BenchResult result;
  for (const BenchLink& l : rq.links) {
    BenchBoard b;
    b.link = l;
    b.dir = rq.out_dir / l.name;
    fs::remove_all(b.dir);
    result.boards.push_back(std::move(b));
  }
  const auto start = std::chrono::steady_clock::now();
  const double cpu_before_s = process_cpu_s();
  capture_all(rq, result.boards);
  result.capture_cpu_s = process_cpu_s() - cpu_before_s;
  result.capture_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  name_by_serial(result.boards, rq.out_dir);
  report_all(rq, result.boards);
  write_bench_page(result, rq.out_dir, rq.tool_version);
  return result;
}

}  // namespace gyrofuse::reports
