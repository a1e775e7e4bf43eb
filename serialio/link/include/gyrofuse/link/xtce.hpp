#pragma once
// The board protocol (docs/protocol.md) as an XTCE document (CCSDS 660.0-B-2, XTCE 1.2) for
// Yamcs and other mission control systems, generated from the packet layouts the encoder and
// the decoder run, so that it cannot disagree with them.
#include <string>
#include <string_view>

namespace gyrofuse::link {

/// The XTCE SpaceSystem "gyrofuse": the CCSDS packet as an abstract container, the science
/// and housekeeping packets as SequenceContainers restricted on their APIDs, every field a
/// parameter with its type, size, unit and calibration. `tool_version` goes into its Header.
[[nodiscard]] std::string xtce_document(std::string_view tool_version);

}  // namespace gyrofuse::link
