#pragma once
// A capture grid's per-slot records (the counts of every axis and gyro, then each chip's
// temperature, int16) in a disk temporary: written once in slot order, then read through a
// small cache of blocks per thread, so the grid's resident memory does not grow with the
// capture (docs/reports.md, "What each step keeps").
#include <cstddef>
#include <cstdint>
#include <memory>
#include <vector>

#include "gyrofuse/pipeline/disk_tape.hpp"

namespace gyrofuse::pipeline {

class SlotStore {
 public:
  /// `slots` records of `width` values, zero until written.
  SlotStore(std::size_t slots, std::size_t width);
  /// Record `slot`, after every slot written before it (the writer's thread only).
  void write(std::size_t slot, const std::int16_t* record);
  /// Writes what is buffered; reads see every record written before.
  void finish();
  /// Record `slot`, valid until this thread reads another kCachedBlocks blocks of records.
  [[nodiscard]] const std::int16_t* record(std::size_t slot) const;
  [[nodiscard]] std::size_t width() const { return width_; }

  static constexpr std::size_t kBlockSlots = 16384;
  static constexpr std::size_t kCachedBlocks = 8;  ///< per thread, direct-mapped

 private:
  void flush();
  std::unique_ptr<DiskTape<std::int16_t>> tape_;
  std::size_t slots_ = 0, width_ = 0;
  std::uint64_t id_ = 0;  ///< tells the per-thread caches this store from any other
  std::vector<std::int16_t> writing_;
  std::size_t writing_block_ = 0;
};

}  // namespace gyrofuse::pipeline
