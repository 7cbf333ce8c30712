#pragma once
// Interior points of the mold volume, placed before TetGen runs so that its Delaunay insertion
// (fast, spatially sorted) does the work its quality refinement would otherwise do one Steiner
// point at a time (about 13,000 points a second on the reference machine, most of TetGen's time).
//
// Two families of points:
// - graded boundary layers over M and under ∂H: apices over the centroid of each face, the first
//   at a height proportional to its mean edge (a near-regular tet on the face), each next one
//   with 1.5 × the spacing until it reaches the lattice's; an apex is dropped where it would sit
//   near another part of the surfaces (thin gaps, concave corners) or next to an apex of its
//   layer already placed. Apices over vertices instead form right prisms with the surface, whose
//   six corners are cospherical: their Delaunay tets are slivers.
// - a body-centred cubic lattice, kept where it is far enough from M and inside ∂H away from it.
//   Its Delaunay tetrahedralisation is unique (the Voronoi cells, truncated octahedra, meet four
//   at a corner) and made of one tet shape with dihedral angles of 60° and 90° (the background
//   grid of Isosurface Stuffing).
// Points that a wrong inside/outside guess leaves inside M are harmless: TetGen carves M's
// interior away and `-j` drops the points no tet uses.

#include <vector>

#include <moldcell/core/math.hpp>
#include <moldcell/core/mesh.hpp>

namespace moldcell::planner {

class SurfaceIndex;

struct VolumeSeedParams {
  /// BCC cube side, mm; > 0 (the lattice's tets have edges of 0.87 and 1 × this).
  double lattice_edge_mm = 0;
  /// Height of a layer above the one below, × the layer's spacing (0.82 for a regular tet).
  double layer_height_rel = 0.8;
  /// Least distance between the apices of one layer, × the layer's spacing.
  double layer_spacing_rel = 0.8;
};

struct VolumeSeeds {
  std::vector<core::Vec3> points;  ///< layer points over M, then under ∂H, then the lattice
  std::size_t layer = 0;           ///< layer points over M
  std::size_t hull_layer = 0;      ///< layer points under ∂H
  std::size_t lattice = 0;         ///< lattice points
};

/// Seeds for the space between the closed, outward `object` (M) and the convex, outward `hull`
/// (∂H), `clearance_mm` apart at their closest (OffsetHull::clearance_mm). `object_index` and
/// `hull_index` index the same meshes. Multi-threaded (TBB).
VolumeSeeds volume_seeds(const core::Mesh& object, const SurfaceIndex& object_index, const core::Mesh& hull,
                         const SurfaceIndex& hull_index, double clearance_mm, const VolumeSeedParams& params);

}  // namespace moldcell::planner
