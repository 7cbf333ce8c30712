#pragma once
// Mesh repair: weld, drop degenerate and duplicate faces, fix orientation (outward), stitch and
// fill small holes, fill sealed internal voids, drop closed shells too small to be more than
// debris, and fall back to a voxel remesh (OpenVDB level set) when the result still is not a
// valid solid (self-intersections, leftover non-manifold geometry). CGAL 5.5's experimental local
// self-intersection removal was tried and dropped: on some inputs of the broken-file corpus it ran
// for minutes.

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
  double voxel_size_mm = 0;       ///< when voxel_remeshed
  double voxel_volume_mm3 = 0;    ///< the level set's own volume estimate, when voxel_remeshed
};

/// Repairs `mesh`. Errors: Unrepairable (with the reason), Cancelled, Internal. `progress` may be null.
Result<RepairResult> repair(const Mesh& mesh, const RepairParams& params = {}, Progress* progress = nullptr);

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
