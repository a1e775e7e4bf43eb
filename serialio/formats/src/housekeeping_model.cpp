#include "gyrofuse/formats/housekeeping_model.hpp"

#include "gyrofuse/base/error.hpp"

namespace gyrofuse::formats {

using link::BoardMethod;
using link::Housekeeping;

namespace {

core::Method to_core(BoardMethod m) {
  switch (m) {
    case BoardMethod::kMean: return core::Method::kMean;
    case BoardMethod::kBlue: return core::Method::kBlue;
    case BoardMethod::kKfSequential: return core::Method::kKfSequential;
    case BoardMethod::kKfBatch: return core::Method::kKfBatch;
    case BoardMethod::kKfDynamic: return core::Method::kKfDynamic;
  }
  throw_bad_input("housekeeping: unknown fusion method code");
}

}  // namespace

core::BoardModel model_from_housekeeping(const Housekeeping& hk) {
  core::ArrayModel x;
  x.dt_s = hk.dt_s;
  x.rho_white = hk.rho_white;
  x.rho_bias = hk.rho_bias;
  x.rate_ar_coeff = hk.rate_ar_coeff;
  x.q_rate_dps2 = hk.q_rate_dps2;
  x.p0_rate_dps2 = hk.p0_rate_dps2;
  x.sigma_dps.assign(hk.sigma_dps.begin(), hk.sigma_dps.end());
  x.q_bias_dps2.assign(hk.q_bias_dps2.begin(), hk.q_bias_dps2.end());
  x.p0_bias_dps2.assign(hk.p0_bias_dps2.begin(), hk.p0_bias_dps2.end());
  core::BoardModel b = core::BoardModel::uniform(x);
  if (hk.thermal && hk.thermal->lag_s.size() == hk.sigma_dps.size() && hk.thermal->coeff.size() == 9 * hk.sigma_dps.size()) {
    const size_t n = hk.sigma_dps.size();
    b.thermal.reference_c = hk.thermal->reference_c;
    b.thermal.lag_s.assign(hk.thermal->lag_s.begin(), hk.thermal->lag_s.end());
    for (size_t a = 0; a < 3; ++a)
      for (size_t i = 0; i < n; ++i) {
        const float* c = &hk.thermal->coeff[(a * n + i) * 3];
        b.thermal.coeff[a].push_back({c[0], c[1], c[2]});
      }
  }
  if (hk.axes_yz)
    for (size_t a = 0; a < 2; ++a) {
      const Housekeeping::AxisModel& h = (*hk.axes_yz)[a];
      core::ArrayModel& m = b.axis[a + 1];
      m.rho_white = h.rho_white;
      m.rho_bias = h.rho_bias;
      m.sigma_dps.assign(h.sigma_dps.begin(), h.sigma_dps.end());
      m.q_bias_dps2.assign(h.q_bias_dps2.begin(), h.q_bias_dps2.end());
      m.p0_bias_dps2.assign(h.p0_bias_dps2.begin(), h.p0_bias_dps2.end());
    }
  for (std::uint8_t code : hk.mounting) b.mounting.push_back(core::mounting_from_code(code).value_or(core::Mounting::Identity()));
  return b;
}

core::FuserOptions fusion_from_housekeeping(const Housekeeping& hk) { return {to_core(hk.method), hk.steady_state}; }

}  // namespace gyrofuse::formats
