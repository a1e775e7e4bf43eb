#include "gyrofuse/emulator/emulator.hpp"

#include "gyrofuse/formats/housekeeping_model.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>

#include "gyrofuse/base/error.hpp"

namespace gyrofuse::emulator {

namespace {

link::BoardMethod to_board(core::Method m) {
  switch (m) {
    case core::Method::kMean: return link::BoardMethod::kMean;
    case core::Method::kBlue: return link::BoardMethod::kBlue;
    case core::Method::kKfSequential: return link::BoardMethod::kKfSequential;
    case core::Method::kKfBatch: return link::BoardMethod::kKfBatch;
    case core::Method::kKfDynamic: return link::BoardMethod::kKfDynamic;
  }
  throw_bad_input("emulator: unknown fusion method");
}

}  // namespace

BoardEmulator::BoardEmulator(EmulatorOptions options)
    : options_(std::move(options)), sim_(options_.spec), fault_rng_(options_.faults.seed) {
  const double rate = options_.spec.rate_hz;
  samples_per_frame_ = static_cast<int>(std::lround(rate));
  if (std::abs(samples_per_frame_ - rate) > 1e-9 || samples_per_frame_ < 1 || samples_per_frame_ > link::kMaxSamplesPerFrame)
    throw_bad_input("emulator: rate_hz must be a whole number of samples per 1 s frame, 1..1000");
  if (!(options_.lsb_dps > 0.0)) throw_bad_input("emulator: lsb_dps must be > 0");
  for (const std::string* text : {&options_.serial, &options_.firmware, &options_.gyro_part})
    if (text->size() > link::kHousekeepingTextBytes)
      throw_bad_input(fmt::format("emulator: '{}' is longer than housekeeping's {}-byte field", *text, link::kHousekeepingTextBytes));
  if (options_.housekeeping_delay_s < 0) throw_bad_input("emulator: a negative housekeeping delay");
  const core::BoardModel board = sim_.true_model();
  const core::ArrayModel& truth = board.axis[core::kAxisX];
  hk_.serial = options_.serial;
  hk_.firmware = options_.firmware;
  hk_.gyro_part = options_.gyro_part;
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
  const core::BoardModel announced_model = formats::model_from_housekeeping(hk_);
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
  if (truth.empty()) throw_bad_input("emulator: a thermally compensating firmware needs a thermal profile to simulate");
  link::HousekeepingThermal t;
  t.reference_c = static_cast<float>(truth.reference_c);
  t.lag_s.assign(truth.lag_s.begin(), truth.lag_s.end());
  for (const auto& axis : truth.coeff)
    for (const auto& c : axis) t.coeff.insert(t.coeff.end(), c.begin(), c.end());
  hk_.thermal = std::move(t);
  hk_.version = 3;
}

void BoardEmulator::compensate(const link::ScienceFrame& f, std::vector<double>& row) {
  const size_t n = f.n_gyros;
  std::array<double, 16> reading{};
  for (size_t i = 0; i < n; ++i) reading[i] = f.temperature_c(static_cast<int>(i));
  const std::span<const double> element = thermal_lag_->step(std::span<const double>(reading.data(), n));
  for (size_t i = 0; i < n; ++i) {
    const double t = static_cast<float>(element[i]);  // as SampleGrid keeps it
    for (size_t a = 0; a < 3; ++a) row[a * n + i] = core::compensated_dps(thermal_, static_cast<int>(a), static_cast<int>(i), t, row[a * n + i]);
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
  link::ScienceFrame f;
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
  if (second_ >= options_.housekeeping_delay_s && (second_ - options_.housekeeping_delay_s) % 10 == 0) {
    hk_.sequence = seq_hk_;
    hk_.board_time_s = f.board_time_s - (m - 1) / options_.spec.rate_hz;
    hk_.uptime_s = static_cast<std::uint32_t>(second_);
    seq_hk_ = static_cast<std::uint16_t>((seq_hk_ + 1) & 0x3FFF);
    bytes = link::encode(hk_);
  }
  const auto science = link::encode(f);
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

}  // namespace gyrofuse::emulator
