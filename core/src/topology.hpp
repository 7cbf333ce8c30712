#pragma once
// Edge tables and connectivity of a triangle soup, shared by validation and repair (private to core).

#include <cstdint>
#include <string>
#include <vector>

#include <moldcell/core/error.hpp>
#include <moldcell/core/mesh.hpp>
#include <moldcell/core/progress.hpp>
#include <moldcell/core/validate.hpp>

namespace moldcell::core::detail {

struct Edge {
  std::uint32_t a = 0, b = 0;  ///< a < b
  std::uint32_t faces = 0;     ///< number of faces using the edge
  bool opposite = false;       ///< two faces, using it in opposite directions
  std::uint32_t first = 0;     ///< first half-edge record in EdgeTable::half_edges
};

struct HalfEdge {
  std::uint32_t face = 0;
  bool forward = false;  ///< the face walks a → b
};

struct EdgeTable {
  std::vector<Edge> edges;           ///< sorted by (a, b)
  std::vector<HalfEdge> half_edges;  ///< grouped by edge, edges[i].faces records from edges[i].first
};

/// Undirected edges of the non-skipped faces with their face counts.
EdgeTable build_edge_table(const Mesh& mesh, const std::vector<bool>& skip_face);
/// Faces whose sorted vertex triple equals an earlier face's.
std::size_t count_duplicate_faces(const Mesh& mesh);
/// Vertices whose incident faces form more than one edge-connected fan.
std::size_t count_nonmanifold_vertices(const Mesh& mesh, const std::vector<bool>& skip_face,
                                       const EdgeTable& edges);
/// Boundary loops (vertex sequences) formed by the edges with a single face.
std::vector<std::vector<std::uint32_t>> boundary_loops(const EdgeTable& edges);
/// Component id per face, faces connected when they share an edge (faces in no edge get their own id).
std::vector<std::uint32_t> face_components(std::size_t face_count, const EdgeTable& edges);

/// Area (mm²) of the patch hole filling would span across a closed boundary loop: CGAL's
/// minimal triangulation of the polyline, as repair fills it (implemented in repair.cpp, so
/// validation and repair judge a hole by the same number; see HoleReport::patch_area_mm2).
double hole_patch_area(const std::vector<Vec3>& loop);

/// What is wrong with a mesh, most serious first, one phrase each ("3 holes (40 boundary edges)",
/// "20 self-intersecting face pairs"): MeshReport::problems joins them.
std::vector<std::string> problem_list(const MeshReport& r);

/// The sentence for holes too large to fill ("open surface, not a solid: ..."), naming the worst
/// hole's edges and patch area (holes ordered as MeshReport::holes; `loops` boundary loops in all);
/// empty when every hole is fillable. Validation's verdict and repair's refusal both use it.
std::string hole_problem(const std::vector<HoleReport>& holes, std::size_t loops, int max_hole_edges,
                         double max_hole_area_rel);

/// Which closed shell contains which, for any number of shells: one CGAL AABB tree over the faces
/// of the closed shells, one ray per shell from a point on it, the crossings counted per shell
/// (odd: inside). A ray that grazes an edge or runs in a face's plane (exact predicates) is cast
/// again in another direction, then from another face. Implemented in self_intersections.cpp.
struct ShellNesting {
  /// Per shell: the smallest closed shell of larger |volume| containing it, or −1.
  std::vector<int> enclosed_by;
  std::vector<bool> checked;  ///< per shell: false when every ray tried was degenerate
};
/// `shell_faces[s]` lists the faces of shell s; `abs_volume[s]` and `closed[s]` describe it.
/// Errors: Internal (CGAL), Cancelled.
Result<ShellNesting> shell_nesting(const Mesh& mesh,
                                   const std::vector<std::vector<std::uint32_t>>& shell_faces,
                                   const std::vector<double>& abs_volume, const std::vector<bool>& closed,
                                   Progress* progress);

/// Union–find with path halving.
class DisjointSets {
 public:
  explicit DisjointSets(std::size_t n) : parent_(n) {
    for (std::size_t i = 0; i < n; ++i) parent_[i] = static_cast<std::uint32_t>(i);
  }
  std::uint32_t find(std::uint32_t x) {
    while (parent_[x] != x) x = parent_[x] = parent_[parent_[x]];
    return x;
  }
  bool unite(std::uint32_t a, std::uint32_t b) {
    a = find(a);
    b = find(b);
    if (a == b) return false;
    parent_[std::max(a, b)] = std::min(a, b);
    return true;
  }

 private:
  std::vector<std::uint32_t> parent_;
};

}  // namespace moldcell::core::detail
