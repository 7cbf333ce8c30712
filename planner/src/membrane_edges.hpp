#pragma once
// The parting and additional-membrane edge flags (internal to the planner).

#include <cstdint>
#include <vector>

#include <moldcell/core/error.hpp>
#include <moldcell/core/progress.hpp>
#include <moldcell/planner/membrane_edges.hpp>
#include <moldcell/planner/tet_volume.hpp>

#include "edge_graph.hpp"
#include "escape_paths.hpp"
#include "surface_index.hpp"

namespace moldcell::planner {

/// Why an edge is cut. Topological cuts are added by the completion (topological_completion.hpp)
/// and are meshed as additional membranes.
enum class EdgeCut : std::uint8_t { None = 0, Parting = 1, Additional = 2, Topological = 3 };

struct MembraneEdgeStats {
  std::size_t parting = 0;
  std::size_t additional = 0;
  std::size_t loops_tested = 0;     ///< same-side edges whose loop was built
  std::size_t triangles_built = 0;  ///< spanning-surface triangles over all loops
  std::size_t triangles_exact = 0;  ///< of those, tested exactly against M (the rest: ball rejection)
};

struct MembraneEdges {
  std::vector<EdgeCut> cut;  ///< per edge id
  MembraneEdgeStats stats;
};

/// ∂H for the boundary paths between two escape-path ends: the radial projection (from `centre`)
/// of the chord between them onto ∂H, sampled every `step_mm`.
struct HullQuery {
  const SurfaceIndex* surface = nullptr;
  core::Vec3 centre;
  double step_mm = 1;
  double clearance_mm = 0;  ///< a lower bound of the distance from ∂H to M
};

/// `object` is M (`object_mesh` its triangles, numbered like the volume's object points).
/// Parallel (TBB). Errors: Cancelled.
core::Result<MembraneEdges> membrane_edges(const TetVolume& volume, const EdgeGraph& graph,
                                           const DistanceField& distance, const EscapePaths& paths,
                                           const core::Mesh& object_mesh, const SurfaceIndex& object,
                                           const HullQuery& hull, const MembraneEdgeParams& params,
                                           core::Progress& progress);

/// Per-tet masks for the membrane stage from per-edge flags (Topological cuts count as additional).
EdgeCuts tet_edge_cuts(const std::vector<std::array<std::uint32_t, 6>>& tet_edges,
                       const std::vector<EdgeCut>& cut);

}  // namespace moldcell::planner
