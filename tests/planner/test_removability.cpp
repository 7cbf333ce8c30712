// M1 (removability.hpp): the silicone that cannot escape to its own shell, measured on the final
// smoothed membranes.

#include <map>
#include <string>

#include <catch2/catch.hpp>

#include <moldcell/planner/removability.hpp>

#include "planner_fixtures.hpp"

using namespace moldcell;
using namespace moldcell::planner;

namespace {

// Each model is planned once for all the test cases that look at it.
const CutLayout& planned(const std::string& model) {
  static std::map<std::string, CutLayout> cache;
  auto it = cache.find(model);
  if (it == cache.end()) {
    core::NullProgress none;
    auto layout = plan(testing::load_model(model), model, testing::coarse_params(), none);
    REQUIRE(layout.has_value());
    it = cache.emplace(model, std::move(*layout)).first;
  }
  return it->second;
}

Removability measure(const CutLayout& layout, const PlanParams& params) {
  core::NullProgress none;
  auto r = removability(layout, params, none);
  REQUIRE(r.has_value());
  return *r;
}

int counted_pieces(const CutTopology& t) {
  return static_cast<int>(t.pieces.size()) - t.crumbs;
}

}  // namespace

TEST_CASE("M1 finds every piece of the torus and the trefoil free to come off", "[planner][removability]") {
  for (const char* model : {"procedural/torus.stl", "procedural/trefoil_knot_tube.stl"}) {
    SECTION(model) {
      const auto& layout = planned(model);
      REQUIRE(layout.quality.topology.all_balls());
      const auto r = measure(layout, testing::coarse_params());
      // Both give exactly 0 (and 0 still-flagged edges). The bound leaves room for an edge or two
      // that the loop test's stitched strip flags next to M without a real handle (the bunny at
      // these settings: 11 edges, 6e-4) and is still 16× below the parting-only trefoil (1.6e-3).
      CHECK(r.blocked_fraction <= 1e-4);
      CHECK(r.blocked_volume_mm3 == Approx(r.blocked_fraction * r.silicone_volume_mm3));
      CHECK(r.floating_components == 0);
      CHECK(r.components_with_genus == 0);
      CHECK(r.unreachable_volume_mm3 == 0);
      // The smoothed membranes still cut the silicone into the plan's pieces.
      CHECK(r.components == counted_pieces(layout.quality.topology));
      CHECK(r.edges_cut_by_membranes > 0);
      CHECK(r.loops_tested > 0);
      // The silicone is the space between ∂H and M.
      const double expected = core::signed_volume(hull_surface_mesh(layout.volume.volume)) -
                              core::signed_volume(layout.analysis_surface);
      CHECK(r.silicone_volume_mm3 == Approx(expected).epsilon(1e-9));
      const auto j = to_json(r);
      CHECK(j["blocked_fraction"].get<double>() == r.blocked_fraction);
      CHECK(j["components"].get<int>() == r.components);
      CHECK(j["still_flagged_edges"].get<std::size_t>() == r.still_flagged_edges);
    }
  }
}

TEST_CASE("M1 reports the locked silicone of the trefoil's parting-only layout", "[planner][removability]") {
  auto params = testing::coarse_params();
  params.membranes.additional_membranes = false;
  params.completion.enabled = false;
  core::NullProgress none;
  const std::string model = "procedural/trefoil_knot_tube.stl";
  auto layout = plan(testing::load_model(model), model, params, none);
  REQUIRE(layout.has_value());
  REQUIRE(layout->additional_edges == 0);
  const auto r = measure(*layout, params);
  // Each half wraps over the knot's arches: handles, and loops that still enclose M (the membrane
  // test runs in M1 although the plan skipped it).
  CHECK(r.components_with_genus > 0);
  CHECK(r.still_flagged_edges > 0);
  CHECK(r.blocked_fraction > 1e-4);
  CHECK(r.flagged_volume_mm3 > 0);
  CHECK(r.blocked_volume_mm3 <= r.silicone_volume_mm3);
}

TEST_CASE("unsmoothed membranes cross exactly the plan's cut edges", "[planner][removability]") {
  // The marching-tetrahedra surface passes through the midpoint of every cut edge and misses every
  // other edge; the skirts make the crossings on M and ∂H robust (without them the trefoil's two
  // pieces leak into one, with a handle).
  for (const char* model : {"procedural/trefoil_knot_tube.stl", "procedural/torus.stl"}) {
    SECTION(model) {
      CutLayout layout = planned(model);
      const auto params = testing::coarse_params();
      auto raw = extract_membranes(layout.volume.volume, layout.cuts, params.meshing);
      REQUIRE(raw.has_value());
      layout.membranes = std::move(*raw);
      const auto r = measure(layout, params);
      CHECK(r.cut_edges_not_crossed == 0);
      CHECK(r.crossed_edges_not_cut == 0);
      CHECK(r.components == counted_pieces(layout.quality.topology));
      CHECK(r.components_with_genus == 0);
    }
  }
}

TEST_CASE("a hole in the membranes joins the torus's pieces around the tube", "[planner][removability]") {
  CutLayout layout = planned("procedural/torus.stl");
  REQUIRE(counted_pieces(layout.quality.topology) == 2);
  // Drop every membrane face on one side of the torus's axis (the torus is centred on it).
  core::Vec3 centre{};
  for (const auto& p : layout.analysis_surface.vertices) centre += p;
  centre = centre / static_cast<double>(layout.analysis_surface.vertices.size());
  auto& c = layout.membranes;
  MembraneSurface kept = c;
  kept.faces.clear();
  kept.face_kind.clear();
  kept.face_patch.clear();
  kept.face_tet.clear();
  for (std::size_t f = 0; f < c.faces.size(); ++f) {
    const auto& t = c.faces[f];
    if ((c.points[t[0]].x + c.points[t[1]].x + c.points[t[2]].x) / 3 > centre.x) continue;
    kept.faces.push_back(t);
    kept.face_kind.push_back(c.face_kind[f]);
    kept.face_patch.push_back(c.face_patch[f]);
    kept.face_tet.push_back(c.face_tet[f]);
  }
  REQUIRE(kept.faces.size() < c.faces.size());
  c = std::move(kept);
  const auto r = measure(layout, testing::coarse_params());
  // The upper and lower halves meet through the hole both inside and outside the ring: one piece
  // that wraps the tube.
  CHECK(r.components == 1);
  CHECK(r.components_with_genus == 1);
  CHECK(r.floating_components == 0);
}

TEST_CASE("M1 refuses a layout whose arrays do not match and stops when cancelled",
          "[planner][removability]") {
  const auto params = testing::coarse_params();
  CutLayout layout = planned("procedural/torus.stl");
  core::NullProgress none;
  RemovabilityParams bad;
  bad.trace_skirt_rel = -1;
  auto r = removability(layout, params, none, bad);
  REQUIRE_FALSE(r.has_value());
  CHECK(r.error().code == core::ErrorCode::InvalidArgument);
  CHECK_THAT(r.error().message, Catch::Contains("trace_skirt_rel"));

  core::CancelFlag cancel;
  cancel.cancel();
  r = removability(layout, params, cancel);
  REQUIRE_FALSE(r.has_value());
  CHECK(r.error().code == core::ErrorCode::Cancelled);

  layout.volume.volume.hull_side.clear();
  r = removability(layout, params, none);
  REQUIRE_FALSE(r.has_value());
  CHECK(r.error().code == core::ErrorCode::InvalidArgument);
}
