#pragma once
// Infill patterns: the lines that fill a layer region (sparse infill, solid skins, bridges).
//
// Every pattern is anchored to the world, not to the region: rectilinear and grid lines lie on
// the lines {p : p·n = k × spacing} (n the unit normal of the line direction, k an integer),
// and the gyroid is the section at height z of one fixed 3D surface. So infill lines of
// consecutive layers stack and neighbouring regions of one layer line up, as in PrusaSlicer.
//
// Rectilinear lines come from scanlines in a frame where the lines are horizontal: each
// contour edge is intersected with the scanlines it spans (half-open in the scan direction, so
// a vertex on a scanline is counted once), and the crossings of one scanline, sorted, bound the
// chords where the winding number is non-zero. Each chord end knows where it lies on the
// boundary (contour, edge, arc position), which makes the connections exact: two line ends are
// joined only when they are consecutive line ends along the same contour, so the connector,
// which follows the contour between them, meets no other infill line, stays on the area's
// boundary and never crosses a hole. The gyroid's curves are clipped by Clipper and their ends
// located on the boundary, then connected the same way.

#include <optional>
#include <string_view>
#include <vector>

#include "clipper_util.hpp"

namespace moldcell::fabrication {

enum class InfillPattern { Rectilinear, Grid, Gyroid };

/// "rectilinear" | "grid" | "gyroid" (the SliceParams::infill_pattern strings, exact spelling);
/// nullopt for anything else.
std::optional<InfillPattern> parse_infill_pattern(std::string_view name);

struct InfillParams {
  /// Line pattern; default rectilinear.
  InfillPattern pattern = InfillPattern::Rectilinear;
  /// Distance between neighbouring line centres, mm; > 0. Solid fill: = line width; sparse:
  /// width / density (for grid twice that, since two directions are laid). For the gyroid, the
  /// mean distance between its curves (the curve length per area is 1 / spacing within ±15 %,
  /// varying with z). Default 0.45.
  double spacing_mm = 0.45;
  /// Line direction of rectilinear and grid (grid adds angle + 90), degrees; the caller
  /// alternates it by layer. The gyroid ignores it: its orientation is fixed in the world so
  /// that the 3D surface stays continuous from layer to layer. Default 45.
  double angle_deg = 45;
  /// Height of the layer, mm: the gyroid's phase (its pattern repeats every 2π × 0.42 ×
  /// spacing in z). Default 0.
  double z_mm = 0;
  /// Extrusion width, mm; > 0: the default sliver length and the gyroid's sampling (chords
  /// deviate at most width / 16 from the curve unless already shorter than width / 4). Default 0.45.
  double line_width_mm = 0.45;
  /// Join consecutive lines into zig-zags by pieces of the area's boundary between them: only
  /// line ends that are neighbours along the same contour, at most 3 × spacing apart along it.
  /// Default true.
  bool connect = true;
  /// Lines (before connection) shorter than this are dropped, mm; 0 = line_width_mm.
  double min_length_mm = 0;
};

/// Open polylines (mm) filling `area` (a Clipper union: outer contours CCW, holes CW), each
/// starting or ending on the area's boundary, inside the area (up to rounding, 1e-6 mm).
/// Deterministic and world-anchored (see above); ordered for printing, each polyline started at
/// the end nearest to where the previous one ended (greedy nearest neighbour). Rectilinear
/// lines at spacing = width cover every point of the area farther than width / 2 from its
/// boundary, but for the tips of sharp corners where chords shorter than min_length are dropped. Empty for an
/// empty area or spacing/width that is not positive and finite, or when the area would need more than 10^7
/// scanlines.
std::vector<Polyline> fill_area(const Paths& area, const InfillParams& params);

/// For a bridge region (solid area over air) and its anchors (the printed area of the layer
/// below that it rests on): the bridge line direction, degrees in [0, 180). Chosen among every
/// 5° and the directions of (and normal to) the region's longest edges as the one maximising the
/// share of line length whose both ends land on anchors (an end is anchored when the anchors
/// hold the point 0.3 mm beyond it, or 0.05 mm before it for a region that already overlaps its
/// anchors); ties (within 1e-6) go to the shortest longest span, then the shortest mean span
/// (the mean alone would pick a slot's diagonal: area / width is least along the widest
/// direction). 0 for an empty region.
double bridge_angle_deg(const Paths& bridge, const Paths& anchors);

}  // namespace moldcell::fabrication
