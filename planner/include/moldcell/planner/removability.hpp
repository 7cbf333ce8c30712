#pragma once
// M1 of the mold-planner notes (§6.2 item 1): how much silicone cannot escape to its own shell,
// measured on the final meshed and smoothed membranes (after pruning and completion), so that it
// catches membrane holes that the marching tetrahedra or the smoothing opened and silicone that
// pruning a "tiny" patch left locked in.
//
// Method:
// 1. Cut. Every tet edge that crosses a triangle of CutLayout::membranes is dropped (exact
//    segment–triangle predicates against an AABB tree of the membrane faces; touching counts).
//    Each trace of a membrane on M or ∂H gets a skirt: a strip hanging from the trace edge away
//    from O (into the object, out of the hull). A trace is a chord between points on the surface:
//    over a concave part of M, a crease above all, and anywhere on the convex ∂H, it leaves a
//    sliver of O between itself and the surface through which the tet edges on the surface would
//    pass uncut (on the hand at the coarse test settings this joined the two pieces twice over).
//    The skirts at a trace vertex hang along one ray (the mean normal around the vertex), so
//    membrane and skirts close up around it; without smoothing the crossings are then exactly the
//    plan's cut edges.
// 2. Components. The connected components of the tet points over the remaining edges, with the
//    Betti numbers of cut_topology.hpp (the cut complex of the dropped edges). A component without
//    a whole tet (points wrapped in membranes, less than one tet of silicone) is a crumb and is
//    not counted. A component's shell interface is its points on ∂H.
// 3. Escape. One multi-source Dijkstra over the remaining edges from the shell interface of every
//    component (so every path stays inside its component), with the plan's EscapePathParams: the
//    weighted metric, the offset bias λ_w, and the interface exclusion (a component whose shell
//    points all lie in the excluded band starts from all of them).
// 4. Membrane test again. The loop test of membrane_edges (paper §4.2) on every remaining edge,
//    with the new paths: an edge whose loop spans a surface crossing M is still flagged.
// Blocked silicone = the tets with a corner in a counted component that does not touch ∂H
// (unreachable) or with a still-flagged edge, whole-tet volumes.
// Units: mm, mm³.

#include <cstddef>

#include <nlohmann/json.hpp>

#include <moldcell/core/config.hpp>
#include <moldcell/core/error.hpp>
#include <moldcell/core/progress.hpp>

namespace moldcell::planner {

struct CutLayout;
struct PlanParams;

struct RemovabilityParams {
  /// Measure M1 as part of every plan (read by the caller that runs removability(); the function
  /// itself always measures). Default true.
  bool enabled = true;
  /// Depth of the skirt under each membrane trace vertex on M and ∂H as a fraction of its
  /// longest trace edge, on M at most half the object's thickness there (0 = no skirt). Range
  /// [0, 4], default 1 (a chord across a crease of M of 70° needs 0.71 along the bisector; at 0.5
  /// the smoothed hand still leaked).
  double trace_skirt_rel = 1.0;
};
void describe(RemovabilityParams& p, core::FieldVisitor& v);

/// M1 figures (plan.json "removability"). Targets: blocked_fraction 0, floating_components 0,
/// components_with_genus 0.
struct Removability {
  /// blocked_volume_mm3 / silicone_volume_mm3.
  double blocked_fraction = 0;
  /// Volume of the tets that are unreachable or still flagged (see the header comment), mm³.
  double blocked_volume_mm3 = 0;
  /// Of blocked_volume_mm3: the tets with a corner in a component off ∂H, mm³.
  double unreachable_volume_mm3 = 0;
  /// Of blocked_volume_mm3: the tets with a still-flagged edge, mm³.
  double flagged_volume_mm3 = 0;
  /// Volume of all tets of O (M to ∂H), mm³.
  double silicone_volume_mm3 = 0;
  /// Components of the silicone cut along the final membranes (crumbs not counted).
  int components = 0;
  /// Of those, components without a point on ∂H (floating silicone).
  int floating_components = 0;
  /// Of those, components with b1 > 0 (a handle: the piece cannot come off).
  int components_with_genus = 0;
  /// Of those, components with b2 > 0 (silicone enclosing a void: a shell of M it alone wraps, or
  /// a closed membrane blister).
  int components_with_voids = 0;
  /// Components of less than one whole tet (points wrapped in membranes), not counted above.
  int crumbs = 0;
  /// Tet edges that cross a membrane triangle (or a trace skirt).
  std::size_t edges_cut_by_membranes = 0;
  /// Edges the plan cut that no membrane triangle crosses (holes opened by meshing or smoothing;
  /// with free membrane boundaries inside the volume some are expected).
  std::size_t cut_edges_not_crossed = 0;
  /// Edges a membrane triangle crosses that the plan did not cut (the smoothing moved the
  /// membrane over them).
  std::size_t crossed_edges_not_cut = 0;
  /// Remaining edges whose loop still spans a surface that crosses M.
  std::size_t still_flagged_edges = 0;
  /// Remaining edges of the components on ∂H whose loop was built and tested (all of them).
  std::size_t loops_tested = 0;
  /// Wall time of removability(), s.
  double seconds = 0;
};

/// M1 of `layout` as plan() returned it for `params` (used: the escape-path metric, the membrane
/// test's boundary-path sampling, the mold margin and hull edge factor of the hull query). The
/// membrane test runs whether or not params.membranes.additional_membranes is set.
/// Parallel (TBB). Errors: InvalidArgument (the layout's arrays do not match its volume,
/// `options` out of range), Cancelled.
core::Result<Removability> removability(const CutLayout& layout, const PlanParams& params,
                                        core::Progress& progress, const RemovabilityParams& options = {});

nlohmann::json to_json(const Removability& r);

}  // namespace moldcell::planner
