#pragma once
// Escape paths (paper §4.1, §4.5): one multi-source Dijkstra over the tet edge graph from the
// admissible hull vertices, with the object-aware metric and the offset-surface bias λ_w.

#include <moldcell/core/config.hpp>

namespace moldcell::planner {

struct EscapePathParams {
  /// Weight the edge length by 1/(d² + ε), d = distance of the edge midpoint to M (mm), which
  /// pushes membranes away from tangency with M. false: plain Euclidean lengths. Default true.
  bool weighted = true;
  /// ε of the weight, mm² (the paper's 0.25 for models of 100–300 mm). Range [1e-6, 1e4],
  /// default 0.25.
  double weight_epsilon_mm2 = 0.25;
  /// Hull vertices closer than this fraction of the hull's bbox diagonal to the ∂H1/∂H2
  /// interface are not path destinations (discretisation noise). Range [0, 0.5], default 0.15.
  double interface_exclusion_rel = 0.15;
  /// Start each destination w at λ_w, its weighted distance to the offset surface ∂F of radius
  /// R = max distance from ∂H to M (the bowl fix of §4.5). Default true.
  bool offset_bias = true;
  /// Rounds of a majority filter over the side labels of the points that are not destinations:
  /// a point whose neighbours are mostly on the other side joins them. Removes one-edge fingers
  /// of the discrete Voronoi partition, which would give the pieces spurious handles. Range
  /// [0, 20], default 3.
  int side_filter_rounds = 3;
};
void describe(EscapePathParams& p, core::FieldVisitor& v);

}  // namespace moldcell::planner
