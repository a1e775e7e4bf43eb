#pragma once
// Board emulator: the simulator's samples as protocol-v1 frames, with the board's own
// on-board fusion (kf-sequential in float32 with the model it announces in housekeeping), and
// optional fault injection (docs/protocol.md, "Emulator").
#include <cstdint>
#include <memory>
#include <optional>
#include <random>
#include <string>
#include <vector>

#include "gyrofuse/core/fusion.hpp"
#include "gyrofuse/core/simulator.hpp"
#include "gyrofuse/link/protocol.hpp"

namespace gyrofuse::emulator {

struct Faults {
  double bit_flip_rate = 0.0;  ///< probability per byte of one flipped bit
  double drop_rate = 0.0;      ///< probability per byte of dropping it
  double insert_rate = 0.0;    ///< probability per byte of inserting a random byte after it
  std::uint64_t seed = 1;
  [[nodiscard]] bool any() const { return bit_flip_rate > 0 || drop_rate > 0 || insert_rate > 0; }
};

struct EmulatorOptions {
  core::SimulationSpec spec;
  std::string serial = "GF-EMU-0001";
  /// 1.1: the float32 update order of docs/fusion.md in whitened coordinates (1.0 predates it).
  std::string firmware = "gfemu 1.1";
  std::string gyro_part = "L3G4200D";
  /// Seconds before the first housekeeping packet (then one every 10 s): a board that
  /// announces itself late. 0: at start-up.
  int housekeeping_delay_s = 0;
  double lsb_dps = 0.00875;     ///< counts = round(rate / lsb), saturated to int16
  double start_time_s = 1000.0; ///< board time of the first sample
  /// The firmware's fusion, run in float32 with the model it announces.
  core::FuserOptions onboard{core::Method::kKfSequential, false};
  /// What housekeeping says the firmware runs; empty: the truth. A different method here is a
  /// firmware that does not do what it claims, for testing the on-board check.
  std::optional<core::FuserOptions> announced;
  /// The firmware subtracts the chips' thermal model (the simulator's own, as a factory thermal
  /// calibration would give it) before fusing, and announces it in housekeeping version 3.
  bool onboard_thermal = false;
  Faults faults;
};

class BoardEmulator {
 public:
  explicit BoardEmulator(EmulatorOptions options);  ///< throws Error(kBadInput)
  /// The bytes of the next second: housekeeping at start-up and every 10 s, then the science
  /// frame. False at the end of the simulation. `clean` receives the bytes before faults.
  bool next_second(std::vector<std::uint8_t>& wire, std::vector<std::uint8_t>* clean = nullptr);
  [[nodiscard]] const link::Housekeeping& housekeeping() const { return hk_; }
  [[nodiscard]] int seconds_sent() const { return second_; }
  [[nodiscard]] double frame_period_s() const { return 1.0; }

 private:
  void inject(const std::vector<std::uint8_t>& in, std::vector<std::uint8_t>& out);
  void announce_thermal(const core::ThermalModel& truth);
  /// Subtracts the announced b(T_e) from one board-frame row [a * N + i], the frame's readings in.
  void compensate(const link::ScienceFrame& f, std::vector<double>& row);
  core::ThermalModel thermal_;
  std::unique_ptr<core::ThermalLag> thermal_lag_;
  EmulatorOptions options_;
  core::ArraySimulator sim_;
  link::Housekeeping hk_;
  std::unique_ptr<core::BoardFactory> board_fusion_;
  std::vector<core::Mounting> mounting_;  ///< as announced; empty: aligned
  std::vector<std::unique_ptr<core::AxisFuser<float>>> axis_fusers_;
  int second_ = 0;
  std::uint16_t seq_science_ = 0, seq_hk_ = 0;
  int samples_per_frame_ = 100;
  std::mt19937_64 fault_rng_;
};

}  // namespace gyrofuse::emulator
