// The one CGAL translation unit for queries: AABB tree (Epick) and convex hull.
#include "surface_index.hpp"

#include <CGAL/AABB_traits.h>
#include <CGAL/AABB_tree.h>
#include <CGAL/AABB_triangle_primitive.h>
#include <CGAL/Exact_predicates_inexact_constructions_kernel.h>
#include <CGAL/Surface_mesh.h>
#include <CGAL/convex_hull_3.h>

#include <iterator>

namespace moldcell::planner {
namespace {
using K = CGAL::Exact_predicates_inexact_constructions_kernel;
using Point = K::Point_3;
using Triangle = K::Triangle_3;
}  // namespace

struct SurfaceIndex::Impl {
  std::vector<Triangle> triangles;
  using Primitive = CGAL::AABB_triangle_primitive<K, std::vector<Triangle>::const_iterator>;
  using Tree = CGAL::AABB_tree<CGAL::AABB_traits<K, Primitive>>;
  Tree tree;
};

namespace {
Point to_point(const core::Vec3& v) {
  return {v.x, v.y, v.z};
}
core::Vec3 to_vec(const Point& p) {
  return {p.x(), p.y(), p.z()};
}
}  // namespace

SurfaceIndex::SurfaceIndex(const core::Mesh& mesh) : impl_(std::make_unique<Impl>()) {
  impl_->triangles.reserve(mesh.triangles.size());
  for (const auto& t : mesh.triangles)
    impl_->triangles.emplace_back(to_point(mesh.vertices[t[0]]), to_point(mesh.vertices[t[1]]),
                                  to_point(mesh.vertices[t[2]]));
  impl_->tree.insert(impl_->triangles.cbegin(), impl_->triangles.cend());
  impl_->tree.build();
  impl_->tree.accelerate_distance_queries();
}

SurfaceIndex::~SurfaceIndex() = default;

namespace {
std::uint32_t face_index(const std::vector<Triangle>& triangles, std::vector<Triangle>::const_iterator it) {
  return static_cast<std::uint32_t>(it - triangles.cbegin());
}
}  // namespace

SurfaceIndex::Closest SurfaceIndex::closest(const core::Vec3& p) const {
  const auto [point, id] = impl_->tree.closest_point_and_primitive(to_point(p));
  return {to_vec(point), face_index(impl_->triangles, id)};
}

SurfaceIndex::Closest SurfaceIndex::closest(const core::Vec3& p, const Closest& hint) const {
  const Impl::Tree::Point_and_primitive_id hinted(to_point(hint.point),
                                                  impl_->triangles.cbegin() + hint.face);
  const auto [point, id] = impl_->tree.closest_point_and_primitive(to_point(p), hinted);
  return {to_vec(point), face_index(impl_->triangles, id)};
}

std::optional<double> SurfaceIndex::first_hit(const core::Vec3& origin, const core::Vec3& direction) const {
  const K::Ray_3 ray(to_point(origin), K::Vector_3(direction.x, direction.y, direction.z));
  const auto hit = impl_->tree.first_intersection(ray);
  if (!hit) return std::nullopt;
  if (const Point* p = boost::get<Point>(&hit->first)) return core::norm(to_vec(*p) - origin);
  if (const K::Segment_3* s = boost::get<K::Segment_3>(&hit->first))
    return std::min(core::norm(to_vec(s->source()) - origin), core::norm(to_vec(s->target()) - origin));
  return std::nullopt;
}

bool SurfaceIndex::ray_hits(const core::Vec3& origin, const core::Vec3& direction) const {
  const K::Ray_3 ray(to_point(origin), K::Vector_3(direction.x, direction.y, direction.z));
  return impl_->tree.do_intersect(ray);
}

void SurfaceIndex::intersected_faces(const core::Vec3& a, const core::Vec3& b, const core::Vec3& c,
                                     std::vector<std::uint32_t>& faces) const {
  const Triangle t(to_point(a), to_point(b), to_point(c));
  if (t.is_degenerate()) return;
  std::vector<Impl::Primitive::Id> ids;
  impl_->tree.all_intersected_primitives(t, std::back_inserter(ids));
  for (auto id : ids) faces.push_back(face_index(impl_->triangles, id));
}

bool SurfaceIndex::intersects(const core::Vec3& a, const core::Vec3& b, const core::Vec3& c) const {
  const Triangle t(to_point(a), to_point(b), to_point(c));
  if (t.is_degenerate()) return false;
  return impl_->tree.do_intersect(t);
}

core::Mesh convex_hull(std::span<const core::Vec3> points) {
  std::vector<Point> pts;
  pts.reserve(points.size());
  for (const auto& p : points) pts.push_back(to_point(p));
  CGAL::Surface_mesh<Point> hull;
  CGAL::convex_hull_3(pts.begin(), pts.end(), hull);
  core::Mesh mesh;
  std::vector<std::uint32_t> remap(hull.number_of_vertices() + hull.number_of_removed_vertices(), 0);
  for (auto v : hull.vertices()) {
    remap[v.idx()] = static_cast<std::uint32_t>(mesh.vertices.size());
    mesh.vertices.push_back(to_vec(hull.point(v)));
  }
  for (auto f : hull.faces()) {
    core::Triangle t{};
    int i = 0;
    for (auto v : CGAL::vertices_around_face(hull.halfedge(f), hull)) {
      if (i < 3) t[i] = remap[v.idx()];
      ++i;
    }
    if (i == 3) mesh.triangles.push_back(t);
  }
  return mesh;
}

}  // namespace moldcell::planner
