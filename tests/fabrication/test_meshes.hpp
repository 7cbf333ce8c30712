#pragma once
// Solids built in code for the slicer tests: boxes, and simple polygons extruded into prisms
// (arches, T shapes, fins), all closed, outward and free of self-intersections.

#include <cmath>
#include <vector>

#include <moldcell/core/mesh.hpp>

namespace moldcell::test {

/// Axis-aligned box from `lo` to `hi`, outward, 12 triangles.
inline core::Mesh box(core::Vec3 lo, core::Vec3 hi) {
  core::Mesh m;
  for (int i = 0; i < 8; ++i)
    m.vertices.push_back({i & 1 ? hi.x : lo.x, i & 2 ? hi.y : lo.y, i & 4 ? hi.z : lo.z});
  const std::uint32_t f[12][3] = {{0, 2, 1}, {1, 2, 3}, {4, 5, 6}, {5, 7, 6}, {0, 1, 4}, {1, 5, 4},
                                  {2, 6, 3}, {3, 6, 7}, {0, 4, 2}, {2, 4, 6}, {1, 3, 5}, {3, 7, 5}};
  for (auto& t : f) m.triangles.push_back({t[0], t[1], t[2]});
  return m;
}

/// A simple polygon in the XZ plane (counter-clockwise seen from -Y, i.e. x right, z up)
/// extruded along +Y from 0 to `depth`. The caps are ear-clipped.
inline core::Mesh extrude_xz(const std::vector<core::Vec2>& poly, double depth) {
  core::Mesh m;
  const auto n = static_cast<std::uint32_t>(poly.size());
  for (const auto& p : poly) m.vertices.push_back({p.x, 0, p.y});
  for (const auto& p : poly) m.vertices.push_back({p.x, depth, p.y});
  // Ear clipping of the (x, z) polygon.
  std::vector<std::uint32_t> idx(n);
  for (std::uint32_t i = 0; i < n; ++i) idx[i] = i;
  auto cross2 = [](core::Vec2 a, core::Vec2 b, core::Vec2 c) {
    return (b.x - a.x) * (c.y - a.y) - (b.y - a.y) * (c.x - a.x);
  };
  std::vector<std::array<std::uint32_t, 3>> caps;
  while (idx.size() > 3) {
    bool clipped = false;
    for (std::size_t i = 0; i < idx.size(); ++i) {
      const auto a = idx[(i + idx.size() - 1) % idx.size()], b = idx[i], c = idx[(i + 1) % idx.size()];
      if (cross2(poly[a], poly[b], poly[c]) <= 0) continue;
      bool inside = false;
      for (auto k : idx) {
        if (k == a || k == b || k == c) continue;
        if (cross2(poly[a], poly[b], poly[k]) >= 0 && cross2(poly[b], poly[c], poly[k]) >= 0 &&
            cross2(poly[c], poly[a], poly[k]) >= 0)
          inside = true;
      }
      if (inside) continue;
      caps.push_back({a, b, c});
      idx.erase(idx.begin() + static_cast<std::ptrdiff_t>(i));
      clipped = true;
      break;
    }
    if (!clipped) break;
  }
  caps.push_back({idx[0], idx[1], idx[2]});
  // Front cap (y = 0) faces -Y: the polygon is CCW seen from -Y, so keep the order.
  for (const auto& t : caps) m.triangles.push_back({t[0], t[1], t[2]});
  for (const auto& t : caps) m.triangles.push_back({t[0] + n, t[2] + n, t[1] + n});
  for (std::uint32_t i = 0; i < n; ++i) {
    const std::uint32_t j = (i + 1) % n;
    m.triangles.push_back({i, i + n, j});
    m.triangles.push_back({j, i + n, j + n});
  }
  return m;
}

}  // namespace moldcell::test
