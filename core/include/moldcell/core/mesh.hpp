#pragma once
// core::Mesh: an indexed triangle surface in millimetres.
//
// Invariants a valid Mesh keeps (checked by validate(), not by the type): every index is
// < vertices.size() and every coordinate is finite. Closedness, orientation and manifoldness
// are properties that validate() reports; a Mesh may be a raw polygon soup.

#include <array>
#include <cstdint>
#include <vector>

#include <moldcell/core/math.hpp>

namespace moldcell::core {

using Triangle = std::array<std::uint32_t, 3>;

struct Mesh {
  std::vector<Vec3> vertices;       ///< positions, mm
  std::vector<Triangle> triangles;  ///< counter-clockwise seen from outside for a solid

  bool empty() const { return triangles.empty(); }
};

/// Bounding box of the vertices used by triangles (mm).
BBox bounding_box(const Mesh& mesh);
/// Signed enclosed volume (mm³) by the divergence theorem; positive for outward orientation.
double signed_volume(const Mesh& mesh);
/// Total triangle area (mm²).
double surface_area(const Mesh& mesh);
/// Unnormalised triangle normal (length = twice the area).
Vec3 triangle_normal(const Mesh& mesh, const Triangle& t);
/// Drops vertices no triangle uses and renumbers; keeps triangle order.
void compact_vertices(Mesh& mesh);
/// Merges vertices with bit-identical coordinates (the way STL files are welded).
/// Returns the number of vertices removed.
std::size_t weld_exact(Mesh& mesh);
/// Appends the quad q, wound clockwise seen from outside (as OpenVDB's volumeToMesh writes its
/// polygons), as two counter-clockwise triangles split along its shorter diagonal.
void append_clockwise_quad(Mesh& mesh, const std::array<std::uint32_t, 4>& q);
/// Appends b to a (indices shifted).
void append(Mesh& a, const Mesh& b);

}  // namespace moldcell::core
