#include <moldcell/planner/tet_volume.hpp>

#include <algorithm>

#include <fmt/format.h>

namespace moldcell::planner {
namespace {

core::Mesh faces_to_mesh(const TetVolume& volume, const std::vector<std::array<std::uint32_t, 3>>& faces) {
  core::Mesh mesh;
  mesh.vertices = volume.points;
  mesh.triangles.reserve(faces.size());
  for (const auto& f : faces) mesh.triangles.push_back({f[0], f[1], f[2]});
  core::compact_vertices(mesh);
  return mesh;
}

using Face = std::array<std::uint32_t, 3>;

Face sorted_face(Face f) {
  std::sort(f.begin(), f.end());
  return f;
}

}  // namespace

core::Mesh object_surface_mesh(const TetVolume& volume) {
  return faces_to_mesh(volume, volume.object_faces);
}
core::Mesh hull_surface_mesh(const TetVolume& volume) {
  return faces_to_mesh(volume, volume.hull_faces);
}

std::string check_invariants(const TetVolume& volume) {
  const auto n = volume.points.size();
  if (volume.point_kind.size() != n) return "point_kind does not have one entry per point";
  for (std::size_t t = 0; t < volume.tets.size(); ++t) {
    const auto& tet = volume.tets[t];
    for (auto i : tet)
      if (i >= n) return fmt::format("tet {} has the out-of-range index {}", t, i);
    const auto& p = volume.points;
    const double v =
        core::dot(p[tet[1]] - p[tet[0]], core::cross(p[tet[2]] - p[tet[0]], p[tet[3]] - p[tet[0]]));
    if (!(v > 0)) return fmt::format("tet {} is not positively oriented (6V = {})", t, v);
  }
  std::vector<Face> tet_faces;
  tet_faces.reserve(volume.tets.size() * 4);
  for (const auto& tet : volume.tets)
    for (int i = 0; i < 4; ++i)
      tet_faces.push_back(sorted_face({tet[(i + 1) % 4], tet[(i + 2) % 4], tet[(i + 3) % 4]}));
  std::sort(tet_faces.begin(), tet_faces.end());
  auto check_faces = [&](const std::vector<std::array<std::uint32_t, 3>>& faces, PointKind kind,
                         const char* name) -> std::string {
    for (std::size_t f = 0; f < faces.size(); ++f) {
      for (auto i : faces[f]) {
        if (i >= n) return fmt::format("{} face {} has the out-of-range index {}", name, f, i);
        if (volume.point_kind[i] != static_cast<std::uint8_t>(kind))
          return fmt::format("{} face {} has a corner of the wrong kind", name, f);
      }
      if (!std::binary_search(tet_faces.begin(), tet_faces.end(), sorted_face(faces[f])))
        return fmt::format("{} face {} is not a tet face", name, f);
    }
    return {};
  };
  if (auto s = check_faces(volume.object_faces, PointKind::Object, "object"); !s.empty()) return s;
  if (auto s = check_faces(volume.hull_faces, PointKind::Hull, "hull"); !s.empty()) return s;
  if (!volume.hull_side.empty() && volume.hull_side.size() != volume.hull_faces.size())
    return "hull_side does not have one entry per hull face";
  for (auto s : volume.hull_side)
    if (s != 1 && s != 2) return "a hull face has a side other than 1 or 2";
  return {};
}

}  // namespace moldcell::planner
