#pragma once
// A capture directory written straight from the board emulator, without a link: what capture
// would record from a perfect cable. For tests and benchmarks that need a capture of a given
// board fast (a day of data takes about a minute instead of a day).
#include <filesystem>
#include <set>
#include <stdexcept>
#include <vector>

#include "gyrofuse/link/archive.hpp"
#include "gyrofuse/link/capture.hpp"
#include "gyrofuse/emulator/emulator.hpp"
#include "gyrofuse/formats/model_json.hpp"

namespace gyrofuse::test {

/// The preset's board (spec from assets/presets) with the given options for the rest.
inline emulator::EmulatorOptions preset_board(const char* preset, double duration_s) {
  emulator::EmulatorOptions eo;
  eo.spec = formats::read_simulation_spec(std::filesystem::path(GYROFUSE_SOURCE_DIR) / "assets/presets" / (std::string(preset) + ".json"));
  eo.spec.duration_s = duration_s;
  eo.lsb_dps = eo.spec.lsb_dps;
  return eo;
}

/// `lost_seconds`: the seconds (0-based) whose bytes the link loses, as a cable that drops
/// whole frames. `volume`: when the archive goes on in its next volume.
inline void write_emulated_capture(const std::filesystem::path& dir, const emulator::EmulatorOptions& options,
                                   const std::set<int>& lost_seconds = {}, link::VolumeLimit volume = {}) {
  std::filesystem::create_directories(dir);
  emulator::BoardEmulator emu(options);
  link::ArchiveWriter archive(dir / link::kArchiveName, {}, volume);
  bool stored = archive.event("open", "\"port\":\"emulator\"");
  std::vector<std::uint8_t> second;
  for (int k = 0; emu.next_second(second); ++k) {
    if (!lost_seconds.count(k)) stored = stored && archive.data(second);
    second.clear();
  }
  stored = stored && archive.event("close") && archive.sync();
  if (!stored) throw std::runtime_error(archive.write_error());
}

}  // namespace gyrofuse::test
