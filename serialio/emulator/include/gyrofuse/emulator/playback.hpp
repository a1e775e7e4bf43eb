#pragma once
// Plays a BoardEmulator's bytes in real time (or faster) to a serial port or to a new
// pseudo-terminal, with pauses and cable pulls (docs/protocol.md, "Emulator").
#include <atomic>
#include <cstdint>
#include <functional>
#include <string>
#include <utility>
#include <vector>

#include "gyrofuse/emulator/emulator.hpp"

namespace gyrofuse::emulator {

struct PlaybackOptions {
  bool pty = false;     ///< create a raw pseudo-terminal instead of writing to `port`
  std::string port;     ///< serial port to write to, without `pty`
  int baud = 921600;
  std::string link;     ///< with `pty`: a symlink kept pointing at the current pty, as /dev/serial/by-id
  std::string record;   ///< also write the clean byte stream, before faults, here
  double speed = 1.0;   ///< 1: real time; 0: as fast as possible
  /// (T, D) in s: stop sending for D s after simulated second T.
  std::vector<std::pair<double, double>> pauses_s;
  /// (T, D) in s, with `pty`: close the pty at second T and open a new one D s later.
  std::vector<std::pair<double, double>> disconnects_s;
};

struct PlaybackResult {
  std::uint64_t bytes_sent = 0;
  /// On a pty, bytes nobody read in time: a board's UART does not wait for a listener.
  std::uint64_t bytes_dropped = 0;
};

/// Plays until the simulation ends or `stop` is set; `on_path` gets each pty's path as it
/// opens. On a pty the bytes are queued and written as the reader takes them, never blocking:
/// beyond 8 s of queued frames (and the pty's own buffer) the oldest whole seconds are dropped
/// and counted, so the board ends at its duration whether or not anyone reads, and a reader
/// that comes back sees whole frames. Throws Error(kLink) when the port cannot be opened or
/// written.
PlaybackResult play_board(const PlaybackOptions& options, const EmulatorOptions& emulator,
                const std::function<void(const std::string&)>& on_path, const std::atomic<bool>& stop);

}  // namespace gyrofuse::emulator
