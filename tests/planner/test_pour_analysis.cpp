// Pour analysis (paper §5.2): persistence pairs of f = dot(x, dir) on closed cavities built here
// procedurally (surfaces of revolution and extruded polygons, closed and outward), their
// relevance under the tilt α, and the choice of the silicone and resin pouring directions.

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <map>
#include <numbers>
#include <random>
#include <utility>
#include <vector>

#include <catch2/catch.hpp>

#include <moldcell/core/config.hpp>
#include <moldcell/core/mesh.hpp>
#include <moldcell/core/progress.hpp>
#include <moldcell/planner/pour_analysis.hpp>

using namespace moldcell;
using namespace moldcell::planner;
using core::Vec3;

namespace {

constexpr double kPi = std::numbers::pi;

struct RZ {
  double r, z;
};

// Surface of revolution about Z of a profile whose first and last points lie on the axis (r = 0):
// the profile runs from the top pole along the ceiling, down the outer wall and back along the
// floor. Flipped at the end so the enclosed volume is positive (outward normals).
core::Mesh revolve(const std::vector<RZ>& profile, int sectors) {
  core::Mesh m;
  std::vector<std::vector<std::uint32_t>> rings;
  for (const auto& p : profile) {
    std::vector<std::uint32_t> ring;
    if (p.r == 0) {
      ring.assign(sectors, static_cast<std::uint32_t>(m.vertices.size()));
      m.vertices.push_back({0, 0, p.z});
    } else {
      for (int j = 0; j < sectors; ++j) {
        const double t = 2 * kPi * j / sectors;
        ring.push_back(static_cast<std::uint32_t>(m.vertices.size()));
        m.vertices.push_back({p.r * std::cos(t), p.r * std::sin(t), p.z});
      }
    }
    rings.push_back(std::move(ring));
  }
  for (std::size_t i = 0; i + 1 < rings.size(); ++i) {
    const auto &a = rings[i], &b = rings[i + 1];
    for (int j = 0; j < sectors; ++j) {
      const int k = (j + 1) % sectors;
      if (a[j] != a[k]) m.triangles.push_back({a[j], b[k], a[k]});
      if (b[j] != b[k]) m.triangles.push_back({a[j], b[j], b[k]});
    }
  }
  if (core::signed_volume(m) < 0)
    for (auto& t : m.triangles) std::swap(t[1], t[2]);
  return m;
}

double cross2(const RZ& o, const RZ& a, const RZ& b) {
  return (a.r - o.r) * (b.z - o.z) - (a.z - o.z) * (b.r - o.r);
}

// Ear clipping of a simple polygon given counter-clockwise in (x, z) (stored as RZ{x, z}).
std::vector<std::array<int, 3>> ear_clip(const std::vector<RZ>& poly) {
  std::vector<int> idx(poly.size());
  for (std::size_t i = 0; i < poly.size(); ++i) idx[i] = static_cast<int>(i);
  std::vector<std::array<int, 3>> out;
  while (idx.size() > 3) {
    bool clipped = false;
    for (std::size_t i = 0; i < idx.size() && !clipped; ++i) {
      const int p = idx[(i + idx.size() - 1) % idx.size()], c = idx[i], n = idx[(i + 1) % idx.size()];
      if (cross2(poly[p], poly[c], poly[n]) <= 0) continue;
      bool empty = true;
      for (const int q : idx) {
        if (q == p || q == c || q == n) continue;
        if (cross2(poly[p], poly[c], poly[q]) >= 0 && cross2(poly[c], poly[n], poly[q]) >= 0 &&
            cross2(poly[n], poly[p], poly[q]) >= 0)
          empty = false;
      }
      if (!empty) continue;
      out.push_back({p, c, n});
      idx.erase(idx.begin() + static_cast<long>(i));
      clipped = true;
    }
    REQUIRE(clipped);
  }
  out.push_back({idx[0], idx[1], idx[2]});
  return out;
}

// Prism: a polygon in the (x, z) plane, counter-clockwise, extruded over y ∈ [0, width].
core::Mesh extrude(const std::vector<RZ>& poly, double width) {
  core::Mesh m;
  const auto n = static_cast<std::uint32_t>(poly.size());
  for (const auto& p : poly) m.vertices.push_back({p.r, 0, p.z});
  for (const auto& p : poly) m.vertices.push_back({p.r, width, p.z});
  for (std::uint32_t i = 0; i < n; ++i) {
    const std::uint32_t j = (i + 1) % n;
    m.triangles.push_back({i, j + n, j});
    m.triangles.push_back({i, i + n, j + n});
  }
  for (const auto& t : ear_clip(poly)) {
    const auto a = static_cast<std::uint32_t>(t[0]), b = static_cast<std::uint32_t>(t[1]),
               c = static_cast<std::uint32_t>(t[2]);
    m.triangles.push_back({a, b, c});
    m.triangles.push_back({a + n, c + n, b + n});
  }
  REQUIRE(core::signed_volume(m) > 0);
  return m;
}

// Every edge used exactly twice, in opposite directions, and positive volume.
bool closed_outward(const core::Mesh& m) {
  std::map<std::pair<std::uint32_t, std::uint32_t>, int> half;
  for (const auto& t : m.triangles)
    for (int k = 0; k < 3; ++k) ++half[{t[k], t[(k + 1) % 3]}];
  for (const auto& [e, count] : half) {
    if (count != 1) return false;
    const auto it = half.find({e.second, e.first});
    if (it == half.end() || it->second != 1) return false;
  }
  return core::signed_volume(m) > 0;
}

core::Mesh sphere(double radius, int rings, int sectors) {
  std::vector<RZ> profile;
  for (int i = 0; i <= rings; ++i) {
    const double t = kPi * i / rings;
    profile.push_back({i == 0 || i == rings ? 0.0 : radius * std::sin(t), radius * std::cos(t)});
  }
  return revolve(profile, sectors);
}

// Cylindrical cavity: level ceiling at z = 10 with a hemispherical dome of radius 6 in the middle
// (a pocket going up to z = 16), level out to r = 12, then rising at 45° to the rim (z = 28 at
// r = 30, the global top), floor at z = 0 with an optional cone of height 8 in the middle.
constexpr double kCeiling = 10, kDomeRadius = 6;
core::Mesh dome_cavity(bool floor_bump) {
  std::vector<RZ> p;
  const int bands = 24;
  for (int i = bands; i >= 0; --i) {
    const double phi = 0.5 * kPi * i / bands;
    p.push_back({i == bands ? 0.0 : kDomeRadius * std::cos(phi), kCeiling + kDomeRadius * std::sin(phi)});
  }
  for (double r = 7.5; r <= 30.0 + 1e-9; r += 1.5) p.push_back({r, kCeiling + std::max(0.0, r - 12.0)});
  for (double r = 30; r > 0; r -= 2.5) {
    const double bump = floor_bump ? 8.0 * std::max(0.0, 1.0 - r / 5.0) : 0.0;
    p.push_back({r, bump});
  }
  p.push_back({0, floor_bump ? 8.0 : 0.0});
  return revolve(p, 96);
}

Vec3 rotate(const Vec3& v, const Vec3& axis, double deg) {
  const Vec3 k = core::normalized(axis);
  const double a = deg * kPi / 180, c = std::cos(a), s = std::sin(a);
  return v * c + core::cross(k, v) * s + k * (core::dot(k, v) * (1 - c));
}

core::Mesh rotated(core::Mesh m, const Vec3& axis, double deg) {
  for (auto& p : m.vertices) p = rotate(p, axis, deg);
  return m;
}

double area_where(const core::Mesh& m, auto&& keep) {
  double a = 0;
  for (const auto& t : m.triangles)
    if (keep(m.vertices[t[0]]) && keep(m.vertices[t[1]]) && keep(m.vertices[t[2]]))
      a += 0.5 * core::norm(core::triangle_normal(m, t));
  return a;
}

double angle_deg(const Vec3& a, const Vec3& b) {
  return std::acos(std::clamp(core::dot(core::normalized(a), core::normalized(b)), -1.0, 1.0)) * 180 / kPi;
}

// Invariants every score keeps.
void check_score(const PourScore& s, const core::Mesh& m, const PourParams& params) {
  double sum = 0, area = 0;
  for (std::size_t i = 0; i < s.trapped.size(); ++i) {
    const auto& t = s.trapped[i];
    if (i > 0) CHECK(t.relevance_mm2 <= s.trapped[i - 1].relevance_mm2);
    CHECK(t.relevance_mm2 >= params.relevance_threshold_mm2);
    CHECK(t.relevance_mm2 <= t.area_mm2 * (1 + 1e-12));
    CHECK(t.drained_area_mm2 <= t.ceiling_area_mm2 * (1 + 1e-12));
    CHECK(t.ceiling_area_mm2 <= t.area_mm2 * (1 + 1e-12));
    CHECK(t.height_mm > 0);
    CHECK(t.height_mm == Approx(core::dot(t.maximum - t.saddle, s.direction)));
    CHECK(core::dot(s.top - t.maximum, s.direction) >= 0);
    sum += t.relevance_mm2;
    area += t.area_mm2;
  }
  CHECK(s.score_mm2 == Approx(sum).margin(1e-9));
  CHECK(s.trapped.size() <= s.pairs_total);
  // A face counts in one pair at most.
  CHECK(area <= core::surface_area(m) * (1 + 1e-9));
  CHECK(core::norm(s.tilt_axis) == Approx(1.0));
  CHECK(std::abs(core::dot(s.tilt_axis, s.direction)) < 1e-9);
}

const Vec3 kUp{0, 0, 1}, kDown{0, 0, -1};

// ∩-shaped box: a 30 × 10 × 10 bridge on two 10 × 10 × 10 legs (a gap of 10 between them).
core::Mesh box_arch() {
  return extrude({{0, 0}, {10, 0}, {10, 10}, {20, 10}, {20, 0}, {30, 0}, {30, 20}, {0, 20}}, 10);
}

// Cavity like dome_cavity() with, instead of the dome, a spherical cap of radius 50 whose rim
// meets the ceiling at `rim_slope_deg`.
core::Mesh cap_cavity(double rim_slope_deg) {
  const double rs = 50, phi0 = rim_slope_deg * kPi / 180, rim = rs * std::sin(phi0);
  std::vector<RZ> p;
  const int bands = 12;
  for (int i = 0; i <= bands; ++i) {
    const double phi = phi0 * i / bands;
    p.push_back({i == 0 ? 0.0 : rs * std::sin(phi), kCeiling + rs * (std::cos(phi) - std::cos(phi0))});
  }
  for (double r = rim + 1.5; r <= 30.0 + 1e-9; r += 1.5) p.push_back({r, kCeiling + std::max(0.0, r - 12.0)});
  p.push_back({30, kCeiling + 18});
  p.push_back({30, 0});
  p.push_back({0, 0});
  return revolve(p, 96);
}

// The same surface with the vertices renumbered, each triangle's vertices rotated and the
// triangles reordered (orientation kept): only the tie order of level plateaus changes.
core::Mesh shuffled(const core::Mesh& m, unsigned seed) {
  std::mt19937 rng(seed);
  std::vector<std::uint32_t> perm(m.vertices.size());
  for (std::uint32_t i = 0; i < perm.size(); ++i) perm[i] = i;
  std::shuffle(perm.begin(), perm.end(), rng);
  core::Mesh out;
  out.vertices.resize(m.vertices.size());
  for (std::size_t i = 0; i < perm.size(); ++i) out.vertices[perm[i]] = m.vertices[i];
  for (const auto& t : m.triangles) {
    const int k = static_cast<int>(rng() % 3);
    out.triangles.push_back({perm[t[k]], perm[t[(k + 1) % 3]], perm[t[(k + 2) % 3]]});
  }
  std::shuffle(out.triangles.begin(), out.triangles.end(), rng);
  return out;
}

core::Mesh tilted_roof(double beta_deg) {
  const double h = 10 + 20 * std::tan(beta_deg * kPi / 180);
  return extrude({{0, 0}, {60, 0}, {60, 10}, {50, 10}, {50, h}, {30, 10}, {10, 10}, {10, 40}, {0, 40}}, 10);
}

// The same pocket with the chimney at the other end (x ∈ [60, 70]): the roof drains towards
// x = 30, onto a level ceiling that ends in the wall x = 0, away from the saddle at x = 50–60.
core::Mesh tilted_roof_dead_end(double beta_deg) {
  const double h = 10 + 20 * std::tan(beta_deg * kPi / 180);
  return extrude({{0, 0}, {70, 0}, {70, 40}, {60, 40}, {60, 10}, {50, 10}, {50, h}, {30, 10}, {0, 10}}, 10);
}

core::Mesh nested_pockets() {
  return extrude({{0, 0},
                  {60, 0},
                  {60, 10},
                  {50, 10},
                  {50, 20},
                  {48, 20},
                  {48, 26},
                  {44, 26},
                  {44, 20},
                  {36, 20},
                  {36, 30},
                  {32, 30},
                  {32, 20},
                  {30, 20},
                  {30, 10},
                  {10, 10},
                  {10, 40},
                  {0, 40}},
                 10);
}

}  // namespace

TEST_CASE("pour fixtures are closed and outward", "[planner][pour]") {
  CHECK(closed_outward(sphere(10, 24, 32)));
  CHECK(closed_outward(dome_cavity(false)));
  CHECK(closed_outward(dome_cavity(true)));
  CHECK(closed_outward(box_arch()));
}

TEST_CASE("a sphere traps no air from any direction", "[planner][pour]") {
  const core::Mesh s = sphere(20, 32, 48);
  const PourSurface surface(s);
  const PourParams params;
  const auto up = surface.score(kUp, params);
  CHECK(up.trapped.empty());
  CHECK(up.pairs_total == 0);
  CHECK(up.score_mm2 == 0);
  CHECK(up.top.z == Approx(20));
  CHECK(std::hypot(up.top.x, up.top.y) < 1e-9);
  check_score(up, s, params);
  for (const auto& d : sphere_directions(40)) {
    const auto r = surface.score(d, params);
    CHECK(r.pairs_total == 0);
    CHECK(r.score_mm2 == 0);
    // The top is the vertex furthest along d.
    CHECK(core::dot(r.top, d) >= 20 * std::cos(kPi / 32) - 1e-9);
  }
}

TEST_CASE("a dome in the ceiling is one relevant pair of its own area", "[planner][pour]") {
  const core::Mesh cavity = dome_cavity(false);
  // The dome of the mesh: the faces inside r ≤ R above the ceiling.
  const double dome_area = area_where(cavity, [](const Vec3& p) {
    return std::hypot(p.x, p.y) <= kDomeRadius + 1e-9 && p.z >= kCeiling - 1e-12;
  });
  // The faceted dome is within 1% of the hemisphere 2πR².
  CHECK(dome_area == Approx(2 * kPi * kDomeRadius * kDomeRadius).epsilon(0.01));
  for (const double tilt : {0.0, 10.0, 30.0, 45.0}) {
    PourParams params;
    params.tilt_deg = tilt;
    const auto s = pour_score(cavity, kUp, params);
    INFO("tilt " << tilt);
    REQUIRE(s.trapped.size() == 1);
    const auto& t = s.trapped[0];
    // Its maximum is the dome's pole (vertex 0), its saddle on the ceiling level.
    CHECK(t.max_vertex == 0);
    CHECK(t.maximum.z == Approx(kCeiling + kDomeRadius));
    CHECK(t.saddle.z == Approx(kCeiling));
    CHECK(t.height_mm == Approx(kDomeRadius));
    // Nothing of the dome drains (its flanks near the ceiling are steeper than 45°): relevance = its area
    // (within the clipping tolerance of 1e-9 × diagonal).
    CHECK(t.relevance_mm2 == Approx(dome_area).epsilon(1e-6));
    CHECK(s.score_mm2 == Approx(dome_area).epsilon(1e-6));
    // The sprue is on the rim (z = 28).
    CHECK(s.top.z == Approx(28));
    check_score(s, cavity, params);
    // The tilt leans the direction from the dome's pole towards its saddle.
    const Vec3 tilted = rotate(kUp, s.tilt_axis, 10);
    CHECK(core::dot(t.saddle - t.maximum, tilted) > core::dot(t.saddle - t.maximum, kUp));
  }
}

TEST_CASE("floor peaks are never trapped air", "[planner][pour]") {
  const core::Mesh cavity = dome_cavity(true);
  const PourParams params;
  const auto s = pour_score(cavity, kUp, params);
  // The cone on the floor is a maximum of z that the liquid covers: not a pair, not scored.
  REQUIRE(s.trapped.size() == 1);
  CHECK(s.pairs_total == 1);
  CHECK(s.trapped[0].max_vertex == 0);
  check_score(s, cavity, params);
  // Upside down the ceiling and the dome are floors and the floor is level: nothing trapped.
  const auto down = pour_score(cavity, kDown, params);
  CHECK(down.pairs_total == 0);
  CHECK(down.score_mm2 == 0);
}

TEST_CASE("a tilted roof pocket drains when the tilt exceeds its slope", "[planner][pour]") {
  // Cavity 60 × 10 × 10 with a chimney to z = 40 at x ∈ [0, 10] (the top) and, at x ∈ [30, 50],
  // a pocket whose roof rises at β from (30, 10) to the vertical wall x = 50.
  for (const double beta : {15.0, 30.0}) {
    const double h = 10 + 20 * std::tan(beta * kPi / 180);
    const core::Mesh cavity = tilted_roof(beta);
    REQUIRE(closed_outward(cavity));
    // Roof, wall and the two triangular caps of the pocket.
    const double pocket = 10 * 20 / std::cos(beta * kPi / 180) + 10 * (h - 10) + 20 * (h - 10);
    for (const double tilt : {0.0, beta - 5, beta - 1, beta + 1, beta + 5}) {
      PourParams params;
      params.tilt_deg = tilt;
      const auto s = pour_score(cavity, kUp, params);
      INFO("beta " << beta << " tilt " << tilt);
      CHECK(s.pairs_total == 1);
      check_score(s, cavity, params);
      CHECK(s.top.z == Approx(40));
      if (tilt < beta) {
        REQUIRE(s.trapped.size() == 1);
        const auto& t = s.trapped[0];
        CHECK(t.maximum.x == Approx(50));
        CHECK(t.maximum.z == Approx(h));
        CHECK(t.saddle.z == Approx(10));
        CHECK(t.area_mm2 == Approx(pocket).epsilon(1e-6));
        CHECK(t.relevance_mm2 == Approx(pocket).epsilon(1e-6));
        CHECK(t.drained_area_mm2 == Approx(0).margin(1e-6));
        // The tilt axis leans +Z towards the saddle (at lower x).
        const Vec3 tilted = rotate(kUp, s.tilt_axis, tilt);
        CHECK(core::dot(t.saddle - t.maximum, tilted) >= core::dot(t.saddle - t.maximum, kUp));
      } else {
        // The whole roof is in T: the bubble runs down the roof to the ceiling and the chimney.
        CHECK(s.trapped.empty());
        CHECK(s.score_mm2 == 0);
      }
    }
  }
}

TEST_CASE("a tilted roof draining onto a dead-end ceiling keeps its air", "[planner][pour]") {
  const double beta = 15, h = 10 + 20 * std::tan(beta * kPi / 180);
  const core::Mesh cavity = tilted_roof_dead_end(beta);
  REQUIRE(closed_outward(cavity));
  const double pocket = 10 * 20 / std::cos(beta * kPi / 180) + 10 * (h - 10) + 20 * (h - 10);
  PourParams params;
  params.tilt_deg = 25;
  // Tilted so that x = 30 rises the bubble runs into the corner at x = 0; the other way it stays
  // against the wall x = 50. T grows from the saddle (next to the chimney) and cannot climb the
  // wall, so the roof does not drain.
  const auto s = pour_score(cavity, kUp, params);
  REQUIRE(s.trapped.size() == 1);
  CHECK(s.trapped[0].saddle.z == Approx(10));
  CHECK(s.trapped[0].saddle.x >= 50);
  CHECK(s.trapped[0].relevance_mm2 == Approx(pocket).epsilon(1e-6));
  check_score(s, cavity, params);
}

TEST_CASE("a box arch traps air upside down but not upright", "[planner][pour]") {
  const core::Mesh arch = box_arch();
  const PourParams params;
  const auto up = pour_score(arch, kUp, params);
  CHECK(up.pairs_total == 0);
  CHECK(up.score_mm2 == 0);
  CHECK(up.top.z == Approx(20));
  check_score(up, arch, params);
  // Upside down the legs are two chimneys: one holds the sprue, the other one is full of air
  // down to the bridge (its end 100 mm² and its four walls 400 mm²).
  const auto down = pour_score(arch, kDown, params);
  REQUIRE(down.trapped.size() == 1);
  const auto& t = down.trapped[0];
  CHECK(t.maximum.z == Approx(0));
  CHECK(t.saddle.z == Approx(10));
  CHECK(t.height_mm == Approx(10));
  CHECK(t.relevance_mm2 == Approx(500).epsilon(1e-6));
  CHECK(t.ceiling_area_mm2 == Approx(100).epsilon(1e-6));
  CHECK(down.top.z == Approx(0));
  // The trapped leg is not the one holding the sprue.
  CHECK(std::abs(t.maximum.x - down.top.x) >= 10);
  check_score(down, arch, params);
  // Tilts up to 45° do not empty a leg with vertical walls.
  PourParams steep;
  steep.tilt_deg = 45;
  CHECK(pour_score(arch, kDown, steep).score_mm2 == Approx(500).epsilon(1e-6));
  // The same along a rotated copy of the mesh and of the direction (plateaus are no longer
  // exactly level in floating point).
  const Vec3 axis = core::normalized(Vec3{0.3, -0.7, 0.2});
  const auto rot = pour_score(rotated(arch, axis, 37), rotate(kDown, axis, 37), params);
  REQUIRE(rot.trapped.size() == 1);
  CHECK(rot.score_mm2 == Approx(500).epsilon(1e-6));
  // Lying on its side (along ±X or ±Y) nothing is trapped.
  for (const Vec3 d : {Vec3{1, 0, 0}, Vec3{-1, 0, 0}, Vec3{0, 1, 0}, Vec3{0, -1, 0}})
    CHECK(pour_score(arch, d, params).score_mm2 == 0);
}

TEST_CASE("a pocket inside a pocket is counted once", "[planner][pour]") {
  // A 20 × 10 box pocket (z 10–20) at x ∈ [30, 50] carries two chimneys on its roof: to z = 30 at
  // x ∈ [32, 36] and to z = 26 at x ∈ [44, 48]. The lower one dies at z = 20 into the higher
  // one, whose component (the whole pocket) dies at z = 10 into the chimney at x ∈ [0, 10].
  const core::Mesh cavity = nested_pockets();

  REQUIRE(closed_outward(cavity));
  const PourParams params;
  const auto s = pour_score(cavity, kUp, params);
  REQUIRE(s.trapped.size() == 2);
  // Pocket above z = 10: caps 2 × 264, sides 10 × 72; the small chimney above z = 20: top 40,
  // walls 120, caps 48.
  const double pocket = 2 * 264 + 10 * 72, small = 40 + 120 + 48;
  CHECK(s.trapped[0].relevance_mm2 == Approx(pocket - small).epsilon(1e-6));
  CHECK(s.trapped[0].maximum.z == Approx(30));
  CHECK(s.trapped[0].saddle.z == Approx(10));
  CHECK(s.trapped[1].relevance_mm2 == Approx(small).epsilon(1e-6));
  CHECK(s.trapped[1].maximum.z == Approx(26));
  CHECK(s.trapped[1].saddle.z == Approx(20));
  CHECK(s.score_mm2 == Approx(pocket).epsilon(1e-6));
  check_score(s, cavity, params);
}

TEST_CASE("a shallow cap drains when the tilt exceeds its rim slope", "[planner][pour]") {
  const core::Mesh cavity = cap_cavity(8);
  REQUIRE(closed_outward(cavity));
  const double cap =
      area_where(cavity, [](const Vec3& p) { return p.z >= kCeiling - 1e-12 && std::hypot(p.x, p.y) < 7.5; });
  // 2π R² (1 − cos 8°) for R = 50, faceted.
  CHECK(cap == Approx(2 * kPi * 2500 * (1 - std::cos(8 * kPi / 180))).epsilon(0.01));
  PourParams params;
  params.tilt_deg = 5;
  const auto kept = pour_score(cavity, kUp, params);
  REQUIRE(kept.trapped.size() == 1);
  CHECK(kept.trapped[0].max_vertex == 0);
  CHECK(kept.trapped[0].relevance_mm2 == Approx(cap).epsilon(1e-6));
  params.tilt_deg = 10;
  const auto drained = pour_score(cavity, kUp, params);
  CHECK(drained.pairs_total == 1);
  CHECK(drained.trapped.empty());
  CHECK(drained.score_mm2 == 0);
}

TEST_CASE("pour scores do not depend on the vertex and triangle order", "[planner][pour]") {
  struct Case {
    const char* name;
    core::Mesh mesh;
    Vec3 dir;
    double tilt_deg;
  };
  const std::vector<Case> cases{{"dome", dome_cavity(true), kUp, 10},
                                {"roof kept", tilted_roof(15), kUp, 10},
                                {"roof drained", tilted_roof(15), kUp, 20},
                                {"roof dead end", tilted_roof_dead_end(15), kUp, 20},
                                {"arch", box_arch(), kDown, 10},
                                {"nested", nested_pockets(), kUp, 10}};
  for (const auto& c : cases) {
    PourParams params;
    params.tilt_deg = c.tilt_deg;
    const auto ref = pour_score(c.mesh, c.dir, params);
    for (unsigned seed = 1; seed <= 8; ++seed) {
      INFO(c.name << " seed " << seed);
      const core::Mesh m = shuffled(c.mesh, seed);
      REQUIRE(closed_outward(m));
      const auto s = pour_score(m, c.dir, params);
      CHECK(s.trapped.size() == ref.trapped.size());
      CHECK(s.pairs_total == ref.pairs_total);
      CHECK(s.score_mm2 == Approx(ref.score_mm2).margin(1e-6));
      for (std::size_t i = 0; i < std::min(s.trapped.size(), ref.trapped.size()); ++i) {
        CHECK(s.trapped[i].relevance_mm2 == Approx(ref.trapped[i].relevance_mm2).margin(1e-6));
        CHECK(core::dot(s.trapped[i].maximum, c.dir) == Approx(core::dot(ref.trapped[i].maximum, c.dir)));
      }
    }
  }
}

TEST_CASE("pour parameters are described with their bounds", "[planner][pour]") {
  const auto j = core::to_json(PourParams{});
  CHECK(j.size() == 6);
  CHECK(j.at("tilt_deg") == 10.0);
  CHECK(j.at("relevance_threshold_mm2") == 0.5);
  CHECK(j.at("resin_cone_deg") == 10.0);
  CHECK_FALSE(core::read_config<PourParams>(nlohmann::json{{"tilt_deg", 50}}, "test").has_value());
  const auto ok = core::read_config<PourParams>(nlohmann::json{{"alignment_deg", 5}}, "test");
  REQUIRE(ok.has_value());
  CHECK(ok->alignment_deg == 5);
}

TEST_CASE("cone directions stay in the cone", "[planner][pour]") {
  const Vec3 axis = core::normalized(Vec3{1, 2, 3});
  const auto dirs = cone_directions(axis, 10, 24);
  REQUIRE(dirs.size() == 24);
  CHECK(dirs[0] == axis);
  double widest = 0;
  for (const auto& d : dirs) {
    CHECK(core::norm(d) == Approx(1.0));
    widest = std::max(widest, angle_deg(d, axis));
  }
  CHECK(widest <= 5.0 + 1e-9);
  CHECK(widest > 4.0);
  CHECK(cone_directions(axis, 0, 24).size() == 1);
  const auto sph = sphere_directions(64);
  REQUIRE(sph.size() == 64);
  CHECK(sph.front().z > 0.9);
  CHECK(sph.back().z < -0.9);
}

TEST_CASE("pour directions: aligned silicone pair and resin in the bisector cone", "[planner][pour]") {
  // Piece 1 traps air when poured from below, piece 2 (the arch turned over) from above, M
  // from below; a pair of nearly aligned directions traps nothing only near the horizontal.
  const core::Mesh piece1 = box_arch(), piece2 = rotated(box_arch(), {1, 0, 0}, 180);
  const core::Mesh model = rotated(box_arch(), {0, 1, 0}, 30);
  PourParams params;
  params.direction_samples = 48;
  core::NullProgress none;
  const auto r = choose_pour_directions(piece1, piece2, model, params, none);
  REQUIRE(r.has_value());
  const auto dirs = sphere_directions(params.direction_samples);
  CHECK(r->directions_tested == 48);
  // f1, f2 are aligned and no admissible pair scores less (brute force).
  CHECK(r->silicone_angle_deg <= params.alignment_deg + 1e-9);
  CHECK(angle_deg(r->silicone[0].direction, r->silicone[1].direction) == Approx(r->silicone_angle_deg));
  const PourSurface s1(piece1), s2(piece2), sm(model);
  std::vector<double> a(dirs.size()), b(dirs.size());
  for (std::size_t i = 0; i < dirs.size(); ++i) {
    a[i] = s1.score(dirs[i], params).score_mm2;
    b[i] = s2.score(dirs[i], params).score_mm2;
  }
  double best = 1e300;
  for (std::size_t i = 0; i < dirs.size(); ++i)
    for (std::size_t j = 0; j < dirs.size(); ++j)
      if (angle_deg(dirs[i], dirs[j]) <= params.alignment_deg) best = std::min(best, a[i] + b[j]);
  CHECK(r->silicone[0].score_mm2 + r->silicone[1].score_mm2 == Approx(best).margin(1e-9));
  CHECK(r->silicone[0].score_mm2 == Approx(s1.score(r->silicone[0].direction, params).score_mm2));
  // Straight up or down would trap a leg of one piece.
  CHECK(a[0] + b[0] > 100);
  CHECK(a.back() + b.back() > 100);
  // The resin direction is in the 10° cone (5° half-angle) of the bisector and scores lowest there.
  CHECK(angle_deg(r->bisector, r->silicone[0].direction + r->silicone[1].direction) < 1e-6);
  CHECK(r->resin_offset_deg <= 5.0 + 1e-9);
  CHECK(angle_deg(r->resin.direction, r->bisector) == Approx(r->resin_offset_deg).margin(1e-9));
  CHECK(r->resin_directions_tested == 24);
  for (const auto& d : cone_directions(r->bisector, 10, 24))
    CHECK(r->resin.score_mm2 <= sm.score(d, params).score_mm2 + 1e-9);
  // +Z on M is reported as it scores.
  CHECK(r->resin_plus_z.direction == kUp);
  CHECK(r->resin_plus_z.score_mm2 == Approx(sm.score(kUp, params).score_mm2));
  check_score(r->resin, model, params);
  check_score(r->silicone[0], piece1, params);
  check_score(r->silicone[1], piece2, params);
}

TEST_CASE("pour directions from restricted candidates", "[planner][pour]") {
  const core::Mesh arch = box_arch(), ball = sphere(10, 16, 24);
  PourParams params;
  params.alignment_deg = 30;
  core::NullProgress none;
  // Only directions near −Z: piece 1 (the arch) traps its leg whichever is chosen.
  const std::vector<Vec3> candidates{{0, 0, -1}, {0.1, 0, -1}, {0, 0.2, -1}};
  const auto r = choose_pour_directions(arch, ball, ball, params, none, candidates);
  REQUIRE(r.has_value());
  CHECK(r->directions_tested == 3);
  CHECK(r->silicone[0].score_mm2 > 100);
  CHECK(r->silicone[1].score_mm2 == 0);
  bool listed = false;
  for (const auto& c : candidates)
    listed = listed || core::norm(core::normalized(c) - r->silicone[0].direction) < 1e-12;
  CHECK(listed);
  const std::vector<Vec3> zero{{0, 0, 0}};
  CHECK(choose_pour_directions(arch, ball, ball, params, none, zero).error().code ==
        core::ErrorCode::InvalidArgument);
}

TEST_CASE("pour directions reject empty meshes and honour cancellation", "[planner][pour]") {
  const core::Mesh ball = sphere(10, 12, 16), empty;
  core::NullProgress none;
  const auto e = choose_pour_directions(ball, empty, ball, {}, none);
  REQUIRE_FALSE(e.has_value());
  CHECK(e.error().code == core::ErrorCode::InvalidArgument);
  PourParams bad;
  bad.direction_samples = 2;
  CHECK(choose_pour_directions(ball, ball, ball, bad, none).error().code == core::ErrorCode::InvalidArgument);
  core::Mesh broken = ball;
  broken.triangles[0][1] = 100000;
  CHECK(choose_pour_directions(ball, broken, ball, {}, none).error().code == core::ErrorCode::InvalidMesh);
  core::CancelFlag cancel;
  cancel.cancel();
  const auto c = choose_pour_directions(ball, ball, ball, {}, cancel);
  REQUIRE_FALSE(c.has_value());
  CHECK(c.error().code == core::ErrorCode::Cancelled);
}

TEST_CASE("pour analysis of a 50k-vertex bumpy sphere in 64 directions", "[planner][pour][slow]") {
  core::Mesh m = sphere(50, 196, 256);
  for (auto& p : m.vertices) {
    const double th = std::atan2(p.y, p.x), ph = std::acos(std::clamp(p.z / 50, -1.0, 1.0));
    p = p *
        (1 + 0.04 * std::sin(6 * th) * std::sin(5 * ph) + 0.015 * std::sin(17 * th + 1) * std::sin(13 * ph));
  }
  REQUIRE(m.vertices.size() > 49000);
  REQUIRE(closed_outward(m));
  const PourParams params;
  using clock = std::chrono::steady_clock;
  const auto t0 = clock::now();
  const PourSurface surface(m);
  const auto t1 = clock::now();
  std::size_t pairs = 0, relevant = 0;
  for (const auto& d : sphere_directions(64)) {
    const auto s = surface.score(d, params);
    pairs += s.pairs_total;
    relevant += s.trapped.size();
    check_score(s, m, params);
  }
  const auto t2 = clock::now();
  core::NullProgress none;
  const auto r = choose_pour_directions(m, m, m, params, none);
  const auto t3 = clock::now();
  REQUIRE(r.has_value());
  auto secs = [](auto a, auto b) { return std::chrono::duration<double>(b - a).count(); };
  WARN("pour analysis, " << m.vertices.size() << " vertices: setup " << secs(t0, t1) << " s, 64 directions "
                         << secs(t1, t2) << " s serial (" << pairs << " ceiling pairs, " << relevant
                         << " relevant); choose_pour_directions (3 setups, 2 × 64 + 25 directions, TBB) "
                         << secs(t2, t3) << " s");
  // The bumps trap air in many directions.
  CHECK(relevant > 64);
  // The same mesh for both pieces: the best pair is one direction twice.
  CHECK(r->silicone_angle_deg == Approx(0).margin(1e-9));
  CHECK(r->silicone[0].score_mm2 == Approx(r->silicone[1].score_mm2));
}
