#pragma once
// A value of W lanes at once (GCC's vector extension): the smoother steps up to four series in
// one set of instructions. Every operation is the lane's own IEEE operation, so a lane's result
// does not depend on W or on its neighbours.
#include <cstddef>

/// On x86-64, a loop over lanes is compiled twice, for AVX2 (four lanes per instruction) and for
/// the baseline (two), and the processor's own is chosen at load time; its callees are inlined
/// into it. AVX2 without FMA: every operation rounds as the baseline's does.
#if defined(__x86_64__) && defined(__GNUC__) && !defined(__clang__)
#define GYROFUSE_LANE_LOOP __attribute__((target_clones("avx2", "default"), flatten))
#else
#define GYROFUSE_LANE_LOOP __attribute__((flatten))
#endif

namespace gyrofuse::core::detail {

template <std::size_t W>
struct LaneRegister;
template <>
struct LaneRegister<1> {
  typedef double type __attribute__((vector_size(8)));
};
template <>
struct LaneRegister<2> {
  typedef double type __attribute__((vector_size(16)));
};
template <>
struct LaneRegister<4> {
  typedef double type __attribute__((vector_size(32)));
};

/// Lanes for L series: one, two, or four (the last padded).
template <std::size_t L>
inline constexpr std::size_t kLaneWidth = L <= 2 ? L : 4;

/// Aligned to its whole width whatever the target: the baseline aligns a 32-byte vector to 16
/// only, where the AVX2 loop's aligned loads need 32.
template <std::size_t W>
class alignas(sizeof(typename LaneRegister<W>::type)) Lanes {
 public:
  using Register = typename LaneRegister<W>::type;
  static constexpr std::size_t kWidth = W;

  Lanes() : v_{} {}
  Lanes(double all) : v_(all - Register{}) {}  // NOLINT: a scalar is every lane's value (x - 0 is x, -0 too)
  explicit Lanes(const Register& v) : v_(v) {}

  [[nodiscard]] double operator[](std::size_t lane) const { return v_[lane]; }
  void set(std::size_t lane, double value) { v_[lane] = value; }

  Lanes& operator+=(const Lanes& b) { return v_ += b.v_, *this; }
  Lanes& operator-=(const Lanes& b) { return v_ -= b.v_, *this; }
  Lanes& operator*=(const Lanes& b) { return v_ *= b.v_, *this; }
  friend Lanes operator+(const Lanes& a, const Lanes& b) { return Lanes(a.v_ + b.v_); }
  friend Lanes operator-(const Lanes& a, const Lanes& b) { return Lanes(a.v_ - b.v_); }
  friend Lanes operator*(const Lanes& a, const Lanes& b) { return Lanes(a.v_ * b.v_); }
  friend Lanes operator/(const Lanes& a, const Lanes& b) { return Lanes(a.v_ / b.v_); }

  /// Each lane's `if_finite` where x is finite, else its `otherwise`.
  friend Lanes where_finite(const Lanes& x, const Lanes& if_finite, const Lanes& otherwise) {
    return Lanes((x.v_ - x.v_) == 0.0 ? if_finite.v_ : otherwise.v_);
  }

 private:
  Register v_;
};

}  // namespace gyrofuse::core::detail
