#pragma once
// The mold volume O: ∂H = convex hull of the object offset by the mold margin, resampled to a
// near-uniform triangulation, and a TetGen tetrahedral mesh of the space between ∂H and the
// analysis surface M with M a subcomplex (no Steiner points on either surface: -Y).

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
  /// TetGen quality bound: largest radius-edge ratio (-q). Range [1.1, 4], default 1.4.
  double max_radius_edge_ratio = 1.4;
  /// TetGen quality bound: smallest dihedral angle, degrees (-q.../angle). Range [0, 18], default 12.
  double min_dihedral_deg = 12.0;
  /// Largest tet volume as a multiple of the volume of a regular tet with the analysis edge
  /// length (-a). Range [0.5, 1000], default 8 (tets grow away from M, where the analysis needs
  /// less resolution).
  double max_volume_factor = 8.0;
};
void describe(MoldVolumeParams& p, core::FieldVisitor& v);

struct MoldVolume {
  TetVolume volume;  ///< hull_side still empty (boundary_partition fills it)
  /// Per tet, the neighbour across the face opposite corner i, or -1 on ∂H or M.
  std::vector<std::array<std::int32_t, 4>> tet_neighbors;
  /// Per object face, its shell (connected component of M), 0-based.
  std::vector<std::int32_t> object_face_shell;
  int object_shells = 0;
  double hull_diagonal_mm = 0;  ///< bounding-box diagonal of ∂H
};

/// The hull ∂H of `object` for the given margin, resampled at `edge_mm` (outward, closed).
core::Mesh offset_hull(const core::Mesh& object, double margin_mm, double edge_mm);

/// Tetrahedralises the space between offset_hull(object) and `object`. `object` must be closed,
/// manifold, outward oriented and free of self-intersections (validated by the caller).
/// Errors: InvalidMesh (TetGen found self-intersections, very close facets or tiny features,
/// each named, pointing to --repair), Internal (TetGen ran out of memory or failed),
/// Cancelled.
core::Result<MoldVolume> build_mold_volume(const core::Mesh& object, double edge_mm, const MoldVolumeParams& params,
                                           core::Progress& progress);

}  // namespace moldcell::planner
