// Membrane smoothing (planner step 9): constrained vertices stay on M and ∂H, junctions stay on
// their lines, interior vertices follow the damped Laplacian.
#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>
#include <map>
#include <random>

#include <moldcell/planner/smoothing.hpp>

#include "membrane_grid.hpp"

using namespace moldcell;
using namespace moldcell::planner;
using moldcell::core::Vec3;

namespace {

// Closest point on triangle abc to p (Ericson, Real-Time Collision Detection §5.1.5).
Vec3 closest_on_triangle(const Vec3& p, const Vec3& a, const Vec3& b, const Vec3& c) {
  const Vec3 ab = b - a, ac = c - a, ap = p - a;
  const double d1 = core::dot(ab, ap), d2 = core::dot(ac, ap);
  if (d1 <= 0 && d2 <= 0) return a;
  const Vec3 bp = p - b;
  const double d3 = core::dot(ab, bp), d4 = core::dot(ac, bp);
  if (d3 >= 0 && d4 <= d3) return b;
  const double vc = d1 * d4 - d3 * d2;
  if (vc <= 0 && d1 >= 0 && d3 <= 0) return a + ab * (d1 / (d1 - d3));
  const Vec3 cp = p - c;
  const double d5 = core::dot(ab, cp), d6 = core::dot(ac, cp);
  if (d6 >= 0 && d5 <= d6) return c;
  const double vb = d5 * d2 - d1 * d6;
  if (vb <= 0 && d2 >= 0 && d6 <= 0) return a + ac * (d2 / (d2 - d6));
  const double va = d3 * d6 - d5 * d4;
  if (va <= 0 && (d4 - d3) >= 0 && (d5 - d6) >= 0) return b + (c - b) * ((d4 - d3) / ((d4 - d3) + (d5 - d6)));
  const double denom = 1.0 / (va + vb + vc);
  return a + ab * (vb * denom) + ac * (vc * denom);
}

double distance_to_mesh(const Vec3& p, const core::Mesh& m) {
  double best = 1e300;
  for (const auto& t : m.triangles)
    best = std::min(
        best, core::norm(p - closest_on_triangle(p, m.vertices[t[0]], m.vertices[t[1]], m.vertices[t[2]])));
  return best;
}

core::Mesh icosphere(double radius, int levels) {
  const double t = (1 + std::sqrt(5.0)) / 2;
  core::Mesh m;
  m.vertices = {{-1, t, 0},  {1, t, 0},  {-1, -t, 0}, {1, -t, 0}, {0, -1, t},  {0, 1, t},
                {0, -1, -t}, {0, 1, -t}, {t, 0, -1},  {t, 0, 1},  {-t, 0, -1}, {-t, 0, 1}};
  m.triangles = {{0, 11, 5},  {0, 5, 1},  {0, 1, 7},  {0, 7, 10}, {0, 10, 11}, {1, 5, 9}, {5, 11, 4},
                 {11, 10, 2}, {10, 7, 6}, {7, 1, 8},  {3, 9, 4},  {3, 4, 2},   {3, 2, 6}, {3, 6, 8},
                 {3, 8, 9},   {4, 9, 5},  {2, 4, 11}, {6, 2, 10}, {8, 6, 7},   {9, 8, 1}};
  for (int l = 0; l < levels; ++l) {
    std::map<std::pair<std::uint32_t, std::uint32_t>, std::uint32_t> mid;
    auto midpoint = [&](std::uint32_t a, std::uint32_t b) {
      auto [it, inserted] =
          mid.try_emplace({std::min(a, b), std::max(a, b)}, std::uint32_t(m.vertices.size()));
      if (inserted) m.vertices.push_back((m.vertices[a] + m.vertices[b]) * 0.5);
      return it->second;
    };
    std::vector<core::Triangle> next;
    for (const auto& tri : m.triangles) {
      const auto ab = midpoint(tri[0], tri[1]), bc = midpoint(tri[1], tri[2]), ca = midpoint(tri[2], tri[0]);
      next.insert(next.end(), {{tri[0], ab, ca}, {tri[1], bc, ab}, {tri[2], ca, bc}, {ab, bc, ca}});
    }
    m.triangles = std::move(next);
  }
  for (auto& v : m.vertices) v = core::normalized(v) * radius;
  return m;
}

// A parting annulus in z = 0 between the spheres r = 1 (M) and r = 2 (∂H), and an additional
// half annulus in y = 0, z >= 0 meeting it along the x axis (a junction line with three faces
// per edge). Vertex ids: horizontal grid first (ring i, angle j), then the vertical interior.
struct Annuli {
  MembraneSurface s;
  int rings = 6, angles = 24, arcs = 8;
  std::vector<std::uint32_t> junction, horizontal_interior;
};

Annuli make_annuli(std::uint32_t seed) {
  Annuli a;
  auto& s = a.s;
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> noise(-1, 1);
  const int R = a.rings, A = a.angles, B = a.arcs;
  auto radius = [&](int i) { return 1.0 + double(i) / R; };
  auto constraint = [&](int i) {
    return i == 0 ? MembranePoint::Object : (i == R ? MembranePoint::Hull : MembranePoint::Interior);
  };
  std::vector<std::vector<std::uint32_t>> h(R + 1, std::vector<std::uint32_t>(A));
  for (int i = 0; i <= R; ++i)
    for (int j = 0; j < A; ++j) {
      const double th = 2 * M_PI * j / A;
      Vec3 p{radius(i) * std::cos(th), radius(i) * std::sin(th), 0};
      auto c = constraint(i);
      const bool on_axis = j == 0 || j == A / 2;
      if (c == MembranePoint::Interior) {
        if (on_axis) {
          c = MembranePoint::Polyline;
          p.x += 0.04 * noise(rng);  // along the junction line only
        } else {
          p += Vec3{0.04 * noise(rng), 0.04 * noise(rng), 0.1 * noise(rng)};
        }
      } else if (!on_axis) {
        p = p * (1 + 0.02 * noise(rng));  // off the sphere: smoothing projects it back
      }
      h[i][j] = std::uint32_t(s.points.size());
      s.points.push_back(p);
      s.point_constraint.push_back(std::uint8_t(c));
      if (c == MembranePoint::Polyline) a.junction.push_back(h[i][j]);
      if (c == MembranePoint::Interior) a.horizontal_interior.push_back(h[i][j]);
    }
  auto quad = [&](std::uint32_t p00, std::uint32_t p10, std::uint32_t p11, std::uint32_t p01,
                  MembraneKind k) {
    s.faces.push_back({p00, p10, p11});
    s.faces.push_back({p00, p11, p01});
    s.face_kind.insert(s.face_kind.end(), 2, std::uint8_t(k));
  };
  for (int i = 0; i < R; ++i)
    for (int j = 0; j < A; ++j)
      quad(h[i][j], h[i + 1][j], h[i + 1][(j + 1) % A], h[i][(j + 1) % A], MembraneKind::Parting);
  // Vertical half annulus: arc k from angle 0 (the +x axis) to pi (the -x axis) in y = 0.
  std::vector<std::vector<std::uint32_t>> v(R + 1, std::vector<std::uint32_t>(B + 1));
  for (int i = 0; i <= R; ++i) {
    v[i][0] = h[i][0];
    v[i][B] = h[i][A / 2];
    for (int k = 1; k < B; ++k) {
      const double ph = M_PI * k / B;
      Vec3 p{radius(i) * std::cos(ph), 0, radius(i) * std::sin(ph)};
      if (constraint(i) == MembranePoint::Interior) p.y += 0.1 * noise(rng);
      v[i][k] = std::uint32_t(s.points.size());
      s.points.push_back(p);
      s.point_constraint.push_back(std::uint8_t(constraint(i)));
    }
  }
  for (int i = 0; i < R; ++i)
    for (int k = 0; k < B; ++k)
      quad(v[i][k], v[i + 1][k], v[i + 1][k + 1], v[i][k + 1], MembraneKind::Additional);
  s.face_patch.assign(s.faces.size(), 0);
  s.face_tet.assign(s.faces.size(), 0);
  return a;
}

double max_abs_z(const MembraneSurface& s, const std::vector<std::uint32_t>& ids) {
  double m = 0;
  for (auto v : ids) m = std::max(m, std::abs(s.points[v].z));
  return m;
}

}  // namespace

TEST_CASE("smoothing keeps trace vertices on M and ∂H and junctions on their line", "[smoothing]") {
  const auto object = icosphere(1.0, 3), hull = icosphere(2.0, 3);
  auto a = make_annuli(11);
  const double z0 = max_abs_z(a.s, a.horizontal_interior);
  SmoothingParams params;
  params.iterations = 20;
  auto stats = smooth_membranes(a.s, object, hull, params);
  REQUIRE(stats);
  // Corners: where the vertical membrane meets each sphere (x = ±1, ±2 on the x axis).
  CHECK(stats->corner_points == 4);
  CHECK(stats->polyline_points == a.junction.size());
  CHECK(stats->trace_points == std::size_t(2 * (a.angles - 2) + 2 * (a.arcs - 1)));
  CHECK(stats->max_projection_mm > 0.005);
  for (std::size_t v = 0; v < a.s.points.size(); ++v) {
    const auto c = MembranePoint(a.s.point_constraint[v]);
    if (c == MembranePoint::Object) CHECK(distance_to_mesh(a.s.points[v], object) < 1e-6);
    if (c == MembranePoint::Hull) CHECK(distance_to_mesh(a.s.points[v], hull) < 1e-6);
  }
  for (auto v : a.junction) {
    CHECK(std::abs(a.s.points[v].y) < 1e-12);
    CHECK(std::abs(a.s.points[v].z) < 1e-12);
  }
  // The parting annulus flattens towards its boundary plane z = 0. (Not to z = 0 exactly: each
  // half of its inner and outer trace is a great semicircle between pinned antipodal corners,
  // free to tilt slowly about the x axis.)
  CHECK(max_abs_z(a.s, a.horizontal_interior) < 0.25 * z0);
}

TEST_CASE("smoothing: damped Laplacian steps, free boundaries kept or smoothed", "[smoothing]") {
  // A hexagonal fan: the centre is interior, the rim a free boundary inside the volume.
  MembraneSurface s;
  s.points.push_back({0.3, -0.2, 0.4});
  for (int k = 0; k < 6; ++k) {
    const double a = M_PI * k / 3;
    s.points.push_back({std::cos(a), std::sin(a), k % 2 ? 0.2 : -0.1});
  }
  for (std::uint32_t k = 0; k < 6; ++k) s.faces.push_back({0, 1 + k, 1 + (k + 1) % 6});
  s.face_kind.assign(6, 0);
  s.face_patch.assign(6, 0);
  s.face_tet.assign(6, 0);
  s.point_constraint.assign(7, std::uint8_t(MembranePoint::Polyline));
  s.point_constraint[0] = std::uint8_t(MembranePoint::Interior);
  Vec3 rim;
  for (int k = 1; k <= 6; ++k) rim += s.points[k] / 6.0;

  SECTION("rim kept: the centre moves half way to the rim mean each round") {
    auto t = s;
    SmoothingParams p;
    p.iterations = 2;
    p.keep_free_boundaries = true;
    auto stats = smooth_membranes(t, {}, {}, p);
    REQUIRE(stats);
    CHECK(stats->corner_points == 6);
    CHECK(stats->interior_points == 1);
    const Vec3 once = s.points[0] + (rim - s.points[0]) * 0.5;
    const Vec3 twice = once + (rim - once) * 0.5;
    CHECK(core::norm(t.points[0] - twice) < 1e-12);
    for (int k = 1; k <= 6; ++k) CHECK(t.points[k] == s.points[k]);
  }
  SECTION("rim smoothed along itself first, then the centre") {
    auto t = s;
    SmoothingParams p;
    p.iterations = 1;
    p.damping = 0.5;
    auto stats = smooth_membranes(t, {}, {}, p);
    REQUIRE(stats);
    CHECK(stats->polyline_points == 6);
    Vec3 new_rim;
    for (int k = 1; k <= 6; ++k) {
      const auto& prev = s.points[k == 1 ? 6 : k - 1];
      const auto& nxt = s.points[k == 6 ? 1 : k + 1];
      const Vec3 want = s.points[k] + ((prev + nxt) * 0.5 - s.points[k]) * 0.5;
      CHECK(core::norm(t.points[k] - want) < 1e-12);
      new_rim += want / 6.0;
    }
    CHECK(core::norm(t.points[0] - (s.points[0] + (new_rim - s.points[0]) * 0.5)) < 1e-12);
  }
}

TEST_CASE("smoothing extracted grid membranes keeps them on the hole and the box", "[smoothing]") {
  const auto grid = test::make_grid(7, 2, 5);
  const auto& P = grid.volume.points;
  // A tilted parting plane through the hole and an open additional membrane below it.
  auto rule = [&](std::uint32_t a, std::uint32_t b) {
    auto side = [&](const Vec3& p) { return p.z + 0.3 * p.x - 0.2 * p.y > 4.1; };
    if (side(P[a]) != side(P[b])) return 1;
    if ((P[a].y > 3.5) != (P[b].y > 3.5) && P[a].x < 2.5 && P[b].x < 2.5 && !side(P[a])) return 2;
    return 0;
  };
  const auto cuts = test::cuts_from_edges(grid.volume, rule);
  auto s = extract_membranes(grid.volume, cuts);
  REQUIRE(s);
  const auto object = object_surface_mesh(grid.volume), hull = hull_surface_mesh(grid.volume);
  auto energy = [&](const MembraneSurface& m) {
    double e = 0;
    for (const auto& t : m.faces)
      for (int i = 0; i < 3; ++i) {
        const auto d = m.points[t[i]] - m.points[t[(i + 1) % 3]];
        e += core::dot(d, d);
      }
    return e;
  };
  const double e0 = energy(*s);
  const auto faces = s->faces;
  auto stats = smooth_membranes(*s, object, hull);
  REQUIRE(stats);
  CHECK(stats->trace_points > 0);
  CHECK(stats->interior_points > 0);
  CHECK(s->faces == faces);
  CHECK(energy(*s) < 0.9 * e0);
  std::size_t on_object = 0, on_hull = 0;
  for (std::size_t v = 0; v < s->points.size(); ++v) {
    const auto c = MembranePoint(s->point_constraint[v]);
    if (c == MembranePoint::Object) {
      ++on_object;
      CHECK(distance_to_mesh(s->points[v], object) < 1e-6);
    }
    if (c == MembranePoint::Hull) {
      ++on_hull;
      CHECK(distance_to_mesh(s->points[v], hull) < 1e-6);
    }
  }
  CHECK(on_object > 0);
  CHECK(on_hull > 0);
  // Serial and parallel runs agree exactly.
  auto again = extract_membranes(grid.volume, cuts);
  REQUIRE(again);
  SmoothingParams serial;
  serial.parallel = false;
  REQUIRE(smooth_membranes(*again, object, hull, serial));
  CHECK(again->points == s->points);
}

TEST_CASE("smoothing rejects bad parameters and missing surfaces", "[smoothing]") {
  auto a = make_annuli(3);
  SmoothingParams p;
  p.damping = 0;
  auto r = smooth_membranes(a.s, icosphere(1, 1), icosphere(2, 1), p);
  REQUIRE_FALSE(r);
  CHECK(r.error().code == core::ErrorCode::InvalidArgument);
  auto r2 = smooth_membranes(a.s, {}, icosphere(2, 1));
  REQUIRE_FALSE(r2);
  CHECK(r2.error().code == core::ErrorCode::InvalidArgument);
  a.s.faces.push_back({0, 1, std::uint32_t(a.s.points.size())});
  a.s.face_kind.push_back(0);
  CHECK_FALSE(smooth_membranes(a.s, icosphere(1, 1), icosphere(2, 1)));
}
