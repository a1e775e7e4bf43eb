// IEEE Std 952-1997 Annex C readings of an Allan curve (docs/allan.md, "IEEE Std 952-1997
// Annex C readings").
#include <Eigen/Cholesky>
#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <functional>
#include <limits>
#include <numbers>
#include <string>

#include "gyrofuse/core/allan.hpp"

namespace gyrofuse::core {

namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();

/// A point as the readings see it: at the longest tau the total deviation where it was
/// computed, else the ADEV.
struct ReadPoint {
  double tau_s, dev, lo, hi, edf;
  bool total;
};

struct Curve {
  std::vector<ReadPoint> p;
  std::vector<double> slope;
};

Curve read_curve(const AllanCurve& c, bool prefer_total) {
  Curve out;
  std::vector<double> tau, dev;
  for (const AllanPoint& a : c.points) {
    const bool total = prefer_total && std::isfinite(a.totdev) && a.totdev > 0.0;
    out.p.push_back(total ? ReadPoint{a.tau_s, a.totdev, a.totdev_ci_lo, a.totdev_ci_hi, a.totdev_edf, true}
                          : ReadPoint{a.tau_s, a.adev, a.ci_lo, a.ci_hi, a.edf, false});
    tau.push_back(a.tau_s);
    dev.push_back(out.p.back().dev);
  }
  out.slope = log_log_slopes(tau, dev);
  return out;
}

/// A line of fixed slope on the log-log plot: dev = value (tau / tau_ref)^slope, in dps.
struct Line {
  double value = 0.0, slope = 0.0, tau_ref = 1.0;
  size_t first = 0, last = 0;  ///< points it was fitted on
  double edf_max = 0.0;
  bool total = false;
  [[nodiscard]] double at(double tau_s) const { return value * std::pow(tau_s / tau_ref, slope); }
};

Line fit_line(const Curve& c, size_t first, size_t last, double slope, double tau_ref) {
  Line l{0.0, slope, tau_ref, first, last, 0.0, false};
  double wsum = 0.0, acc = 0.0;
  for (size_t i = first; i <= last; ++i) {
    acc += c.p[i].edf * (std::log(c.p[i].dev) - slope * std::log(c.p[i].tau_s / tau_ref));
    wsum += c.p[i].edf;
    l.edf_max = std::max(l.edf_max, c.p[i].edf);
    l.total = l.total || c.p[i].total;
  }
  l.value = std::exp(acc / wsum);
  return l;
}

/// The line of slope `target` where it holds: the longest run of points (with `first`, the
/// earliest of two or more) whose local slope is within 0.12 of the target, extended to the
/// neighbours (within [tau_min, tau_max]) whose confidence interval contains the line, where
/// scatter rather than another term bends the local slope.
std::optional<Line> fit_slope(const Curve& c, double target, double tau_ref, double tau_min, double tau_max,
                              bool first = false) {
  constexpr double kTol = 0.12;
  auto allowed = [&](size_t i) { return c.p[i].tau_s >= tau_min && c.p[i].tau_s <= tau_max; };
  auto holds = [&](size_t i) { return std::abs(c.slope[i] - target) <= kTol && allowed(i); };
  size_t best_start = 0, best_len = 0;
  for (size_t i = 0; i < c.p.size();) {
    if (!holds(i)) {
      ++i;
      continue;
    }
    size_t j = i;
    while (j < c.p.size() && holds(j)) ++j;
    if (j - i > best_len && !(first && best_len >= 2)) {
      best_len = j - i;
      best_start = i;
    }
    i = j;
  }
  if (best_len < 2) return std::nullopt;  // one point shows no slope
  size_t lo = best_start, hi = best_start + best_len - 1;
  Line l = fit_line(c, lo, hi, target, tau_ref);
  auto contains = [&](size_t i) {
    const double v = l.at(c.p[i].tau_s);
    return allowed(i) && c.p[i].lo <= v && v <= c.p[i].hi;
  };
  while (true) {
    const bool down = lo > 0 && contains(lo - 1), up = hi + 1 < c.p.size() && contains(hi + 1);
    if (!down && !up) return l;
    lo -= down ? 1 : 0;
    hi += up ? 1 : 0;
    l = fit_line(c, lo, hi, target, tau_ref);
  }
}

/// The same line refitted on its points after subtracting what the other terms contribute
/// there (their AVARs add): the IEEE 952 terms are read on their own, not on their neighbours.
Line refit_without(const Curve& c, const Line& l, const std::function<double(double)>& others_avar) {
  Curve own = c;
  size_t kept = 0;
  for (size_t i = l.first; i <= l.last; ++i) {
    const double rest = c.p[i].dev * c.p[i].dev - others_avar(c.p[i].tau_s);
    own.p[i].edf = rest > 0.0 ? c.p[i].edf : 0.0;
    own.p[i].dev = rest > 0.0 ? std::sqrt(rest) : c.p[i].dev;
    kept += rest > 0.0 ? 1 : 0;
  }
  if (kept == 0) return l;
  Line refit = fit_line(own, l.first, l.last, l.slope, l.tau_ref);
  refit.edf_max = l.edf_max;
  return refit;
}

/// AVAR of the white, quantization and random-walk lines at tau, dps^2.
double line_avar(const std::optional<Line>& q, const std::optional<Line>& n, const std::optional<Line>& k, double tau) {
  double v = 0.0;
  for (const auto& l : {q, n, k})
    if (l) v += std::pow(l->at(tau), 2);
  return v;
}

/// A line's reading with its 1-sigma: the statistical part from the EDF of the run's central
/// point (points on one curve are strongly correlated, so they are not pooled), and half the
/// share of the AVAR that the other terms have at that tau, which bounds how far they can
/// bend the reading.
SlopeReading reading(const Line& l, const Curve& c, double factor, const std::function<double(double)>& others_avar) {
  SlopeReading r;
  r.value = l.value * factor;
  r.tau_lo_s = c.p[l.first].tau_s;
  r.tau_hi_s = c.p[l.last].tau_s;
  r.points = static_cast<int>(l.last - l.first + 1);
  const double centre = std::sqrt(r.tau_lo_s * r.tau_hi_s);
  size_t mid = l.first;
  for (size_t i = l.first; i <= l.last; ++i)
    if (std::abs(std::log(c.p[i].tau_s / centre)) < std::abs(std::log(c.p[mid].tau_s / centre))) mid = i;
  const double statistical = 1.0 / std::sqrt(2.0 * c.p[mid].edf);
  const double neighbours = 0.5 * others_avar(centre) / std::pow(l.at(centre), 2);
  r.rel_uncertainty = std::hypot(statistical, neighbours);
  r.from_total_deviation = l.total;
  return r;
}

/// Where the curve shows its bias-instability floor: a flat run (points lo..hi) that counts as a
/// floor, or only its minimum (imin) that bounds B, or nothing (note says why).
struct Floor {
  size_t lo = 0, hi = 0, imin = 0;
  bool seen = false, bound = false;
  std::string note;
};

/// C.3: the flat region is the longest run of points with |slope| <= 0.25 and EDF >= 5 between
/// the white and random-walk lines; it counts as a floor only where at least two of its points
/// lie significantly above those lines. Where the lines meet at a minimum with no such floor,
/// the minimum bounds B from above.
Floor find_floor(const Curve& c, const std::optional<Line>& q, const std::optional<Line>& n, const std::optional<Line>& k,
                 double after_arw, double before_rrw) {
  const auto& p = c.p;
  auto flat = [&](size_t i) {
    return std::abs(c.slope[i]) <= 0.25 && p[i].edf >= 5.0 && p[i].tau_s >= after_arw && p[i].tau_s <= before_rrw;
  };
  Floor f;
  size_t best_len = 0;
  for (size_t i = 0; i < p.size();) {
    if (!flat(i)) {
      ++i;
      continue;
    }
    size_t j = i;
    while (j < p.size() && flat(j)) ++j;
    if (j - i > best_len) {
      f.lo = i;
      best_len = j - i;
    }
    i = j;
  }
  int above_lines = 0;
  for (size_t i = f.lo; i < f.lo + best_len; ++i) above_lines += p[i].lo * p[i].lo > line_avar(q, n, k, p[i].tau_s) ? 1 : 0;
  f.seen = best_len >= 2 && above_lines >= 2;
  f.hi = f.lo + best_len - 1;
  if (!f.seen) {
    size_t first = 0;
    while (first + 1 < p.size() && p[first].tau_s < after_arw) ++first;
    size_t last = p.size();
    while (last > first + 1 && p[last - 1].tau_s > before_rrw) --last;
    const auto it = std::min_element(p.begin() + static_cast<long>(first), p.begin() + static_cast<long>(last),
                                     [](const ReadPoint& a, const ReadPoint& b) { return a.dev < b.dev; });
    f.lo = f.hi = static_cast<size_t>(it - p.begin());
  }
  f.imin = f.lo;
  for (size_t i = f.lo; i <= f.hi; ++i)
    if (p[i].dev < p[f.imin].dev) f.imin = i;
  if (f.seen) return f;
  if (f.imin + 1 >= p.size())
    f.note = "the Allan deviation is still falling at the longest tau (" + std::to_string(p.back().tau_s) +
             " s): the capture is too short to show the bias-instability floor";
  else if (f.imin == 0 || p[f.imin].tau_s < after_arw)
    f.note = "the Allan deviation rises from the shortest tau: no flat region";
  else {
    f.bound = true;
    f.note = "no flat region: the white-noise and random-walk lines meet at the minimum, which only bounds B from above";
  }
  return f;
}

/// C.3: B = (the floor's minimum) / 0.664, as IEEE 952 reads it; its 1-sigma as for a line,
/// at the minimum.
SlopeReading floor_reading(const Curve& c, const Floor& f, const std::function<double(double)>& lines_avar) {
  SlopeReading r;
  const ReadPoint& at = c.p[f.imin];
  r.value = at.dev / 0.664 * 3600.0;
  r.tau_lo_s = c.p[f.lo].tau_s;
  r.tau_hi_s = c.p[f.hi].tau_s;
  r.points = static_cast<int>(f.hi - f.lo + 1);
  r.rel_uncertainty = std::hypot(1.0 / std::sqrt(2.0 * at.edf), 0.5 * lines_avar(at.tau_s) / (at.dev * at.dev));
  r.from_total_deviation = c.p[f.imin].total;
  r.upper_bound = f.bound;
  return r;
}

/// A +1/2 run counts as rate random walk only where the curve rises significantly above its
/// minimum before the run.
bool rises_above_floor(const Curve& c, const Line& k) {
  double floor = kInf;
  for (size_t i = 0; i < k.first; ++i) floor = std::min(floor, c.p[i].dev);
  if (!std::isfinite(floor)) floor = c.p[k.first].dev;
  for (size_t i = k.first; i <= k.last; ++i)
    if (c.p[i].lo > floor) return true;
  return false;
}

/// Weighted NNLS of the combined model over every subset of active terms: the best feasible fit.
NoiseReadings::Combined combined_fit(const AllanCurve& curve) {
  const auto& p = curve.points;
  const int kTerms = 4;
  auto basis = [](double tau, int j) {
    switch (j) {
      case 0: return 3.0 / (tau * tau);
      case 1: return 1.0 / tau;
      case 2: return 2.0 * std::numbers::ln2 / std::numbers::pi;
      default: return tau / 3.0;
    }
  };
  double best_cost = kInf;
  Eigen::Vector4d best = Eigen::Vector4d::Zero();
  for (int mask = 1; mask < (1 << kTerms); ++mask) {
    std::vector<int> active;
    for (int j = 0; j < kTerms; ++j)
      if (mask & (1 << j)) active.push_back(j);
    const int k = static_cast<int>(active.size());
    Eigen::MatrixXd a(static_cast<Eigen::Index>(p.size()), k);
    Eigen::VectorXd b(static_cast<Eigen::Index>(p.size()));
    for (size_t i = 0; i < p.size(); ++i) {
      const double avar = p[i].adev * p[i].adev;
      const double w = std::sqrt(p[i].edf / 2.0) / avar;  // 1 / sd(AVAR)
      for (int col = 0; col < k; ++col)
        a(static_cast<Eigen::Index>(i), col) = w * basis(p[i].tau_s, active[static_cast<size_t>(col)]);
      b[static_cast<Eigen::Index>(i)] = w * avar;
    }
    const Eigen::LDLT<Eigen::MatrixXd> ldlt(a.transpose() * a);
    if (ldlt.info() != Eigen::Success || !ldlt.isPositive()) continue;
    const Eigen::VectorXd coef = ldlt.solve(a.transpose() * b);
    if (coef.minCoeff() < 0.0) continue;
    const double cost = (a * coef - b).squaredNorm();
    if (cost < best_cost) {
      best_cost = cost;
      best.setZero();
      for (int col = 0; col < k; ++col) best[active[static_cast<size_t>(col)]] = coef[col];
    }
  }
  return {std::sqrt(best[0]), std::sqrt(best[1]) * 60.0, std::sqrt(best[2]) * 3600.0, std::sqrt(best[3]) * 216000.0};
}

}  // namespace

NoiseReadings read_noise_terms(const AllanCurve& curve) {
  NoiseReadings out;
  if (curve.points.size() < 2) {
    out.bias_instability_note = "too few Allan points";
    return out;
  }
  // On a gyro's curve the terms appear in tau order Q (-1), N (-1/2), B (0), K (+1/2); each
  // later term is searched only beyond the earlier ones, so a filtered output's low-tau hump
  // is never read as a bias-instability floor. The white-noise region is the first -1/2 run:
  // a Gauss-Markov drift also falls as tau^-1/2 beyond its correlation times.
  const Curve adev = read_curve(curve, false), longest = read_curve(curve, true);
  // C.2: sigma = N / sqrt(tau); N in deg/sqrt(s) -> x60 for deg/sqrt(h).
  std::optional<Line> n = fit_slope(adev, -0.5, 1.0, 0.0, kInf, true);
  const double after_arw = n ? adev.p[n->last].tau_s : 0.0;
  const double before_arw = n ? adev.p[n->first].tau_s : kInf;
  // C.1: sigma = sqrt(3) Q / tau, so Q is the line's value at tau = sqrt(3) s, in deg.
  std::optional<Line> q = fit_slope(adev, -1.0, std::sqrt(3.0), 0.0, before_arw);
  // C.4: sigma = K sqrt(tau / 3); K in deg/s/sqrt(s) -> x216000 for deg/h/sqrt(h).
  std::optional<Line> k = fit_slope(longest, 0.5, 3.0, after_arw, kInf);
  if (k && !rises_above_floor(longest, *k)) k.reset();
  const double before_rrw = k ? longest.p[k->first].tau_s : kInf;
  const Floor floor = find_floor(longest, q, n, k, after_arw, before_rrw);
  // The power-law lines read without each other (their AVARs add), K also without the floor,
  // which reaches its full height only beyond the white-noise region; two passes settle them.
  const double b2 = floor.seen ? std::pow(longest.p[floor.imin].dev, 2) : 0.0;
  auto others = [](const std::optional<Line>& a, const std::optional<Line>& b, double extra) {
    return [=](double tau) { return line_avar(a, b, std::nullopt, tau) + extra; };
  };
  for (int pass = 0; pass < 2; ++pass) {
    if (n) n = refit_without(adev, *n, others(q, k, 0.0));
    if (q) q = refit_without(adev, *q, others(n, k, 0.0));
    if (k) k = refit_without(longest, *k, others(q, n, b2));
  }
  if (floor.seen || floor.bound) {
    out.bias_instability_deg_per_h = floor_reading(longest, floor, [&](double tau) { return line_avar(q, n, k, tau); });
    out.bias_instability_tau_s = longest.p[floor.imin].tau_s;
  }
  out.bias_instability_note = floor.note;
  if (n) out.arw_deg_per_sqrt_h = reading(*n, adev, 60.0, others(q, k, b2));
  if (q) out.quantization_deg = reading(*q, adev, 1.0, others(n, k, b2));
  if (k) out.rrw_deg_per_h_per_sqrt_h = reading(*k, longest, 216000.0, others(q, n, b2));
  out.combined = combined_fit(curve);
  return out;
}

}  // namespace gyrofuse::core
