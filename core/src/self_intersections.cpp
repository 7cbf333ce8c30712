// Exact geometric queries of a triangle soup (CGAL, exact predicates): the self-intersection test
// (box intersection) and which shell lies inside which (AABB tree ray casting).
// Faces that share vertices are tested as Polygon_mesh_processing does: sharing an edge they
// intersect only when coplanar and overlapping; sharing a vertex, only when an opposite edge
// of one pierces the other. Degenerate faces are skipped (validation reports them).

#include <moldcell/core/validate.hpp>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <limits>
#include <unordered_map>

#include <CGAL/AABB_traits.h>
#include <CGAL/AABB_tree.h>
#include <CGAL/AABB_triangle_primitive.h>
#include <CGAL/Exact_predicates_inexact_constructions_kernel.h>
#include <CGAL/box_intersection_d.h>
#include <CGAL/intersections.h>
#include <tbb/parallel_for.h>

#include "topology.hpp"

namespace moldcell::core {
namespace {

using K = CGAL::Exact_predicates_inexact_constructions_kernel;
using Point = K::Point_3;
using Triangle3 = K::Triangle_3;
using Segment = K::Segment_3;
using Box = CGAL::Box_intersection_d::Box_with_info_d<double, 3, std::uint32_t>;

bool shares_edge_and_overlaps(const Point& p, const Point& q, const Point& r1, const Point& r2) {
  // Triangles (p, q, r1) and (p, q, r2): intersect beyond the edge iff coplanar and r1, r2 on
  // the same side of pq.
  if (CGAL::orientation(p, q, r1, r2) != CGAL::COPLANAR) return false;
  return CGAL::coplanar_orientation(p, q, r1, r2) == CGAL::POSITIVE;
}

bool pair_intersects(const Mesh& m, const std::vector<Point>& pts, std::uint32_t f, std::uint32_t g) {
  const auto& a = m.triangles[f];
  const auto& b = m.triangles[g];
  int shared = 0;
  int ia[3] = {-1, -1, -1};  // for each corner of a, the matching corner of b
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j)
      if (a[static_cast<std::size_t>(i)] == b[static_cast<std::size_t>(j)]) {
        ia[i] = j;
        ++shared;
      }
  auto P = [&](std::uint32_t v) -> const Point& { return pts[v]; };
  if (shared == 3) return false;  // duplicate face: reported as such, not as an intersection
  if (shared == 2) {
    int free_a = 0;
    while (ia[free_a] >= 0) ++free_a;
    int used_b[3] = {0, 0, 0};
    for (int i = 0; i < 3; ++i)
      if (ia[i] >= 0) used_b[ia[i]] = 1;
    int free_b = 0;
    while (used_b[free_b]) ++free_b;
    const auto p = a[static_cast<std::size_t>((free_a + 1) % 3)],
               q = a[static_cast<std::size_t>((free_a + 2) % 3)];
    return shares_edge_and_overlaps(P(p), P(q), P(a[static_cast<std::size_t>(free_a)]),
                                    P(b[static_cast<std::size_t>(free_b)]));
  }
  const Triangle3 ta(P(a[0]), P(a[1]), P(a[2]));
  const Triangle3 tb(P(b[0]), P(b[1]), P(b[2]));
  if (shared == 1) {
    int sa = 0;
    while (ia[sa] < 0) ++sa;
    const int sb = ia[sa];
    const Segment opposite_a(P(a[static_cast<std::size_t>((sa + 1) % 3)]),
                             P(a[static_cast<std::size_t>((sa + 2) % 3)]));
    const Segment opposite_b(P(b[static_cast<std::size_t>((sb + 1) % 3)]),
                             P(b[static_cast<std::size_t>((sb + 2) % 3)]));
    return CGAL::do_intersect(opposite_a, tb) || CGAL::do_intersect(opposite_b, ta);
  }
  return CGAL::do_intersect(ta, tb);
}

}  // namespace

Result<std::vector<std::pair<std::uint32_t, std::uint32_t>>> self_intersecting_pairs(const Mesh& mesh,
                                                                                     Progress* progress) {
  std::vector<Point> pts;
  pts.reserve(mesh.vertices.size());
  for (const auto& v : mesh.vertices) pts.emplace_back(v.x, v.y, v.z);
  std::vector<Box> boxes;
  boxes.reserve(mesh.triangles.size());
  for (std::uint32_t f = 0; f < mesh.triangles.size(); ++f) {
    const auto& t = mesh.triangles[f];
    if (t[0] == t[1] || t[1] == t[2] || t[0] == t[2]) continue;
    if (CGAL::collinear(pts[t[0]], pts[t[1]], pts[t[2]])) continue;
    boxes.emplace_back(pts[t[0]].bbox() + pts[t[1]].bbox() + pts[t[2]].bbox(), f);
  }
  std::vector<std::pair<std::uint32_t, std::uint32_t>> candidates;
  try {
    CGAL::box_self_intersection_d(boxes.begin(), boxes.end(), [&](const Box& x, const Box& y) {
      candidates.emplace_back(x.info(), y.info());
    });
  } catch (const std::exception& e) {
    return fail(ErrorCode::Internal, std::string("self-intersection test failed: ") + e.what());
  }
  if (progress) progress->update("self-intersections", 0.2);
  std::vector<char> hit(candidates.size(), 0);
  std::atomic<bool> cancelled{false};
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, candidates.size(), 4096), [&](const auto& range) {
    if (cancelled.load(std::memory_order_relaxed)) return;
    if (progress && progress->cancelled()) {
      cancelled = true;
      return;
    }
    for (std::size_t i = range.begin(); i != range.end(); ++i)
      hit[i] = pair_intersects(mesh, pts, candidates[i].first, candidates[i].second);
  });
  if (cancelled) return fail(ErrorCode::Cancelled, "self-intersection test cancelled");
  std::vector<std::pair<std::uint32_t, std::uint32_t>> pairs;
  for (std::size_t i = 0; i < candidates.size(); ++i)
    if (hit[i]) pairs.push_back(candidates[i]);
  return pairs;
}

Result<std::vector<std::pair<std::uint32_t, std::uint32_t>>> self_intersecting_pairs_of(
    const Mesh& mesh, const std::vector<std::uint32_t>& faces) {
  std::vector<std::pair<std::uint32_t, std::uint32_t>> pairs;
  if (faces.empty()) return pairs;
  std::vector<Point> pts;
  pts.reserve(mesh.vertices.size());
  for (const auto& v : mesh.vertices) pts.emplace_back(v.x, v.y, v.z);
  auto box_of = [&](std::uint32_t f) {
    const auto& t = mesh.triangles[f];
    return pts[t[0]].bbox() + pts[t[1]].bbox() + pts[t[2]].bbox();
  };
  auto usable = [&](std::uint32_t f) {
    const auto& t = mesh.triangles[f];
    return t[0] != t[1] && t[1] != t[2] && t[0] != t[2] && !CGAL::collinear(pts[t[0]], pts[t[1]], pts[t[2]]);
  };
  // The faces' boxes in a hash grid of cells as large as the largest of them.
  std::vector<char> chosen(mesh.triangles.size(), 0);
  std::vector<std::uint32_t> set;
  double cell = 0;
  for (auto f : faces) {
    if (f >= mesh.triangles.size())
      return fail(ErrorCode::InvalidArgument, "self_intersecting_pairs_of: face index out of range");
    if (chosen[f] || !usable(f)) continue;
    chosen[f] = 1;
    set.push_back(f);
    const auto b = box_of(f);
    for (int a = 0; a < 3; ++a) cell = std::max(cell, b.max(a) - b.min(a));
  }
  if (set.empty()) return pairs;
  cell = std::max(cell, 1e-9);
  auto key = [&](long long i, long long j, long long k) {
    return (static_cast<std::uint64_t>(i & 0x1fffff) << 42) |
           (static_cast<std::uint64_t>(j & 0x1fffff) << 21) | static_cast<std::uint64_t>(k & 0x1fffff);
  };
  auto cell_range = [&](const CGAL::Bbox_3& b, int a) {
    return std::pair<long long, long long>{static_cast<long long>(std::floor(b.min(a) / cell)),
                                           static_cast<long long>(std::floor(b.max(a) / cell))};
  };
  std::unordered_map<std::uint64_t, std::vector<std::uint32_t>> grid;
  for (auto f : set) {
    const auto b = box_of(f);
    const auto [i0, i1] = cell_range(b, 0);
    const auto [j0, j1] = cell_range(b, 1);
    const auto [k0, k1] = cell_range(b, 2);
    for (long long i = i0; i <= i1; ++i)
      for (long long j = j0; j <= j1; ++j)
        for (long long k = k0; k <= k1; ++k) grid[key(i, j, k)].push_back(f);
  }
  // Every face against the chosen ones whose boxes meet its box; a pair of two chosen faces
  // once (from its larger index).
  std::vector<std::vector<std::pair<std::uint32_t, std::uint32_t>>> found(mesh.triangles.size() / 65536 + 1);
  tbb::parallel_for(std::size_t{0}, found.size(), [&](std::size_t block) {
    const std::size_t end = std::min(mesh.triangles.size(), (block + 1) * 65536);
    std::vector<std::uint32_t> near;
    for (std::size_t g = block * 65536; g < end; ++g) {
      const auto gf = static_cast<std::uint32_t>(g);
      if (!usable(gf)) continue;
      const auto b = box_of(gf);
      const auto [i0, i1] = cell_range(b, 0);
      const auto [j0, j1] = cell_range(b, 1);
      const auto [k0, k1] = cell_range(b, 2);
      near.clear();
      for (long long i = i0; i <= i1; ++i)
        for (long long j = j0; j <= j1; ++j)
          for (long long k = k0; k <= k1; ++k) {
            const auto it = grid.find(key(i, j, k));
            if (it != grid.end()) near.insert(near.end(), it->second.begin(), it->second.end());
          }
      std::sort(near.begin(), near.end());
      near.erase(std::unique(near.begin(), near.end()), near.end());
      for (auto f : near) {
        if (f == gf || (chosen[gf] && f > gf) || !CGAL::do_overlap(b, box_of(f))) continue;
        if (pair_intersects(mesh, pts, f, gf)) found[block].emplace_back(f, gf);
      }
    }
  });
  for (const auto& v : found) pairs.insert(pairs.end(), v.begin(), v.end());
  return pairs;
}

Result<long long> count_self_intersections(const Mesh& mesh, Progress* progress) {
  auto pairs = self_intersecting_pairs(mesh, progress);
  if (!pairs) return tl::unexpected(pairs.error());
  return static_cast<long long>(pairs->size());
}

namespace detail {

Result<ShellNesting> shell_nesting(const Mesh& mesh,
                                   const std::vector<std::vector<std::uint32_t>>& shell_faces,
                                   const std::vector<double>& abs_volume, const std::vector<bool>& closed,
                                   Progress* progress) {
  using Triangles = std::vector<Triangle3>;
  using Primitive = CGAL::AABB_triangle_primitive<K, Triangles::const_iterator>;
  using Tree = CGAL::AABB_tree<CGAL::AABB_traits<K, Primitive>>;
  const std::size_t n = shell_faces.size();
  ShellNesting out;
  out.enclosed_by.assign(n, -1);
  out.checked.assign(n, true);
  if (n < 2) return out;
  auto P = [&](std::uint32_t v) { return Point(mesh.vertices[v].x, mesh.vertices[v].y, mesh.vertices[v].z); };
  // Only closed shells can contain anything; the smallest shell contains nothing.
  const double smallest = *std::min_element(abs_volume.begin(), abs_volume.end());
  const double largest = *std::max_element(abs_volume.begin(), abs_volume.end());
  Triangles triangles;
  std::vector<std::uint32_t> triangle_shell;
  for (std::size_t s = 0; s < n; ++s) {
    if (!closed[s] || !(abs_volume[s] > smallest)) continue;
    for (auto f : shell_faces[s]) {
      const auto& t = mesh.triangles[f];
      const Triangle3 tri(P(t[0]), P(t[1]), P(t[2]));
      if (tri.is_degenerate()) continue;
      triangles.push_back(tri);
      triangle_shell.push_back(static_cast<std::uint32_t>(s));
    }
  }
  if (triangles.empty()) return out;
  try {
    Tree tree(triangles.cbegin(), triangles.cend());
    tree.build();
    // Generic directions, tried in turn when a ray is degenerate.
    static const Vec3 directions[] = {{0.5773502691896258, 0.5784842691896258, 0.5750052691896258},
                                      {-0.3124, 0.8121, 0.4927},
                                      {0.7071, -0.1231, -0.6963},
                                      {-0.5311, -0.6402, 0.5551},
                                      {0.1093, 0.2291, -0.9672},
                                      {0.9013, 0.3311, 0.2797}};
    std::vector<Tree::Primitive_id> hits;
    std::vector<std::uint32_t> crossings(n, 0);
    std::vector<std::uint32_t> touched;
    for (std::size_t i = 0; i < n; ++i) {
      if ((i & 255) == 0 && progress) {
        if (progress->cancelled()) return fail(ErrorCode::Cancelled, "validation cancelled");
        progress->update("validating", 0.3 + 0.2 * static_cast<double>(i) / static_cast<double>(n));
      }
      // Only a shell smaller than some closed shell can be inside one.
      if (!(abs_volume[i] < largest)) continue;
      bool decided = false;
      const std::size_t probes = std::min<std::size_t>(shell_faces[i].size(), 3);
      for (std::size_t k = 0; k < probes && !decided; ++k) {
        const auto& t = mesh.triangles[shell_faces[i][k * shell_faces[i].size() / probes]];
        const Point p = CGAL::centroid(P(t[0]), P(t[1]), P(t[2]));
        for (const auto& d : directions) {
          const Point q = p + K::Vector_3(d.x, d.y, d.z);
          hits.clear();
          tree.all_intersected_primitives(K::Ray_3(p, q), std::back_inserter(hits));
          bool degenerate = false;
          for (auto id : hits) {
            const std::uint32_t s = triangle_shell[static_cast<std::size_t>(id - triangles.cbegin())];
            if (s == i) continue;
            const Triangle3& tri = *id;
            // A proper crossing: the ray's line passes strictly inside the triangle and does not
            // start in its plane.
            const auto o0 = CGAL::orientation(p, q, tri[0], tri[1]);
            const auto o1 = CGAL::orientation(p, q, tri[1], tri[2]);
            const auto o2 = CGAL::orientation(p, q, tri[2], tri[0]);
            if (o0 == CGAL::COPLANAR || o0 != o1 || o1 != o2 ||
                CGAL::orientation(tri[0], tri[1], tri[2], p) == CGAL::COPLANAR) {
              degenerate = true;
              break;
            }
            if (crossings[s]++ == 0) touched.push_back(s);
          }
          if (!degenerate) {
            double best = std::numeric_limits<double>::infinity();
            for (auto s : touched)
              if (crossings[s] % 2 == 1 && abs_volume[s] > abs_volume[i] && abs_volume[s] < best) {
                best = abs_volume[s];
                out.enclosed_by[i] = static_cast<int>(s);
              }
            decided = true;
          }
          for (auto s : touched) crossings[s] = 0;
          touched.clear();
          if (decided) break;
        }
      }
      out.checked[i] = decided;
    }
  } catch (const std::exception& e) {
    return fail(ErrorCode::Internal, std::string("shell nesting test failed: ") + e.what());
  }
  return out;
}

}  // namespace detail

}  // namespace moldcell::core
