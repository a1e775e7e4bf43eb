#pragma once
// nightly --scheduler slurm: one job array of `gyrofuse report` tasks, one per capture that
// needs a report, and one dependent (afterany) job that writes the batch index
// (docs/reports.md, "Nightly on a Slurm cluster").
#include <filesystem>
#include <string>
#include <vector>

#include "gyrofuse/reports/nightly.hpp"

namespace gyrofuse::reports {

/// How the batch is submitted; every field goes to both sbatch calls. sbatch, squeue and sacct
/// are found on $PATH.
struct SlurmOptions {
  std::string partition;                 ///< empty: the cluster's default partition
  std::string time_limit;                ///< per job, Slurm's forms: MM, MM:SS, HH:MM:SS, D-HH[:MM[:SS]]
  std::string mem;                       ///< per job, e.g. 4G; empty: the partition's default
  std::vector<std::string> sbatch_args;  ///< extra sbatch arguments, as given
};

/// Throws Error (bad input) naming the option when a time limit or memory size is not one
/// of the forms sbatch accepts.
void check_slurm_options(const SlurmOptions& options);

/// What was submitted. The plan (REPORTS/.slurm/<stamp>/) holds the request, the tasks' capture
/// names, the task scripts and Slurm's output files.
struct SlurmBatch {
  std::size_t captures = 0, tasks = 0;
  std::size_t in_flight = 0;         ///< left to earlier batches that Slurm still runs or queues
  std::string array_job, index_job;  ///< Slurm job ids; empty when every report was up to date
  std::filesystem::path plan_dir;
};

/// Finds the captures that need a report (as run_nightly does), leaves out those of an earlier
/// batch still in flight, writes the plan and submits the array and the index job; returns
/// without waiting. With nothing to report, writes the index here (unless a batch is in flight:
/// its index job will) and submits nothing.
[[nodiscard]] SlurmBatch submit_nightly_slurm(const NightlyRequest& request, const SlurmOptions& options);

/// One array task: reports the plan's capture `task` into its .partial directory and publishes
/// it as the local batch does; true when a complete report replaced the old one.
bool run_slurm_task(const std::filesystem::path& plan_dir, std::size_t task);

/// The dependent job: every task that left no report is listed with Slurm's state and reason
/// (sacct, else squeue) and the last error of its log; then the index as run_nightly writes it.
/// The outcome is also stored in the plan for wait_for_slurm_batch.
NightlyOutcome finish_slurm_batch(const std::filesystem::path& plan_dir, const std::string& array_job);

/// Waits for the outcome the index job stores last (looked for every 0.25 s) and returns it;
/// polls Slurm meanwhile (0.25 s, growing to 5 s between polls) and throws Error naming the
/// job's state when it ended without one.
[[nodiscard]] NightlyOutcome wait_for_slurm_batch(const SlurmBatch& batch);

}  // namespace gyrofuse::reports
