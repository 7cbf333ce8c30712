#pragma once
// A deterministic generator of small, realistic Marlin print programs: start G-code, heating,
// homing, a skirt, then layers of concentric circular perimeters with relative extrusion,
// retraction on travel, fan from layer 2, M73 progress, end G-code. examples/gcode/ring.gcode is
// its output with the default parameters (`sim_example_gcode > examples/gcode/ring.gcode`); a
// test checks that they still agree.

#include <string>

namespace moldcell::sim::test {

struct ExampleProgramParams {
  /// Centre of the part on the bed, mm.
  double center_x_mm = 100, center_y_mm = 100;
  /// Radius of the outer perimeter, mm.
  double radius_mm = 12;
  /// Perimeters per layer (inwards, one line width apart).
  int perimeters = 2;
  int layers = 8;
  double first_layer_mm = 0.3, layer_height_mm = 0.2;
  /// Polygon segments per circle.
  int segments = 48;
  double line_width_mm = 0.45, filament_diameter_mm = 1.75;
  double print_speed_mm_s = 40, first_layer_speed_mm_s = 20, travel_speed_mm_s = 150;
  double nozzle_c = 210, bed_c = 60;
  double retract_mm = 0.8, retract_speed_mm_s = 35;
};

std::string generate_example_program(const ExampleProgramParams& p = {});

}  // namespace moldcell::sim::test
