#pragma once
// A per-step series in a disk temporary (core::StepTape), for the working series of a step
// over a capture of days: the page cache holds it, and the process's resident memory does not
// grow with it. The file is unlinked from the moment it is made, so nothing is left behind.
#include <cstddef>
#include <filesystem>
#include <memory>
#include <span>

#include "gyrofuse/core/step_series.hpp"

namespace gyrofuse::pipeline {

template <typename T>
class DiskTape final : public core::StepTape<T> {
 public:
  /// `steps` zeroed steps in an unnamed file in `dir`. Error(kEnvironment) naming the folder
  /// when it cannot be made or sized.
  DiskTape(std::size_t steps, const std::filesystem::path& dir = std::filesystem::temp_directory_path());
  ~DiskTape() override;
  DiskTape(const DiskTape&) = delete;
  DiskTape& operator=(const DiskTape&) = delete;

  [[nodiscard]] std::size_t size() const override { return steps_; }
  /// Grows or shrinks the tape to `steps`; new steps read 0. Error(kEnvironment) as above.
  void resize(std::size_t steps);
  /// Error(kEnvironment) naming the folder, the byte offset and the cause on a failed read or
  /// write, and Error(kBadInput) for steps outside the tape.
  void read(std::size_t first, std::span<T> out) const override;
  void write(std::size_t first, std::span<const T> in) override;

 private:
  int fd_ = -1;
  std::size_t steps_ = 0;
  std::filesystem::path dir_;
};

/// core::Tapes that make DiskTapes in `dir` (float and double).
template <typename T>
[[nodiscard]] core::Tapes<T> disk_tapes(const std::filesystem::path& dir = std::filesystem::temp_directory_path());

/// Tapes in memory (core::reused_memory_tape) up to `memory_steps` steps, DiskTapes in `dir`
/// beyond: a working series read many times runs at memory speed while it is short, and costs
/// no memory once it is long. Resident memory then grows with the capture up to that bound,
/// and no further.
template <typename T>
[[nodiscard]] core::Tapes<T> bounded_tapes(std::size_t memory_steps, const std::filesystem::path& dir = std::filesystem::temp_directory_path());

/// The bound of the deviations' integrals: 2^24 steps (128 MiB of doubles, 46 h at 100 Hz).
inline constexpr std::size_t kIntegralMemorySteps = std::size_t{1} << 24;

}  // namespace gyrofuse::pipeline
