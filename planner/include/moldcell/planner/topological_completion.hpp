#pragma once
// Topological completion of the cut layout: after the paper's membrane test (§4.2) and before
// meshing, every silicone piece is made a topological ball (b1 = 0) by construction.
//
// Three steps on the per-edge cut flags, in this order:
// 1. Pruning. The additional-membrane edges are grouped into patches (two cut edges belong to the
//    same patch when a tet contains both). A patch whose membrane area is below
//    min_patch_area_rel × the object's surface area is un-cut: the membrane test leaves such
//    scattered fragments where loops graze M. The area of a cut edge e is estimated by its dual
//    share of the volume, Σ_{tets t ∋ e} V_t / (2|e|) (the Voronoi relation V = Σ_e |e| A_e / 3
//    with each tet's volume shared equally by its six edges; within 25% of the meshed area).
// 2. Floating pieces. A piece that does not touch ∂H (silicone enclosed by membranes) is merged
//    into a neighbouring piece that does (through a chain of pieces if need be, breadth first) by
//    un-cutting the additional edges between them. A piece that is enclosed by parting edges
//    only stays floating and is reported (CompletionStats::unmerged_floating_pieces).
// 3. Ball growing, in every piece with b1 > 0 and only there. A region R grows inside the piece
//    P vertex by vertex, Prim-like, from the piece's ∂H vertex of least escape-path distance,
//    always taking the frontier vertex of least distance (so the region floods P from ∂H inwards
//    along the escape paths, and handles are cut where the fronts meet, across the handle).
//    R is the subcomplex of the cut complex X spanned by its vertices. Adding v, joined to R by
//    the uncut edges to the set W of its region neighbours, adds the cone v * K(W), where K(W) is
//    the part of link(v) on W (its edges: w1w2 uncut with v, w1, w2 a triangle). Mayer–Vietoris:
//      b1(R ∪ v*K) = b1(R) − rank(H1 K → H1 R) + (b0(K) − 1),
//    so adding v never raises b1 when K(W) is connected. Such vertices are added with all of W;
//    a vertex whose K(W) is disconnected waits (it is looked at again when a neighbour joins R)
//    and, only when no other frontier vertex is left, the waiting vertex of least distance is
//    forced: it keeps the largest component of K(W) and the edges to the other components are
//    cut (EdgeCut::Topological). Cutting an edge (v, w) with w in R removes no simplex of R (each
//    contains v). R starts as one vertex (b1 = 0) and ends as P, so the completed piece is
//    acyclic. Blisters (b2 > 0) are harmless and may remain.
// The planner then recomputes the Betti numbers independently (cut_topology.hpp): the metric,
// not the growth, certifies the result.

#include <cstddef>
#include <vector>

#include <moldcell/core/config.hpp>

namespace moldcell::planner {

struct CompletionParams {
  /// Run the three steps (pruning, floating-piece merge, ball growing). false: the cut layout is
  /// meshed as the escape paths and the membrane test leave it, handles and all. Default true.
  bool enabled = true;
  /// Additional-membrane patches with an estimated area below this fraction of the object's
  /// surface area are un-cut before the ball growing (0 keeps every patch). Range [0, 1],
  /// default 0.002.
  double min_patch_area_rel = 0.002;
  /// Merge pieces that do not touch ∂H into a neighbour that does by un-cutting the additional
  /// edges between them. Default true.
  bool merge_floating = true;
};
void describe(CompletionParams& p, core::FieldVisitor& v);

/// What the completion did (plan.json "completion"). Areas are the dual-area estimates above, mm².
struct CompletionStats {
  std::size_t paper_edges = 0;    ///< additional edges from the membrane test
  std::size_t paper_patches = 0;  ///< their patches
  double paper_area_mm2 = 0;
  /// Area of each of those patches / the object's surface area, largest first (what
  /// min_patch_area_rel is compared with).
  std::vector<double> patch_area_rel;
  std::size_t pruned_edges = 0;  ///< of the paper_edges, un-cut as tiny patches
  std::size_t pruned_patches = 0;
  double pruned_area_mm2 = 0;
  std::size_t floating_pieces = 0;           ///< pieces off ∂H before the merge (crumbs included)
  std::size_t merged_pieces = 0;             ///< of those, merged into a piece on ∂H
  std::size_t merge_uncut_edges = 0;         ///< additional edges un-cut by the merge
  std::size_t unmerged_floating_pieces = 0;  ///< enclosed by parting edges only: left floating
  std::size_t pieces_with_handles = 0;       ///< pieces with b1 > 0 before the ball growing
  std::size_t handles = 0;                   ///< the sum of their b1
  std::size_t completion_edges = 0;          ///< edges the ball growing cut
  std::size_t forced_vertices = 0;           ///< vertices that were forced (each cut ≥ 1 edge)
  double completion_area_mm2 = 0;
};

}  // namespace moldcell::planner
