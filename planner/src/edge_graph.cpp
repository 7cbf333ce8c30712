#include "edge_graph.hpp"

#include <algorithm>
#include <queue>

#include <moldcell/core/error.hpp>
#include <moldcell/planner/tet_volume.hpp>

namespace moldcell::planner {
namespace {

// Rows of (u < v) pairs bucketed by u, each row sorted and deduplicated.
EdgeGraph from_buckets(std::size_t n, std::vector<std::uint32_t>& count, const auto& for_each_pair) {
  std::vector<std::uint32_t> start(n + 1, 0);
  for (std::size_t i = 0; i < n; ++i) start[i + 1] = start[i] + count[i];
  std::vector<std::uint32_t> cursor(start.begin(), start.end() - 1);
  std::vector<std::uint32_t> upper(start[n]);
  for_each_pair([&](std::uint32_t a, std::uint32_t b) { upper[cursor[a]++] = b; });
  EdgeGraph g;
  g.first_edge.assign(n + 1, 0);
  g.edges.reserve(upper.size() / 2);
  for (std::size_t u = 0; u < n; ++u) {
    auto first = upper.begin() + start[u], last = upper.begin() + start[u + 1];
    std::sort(first, last);
    last = std::unique(first, last);
    g.first_edge[u] = static_cast<std::uint32_t>(g.edges.size());
    for (auto it = first; it != last; ++it) g.edges.push_back({static_cast<std::uint32_t>(u), *it});
  }
  g.first_edge[n] = static_cast<std::uint32_t>(g.edges.size());
  g.adj_offset.assign(n + 1, 0);
  for (const auto& e : g.edges) ++g.adj_offset[e[0] + 1], ++g.adj_offset[e[1] + 1];
  for (std::size_t i = 0; i < n; ++i) g.adj_offset[i + 1] += g.adj_offset[i];
  g.adj_target.resize(2 * g.edges.size());
  g.adj_edge.resize(2 * g.edges.size());
  std::vector<std::uint32_t> fill(g.adj_offset.begin(), g.adj_offset.end() - 1);
  for (std::uint32_t id = 0; id < g.edges.size(); ++id) {
    const auto [u, v] = g.edges[id];
    g.adj_target[fill[u]] = v, g.adj_edge[fill[u]++] = id;
    g.adj_target[fill[v]] = u, g.adj_edge[fill[v]++] = id;
  }
  return g;
}

}  // namespace

std::uint32_t EdgeGraph::find(std::uint32_t a, std::uint32_t b) const {
  if (a > b) std::swap(a, b);
  const auto first = edges.begin() + first_edge[a], last = edges.begin() + first_edge[a + 1];
  const auto it = std::lower_bound(first, last, b, [](const auto& e, std::uint32_t v) { return e[1] < v; });
  return (it != last && (*it)[1] == b) ? static_cast<std::uint32_t>(it - edges.begin()) : kNone;
}

EdgeGraph build_edge_graph(std::size_t n, std::span<const std::array<std::uint32_t, 4>> tets) {
  std::vector<std::uint32_t> count(n, 0);
  for (const auto& t : tets)
    for (const auto& e : kTetEdges) ++count[std::min(t[e[0]], t[e[1]])];
  return from_buckets(n, count, [&](const auto& emit) {
    for (const auto& t : tets)
      for (const auto& e : kTetEdges) emit(std::min(t[e[0]], t[e[1]]), std::max(t[e[0]], t[e[1]]));
  });
}

EdgeGraph build_edge_graph(std::size_t n, std::span<const std::array<std::uint32_t, 2>> edges) {
  std::vector<std::uint32_t> count(n, 0);
  for (const auto& e : edges) {
    MOLDCELL_ASSERT(e[0] < n && e[1] < n && e[0] != e[1]);
    ++count[std::min(e[0], e[1])];
  }
  return from_buckets(n, count, [&](const auto& emit) {
    for (const auto& e : edges) emit(std::min(e[0], e[1]), std::max(e[0], e[1]));
  });
}

std::vector<std::array<std::uint32_t, 6>> tet_edge_ids(const EdgeGraph& graph,
                                                       std::span<const std::array<std::uint32_t, 4>> tets) {
  std::vector<std::array<std::uint32_t, 6>> ids(tets.size());
  for (std::size_t t = 0; t < tets.size(); ++t)
    for (int e = 0; e < 6; ++e) {
      ids[t][e] = graph.find(tets[t][kTetEdges[e][0]], tets[t][kTetEdges[e][1]]);
      MOLDCELL_ASSERT(ids[t][e] != kNone);
    }
  return ids;
}

ShortestPathForest multi_source_dijkstra(const EdgeGraph& graph, std::span<const double> edge_weight,
                                         std::span<const std::uint32_t> sources,
                                         std::span<const double> offset) {
  const auto n = graph.vertex_count();
  MOLDCELL_ASSERT(edge_weight.size() == graph.edges.size() && offset.size() == sources.size());
  ShortestPathForest f;
  f.distance.assign(n, std::numeric_limits<double>::infinity());
  f.destination.assign(n, kNone);
  f.predecessor.assign(n, kNone);
  // Heap entries (distance, vertex); stale entries are skipped when popped.
  using Entry = std::pair<double, std::uint32_t>;
  std::vector<Entry> heap;
  heap.reserve(n);
  for (std::size_t i = 0; i < sources.size(); ++i) {
    const auto s = sources[i];
    MOLDCELL_ASSERT(s < n && offset[i] >= 0);
    if (offset[i] < f.distance[s] || (offset[i] == f.distance[s] && s < f.destination[s])) {
      f.distance[s] = offset[i];
      f.destination[s] = s;
      heap.emplace_back(offset[i], s);
    }
  }
  const auto greater = std::greater<Entry>{};
  std::make_heap(heap.begin(), heap.end(), greater);
  std::vector<std::uint8_t> done(n, 0);
  while (!heap.empty()) {
    std::pop_heap(heap.begin(), heap.end(), greater);
    const auto [d, u] = heap.back();
    heap.pop_back();
    if (done[u] || d > f.distance[u]) continue;
    done[u] = 1;
    for (auto k = graph.adj_offset[u]; k < graph.adj_offset[u + 1]; ++k) {
      const auto v = graph.adj_target[k];
      if (done[v]) continue;
      const double nd = d + edge_weight[graph.adj_edge[k]];
      if (nd < f.distance[v] || (nd == f.distance[v] && u < f.predecessor[v])) {
        f.distance[v] = nd;
        f.predecessor[v] = u;
        f.destination[v] = f.destination[u];
        heap.emplace_back(nd, v);
        std::push_heap(heap.begin(), heap.end(), greater);
      }
    }
  }
  return f;
}

}  // namespace moldcell::planner
