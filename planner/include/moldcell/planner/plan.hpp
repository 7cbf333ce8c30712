#pragma once
// The cut-layout planner (issue 3, paper §4): analysis surface → parting directions → mold
// volume (TetGen) → boundary partition → escape paths → parting and additional membrane edges →
// topological completion (every piece a ball) → membrane surface (marching tetrahedra) →
// smoothing, with the quality figures of DESIGN.md. mold_design.hpp turns it into the printable
// mold (paper §5).

#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include <moldcell/core/config.hpp>
#include <moldcell/core/error.hpp>
#include <moldcell/core/mesh.hpp>
#include <moldcell/core/progress.hpp>
#include <moldcell/planner/analysis_surface.hpp>
#include <moldcell/planner/cut_topology.hpp>
#include <moldcell/planner/escape_paths.hpp>
#include <moldcell/planner/membrane_edges.hpp>
#include <moldcell/planner/membrane_mesh.hpp>
#include <moldcell/planner/mold_checks.hpp>
#include <moldcell/planner/mold_solids.hpp>
#include <moldcell/planner/mold_volume.hpp>
#include <moldcell/planner/parting_directions.hpp>
#include <moldcell/planner/pour_analysis.hpp>
#include <moldcell/planner/removability.hpp>
#include <moldcell/planner/smoothing.hpp>
#include <moldcell/planner/stage_time.hpp>
#include <moldcell/planner/tet_volume.hpp>
#include <moldcell/planner/topological_completion.hpp>

namespace moldcell::planner {

struct PlanParams {
  AnalysisSurfaceParams analysis;
  PartingDirectionParams directions;
  MoldVolumeParams volume;
  EscapePathParams escape;
  MembraneEdgeParams membranes;
  CompletionParams completion;
  MembraneParams meshing;
  SmoothingParams smoothing;
  /// M1 of the mold-planner notes §6.2 on the final membranes (removability.hpp).
  RemovabilityParams removability;
  /// The printable mold (mold_solids.hpp), the pour analysis and the checks of the parts.
  MoldSolidParams solids;
  PourParams pour;
  MoldCheckParams checks;
  /// Also plan with plain Euclidean escape paths and report that layout's median membrane
  /// angle at M next to the weighted one (shows what the weighting does; costs a second
  /// escape-path, membrane and meshing pass). Default true.
  bool compare_unweighted = true;
  /// Check the input for self-intersections first (exact, CGAL) so the failure names the cause.
  /// Default true.
  bool check_self_intersections = true;
};
void describe(PlanParams& p, core::FieldVisitor& v);

/// Figures that say whether the cut layout is good (DESIGN.md "What makes a mold good").
struct PlanQuality {
  CutTopology topology;                     ///< pieces after cutting along every membrane
  double median_angle_deg = 0;              ///< angle at which membranes meet M (90 = perpendicular)
  double median_angle_unweighted_deg = -1;  ///< the same with plain Euclidean paths; −1 if not run
  std::size_t angle_samples = 0;            ///< membrane edges on M that entered the median
  double membrane_area_mm2 = 0;
  /// membrane_area_mm2 by kind: the parting surface, the additional membranes of the paper's
  /// test, those the completion added (a face in a tet with both kinds of additional cut edges is
  /// shared out by their counts).
  double parting_area_mm2 = 0, additional_area_mm2 = 0, completion_area_mm2 = 0;
  double object_area_mm2 = 0;
  double membrane_area_ratio = 0;  ///< membrane area / object area
  std::uint32_t membrane_patches = 0;
};

struct CutLayout {
  core::Mesh analysis_surface;  ///< the M the volume was built on
  PartingDirections directions;
  MoldVolume volume;  ///< tets, boundary, hull sides
  EdgeCuts cuts;
  VolumeLabels labels;
  MembraneSurface membranes;  ///< smoothed
  PlanQuality quality;
  /// Wall time of each stage in order (they add up to the total). "tetrahedra" is the wait for
  /// TetGen after the direction search, which runs at the same time.
  std::vector<StageTime> times;
  double tetrahedra_s =
      0;  ///< wall time of the mold volume (seeds and TetGen), overlapping "parting directions"
  /// Cut edges: parting surface, additional membranes from the paper's test (before pruning; see
  /// `completion` for what was pruned and added), and all edges of the volume.
  std::size_t parting_edges = 0, additional_edges = 0, edges = 0;
  CompletionStats completion;
  /// M1: the silicone that cannot escape, measured on the final smoothed membranes.
  Removability removability;
  /// The membrane test's work: loops built, their spanning triangles, and how many of those
  /// needed the exact AABB test (the rest were rejected by the clearance-ball test).
  std::size_t loops_tested = 0, loop_triangles = 0, loop_triangles_exact = 0;
  double target_edge_mm = 0;
  bool analysis_decimated = false;
};

/// Plans the cut layout of `model` (closed, manifold, outward, no self-intersections, no sealed
/// voids; `name` is used in messages). Errors: InvalidMesh (naming the defect and pointing to
/// --repair where that helps), Unsupported (a sealed internal void), Internal, Cancelled.
core::Result<CutLayout> plan(const core::Mesh& model, const std::string& name, const PlanParams& params,
                             core::Progress& progress);

/// plan.json: directions, counts, per-stage times, quality figures and the resolved config.
nlohmann::json plan_report(const CutLayout& layout, const PlanParams& params);

}  // namespace moldcell::planner
