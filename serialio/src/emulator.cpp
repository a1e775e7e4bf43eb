#include "gyrofuse/serialio/emulator.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>

namespace gyrofuse::io {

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

namespace {

core::Method to_core(BoardMethod m) {
  switch (m) {
    case BoardMethod::kMean: return core::Method::kMean;
    case BoardMethod::kBlue: return core::Method::kBlue;
    case BoardMethod::kKfSequential: return core::Method::kKfSequential;
    case BoardMethod::kKfBatch: return core::Method::kKfBatch;
    case BoardMethod::kKfDynamic: return core::Method::kKfDynamic;
  }
  throw std::invalid_argument("housekeeping: unknown fusion method code");
}

BoardMethod to_board(core::Method m) {
  switch (m) {
    case core::Method::kMean: return BoardMethod::kMean;
    case core::Method::kBlue: return BoardMethod::kBlue;
    case core::Method::kKfSequential: return BoardMethod::kKfSequential;
    case core::Method::kKfBatch: return BoardMethod::kKfBatch;
    case core::Method::kKfDynamic: return BoardMethod::kKfDynamic;
  }
  throw std::invalid_argument("emulator: unknown fusion method");
}

}  // namespace

core::FuserOptions fusion_from_housekeeping(const Housekeeping& hk) { return {to_core(hk.method), hk.steady_state}; }

BoardEmulator::BoardEmulator(EmulatorOptions options)
    : options_(std::move(options)), sim_(options_.spec), fault_rng_(options_.faults.seed) {
  const double rate = options_.spec.rate_hz;
  samples_per_frame_ = static_cast<int>(std::lround(rate));
  if (std::abs(samples_per_frame_ - rate) > 1e-9 || samples_per_frame_ < 1 || samples_per_frame_ > kMaxSamplesPerFrame)
    throw std::invalid_argument("emulator: rate_hz must be a whole number of samples per 1 s frame, 1..1000");
  if (!(options_.lsb_dps > 0.0)) throw std::invalid_argument("emulator: lsb_dps must be > 0");
  const core::BoardModel board = sim_.true_model();
  const core::ArrayModel& truth = board.axis[core::kAxisX];
  hk_.serial = options_.serial.substr(0, 16);
  hk_.firmware = options_.firmware.substr(0, 16);
  hk_.gyro_part = options_.gyro_part.substr(0, 16);
  hk_.n_gyros = static_cast<std::uint8_t>(sim_.gyro_count());
  const core::FuserOptions announced = options_.announced.value_or(options_.onboard);
  hk_.method = to_board(announced.method);
  hk_.steady_state = announced.steady_state;
  hk_.float32 = true;
  hk_.dt_s = static_cast<float>(truth.dt_s);
  hk_.rho_white = static_cast<float>(truth.rho_white);
  hk_.rho_bias = static_cast<float>(truth.rho_bias);
  hk_.rate_ar_coeff = static_cast<float>(truth.rate_ar_coeff);
  hk_.q_rate_dps2 = static_cast<float>(truth.q_rate_dps2);
  hk_.p0_rate_dps2 = static_cast<float>(truth.p0_rate_dps2);
  auto floats = [](const std::vector<double>& v) { return std::vector<float>(v.begin(), v.end()); };
  hk_.sigma_dps = floats(truth.sigma_dps);
  hk_.q_bias_dps2 = floats(truth.q_bias_dps2);
  hk_.p0_bias_dps2 = floats(truth.p0_bias_dps2);
  if (!board.axes_share_model()) {
    hk_.axes_yz.emplace();
    for (size_t a = 0; a < 2; ++a) {
      const core::ArrayModel& m = board.axis[a + 1];
      (*hk_.axes_yz)[a] = {static_cast<float>(m.rho_white), static_cast<float>(m.rho_bias), floats(m.sigma_dps),
                           floats(m.q_bias_dps2), floats(m.p0_bias_dps2)};
    }
  }
  for (const core::Mounting& mount : board.mounting) hk_.mounting.push_back(*core::mounting_code(mount));
  if (options_.onboard_thermal) announce_thermal(board.thermal);
  // The board fuses exactly what it announces, in float32.
  const core::BoardModel announced_model = model_from_housekeeping(hk_);
  if (!announced_model.thermal.empty()) {
    thermal_ = announced_model.thermal;
    // The period as the frames carry it, so that the reference's lag steps alike.
    thermal_lag_ = std::make_unique<core::ThermalLag>(thermal_.lag_s, static_cast<std::uint32_t>(std::lround(1e6 / rate)) * 1e-6);
  }
  mounting_ = announced_model.mounting;
  board_fusion_ = std::make_unique<core::BoardFactory>(announced_model, options_.onboard);
  for (int a = 0; a < 3; ++a) axis_fusers_.push_back(board_fusion_->axis(a).make<float>());
}

void BoardEmulator::announce_thermal(const core::ThermalModel& truth) {
  if (truth.empty()) throw std::invalid_argument("emulator: a thermally compensating firmware needs a thermal profile to simulate");
  HousekeepingThermal t;
  t.reference_c = static_cast<float>(truth.reference_c);
  t.lag_s.assign(truth.lag_s.begin(), truth.lag_s.end());
  for (const auto& axis : truth.coeff)
    for (const auto& c : axis) t.coeff.insert(t.coeff.end(), c.begin(), c.end());
  hk_.thermal = std::move(t);
  hk_.version = 3;
}

void BoardEmulator::compensate(const ScienceFrame& f, std::vector<double>& row) {
  const size_t n = f.n_gyros;
  std::array<double, 16> reading{};
  for (size_t i = 0; i < n; ++i) reading[i] = f.temperature_c(static_cast<int>(i));
  const std::span<const double> element = thermal_lag_->step(std::span<const double>(reading.data(), n));
  for (size_t i = 0; i < n; ++i) {
    const double t = static_cast<float>(element[i]);  // as SampleGrid keeps it
    for (size_t a = 0; a < 3; ++a) row[a * n + i] -= core::thermal_bias_dps(thermal_, static_cast<int>(a), static_cast<int>(i), t);
  }
}

void BoardEmulator::inject(const std::vector<std::uint8_t>& in, std::vector<std::uint8_t>& out) {
  std::uniform_real_distribution<double> u(0.0, 1.0);
  for (std::uint8_t b : in) {
    if (u(fault_rng_) < options_.faults.drop_rate) continue;
    if (u(fault_rng_) < options_.faults.bit_flip_rate) b ^= static_cast<std::uint8_t>(1u << (fault_rng_() % 8));
    out.push_back(b);
    if (u(fault_rng_) < options_.faults.insert_rate) out.push_back(static_cast<std::uint8_t>(fault_rng_()));
  }
}

bool BoardEmulator::next_second(std::vector<std::uint8_t>& wire, std::vector<std::uint8_t>* clean) {
  const int n = sim_.gyro_count();
  const int m = samples_per_frame_;
  ScienceFrame f;
  f.n_gyros = static_cast<std::uint8_t>(n);
  f.m_samples = static_cast<std::uint16_t>(m);
  f.period_us = static_cast<std::uint32_t>(std::lround(1e6 / options_.spec.rate_hz));
  f.lsb_dps = static_cast<float>(options_.lsb_dps);
  f.temperature_centi_c.assign(static_cast<size_t>(n), 2500);  // no thermal profile: a constant 25 degC
  f.raw_counts.reserve(static_cast<size_t>(m * n * 3));
  std::vector<double> measured(static_cast<size_t>(3 * n));
  std::array<double, 3> truth{};
  std::array<std::vector<float>, 3> seen;
  double t = 0.0;
  for (int j = 0; j < m; ++j) {
    if (!sim_.next(t, truth, measured)) return false;  // only whole frames are sent
    // The firmware reads each chip's temperature once a frame, at its first sample (the
    // L3G4200D updates it at 1 Hz), and uses that reading for the whole frame.
    if (j == 0 && !sim_.temperatures_c().empty())
      for (size_t i = 0; i < static_cast<size_t>(n); ++i)
        f.temperature_centi_c[i] = static_cast<std::int16_t>(std::clamp(std::round(sim_.temperatures_c()[i] * 100.0), -32767.0, 32767.0));
    for (int i = 0; i < n; ++i)
      for (int a = 0; a < 3; ++a) {
        const double counts = std::round(measured[static_cast<size_t>(a * n + i)] / options_.lsb_dps);
        f.raw_counts.push_back(static_cast<std::int16_t>(std::clamp(counts, -32768.0, 32767.0)));
      }
    // The board fuses in its own frame: each chip's readings turned by its mounting first.
    std::vector<double> row(static_cast<size_t>(3 * n));
    for (size_t i = 0; i < static_cast<size_t>(n); ++i)
      for (size_t a = 0; a < 3; ++a)
        row[a * static_cast<size_t>(n) + i] =
            f.raw_counts[(static_cast<size_t>(j) * static_cast<size_t>(n) + i) * 3 + a] * static_cast<double>(f.lsb_dps);
    if (!mounting_.empty()) core::to_board_frame(mounting_, n, row);
    if (thermal_lag_) compensate(f, row);
    for (size_t a = 0; a < 3; ++a) {
      std::array<float, 16> y{};
      for (size_t i = 0; i < static_cast<size_t>(n); ++i) y[i] = static_cast<float>(row[a * static_cast<size_t>(n) + i]);
      f.fused_dps[a] = axis_fusers_[a]->step(std::span<const float>(y.data(), static_cast<size_t>(n))).rate_dps;
    }
  }
  f.board_time_s = options_.start_time_s + t;
  f.sequence = seq_science_;
  seq_science_ = static_cast<std::uint16_t>((seq_science_ + 1) & 0x3FFF);
  std::vector<std::uint8_t> bytes;
  if (second_ % 10 == 0) {
    hk_.sequence = seq_hk_;
    hk_.board_time_s = f.board_time_s - (m - 1) / options_.spec.rate_hz;
    hk_.uptime_s = static_cast<std::uint32_t>(second_);
    seq_hk_ = static_cast<std::uint16_t>((seq_hk_ + 1) & 0x3FFF);
    bytes = encode(hk_);
  }
  const auto science = encode(f);
  bytes.insert(bytes.end(), science.begin(), science.end());
  ++second_;
  if (clean) clean->insert(clean->end(), bytes.begin(), bytes.end());
  if (options_.faults.any()) {
    inject(bytes, wire);
  } else {
    wire.insert(wire.end(), bytes.begin(), bytes.end());
  }
  return true;
}

}  // namespace gyrofuse::io
