// Auto-orientation and arrangement on the bed (fabrication/src/placement.hpp), on solids built
// in code: boxes, frustums, a mold shell half with a hemispherical cavity, a T and an L.

#include <catch2/catch.hpp>

#include <cmath>
#include <string>
#include <vector>

#include "placement.hpp"

using namespace moldcell;
using core::Vec3;
using fabrication::place_parts;
using fabrication::PlacementParams;
using fabrication::SlicePart;

namespace {

constexpr double kPi = 3.14159265358979323846;

/// Adds triangle (a, b, c), flipped if needed so that its normal points along `outward`.
void add_tri(core::Mesh& m, std::uint32_t a, std::uint32_t b, std::uint32_t c, const Vec3& outward) {
  const Vec3 n = cross(m.vertices[b] - m.vertices[a], m.vertices[c] - m.vertices[a]);
  if (dot(n, outward) >= 0)
    m.triangles.push_back({a, b, c});
  else
    m.triangles.push_back({a, c, b});
}
void add_quad(core::Mesh& m, std::uint32_t a, std::uint32_t b, std::uint32_t c, std::uint32_t d,
              const Vec3& outward) {
  add_tri(m, a, b, c, outward);
  add_tri(m, a, c, d, outward);
}
std::uint32_t add_vertex(core::Mesh& m, const Vec3& p) {
  m.vertices.push_back(p);
  return static_cast<std::uint32_t>(m.vertices.size() - 1);
}

/// Closed prism over a convex-or-not simple polygon `ring` (counter-clockwise, xy) from z0 to z1;
/// caps triangulated by ear clipping. Vertex k of the ring: bottom 2k, top 2k + 1.
core::Mesh prism(const std::vector<core::Vec2>& ring, double z0, double z1) {
  core::Mesh m;
  const auto n = static_cast<std::uint32_t>(ring.size());
  for (const auto& p : ring) {
    add_vertex(m, {p.x, p.y, z0});
    add_vertex(m, {p.x, p.y, z1});
  }
  for (std::uint32_t k = 0; k < n; ++k) {
    const std::uint32_t j = (k + 1) % n;
    const core::Vec2 e = ring[j] - ring[k];
    add_quad(m, 2 * k, 2 * j, 2 * j + 1, 2 * k + 1, {e.y, -e.x, 0});
  }
  std::vector<std::uint32_t> left(n);
  for (std::uint32_t k = 0; k < n; ++k) left[k] = k;
  while (left.size() > 3) {
    bool clipped = false;
    for (std::size_t i = 0; i < left.size() && !clipped; ++i) {
      const auto a = left[(i + left.size() - 1) % left.size()], b = left[i], c = left[(i + 1) % left.size()];
      if (cross(ring[b] - ring[a], ring[c] - ring[b]) <= 0) continue;  // reflex or flat corner
      bool empty = true;
      for (auto q : left) {
        if (q == a || q == b || q == c) continue;
        const bool inside = cross(ring[b] - ring[a], ring[q] - ring[a]) >= 0 &&
                            cross(ring[c] - ring[b], ring[q] - ring[b]) >= 0 &&
                            cross(ring[a] - ring[c], ring[q] - ring[c]) >= 0;
        empty = empty && !inside;
      }
      if (!empty) continue;
      add_tri(m, 2 * a, 2 * b, 2 * c, {0, 0, -1});
      add_tri(m, 2 * a + 1, 2 * b + 1, 2 * c + 1, {0, 0, 1});
      left.erase(left.begin() + static_cast<std::ptrdiff_t>(i));
      clipped = true;
    }
    REQUIRE(clipped);
  }
  add_tri(m, 2 * left[0], 2 * left[1], 2 * left[2], {0, 0, -1});
  add_tri(m, 2 * left[0] + 1, 2 * left[1] + 1, 2 * left[2] + 1, {0, 0, 1});
  return m;
}

core::Mesh box(double x, double y, double z) {
  return prism({{0, 0}, {x, 0}, {x, y}, {0, y}}, 0, z);
}

/// Frustum of square cross-sections: half-size `bottom` at z = 0, `top` at z = h.
core::Mesh frustum(double bottom, double top, double h) {
  core::Mesh m;
  for (const auto& [half, z] : {std::pair{bottom, 0.0}, std::pair{top, h}})
    for (const auto& [sx, sy] : {std::pair{-1, -1}, {1, -1}, {1, 1}, {-1, 1}})
      add_vertex(m, {sx * half, sy * half, z});
  add_quad(m, 0, 1, 2, 3, {0, 0, -1});
  add_quad(m, 4, 5, 6, 7, {0, 0, 1});
  for (std::uint32_t k = 0; k < 4; ++k) {
    const std::uint32_t j = (k + 1) % 4;
    const Vec3 mid = (m.vertices[k] + m.vertices[j] + m.vertices[4 + k] + m.vertices[4 + j]) * 0.25;
    add_quad(m, k, j, 4 + j, 4 + k, {mid.x, mid.y, 0});
  }
  return m;
}

/// A mold shell half: a `side` × `side` × `height` block standing on its flat base with a
/// hemispherical cavity of `radius` opened upward, `ring` points around the rim (a multiple of
/// 4) and `rings` latitude steps down to the pole.
core::Mesh shell_half(double side, double height, double radius, std::uint32_t ring, std::uint32_t rings) {
  core::Mesh m;
  const double half = side / 2;
  const Vec3 centre{0, 0, height};
  std::vector<std::uint32_t> bottom(ring), top(ring);
  std::vector<std::vector<std::uint32_t>> lat(rings);
  for (std::uint32_t k = 0; k < ring; ++k) {
    // Rays at 45° + k · 360°/ring meet the square's corners exactly (ring is a multiple of 4).
    const double a = kPi / 4 + 2 * kPi * k / ring;
    const double c = std::cos(a), s = std::sin(a);
    const double t = half / std::max(std::abs(c), std::abs(s));
    bottom[k] = add_vertex(m, {t * c, t * s, 0});
    top[k] = add_vertex(m, {t * c, t * s, height});
    for (std::uint32_t j = 0; j < rings; ++j) {
      const double phi = 0.5 * kPi * j / rings;
      lat[j].push_back(add_vertex(
          m, {radius * std::cos(phi) * c, radius * std::cos(phi) * s, height - radius * std::sin(phi)}));
    }
  }
  const auto base_centre = add_vertex(m, {0, 0, 0});
  const auto pole = add_vertex(m, {0, 0, height - radius});
  for (std::uint32_t k = 0; k < ring; ++k) {
    const std::uint32_t j = (k + 1) % ring;
    const Vec3 side_mid = (m.vertices[bottom[k]] + m.vertices[bottom[j]]) * 0.5;
    add_tri(m, base_centre, bottom[k], bottom[j], {0, 0, -1});
    add_quad(m, bottom[k], bottom[j], top[j], top[k], {side_mid.x, side_mid.y, 0});
    add_quad(m, top[k], top[j], lat[0][j], lat[0][k], {0, 0, 1});
    for (std::uint32_t r = 0; r + 1 < rings; ++r)
      add_quad(m, lat[r][k], lat[r][j], lat[r + 1][j], lat[r + 1][k], centre - m.vertices[lat[r][k]]);
    add_tri(m, lat[rings - 1][k], lat[rings - 1][j], pole, centre - m.vertices[pole]);
  }
  return m;
}

core::Mesh uv_sphere(double r, std::uint32_t lon, std::uint32_t lat) {
  core::Mesh m;
  const auto south = add_vertex(m, {0, 0, -r});
  std::vector<std::vector<std::uint32_t>> rows;
  for (std::uint32_t i = 1; i < lat; ++i) {
    const double phi = -kPi / 2 + kPi * i / lat;
    rows.emplace_back();
    for (std::uint32_t k = 0; k < lon; ++k) {
      const double a = 2 * kPi * k / lon;
      rows.back().push_back(add_vertex(
          m, {r * std::cos(phi) * std::cos(a), r * std::cos(phi) * std::sin(a), r * std::sin(phi)}));
    }
  }
  const auto north = add_vertex(m, {0, 0, r});
  for (std::uint32_t k = 0; k < lon; ++k) {
    const std::uint32_t j = (k + 1) % lon;
    add_tri(m, south, rows.front()[k], rows.front()[j], m.vertices[rows.front()[k]]);
    add_tri(m, north, rows.back()[k], rows.back()[j], m.vertices[rows.back()[k]]);
    for (std::size_t i = 0; i + 1 < rows.size(); ++i)
      add_quad(m, rows[i][k], rows[i][j], rows[i + 1][j], rows[i + 1][k], m.vertices[rows[i][k]]);
  }
  return m;
}

using Mat3 = std::array<double, 9>;
Vec3 mul(const Mat3& r, const Vec3& p) {
  return {r[0] * p.x + r[1] * p.y + r[2] * p.z, r[3] * p.x + r[4] * p.y + r[5] * p.z,
          r[6] * p.x + r[7] * p.y + r[8] * p.z};
}
/// Rotation by `deg` about the unit axis (Rodrigues).
Mat3 axis_angle(Vec3 axis, double deg) {
  axis = normalized(axis);
  const double c = std::cos(deg * kPi / 180), s = std::sin(deg * kPi / 180), t = 1 - c;
  const double x = axis.x, y = axis.y, z = axis.z;
  return {t * x * x + c,     t * x * y - s * z, t * x * z + s * y, t * x * y + s * z, t * y * y + c,
          t * y * z - s * x, t * x * z - s * y, t * y * z + s * x, t * z * z + c};
}
core::Mesh transformed(core::Mesh m, const Mat3& r, const Vec3& shift = {}) {
  for (auto& p : m.vertices) p = mul(r, p) + shift;
  return m;
}

double det(const Mat3& r) {
  return r[0] * (r[4] * r[8] - r[5] * r[7]) - r[1] * (r[3] * r[8] - r[5] * r[6]) +
         r[2] * (r[3] * r[7] - r[4] * r[6]);
}

/// The invariants every placement keeps: proper orthonormal rotation, mesh = R(p − c) + t,
/// volume and orientation kept, resting on z = 0, inside the bed less the margin.
void check_invariants(const std::vector<SlicePart>& in, const fabrication::Placement& out,
                      const PlacementParams& p) {
  REQUIRE(out.meshes.size() == in.size());
  REQUIRE(out.parts.size() == in.size());
  for (std::size_t i = 0; i < in.size(); ++i) {
    INFO("part " << in[i].name);
    const auto& r = out.parts[i].rotation;
    CHECK(det(r) == Approx(1).epsilon(1e-12));
    for (int a = 0; a < 3; ++a)
      for (int b = 0; b < 3; ++b) {
        const double d = r[3 * a] * r[3 * b] + r[3 * a + 1] * r[3 * b + 1] + r[3 * a + 2] * r[3 * b + 2];
        CHECK(d == Approx(a == b ? 1.0 : 0.0).margin(1e-12));
      }
    const core::Mesh& m = out.meshes[i];
    REQUIRE(m.vertices.size() == in[i].mesh.vertices.size());
    CHECK(m.triangles == in[i].mesh.triangles);
    const Vec3 c = core::bounding_box(in[i].mesh).center();
    const Vec3 t = m.vertices[0] - mul(r, in[i].mesh.vertices[0] - c);
    double worst = 0;
    for (std::size_t v = 0; v < m.vertices.size(); ++v)
      worst = std::max(worst, norm(m.vertices[v] - (mul(r, in[i].mesh.vertices[v] - c) + t)));
    CHECK(worst < 1e-5);
    const double v0 = core::signed_volume(in[i].mesh);
    CHECK(v0 > 0);
    CHECK(core::signed_volume(m) == Approx(v0).epsilon(1e-9));
    const core::BBox box = core::bounding_box(m);
    CHECK(box.min.z == 0.0);
    CHECK(box.max.z <= p.max_z_mm + 1e-9);
    CHECK(box.min.x >= p.edge_margin_mm - 1e-9);
    CHECK(box.min.y >= p.edge_margin_mm - 1e-9);
    CHECK(box.max.x <= p.bed_x_mm - p.edge_margin_mm + 1e-9);
    CHECK(box.max.y <= p.bed_y_mm - p.edge_margin_mm + 1e-9);
    CHECK(out.parts[i].bbox.min.x == box.min.x);
    CHECK(out.parts[i].bbox.max.z == box.max.z);
    CHECK(out.parts[i].name == in[i].name);
  }
}

bool axis_exact(const Mat3& r) {
  for (double e : r)
    if (e != 0.0 && e != 1.0 && e != -1.0) return false;
  return true;
}

}  // namespace

TEST_CASE("an inverted frustum is flipped onto its large face", "[fabrication][placement]") {
  // Sides lean atan(40 / 20) = 63° from the vertical, facing down: all overhang as given.
  const std::vector<SlicePart> parts{{"cup", frustum(10, 50, 20)}};
  const PlacementParams params;
  const auto placed = place_parts(parts, params);
  REQUIRE(placed);
  check_invariants(parts, *placed, params);
  const auto& p = placed->parts[0];
  CHECK(p.overhang_area_before_mm2 > 4000);
  CHECK(p.overhang_area_mm2 == 0.0);
  CHECK(axis_exact(p.rotation));
  // The 100 × 100 face is on the bed: 4 vertices at z = 0 span 100 mm.
  CHECK(p.bbox.size().x == Approx(100));
  CHECK(p.bbox.size().z == Approx(20));
}

TEST_CASE("the support angle counts faces leaning more than it from the vertical",
          "[fabrication][placement]") {
  // Sides lean 40° from the vertical, facing down.
  const double lean = std::tan(40 * kPi / 180) * 20;
  const std::vector<SlicePart> parts{{"lean40", frustum(10, 10 + lean, 20)}};
  PlacementParams params;
  params.auto_orient = false;
  params.support_angle_deg = 55;
  auto placed = place_parts(parts, params);
  REQUIRE(placed);
  CHECK(placed->parts[0].overhang_area_before_mm2 == 0.0);
  params.support_angle_deg = 35;
  placed = place_parts(parts, params);
  REQUIRE(placed);
  const double side = 4 * 0.5 * (20 + 2 * (10 + lean)) * std::hypot(20.0, lean);
  CHECK(placed->parts[0].overhang_area_before_mm2 == Approx(side));
  // Without auto-orientation nothing turns.
  CHECK(placed->parts[0].rotation == Mat3{1, 0, 0, 0, 1, 0, 0, 0, 1});
  CHECK(placed->parts[0].overhang_area_mm2 == Approx(side));
}

TEST_CASE("a shell half upside down is put on its flat base", "[fabrication][placement]") {
  const core::Mesh shell = shell_half(120, 40, 30, 64, 16);
  const double hemisphere = 2.0 / 3.0 * kPi * 30 * 30 * 30;
  REQUIRE(core::signed_volume(shell) == Approx(120 * 120 * 40 - hemisphere).epsilon(0.01));
  const std::vector<SlicePart> parts{{"shell_flipped", transformed(shell, axis_angle({1, 0, 0}, 180))}};
  const PlacementParams params;
  const auto placed = place_parts(parts, params);
  REQUIRE(placed);
  check_invariants(parts, *placed, params);
  const auto& p = placed->parts[0];
  CHECK(p.overhang_area_before_mm2 > 800);  // the cavity's crown: a 35° cap, 1022 mm² on the sphere
  CHECK(p.overhang_area_before_mm2 < 1030);
  CHECK(p.overhang_area_mm2 == 0.0);
  CHECK(axis_exact(p.rotation));
  CHECK(p.bbox.size().z == Approx(40));
  // The base is the bottom: the pole of the cavity is 10 mm above the bed.
  const auto& m = placed->meshes[0];
  CHECK(m.vertices[m.vertices.size() - 1].z == Approx(10));
}

TEST_CASE("a tilted shell half lands exactly flat on its base", "[fabrication][placement]") {
  const core::Mesh shell = shell_half(100, 30, 22, 48, 12);
  const Mat3 tilt = axis_angle({1, 2, 3}, 137);
  const std::vector<SlicePart> parts{{"shell_tilted", transformed(shell, tilt, {17, -40, 300})}};
  const PlacementParams params;
  const auto placed = place_parts(parts, params);
  REQUIRE(placed);
  check_invariants(parts, *placed, params);
  const auto& p = placed->parts[0];
  CHECK(p.overhang_area_before_mm2 > 0);
  CHECK(p.overhang_area_mm2 == 0.0);
  CHECK(p.bbox.size().z == Approx(30).margin(1e-6));
  // Every base vertex (the bottom ring and the base centre) is at z = 0 exactly, nothing else is.
  const auto& m = placed->meshes[0];
  std::size_t on_bed = 0;
  for (const auto& v : m.vertices) on_bed += v.z == 0.0;
  CHECK(on_bed == 48 + 1);
  // The footprint is the 100 × 100 square turned back onto the axes (minimum-area rectangle).
  CHECK(p.bbox.size().x == Approx(100).margin(1e-6));
  CHECK(p.bbox.size().y == Approx(100).margin(1e-6));
}

TEST_CASE("a tall box lies down, and one already lying is not turned", "[fabrication][placement]") {
  PlacementParams params;
  const std::vector<SlicePart> standing{{"post", box(20, 30, 150)}};
  auto placed = place_parts(standing, params);
  REQUIRE(placed);
  check_invariants(standing, *placed, params);
  CHECK(placed->parts[0].overhang_area_before_mm2 == 0.0);
  CHECK(placed->parts[0].overhang_area_mm2 == 0.0);
  CHECK(placed->parts[0].bbox.size().z == Approx(20));  // lowest, largest contact
  CHECK(axis_exact(placed->parts[0].rotation));

  const std::vector<SlicePart> lying{{"bar", box(150, 30, 20)}};
  placed = place_parts(lying, params);
  REQUIRE(placed);
  CHECK(placed->parts[0].rotation == Mat3{1, 0, 0, 0, 1, 0, 0, 0, 1});

  // Standing does not fit under 100 mm; without auto-orientation that is an error.
  params.max_z_mm = 100;
  params.auto_orient = false;
  const auto refused = place_parts(standing, params);
  REQUIRE_FALSE(refused);
  CHECK(refused.error().code == core::ErrorCode::InvalidArgument);
  CHECK_THAT(refused.error().message, Catch::Contains("\"post\"") && Catch::Contains("auto-orientation"));
}

TEST_CASE("a T and an L are oriented without overhang", "[fabrication][placement]") {
  // The T stands with its bar on top: the bar's underside is a 2 × 25 × 20 mm² ceiling.
  const core::Mesh tee =
      prism({{-5, 0}, {5, 0}, {5, 40}, {30, 40}, {30, 50}, {-30, 50}, {-30, 40}, {-5, 40}}, 0, 20);
  const core::Mesh t_upright = transformed(tee, axis_angle({1, 0, 0}, 90));
  const core::Mesh ell = prism({{0, 0}, {40, 0}, {40, 8}, {8, 8}, {8, 30}, {0, 30}}, 0, 15);
  const core::Mesh l_hanging = transformed(ell, axis_angle({1, 0, 0}, -90));  // the foot overhangs
  const std::vector<SlicePart> parts{{"tee", t_upright}, {"ell", l_hanging}};
  const PlacementParams params;
  const auto placed = place_parts(parts, params);
  REQUIRE(placed);
  check_invariants(parts, *placed, params);
  CHECK(placed->parts[0].overhang_area_before_mm2 == Approx(1000));
  CHECK(placed->parts[1].overhang_area_before_mm2 == Approx(32 * 15));
  for (const auto& p : placed->parts) {
    CHECK(p.overhang_area_mm2 == 0.0);
    CHECK(axis_exact(p.rotation));
  }
}

TEST_CASE("a part larger than the bed in every orientation is refused", "[fabrication][placement]") {
  PlacementParams params;
  params.bed_x_mm = 250;
  params.bed_y_mm = 210;
  params.max_z_mm = 210;
  const std::vector<SlicePart> parts{{"big.stl", box(120, 80, 250)}};
  const auto placed = place_parts(parts, params);
  REQUIRE_FALSE(placed);
  CHECK(placed.error().code == core::ErrorCode::InvalidArgument);
  const std::string& msg = placed.error().message;
  CHECK_THAT(msg, Catch::Contains("\"big.stl\"") && Catch::Contains("120.0 × 80.0 × 250.0 mm") &&
                      Catch::Contains("250 × 210 × 210 mm") && Catch::Contains("scale it down or split it"));
}

TEST_CASE("a bar longer than the bed side goes diagonally", "[fabrication][placement]") {
  // 220 mm does not fit 190 mm along an axis, nor standing under 200 mm, but fits across.
  const std::vector<SlicePart> parts{{"rod", box(220, 10, 10)}};
  const PlacementParams params;
  const auto placed = place_parts(parts, params);
  REQUIRE(placed);
  check_invariants(parts, *placed, params);
  CHECK(placed->parts[0].bbox.size().x > 150);
  CHECK(placed->parts[0].bbox.size().z == Approx(10));
}

TEST_CASE("parts that fit alone but not together are named", "[fabrication][placement]") {
  const std::vector<SlicePart> parts{
      {"a", box(150, 150, 10)}, {"b", box(150, 150, 10)}, {"c", box(20, 20, 10)}};
  const PlacementParams params;
  for (const auto& one : parts) REQUIRE(place_parts({one}, params));
  const auto placed = place_parts(parts, params);
  REQUIRE_FALSE(placed);
  CHECK(placed.error().code == core::ErrorCode::InvalidArgument);
  const std::string& msg = placed.error().message;
  CHECK_THAT(msg, Catch::Contains("part \"b\" fits the 200 × 200 mm bed one by one but not together") &&
                      Catch::Contains("separate run"));
  CHECK_THAT(msg, !Catch::Contains("\"a\"") && !Catch::Contains("\"c\""));
}

TEST_CASE("small parts are packed apart, inside the margin, centred as a group", "[fabrication][placement]") {
  const std::vector<SlicePart> parts{{"p1", box(60, 40, 10)},
                                     {"p2", box(30, 30, 30)},
                                     {"p3", frustum(20, 8, 25)},
                                     {"p4", box(80, 20, 15)},
                                     {"p5", shell_half(50, 20, 15, 32, 8)}};
  const PlacementParams params;
  const auto placed = place_parts(parts, params);
  REQUIRE(placed);
  check_invariants(parts, *placed, params);
  core::BBox group;
  for (std::size_t i = 0; i < parts.size(); ++i) {
    const auto& a = placed->parts[i].bbox;
    group.extend(a.min);
    group.extend(a.max);
    for (std::size_t j = i + 1; j < parts.size(); ++j) {
      const auto& b = placed->parts[j].bbox;
      const double gap =
          std::max({b.min.x - a.max.x, a.min.x - b.max.x, b.min.y - a.max.y, a.min.y - b.max.y});
      INFO(parts[i].name << " vs " << parts[j].name);
      CHECK(gap >= params.spacing_mm - 1e-9);
    }
  }
  CHECK(group.center().x == Approx(100).margin(1e-9));
  CHECK(group.center().y == Approx(100).margin(1e-9));
}

TEST_CASE("a single part is centred on the bed", "[fabrication][placement]") {
  PlacementParams params;
  params.bed_x_mm = 250;
  params.bed_y_mm = 210;
  const std::vector<SlicePart> parts{
      {"cube", transformed(box(20, 20, 20), axis_angle({0, 0, 1}, 0), {-300, 40, -7})}};
  const auto placed = place_parts(parts, params);
  REQUIRE(placed);
  check_invariants(parts, *placed, params);
  CHECK(placed->parts[0].bbox.center().x == Approx(125));
  CHECK(placed->parts[0].bbox.center().y == Approx(105));
  // A cube has six equal faces: the given one stays down.
  CHECK(placed->parts[0].rotation == Mat3{1, 0, 0, 0, 1, 0, 0, 0, 1});
}

TEST_CASE("bad parameters and empty parts are refused", "[fabrication][placement]") {
  const std::vector<SlicePart> parts{{"cube", box(20, 20, 20)}};
  PlacementParams params;
  params.spacing_mm = -1;
  auto placed = place_parts(parts, params);
  REQUIRE_FALSE(placed);
  CHECK_THAT(placed.error().message, Catch::Contains("spacing_mm"));
  params = {};
  params.support_angle_deg = 90;
  placed = place_parts(parts, params);
  REQUIRE_FALSE(placed);
  CHECK_THAT(placed.error().message, Catch::Contains("support_angle_deg"));
  placed = place_parts({{"void", core::Mesh{}}}, PlacementParams{});
  REQUIRE_FALSE(placed);
  CHECK_THAT(placed.error().message, Catch::Contains("\"void\"") && Catch::Contains("no triangles"));
  CHECK(place_parts({}, PlacementParams{})->parts.empty());
}

TEST_CASE("100k-triangle sphere and shell half are placed", "[fabrication][placement][slow]") {
  const core::Mesh sphere = uv_sphere(40, 320, 160);
  const core::Mesh shell = transformed(shell_half(150, 50, 40, 400, 120), axis_angle({1, 1, 0}, 180));
  REQUIRE(sphere.triangles.size() > 100000);
  REQUIRE(shell.triangles.size() > 95000);
  const std::vector<SlicePart> parts{{"sphere", sphere}, {"shell", shell}};
  PlacementParams params;
  params.bed_x_mm = 300;
  params.bed_y_mm = 300;
  const auto placed = place_parts(parts, params);
  REQUIRE(placed);
  check_invariants(parts, *placed, params);
  CHECK(placed->parts[1].overhang_area_mm2 == 0.0);
  CHECK(placed->parts[1].bbox.size().z == Approx(50));
}
