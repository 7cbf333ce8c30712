#pragma once
// A synthetic TetVolume for the membrane tests: an n³ box of unit cubes, each split into the 6
// Kuhn tets (the split is the same in every cube, so the mesh is conforming), optionally minus a
// cubic hole of cells that plays the object M. Hull faces are the box boundary, object faces the
// hole boundary, oriented as tet_volume.hpp asks.

#include <algorithm>
#include <array>
#include <cstdint>
#include <functional>
#include <map>
#include <utility>
#include <vector>

#include <moldcell/planner/tet_volume.hpp>

namespace moldcell::planner::test {

struct Grid {
  TetVolume volume;
  int n = 0;
  int hole_lo = 0, hole_hi = 0;  ///< hole cells [lo, hi)³; empty when lo == hi
};

inline Grid make_grid(int n, int hole_lo = 0, int hole_hi = 0, double spacing_mm = 1.0) {
  Grid g;
  g.n = n;
  g.hole_lo = hole_lo;
  g.hole_hi = hole_hi;
  auto& vol = g.volume;
  const int m = n + 1;
  auto id = [m](int i, int j, int k) { return std::uint32_t((k * m + j) * m + i); };
  for (int k = 0; k < m; ++k)
    for (int j = 0; j < m; ++j)
      for (int i = 0; i < m; ++i) vol.points.push_back({i * spacing_mm, j * spacing_mm, k * spacing_mm});
  auto in_hole = [&](int i, int j, int k) {
    return i >= hole_lo && i < hole_hi && j >= hole_lo && j < hole_hi && k >= hole_lo && k < hole_hi;
  };
  static constexpr std::array<std::array<int, 3>, 6> perms{
      {{0, 1, 2}, {0, 2, 1}, {1, 0, 2}, {1, 2, 0}, {2, 0, 1}, {2, 1, 0}}};
  for (int k = 0; k < n; ++k)
    for (int j = 0; j < n; ++j)
      for (int i = 0; i < n; ++i) {
        if (in_hole(i, j, k)) continue;
        for (const auto& p : perms) {
          std::array<int, 3> c{i, j, k};
          std::array<std::uint32_t, 4> tet{};
          tet[0] = id(c[0], c[1], c[2]);
          for (int s = 0; s < 3; ++s) {
            ++c[p[s]];
            tet[s + 1] = id(c[0], c[1], c[2]);
          }
          const auto& P = vol.points;
          if (core::dot(P[tet[1]] - P[tet[0]], core::cross(P[tet[2]] - P[tet[0]], P[tet[3]] - P[tet[0]])) < 0)
            std::swap(tet[2], tet[3]);
          vol.tets.push_back(tet);
        }
      }
  // Boundary faces: faces of exactly one tet, oriented out of that tet.
  std::map<std::array<std::uint32_t, 3>, std::pair<int, std::array<std::uint32_t, 3>>> faces;
  for (const auto& t : vol.tets)
    for (int f = 0; f < 4; ++f) {
      std::array<std::uint32_t, 3> tri{t[(f + 1) % 4], t[(f + 2) % 4], t[(f + 3) % 4]};
      const auto& P = vol.points;
      const auto nrm = core::cross(P[tri[1]] - P[tri[0]], P[tri[2]] - P[tri[0]]);
      if (core::dot(nrm, P[t[f]] - P[tri[0]]) > 0) std::swap(tri[1], tri[2]);
      auto key = tri;
      std::sort(key.begin(), key.end());
      auto& e = faces[key];
      ++e.first;
      e.second = tri;
    }
  vol.point_kind.assign(vol.points.size(), 0);
  auto on_box = [&](std::uint32_t v) {
    const auto& p = vol.points[v];
    const double hi = n * spacing_mm;
    return p.x == 0 || p.y == 0 || p.z == 0 || p.x == hi || p.y == hi || p.z == hi;
  };
  for (const auto& [key, e] : faces) {
    if (e.first != 1) continue;
    if (on_box(key[0]) && on_box(key[1]) && on_box(key[2])) {
      vol.hull_faces.push_back(e.second);
      vol.hull_side.push_back(vol.points[key[0]].z < 0.5 * n * spacing_mm ? 2 : 1);
      for (auto v : key) vol.point_kind[v] = 2;
    } else {
      vol.object_faces.push_back({e.second[0], e.second[2], e.second[1]});
      for (auto v : key) vol.point_kind[v] = 1;
    }
  }
  return g;
}

/// Per-tet masks from a per-edge rule: cut(a, b) returns 0 (no cut), 1 (parting) or 2 (additional).
inline EdgeCuts cuts_from_edges(const TetVolume& vol,
                                const std::function<int(std::uint32_t, std::uint32_t)>& cut) {
  EdgeCuts c;
  c.tet_edge_mask.resize(vol.tets.size());
  c.tet_edge_kind.resize(vol.tets.size());
  for (std::size_t t = 0; t < vol.tets.size(); ++t) {
    std::uint8_t mask = 0, kind = 0;
    for (int e = 0; e < 6; ++e) {
      auto a = vol.tets[t][kTetEdges[e][0]], b = vol.tets[t][kTetEdges[e][1]];
      if (a > b) std::swap(a, b);
      const int k = cut(a, b);
      if (k) mask |= std::uint8_t(1u << e);
      if (k == 2) kind |= std::uint8_t(1u << e);
    }
    c.tet_edge_mask[t] = mask;
    c.tet_edge_kind[t] = kind;
  }
  return c;
}

/// Parting cuts of a labelling of the points: an edge is cut where its labels differ.
inline EdgeCuts cuts_from_labels(const TetVolume& vol, const std::vector<int>& label) {
  return cuts_from_edges(vol, [&](std::uint32_t a, std::uint32_t b) { return label[a] != label[b] ? 1 : 0; });
}

/// A deterministic pseudo-random value in [0, 1) for an edge.
inline double edge_noise(std::uint32_t a, std::uint32_t b, std::uint64_t seed) {
  std::uint64_t x = (std::uint64_t(a) << 32 | b) ^ (seed * 0x9e3779b97f4a7c15ull);
  x ^= x >> 33;
  x *= 0xff51afd7ed558ccdull;
  x ^= x >> 33;
  x *= 0xc4ceb9fe1a85ec53ull;
  x ^= x >> 33;
  return double(x >> 11) / double(1ull << 53);
}

/// Membrane edge (lo, hi) → the faces using it.
inline std::map<std::pair<std::uint32_t, std::uint32_t>, std::vector<std::uint32_t>> edge_faces(
    const std::vector<std::array<std::uint32_t, 3>>& faces) {
  std::map<std::pair<std::uint32_t, std::uint32_t>, std::vector<std::uint32_t>> out;
  for (std::uint32_t f = 0; f < faces.size(); ++f)
    for (int i = 0; i < 3; ++i) {
      auto a = faces[f][i], b = faces[f][(i + 1) % 3];
      out[{std::min(a, b), std::max(a, b)}].push_back(f);
    }
  return out;
}

}  // namespace moldcell::planner::test
