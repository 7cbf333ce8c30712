// Exact self-intersection test of a triangle soup (CGAL box intersection + exact predicates).
// Faces that share vertices are tested as Polygon_mesh_processing does: sharing an edge they
// intersect only when coplanar and overlapping; sharing a vertex, only when an opposite edge
// of one pierces the other. Degenerate faces are skipped (validation reports them).

#include <moldcell/core/validate.hpp>

#include <atomic>

#include <CGAL/Exact_predicates_inexact_constructions_kernel.h>
#include <CGAL/box_intersection_d.h>
#include <CGAL/intersections.h>
#include <tbb/parallel_for.h>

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
    const auto p = a[static_cast<std::size_t>((free_a + 1) % 3)], q = a[static_cast<std::size_t>((free_a + 2) % 3)];
    return shares_edge_and_overlaps(P(p), P(q), P(a[static_cast<std::size_t>(free_a)]),
                                    P(b[static_cast<std::size_t>(free_b)]));
  }
  const Triangle3 ta(P(a[0]), P(a[1]), P(a[2]));
  const Triangle3 tb(P(b[0]), P(b[1]), P(b[2]));
  if (shared == 1) {
    int sa = 0;
    while (ia[sa] < 0) ++sa;
    const int sb = ia[sa];
    const Segment opposite_a(P(a[static_cast<std::size_t>((sa + 1) % 3)]), P(a[static_cast<std::size_t>((sa + 2) % 3)]));
    const Segment opposite_b(P(b[static_cast<std::size_t>((sb + 1) % 3)]), P(b[static_cast<std::size_t>((sb + 2) % 3)]));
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

Result<long long> count_self_intersections(const Mesh& mesh, Progress* progress) {
  auto pairs = self_intersecting_pairs(mesh, progress);
  if (!pairs) return tl::unexpected(pairs.error());
  return static_cast<long long>(pairs->size());
}

}  // namespace moldcell::core
