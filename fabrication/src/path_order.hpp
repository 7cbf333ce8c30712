#pragma once
// Print order within a layer and the travel between paths: islands nearest first; in each
// island the perimeters (inner to outer, or outer first), then thin walls and gap fill, then
// infill, each group nearest-neighbour with open lines flipped to their nearer end and loops
// started at their seam; travel that would cross a wall of the island is routed along the
// wall's centre line when that detour is short enough, and otherwise retracts.

#include <string>
#include <vector>

#include <moldcell/core/toolpath.hpp>

#include "clipper_util.hpp"

namespace moldcell::fabrication {

enum class SeamPosition { Aligned, Nearest, Rear };

struct OrderParams {
  SeamPosition seam = SeamPosition::Aligned;
  /// Where an aligned seam is pulled to (the same point on every layer of the object), mm.
  core::Vec2 seam_reference;
  bool avoid_crossing_perimeters = true;
  double max_detour_percent = 200;
  /// Travel shorter than this never retracts (the writer's rule too), mm.
  double retract_before_travel_mm = 2;
};

/// The paths of one island in print order: first the perimeter trees (each an outer or hole
/// contour's loops, printed one after the other in the given order; the trees nearest first),
/// then each group, nearest-neighbour.
struct IslandWork {
  std::vector<std::vector<core::ExtrusionPath>> perimeter_trees;
  std::vector<std::vector<core::ExtrusionPath>> groups;
  /// The island's area (travel inside it crosses no wall) and the contours to route along.
  Paths area;
  Paths travel_area;
  core::Vec2 anchor;  ///< a point of the island, for ordering islands
};

/// Appends the ordered paths of `islands` to `out`, starting from `position`, which it updates
/// to where the nozzle ends.
void order_islands(std::vector<IslandWork>& islands, const OrderParams& params, core::Vec2& position,
                   std::vector<core::ExtrusionPath>& out);

/// Perimeter loops by depth (loops[0] the external ones) gathered into trees: each loop at depth
/// k hangs under the loop at depth k−1 nearest to it, so that one contour's loops print together
/// (PrusaSlicer's perimeter tree). Returns, per tree, (depth, loop) in print order: deepest first,
/// or the external loop first.
std::vector<std::vector<std::pair<int, Path>>> perimeter_trees(const std::vector<Paths>& loops,
                                                               bool external_first);

/// Starts a closed loop at its seam vertex (rotates the points).
void place_seam(core::ExtrusionPath& loop, SeamPosition seam, core::Vec2 reference, core::Vec2 position);

}  // namespace moldcell::fabrication
