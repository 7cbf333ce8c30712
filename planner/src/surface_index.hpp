#pragma once
// Closest-point, ray and triangle queries against a triangle surface (a CGAL AABB tree behind an
// opaque handle, so that CGAL stays in one translation unit). Const queries are thread safe.

#include <cstdint>
#include <memory>
#include <optional>
#include <span>
#include <vector>

#include <moldcell/core/math.hpp>
#include <moldcell/core/mesh.hpp>

namespace moldcell::planner {

class SurfaceIndex {
 public:
  explicit SurfaceIndex(const core::Mesh& mesh);
  ~SurfaceIndex();
  SurfaceIndex(const SurfaceIndex&) = delete;
  SurfaceIndex& operator=(const SurfaceIndex&) = delete;

  struct Closest {
    core::Vec3 point;
    std::uint32_t face = 0;
  };
  /// Closest point of the surface.
  Closest closest(const core::Vec3& p) const;
  /// Same, faster when `hint` (an earlier answer for a nearby point) is close to the answer.
  Closest closest(const core::Vec3& p, const Closest& hint) const;

  /// Distance along the ray to the first surface point hit at a parameter > 0, if any.
  std::optional<double> first_hit(const core::Vec3& origin, const core::Vec3& direction) const;
  /// Whether the ray hits the surface at all.
  bool ray_hits(const core::Vec3& origin, const core::Vec3& direction) const;
  /// Faces the closed triangle (a, b, c) intersects, appended to `faces`.
  void intersected_faces(const core::Vec3& a, const core::Vec3& b, const core::Vec3& c,
                         std::vector<std::uint32_t>& faces) const;
  bool intersects(const core::Vec3& a, const core::Vec3& b, const core::Vec3& c) const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

/// Convex hull of points (CGAL quickhull) as an outward oriented closed triangle mesh.
core::Mesh convex_hull(std::span<const core::Vec3> points);

}  // namespace moldcell::planner
