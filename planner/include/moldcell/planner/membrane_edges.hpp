#pragma once
// Which tet edges the cut layout crosses (paper §4.1–4.2): parting-surface edges join points
// whose escape paths end on different sides of ∂H; additional-membrane edges join points whose
// escape-path loop (the two paths, the boundary path between their ends, the edge) spans a
// surface that crosses M.

#include <moldcell/core/config.hpp>

namespace moldcell::planner {

struct MembraneEdgeParams {
  /// Look for additional membranes at all (false: parting surface only). Default true.
  bool additional_membranes = true;
  /// Largest number of samples of the boundary path between two destinations. Range [2, 4096],
  /// default 64.
  int boundary_path_samples = 64;
};
void describe(MembraneEdgeParams& p, core::FieldVisitor& v);

}  // namespace moldcell::planner
