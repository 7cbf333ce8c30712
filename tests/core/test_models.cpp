// Every model of ../shared/models reads with the counts, closedness, genus, volume and area
// that manifest.json (meshcheck.py, an independent reader) lists.

#include <catch2/catch.hpp>
#include <fstream>
#include <nlohmann/json.hpp>

#include <moldcell/core/mesh_io.hpp>
#include <moldcell/core/validate.hpp>

#include "test_util.hpp"

using namespace moldcell;

namespace {

nlohmann::json manifest() {
  std::ifstream in(test::model("manifest.json"));
  REQUIRE(in);
  return nlohmann::json::parse(in);
}

void check_against(const std::filesystem::path& file, const nlohmann::json& expected,
                   bool self_intersections) {
  INFO(file.string());
  auto read = core::read_mesh(file);
  REQUIRE(read);
  core::ValidateParams vp;
  vp.check_self_intersections = self_intersections;
  auto r = core::validate(read->mesh, vp);
  REQUIRE(r);
  CHECK(r->triangles == expected["triangles"].get<std::size_t>());
  CHECK(r->vertices == expected["vertices_used"].get<std::size_t>());
  CHECK(r->boundary_edges == expected["boundary_edges"].get<std::size_t>());
  CHECK(r->nonmanifold_edges == expected["nonmanifold_edges"].get<std::size_t>());
  const bool closed = expected["closed_edge_manifold"].get<bool>();
  CHECK(r->closed == closed);
  CHECK(r->volume_mm3 == Approx(expected["signed_volume"].get<double>()).epsilon(1e-6));
  CHECK(r->area_mm2 == Approx(expected["surface_area"].get<double>()).epsilon(1e-6));
  if (closed && expected["nonmanifold_vertices"].get<int>() == 0) {
    std::vector<int> genus;
    for (const auto& s : r->shells) genus.push_back(s.genus);
    std::vector<int> want = expected["genus_per_component"].get<std::vector<int>>();
    std::sort(genus.begin(), genus.end());
    std::sort(want.begin(), want.end());
    CHECK(genus == want);
    CHECK(r->outward == expected["outward_oriented"].get<bool>());
  }
}

}  // namespace

TEST_CASE("real STL models match the manifest", "[models]") {
  const auto m = manifest();
  for (const auto& [name, entry] : m["real"].items()) {
    check_against(test::model("real/stl/" + name + ".stl"), entry["stl"], false);
  }
}

TEST_CASE("real models in their original formats (OBJ, OFF, PLY strips, PLY.gz) match the manifest",
          "[models]") {
  const auto m = manifest();
  for (const auto& [name, entry] : m["real"].items()) {
    check_against(test::model(entry["original_file"].get<std::string>()), entry["original"], false);
  }
}

TEST_CASE("procedural models match the manifest", "[models]") {
  const auto m = manifest();
  for (const auto& [name, entry] : m["procedural"].items()) {
    check_against(test::model("procedural/" + name + ".stl"), entry["analysis"], false);
  }
}

TEST_CASE("verdicts of the clean models", "[models]") {
  for (const char* f :
       {"real/stl/bunny.stl", "real/stl/kitten.stl", "real/stl/eight.stl", "procedural/torus.stl",
        "procedural/linked_tori_hopf.stl", "procedural/trefoil_knot_tube.stl"}) {
    INFO(f);
    auto read = core::read_mesh(test::model(f));
    REQUIRE(read);
    auto r = core::validate(read->mesh);
    REQUIRE(r);
    CHECK(r->self_intersecting_pairs == 0);
    CHECK(r->verdict == core::Verdict::Ready);
  }
}

TEST_CASE("the sealed void of sphere_internal_void is found", "[models]") {
  auto read = core::read_mesh(test::model("procedural/sphere_internal_void.stl"));
  REQUIRE(read);
  auto r = core::validate(read->mesh);
  REQUIRE(r);
  REQUIRE(r->shells.size() == 2);
  CHECK(r->internal_voids == 1);
  CHECK(r->verdict == core::Verdict::Repairable);
  CHECK_THAT(r->reason, Catch::Contains("void"));
}

TEST_CASE("dragon.stl has self-intersections that only the exact test sees", "[models]") {
  auto read = core::read_mesh(test::model("real/stl/dragon.stl"));
  REQUIRE(read);
  auto r = core::validate(read->mesh);
  REQUIRE(r);
  CHECK(r->closed);
  CHECK(r->manifold);
  // CGAL's Polygon_mesh_processing::self_intersections reports the same 20 pairs on this file.
  CHECK(r->self_intersecting_pairs == 20);
  CHECK(r->verdict == core::Verdict::Repairable);
}
