#pragma once
// Perimeters of one island of a layer (PrusaSlicer's classic perimeter generator): loops at
// one line spacing, walls narrower than two lines as single centre lines of their own width
// (thin walls), the gaps between loops that no loop covers as gap fill, and what is left inside
// for infill.
//
// With w the extrusion width and s = w − h(1 − π/4) the spacing of neighbouring lines (they
// overlap by the rounded edges of the strands), loop k runs at w/2 + k·s from the contour.
// Parts narrower than w + s vanish from the external loop's region by a morphological opening;
// what the loop then leaves uncovered is printed by its medial axis.

#include <vector>

#include "clipper_util.hpp"
#include "medial_axis.hpp"

namespace moldcell::fabrication {

struct PerimeterParams {
  int perimeters = 2;
  double width_mm = 0.45;
  double layer_height_mm = 0.2;
  bool thin_walls = true;
  bool gap_fill = true;
  /// Infill reaches this far into the innermost loop, mm.
  double infill_overlap_mm = 0.1;
  double resolution_mm = 0.0125;
};

/// The spacing of neighbouring lines of width w and height h: w − h(1 − π/4).
double line_spacing(double width_mm, double height_mm);
/// Cross-section area of a line of width w and height h (a rectangle with round ends), mm².
double line_area(double width_mm, double height_mm);

struct IslandPerimeters {
  /// loops[k]: the closed centre lines at depth k (0 = external), contours CCW and holes CW.
  std::vector<Paths> loops;
  std::vector<ThickPolyline> thin_walls;
  std::vector<ThickPolyline> gap_fill;
  /// The area left for infill (solid or sparse), overlap included.
  Paths infill_area;
  /// The region swept by the external loop's centre line: travel inside it crosses no wall.
  Paths travel_area;
};

IslandPerimeters make_perimeters(const Paths& island, const PerimeterParams& params);

}  // namespace moldcell::fabrication
