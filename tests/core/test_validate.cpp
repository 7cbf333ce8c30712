// Validation counts on meshes with known defects (the generated corpus documents each one).

#include <algorithm>
#include <cmath>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include <fmt/format.h>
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

namespace {

// The open shell of the issue: a sphere whose top 35 of 64 rings are gone (one 512-edge opening,
// about 57% of what is left as a flat patch) and 10 single triangles punched out further down.
core::Mesh open_shell() {
  const int segments = 512, rings = 64, cut_rings = 35;
  core::Mesh m = test::uv_sphere(25, segments, rings);
  std::vector<bool> drop(m.triangles.size());
  // Faces of ring band i (from the north pole) are segments × (i == 0 ? 1 : 2) from the start.
  const std::size_t cap = static_cast<std::size_t>(segments) * (1 + 2 * (cut_rings - 1));
  for (std::size_t f = 0; f < cap; ++f) drop[f] = true;
  for (int k = 0; k < 10; ++k) {
    const std::size_t band = 40 + 2 * static_cast<std::size_t>(k);
    drop[static_cast<std::size_t>(segments) * (1 + 2 * (band - 1)) + 100 * static_cast<std::size_t>(k)] =
        true;
  }
  std::vector<core::Triangle> kept;
  for (std::size_t f = 0; f < m.triangles.size(); ++f)
    if (!drop[f]) kept.push_back(m.triangles[f]);
  m.triangles = kept;
  core::compact_vertices(m);
  return m;
}

}  // namespace

TEST_CASE("an open shell: every hole measured, the largest one's edges and area belong together",
          "[validate][holes]") {
  auto r = core::validate(open_shell());
  REQUIRE(r);
  REQUIRE(r->boundary_loops == 11);
  REQUIRE(r->holes.size() == 11);
  const auto& big = r->holes.front();
  CHECK(big.edges == 512);
  CHECK_FALSE(big.fillable);
  // A flat disk across the cut at polar angle θ against the rest of the sphere: (1 − cos θ) / 2.
  const double theta = M_PI * 35 / 64;
  CHECK(big.patch_area_rel == Approx((1 - std::cos(theta)) / 2).epsilon(0.02));
  CHECK(r->largest_hole_edges == big.edges);
  CHECK(r->largest_hole_area_mm2 == big.patch_area_mm2);
  CHECK(r->largest_hole_perimeter_mm == big.perimeter_mm);
  CHECK(r->unfillable_holes == 1);
  for (std::size_t i = 1; i < r->holes.size(); ++i) {
    CHECK(r->holes[i].edges == 3);
    CHECK(r->holes[i].patch_area_mm2 > 0);
    CHECK(r->holes[i].fillable);
  }
  CHECK(r->verdict == core::Verdict::Rejected);
  CHECK_THAT(r->reason,
             Catch::Contains("11 holes, 1 of them too large to fill; the largest has 512 edges (limit "
                             "200) and would need a patch covering " +
                             fmt::format("{:.1f}%", 100 * big.patch_area_rel)));
  CHECK_THAT(r->reason, Catch::EndsWith("close it in a modelling tool"));
  CHECK_THAT(r->reason, !Catch::Contains("repair"));
  CHECK(r->advice == "close it in a modelling tool");
  CHECK(r->reason == r->problems + "; " + r->advice);
}

TEST_CASE("a long hole with a small patch is measured too, never printed as 0%", "[validate][holes]") {
  // The 512-triangle fan at the north pole: a 512-edge loop whose patch is a sliver of the surface.
  core::Mesh m = test::uv_sphere(25, 512, 64);
  m.triangles.erase(m.triangles.begin(), m.triangles.begin() + 512);
  core::compact_vertices(m);
  auto r = core::validate(m);
  REQUIRE(r);
  REQUIRE(r->holes.size() == 1);
  CHECK(r->holes[0].edges == 512);
  const double ring_radius = 25 * std::sin(M_PI / 64);
  CHECK(r->holes[0].patch_area_mm2 == Approx(M_PI * ring_radius * ring_radius).epsilon(0.01));
  CHECK(r->verdict == core::Verdict::Rejected);
  CHECK_THAT(r->reason,
             Catch::Contains("1 hole; it has 512 edges (limit 200) and would need a patch covering " +
                             fmt::format("{:.1f}%", 100 * r->holes[0].patch_area_rel)));
  CHECK_THAT(r->reason, !Catch::Contains(" 0.0%"));
}

namespace {

// `count` 2 mm cubes on a 3 mm grid, outward; cube k has its corner at grid_corner(k).
core::Vec3 grid_corner(int k) {
  return {3.0 * (k % 25), 3.0 * ((k / 25) % 25), 3.0 * (k / 625)};
}
core::Mesh cube_grid(int count) {
  core::Mesh m;
  for (int k = 0; k < count; ++k) core::append(m, test::cube(2, grid_corner(k)));
  return m;
}
core::Mesh inward_cube(double s, core::Vec3 origin) {
  core::Mesh m = test::cube(s, origin);
  for (auto& t : m.triangles) std::swap(t[1], t[2]);
  return m;
}

}  // namespace

TEST_CASE("nesting is checked on every shell, past 256 of them", "[validate][nesting]") {
  // 300 cubes; a small cube nested inside cube 280 and a sealed void inside cube 290.
  core::Mesh m = cube_grid(300);
  core::append(m, test::cube(0.5, grid_corner(280) + core::Vec3{0.7, 0.7, 0.7}));
  core::append(m, inward_cube(0.5, grid_corner(290) + core::Vec3{0.7, 0.7, 0.7}));
  auto r = core::validate(m);
  REQUIRE(r);
  REQUIRE(r->shells.size() == 302);
  CHECK(r->shells[300].enclosed_by == 280);
  CHECK_FALSE(r->shells[300].internal_void);
  CHECK(r->shells[301].enclosed_by == 290);
  CHECK(r->shells[301].internal_void);
  CHECK(r->internal_voids == 1);
  CHECK(r->nesting_unchecked == 0);
  std::size_t nested = 0;
  for (const auto& s : r->shells) nested += s.enclosed_by >= 0;
  CHECK(nested == 2);
  CHECK(r->verdict == core::Verdict::Repairable);
  CHECK_THAT(r->reason, Catch::Contains("1 sealed internal void"));
}

TEST_CASE("nesting among 10,000 shells: the one void is found", "[validate][nesting]") {
  core::Mesh m = cube_grid(10000);
  core::append(m, inward_cube(0.5, grid_corner(9876) + core::Vec3{0.7, 0.7, 0.7}));
  auto r = core::validate(m);
  REQUIRE(r);
  REQUIRE(r->shells.size() == 10001);
  CHECK(r->shells.back().enclosed_by == 9876);
  CHECK(r->internal_voids == 1);
  CHECK(r->nesting_unchecked == 0);
  CHECK(r->verdict == core::Verdict::Repairable);
  // Without the void the same grid is ready: nothing else is nested.
  auto clean = core::validate(cube_grid(10000));
  REQUIRE(clean);
  CHECK(clean->verdict == core::Verdict::Ready);
  CHECK(std::none_of(clean->shells.begin(), clean->shells.end(),
                     [](const core::ShellReport& s) { return s.enclosed_by >= 0; }));
}

TEST_CASE("validation reports one progress bar that never goes back", "[validate][progress]") {
  struct Recorder final : core::Progress {
    std::vector<std::pair<std::string, double>> updates;
    void update(std::string_view stage, double fraction) override {
      updates.emplace_back(std::string(stage), fraction);
    }
  } rec;
  core::Mesh m = cube_grid(300);
  core::append(m, test::cube(4, {1, 1, 1}));  // overlaps cubes: the self-intersection test has work
  auto r = core::validate(m, {}, &rec);
  REQUIRE(r);
  REQUIRE(r->self_intersecting_pairs > 0);
  REQUIRE(rec.updates.size() >= 3);
  double last = 0;
  for (const auto& [stage, fraction] : rec.updates) {
    CHECK(stage == "validating");
    CHECK(fraction >= last);
    last = fraction;
  }
  CHECK(last == 1);
}

TEST_CASE("the pairs of chosen faces are the full sweep's pairs that involve them", "[validate]") {
  core::Mesh m = test::uv_sphere(10, 48, 24);
  core::append(m, test::uv_sphere(6, 32, 16, {8, 0, 0}));
  core::append(m, test::cube(4, {1, 1, 1}));
  auto all = core::self_intersecting_pairs(m);
  REQUIRE(all);
  REQUIRE(all->size() > 20);
  // Every third face, and faces out of range are refused.
  std::vector<std::uint32_t> chosen;
  for (std::uint32_t f = 0; f < m.triangles.size(); f += 3) chosen.push_back(f);
  auto some = core::self_intersecting_pairs_of(m, chosen);
  REQUIRE(some);
  auto key = [](std::pair<std::uint32_t, std::uint32_t> p) {
    return std::pair{std::min(p.first, p.second), std::max(p.first, p.second)};
  };
  std::vector<std::pair<std::uint32_t, std::uint32_t>> expected, got;
  for (const auto& p : *all)
    if (p.first % 3 == 0 || p.second % 3 == 0) expected.push_back(key(p));
  for (const auto& p : *some) got.push_back(key(p));
  std::sort(expected.begin(), expected.end());
  std::sort(got.begin(), got.end());
  CHECK_FALSE(expected.empty());
  CHECK(got == expected);
  CHECK(core::self_intersecting_pairs_of(m, {}).value().empty());
  CHECK_FALSE(core::self_intersecting_pairs_of(m, {static_cast<std::uint32_t>(m.triangles.size())}));
}
