#pragma once
// Print-time and filament estimate of a G-code program, the way the firmware will run it:
// Marlin's planner replayed — trapezoidal velocity profiles with per-axis feed-rate and
// acceleration limits, classic-jerk junction speeds, forward and backward passes over a
// look-ahead window (as PrusaSlicer's GCodeProcessor does, whose "normal mode" figure this
// reproduces to within about 1 % on its own G-code). The limits start at the printer profile's
// and follow M201/M203/M204/M205 in the program.
//
// Reads G0/G1 (X Y Z E F), G2/G3 arcs in the XY plane (I J, or R; run as chords of about 1 mm,
// Marlin's MM_PER_ARC_SEGMENT), G4 dwell (P ms, S s), G28 (a fixed homing allowance; homed axes
// go to 0), G90/G91 (G91 makes E relative too), M82/M83, G92 (named axes only), G20/G21,
// M201 (max accel X Y Z E), M203 (max feed rate X Y Z E, mm/s), M204 (P print, R retract,
// T travel; S sets P and T), M205 (X = X and Y jerk, Y, Z, E jerk; S/T minimum extruding/travel
// feed rates), M220 (feed-rate percent, B/R save/restore), M221 (flow percent: scales the E-axis
// speed for its limits, not the filament count). Comments (`;`, `( )`), line numbers `N123` and
// checksums `*cs` are skipped, and so is every other command without reading its text (M117
// messages, M862.3 P "MK3S"). Heating waits (M109/M190) cost nothing: how long a printer takes to
// heat is not in the program; they, G4, G28 and M400 empty the planner queue.
//
// Acceleration per move, as Marlin: moves with E use the print acceleration, moves without E the
// travel one, E-only moves the retract one (the profile has none: it starts at
// print_accel_mm_s2, M204 R sets it). Ignored (each well under 1 % of a print): Marlin's minimum
// segment time, junction deviation, S-curve and linear advance; see gcode_estimate.cpp.
//
// Numbers: [+-]digits[.digits] (".2", "-.5" included); no exponents — "X1e-3" is rejected, since
// Marlin would read it as X1 and E-3. Parse cost is linear (several million lines per second).

#include <string_view>
#include <vector>

#include <moldcell/core/error.hpp>
#include <moldcell/core/profiles.hpp>

namespace moldcell::fabrication {

struct EstimateParams {
  /// Time charged for each G28, s; default 10.
  double homing_s = 10;
  /// Fill GcodeEstimate::line_end_s (one value per line of the text), e.g. for M73 progress.
  bool per_line = false;
};

struct GcodeEstimate {
  /// Total time, s.
  double time_s = 0;
  /// Net filament advanced (sum of E moves, retractions subtracted, G92 E resets honoured), mm;
  /// M221 does not change it.
  double filament_mm = 0;
  /// Number of lines that are exactly `;LAYER_CHANGE` (trailing blanks allowed), or, when there
  /// are none, of distinct Z heights (to 1 µm) at which filament was extruded (E increasing with XY
  /// motion).
  int layer_count = 0;
  /// Number of lines in the text (a last line without '\n' counts; an empty text has none).
  std::size_t lines = 0;
  /// With per_line: time at which line i (0-based) has finished executing, s (non-decreasing; the
  /// last equals time_s).
  std::vector<double> line_end_s;
};

/// Filament length turned into what a person buys: volume, mass and cost.
struct FilamentUse {
  double mm = 0;
  double cm3 = 0;
  double g = 0;
  double cost = 0;
};
FilamentUse filament_use(double filament_mm, const core::PrinterProfile& printer,
                         const core::FilamentProfile& material);

/// Errors: Parse, naming the 1-based line and the word, for a number that does not parse in a
/// command this reads ("line 12: cannot read 'X1.2.3'").
[[nodiscard]] core::Result<GcodeEstimate> estimate_gcode(std::string_view text,
                                                         const core::PrinterProfile& printer,
                                                         const EstimateParams& params = {});

}  // namespace moldcell::fabrication
