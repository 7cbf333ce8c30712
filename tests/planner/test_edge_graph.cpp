// The tet edge graph and the multi-source Dijkstra against a brute-force reference.

#include <catch2/catch.hpp>

#include <random>

#include <moldcell/planner/tet_volume.hpp>

#include "edge_graph.hpp"

using namespace moldcell::planner;

namespace {

// Bellman-Ford relaxation to a fixed point: slow, obviously right.
std::vector<double> brute_force(std::size_t n, const std::vector<std::array<std::uint32_t, 2>>& edges,
                                const std::vector<double>& w, const std::vector<std::uint32_t>& sources,
                                const std::vector<double>& offset) {
  std::vector<double> d(n, std::numeric_limits<double>::infinity());
  for (std::size_t i = 0; i < sources.size(); ++i) d[sources[i]] = std::min(d[sources[i]], offset[i]);
  for (bool changed = true; changed;) {
    changed = false;
    for (std::size_t e = 0; e < edges.size(); ++e)
      for (int k = 0; k < 2; ++k) {
        const auto a = edges[e][k], b = edges[e][1 - k];
        if (d[a] + w[e] < d[b]) d[b] = d[a] + w[e], changed = true;
      }
  }
  return d;
}

}  // namespace

TEST_CASE("tet edge graph has the six edges of a tet once and finds them", "[planner][graph]") {
  const std::vector<std::array<std::uint32_t, 4>> tets{{0, 1, 2, 3}, {1, 2, 3, 4}};
  const auto g = build_edge_graph(5, tets);
  CHECK(g.edges.size() == 9);  // 6 + 3 new edges from corner 4
  for (const auto& e : g.edges) CHECK(e[0] < e[1]);
  CHECK(g.find(3, 1) != kNone);
  CHECK(g.find(0, 4) == kNone);
  const auto ids = tet_edge_ids(g, tets);
  for (std::size_t t = 0; t < tets.size(); ++t)
    for (int e = 0; e < 6; ++e) {
      const auto [a, b] = g.edges[ids[t][e]];
      const auto x = tets[t][kTetEdges[e][0]], y = tets[t][kTetEdges[e][1]];
      CHECK(((a == x && b == y) || (a == y && b == x)));
    }
  std::size_t degree_sum = 0;
  for (std::uint32_t v = 0; v < 5; ++v) degree_sum += g.adj_offset[v + 1] - g.adj_offset[v];
  CHECK(degree_sum == 2 * g.edges.size());
}

TEST_CASE("multi-source Dijkstra matches brute force on random graphs", "[planner][graph]") {
  std::mt19937 rng(12345);
  for (int trial = 0; trial < 200; ++trial) {
    const std::size_t n = 2 + rng() % 40;
    std::vector<std::array<std::uint32_t, 2>> edges;
    const std::size_t m = rng() % (3 * n);
    for (std::size_t i = 0; i < m; ++i) {
      const auto a = static_cast<std::uint32_t>(rng() % n), b = static_cast<std::uint32_t>(rng() % n);
      if (a != b) edges.push_back({a, b});
    }
    const auto g = build_edge_graph(n, edges);
    // Weights per unique edge; some zero and some equal, to exercise ties.
    std::vector<double> w(g.edges.size());
    for (auto& x : w) x = (rng() % 5 == 0) ? 0.0 : static_cast<double>(rng() % 7) * 0.5;
    std::vector<std::uint32_t> sources;
    std::vector<double> offset;
    const std::size_t ns = 1 + rng() % 4;
    for (std::size_t i = 0; i < ns; ++i) {
      sources.push_back(static_cast<std::uint32_t>(rng() % n));
      offset.push_back(static_cast<double>(rng() % 4));
    }
    const auto f = multi_source_dijkstra(g, w, sources, offset);
    const auto ref = brute_force(n, g.edges, w, sources, offset);
    for (std::uint32_t v = 0; v < n; ++v) {
      REQUIRE(f.distance[v] == Approx(ref[v]).margin(1e-12));
      if (!std::isfinite(ref[v])) {
        CHECK(f.destination[v] == kNone);
        continue;
      }
      // The forest is consistent: a source ends its own path at its offset; every other point's
      // distance is its predecessor's plus the edge, and it shares the predecessor's destination.
      const auto p = f.predecessor[v];
      if (p == kNone) {
        CHECK(f.destination[v] == v);
        bool is_source = false;
        for (std::size_t i = 0; i < ns; ++i) is_source |= sources[i] == v && offset[i] == f.distance[v];
        CHECK(is_source);
      } else {
        const auto e = g.find(v, p);
        REQUIRE(e != kNone);
        CHECK(f.distance[v] == Approx(f.distance[p] + w[e]).margin(1e-12));
        CHECK(f.destination[v] == f.destination[p]);
      }
    }
  }
}
