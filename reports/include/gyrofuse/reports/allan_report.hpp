#pragma once
// gyrofuse allan: the Allan deviation of every channel of an input, with its noise terms, as
// JSON and optionally CSV (docs/allan.md, "JSON of gyrofuse allan").
#include <filesystem>

#include "gyrofuse/core/allan.hpp"
#include "gyrofuse/formats/csv.hpp"

namespace gyrofuse::reports {

struct AllanRequest {
  std::filesystem::path input;     ///< capture directory or generic CSV
  std::filesystem::path json_out;
  std::filesystem::path csv_out;   ///< empty: none; channel,tau_s,adev_dps,ci_lo_dps,ci_hi_dps,n_windows,edf
  core::TauGrid taus = core::TauGrid::kOctave;
  bool mdev = false, hdev = false;  ///< also the modified Allan and the overlapping Hadamard deviation
  formats::CsvReadOptions csv;
};

/// Throws Error(kBadInput) for an input with under 2 samples or an output that cannot be
/// written.
void write_allan(const AllanRequest& request);

}  // namespace gyrofuse::reports
