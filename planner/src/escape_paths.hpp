#pragma once
// Distances to M over the tet volume and the escape-path forest (internal to the planner).

#include <cstdint>
#include <vector>

#include <moldcell/core/error.hpp>
#include <moldcell/core/progress.hpp>
#include <moldcell/planner/escape_paths.hpp>
#include <moldcell/planner/tet_volume.hpp>

#include "edge_graph.hpp"
#include "surface_index.hpp"

namespace moldcell::planner {

/// Euclidean distances (mm) of every point and every edge midpoint to M. Points: exact (tree
/// queries, each hinted by a neighbour nearer to M). Midpoints within 4 edge lengths of M: the
/// nearest of the faces of M around the ends' closest points (an upper bound; on igea it differs
/// from the exact distance as little as the far-field rule below, mean 0.25% of an edge). Farther
/// midpoints take the mean of the two ends (error < edge/32, except across the medial axis, where
/// it is under half an edge).
struct DistanceField {
  std::vector<double> point;
  std::vector<double> edge_midpoint;
};
/// `object_mesh` is M with its vertices numbered as the volume's object points (the first
/// points). Parallel (TBB); object points get 0. Errors: Cancelled.
core::Result<DistanceField> distance_to_object(const TetVolume& volume, const EdgeGraph& graph,
                                               const SurfaceIndex& object, const core::Mesh& object_mesh,
                                               core::Progress& progress);

struct EscapePaths {
  ShortestPathForest forest;
  std::vector<std::uint8_t> point_side;  ///< 1/2: side of ∂H the path ends on
  std::vector<std::uint8_t>
      hull_point_side;  ///< per point: side of a hull point (0 elsewhere, 3 on the interface)
  std::size_t source_count = 0;
  double offset_radius_mm = 0;  ///< R of ∂F
};

/// Per-point side of the hull (1, 2, 3 = both, 0 = not on the hull) from volume.hull_side.
std::vector<std::uint8_t> hull_point_sides(const TetVolume& volume);

/// Edge weights and the forest. Errors: InvalidMesh when a part of the volume cannot reach ∂H.
core::Result<EscapePaths> escape_paths(const TetVolume& volume, const EdgeGraph& graph,
                                       const DistanceField& distance, const EscapePathParams& params);

}  // namespace moldcell::planner
