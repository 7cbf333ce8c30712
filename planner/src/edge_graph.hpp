#pragma once
// The edge graph of a tet mesh in CSR form, and the multi-source Dijkstra over it (binary heap
// on flat arrays).

#include <array>
#include <cstdint>
#include <limits>
#include <span>
#include <vector>

namespace moldcell::planner {

inline constexpr std::uint32_t kNone = std::numeric_limits<std::uint32_t>::max();

struct EdgeGraph {
  /// Unique edges (u < v), sorted by u then v; the index is the edge id.
  std::vector<std::array<std::uint32_t, 2>> edges;
  /// edges with u == i are edge ids [first_edge[i], first_edge[i + 1]).
  std::vector<std::uint32_t> first_edge;
  /// Adjacency (both directions): neighbours of i are adj_target[adj_offset[i] .. adj_offset[i+1]),
  /// reached over edge adj_edge[...].
  std::vector<std::uint32_t> adj_offset, adj_target, adj_edge;

  std::size_t vertex_count() const { return adj_offset.empty() ? 0 : adj_offset.size() - 1; }
  /// Edge id of (a, b), or kNone.
  std::uint32_t find(std::uint32_t a, std::uint32_t b) const;
};

/// The graph of the edges of `cells` (each cell's corners pairwise; tets give 6 edges).
EdgeGraph build_edge_graph(std::size_t vertex_count, std::span<const std::array<std::uint32_t, 4>> tets);
/// Graph from an explicit edge list (pairs in any order, duplicates allowed).
EdgeGraph build_edge_graph(std::size_t vertex_count, std::span<const std::array<std::uint32_t, 2>> edges);
/// Per tet, the edge ids of its local edges in kTetEdges order.
std::vector<std::array<std::uint32_t, 6>> tet_edge_ids(const EdgeGraph& graph,
                                                       std::span<const std::array<std::uint32_t, 4>> tets);

/// The shortest-path forest of a multi-source Dijkstra.
struct ShortestPathForest {
  std::vector<double> distance;            ///< +inf when unreachable
  std::vector<std::uint32_t> destination;  ///< the source the shortest path ends at, kNone if unreachable
  std::vector<std::uint32_t> predecessor;  ///< next vertex towards the destination, kNone at sources
};

/// One Dijkstra from every source s at initial distance offset[s] (λ_w); edge_weight per edge id,
/// non-negative. Ties are broken towards the smaller vertex id so the result is deterministic.
ShortestPathForest multi_source_dijkstra(const EdgeGraph& graph, std::span<const double> edge_weight,
                                         std::span<const std::uint32_t> sources,
                                         std::span<const double> offset);

}  // namespace moldcell::planner
