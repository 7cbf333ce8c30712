// The seeded mold volume: it fills exactly the space between ∂H and M, its tets are well shaped,
// and the seeds stay outside M and inside ∂H.

#include <algorithm>
#include <cmath>
#include <numbers>

#include <catch2/catch.hpp>

#include <moldcell/core/progress.hpp>
#include <moldcell/planner/analysis_surface.hpp>
#include <moldcell/planner/mold_volume.hpp>

#include "planner_fixtures.hpp"
#include "surface_index.hpp"
#include "volume_seeds.hpp"

using namespace moldcell;
using namespace moldcell::planner;

namespace {

struct Built {
  core::Mesh object;
  double edge_mm = 0;
  MoldVolume mold;
};

// At 2.3 × the default edge length: a tenth of the tets, the same construction.
AnalysisSurfaceParams coarse() {
  AnalysisSurfaceParams p;
  p.target_edge_rel = 0.015;
  return p;
}

Built build(const std::string& model, const AnalysisSurfaceParams& analysis = coarse()) {
  core::NullProgress none;
  auto surface = analysis_surface(testing::load_model(model), analysis, none);
  REQUIRE(surface.has_value());
  Built b{std::move(surface->mesh), surface->target_edge_mm, {}};
  auto mold = build_mold_volume(b.object, b.edge_mm, {}, none);
  REQUIRE(mold.has_value());
  b.mold = std::move(*mold);
  return b;
}

double tet_volume(const TetVolume& v, std::size_t t) {
  const auto& p = v.points;
  const auto& tet = v.tets[t];
  return core::dot(p[tet[1]] - p[tet[0]], core::cross(p[tet[2]] - p[tet[0]], p[tet[3]] - p[tet[0]])) / 6.0;
}

double smallest_dihedral_deg(const TetVolume& v, std::size_t t) {
  const auto& p = v.points;
  const auto& tet = v.tets[t];
  constexpr int kEdges[6][4] = {{0, 1, 2, 3}, {0, 2, 1, 3}, {0, 3, 1, 2}, {1, 2, 0, 3}, {1, 3, 0, 2}, {2, 3, 0, 1}};
  double smallest = 180;
  for (const auto& e : kEdges) {
    const core::Vec3 axis = p[tet[e[1]]] - p[tet[e[0]]];
    const core::Vec3 n1 = core::cross(axis, p[tet[e[2]]] - p[tet[e[0]]]);
    const core::Vec3 n2 = core::cross(axis, p[tet[e[3]]] - p[tet[e[0]]]);
    const double c = core::dot(n1, n2) / (core::norm(n1) * core::norm(n2));
    smallest = std::min(smallest, std::acos(std::clamp(c, -1.0, 1.0)) * 180 / std::numbers::pi);
  }
  return smallest;
}

}  // namespace

TEST_CASE("the seeded mold volume fills the space between the hull and M exactly", "[planner][volume]") {
  for (const std::string model : {"procedural/torus.stl", "procedural/linked_tori_hopf.stl"}) {
    INFO(model);
    const auto b = build(model);
    const auto& vol = b.mold.volume;
    REQUIRE(check_invariants(vol).empty());
    CHECK(vol.object_faces.size() == b.object.triangles.size());
    CHECK(b.mold.lattice_seeds > 0);
    CHECK(b.mold.layer_seeds > 0);
    // A seed left inside M, or a hole in the mesh, would change the volume.
    double sum = 0;
    for (std::size_t t = 0; t < vol.tets.size(); ++t) sum += tet_volume(vol, t);
    core::Mesh hull;
    hull.vertices = vol.points;
    hull.triangles = vol.hull_faces;
    const double expected = core::signed_volume(hull) - core::signed_volume(b.object);
    CHECK(sum == Approx(expected).epsilon(1e-9));
    // Every point is used by a tet.
    std::vector<char> used(vol.points.size(), 0);
    for (const auto& tet : vol.tets)
      for (auto i : tet) used[i] = 1;
    CHECK(std::count(used.begin(), used.end(), 0) == 0);
  }
}

TEST_CASE("the seeded mold volume is well shaped: few slivers at M, BCC tets inside", "[planner][volume]") {
  const auto b = build("procedural/trefoil_knot_tube.stl", {});
  const auto& vol = b.mold.volume;
  std::size_t at_object = 0, at_object_slivers = 0, inside = 0, inside_bcc = 0;
  for (std::size_t t = 0; t < vol.tets.size(); ++t) {
    const double a = smallest_dihedral_deg(vol, t);
    int object = 0, interior = 0;
    for (auto i : vol.tets[t]) {
      object += vol.point_kind[i] == static_cast<std::uint8_t>(PointKind::Object);
      interior += vol.point_kind[i] == static_cast<std::uint8_t>(PointKind::Interior);
    }
    if (object > 0) at_object += 1, at_object_slivers += a < 5;
    if (interior == 4) inside += 1, inside_bcc += std::abs(a - 60) < 0.01;
  }
  INFO(vol.tets.size() << " tets; " << at_object_slivers << " of " << at_object
                       << " touching M have a dihedral angle under 5°; " << inside_bcc << " of " << inside
                       << " inside have the BCC shape");
  CHECK(at_object_slivers < at_object / 200);
  CHECK(inside_bcc > inside / 2);
}

TEST_CASE("volume seeds lie outside M and inside the hull, away from both, and repeat exactly", "[planner][volume]") {
  core::NullProgress none;
  auto surface = analysis_surface(testing::load_model("procedural/bowl_thin_wall.stl"), coarse(), none);
  REQUIRE(surface.has_value());
  const core::Mesh& object = surface->mesh;
  const auto offset = offset_hull(object, 10.0, 3 * surface->target_edge_mm);
  const core::Mesh& hull = offset.mesh;
  const SurfaceIndex object_index(object), hull_index(hull);
  VolumeSeedParams params;
  params.lattice_edge_mm = 1.75 * surface->target_edge_mm;
  const auto seeds = volume_seeds(object, object_index, hull, hull_index, offset.clearance_mm, params);
  REQUIRE(seeds.points.size() == seeds.layer + seeds.hull_layer + seeds.lattice);
  REQUIRE(seeds.lattice > 0);
  double nearest_object = 1e300, nearest_hull = 1e300;
  std::size_t inside_object = 0, outside_hull = 0;
  for (const auto& p : seeds.points) {
    const auto c = object_index.closest(p);
    nearest_object = std::min(nearest_object, core::norm(p - c.point));
    inside_object += core::dot(p - c.point, core::triangle_normal(object, object.triangles[c.face])) < 0;
    const auto h = hull_index.closest(p);
    nearest_hull = std::min(nearest_hull, core::norm(p - h.point));
    outside_hull += core::dot(p - h.point, core::triangle_normal(hull, hull.triangles[h.face])) > 0;
  }
  CHECK(inside_object == 0);
  CHECK(outside_hull == 0);
  // Layer apices sit at 0.8 × the local edge and are kept only where nothing is nearer than 0.7 ×
  // their height; the analysis edges are at least half the target.
  CHECK(nearest_object > 0.2 * surface->target_edge_mm);
  CHECK(nearest_hull > 0.2 * surface->target_edge_mm);
  const auto again = volume_seeds(object, object_index, hull, hull_index, offset.clearance_mm, params);
  CHECK(again.points == seeds.points);
}

TEST_CASE("the hull keeps half the margin around M even when its requested edge is long", "[planner][volume]") {
  // A 1 mm margin with 150 mm hull triangles: the chords of a coarse hull would cut into M.
  core::NullProgress none;
  auto surface = analysis_surface(testing::load_model("procedural/torus.stl"), coarse(), none);
  REQUIRE(surface.has_value());
  const core::Mesh& object = surface->mesh;
  const auto offset = offset_hull(object, 1.0, 150.0);
  const core::Mesh& hull = offset.mesh;
  const SurfaceIndex hull_index(hull);
  double nearest = 1e300;
  std::size_t outside = 0;
  for (const auto& v : object.vertices) {
    const auto c = hull_index.closest(v);
    nearest = std::min(nearest, core::norm(v - c.point));
    outside += core::dot(v - c.point, core::triangle_normal(hull, hull.triangles[c.face])) > 0;
  }
  CHECK(outside == 0);
  CHECK(nearest >= 0.5);
  CHECK(offset.clearance_mm >= 0.5);
  CHECK(offset.clearance_mm == Approx(nearest).epsilon(1e-6));  // taken at a corner of conv(M)
  MoldVolumeParams params;
  params.mold_margin_mm = 1;
  params.hull_edge_factor = 20;
  auto mold = build_mold_volume(object, surface->target_edge_mm, params, none);
  REQUIRE(mold.has_value());
  CHECK(check_invariants(mold->volume).empty());
}

TEST_CASE("a mold volume too large to mesh is refused before the work, naming what to change", "[planner][volume]") {
  core::NullProgress none;
  AnalysisSurfaceParams fine;
  fine.target_edge_rel = 0.001;
  auto surface = analysis_surface(testing::load_model("procedural/torus.stl"), fine, none);
  REQUIRE(surface.has_value());
  auto mold = build_mold_volume(surface->mesh, surface->target_edge_mm, {}, none);
  REQUIRE_FALSE(mold.has_value());
  CHECK(mold.error().code == core::ErrorCode::Unsupported);
  CHECK_THAT(mold.error().message, Catch::Contains("million tets") && Catch::Contains("lattice_edge_factor"));
}
