#include "slot_store.hpp"

#include <algorithm>
#include <array>
#include <atomic>
#include <span>

#include "gyrofuse/base/error.hpp"

namespace gyrofuse::pipeline {

namespace {

std::atomic<std::uint64_t> next_store_id{1};

struct CachedBlock {
  std::uint64_t store = 0;
  std::size_t block = 0;
  std::vector<std::int16_t> records;
};

}  // namespace

SlotStore::SlotStore(std::size_t slots, std::size_t width)
    : tape_(std::make_unique<DiskTape<std::int16_t>>(slots * width)), slots_(slots), width_(width), id_(next_store_id++),
      writing_(kBlockSlots * width, 0) {}

void SlotStore::write(std::size_t slot, const std::int16_t* record) {
  const std::size_t block = slot / kBlockSlots;
  if (block != writing_block_) {
    flush();
    std::fill(writing_.begin(), writing_.end(), std::int16_t{0});
    writing_block_ = block;
  }
  std::copy_n(record, width_, writing_.begin() + static_cast<std::ptrdiff_t>((slot % kBlockSlots) * width_));
}

void SlotStore::flush() {
  const std::size_t first = writing_block_ * kBlockSlots;
  if (first >= slots_) return;
  const std::size_t count = std::min(kBlockSlots, slots_ - first);
  tape_->write(first * width_, std::span<const std::int16_t>(writing_.data(), count * width_));
}

void SlotStore::finish() { flush(); }

const std::int16_t* SlotStore::record(std::size_t slot) const {
  thread_local std::array<CachedBlock, kCachedBlocks> cache;
  const std::size_t block = slot / kBlockSlots;
  CachedBlock& c = cache[block % kCachedBlocks];
  if (c.store != id_ || c.block != block) {
    const std::size_t first = block * kBlockSlots, count = std::min(kBlockSlots, slots_ - first);
    c.records.resize(kBlockSlots * width_);
    tape_->read(first * width_, std::span<std::int16_t>(c.records.data(), count * width_));
    c.store = id_;
    c.block = block;
  }
  return c.records.data() + (slot % kBlockSlots) * width_;
}

}  // namespace gyrofuse::pipeline
