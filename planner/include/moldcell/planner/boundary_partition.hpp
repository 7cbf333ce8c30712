#pragma once
// Boundary partition (paper §4.1): ∂H split into ∂H1 and ∂H2 by greedy region growing from the
// faces whose normals best match d1 and d2, in order of alignment.

#include <cstdint>
#include <vector>

#include <moldcell/core/math.hpp>
#include <moldcell/planner/tet_volume.hpp>

namespace moldcell::planner {

/// Per hull face 1 (∂H1) or 2 (∂H2). `hull_faces` index `points`; the hull must be closed and
/// connected (every face is reached). d1, d2 unit vectors.
std::vector<std::uint8_t> partition_boundary(const std::vector<core::Vec3>& points,
                                             const std::vector<std::array<std::uint32_t, 3>>& hull_faces,
                                             const core::Vec3& d1, const core::Vec3& d2);

}  // namespace moldcell::planner
