#include <moldcell/planner/boundary_partition.hpp>

#include <moldcell/core/error.hpp>

namespace moldcell::planner {

core::Vec3 lift_axis(const core::Vec3& d1, const core::Vec3& d2) {
  const core::Vec3 l = d1 - d2;
  MOLDCELL_ASSERT(core::norm(l) > 1e-9);
  return core::normalized(l);
}

std::vector<std::uint8_t> partition_boundary(const std::vector<core::Vec3>& points,
                                             const std::vector<std::array<std::uint32_t, 3>>& hull_faces,
                                             const core::Vec3& d1, const core::Vec3& d2) {
  MOLDCELL_ASSERT(hull_faces.size() >= 2);
  const core::Vec3 l = lift_axis(d1, d2);
  std::vector<std::uint8_t> side(hull_faces.size());
  for (std::size_t f = 0; f < hull_faces.size(); ++f) {
    const auto& t = hull_faces[f];
    const core::Vec3 n = core::cross(points[t[1]] - points[t[0]], points[t[2]] - points[t[0]]);
    side[f] = core::dot(n, l) > 0 ? 1 : 2;
  }
  return side;
}

}  // namespace moldcell::planner
