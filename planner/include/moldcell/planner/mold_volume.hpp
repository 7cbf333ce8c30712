#pragma once
// The mold volume O: ∂H = convex hull of the object offset by the mold margin, resampled to a
// near-uniform triangulation, and a TetGen tetrahedral mesh of the space between ∂H and the
// analysis surface M with M a subcomplex (no Steiner points on either surface: -Y). The interior
// points are placed before TetGen runs (boundary layers over M and under ∂H, a BCC lattice
// between them; volume_seeds.hpp), and TetGen builds their constrained Delaunay
// tetrahedralisation: its own quality refinement inserted them one at a time at about 13,000
// points a second, 4–5× slower than the whole seeded run.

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
  /// Edge length of the resampled hull triangulation as a multiple of the analysis edge length.
  /// Range [1, 20], default 3 (the hull region needs no fine tets).
  double hull_edge_factor = 3.0;
  /// Cube side of the BCC lattice that fills the volume away from M and ∂H, as a multiple of the
  /// analysis edge length (its tets have edges of 0.87 and 1 × the side). Range [1, 20], default
  /// 1.75 (tets twice the analysis size away from M, where the analysis needs less resolution).
  double lattice_edge_factor = 1.75;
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
  double hull_diagonal_mm = 0;  ///< bounding-box diagonal of ∂H
};

struct OffsetHull {
  core::Mesh mesh;          ///< ∂H, closed and outward
  double clearance_mm = 0;  ///< least distance from M to ∂H (0 if M pokes out)
};

/// The hull ∂H of `object` for the given margin, resampled at `edge_mm` or finer, so that M keeps
/// at least half the margin from it (unless the finest grid cannot).
OffsetHull offset_hull(const core::Mesh& object, double margin_mm, double edge_mm);

/// Tetrahedralises the space between offset_hull(object) and `object`. `object` must be closed,
/// manifold, outward oriented and free of self-intersections (validated by the caller).
/// Errors: InvalidMesh (TetGen found self-intersections, very close facets or tiny features,
/// each named, pointing to --repair), Unsupported (the volume would need more than about 18
/// million tets: the message names the parameters to change), Internal (TetGen ran out of memory
/// or failed), Cancelled.
core::Result<MoldVolume> build_mold_volume(const core::Mesh& object, double edge_mm, const MoldVolumeParams& params,
                                           core::Progress& progress);

}  // namespace moldcell::planner
