// Validation counts on meshes with known defects (the generated corpus documents each one).

#include <catch2/catch.hpp>

#include <moldcell/core/mesh_io.hpp>
#include <moldcell/core/validate.hpp>

#include "test_util.hpp"

using namespace moldcell;

namespace {
core::MeshReport inspect(const std::string& rel) {
  auto read = core::read_mesh(test::model(rel));
  REQUIRE(read);
  auto r = core::validate(read->mesh);
  REQUIRE(r);
  return *r;
}
}  // namespace

TEST_CASE("a cube built in code is a ready genus-0 solid", "[validate]") {
  auto r = core::validate(test::cube(20));
  REQUIRE(r);
  CHECK(r->verdict == core::Verdict::Ready);
  CHECK(r->volume_mm3 == Approx(8000));
  CHECK(r->area_mm2 == Approx(2400));
  REQUIRE(r->shells.size() == 1);
  CHECK(r->shells[0].genus == 0);
}

TEST_CASE("open hole: one 24-edge loop, repairable", "[validate]") {
  const auto r = inspect("bad/open_hole.stl");
  CHECK_FALSE(r.closed);
  CHECK(r.boundary_edges == 24);
  CHECK(r.boundary_loops == 1);
  CHECK(r.verdict == core::Verdict::Repairable);
}

TEST_CASE("non-manifold edge, vertex and fin", "[validate]") {
  const auto edge = inspect("bad/nonmanifold_edge.stl");
  CHECK(edge.nonmanifold_edges == 1);
  CHECK_FALSE(edge.manifold);
  const auto vertex = inspect("bad/nonmanifold_vertex.stl");
  CHECK(vertex.nonmanifold_edges == 0);
  CHECK(vertex.nonmanifold_vertices == 1);
  CHECK(vertex.closed);
  CHECK(vertex.shells.size() == 2);  // two cubes touching at a corner are two shells
  const auto fin = inspect("bad/nonmanifold_fin.stl");
  CHECK(fin.nonmanifold_edges == 1);
  CHECK(fin.boundary_edges == 2);
}

TEST_CASE("orientation defects", "[validate]") {
  const auto all = inspect("bad/flipped_normals_all.stl");
  CHECK(all.oriented);
  CHECK_FALSE(all.outward);
  CHECK(all.volume_mm3 < 0);
  const auto some = inspect("bad/flipped_normals_some.stl");
  CHECK_FALSE(some.oriented);
  CHECK(some.inconsistent_edges == 352);
  // Stored normals are ignored: winding decides.
  const auto stored = inspect("bad/stored_normals_wrong.stl");
  CHECK(stored.verdict == core::Verdict::Ready);
}

TEST_CASE("degenerate triangles are counted by kind", "[validate]") {
  const auto r = inspect("bad/degenerate_triangles.stl");
  CHECK(r.degenerate_repeated == 2);
  CHECK(r.degenerate_zero_area == 6);
  CHECK(r.verdict == core::Verdict::Repairable);
}

TEST_CASE("self-intersections that topology cannot see", "[validate]") {
  const auto shells = inspect("bad/self_intersecting_shells.stl");
  CHECK(shells.closed);
  CHECK(shells.manifold);
  CHECK(shells.shells.size() == 2);
  CHECK(shells.self_intersecting_pairs > 0);
  const auto spindle = inspect("bad/self_intersecting_single_shell.stl");
  CHECK(spindle.closed);
  CHECK(spindle.self_intersecting_pairs > 0);
  CHECK(spindle.verdict == core::Verdict::Repairable);
}

TEST_CASE("duplicate faces: every facet three times", "[validate]") {
  const auto r = inspect("bad/real/thingi10k_138207.stl");
  CHECK(r.duplicate_faces == 104);  // 156 facets = 52 distinct, each twice more
  CHECK(r.nonmanifold_edges > 0);
}

TEST_CASE("the teapot's small openings are fillable, a sheet is rejected with the reason", "[validate]") {
  const auto teapot = inspect("bad/real/teapot.obj");
  CHECK(teapot.boundary_edges > 0);
  CHECK(teapot.verdict == core::Verdict::Repairable);
  core::Mesh sheet;
  sheet.vertices = {{0, 0, 0}, {10, 0, 0}, {10, 10, 0}, {0, 10, 0}};
  sheet.triangles = {{0, 1, 2}, {0, 2, 3}};
  auto r = core::validate(sheet);
  REQUIRE(r);
  CHECK(r->verdict == core::Verdict::Rejected);
  CHECK_THAT(r->reason, Catch::Contains("open surface"));
}
