#pragma once
// A grid's per-slot records (the samples of every axis and gyro, then each chip's temperature:
// a capture's int16 counts, or a table's doubles) in a disk temporary: written once in slot
// order, then read through a small cache of blocks per thread, so the grid's resident memory
// does not grow with the capture (docs/reports.md, "What each step keeps").
#include <cstddef>
#include <cstdint>
#include <memory>
#include <span>
#include <vector>

#include "gyrofuse/pipeline/disk_tape.hpp"

namespace gyrofuse::pipeline {

/// Each block of kBlockSlots slots is stored value by value (all its slots' value 0, then value
/// 1, ...), so that one value's column is one contiguous read per block.
template <typename T>
class SlotStore {
 public:
  /// One slot's values, `stride` apart in a cached block.
  struct Record {
    const T* first;
    std::size_t stride;
    T operator[](std::size_t v) const { return first[v * stride]; }
  };
  /// `slots` records of `width` values, zero until written.
  SlotStore(std::size_t slots, std::size_t width);
  /// Room for `slots` records, for a store that grows as its slots arrive.
  void grow(std::size_t slots);
  /// Record `slot`, after every slot written before it (the writer's thread only).
  void write(std::size_t slot, const T* record);
  /// Writes what is buffered, and ends the writing: reads see every record.
  void finish();
  /// Appends `tail`'s records as slots base + s (base a multiple of kBlockSlots), after both
  /// stores' writing has ended: this store's records before slot `first`, and tail's from
  /// there on (first >= base). Two writers can so fill the two halves of one grid at once.
  void append(const SlotStore& tail, std::size_t base, std::size_t first);
  /// Record `slot`, valid until this thread reads another kCachedBlocks blocks of records.
  [[nodiscard]] Record record(std::size_t slot) const;
  /// Value v of slots first .. first + out.size() - 1, read straight from the file (a pass
  /// over one channel reads 1 / width of the store).
  void column(std::size_t v, std::size_t first, std::span<T> out) const;
  [[nodiscard]] std::size_t width() const { return width_; }

  static constexpr std::size_t kBlockSlots = 16384;
  static constexpr std::size_t kCachedBlocks = 8;  ///< per thread, direct-mapped

 private:
  void flush();
  /// The staged slots into the block being written, value by value.
  void unstage();
  /// Where value v of slot `slot` lies in the file.
  [[nodiscard]] std::size_t offset(std::size_t slot, std::size_t v) const {
    const std::size_t block = slot / kBlockSlots;
    return (block * width_ + v) * kBlockSlots + slot % kBlockSlots;
  }
  std::unique_ptr<DiskTape<T>> tape_;
  std::size_t slots_ = 0, width_ = 0;
  std::uint64_t id_ = 0;  ///< tells the per-thread caches this store from any other
  // The block being written, and its group of kStagedSlots slots as they come, record by
  // record: a record scattered straight into the block would touch `width` cache lines 32 KB
  // apart, which share a set of L1 and evict each other; a group goes in a value at a time.
  static constexpr std::size_t kStagedSlots = 64;
  static constexpr std::size_t kNoBlock = static_cast<std::size_t>(-1);
  std::vector<T> writing_;
  std::size_t writing_block_ = kNoBlock;
  std::vector<T> staged_;
  std::size_t staged_group_ = 0;
};

extern template class SlotStore<std::int16_t>;
extern template class SlotStore<double>;

}  // namespace gyrofuse::pipeline
