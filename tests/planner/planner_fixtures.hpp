#pragma once
// Shared by the planner tests: models and a coarse parameter set that keeps them fast.

#include <string>

#include <catch2/catch.hpp>

#include <moldcell/core/mesh_io.hpp>
#include <moldcell/planner/plan.hpp>

namespace moldcell::planner::testing {

inline core::Mesh load_model(const std::string& relative) {
  auto r = core::read_mesh(std::string(MOLDCELL_MODELS_DIR) + "/" + relative);
  REQUIRE(r.has_value());
  return std::move(r->mesh);
}

/// About 5× the default edge length and large tets away from M: seconds per model.
inline PlanParams coarse_params() {
  PlanParams p;
  p.analysis.target_edge_rel = 0.03;
  p.volume.lattice_edge_factor = 4;
  p.directions.direction_samples = 64;
  p.directions.visibility_samples = 3000;
  p.compare_unweighted = false;
  return p;
}

}  // namespace moldcell::planner::testing
