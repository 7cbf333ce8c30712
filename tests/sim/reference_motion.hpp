#pragma once
// An independent print-time calculation for the simulator tests, written from first principles
// against the model documented in sim/motion.hpp (not with its code): per move a trapezoid at the
// profile's accelerations; junction speeds from classic jerk; full look-ahead between stops.

#include <string>
#include <vector>

#include <moldcell/core/profiles.hpp>

namespace moldcell::sim::test {

/// Motion time, s, of the G0/G1 moves in `commands` (G90/G91, M82/M83, G92, F, M204 handled;
/// G4, G28, M400, M109, M190, M84 bring the machine to rest).
double reference_motion_time_s(const std::vector<std::string>& commands, const core::PrinterProfile& printer);

}  // namespace moldcell::sim::test
