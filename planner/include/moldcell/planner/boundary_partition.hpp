#pragma once
// Boundary partition (paper §4.1): ∂H split into ∂H1 and ∂H2.
//
// The paper grows two regions greedily from the faces whose normals best match d1 and d2. The
// hard shell that later holds the silicone is two rigid halves, and a half can only lift
// straight off a convex ∂H along ±l if its contact is the part of ∂H that faces l: the split must
// be the silhouette of ∂H seen along l. So ∂H1 is the set of faces whose outward normal has
// n · l > 0 with l = normalize(d1 − d2) (the shells lift along ±l), ∂H2 the rest. For d2 = −d1
// this is exactly what the region growing gives (each region takes every face its direction
// sees before the other region can reach it); for other pairs it is the split a two-piece shell
// can realise, so the silicone pieces and the shell halves agree on ∂H.

#include <cstdint>
#include <vector>

#include <moldcell/core/math.hpp>
#include <moldcell/planner/tet_volume.hpp>

namespace moldcell::planner {

/// The lift axis of the shell halves for parting directions d1, d2 (unit): normalize(d1 − d2).
core::Vec3 lift_axis(const core::Vec3& d1, const core::Vec3& d2);

/// Per hull face 1 (∂H1: n · lift_axis(d1, d2) > 0) or 2 (∂H2). `hull_faces` index `points`,
/// oriented out of the hull. d1, d2 unit vectors, not equal.
std::vector<std::uint8_t> partition_boundary(const std::vector<core::Vec3>& points,
                                             const std::vector<std::array<std::uint32_t, 3>>& hull_faces,
                                             const core::Vec3& d1, const core::Vec3& d2);

}  // namespace moldcell::planner
