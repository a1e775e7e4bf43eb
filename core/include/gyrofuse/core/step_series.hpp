#pragma once
// Per-step series read and written in blocks: the ground smoother's input and its adaptive
// process noise, which a capture of days keeps outside memory (the report puts them in disk
// temporaries, pipeline/disk_tape.hpp). Core holds them in memory and does no IO.
#include <algorithm>
#include <array>
#include <cstddef>
#include <functional>
#include <memory>
#include <span>
#include <vector>

namespace gyrofuse::core {

/// Rows first .. first + count - 1 of N channels, sample-major [j * N + i], into `out` (resized).
using RowBlocks = std::function<void(std::size_t first, std::size_t count, std::vector<double>& out)>;

template <typename T>
class StepReader {
 public:
  virtual ~StepReader() = default;
  [[nodiscard]] virtual std::size_t size() const = 0;
  /// Steps first .. first + out.size() - 1, which must lie within size().
  virtual void read(std::size_t first, std::span<T> out) const = 0;
  /// Steps first .. first + count - 1: in place where the series is in memory, else read into
  /// `buffer` (resized), which the view then points into.
  [[nodiscard]] virtual std::span<const T> view(std::size_t first, std::size_t count, std::vector<T>& buffer) const {
    buffer.resize(count);
    read(first, buffer);
    return buffer;
  }
};

template <typename T>
class StepTape : public StepReader<T> {
 public:
  /// Steps first .. first + in.size() - 1, which must lie within size().
  virtual void write(std::size_t first, std::span<const T> in) = 0;
};

/// A series already in memory, read in place.
template <typename T>
class SpanReader final : public StepReader<T> {
 public:
  explicit SpanReader(std::span<const T> steps) : steps_(steps) {}
  [[nodiscard]] std::size_t size() const override { return steps_.size(); }
  void read(std::size_t first, std::span<T> out) const override {
    const auto part = steps_.subspan(first, out.size());
    std::copy(part.begin(), part.end(), out.begin());
  }
  [[nodiscard]] std::span<const T> view(std::size_t first, std::size_t count, std::vector<T>&) const override {
    return steps_.subspan(first, count);
  }

 private:
  std::span<const T> steps_;
};

template <typename T>
class MemoryTape final : public StepTape<T> {
 public:
  explicit MemoryTape(std::size_t steps) : steps_(steps) {}
  [[nodiscard]] std::size_t size() const override { return steps_.size(); }
  void read(std::size_t first, std::span<T> out) const override {
    const auto part = std::span<const T>(steps_).subspan(first, out.size());
    std::copy(part.begin(), part.end(), out.begin());
  }
  void write(std::size_t first, std::span<const T> in) override {
    std::copy(in.begin(), in.end(), std::span<T>(steps_).subspan(first, in.size()).begin());
  }
  [[nodiscard]] std::span<const T> view(std::size_t first, std::size_t count, std::vector<T>&) const override {
    return std::span<const T>(steps_).subspan(first, count);
  }

 private:
  std::vector<T> steps_;
};

/// Steps first .. first + size - 1 of another series, as a series of their own.
template <typename T>
class StepRange final : public StepReader<T> {
 public:
  StepRange(const StepReader<T>& series, std::size_t first, std::size_t size) : series_(series), first_(first), size_(size) {}
  [[nodiscard]] std::size_t size() const override { return size_; }
  void read(std::size_t first, std::span<T> out) const override { series_.read(first_ + first, out); }
  [[nodiscard]] std::span<const T> view(std::size_t first, std::size_t count, std::vector<T>& buffer) const override {
    return series_.view(first_ + first, count, buffer);
  }

 private:
  const StepReader<T>& series_;
  std::size_t first_, size_;
};

/// fn(k, value) for every step k of a series, in order, read `block` steps at a time.
template <typename T, typename Fn>
void for_each_step(const StepReader<T>& series, Fn fn, std::size_t block = 65536) {
  std::vector<T> buffer;
  for (std::size_t first = 0; first < series.size(); first += block) {
    const std::span<const T> part = series.view(first, std::min(block, series.size() - first), buffer);
    for (std::size_t j = 0; j < part.size(); ++j) fn(first + j, part[j]);
  }
}

namespace detail {

/// fold_steps over one block, in a function of its own: the block read's virtual call clobbers
/// every vector register, and inlined into the loop over blocks the accumulator would live in
/// memory for the whole loop.
template <typename T, typename Acc, typename Fn>
[[gnu::noinline]] Acc fold_block(std::size_t first, std::span<const T> part, Acc acc, Fn& fn) {
  for (std::size_t j = 0; j < part.size(); ++j) acc = fn(acc, first + j, part[j]);
  return acc;
}

}  // namespace detail

/// acc = fn(acc, k, value) for every step k of a series, in order, read `block` steps at a
/// time; returns acc. For sums: they stay in registers, where the references a per-step
/// callback (for_each_step) captures may alias the block as far as the compiler knows, and
/// are stored and reloaded at every step.
template <typename T, typename Acc, typename Fn>
Acc fold_steps(const StepReader<T>& series, Acc acc, Fn fn, std::size_t block = 65536) {
  std::vector<T> buffer;
  for (std::size_t first = 0; first < series.size(); first += block)
    acc = detail::fold_block(first, series.view(first, std::min(block, series.size() - first), buffer), acc, fn);
  return acc;
}

/// Every stride-th of the values offered, from the first: at most `most` of `total` values,
/// spread evenly over them (the sample a median or a histogram of a long series reads).
class EvenSample {
 public:
  EvenSample(std::size_t total, std::size_t most) : stride_(std::max<std::size_t>(1, (total + most - 1) / most)) {}
  /// Whether the value offered now is one of the sample: a count down, not a division per value.
  [[nodiscard]] bool take() {
    if (until_next_ > 0) return --until_next_, false;
    until_next_ = stride_ - 1;
    return true;
  }

 private:
  std::size_t stride_;
  std::size_t until_next_ = 0;
};

/// Makes the tapes of a given length that an algorithm needs for its working series.
template <typename T>
using Tapes = std::function<std::unique_ptr<StepTape<T>>(std::size_t steps)>;
using FloatTapes = Tapes<float>;
using DoubleTapes = Tapes<double>;

/// A series copied to a tape made by `tapes` in one read, for passes that read it several times.
template <typename T>
std::unique_ptr<StepTape<T>> copy_to_tape(const StepReader<T>& series, const Tapes<T>& tapes, std::size_t block = 65536) {
  std::unique_ptr<StepTape<T>> tape = tapes(series.size());
  std::vector<T> buffer;
  for (std::size_t first = 0; first < series.size(); first += block)
    tape->write(first, series.view(first, std::min(block, series.size() - first), buffer));
  return tape;
}

inline std::unique_ptr<StepTape<float>> memory_float_tape(std::size_t steps) { return std::make_unique<MemoryTape<float>>(steps); }
inline std::unique_ptr<StepTape<double>> memory_double_tape(std::size_t steps) { return std::make_unique<MemoryTape<double>>(steps); }

/// A tape over a buffer lent to it by its thread (reused_memory_tape), returned when it ends.
template <typename T>
class LentTape final : public StepTape<T> {
 public:
  LentTape(std::vector<T>& buffer, bool& lent, std::size_t steps) : buffer_(buffer), lent_(lent), steps_(steps) {
    lent_ = true;
    if (buffer_.size() < steps_) buffer_.resize(steps_);
  }
  ~LentTape() override { lent_ = false; }
  LentTape(const LentTape&) = delete;
  LentTape& operator=(const LentTape&) = delete;
  [[nodiscard]] std::size_t size() const override { return steps_; }
  void read(std::size_t first, std::span<T> out) const override {
    const auto part = view(first, out.size(), buffer_);
    std::copy(part.begin(), part.end(), out.begin());
  }
  void write(std::size_t first, std::span<const T> in) override {
    std::copy(in.begin(), in.end(), std::span<T>(buffer_).subspan(first, in.size()).begin());
  }
  [[nodiscard]] std::span<const T> view(std::size_t first, std::size_t count, std::vector<T>&) const override {
    return std::span<const T>(buffer_).subspan(first, count);
  }

 private:
  std::vector<T>& buffer_;
  bool& lent_;
  std::size_t steps_;
};

/// A tape in memory over one of four buffers this thread keeps: a series of 70 MB costs no
/// fresh pages the second time, where first-touching them costs more than an Allan deviation's
/// sums. A buffer is lent to one tape at a time (a fresh MemoryTape when all four are out), and
/// the tape must end on the thread that made it.
template <typename T>
std::unique_ptr<StepTape<T>> reused_memory_tape(std::size_t steps) {
  struct Buffer {
    std::vector<T> steps;
    bool lent = false;
  };
  thread_local std::array<Buffer, 4> pool;
  for (Buffer& b : pool)
    if (!b.lent) return std::make_unique<LentTape<T>>(b.steps, b.lent, steps);
  return std::make_unique<MemoryTape<T>>(steps);
}

}  // namespace gyrofuse::core
