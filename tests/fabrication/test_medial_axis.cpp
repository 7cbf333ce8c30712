// Medial axis of thin walls: lengths, widths, topology (chains, loops, junctions) and invariance
// under rotation, on shapes built in code.

#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>
#include <random>
#include <vector>

#include "clipper_util.hpp"
#include "medial_axis.hpp"

using namespace moldcell;
using namespace moldcell::fabrication;
using core::Vec2;

namespace {

Path poly(const std::vector<Vec2>& pts) {
  return to_path(pts);
}

Path rect(double x0, double y0, double x1, double y1) {
  return poly({{x0, y0}, {x1, y0}, {x1, y1}, {x0, y1}});
}

Path circle(double cx, double cy, double r, int n, bool ccw) {
  Polyline p;
  for (int i = 0; i < n; ++i) {
    const double t = 2 * M_PI * (ccw ? i : -i) / n;
    p.push_back({cx + r * std::cos(t), cy + r * std::sin(t)});
  }
  return to_path(p);
}

Paths rotated(const Paths& a, double deg) {
  const double c = std::cos(deg * M_PI / 180), s = std::sin(deg * M_PI / 180);
  Paths out;
  for (const Path& p : a) {
    Polyline l = to_polyline(p);
    for (Vec2& v : l) v = {c * v.x - s * v.y, s * v.x + c * v.y};
    out.push_back(to_path(l));
  }
  return out;
}

double total_length(const std::vector<ThickPolyline>& ls) {
  double s = 0;
  for (const auto& l : ls) s += length_mm(l);
  return s;
}

MedialAxisParams wide(double max_width_mm) {
  MedialAxisParams p;
  p.max_width_mm = max_width_mm;
  return p;
}

/// The L: a horizontal leg 20 long and a vertical leg 15 tall, 1 mm thick, meeting at (20, 0).
Paths l_shape() {
  return union_({poly({{0, 0}, {20, 0}, {20, 15}, {19, 15}, {19, 1}, {0, 1}})});
}

/// A 30 × 5 base with five teeth 0.8 wide and 6 tall, at x = 3, 9, 15, 21, 27.
Paths comb() {
  Paths p{rect(0, 0, 30, 5)};
  for (int i = 0; i < 5; ++i) p.push_back(rect(2.6 + 6 * i, 4, 3.4 + 6 * i, 11));
  return union_(p);
}

/// A fin 100 long and 1.2 thick whose sides wiggle by ±0.05 mm, 1000 vertices a side.
Paths wiggly_fin() {
  Polyline p;
  const int n = 1000;
  for (int i = 0; i <= n; ++i) {
    const double x = 100.0 * i / n;
    p.push_back({x, -0.6 + 0.05 * std::sin(2 * M_PI * x / 2.5)});
  }
  for (int i = n; i >= 0; --i) {
    const double x = 100.0 * i / n;
    p.push_back({x, 0.6 + 0.05 * std::sin(2 * M_PI * x / 3.1 + 1.0)});
  }
  return union_({to_path(p)});
}

double distance_to_boundary(const Paths& area, const Vec2& p) {
  double best = 1e300;
  for (const Path& path : area) {
    const Polyline l = to_polyline(path);
    for (std::size_t i = 0; i < l.size(); ++i) {
      const Vec2 a = l[i], b = l[(i + 1) % l.size()];
      const Vec2 ab = b - a;
      const double t = std::clamp(dot(p - a, ab) / std::max(dot(ab, ab), 1e-30), 0.0, 1.0);
      best = std::min(best, norm(p - (a + ab * t)));
    }
  }
  return best;
}

/// Thin bars at random angles, a ring, a thick blob and a zig-zag wall, overlapping at random.
Paths random_scene(std::mt19937& rng) {
  std::uniform_real_distribution<double> u(0, 1);
  Paths p;
  const int bars = 1 + static_cast<int>(u(rng) * 5);
  for (int i = 0; i < bars; ++i) {
    const double len = 3 + 17 * u(rng), w = 0.2 + 1.0 * u(rng), a = 2 * M_PI * u(rng);
    const Vec2 c{30 * u(rng), 30 * u(rng)}, d{std::cos(a), std::sin(a)}, n{-d.y, d.x};
    p.push_back(to_path({c - d * (len / 2) - n * (w / 2), c + d * (len / 2) - n * (w / 2),
                         c + d * (len / 2) + n * (w / 2), c - d * (len / 2) + n * (w / 2)}));
  }
  if (u(rng) < 0.5) {
    const double r = 2 + 6 * u(rng), w = 0.3 + 0.6 * u(rng);
    const Vec2 c{30 * u(rng), 30 * u(rng)};
    p.push_back(circle(c.x, c.y, r + w / 2, 64 + static_cast<int>(u(rng) * 300), true));
    p.push_back(circle(c.x, c.y, r - w / 2, 64 + static_cast<int>(u(rng) * 300), false));
  }
  if (u(rng) < 0.5) p.push_back(circle(30 * u(rng), 30 * u(rng), 2 + 4 * u(rng), 40, true));
  if (u(rng) < 0.5) {  // a zig-zag wall: a polyline offset by half its width
    Polyline z;
    const Vec2 o{30 * u(rng), 30 * u(rng)};
    for (int k = 0; k < 8; ++k) z.push_back(o + Vec2{2.0 * k, (k % 2) * (1 + 3 * u(rng))});
    cl::ClipperOffset off;
    off.AddPath(to_path(z), cl::jtMiter, cl::etOpenButt);
    Paths zz;
    off.Execute(zz, 0.25 * kScale * (1 + u(rng)));
    p.insert(p.end(), zz.begin(), zz.end());
  }
  // Unite bars and the ring separately so that the ring's hole survives.
  Paths out;
  for (const Path& q : p) out = union_(out, cl::Orientation(q) ? Paths{q} : Paths{});
  Paths holes;
  for (const Path& q : p)
    if (!cl::Orientation(q)) {
      Path r = q;
      cl::ReversePath(r);
      holes.push_back(r);
    }
  return difference(out, holes);
}

}  // namespace

TEST_CASE("a straight strip gives one chain of its length minus its width", "[fabrication][medial_axis]") {
  const auto axis = medial_axis(union_({rect(0, 0, 40, 1.2)}), wide(2.0));
  REQUIRE(axis.size() == 1);
  const ThickPolyline& a = axis[0];
  CHECK_FALSE(a.closed);
  REQUIRE(a.points.size() == a.width_mm.size());
  // Printed with round caps of half the width, a chain of length L − w spans the strip.
  CHECK(std::abs(length_mm(a) + 1.2 - 40.0) <= 0.6);
  for (std::size_t i = 0; i < a.points.size(); ++i) {
    CHECK(a.width_mm[i] == Approx(1.2).margin(0.01));
    CHECK(a.points[i].y == Approx(0.6).margin(0.01));
  }
}

TEST_CASE("a tapered strip's widths follow the taper", "[fabrication][medial_axis]") {
  // 40 long, 1.2 wide at x = 0 narrowing to 0.4 at x = 40, symmetric about y = 0.
  const auto axis = medial_axis(union_({poly({{0, -0.6}, {40, -0.2}, {40, 0.2}, {0, 0.6}})}), wide(2.0));
  REQUIRE(axis.size() == 1);
  const ThickPolyline& a = axis[0];
  CHECK(length_mm(a) == Approx(40 - 0.5 * (1.2 + 0.4)).margin(0.5));
  for (std::size_t i = 0; i < a.points.size(); ++i) {
    const double x = a.points[i].x;
    CHECK(std::abs(a.points[i].y) < 0.01);
    CHECK(a.width_mm[i] == Approx(1.2 - 0.8 * x / 40).margin(0.05));
  }
}

TEST_CASE("an L-shaped wall is covered along both legs without a spur into the outer corner",
          "[fabrication][medial_axis]") {
  const auto axis = medial_axis(l_shape(), wide(1.5));
  REQUIRE(axis.size() >= 1);
  REQUIRE(axis.size() <= 2);
  // Centre line: 19 along the bottom leg, 14 up the other; the bend is rounded off slightly.
  CHECK(total_length(axis) == Approx(33.0).margin(0.5));
  double min_x = 1e9, max_y = -1e9, max_w = 0;
  for (const auto& a : axis)
    for (std::size_t i = 0; i < a.points.size(); ++i) {
      const Vec2 p = a.points[i];
      min_x = std::min(min_x, p.x);
      max_y = std::max(max_y, p.y);
      max_w = std::max(max_w, a.width_mm[i]);
      CHECK(norm(p - Vec2{20, 0}) > 0.5);  // no branch towards the outer corner
      if (p.x < 18.5) CHECK(a.width_mm[i] == Approx(1.0).margin(0.02));
    }
  CHECK(min_x == Approx(0.5).margin(0.1));
  CHECK(max_y == Approx(14.5).margin(0.1));
  CHECK(max_w < 1.25);
}

TEST_CASE("a thick square gives no thin axis", "[fabrication][medial_axis]") {
  CHECK(medial_axis(union_({rect(0, 0, 20, 20)}), MedialAxisParams{}).empty());
  CHECK(medial_axis(rotated(union_({rect(0, 0, 20, 20)}), 30), MedialAxisParams{}).empty());
  // A strip thicker than max_width is printed with perimeters, not here.
  CHECK(medial_axis(union_({rect(0, 0, 40, 1.2)}), MedialAxisParams{}).empty());
}

TEST_CASE("walls thinner than min_width are dropped", "[fabrication][medial_axis]") {
  CHECK(medial_axis(union_({rect(0, 0, 40, 0.05)}), MedialAxisParams{}).empty());
  CHECK(medial_axis(union_({rect(0, 0, 40, 0.15)}), MedialAxisParams{}).size() == 1);
}

TEST_CASE("a thin ring gives one closed loop at mid radius", "[fabrication][medial_axis]") {
  const Paths ring = union_({circle(0, 0, 10.4, 360, true), circle(0, 0, 9.6, 360, false)});
  REQUIRE(ring.size() == 2);
  const auto axis = medial_axis(ring, MedialAxisParams{});
  REQUIRE(axis.size() == 1);
  const ThickPolyline& a = axis[0];
  CHECK(a.closed);
  CHECK(length_mm(a) == Approx(2 * M_PI * 10).epsilon(0.005));
  for (std::size_t i = 0; i < a.points.size(); ++i) {
    CHECK(norm(a.points[i]) == Approx(10.0).margin(0.02));
    CHECK(a.width_mm[i] == Approx(0.8).margin(0.02));
  }
}

TEST_CASE("a comb gives one axis per tooth and none in the thick base", "[fabrication][medial_axis]") {
  const auto axis = medial_axis(comb(), MedialAxisParams{});
  REQUIRE(axis.size() == 5);
  std::vector<int> hits(5, 0);
  for (const auto& a : axis) {
    const double x = a.points.front().x;
    const int tooth = static_cast<int>(std::lround((x - 3) / 6));
    REQUIRE(tooth >= 0);
    REQUIRE(tooth < 5);
    ++hits[tooth];
    for (std::size_t i = 0; i < a.points.size(); ++i) {
      CHECK(a.points[i].x == Approx(3 + 6 * tooth).margin(0.02));
      // Into the base only as far as the wall stays within max_width: d = √(0.4² + t²) ≤ 0.45.
      CHECK(a.points[i].y > 5 - 0.206 - 0.01);
      CHECK(a.points[i].y < 11 - 0.4 + 0.02);  // ends half a width short of the tip
      CHECK(a.width_mm[i] == Approx(0.8).margin(0.1));
    }
    CHECK(length_mm(a) > 5.4);
    CHECK(length_mm(a) < 6.0);
  }
  CHECK(hits == std::vector<int>(5, 1));
}

TEST_CASE("rotating the input does not change the total length", "[fabrication][medial_axis]") {
  const Paths shapes[] = {l_shape(), comb(), union_({poly({{0, -0.6}, {40, -0.2}, {40, 0.2}, {0, 0.6}})})};
  for (const Paths& s : shapes) {
    const auto ref = medial_axis(s, wide(1.5));
    const double len = total_length(ref);
    REQUIRE(len > 10);
    for (double deg : {17.0, 33.0, 45.0, 90.0, 123.0, 211.0}) {
      const auto axis = medial_axis(rotated(s, deg), wide(1.5));
      CHECK(axis.size() == ref.size());
      CHECK(total_length(axis) == Approx(len).epsilon(0.005));
    }
  }
}

TEST_CASE("a T junction keeps the longest continuation together", "[fabrication][medial_axis]") {
  // A bar 30 long, 1 thick, with a stem 1 thick and 10 long from its middle.
  const Paths t = union_({rect(0, 0, 30, 1), rect(14.5, 0.5, 15.5, 11)});
  const auto axis = medial_axis(t, wide(1.5));
  REQUIRE(axis.size() == 2);
  const double l0 = length_mm(axis[0]), l1 = length_mm(axis[1]);
  CHECK(std::max(l0, l1) == Approx(29.0).margin(0.3));  // the bar, through the junction
  // The stem, from half a width short of its end (y = 10.5) to the junction, the point of the
  // bar's axis equidistant from the bar's bottom and the stem's inner corners (y = 0.625).
  CHECK(std::min(l0, l1) == Approx(10.5 - 0.625).margin(0.05));
}

TEST_CASE("short spurs are pruned and long branches kept", "[fabrication][medial_axis]") {
  // A strip 1 thick with a stub 1 wide and 0.45 tall on its side: a branch from the junction
  // (y = 0.625) to half a width short of the stub's end (y = 0.95), 0.325 long.
  const Paths stub = union_({rect(0, 0, 30, 1), rect(10, 0.9, 11, 1.45)});
  MedialAxisParams keep = wide(1.5);
  keep.min_length_mm = 0.01;
  CHECK(medial_axis(stub, keep).size() >= 2);
  const auto pruned = medial_axis(stub, wide(1.5));
  REQUIRE(pruned.size() == 1);
  CHECK(length_mm(pruned[0]) == Approx(29.0).margin(0.3));
  // Stubs on both sides, staggered: two junctions 0.2 apart, each with a 0.43 spur. Unpruned,
  // each half of the strip would continue into the longer of its junction's spur and the link.
  const Paths staggered =
      union_({rect(0, 0, 30, 1), rect(10, 0.9, 11, 1.55), rect(10.15, -0.55, 11.15, 0.1)});
  const auto through = medial_axis(staggered, wide(1.5));
  REQUIRE(through.size() == 1);
  CHECK(length_mm(through[0]) == Approx(29.0).margin(0.3));
}

TEST_CASE("a blunt point is extended to half a width short of its tip and a sharp one followed into it",
          "[fabrication][medial_axis]") {
  // A strip 1.2 thick ending in an 80° point: the bisectors of its sides are corner bisectors
  // (dropped), and the axis is extended from where they meet it.
  const double blunt = 20 + 0.6 / std::tan(40 * M_PI / 180);
  const auto axis =
      medial_axis(union_({poly({{0, 0}, {20, 0}, {blunt, 0.6}, {20, 1.2}, {0, 1.2}})}), wide(2.0));
  REQUIRE(axis.size() == 1);
  double max_x = 0;
  for (const Vec2& p : axis[0].points) max_x = std::max(max_x, p.x);
  CHECK(max_x == Approx(blunt - 0.6).margin(0.05));
  // A 60° point is a thin wall narrowing to nothing: followed while at least min_width thick,
  // then extended to half min_width short of the tip.
  const double sharp = 20 + 0.6 * std::sqrt(3.0);
  const auto axis60 =
      medial_axis(union_({poly({{0, 0}, {20, 0}, {sharp, 0.6}, {20, 1.2}, {0, 1.2}})}), wide(2.0));
  REQUIRE(axis60.size() == 1);
  max_x = 0;
  for (const Vec2& p : axis60[0].points) max_x = std::max(max_x, p.x);
  CHECK(max_x == Approx(sharp - 0.05).margin(0.02));
  CHECK(*std::min_element(axis60[0].width_mm.begin(), axis60[0].width_mm.end()) == Approx(0.1));
  // A sharp wedge (1 wide at its base, 20 long): the same, along its whole length.
  const auto wedge = medial_axis(union_({poly({{0, 0}, {20, 0.5}, {0, 1}})}), wide(2.0));
  REQUIRE(wedge.size() == 1);
  double far = 0;
  for (const Vec2& p : wedge[0].points) far = std::max(far, p.x);
  CHECK(far > 19.5);
  const auto& w = wedge[0].width_mm;
  CHECK(std::abs(w.front() - w.back()) > 0.6);
}

TEST_CASE("a pinch thinner than min_width splits the axis and is not bridged", "[fabrication][medial_axis]") {
  // A strip 0.6 thick pinched at x = 10 by two V notches to a gap of 0.06.
  const Paths pinched = union_({poly({{0, 0},
                                      {9.5, 0},
                                      {10, 0.27},
                                      {10.5, 0},
                                      {20, 0},
                                      {20, 0.6},
                                      {10.5, 0.6},
                                      {10, 0.33},
                                      {9.5, 0.6},
                                      {0, 0.6}})});
  const auto axis = medial_axis(pinched, MedialAxisParams{});
  REQUIRE(axis.size() == 2);
  for (const auto& a : axis) {
    double lo = 1e9, hi = -1e9;
    for (const Vec2& p : a.points) {
      lo = std::min(lo, p.x);
      hi = std::max(hi, p.x);
    }
    CHECK((hi < 10 || lo > 10));  // each stays on its side of the pinch
    CHECK(hi - lo > 9);           // and reaches into the notch
  }
}

TEST_CASE("a wiggly 100 mm fin gives one chain end to end", "[fabrication][medial_axis]") {
  const Paths fin = wiggly_fin();
  REQUIRE(fin.size() == 1);
  REQUIRE(fin[0].size() > 1900);
  const auto axis = medial_axis(fin, wide(2.0));
  REQUIRE(axis.size() == 1);
  CHECK(length_mm(axis[0]) == Approx(100 - 1.2).margin(0.6));
  for (double w : axis[0].width_mm) CHECK(w == Approx(1.2).margin(0.11));
}

TEST_CASE("a region far from the origin or hundreds of metres wide keeps its axes",
          "[fabrication][medial_axis]") {
  // 1600 mm between two strips, far from the origin.
  const Paths far = union_({rect(-700, 300, -660, 301), rect(860, -400, 900, -399)});
  const auto axis = medial_axis(far, wide(1.5));
  REQUIRE(axis.size() == 2);
  for (const auto& a : axis) {
    CHECK(length_mm(a) == Approx(39.0).margin(0.05));
    for (double w : a.width_mm) CHECK(w == Approx(1.0).margin(0.001));
  }
  // 200 m: more than 2^30 units of 0.1 µm, so the Voronoi input is coarsened (to 0.19 µm).
  const Paths huge = union_({rect(0, 0, 40, 1), rect(200000, 5, 200040, 6)});
  const auto axis_huge = medial_axis(huge, wide(1.5));
  REQUIRE(axis_huge.size() == 2);
  for (const auto& a : axis_huge) {
    CHECK(length_mm(a) == Approx(39.0).margin(0.05));
    for (double w : a.width_mm) CHECK(w == Approx(1.0).margin(0.001));
  }
}

TEST_CASE("empty or contradictory input gives nothing", "[fabrication][medial_axis]") {
  CHECK(medial_axis({}, MedialAxisParams{}).empty());
  MedialAxisParams bad;
  bad.max_width_mm = 0.05;
  CHECK(medial_axis(union_({rect(0, 0, 40, 0.5)}), bad).empty());
}

TEST_CASE("on random scenes the axis stays inside with widths twice the distance to the boundary",
          "[fabrication][medial_axis]") {
  std::mt19937 rng(20240611);
  MedialAxisParams params;
  params.max_width_mm = 1.3;
  int chains = 0;
  for (int scene = 0; scene < 60; ++scene) {
    const Paths area = random_scene(rng);
    const auto axis = medial_axis(area, params);
    for (const auto& a : axis) {
      ++chains;
      REQUIRE(a.points.size() == a.width_mm.size());
      REQUIRE(a.points.size() >= 2);
      CHECK(length_mm(a) >= params.min_length_mm * 0.999);
      for (std::size_t i = 0; i < a.points.size(); ++i) {
        const Vec2 p = a.points[i];
        const double d = distance_to_boundary(area, p);
        CHECK((contains(area, p) || d < 1e-4));
        CHECK(a.width_mm[i] >= params.min_width_mm);
        CHECK(a.width_mm[i] <= params.max_width_mm);
        // The end points of open chains are moved out towards the boundary with the end's width.
        if (!a.closed && (i == 0 || i + 1 == a.points.size())) continue;
        const double expected = std::clamp(2 * d, params.min_width_mm, params.max_width_mm);
        CHECK(a.width_mm[i] == Approx(expected).margin(3 * params.resolution_mm));
      }
    }
  }
  CHECK(chains > 60);
}
