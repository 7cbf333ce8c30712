#pragma once
// Step 9 of the planner (paper §4.4, DESIGN.md step 9): Laplacian smoothing of the cut layout C
// that keeps its structure. Each round has two half steps, both with damping λ:
//
// 1. Polylines. The feature polylines of C are smoothed along themselves: a vertex with exactly
//    two polyline neighbours moves to p + λ((a + b)/2 − p). Polylines are C's traces on M and on
//    ∂H (boundary edges between two vertices on the same surface), re-projected onto that surface
//    after the move, and the feature lines inside the volume: junctions (non-manifold edges),
//    patch boundaries (kind changes) and free boundaries. Vertices where polylines branch or end,
//    or where an inner feature line meets M or ∂H, are corners and stay fixed (vertices on M or
//    ∂H are projected onto it once, first).
// 2. Interior. Every other vertex moves to p + λ(mean of its ring − p), with the polylines fixed.
//
// Both half steps are Jacobi updates (order independent, parallel). Units: mm.

#include <moldcell/core/config.hpp>
#include <moldcell/core/error.hpp>
#include <moldcell/core/mesh.hpp>
#include <moldcell/core/progress.hpp>
#include <moldcell/planner/membrane_mesh.hpp>

namespace moldcell::planner {

struct SmoothingParams {
  /// Rounds of (polyline step, interior step). Range 0–1000, default 10.
  int iterations = 10;
  /// Damping λ of every step: the fraction of the way to the neighbour average a vertex moves.
  /// Range (0, 1], default 0.5 (paper §4.4).
  double damping = 0.5;
  /// Keep the free boundaries of open membranes (where a membrane ends inside the volume) where
  /// the marching table put them instead of smoothing them along themselves (smoothing shortens
  /// them slightly). Default false.
  bool keep_free_boundaries = false;
  /// Use all cores (TBB). The result is identical either way. Default true.
  bool parallel = true;
};
void describe(SmoothingParams& p, core::FieldVisitor& v);

/// What smoothing did, for the stage report.
struct SmoothingStats {
  std::size_t interior_points = 0;  ///< smoothed by the interior step
  std::size_t polyline_points = 0;  ///< smoothed along a polyline inside the volume
  std::size_t trace_points = 0;     ///< smoothed along M or ∂H and re-projected
  std::size_t corner_points = 0;    ///< fixed (projected onto M or ∂H when on one)
  double max_projection_mm = 0;     ///< largest distance a vertex was moved by re-projection
};

/// Smooths `surface` in place (points only; connectivity, kinds, patches and constraints are
/// kept). `object` is M (the surface the Object points lie on), `hull` is ∂H.
/// Errors: InvalidArgument (bad parameters, arrays not matching the faces/points, an Object or
/// Hull point but an empty object or hull mesh), Cancelled.
core::Result<SmoothingStats> smooth_membranes(MembraneSurface& surface, const core::Mesh& object,
                                              const core::Mesh& hull, const SmoothingParams& params = {},
                                              core::Progress* progress = nullptr);

}  // namespace moldcell::planner
