// Repair: each defect class comes out as a valid solid (or is refused with a reason), and
// volumes are preserved.

#include <algorithm>
#include <array>
#include <cmath>
#include <functional>
#include <numeric>
#include <optional>
#include <string_view>

#include <fmt/format.h>
#include <catch2/catch.hpp>

#include <moldcell/core/mesh_io.hpp>
#include <moldcell/core/repair.hpp>

#include "test_util.hpp"

using namespace moldcell;

namespace {

std::string all_actions(const core::RepairResult& r) {
  return std::accumulate(r.actions.begin(), r.actions.end(), std::string(),
                         [](std::string a, const std::string& b) { return a + b + "\n"; });
}

core::Mesh inward(core::Mesh m) {
  for (auto& t : m.triangles) std::swap(t[1], t[2]);
  return m;
}

// The outward boundary of a union of cells of the rectilinear grid g[0] × g[1] × g[2]: one closed
// manifold shell when the solid cells are face-connected and none touch along an edge or a corner
// only. Cell (i, j, k) spans [g[0][i], g[0][i+1]] × ...
core::Mesh polycube(const std::array<std::vector<double>, 3>& g,
                    const std::function<bool(int, int, int)>& solid) {
  const std::array<int, 3> n{static_cast<int>(g[0].size()) - 1, static_cast<int>(g[1].size()) - 1,
                             static_cast<int>(g[2].size()) - 1};
  auto filled = [&](const std::array<int, 3>& c) {
    for (int a = 0; a < 3; ++a)
      if (c[a] < 0 || c[a] >= n[a]) return false;
    return solid(c[0], c[1], c[2]);
  };
  auto index = [&](const std::array<int, 3>& p) {
    return static_cast<std::uint32_t>(p[0] + (n[0] + 1) * (p[1] + (n[1] + 1) * p[2]));
  };
  core::Mesh m;
  for (int k = 0; k <= n[2]; ++k)
    for (int j = 0; j <= n[1]; ++j)
      for (int i = 0; i <= n[0]; ++i) m.vertices.push_back({g[0][i], g[1][j], g[2][k]});
  for (int k = 0; k < n[2]; ++k)
    for (int j = 0; j < n[1]; ++j)
      for (int i = 0; i < n[0]; ++i) {
        const std::array<int, 3> c{i, j, k};
        if (!filled(c)) continue;
        for (int a = 0; a < 3; ++a)
          for (int side : {-1, 1}) {
            auto next = c;
            next[a] += side;
            if (filled(next)) continue;
            // Corners (0,0), (1,0), (1,1), (0,1) in the axes u, v: counter-clockwise about +a.
            const int u = (a + 1) % 3, v = (a + 2) % 3;
            std::array<std::uint32_t, 4> q{};
            for (int r = 0; r < 4; ++r) {
              auto p = c;
              p[a] += side > 0 ? 1 : 0;
              p[u] += r == 1 || r == 2;
              p[v] += r >= 2;
              q[r] = index(p);
            }
            if (side < 0) std::swap(q[1], q[3]);
            m.triangles.push_back({q[0], q[1], q[2]});
            m.triangles.push_back({q[0], q[2], q[3]});
          }
      }
  core::compact_vertices(m);
  return m;
}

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

TEST_CASE("tiny_shells lists the closed shells under the volume, never the largest nor a void", "[repair]") {
  core::Mesh m = test::cube(20);
  core::append(m, test::cube(0.5, {30, 0, 0}));         // 0.125 mm³, outside
  core::append(m, test::cube(2, {0, 30, 0}));           // 8 mm³
  core::append(m, inward(test::cube(0.5, {5, 5, 5})));  // a sealed void of 0.125 mm³
  auto report = core::validate(m);
  REQUIRE(report);
  REQUIRE(report->shells.size() == 4);
  REQUIRE(report->internal_voids == 1);
  CHECK(core::tiny_shells(*report, 1) == std::vector<std::size_t>{1});
  CHECK(core::tiny_shells(*report, 10) == std::vector<std::size_t>{1, 2});
  CHECK(core::tiny_shells(*report, 0).empty());
  // A model that is tiny as a whole keeps its largest shell.
  core::Mesh small = test::cube(0.5);
  core::append(small, test::cube(0.2, {2, 0, 0}));
  auto small_report = core::validate(small);
  REQUIRE(small_report);
  CHECK(core::tiny_shells(*small_report, 1) == std::vector<std::size_t>{1});
}

TEST_CASE("repair drops closed shells under min_shell_volume_mm3 and says so", "[repair]") {
  core::Mesh m = test::cube(20);
  core::append(m, test::cube(0.5, {30, 0, 0}));
  core::append(m, test::cube(0.5, {0, 30, 0}));
  auto r = core::repair(m);
  REQUIRE(r);
  CHECK(r->before.shells.size() == 3);
  CHECK(r->before.verdict == core::Verdict::Ready);  // validation alone sees nothing wrong
  CHECK(r->after.verdict == core::Verdict::Ready);
  CHECK(r->after.shells.size() == 1);
  CHECK(r->after.volume_mm3 == Approx(8000).epsilon(1e-9));
  CHECK_FALSE(r->voxel_remeshed);
  CHECK_THAT(all_actions(*r), Catch::Contains("dropped 2 closed shells under 1 mm³ (0.25 mm³ total)"));
}

TEST_CASE("closed shells at or above min_shell_volume_mm3 are kept", "[repair]") {
  core::Mesh m = test::cube(20);
  core::append(m, test::cube(2, {30, 0, 0}));    // 8 mm³
  core::append(m, test::cube(0.5, {0, 30, 0}));  // 0.125 mm³
  SECTION("default: the 8 mm³ cube stays") {
    auto r = core::repair(m);
    REQUIRE(r);
    REQUIRE(r->after.shells.size() == 2);
    CHECK(r->after.volume_mm3 == Approx(8008).epsilon(1e-9));
    CHECK_THAT(all_actions(*r), Catch::Contains("dropped 1 closed shell under 1 mm³ (0.125 mm³ total)"));
  }
  SECTION("0 keeps every shell") {
    core::RepairParams p;
    p.min_shell_volume_mm3 = 0;
    auto r = core::repair(m, p);
    REQUIRE(r);
    CHECK(r->after.shells.size() == 3);
    CHECK_THAT(all_actions(*r), !Catch::Contains("dropped"));
  }
  SECTION("10 mm³ drops both small cubes") {
    core::RepairParams p;
    p.min_shell_volume_mm3 = 10;
    auto r = core::repair(m, p);
    REQUIRE(r);
    CHECK(r->after.shells.size() == 1);
    CHECK_THAT(all_actions(*r), Catch::Contains("dropped 2 closed shells under 10 mm³ (8.12 mm³ total)"));
  }
}

TEST_CASE("a voxel rebuild that pinches off a tip drops the debris shell and says so", "[repair]") {
  // One shell: a 20 mm cube with a 0.8 mm cube held by a 3 mm rod 0.05 mm thick, far thinner than
  // the voxels (0.22 mm), so that the level set keeps the tip and loses the rod. An overlapping
  // 12 mm cube makes the input self-intersecting, which forces the rebuild.
  const double c = 10.013, w = 0.05, tip = 0.8, rod = 3;
  const std::vector<double> yz{0, c - tip / 2, c - w / 2, c + w / 2, c + tip / 2, 20};
  core::Mesh m =
      polycube({std::vector<double>{0, 20, 20 + rod, 20 + rod + tip}, yz, yz}, [](int i, int j, int k) {
        if (i == 0) return true;
        if (i == 1) return j == 2 && k == 2;
        return j >= 1 && j <= 3 && k >= 1 && k <= 3;
      });
  auto single = core::validate(m);
  REQUIRE(single);
  REQUIRE(single->verdict == core::Verdict::Ready);
  REQUIRE(single->shells.size() == 1);
  core::append(m, test::cube(12, {-10, 4, 4}));
  core::RepairParams p;
  p.voxel_size_rel = 0.005;
  const double union_volume = 8000 + 1728 - 2 * 12 * 12;
  SECTION("kept without the threshold: the debris the planner wrapped in silicone") {
    p.min_shell_volume_mm3 = 0;
    auto r = core::repair(m, p);
    REQUIRE(r);
    REQUIRE(r->voxel_remeshed);
    REQUIRE(r->after.shells.size() == 2);
    const auto& a = r->after.shells[0];
    const auto& b = r->after.shells[1];
    CHECK(std::min(std::abs(a.volume_mm3), std::abs(b.volume_mm3)) < 1);
    CHECK(core::tiny_shells(r->after, 1).size() == 1);
  }
  SECTION("dropped by default") {
    auto r = core::repair(m, p);
    REQUIRE(r);
    REQUIRE(r->voxel_remeshed);
    CHECK(r->after.verdict == core::Verdict::Ready);
    CHECK(r->after.shells.size() == 1);
    CHECK(r->after.volume_mm3 == Approx(union_volume).epsilon(0.01));
    CHECK_THAT(all_actions(*r), Catch::Contains("dropped 1 closed shell under 1 mm³"));
    CHECK(core::tiny_shells(r->after, 1).empty());
  }
}

TEST_CASE("dragon.stl: 20 self-intersecting pairs mended locally, the scan's triangles and detail kept",
          "[repair][slow]") {
  auto read = core::read_mesh(test::model("real/stl/dragon.stl"));
  REQUIRE(read);
  const double input_volume = core::signed_volume(read->mesh);
  const auto r = repaired("real/stl/dragon.stl");
  CHECK(r.before.self_intersecting_pairs == 20);
  CHECK_FALSE(r.voxel_remeshed);
  CHECK(r.local_faces_cut > 0);
  CHECK(r.after.triangles >= r.before.triangles * 995 / 1000);
  CHECK(r.after.volume_mm3 == Approx(input_volume).epsilon(0.001));
  // Flat patches over a few faces each: well under the 0.26 mm voxels' softening everywhere else.
  CHECK(r.hausdorff_max_mm < 1.3);
  CHECK(r.hausdorff_rms_mm < 0.03);
}

TEST_CASE("dragon_vrip_res3.stl: non-manifold scan rebuilt, volume within 1% of the voxel estimate",
          "[repair][slow]") {
  const auto r = repaired("real/stl/dragon_vrip_res3.stl");
  CHECK(r.before.nonmanifold_edges == 2094);
  REQUIRE(r.voxel_remeshed);
  CHECK(r.after.volume_mm3 == Approx(r.voxel_volume_mm3).epsilon(0.01));
  // Splitting its non-manifold vertices makes more touching pairs; repair quotes inspect's count.
  CHECK(r.before.self_intersecting_pairs == 115);
  CHECK_THAT(all_actions(r), Catch::Contains("because 115 self-intersecting face pairs"));
  CHECK(r.hausdorff_max_mm > 0);
}

namespace {

// A fine sphere (r = 25 mm, 128 × 64, 1.2 mm edges) with one equator vertex moved three faces
// along, 0.02 mm above the surface there: its fan now cuts through the faces it lies over, a few
// self-intersecting pairs on an otherwise valid, detailed surface that is still within 0.1 mm of
// the sphere almost everywhere.
core::Mesh folded_sphere() {
  core::Mesh m = test::uv_sphere(25, 128, 64);
  const std::uint32_t v = 1 + 31 * 128;                     // ring 32 (the equator), segment 0
  const auto& t = m.triangles[128 * (1 + 2 * 30) + 2 * 3];  // band 31, segment 3
  const core::Vec3 c = (m.vertices[t[0]] + m.vertices[t[1]] + m.vertices[t[2]]) * (1.0 / 3);
  m.vertices[v] = c + core::normalized(c) * 0.02;
  return m;
}

// Records what repair reports, in order.
struct Recorder final : core::Progress {
  std::vector<std::pair<std::string, double>> updates;
  void update(std::string_view stage, double fraction) override {
    updates.emplace_back(std::string(stage), fraction);
  }
};

// Each stage is one unbroken run of updates whose fraction never decreases.
void check_stages(const Recorder& rec) {
  std::vector<std::string> order;
  double last = 0;
  for (const auto& [stage, fraction] : rec.updates) {
    if (order.empty() || order.back() != stage) {
      INFO(stage);
      CHECK(std::find(order.begin(), order.end(), stage) == order.end());
      order.push_back(stage);
      last = 0;
    }
    INFO(stage << " at " << fraction << " after " << last);
    CHECK(fraction >= last);
    CHECK(fraction <= 1);
    last = fraction;
  }
  REQUIRE(order.size() >= 3);
  CHECK(order.front() == "checking the input");
  CHECK(order.back() == "measuring the change");
  CHECK(rec.updates.back().second == 1);
}

}  // namespace

TEST_CASE("a few self-intersecting pairs are mended locally: the triangles and the detail stay",
          "[repair][local]") {
  const core::Mesh input = folded_sphere();
  auto before = core::validate(input);
  REQUIRE(before);
  REQUIRE(before->self_intersecting_pairs > 0);
  REQUIRE(before->self_intersecting_pairs < 20);
  REQUIRE(before->closed);
  Recorder rec;
  auto r = core::repair(input, {}, &rec);
  REQUIRE(r);
  INFO(all_actions(*r));
  CHECK(r->after.verdict == core::Verdict::Ready);
  CHECK(r->after.closed);
  CHECK(r->after.manifold);
  CHECK(r->after.self_intersecting_pairs == 0);
  CHECK_FALSE(r->voxel_remeshed);
  CHECK(r->local_faces_cut > 0);
  CHECK(r->local_faces_cut < 100);
  CHECK(r->after.triangles >= r->before.triangles * 99 / 100);
  CHECK(r->after.triangles <= r->before.triangles * 101 / 100);
  CHECK_THAT(all_actions(*r),
             Catch::Contains("removed the " + std::to_string(before->self_intersecting_pairs) +
                             " self-intersecting face pair"));
  // Only the patch moved, by a fraction of an edge (the diagonal is 87 mm).
  CHECK(r->hausdorff_max_mm > 0);
  CHECK(r->hausdorff_max_mm < 0.3);
  CHECK(r->hausdorff_rms_mm < 0.01);
  // Against the sphere before the fold: the refilled patch is a flat, refined one across 4 mm.
  auto to_sphere = core::hausdorff_distance(r->mesh, test::uv_sphere(25, 128, 64));
  REQUIRE(to_sphere);
  CHECK(to_sphere->max_mm < 0.3);
  CHECK(r->after.volume_mm3 == Approx(r->before.volume_mm3).epsilon(0.002));
  check_stages(rec);
}

TEST_CASE("the voxel rebuild reports its distance to the input and its stages", "[repair][local]") {
  auto read = core::read_mesh(test::model("bad/self_intersecting_shells.stl"));
  REQUIRE(read);
  Recorder rec;
  auto r = core::repair(read->mesh, {}, &rec);
  REQUIRE(r);
  REQUIRE(r->voxel_remeshed);  // cutting a band around where the spheres overlap would split each
  CHECK(r->local_faces_cut == 0);
  // The union loses the two caps inside the other sphere: they lie up to 20 mm from the output.
  CHECK(r->hausdorff_max_mm > 10);
  CHECK(r->hausdorff_max_mm < 25);
  CHECK(r->hausdorff_rms_mm > 0);
  check_stages(rec);
  std::vector<std::string> stages;
  for (const auto& u : rec.updates)
    if (stages.empty() || stages.back() != u.first) stages.push_back(u.first);
  CHECK(std::find(stages.begin(), stages.end(), "voxel rebuild") != stages.end());
}

TEST_CASE("hausdorff_distance: a sphere against itself moved by 1 mm", "[repair][distance]") {
  const core::Mesh a = test::uv_sphere(25, 64, 32);
  core::Mesh b = a;
  for (auto& v : b.vertices) v.z += 1;
  auto same = core::hausdorff_distance(a, a);
  REQUIRE(same);
  CHECK(same->max_mm < 1e-9);
  auto moved = core::hausdorff_distance(a, b);
  REQUIRE(moved);
  CHECK(moved->max_mm <= 1 + 1e-9);
  CHECK(moved->max_mm > 0.9);  // at the poles the shift is along the normal
  CHECK(moved->rms_mm < moved->max_mm);
  CHECK(moved->rms_mm > 0.3);
  CHECK_FALSE(core::hausdorff_distance(a, core::Mesh{}));
}

TEST_CASE("repair refuses an unfillable hole in the words of inspect", "[repair][holes]") {
  // A sphere whose top half and more is gone: one 128-edge opening over half of what is left.
  core::Mesh m = test::uv_sphere(25, 128, 64);
  m.triangles.erase(m.triangles.begin(), m.triangles.begin() + 128 * (1 + 2 * 34));
  core::compact_vertices(m);
  auto inspected = core::validate(m);
  REQUIRE(inspected);
  REQUIRE(inspected->verdict == core::Verdict::Rejected);
  auto r = core::repair(m);
  REQUIRE_FALSE(r);
  CHECK(r.error().code == core::ErrorCode::Unrepairable);
  CHECK(r.error().message == inspected->reason);
  CHECK_THAT(r.error().message,
             Catch::Contains("1 hole; it has 128 edges (limit 200) and would need a patch covering " +
                             fmt::format("{:.1f}%", 100 * inspected->holes.at(0).patch_area_rel)));
}

namespace {

// Moves up to `count` vertices of `m`, spread over it, each onto the centroid of a face two rings
// away (0.02 mm above it), no two folds sharing a vertex: each fold cuts through the faces it lies
// over, as folded_sphere does. Returns how many were moved.
int fold_vertices(core::Mesh& m, int count) {
  std::vector<std::vector<std::uint32_t>> vertex_faces(m.vertices.size());
  for (std::uint32_t f = 0; f < m.triangles.size(); ++f)
    for (auto v : m.triangles[f]) vertex_faces[v].push_back(f);
  std::vector<bool> touched(m.vertices.size());
  int done = 0;
  const auto step = static_cast<std::uint32_t>(m.vertices.size() / static_cast<std::size_t>(count));
  for (std::uint32_t v = 0; v < m.vertices.size() && done < count; v += step) {
    std::vector<std::uint32_t> ring;
    for (auto f : vertex_faces[v])
      for (auto w : m.triangles[f]) ring.push_back(w);
    auto in_ring = [&](std::uint32_t x) { return std::find(ring.begin(), ring.end(), x) != ring.end(); };
    if (std::any_of(ring.begin(), ring.end(), [&](std::uint32_t w) { return touched[w]; })) continue;
    std::optional<std::uint32_t> target;
    for (auto w : ring)
      for (auto f : vertex_faces[w])
        for (auto x : m.triangles[f])
          for (auto g : vertex_faces[x])
            if (!target && std::none_of(m.triangles[g].begin(), m.triangles[g].end(), in_ring)) target = g;
    if (!target) continue;
    const auto& t = m.triangles[*target];
    const core::Vec3 c = (m.vertices[t[0]] + m.vertices[t[1]] + m.vertices[t[2]]) * (1.0 / 3);
    m.vertices[v] = c + core::normalized(core::triangle_normal(m, t)) * 0.02;
    for (auto w : ring) touched[w] = true;
    for (auto x : t) touched[x] = true;
    ++done;
  }
  return done;
}

}  // namespace

TEST_CASE("a scan with folded vertices: a few are mended locally, many by an adaptive voxel surface",
          "[repair][slow]") {
  auto read = core::read_mesh(test::model("real/stl/armadillo.stl"));
  REQUIRE(read);
  core::weld_exact(read->mesh);
  SECTION("4 folds: the 29,170 triangles stay, within a millimetre") {
    core::Mesh m = read->mesh;
    REQUIRE(fold_vertices(m, 4) == 4);
    auto r = core::repair(m);
    REQUIRE(r);
    INFO(all_actions(*r));
    REQUIRE(r->before.self_intersecting_pairs > 0);
    CHECK(r->after.verdict == core::Verdict::Ready);
    CHECK_FALSE(r->voxel_remeshed);
    CHECK(r->after.triangles >= r->before.triangles * 995 / 1000);
    CHECK(r->hausdorff_max_mm < 1);
    CHECK(r->hausdorff_rms_mm < 0.02);
  }
  SECTION("over 200 folds: too far for flat patches, rebuilt without growing past the adaptive surface") {
    core::Mesh m = read->mesh;
    REQUIRE(fold_vertices(m, 250) > 200);
    auto r = core::repair(m);
    REQUIRE(r);
    INFO(all_actions(*r));
    CHECK(r->after.verdict == core::Verdict::Ready);
    CHECK(r->voxel_remeshed);
    // The uniform rebuild it fell back to before had 526,268 triangles (18×).
    CHECK(r->after.triangles < 6 * r->before.triangles);
    CHECK(r->hausdorff_max_mm < 1);
  }
}
