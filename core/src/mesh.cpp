#include <moldcell/core/mesh.hpp>

#include <unordered_map>

namespace moldcell::core {

BBox bounding_box(const Mesh& mesh) {
  BBox box;
  for (const auto& t : mesh.triangles)
    for (auto i : t) box.extend(mesh.vertices[i]);
  return box;
}

Vec3 triangle_normal(const Mesh& mesh, const Triangle& t) {
  const auto& a = mesh.vertices[t[0]];
  return cross(mesh.vertices[t[1]] - a, mesh.vertices[t[2]] - a);
}

double signed_volume(const Mesh& mesh) {
  // Relative to the bbox centre: keeps the sum well conditioned far from the origin.
  const Vec3 c = bounding_box(mesh).center();
  double v = 0;
  for (const auto& t : mesh.triangles)
    v += dot(mesh.vertices[t[0]] - c, cross(mesh.vertices[t[1]] - c, mesh.vertices[t[2]] - c));
  return v / 6.0;
}

double surface_area(const Mesh& mesh) {
  double a = 0;
  for (const auto& t : mesh.triangles) a += norm(triangle_normal(mesh, t));
  return a / 2.0;
}

void compact_vertices(Mesh& mesh) {
  constexpr auto unused = std::numeric_limits<std::uint32_t>::max();
  std::vector<std::uint32_t> remap(mesh.vertices.size(), unused);
  std::vector<Vec3> kept;
  kept.reserve(mesh.vertices.size());
  for (auto& t : mesh.triangles)
    for (auto& i : t) {
      if (remap[i] == unused) {
        remap[i] = static_cast<std::uint32_t>(kept.size());
        kept.push_back(mesh.vertices[i]);
      }
      i = remap[i];
    }
  mesh.vertices = std::move(kept);
}

std::size_t weld_exact(Mesh& mesh) {
  struct Hash {
    std::size_t operator()(const Vec3& p) const {
      const std::hash<double> h;
      return h(p.x) ^ (h(p.y) * 0x9e3779b97f4a7c15ULL) ^ (h(p.z) * 0xc2b2ae3d27d4eb4fULL);
    }
  };
  std::unordered_map<Vec3, std::uint32_t, Hash> index;
  index.reserve(mesh.vertices.size());
  std::vector<std::uint32_t> remap(mesh.vertices.size());
  std::vector<Vec3> kept;
  kept.reserve(mesh.vertices.size());
  for (std::size_t i = 0; i < mesh.vertices.size(); ++i) {
    Vec3 p = mesh.vertices[i];
    // -0.0 and 0.0 are the same point.
    for (int k = 0; k < 3; ++k)
      if (p[k] == 0.0) p[k] = 0.0;
    auto [it, inserted] = index.try_emplace(p, static_cast<std::uint32_t>(kept.size()));
    if (inserted) kept.push_back(p);
    remap[i] = it->second;
  }
  const std::size_t removed = mesh.vertices.size() - kept.size();
  for (auto& t : mesh.triangles)
    for (auto& i : t) i = remap[i];
  mesh.vertices = std::move(kept);
  return removed;
}

void append(Mesh& a, const Mesh& b) {
  const auto offset = static_cast<std::uint32_t>(a.vertices.size());
  a.vertices.insert(a.vertices.end(), b.vertices.begin(), b.vertices.end());
  for (auto t : b.triangles) a.triangles.push_back({t[0] + offset, t[1] + offset, t[2] + offset});
}

void append_clockwise_quad(Mesh& mesh, const std::array<std::uint32_t, 4>& q) {
  const double d02 = norm(mesh.vertices[q[0]] - mesh.vertices[q[2]]);
  const double d13 = norm(mesh.vertices[q[1]] - mesh.vertices[q[3]]);
  if (d02 <= d13) {
    mesh.triangles.push_back({q[2], q[1], q[0]});
    mesh.triangles.push_back({q[3], q[2], q[0]});
  } else {
    mesh.triangles.push_back({q[3], q[1], q[0]});
    mesh.triangles.push_back({q[3], q[2], q[1]});
  }
}

}  // namespace moldcell::core
