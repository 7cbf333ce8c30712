#pragma once
// The analysis surface: M coarsened for the volume analysis (edge collapse with the length of
// the shortest edge as cost and midpoint placement, guarded against normal flips) to a target
// edge length. The full-resolution input is kept for the mold solids.

#include <moldcell/core/config.hpp>
#include <moldcell/core/error.hpp>
#include <moldcell/core/mesh.hpp>
#include <moldcell/core/progress.hpp>

namespace moldcell::planner {

struct AnalysisSurfaceParams {
  /// Target edge length of the analysis surface and the tets near it, as a fraction of the
  /// model's bbox diagonal (the paper's TetWild setting). Range [0.001, 0.1], default 0.0065.
  double target_edge_rel = 0.0065;
  /// Edges shorter than this fraction of the target are collapsed (coarser input is used as
  /// it is). Range [0.05, 1], default 0.5.
  double collapse_below_factor = 0.5;
};
void describe(AnalysisSurfaceParams& p, core::FieldVisitor& v);

struct AnalysisSurface {
  core::Mesh mesh;
  double target_edge_mm = 0;
  double mean_edge_mm = 0;  ///< of the result
  bool decimated = false;
  /// True when decimation was tried but created self-intersections, so the input is used.
  bool decimation_rejected = false;
};

/// `mesh` must be closed, manifold and outward oriented. Errors: Cancelled.
core::Result<AnalysisSurface> analysis_surface(const core::Mesh& mesh, const AnalysisSurfaceParams& params,
                                               core::Progress& progress);

}  // namespace moldcell::planner
