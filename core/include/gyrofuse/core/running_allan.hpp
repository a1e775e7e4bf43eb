#pragma once
// A running Allan deviation for a live display: push-based, O(log N) memory, exact at every
// octave tau. It is the non-overlapping estimator (IEEE Std 952 Annex C eq. C.2, averaging
// time tau = 2^j tau0): it uses fewer differences than the overlapping one, so its intervals
// are wider, but it can follow a capture of any length while it is being recorded.
#include <cstddef>
#include <vector>

namespace gyrofuse::core {

class RunningAllan {
 public:
  struct Point {
    double tau_s;
    double adev;              ///< same unit as the pushed rates
    std::size_t differences;  ///< squared differences of consecutive tau-averages summed
  };
  /// tau0_s: the sample period. A NaN sample (a gap) restarts every level's averaging, so no
  /// average spans the gap and no difference crosses it.
  explicit RunningAllan(double tau0_s) : tau0_s_(tau0_s) {}
  void push(double rate);
  /// Every octave tau with at least one difference so far, shortest first.
  [[nodiscard]] std::vector<Point> curve() const;
  [[nodiscard]] std::size_t samples() const { return samples_; }

 private:
  /// Octave j: blocks of 2^j samples arrive complete; two of them make one block of j + 1.
  struct Level {
    double previous_mean = 0.0;
    bool has_previous = false;
    double sum_sq = 0.0;  ///< of differences of consecutive block means
    std::size_t differences = 0;
    double half_sum = 0.0;  ///< the first half of the next level's block, waiting for its second
    bool has_half = false;
  };
  void restart();
  double tau0_s_;
  std::vector<Level> levels_;
  std::size_t samples_ = 0;
};

}  // namespace gyrofuse::core
