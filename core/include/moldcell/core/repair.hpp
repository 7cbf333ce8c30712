#pragma once
// Mesh repair: weld, drop degenerate and duplicate faces, fix orientation (outward), stitch and
// fill small holes, fill sealed internal voids, drop closed shells too small to be more than
// debris, mend self-intersections locally (cut out the intersecting faces with a ring around them,
// refill the holes), and fall back to a voxel remesh (OpenVDB level set) only when the result
// still is not a valid solid. CGAL 5.5's experimental local self-intersection removal was tried
// and dropped: on some inputs of the broken-file corpus it ran for minutes. Hole fairing
// (triangulate_refine_and_fair_hole) needs Eigen, which core does not link: patches are refined,
// not faired.

#include <string>
#include <vector>

#include <moldcell/core/config.hpp>
#include <moldcell/core/error.hpp>
#include <moldcell/core/mesh.hpp>
#include <moldcell/core/progress.hpp>
#include <moldcell/core/validate.hpp>

namespace moldcell::core {

struct RepairParams {
  /// Merge vertices closer than this fraction of the bbox diagonal; 0 merges only identical
  /// coordinates. Range 0..0.01, default 0.
  double weld_tolerance_rel = 0;
  /// Holes with at most this many edges (range 3..100000, default 200) whose flat patch would
  /// cover at most max_hole_area_rel of the surface (range 0..1, default 0.2) are filled; larger
  /// ones make the mesh unrepairable (it is a sheet, not a solid).
  int max_hole_edges = 200;
  double max_hole_area_rel = 0.2;
  /// Fill sealed internal voids (inward-facing shells inside another shell): the cast comes out
  /// solid there anyway. Default true.
  bool fill_internal_voids = true;
  /// Closed shells enclosing less than this volume (|V|, mm³) are dropped, from the repaired
  /// input and after a voxel rebuild: debris such as the zero-volume 12-triangle shells a voxel
  /// rebuild can leave at thin tips, which a mold would wrap in silicone (see tiny_shells: the
  /// largest shell is always kept, internal voids are left to fill_internal_voids). Range
  /// 0..1000, 0 keeps every shell; default 1 (a 1 mm cube): far above such debris (0, or a few
  /// voxels: a voxel of the default rebuild of a 100 mm part is 0.04 mm³), far below a part
  /// worth casting on its own (it could not take a sprue of its own).
  double min_shell_volume_mm3 = 1;
  /// Allow the voxel fallback for inputs that stay non-manifold or self-intersecting. Default true.
  bool voxel_fallback = true;
  /// Voxel size of the fallback as a fraction of the bbox diagonal. Range 1e-4..0.05, default 0.002
  /// (0.26 mm on a 100 mm part: well under a 0.4 mm nozzle).
  double voxel_size_rel = 0.002;
  /// How far the voxel surface may merge flat regions into larger triangles (OpenVDB's
  /// adaptivity; 0 keeps one quad per voxel face crossed). Range 0..1, default 0.05: a
  /// fraction of the triangles, the shape unchanged within a fraction of a voxel.
  double voxel_adaptivity = 0.05;
};
void describe(RepairParams& p, FieldVisitor& v);

struct RepairResult {
  Mesh mesh;
  std::vector<std::string> actions;  ///< what was changed, one sentence each
  MeshReport before;
  MeshReport after;
  bool voxel_remeshed = false;
  double voxel_size_mm = 0;         ///< when voxel_remeshed
  double voxel_volume_mm3 = 0;      ///< the level set's own volume estimate, when voxel_remeshed
  std::size_t local_faces_cut = 0;  ///< faces cut out and refilled around self-intersections
  /// Two-sided distance between input and output (hausdorff_distance), mm; −1 when not measured
  /// (an input without a face of nonzero area).
  double hausdorff_max_mm = -1;
  double hausdorff_rms_mm = -1;
};

/// Repairs `mesh`. Errors: Unrepairable (with the reason), Cancelled, Internal. `progress` may be null.
Result<RepairResult> repair(const Mesh& mesh, const RepairParams& params = {}, Progress* progress = nullptr);

/// Two-sided distance between two surfaces (mm): from points sampled on each (every vertex and
/// `samples` more, area-weighted, from a fixed seed) to the other's nearest point (CGAL AABB tree).
struct SurfaceDistance {
  double max_mm = 0;  ///< the (approximate) Hausdorff distance: the larger of both directions
  double rms_mm = 0;  ///< root mean square over the samples of both sides
  std::size_t samples = 0;
};
/// Errors: InvalidArgument (a mesh without a face of nonzero area), Internal.
Result<SurfaceDistance> hausdorff_distance(const Mesh& a, const Mesh& b, std::size_t samples = 200'000);

struct VoxelRemeshResult {
  Mesh mesh;
  double voxel_size_mm = 0;
  double level_set_volume_mm3 = 0;
};

/// Voxel remesh through an OpenVDB narrow-band level set (union of all shells, self-intersections
/// resolved), meshed with the given adaptivity (0..1, see RepairParams). Errors: InvalidArgument
/// (voxel size, adaptivity), Internal (OpenVDB), Cancelled.
Result<VoxelRemeshResult> voxel_remesh(const Mesh& mesh, double voxel_size_mm, double adaptivity = 0,
                                       Progress* progress = nullptr);

}  // namespace moldcell::core
