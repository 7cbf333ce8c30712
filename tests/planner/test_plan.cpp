// The whole cut-layout pipeline on the procedural models, and its failure messages.

#include <catch2/catch.hpp>

#include <moldcell/core/config.hpp>
#include <moldcell/core/repair.hpp>

#include "planner_fixtures.hpp"

using namespace moldcell;
using namespace moldcell::planner;

namespace {

core::Result<CutLayout> plan_model(const std::string& model, const PlanParams& params) {
  core::NullProgress none;
  return plan(testing::load_model(model), model, params, none);
}

void check_layout(const CutLayout& layout) {
  const auto& vol = layout.volume.volume;
  CHECK(check_invariants(vol).empty());
  CHECK(layout.parting_edges > 0);
  // Both sides of ∂H and of the volume are used.
  CHECK(std::count(vol.hull_side.begin(), vol.hull_side.end(), 1) > 0);
  CHECK(std::count(vol.hull_side.begin(), vol.hull_side.end(), 2) > 0);
  CHECK(layout.labels.tet_side.size() == vol.tets.size());
  CHECK(layout.labels.tet_piece.size() == vol.tets.size());
  CHECK(layout.cuts.tet_edge_mask.size() == vol.tets.size());
  CHECK(layout.labels.piece_count == static_cast<int>(layout.quality.topology.pieces.size()));
  CHECK(layout.directions.hidden_fraction_pair >= 0);
  CHECK(layout.directions.hidden_fraction_pair <=
        std::min(layout.directions.hidden_fraction_d1, layout.directions.hidden_fraction_d2) + 1e-12);
  CHECK(core::norm(layout.directions.d1) == Approx(1));
  CHECK(layout.membranes.faces.size() > 0);
  CHECK(layout.quality.membrane_area_ratio > 0);
  CHECK(layout.quality.membrane_patches >= 1);
  CHECK(layout.quality.angle_samples > 0);
}

}  // namespace

TEST_CASE("the torus plans into two balls parted across its flat side", "[planner][plan]") {
  auto layout = plan_model("procedural/torus.stl", testing::coarse_params());
  REQUIRE(layout.has_value());
  check_layout(*layout);
  const auto& q = layout->quality;
  CHECK(q.topology.pieces.size() >= 2);
  CHECK(q.topology.all_balls());
  // A flat torus (100 × 100 × 30 mm) opens along its axis.
  CHECK(std::abs(layout->directions.d1.z) > 0.9);
  CHECK(layout->directions.d1.z * layout->directions.d2.z < 0);
  CHECK(layout->directions.hidden_fraction_pair < 0.01);
  const auto json = plan_report(*layout, testing::coarse_params());
  CHECK(json["quality"]["all_pieces_balls"].get<bool>());
  CHECK(json["counts"]["tets"].get<std::size_t>() == layout->volume.volume.tets.size());
  CHECK(json["times_s"]["total"].get<double>() > 0);
  CHECK(json["config"]["analysis"]["target_edge_rel"].get<double>() == 0.03);
}

TEST_CASE("the trefoil knot has handles without additional membranes and gets some", "[planner][plan]") {
  auto params = testing::coarse_params();
  params.membranes.additional_membranes = false;
  params.completion.enabled = false;
  auto parting_only = plan_model("procedural/trefoil_knot_tube.stl", params);
  REQUIRE(parting_only.has_value());
  CHECK(parting_only->additional_edges == 0);
  CHECK(parting_only->completion.completion_edges == 0);
  // Each half of the mold wraps over the knot's arches: the metric must see those handles.
  CHECK(parting_only->quality.topology.pieces_with_handles > 0);

  params.membranes.additional_membranes = true;
  params.completion.enabled = true;
  auto full = plan_model("procedural/trefoil_knot_tube.stl", params);
  REQUIRE(full.has_value());
  check_layout(*full);
  CHECK(full->additional_edges > 0);
  CHECK(full->loop_triangles_exact < full->loop_triangles);  // the ball rejection does work
  CHECK(full->completion.paper_edges == full->additional_edges);
  CHECK(full->quality.topology.all_balls());
}

TEST_CASE("the weighted metric makes membranes meet M more steeply than plain geodesics", "[planner][plan]") {
  auto params = testing::coarse_params();
  params.compare_unweighted = true;
  // The knot, not the torus: around a torus both metrics give about 80° (the parting plane is
  // steep either way), so TetGen's run-to-run variation decides; around the knot the unweighted
  // membranes graze M by several degrees more.
  auto layout = plan_model("procedural/trefoil_knot_tube.stl", params);
  REQUIRE(layout.has_value());
  CHECK(layout->quality.median_angle_unweighted_deg >= 0);
  CHECK(layout->quality.median_angle_deg > layout->quality.median_angle_unweighted_deg);
  CHECK(layout->quality.median_angle_deg >= 60);
}

TEST_CASE("a sealed internal void is refused with the reason", "[planner][plan]") {
  auto layout = plan_model("procedural/sphere_internal_void.stl", testing::coarse_params());
  REQUIRE_FALSE(layout.has_value());
  CHECK(layout.error().code == core::ErrorCode::Unsupported);
  CHECK_THAT(layout.error().message, Catch::Contains("sealed"));
  CHECK_THAT(layout.error().message, Catch::Contains("void"));
}

TEST_CASE("self-intersecting input is refused and pointed to --repair", "[planner][plan]") {
  auto layout = plan_model("bad/self_intersecting_single_shell.stl", testing::coarse_params());
  REQUIRE_FALSE(layout.has_value());
  CHECK(layout.error().code == core::ErrorCode::InvalidMesh);
  CHECK_THAT(layout.error().message, Catch::Contains("--repair"));
}

TEST_CASE("configs/planner.json holds exactly the built-in defaults", "[planner][config]") {
  auto j = core::read_json_file(std::string(MOLDCELL_SOURCE_DIR) + "/configs/planner.json");
  REQUIRE(j.has_value());
  auto params = core::read_config<PlanParams>(*j, "planner.json");
  REQUIRE(params.has_value());
  CHECK(core::to_json(*params) == core::to_json(PlanParams{}));
  // And an unknown key is rejected by name.
  auto bad = *j;
  bad["escape"]["weight_epsilon"] = 1.0;
  auto rejected = core::read_config<PlanParams>(bad, "planner.json");
  REQUIRE_FALSE(rejected.has_value());
  CHECK_THAT(rejected.error().message, Catch::Contains("weight_epsilon"));
}

TEST_CASE("the silicone's outer surface is the hull or a height field, by name", "[planner][config]") {
  nlohmann::json j = {{"solids", {{"outer_surface", "height_field"}, {"outer_offset_mm", 6}}}};
  auto params = core::read_config<PlanParams>(j, "c.json");
  REQUIRE(params.has_value());
  CHECK(params->solids.outer_surface == "height_field");
  CHECK(params->solids.outer_offset_mm == 6);
  j["solids"]["outer_surface"] = "offset";
  auto rejected = core::read_config<PlanParams>(j, "c.json");
  REQUIRE_FALSE(rejected.has_value());
  CHECK_THAT(rejected.error().message, Catch::Contains("outer_surface"));
  j["solids"]["outer_surface"] = "hull";
  j["solids"]["outer_offset_mm"] = 0.5;
  rejected = core::read_config<PlanParams>(j, "c.json");
  REQUIRE_FALSE(rejected.has_value());
  CHECK_THAT(rejected.error().message, Catch::Contains("outer_offset_mm"));
}

// The acceptance list at the default parameters (a few minutes: [slow]).
TEST_CASE("acceptance models plan with every silicone piece a topological ball",
          "[planner][plan][slow][acceptance]") {
  struct Case {
    const char* model;
    bool repair;
  };
  const Case cases[] = {
      {"procedural/torus.stl", false},
      {"procedural/trefoil_knot_tube.stl", false},
      {"procedural/linked_tori_hopf.stl", false},
      {"procedural/bowl_thin_wall.stl", false},
      {"real/stl/bunny.stl", false},
      {"real/stl/kitten.stl", false},
      {"real/stl/eight.stl", false},
      {"real/stl/knot.stl", false},
      {"real/stl/hand.stl", false},
      {"real/stl/armadillo.stl", false},
      {"real/stl/dragon.stl", true},
      {"real/stl/igea.stl", false},
  };
  for (const auto& c : cases) {
    SECTION(c.model) {
      core::Mesh mesh = testing::load_model(c.model);
      if (c.repair) {
        auto repaired = core::repair(mesh);
        REQUIRE(repaired.has_value());
        mesh = std::move(repaired->mesh);
      }
      PlanParams params;
      params.compare_unweighted = false;
      core::NullProgress none;
      auto layout = plan(mesh, c.model, params, none);
      INFO(c.model << ": " << (layout ? "" : layout.error().message));
      REQUIRE(layout.has_value());
      check_layout(*layout);
      INFO("pieces " << layout->quality.topology.pieces.size() << ", with handles "
                     << layout->quality.topology.pieces_with_handles << ", off shell "
                     << layout->quality.topology.pieces_off_shell << ", left floating "
                     << layout->completion.unmerged_floating_pieces);
      CHECK(layout->quality.topology.all_balls());
    }
  }
}
