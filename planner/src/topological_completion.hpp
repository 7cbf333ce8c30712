#pragma once
// The topological completion of the per-edge cut flags (see the public header for the method).

#include <array>
#include <cstdint>
#include <span>
#include <vector>

#include <moldcell/planner/tet_volume.hpp>
#include <moldcell/planner/topological_completion.hpp>

#include "cut_topology_impl.hpp"
#include "edge_graph.hpp"
#include "membrane_edges.hpp"

namespace moldcell::planner {

/// The tet complex the cut flags live on, with what cut_complex() needs.
struct CutVolume {
  const TetVolume& volume;
  const std::vector<std::array<std::int32_t, 4>>& tet_neighbors;
  const EdgeGraph& graph;
  const std::vector<std::array<std::uint32_t, 6>>& tet_edges;
  const std::vector<std::int32_t>& object_face_shell;
  int shells = 0;
};

/// Betti numbers of the pieces for per-edge flags (any kind other than None is a cut).
CutComplex cut_complex(const CutVolume& cv, const std::vector<EdgeCut>& cut);

/// Per edge id, the dual-area estimate Σ_{t ∋ e} V_t / (2|e|) (mm²).
std::vector<double> edge_dual_area(const TetVolume& volume, const EdgeGraph& graph,
                                   const std::vector<std::array<std::uint32_t, 6>>& tet_edges);

struct PruneResult {
  std::size_t patches = 0, edges = 0;
  double area_mm2 = 0;
  std::vector<double> patch_area_mm2;  ///< largest first
  std::size_t pruned_patches = 0, pruned_edges = 0;
  double pruned_area_mm2 = 0;
};
/// Groups the Additional edges into patches (edges sharing a tet) and un-cuts each patch whose
/// summed `edge_area` is below `min_area_mm2`.
PruneResult prune_small_patches(const std::vector<std::array<std::uint32_t, 6>>& tet_edges,
                                const std::vector<double>& edge_area, double min_area_mm2,
                                std::vector<EdgeCut>& cut);

struct MergeResult {
  std::size_t floating = 0, merged = 0, uncut_edges = 0, unmerged = 0;
};
/// Merges every piece without a point on ∂H into a neighbouring piece that has one (breadth
/// first over pieces joined by Additional edges) by un-cutting the Additional edges between it
/// and its parent piece.
MergeResult merge_floating_pieces(const TetVolume& volume, const EdgeGraph& graph, std::vector<EdgeCut>& cut);

struct GrowthResult {
  std::size_t cut_edges = 0, forced_vertices = 0;
};
/// Ball growing in every piece p with grow[p] != 0 (pieces as point_piece labels them, i.e. the
/// components of the points over uncut edges): cuts EdgeCut::Topological edges until the piece is
/// acyclic. `priority` per point (the escape-path distance): the growth order.
GrowthResult grow_balls(const TetVolume& volume, const EdgeGraph& graph,
                        const std::vector<std::array<std::uint32_t, 6>>& tet_edges,
                        std::span<const double> priority, const std::vector<std::int32_t>& point_piece,
                        const std::vector<std::uint8_t>& grow, std::vector<EdgeCut>& cut);

struct Completion {
  CompletionStats stats;
  CutComplex complex;  ///< the final pieces, recomputed from the completed flags
};
/// The three steps of the completion (or none when !params.enabled), then the final topology.
Completion complete_cut_layout(const CutVolume& cv, std::span<const double> priority, double object_area_mm2,
                               const CompletionParams& params, std::vector<EdgeCut>& cut);

}  // namespace moldcell::planner
