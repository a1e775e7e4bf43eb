#pragma once
// A board's housekeeping packet read as the model and fusion it announces, which the on-board
// rerun reproduces (docs/protocol.md, "Housekeeping").
#include "gyrofuse/core/fusion.hpp"
#include "gyrofuse/core/model.hpp"
#include "gyrofuse/link/protocol.hpp"

namespace gyrofuse::formats {

/// The model a board announces, as the reference uses it (float32 values widened to double).
[[nodiscard]] core::BoardModel model_from_housekeeping(const link::Housekeeping& hk);
/// The fusion a board announces: its method code and steady-state flag.
[[nodiscard]] core::FuserOptions fusion_from_housekeeping(const link::Housekeeping& hk);

}  // namespace gyrofuse::formats
