#pragma once
// Support material areas: where each layer prints sparse support and dense interface, from
// the part's cross-sections alone (PrusaSlicer's scheme, simplified).
//
// Overhang of layer i: the part of slices[i] farther than d = min(h_i · tan(angle), line width)
// from slices[i-1], d being how far a wall at the threshold angle steps out in one layer (angle
// from the vertical). It is the detection test only; the area that then needs support is the
// whole step, slices[i] − slices[i-1], near what was detected (a 70° wall steps out 2.75 h,
// of which only 2.75 h − d fails the test; supporting the full step gives the column below
// its full width). d is capped at one line width because no extrusion holds on if it lies
// more than its own width beyond the one below: with a steep threshold (80°: d = 5.7 h) a
// flat ceiling would otherwise count as self-supported along a wide rim. Islands whose
// opening by d/2 is empty (floating features thinner than the self-supported reach,
// unprintable anyway) or smaller than `min_area_mm2` (drips: a pin's tip, a sphere's first
// disc) get no support.
//
// Columns: the overhang of layer i is pushed down from layer i-1, layer by layer,
// D[j] = (D[j+1] ∪ overhang[j+1]) − slices[j]: where the part blocks a column it stops for
// good (the support rests on the part). The clearance is cut per layer, not from D: the
// printed support of layer j is D[j] minus slices[j] grown by the xy gap, minus the part in
// the `z_gap_layers` layers above (the gap under every part surface, the overhang's own
// included) and in the `z_gap_layers` layers below (the same gap above a part the support
// rests on, so it comes off that surface too: PrusaSlicer's bottom contact distance, set equal
// to the top one). Cutting the clearance from D instead would starve leaning walls: a 70° wall
// at 0.2 mm steps out 0.55 mm per layer, less than the 0.6 mm gap, so each new step would be
// lost to the clearance of the layer just under it. An overhang whose contact layer would lie
// below the bed (i <= z_gap_layers) gets none. With `build_plate_only`, each overhang loses
// every point whose column comes within the xy gap of the part anywhere below (such a column
// would be cut there): support only stands on the bed.
//
// Smoothing: where overhang joins a column the union is simplified (0.05 mm) and, every fourth
// time, closed by one line width; pieces and gaps of a column smaller than a disc of a line's
// width are dropped. Each printed area is opened by half a line width after the part and the
// gaps are cut out, so nothing is thinner than a line and no support comes nearer than the xy
// gap to the part on its own layer (the part's edges are cut exactly). Interface: the support
// under the overhangs of the `interface_layers` layers just above the gap; base: the rest.
// Outputs are unions (disjoint, outer contours counter-clockwise), base and interface disjoint.
//
// Cost: Clipper's sweeps grow with all the edges sharing a scan line, so columns are kept as
// separate islands with bounding boxes and each operation sees only what its box meets; a
// column the part does not touch is opened once for all the layers it passes down unchanged.
// Per-layer work runs in parallel (TBB), the downward pass (and the footprint for
// `build_plate_only`) is sequential. Every result depends only on the input, never on the
// scheduling (deterministic).

#include <vector>

#include <moldcell/core/progress.hpp>

#include "clipper_util.hpp"

namespace moldcell::fabrication {

struct SupportParams {
  /// A surface leaning more than this from the vertical needs support, degrees; 0..89; default
  /// 55 (SliceParams::support_angle_deg). A step of more than `line_width_mm` per layer needs
  /// support whatever the angle (at 0.2 mm layers and 0.45 mm lines: beyond 66°).
  double angle_deg = 55;
  /// Empty layers between the support's top and the part above (and between a part's top and
  /// support resting on it); 0..10; default 1.
  int z_gap_layers = 1;
  /// Horizontal clearance between support and part on every layer, mm; >= 0; default 0.6.
  double xy_gap_mm = 0.6;
  /// Top layers of each support column printed as dense interface; 0..10; default 2.
  int interface_layers = 2;
  /// Support extrusion width, mm; > 0; default 0.45 (also the smoothing scale and the cap on
  /// the self-supported step).
  double line_width_mm = 0.45;
  /// Overhang islands (per layer) smaller than this get no support, mm²; >= 0; default 1.
  double min_area_mm2 = 1.0;
  /// Support only where the column reaches the bed without meeting the part.
  bool build_plate_only = false;
};

struct SupportLayers {
  std::vector<Paths> base;       ///< per layer index: area to fill with sparse support
  std::vector<Paths> interface;  ///< per layer index: area to fill with dense interface
  /// Area that needed support, summed over layers, mm² (overhangs after the sliver and
  /// min-area filters, before `build_plate_only` removes what cannot reach the bed).
  double overhang_area_mm2 = 0;
};

/// Support areas for a stack of layers. `slices[i]` is the part's cross-section (union of all
/// objects) of layer i, whose top is at `layer_z_mm[i]` with thickness `layer_height_mm[i]`
/// (layer 0 on the bed); the three vectors have the same size (asserted), as have base and
/// interface of the result. Deterministic. Cancellation is polled per layer: a cancelled run
/// returns an empty SupportLayers (no layers); the caller reports ErrorCode::Cancelled.
SupportLayers generate_supports(const std::vector<Paths>& slices, const std::vector<double>& layer_z_mm,
                                const std::vector<double>& layer_height_mm, const SupportParams& params,
                                core::Progress* progress = nullptr);

}  // namespace moldcell::fabrication
