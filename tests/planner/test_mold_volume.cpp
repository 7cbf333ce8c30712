// The seeded mold volume: it fills exactly the space between ∂H and M, its tets are well shaped,
// the seeds stay outside M and inside ∂H, and the volume is graded so that any size of object
// meshes at the default settings with about the same number of tets.

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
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

// The model scaled in memory so that its largest bounding-box side is `size_mm` (0: as it is).
core::Mesh scaled_model(const std::string& model, double size_mm) {
  core::Mesh mesh = testing::load_model(model);
  if (size_mm > 0) {
    const auto box = core::bounding_box(mesh);
    const double s = size_mm / std::max({box.size().x, box.size().y, box.size().z});
    for (auto& v : mesh.vertices) v = v * s;
  }
  return mesh;
}

Built build(const std::string& model, const AnalysisSurfaceParams& analysis = coarse(), double size_mm = 0) {
  core::NullProgress none;
  auto surface = analysis_surface(scaled_model(model, size_mm), analysis, none);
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

double volume_sum(const TetVolume& v) {
  double sum = 0;
  for (std::size_t t = 0; t < v.tets.size(); ++t) sum += tet_volume(v, t);
  return sum;
}

// Volume between ∂H (the tet mesh's hull faces) and M.
double enclosed_volume(const TetVolume& v, const core::Mesh& object) {
  core::Mesh hull;
  hull.vertices = v.points;
  hull.triangles = v.hull_faces;
  return core::signed_volume(hull) - core::signed_volume(object);
}

// Least distance from the vertices of M to ∂H as the tet mesh holds it.
double least_hull_distance(const TetVolume& v, const core::Mesh& object) {
  core::Mesh hull;
  hull.vertices = v.points;
  hull.triangles = v.hull_faces;
  const SurfaceIndex index(hull);
  double nearest = 1e300;
  for (const auto& p : object.vertices) nearest = std::min(nearest, core::norm(index.closest(p).point - p));
  return nearest;
}

double smallest_dihedral_deg(const TetVolume& v, std::size_t t) {
  const auto& p = v.points;
  const auto& tet = v.tets[t];
  constexpr int kEdges[6][4] = {{0, 1, 2, 3}, {0, 2, 1, 3}, {0, 3, 1, 2},
                                {1, 2, 0, 3}, {1, 3, 0, 2}, {2, 3, 0, 1}};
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
    CHECK(volume_sum(vol) == Approx(enclosed_volume(vol, b.object)).epsilon(1e-9));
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

TEST_CASE("volume seeds lie outside M and inside the hull, away from both, and repeat exactly",
          "[planner][volume]") {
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

TEST_CASE("the hull keeps half the margin around M even when its requested edge is long",
          "[planner][volume]") {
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

TEST_CASE("a mold volume too large to mesh is refused before the work, naming what to change",
          "[planner][volume]") {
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

TEST_CASE("the mold volume reports the hull clearance that the hull keeps", "[planner][volume]") {
  const auto b = build("procedural/torus.stl");
  const double margin = MoldVolumeParams{}.mold_margin_mm;
  // The hull polytope lies outside the margin's offset by up to 1/cos(0.13π) (it samples the
  // ball from outside) and its resampled chords cut in by at most half the margin.
  CHECK(b.mold.hull_clearance_mm >= 0.5 * margin);
  CHECK(b.mold.hull_clearance_mm <= margin / std::cos(0.13 * std::numbers::pi));
  CHECK(b.mold.hull_clearance_mm == Approx(least_hull_distance(b.mold.volume, b.object)).epsilon(1e-6));
  CHECK(b.mold.hull_edge_mm >= MoldVolumeParams{}.hull_edge_factor * b.edge_mm * 0.5);
}

TEST_CASE("the lattice is graded away from M: coarse far from it, the finest next to it",
          "[planner][volume]") {
  // A 10 mm torus under a 10 mm margin: the volume is mostly far from M.
  core::NullProgress none;
  auto surface = analysis_surface(scaled_model("procedural/torus.stl", 10), coarse(), none);
  REQUIRE(surface.has_value());
  const core::Mesh& object = surface->mesh;
  const double edge = surface->target_edge_mm;
  const MoldVolumeParams defaults;
  VolumeSeedParams params;
  params.lattice_edge_mm = defaults.lattice_edge_factor * edge;
  params.fine_band_mm = defaults.fine_band_factor * edge;
  params.grading_cubes = defaults.grading_cubes;
  params.hull_level = lattice_level(params, defaults.mold_margin_mm);
  CHECK(params.hull_level >= 3);
  CHECK(lattice_level(params, 0.5 * params.fine_band_mm) == 0);
  CHECK(lattice_level(params, params.fine_band_mm + 2 * params.lattice_edge_mm) == 1);

  const auto offset = offset_hull(object, defaults.mold_margin_mm,
                                  std::ldexp(defaults.hull_edge_factor * edge, params.hull_level));
  const SurfaceIndex object_index(object), hull_index(offset.mesh);
  const auto seeds = volume_seeds(object, object_index, offset.mesh, hull_index, offset.clearance_mm, params);
  // Lattice points beyond the band are sites of the coarser lattice their distance asks for (the
  // hull's own grading may only ask for a finer one near ∂H, where the level is the hull's).
  std::size_t far = 0, far_coarse = 0;
  const double cube = params.lattice_edge_mm;
  const auto box = core::bounding_box(offset.mesh);
  for (std::size_t i = seeds.layer + seeds.hull_layer; i < seeds.points.size(); ++i) {
    const auto& p = seeds.points[i];
    const double d = core::norm(object_index.closest(p).point - p);
    if (d < params.fine_band_mm + 4 * cube) continue;
    ++far;
    // The level of the site from its doubled lattice coordinates.
    const core::Vec3 q = (p - box.min) * (2 / cube);
    std::int64_t c[3];
    for (int a = 0; a < 3; ++a) c[a] = std::llround(q[a]);
    int level = 0;
    while (level < 20) {
      const std::int64_t m = std::int64_t{2} << (level + 1), h = std::int64_t{1} << (level + 1);
      const bool corner = c[0] % m == 0 && c[1] % m == 0 && c[2] % m == 0;
      const bool centre = c[0] % m == h && c[1] % m == h && c[2] % m == h;
      if (!corner && !centre) break;
      ++level;
    }
    far_coarse += level >= std::min(params.hull_level, lattice_level(params, d)) - 1;
  }
  INFO(far << " lattice points beyond the band, " << far_coarse << " of a level their distance allows");
  CHECK(far > 0);
  CHECK(far_coarse == far);
  // And the estimate that guards the work agrees with the count, and is far below the uniform one.
  const double estimate = lattice_point_estimate(object, object_index, offset.mesh, hull_index, params);
  INFO(seeds.lattice << " lattice points, " << estimate << " estimated");
  CHECK(estimate == Approx(static_cast<double>(seeds.lattice)).epsilon(0.1));
  VolumeSeedParams uniform = params;
  uniform.fine_band_mm = std::numeric_limits<double>::infinity();
  uniform.hull_level = 0;
  CHECK(lattice_point_estimate(object, object_index, offset.mesh, hull_index, uniform) > 5 * estimate);
}

TEST_CASE("a trefoil of 10, 100 or 400 mm meshes at the defaults with about the same number of tets",
          "[planner][volume][slow]") {
  // The margin stays 10 mm: a 10 mm knot sits in a mold 3× its size, a 400 mm one in a thin shell.
  const double margin = MoldVolumeParams{}.mold_margin_mm;
  std::size_t tets[3] = {};
  int i = 0;
  for (const double size : {10.0, 100.0, 400.0}) {
    INFO(size << " mm");
    const auto b = build("procedural/trefoil_knot_tube.stl", {}, size);
    const auto& vol = b.mold.volume;
    REQUIRE(check_invariants(vol).empty());
    CHECK(vol.object_faces.size() == b.object.triangles.size());
    CHECK(volume_sum(vol) == Approx(enclosed_volume(vol, b.object)).epsilon(1e-9));
    // The silicone keeps its thickness in mm at every size.
    CHECK(b.mold.hull_clearance_mm >= 0.5 * margin);
    CHECK(b.mold.hull_clearance_mm == Approx(least_hull_distance(vol, b.object)).epsilon(1e-6));
    // At the default edge (0.0065 × the diagonal) the 100 mm knot has about 1.25 million tets.
    CHECK(vol.tets.size() < 2'000'000);
    std::size_t at_object = 0, at_object_slivers = 0;
    for (std::size_t t = 0; t < vol.tets.size(); ++t) {
      int object = 0;
      for (auto p : vol.tets[t]) object += vol.point_kind[p] == static_cast<std::uint8_t>(PointKind::Object);
      if (object > 0) at_object += 1, at_object_slivers += smallest_dihedral_deg(vol, t) < 5;
    }
    CHECK(at_object_slivers < at_object / 200);
    tets[i++] = vol.tets.size();
  }
  INFO("tets at 10, 100, 400 mm: " << tets[0] << ", " << tets[1] << ", " << tets[2]);
  // Uniform at the analysis size, the 10 mm knot's mold would need about 30 times as many as the
  // 100 mm one's (it was refused); graded, it needs about as many.
  CHECK(tets[0] < 1.5 * tets[1]);
  CHECK(tets[2] < 1.5 * tets[1]);
}
