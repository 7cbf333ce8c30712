#pragma once
// Placement: auto-orientation of each part and arrangement of all parts on the bed (internal to
// the slicer, the first stage of slice()).
//
// Orientation. The candidate "down" directions are the six axis directions and the outward
// normals of the 20 largest planar face clusters of at least 0.2 % of the surface (triangles
// whose normals lie within 1° of the cluster's seed and whose vertices lie within 0.05 mm of its
// plane, grown over shared edges; then, among the 200 largest, coplanar clusters that do not
// touch are merged) — a mold shell half's flat base is one such cluster. Each candidate is
// scored by
//
//   cost = overhang_mm2 − 0.05 · contact_mm2 + 0.02 · area_mm2 · height_mm / diagonal_mm
//          + (turned ? 0.05 · overhang_as_given_mm2 : 0)
//
// where overhang_mm2 is the area of the faces that need support (see
// PlacementParams::support_angle_deg) except those lying on the bed (all three vertices within
// 0.05 mm of the lowest point), contact_mm2 the area of the downward faces on the bed, area_mm2
// the part's surface area and diagonal_mm its bounding-box diagonal. 1 mm² of overhang outweighs
// 20 mm² of contact; the height term (at most 2 % of the surface area) keeps a part from being
// stood on its edge to save a little support, and a turn must save more than 5 % of the given
// orientation's overhang (a bowl stays on its base). The given orientation wins exact ties. The cheapest
// candidate that fits the build volume is taken, trying rotations about Z by 0° and 90°, by the angle of the
// footprint's minimum-area bounding rectangle (from the convex hull of the projected vertices)
// and, when none of those fits, the first whole degree that does.
//
// Rotations onto an axis direction are exact (entries 0 and ±1), so a face that was flat stays
// flat to the bit; after any rotation the mesh is lowered to z = 0 and vertices within 1e-6 mm
// of the bed are set to exactly 0, so a base that was tilted lies flat too.
//
// Arrangement. Each part's footprint is its bounding box in x and y. The boxes, grown by the
// spacing, are packed bottom-left on a skyline (largest first, each also tried turned by 90°),
// over the bed less the edge margin; the packed group is then centred on the bed, as
// PrusaSlicer's arrange does. A single part ends up centred.

#include <vector>

#include <moldcell/core/error.hpp>
#include <moldcell/core/mesh.hpp>
#include <moldcell/fabrication/slicer.hpp>

namespace moldcell::fabrication {

struct PlacementParams {
  /// Rotate each part to the orientation of least support (see above); when false the given
  /// orientation is kept (the part is only lowered to z = 0 and arranged; no turn about Z).
  bool auto_orient = true;
  /// A face needs support when it leans more than this from the vertical, degrees (a flat ceiling
  /// leans 90°, a vertical wall 0°): its unit normal n has n · down > sin(support_angle_deg),
  /// i.e. it points within 90° − support_angle_deg of straight down; 0..89; default 55.
  double support_angle_deg = 55;
  /// Free gap between the bounding boxes of neighbouring parts, mm; ≥ 0; default 6.
  double spacing_mm = 6;
  /// Kept free along every bed edge (skirt, brim), mm; ≥ 0; default 5.
  double edge_margin_mm = 5;
  /// Bed size in x and y and the highest printable z, mm; > 0; default 200 each.
  double bed_x_mm = 200, bed_y_mm = 200, max_z_mm = 200;
};

struct Placement {
  /// Per part, in input order: rotated, resting on z = 0, moved to its place on the bed (mm).
  std::vector<core::Mesh> meshes;
  /// Per part, in input order: name, rotation (row-major 3×3, proper: det = +1), final bounding
  /// box, overhang areas before and after orientation. The mesh is R · (p − c) + t, where c is
  /// the centre of the input bounding box and t the translation to its place.
  std::vector<PlacedPart> parts;
};

/// Orients and arranges the parts. Errors (core::ErrorCode::InvalidArgument, one sentence):
/// parameters out of range; a part with no triangles; a part that does not fit the build volume
/// in any orientation tried (naming it, its size, the bed and the fixes: scale it down or split
/// it); parts that fit one by one but not together (naming those that got no room and suggesting
/// a separate run for them).
[[nodiscard]] core::Result<Placement> place_parts(const std::vector<SlicePart>& parts,
                                                  const PlacementParams& params);

}  // namespace moldcell::fabrication
