#pragma once
// The steps of a nightly batch that the local pool and the Slurm tasks share.
#include <filesystem>
#include <string>
#include <vector>

#include "gyrofuse/reports/nightly.hpp"

namespace gyrofuse::reports {

/// "CAPTURE@YYYY-MM-DD": the entry of one UTC day of a capture.
[[nodiscard]] std::string day_entry_name(const std::string& capture, const std::string& date);
/// The capture an entry name reports: CAPTURE of a day's entry, else the name itself.
[[nodiscard]] std::string capture_of_entry(const std::string& name);

/// REPORTS/<name>.partial: where a report is written before it replaces REPORTS/<name>.
[[nodiscard]] std::filesystem::path partial_dir(const NightlyEntry& entry);

/// The last line of a report's log that names an error; "report failed" when none does.
[[nodiscard]] std::string last_error_line(const std::filesystem::path& log);

/// The entries of one capture directory under `root`, as find_captures makes them.
[[nodiscard]] std::vector<NightlyEntry> capture_entries(const std::filesystem::path& root, const std::filesystem::path& reports_root,
                                                        const std::filesystem::path& dir);

/// The summary of a day's report made by this tool version for the same window; nullopt when
/// it is missing, partial, unreadable or of another window.
[[nodiscard]] std::optional<nlohmann::json> up_to_date_day_summary(const NightlyEntry& entry, const std::string& tool_version);

/// Reads the up-to-date summaries into `entries`; the indices of those that need a report.
[[nodiscard]] std::vector<std::size_t> entries_to_report(std::vector<NightlyEntry>& entries, const NightlyRequest& request);

/// `gyrofuse report CAPTURE --out REPORTS/<name>.partial [--spec S]`, logged to REPORTS/<name>.log.
[[nodiscard]] Job report_job(const NightlyRequest& request, const NightlyEntry& entry);

/// After a report job: a complete report replaces the old one (summary read back), anything
/// else is removed and the log's last error line becomes the entry's error.
void publish(NightlyEntry& entry, int exit_code);

/// The batch's index (write_nightly_index) and, when asked, its JUnit file.
void write_batch_index(const NightlyRequest& request, const std::vector<NightlyEntry>& entries);

[[nodiscard]] NightlyOutcome count_outcome(const std::vector<NightlyEntry>& entries, std::size_t reported_now);

}  // namespace gyrofuse::reports
