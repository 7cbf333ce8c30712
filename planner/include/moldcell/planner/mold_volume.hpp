#pragma once
// The mold volume O: ∂H = convex hull of the object offset by the mold margin, resampled to a
// near-uniform triangulation, and a TetGen tetrahedral mesh of the space between ∂H and the
// analysis surface M with M a subcomplex (no Steiner points on either surface: -Y). The interior
// points are placed before TetGen runs (boundary layers over M and under ∂H, a BCC lattice
// between them; volume_seeds.hpp), and TetGen builds their constrained Delaunay
// tetrahedralisation: its own quality refinement inserted them one at a time at about 13,000
// points a second, 4–5× slower than the whole seeded run.
//
// The margin is in mm while the analysis edge is a fraction of the object's size, so the volume
// is graded: tets of the analysis size next to M, the lattice's cube kept within a band of
// fine_band_factor analysis edges around M and doubling every grading_cubes cubes beyond it
// (2^(1/2) = 1.41 per cube layer at the default), and the hull's triangulation and layer sized
// for the cube the lattice reaches at mold_margin_mm from M. A 100 mm object at the default 10 mm
// margin lies within the band almost everywhere (the lattice is uniform, as before); a 10 mm one
// gets about as many tets as it, not 1000× more.

#include <array>
#include <cstdint>
#include <vector>

#include <moldcell/core/config.hpp>
#include <moldcell/core/error.hpp>
#include <moldcell/core/mesh.hpp>
#include <moldcell/core/progress.hpp>
#include <moldcell/planner/tet_volume.hpp>

namespace moldcell::planner {

struct MoldVolumeParams {
  /// Silicone thickness around the object: ∂H is the convex hull of M offset by this, mm.
  /// Range [1, 200], default 10.
  double mold_margin_mm = 10.0;
  /// Edge length of the resampled hull triangulation as a multiple of the analysis edge length,
  /// times the growth of the lattice's cube at mold_margin_mm from M (2^level, 1 when the margin
  /// lies within the fine band). Range [1, 20], default 3 (the hull region needs no fine tets).
  double hull_edge_factor = 3.0;
  /// Cube side of the BCC lattice next to M's boundary layers, as a multiple of the analysis edge
  /// length (its tets have edges of 0.87 and 1 × the side). Range [1, 20], default 1.75 (tets
  /// twice the analysis size away from M, where the analysis needs less resolution).
  double lattice_edge_factor = 1.75;
  /// Thickness of the band around M in which the lattice keeps that cube, as a multiple of the
  /// analysis edge length (the boundary layers over M take about 3 of it). Range [4, 1000],
  /// default 10 (about the default 10 mm margin for a 100 mm object); 1000: no grading.
  double fine_band_factor = 10.0;
  /// Beyond the band (and inward from ∂H's layer), the lattice's cube side doubles every this
  /// many of its cubes: a growth of 2^(1/grading_cubes) per cube layer. Range [1, 16], default 2
  /// (1.41 per layer).
  double grading_cubes = 2.0;
};
void describe(MoldVolumeParams& p, core::FieldVisitor& v);

struct MoldVolume {
  TetVolume volume;  ///< hull_side still empty (boundary_partition fills it)
  /// Per tet, the neighbour across the face opposite corner i, or -1 on ∂H or M.
  std::vector<std::array<std::int32_t, 4>> tet_neighbors;
  /// Per object face, its shell (connected component of M), 0-based.
  std::vector<std::int32_t> object_face_shell;
  int object_shells = 0;
  std::size_t layer_seeds = 0;    ///< seed points of the boundary layers given to TetGen
  std::size_t lattice_seeds = 0;  ///< and of the lattice
  double hull_diagonal_mm = 0;    ///< bounding-box diagonal of ∂H
  /// Least distance from M to ∂H as measured on the hull used (OffsetHull::clearance_mm): a lower
  /// bound for the membrane test. At least half the margin unless the finest hull grid could not
  /// keep it, and at most 1/cos(0.13π) ≈ 1.09 × the margin (the polytope is built just outside
  /// the margin's offset); about 10.2–10.5 mm at the default 10 mm.
  double hull_clearance_mm = 0;
  double hull_edge_mm = 0;  ///< edge length the hull was resampled at (OffsetHull::edge_mm)
  /// Lattice level next to ∂H: its cube is lattice_edge_factor × the analysis edge × 2^hull_level.
  int hull_level = 0;
};

struct OffsetHull {
  core::Mesh mesh;          ///< ∂H, closed and outward
  double clearance_mm = 0;  ///< least distance from M to ∂H (0 if M pokes out)
  double edge_mm = 0;       ///< the edge length requested of the grid that was kept
};

/// The hull ∂H of `object` for the given margin, resampled at `edge_mm` or finer (halved until M
/// keeps at least half the margin from it, unless the finest grid cannot).
OffsetHull offset_hull(const core::Mesh& object, double margin_mm, double edge_mm);

/// Tetrahedralises the space between offset_hull(object) and `object`. `object` must be closed,
/// manifold, outward oriented and free of self-intersections (validated by the caller).
/// Errors: InvalidMesh (TetGen found self-intersections, very close facets or tiny features,
/// each named, pointing to --repair), Unsupported (the lattice would need more than about 18
/// million tets, estimated before the work: the message names the parameters to change),
/// Internal (TetGen ran out of memory or failed), Cancelled.
core::Result<MoldVolume> build_mold_volume(const core::Mesh& object, double edge_mm,
                                           const MoldVolumeParams& params, core::Progress& progress);

}  // namespace moldcell::planner
