#pragma once
// Validation report for a triangle surface: topology (closed, manifold, orientation, shells,
// genus), degeneracies, self-intersections (CGAL) and a verdict on whether it can be molded.

#include <cstddef>
#include <cstdint>
#include <string>
#include <utility>
#include <vector>

#include <nlohmann/json.hpp>

#include <moldcell/core/config.hpp>
#include <moldcell/core/error.hpp>
#include <moldcell/core/mesh.hpp>
#include <moldcell/core/progress.hpp>

namespace moldcell::core {

struct ValidateParams {
  /// Run the (slower) exact self-intersection test. Default true.
  bool check_self_intersections = true;
  /// A boundary loop counts as a small, fillable hole when it has at most this many edges
  /// (range 3..100000, default 200) ...
  int max_hole_edges = 200;
  /// ... and the patch across it (HoleReport::patch_area_mm2) would cover at most this fraction
  /// of the surface area (range 0..1, default 0.2).
  double max_hole_area_rel = 0.2;
};
void describe(ValidateParams& p, FieldVisitor& v);

struct ShellReport {
  std::size_t triangles = 0;
  std::size_t vertices = 0;
  bool closed = false;    ///< every edge has exactly two faces of this shell
  bool oriented = false;  ///< every edge is used once in each direction
  int genus = -1;         ///< (2 − χ)/2, only for closed, manifold, oriented shells; −1 otherwise
  double volume_mm3 = 0;  ///< signed; negative: the shell faces inward
  double area_mm2 = 0;
  int enclosed_by = -1;        ///< index of the innermost shell containing this one, −1 if none
  bool internal_void = false;  ///< an inward-facing shell inside another: a sealed cavity
  /// False when the nesting test could not decide whether a closed shell encloses this one (every
  /// ray from it grazed an edge or ran along a face); then enclosed_by and internal_void are unknown.
  bool nesting_checked = true;
};

/// One boundary loop, measured once: inspect, repair and plan all quote these numbers.
struct HoleReport {
  std::size_t edges = 0;
  double perimeter_mm = 0;
  /// Area of the patch hole filling would span across the loop: CGAL's minimal triangulation of
  /// the polyline (for loops over 500 edges its Delaunay-restricted search only; where that finds
  /// none, a fan from the loop's centroid, which bounds the minimal patch from above).
  double patch_area_mm2 = 0;
  double patch_area_rel = 0;  ///< patch_area_mm2 / the surface area
  bool fillable = false;      ///< within ValidateParams::max_hole_edges and max_hole_area_rel
};

enum class Verdict { Ready, Repairable, Rejected };
std::string_view to_string(Verdict v);

struct MeshReport {
  std::size_t triangles = 0;
  std::size_t vertices = 0;
  std::size_t edges = 0;
  std::size_t boundary_edges = 0;
  std::size_t boundary_loops = 0;
  /// Every boundary loop (after welding coincident vertices, as repair sees them): the holes too
  /// large to fill first, then by patch area, largest first.
  std::vector<HoleReport> holes;
  /// The first of `holes` (the worst: too large to fill if any is, else the largest): one hole,
  /// so its edge count, perimeter and patch area always belong together.
  std::size_t largest_hole_edges = 0;
  double largest_hole_perimeter_mm = 0;
  double largest_hole_area_mm2 = 0;
  std::size_t unfillable_holes = 0;        ///< holes over max_hole_edges or max_hole_area_rel
  std::size_t nonmanifold_edges = 0;       ///< edges with more than two faces
  std::size_t nonmanifold_vertices = 0;    ///< vertices whose faces form more than one fan
  std::size_t inconsistent_edges = 0;      ///< manifold edges whose two faces disagree on orientation
  std::size_t degenerate_repeated = 0;     ///< faces that repeat a vertex index
  std::size_t degenerate_zero_area = 0;    ///< faces with distinct indices but (near) zero area
  std::size_t duplicate_faces = 0;         ///< faces with the same vertex set as an earlier face
  long long self_intersecting_pairs = -1;  ///< −1 when not checked
  bool closed = false;
  bool manifold = false;
  bool oriented = false;
  bool outward = false;  ///< oriented and the total signed volume is positive
  double area_mm2 = 0;
  double volume_mm3 = 0;  ///< signed enclosed volume
  BBox bbox;
  std::vector<ShellReport> shells;
  /// Index into `shells` per triangle; no_shell for degenerate (repeated-vertex) triangles.
  std::vector<std::uint32_t> face_shell;
  static constexpr std::uint32_t no_shell = 0xFFFFFFFFu;
  std::size_t internal_voids = 0;
  std::size_t nesting_unchecked = 0;  ///< shells with nesting_checked false: never "ready to mold"
  Verdict verdict = Verdict::Rejected;
  std::string reason;    ///< one sentence explaining the verdict: problems, then advice
  std::string problems;  ///< what is wrong, without advice ("" for a ready mesh)
  std::string advice;    ///< what to do about it: repair it, or close it in a modelling tool
};

/// Computes the report. Never fails on bad geometry (that is what it reports); errors only
/// for Cancelled. `progress` may be null.
Result<MeshReport> validate(const Mesh& mesh, const ValidateParams& params = {},
                            Progress* progress = nullptr);

/// Closed shells whose |volume_mm3| is below `min_volume_mm3` (indices into report.shells,
/// ascending): debris such as the zero-volume bits a voxel rebuild can leave at thin tips, which
/// a mold would wrap in silicone as if they were parts. Never lists the shell of largest |volume|
/// (a model that is tiny as a whole is the user's to scale, not debris) nor internal voids (see
/// RepairParams::fill_internal_voids). Repair drops exactly these shells
/// (RepairParams::min_shell_volume_mm3); the planner refuses a model that has any.
std::vector<std::size_t> tiny_shells(const MeshReport& report, double min_volume_mm3);

/// The report as JSON (the `inspect --json` output).
nlohmann::json to_json(const MeshReport& report);
/// A human-readable multi-line report.
std::string format_report(const MeshReport& report, const std::string& name);

/// Number of intersecting pairs of faces that share no vertex or intersect beyond their shared
/// vertices/edge (CGAL, exact predicates). The soup need not be manifold.
Result<long long> count_self_intersections(const Mesh& mesh, Progress* progress = nullptr);
/// The intersecting face pairs themselves (indices into mesh.triangles), as counted above.
/// Errors: Internal, Cancelled.
Result<std::vector<std::pair<std::uint32_t, std::uint32_t>>> self_intersecting_pairs(
    const Mesh& mesh, Progress* progress = nullptr);
/// The intersecting pairs that involve at least one of `faces` (each pair once, ordered as
/// found): after moving a few vertices, the pairs of the faces around them, in one pass over the
/// mesh instead of a sweep of every face. Errors: InvalidArgument (a face index out of range).
Result<std::vector<std::pair<std::uint32_t, std::uint32_t>>> self_intersecting_pairs_of(
    const Mesh& mesh, const std::vector<std::uint32_t>& faces);

}  // namespace moldcell::core
