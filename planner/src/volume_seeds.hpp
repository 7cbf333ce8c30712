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
// The lattice is graded away from M: BCC lattices whose cube sides double are nested (the corners
//   and centres of the lattice of side 2c are corners of the lattice of side c), so the lattice
//   of level k (side c·2^k) is the level-0 lattice thinned to its sites of level ≥ k. Within
//   `fine_band_mm` of M every level-0 site is kept; beyond it each level spans
//   `grading_cubes` of its own cubes before the next doubling (a growth of 2^(1/grading_cubes)
//   per cube layer, 1.41 at the default 2), and under ∂H the same rule runs inward from
//   `hull_level`, the level that the hull's layer and triangulation are sized for. A site is
//   kept where its level is at least the smaller of the two.
// Points that a wrong inside/outside guess leaves inside M are harmless: TetGen carves M's
// interior away and `-j` drops the points no tet uses.

#include <limits>
#include <vector>

#include <moldcell/core/math.hpp>
#include <moldcell/core/mesh.hpp>

namespace moldcell::planner {

class SurfaceIndex;

struct VolumeSeedParams {
  /// Cube side of the finest BCC lattice (level 0), mm; > 0 (its tets have edges of 0.87 and
  /// 1 × this).
  double lattice_edge_mm = 0;
  /// Height of a layer above the one below, × the layer's spacing (0.82 for a regular tet).
  double layer_height_rel = 0.8;
  /// Least distance between the apices of one layer, × the layer's spacing.
  double layer_spacing_rel = 0.8;
  /// Distance from M within which the lattice keeps level 0, mm (infinity: no grading); best a few
  /// level-0 cubes beyond the boundary layers over M (which rise about 3 analysis edges).
  double fine_band_mm = std::numeric_limits<double>::infinity();
  /// Cubes of each graded level before the side doubles; ≥ 1.
  double grading_cubes = 2;
  /// Level of the lattice next to ∂H (its side lattice_edge_mm · 2^hull_level), and of the layer
  /// under ∂H; ≥ 0.
  int hull_level = 0;
};

/// Level of the graded lattice at `distance_mm` from M: 0 within the fine band, then the largest
/// k with fine_band + grading_cubes · lattice_edge · (2^k − 1) ≤ distance (at most 30).
int lattice_level(const VolumeSeedParams& params, double distance_mm);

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

/// The number of lattice points volume_seeds would place, estimated from a fixed quasi-random
/// sample of ∂H's box (8192 points, a closest-point query to each surface; within about 10 % once
/// the lattice has a few thousand points), so that a volume too large to mesh is refused before
/// the work.
double lattice_point_estimate(const core::Mesh& object, const SurfaceIndex& object_index,
                              const core::Mesh& hull, const SurfaceIndex& hull_index,
                              const VolumeSeedParams& params);

}  // namespace moldcell::planner
