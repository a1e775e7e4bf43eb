#include "slot_store.hpp"

#include <algorithm>
#include <array>
#include <atomic>
#include <span>

#include "gyrofuse/base/error.hpp"

namespace gyrofuse::pipeline {

namespace {

std::atomic<std::uint64_t> next_store_id{1};

template <typename T>
struct CachedBlock {
  std::uint64_t store = 0;
  std::size_t block = 0;
  std::vector<T> records;
};

}  // namespace

template <typename T>
SlotStore<T>::SlotStore(std::size_t slots, std::size_t width)
    : tape_(std::make_unique<DiskTape<T>>(((slots + kBlockSlots - 1) / kBlockSlots) * kBlockSlots * width)), slots_(slots),
      width_(width), id_(next_store_id++), writing_(kBlockSlots * width, 0), staged_(kStagedSlots * width, 0) {}

template <typename T>
void SlotStore<T>::grow(std::size_t slots) {
  if (slots <= slots_) return;
  const std::size_t blocks = (slots + kBlockSlots - 1) / kBlockSlots;
  if (blocks * kBlockSlots * width_ > tape_->size()) tape_->resize(blocks * kBlockSlots * width_);
  slots_ = slots;
}

template <typename T>
void SlotStore<T>::write(std::size_t slot, const T* record) {
  const std::size_t block = slot / kBlockSlots;
  if (block != writing_block_) {
    flush();
    std::fill(writing_.begin(), writing_.end(), T{0});
    writing_block_ = block;
  }
  const std::size_t group = slot % kBlockSlots / kStagedSlots;
  if (group != staged_group_) {
    unstage();
    staged_group_ = group;
  }
  std::copy_n(record, width_, staged_.begin() + static_cast<std::ptrdiff_t>(slot % kStagedSlots * width_));
}

template <typename T>
void SlotStore<T>::unstage() {
  T* const to = writing_.data() + staged_group_ * kStagedSlots;
  for (std::size_t v = 0; v < width_; ++v)
    for (std::size_t s = 0; s < kStagedSlots; ++s) to[v * kBlockSlots + s] = staged_[s * width_ + v];
  std::fill(staged_.begin(), staged_.end(), T{0});
}

template <typename T>
void SlotStore<T>::flush() {
  if (writing_block_ == kNoBlock) return;
  unstage();
  if (writing_block_ * kBlockSlots < slots_) tape_->write(writing_block_ * kBlockSlots * width_, writing_);
}

template <typename T>
void SlotStore<T>::finish() {
  flush();
  writing_block_ = kNoBlock;
}

template <typename T>
void SlotStore<T>::append(const SlotStore& tail, std::size_t base, std::size_t first) {
  if (base % kBlockSlots != 0 || first < base || tail.width_ != width_) throw_bad_input("slot store: a tail that does not fit");
  finish();
  const std::size_t own_slots = slots_, block_values = kBlockSlots * width_;
  grow(base + tail.slots_);
  std::vector<T> theirs(block_values), mine(block_values);
  for (std::size_t b = 0; b * kBlockSlots < tail.slots_; ++b) {
    tail.tape_->read(b * block_values, theirs);
    if (b == 0 && base < own_slots) {  // the block both hold: this store's slots before `first`
      tape_->read(base * width_, mine);
      for (std::size_t v = 0; v < width_; ++v)
        std::copy_n(mine.begin() + static_cast<std::ptrdiff_t>(v * kBlockSlots), first - base,
                    theirs.begin() + static_cast<std::ptrdiff_t>(v * kBlockSlots));
    }
    tape_->write(base * width_ + b * block_values, theirs);
  }
}

template <typename T>
typename SlotStore<T>::Record SlotStore<T>::record(std::size_t slot) const {
  thread_local std::array<CachedBlock<T>, kCachedBlocks> cache;
  const std::size_t block = slot / kBlockSlots;
  CachedBlock<T>& c = cache[(block + id_) % kCachedBlocks];  // two stores read in turn do not evict each other
  if (c.store != id_ || c.block != block) {
    c.records.resize(kBlockSlots * width_);
    tape_->read(block * kBlockSlots * width_, c.records);
    c.store = id_;
    c.block = block;
  }
  return {c.records.data() + slot % kBlockSlots, kBlockSlots};
}

template <typename T>
void SlotStore<T>::column(std::size_t v, std::size_t first, std::span<T> out) const {
  for (std::size_t done = 0; done < out.size();) {
    const std::size_t slot = first + done, run = std::min(out.size() - done, kBlockSlots - slot % kBlockSlots);
    tape_->read(offset(slot, v), out.subspan(done, run));
    done += run;
  }
}

template class SlotStore<std::int16_t>;
template class SlotStore<double>;

}  // namespace gyrofuse::pipeline
