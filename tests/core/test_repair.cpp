// Repair: each defect class comes out as a valid solid (or is refused with a reason), and
// volumes are preserved.

#include <catch2/catch.hpp>

#include <moldcell/core/mesh_io.hpp>
#include <moldcell/core/repair.hpp>

#include "test_util.hpp"

using namespace moldcell;

namespace {

core::RepairResult repaired(const std::string& rel, const core::RepairParams& params = {}) {
  auto read = core::read_mesh(test::model(rel));
  REQUIRE(read);
  auto r = core::repair(read->mesh, params);
  INFO(rel << ": " << (r ? "" : r.error().message));
  REQUIRE(r);
  CHECK(r->after.verdict == core::Verdict::Ready);
  CHECK(r->after.closed);
  CHECK(r->after.manifold);
  CHECK(r->after.outward);
  CHECK(r->after.self_intersecting_pairs == 0);
  return *r;
}

}  // namespace

TEST_CASE("repair fixes orientation, holes, degeneracies and duplicates", "[repair]") {
  SECTION("all normals flipped") {
    const auto r = repaired("bad/flipped_normals_all.stl");
    CHECK(r.after.volume_mm3 == Approx(-r.before.volume_mm3).epsilon(1e-9));
  }
  SECTION("some normals flipped") {
    const auto r = repaired("bad/flipped_normals_some.stl");
    CHECK(r.after.volume_mm3 > 0);
  }
  SECTION("open hole filled") {
    const auto r = repaired("bad/open_hole.stl");
    CHECK(r.before.boundary_edges == 24);
    CHECK(r.after.triangles > r.before.triangles);
    CHECK_FALSE(r.voxel_remeshed);
  }
  SECTION("degenerate triangles dropped, box volume kept") {
    const auto r = repaired("bad/degenerate_triangles.stl");
    CHECK(r.after.volume_mm3 == Approx(64000).epsilon(1e-9));
    CHECK_FALSE(r.voxel_remeshed);
  }
  SECTION("every facet three times") {
    const auto r = repaired("bad/real/thingi10k_138207.stl");
    CHECK(r.after.duplicate_faces == 0);
  }
  SECTION("many small holes") {
    const auto r = repaired("bad/real/thingi10k_52863.stl");
    CHECK(r.before.boundary_edges == 160);
  }
}

TEST_CASE("repair fills a sealed internal void", "[repair]") {
  const auto r = repaired("procedural/sphere_internal_void.stl");
  CHECK(r.after.shells.size() == 1);
  CHECK(r.after.internal_voids == 0);
  // The cast is solid where the void was: the volume grows by the void's.
  CHECK(r.after.volume_mm3 > r.before.volume_mm3);
}

TEST_CASE("overlapping shells become their union by the voxel fallback", "[repair]") {
  const auto r = repaired("bad/self_intersecting_shells.stl");
  CHECK(r.voxel_remeshed);
  CHECK(r.after.shells.size() == 1);
  // Two r = 25 spheres 30 mm apart: union volume = 2·(4/3)πr³ − lens.
  const double R = 25, d = 30;
  const double lens = M_PI * (4 * R + d) * (2 * R - d) * (2 * R - d) / 12;
  const double expected = 2 * 4.0 / 3 * M_PI * R * R * R - lens;
  CHECK(r.after.volume_mm3 == Approx(expected).epsilon(0.03));  // the spheres are faceted
}

TEST_CASE("the adaptive voxel surface has far fewer triangles and the same volume", "[repair]") {
  core::RepairParams uniform;
  uniform.voxel_adaptivity = 0;
  const auto fine = repaired("bad/self_intersecting_shells.stl", uniform);
  const auto adaptive = repaired("bad/self_intersecting_shells.stl");
  REQUIRE(fine.voxel_remeshed);
  REQUIRE(adaptive.voxel_remeshed);
  CHECK(adaptive.after.triangles * 5 < fine.after.triangles);
  CHECK(adaptive.after.volume_mm3 == Approx(fine.after.volume_mm3).epsilon(0.005));
}

TEST_CASE("an open surface is refused, not voxelised into nonsense", "[repair]") {
  core::Mesh half_cube = test::cube(20);
  half_cube.triangles.resize(6);  // three of the six sides: a U-shaped sheet
  auto r = core::repair(half_cube);
  REQUIRE_FALSE(r);
  CHECK(r.error().code == core::ErrorCode::Unrepairable);
  CHECK_THAT(r.error().message, Catch::Contains("open surface"));
}

TEST_CASE("dragon.stl: 20 self-intersecting pairs resolved, volume within 1%", "[repair][slow]") {
  auto read = core::read_mesh(test::model("real/stl/dragon.stl"));
  REQUIRE(read);
  const double input_volume = core::signed_volume(read->mesh);
  const auto r = repaired("real/stl/dragon.stl");
  CHECK(r.before.self_intersecting_pairs == 20);
  CHECK(r.after.volume_mm3 == Approx(input_volume).epsilon(0.01));
}

TEST_CASE("dragon_vrip_res3.stl: non-manifold scan rebuilt, volume within 1% of the voxel estimate",
          "[repair][slow]") {
  const auto r = repaired("real/stl/dragon_vrip_res3.stl");
  CHECK(r.before.nonmanifold_edges == 2094);
  REQUIRE(r.voxel_remeshed);
  CHECK(r.after.volume_mm3 == Approx(r.voxel_volume_mm3).epsilon(0.01));
}
