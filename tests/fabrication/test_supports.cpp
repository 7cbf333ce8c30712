// Support areas (supports.hpp) on stacks of layers built in code: a T, leaning walls, a ledge
// over a lower block, tiny islands; checked by areas, clearances and where columns stop.

#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>
#include <numbers>
#include <vector>

#include <moldcell/core/progress.hpp>

#include "clipper_util.hpp"
#include "supports.hpp"

using namespace moldcell;
using namespace moldcell::fabrication;

namespace {

constexpr double kH = 0.2;

Path rect(double x0, double y0, double x1, double y1) {
  return to_path({{x0, y0}, {x1, y0}, {x1, y1}, {x0, y1}});
}

Path disc(double cx, double cy, double r, int segments = 256) {
  Polyline p;
  for (int k = 0; k < segments; ++k) {
    const double a = 2 * std::numbers::pi * k / segments;
    p.push_back({cx + r * std::cos(a), cy + r * std::sin(a)});
  }
  return to_path(p);
}

struct Stack {
  std::vector<Paths> slices;
  std::vector<double> z;
  std::vector<double> h;
  explicit Stack(std::size_t n) : slices(n), z(n), h(n, kH) {
    for (std::size_t i = 0; i < n; ++i) z[i] = kH * static_cast<double>(i + 1);
  }
  void add(std::size_t from, std::size_t to, const Path& p) {
    for (std::size_t i = from; i < to; ++i) slices[i] = union_(slices[i], Paths{p});
  }
  SupportLayers supports(const SupportParams& params = {}) const {
    return generate_supports(slices, z, h, params);
  }
};

Paths all(const SupportLayers& s, std::size_t j) {
  return union_(s.base[j], s.interface[j]);
}
double area(const SupportLayers& s, std::size_t j) {
  return area_mm2(all(s, j));
}
double total_area(const SupportLayers& s) {
  double a = 0;
  for (std::size_t j = 0; j < s.base.size(); ++j) a += area(s, j);
  return a;
}
/// Base and interface of every layer are unions (no overlaps) and disjoint from each other:
/// their paths' signed areas add up to the area of their union.
bool disjoint_unions(const SupportLayers& s) {
  for (std::size_t j = 0; j < s.base.size(); ++j) {
    const double sum = area_mm2(s.base[j]) + area_mm2(s.interface[j]);
    if (std::abs(sum - area(s, j)) > 1e-6 * std::max(1.0, sum)) return false;
  }
  return true;
}
/// Support on layer j closer than (xy gap − 0.05 mm) to the part on that layer, mm².
double intrusion(const SupportLayers& s, const Stack& st, std::size_t j, double xy_gap) {
  return area_mm2(intersection(all(s, j), offset(st.slices[j], xy_gap - 0.05)));
}

// A 10×10 pillar up to 10 mm (layers 0..49) under a 30×30 slab (layers 50..59).
Stack t_shape() {
  Stack st(60);
  st.add(0, 50, rect(-5, -5, 5, 5));
  st.add(50, 60, rect(-15, -15, 15, 15));
  return st;
}

// A 10×10 square whose layer i is shifted by i · h · tan(lean) in x, 50 layers.
Stack leaning_wall(double lean_deg) {
  Stack st(50);
  const double step = kH * std::tan(lean_deg * std::numbers::pi / 180);
  for (std::size_t i = 0; i < 50; ++i) {
    const double x = step * static_cast<double>(i);
    st.add(i, i + 1, rect(x, 0, x + 10, 10));
  }
  return st;
}

}  // namespace

TEST_CASE("T shape is supported under the slab ring down to the bed", "[fabrication][supports]") {
  const Stack st = t_shape();
  const SupportParams p;  // 55°, z gap 1, xy gap 0.6, 2 interface layers
  const SupportLayers s = st.supports(p);
  REQUIRE(s.base.size() == 60);
  REQUIRE(s.interface.size() == 60);

  CHECK(s.overhang_area_mm2 == Approx(30.0 * 30 - 10 * 10).epsilon(0.01));
  // The ring minus the pillar grown by the xy gap, on every layer from the bed to the contact.
  const double column = 30.0 * 30 - 11.2 * 11.2;
  for (std::size_t j = 0; j <= 48; ++j) {
    INFO("layer " << j);
    CHECK(area(s, j) == Approx(column).epsilon(0.01));
    CHECK(intrusion(s, st, j, p.xy_gap_mm) < 1e-3);
    CHECK_FALSE(contains(all(s, j), {0, 0}));
    CHECK(contains(all(s, j), {10, 10}));
  }
  // The z gap layer under the slab and the slab's own layers carry nothing.
  for (std::size_t j = 49; j < 60; ++j) CHECK(area(s, j) == 0);
  // Interface at the top two layers of the column (47, 48), base below.
  CHECK(area_mm2(s.interface[48]) == Approx(column).epsilon(0.01));
  CHECK(area_mm2(s.interface[47]) == Approx(column).epsilon(0.01));
  CHECK(area_mm2(s.base[48]) < 1e-3);
  CHECK(area_mm2(s.base[47]) < 1e-3);
  CHECK(area_mm2(s.interface[46]) < 1e-3);
  CHECK(area_mm2(s.base[46]) == Approx(column).epsilon(0.01));
  CHECK(area_mm2(s.base[0]) == Approx(column).epsilon(0.01));
  CHECK(disjoint_unions(s));
}

TEST_CASE("T shape follows the z gap and interface parameters", "[fabrication][supports]") {
  const Stack st = t_shape();
  SupportParams p;
  SECTION("three gap layers, no interface, a wider clearance") {
    p.z_gap_layers = 3;
    p.interface_layers = 0;
    p.xy_gap_mm = 1.5;
    const SupportLayers s = st.supports(p);
    for (std::size_t j = 47; j < 60; ++j) CHECK(area(s, j) == 0);
    const double column = 30.0 * 30 - 13 * 13;
    CHECK(area(s, 46) == Approx(column).epsilon(0.01));
    CHECK(area(s, 0) == Approx(column).epsilon(0.01));
    CHECK(intrusion(s, st, 20, p.xy_gap_mm) < 1e-3);
    double interface = 0;
    for (const Paths& a : s.interface) interface += area_mm2(a);
    CHECK(interface == 0);
  }
  SECTION("no gap, three interface layers") {
    p.z_gap_layers = 0;
    p.interface_layers = 3;
    const SupportLayers s = st.supports(p);
    const double column = 30.0 * 30 - 11.2 * 11.2;
    for (std::size_t j = 47; j <= 49; ++j) CHECK(area_mm2(s.interface[j]) == Approx(column).epsilon(0.01));
    CHECK(area_mm2(s.interface[46]) < 1e-3);
    CHECK(area_mm2(s.base[46]) == Approx(column).epsilon(0.01));
    CHECK(area(s, 50) == 0);
  }
}

TEST_CASE("Walls leaning less than the support angle get none and steeper ones do",
          "[fabrication][supports]") {
  const SupportParams p;  // 55°: self-supported step 1.43 h
  SECTION("45 degrees") {
    const SupportLayers s = leaning_wall(45).supports(p);
    CHECK(s.overhang_area_mm2 == 0);
    CHECK(total_area(s) == 0);
  }
  SECTION("50 degrees") {
    const SupportLayers s = leaning_wall(50).supports(p);
    CHECK(s.overhang_area_mm2 == 0);
    CHECK(total_area(s) == 0);
  }
  SECTION("60 degrees") {
    const Stack st = leaning_wall(60);
    const SupportLayers s = st.supports(p);
    // The whole step of every layer above the first: 49 × h tan 60° × 10 mm.
    CHECK(s.overhang_area_mm2 == Approx(49 * kH * std::sqrt(3.0) * 10).epsilon(0.02));
    CHECK(area(s, 0) > 100);
    for (std::size_t j = 0; j < 50; ++j) CHECK(intrusion(s, st, j, p.xy_gap_mm) < 1e-3);
  }
  SECTION("70 degrees") {
    const Stack st = leaning_wall(70);
    const SupportLayers s = st.supports(p);
    const double step = kH * std::tan(70 * std::numbers::pi / 180);
    CHECK(s.overhang_area_mm2 == Approx(49 * step * 10).epsilon(0.02));
    // On the bed: from the first layer's edge + the gap out to under the top layer's edge.
    CHECK(area(s, 0) == Approx((49 * step - 0.6) * 10).epsilon(0.05));
    for (std::size_t j = 0; j < 50; ++j) CHECK(intrusion(s, st, j, p.xy_gap_mm) < 1e-3);
    // Nothing in the z gap under the top layer, nothing on it.
    CHECK(area(s, 48) == 0);
    CHECK(area(s, 49) == 0);
    // The sloping top of the support wedge is interface, the rest base, down to the bed.
    CHECK(area_mm2(s.interface[20]) > 0.5 * 10);
    CHECK(area_mm2(s.base[20]) > 50);
    CHECK(area_mm2(s.interface[0]) > 0.5 * 10);
    CHECK(disjoint_unions(s));
  }
  SECTION("a steep threshold, capped at one line width per layer") {
    // 75° allows a step of 0.75 mm at 0.2 mm layers; the cap, 0.45 mm, holds: a 60° wall
    // (0.35 mm) still needs none, a 70° wall (0.55 mm, no overlap with the line below) does.
    SupportParams steep = p;
    steep.angle_deg = 75;
    CHECK(leaning_wall(60).supports(steep).overhang_area_mm2 == 0);
    CHECK(leaning_wall(70).supports(steep).overhang_area_mm2 > 200);
    steep.line_width_mm = 0.8;
    CHECK(leaning_wall(70).supports(steep).overhang_area_mm2 == 0);
  }
}

TEST_CASE("A ceiling counts as unsupported beyond one line width even with a steep threshold",
          "[fabrication][supports]") {
  // At 85° the angle alone would call 2.3 mm of the T's 10 mm ring self-supported; the cap at
  // one line width keeps nearly all of it.
  SupportParams p;
  p.angle_deg = 85;
  const SupportLayers s = t_shape().supports(p);
  CHECK(s.overhang_area_mm2 == Approx(800).epsilon(0.01));
}

TEST_CASE("Support over a lower block rests on it, or is dropped when only the bed may carry it",
          "[fabrication][supports]") {
  // Pillar [-10,0]×[0,10] up to 12 mm carrying a ledge [0,10]×[0,10] from 10 mm (layer 50);
  // a block [2,8]×[2,8] up to 4 mm (layers 0..19) under the ledge.
  Stack st(60);
  st.add(0, 60, rect(-10, 0, 0, 10));
  st.add(50, 60, rect(0, 0, 10, 10));
  st.add(0, 20, rect(2, 2, 8, 8));
  const core::Vec2 over_block{5, 5};
  const core::Vec2 beside_block{9.5, 5};
  const core::Vec2 by_pillar{0.3, 5};

  SECTION("resting on the block, a z gap above its top") {
    const SupportParams p;
    const SupportLayers s = st.supports(p);
    CHECK(s.overhang_area_mm2 == Approx(100).epsilon(0.01));
    CHECK(contains(all(s, 48), over_block));
    CHECK(contains(all(s, 21), over_block));
    CHECK_FALSE(contains(all(s, 20), over_block));  // the gap above the block's top (layer 19)
    CHECK_FALSE(contains(all(s, 48), by_pillar));
    CHECK(area(s, 49) == 0);
    for (std::size_t j = 0; j <= 20; ++j) {
      INFO("layer " << j);
      CHECK(contains(all(s, j), beside_block));
      CHECK(intrusion(s, st, j, p.xy_gap_mm) < 1e-3);
    }
    // Beside the block: the ledge's overhang minus the pillar and the block, both grown.
    CHECK(area(s, 10) == Approx(9.4 * 10 - 7.2 * 7.2).epsilon(0.01));
    CHECK(area(s, 30) == Approx(9.4 * 10).epsilon(0.01));
    CHECK(disjoint_unions(s));
  }
  SECTION("build plate only") {
    SupportParams p;
    p.build_plate_only = true;
    const SupportLayers s = st.supports(p);
    CHECK(s.overhang_area_mm2 == Approx(100).epsilon(0.01));
    for (std::size_t j = 0; j < 60; ++j) {
      INFO("layer " << j);
      CHECK_FALSE(contains(all(s, j), over_block));
      CHECK(area_mm2(intersection(all(s, j), Paths{rect(1.45, 1.45, 8.55, 8.55)})) < 1e-3);
    }
    CHECK(contains(all(s, 30), beside_block));
    CHECK(area(s, 30) == Approx(9.4 * 10 - 7.2 * 7.2).epsilon(0.01));
    CHECK(area(s, 0) == Approx(9.4 * 10 - 7.2 * 7.2).epsilon(0.01));
  }
  SECTION("a block under the whole ledge leaves nothing for the bed") {
    st.add(0, 20, rect(0, 0, 10, 10));
    SupportParams p;
    CHECK(total_area(st.supports(p)) > 20 * 50);
    p.build_plate_only = true;
    const SupportLayers s = st.supports(p);
    CHECK(s.overhang_area_mm2 == Approx(100).epsilon(0.01));
    CHECK(total_area(s) == 0);
  }
}

TEST_CASE("Overhang islands under the minimum area get no support", "[fabrication][supports]") {
  Stack st(40);
  st.add(30, 40, rect(0, 0, 0.8, 0.8));  // a 0.64 mm² drip
  st.add(30, 40, rect(10, 0, 12, 2));    // a 4 mm² block in mid-air
  const SupportLayers s = st.supports();
  CHECK(s.overhang_area_mm2 == Approx(4).epsilon(0.01));
  for (std::size_t j = 0; j <= 26; ++j) CHECK(area(s, j) == Approx(4).epsilon(0.01));
  CHECK(area_mm2(s.interface[28]) == Approx(4).epsilon(0.01));
  CHECK(area(s, 29) == 0);
  for (std::size_t j = 0; j < 40; ++j) CHECK_FALSE(contains(all(s, j), {0.4, 0.4}));
  SupportParams p;
  p.min_area_mm2 = 0.5;
  CHECK(st.supports(p).overhang_area_mm2 == Approx(4.64).epsilon(0.01));
  p.min_area_mm2 = 5;
  CHECK(total_area(st.supports(p)) == 0);
}

TEST_CASE("Support generation is deterministic and honours cancellation", "[fabrication][supports]") {
  // A sphere of radius 20 on a thin stem, and a cantilevered arm: curved, many vertices.
  Stack st(200);
  for (std::size_t i = 0; i < 200; ++i) {
    const double z = kH * (static_cast<double>(i) + 0.5) - 20;
    if (std::abs(z) < 20) st.add(i, i + 1, disc(0, 0, std::sqrt(400 - z * z)));
    st.add(i, i + 1, disc(0, 0, 2, 32));
  }
  st.add(150, 160, rect(0, -3, 35, 3));
  const SupportLayers a = st.supports();
  const SupportLayers b = st.supports();
  CHECK(a.base == b.base);
  CHECK(a.interface == b.interface);
  CHECK(a.overhang_area_mm2 == b.overhang_area_mm2);
  CHECK(total_area(a) > 1000);
  CHECK(disjoint_unions(a));
  for (std::size_t j = 0; j < 200; ++j) {
    INFO("layer " << j);
    CHECK(intrusion(a, st, j, 0.6) < 1e-3);
  }

  core::CancelFlag cancel;
  cancel.cancel();
  const SupportLayers c = generate_supports(st.slices, st.z, st.h, {}, &cancel);
  CHECK(c.base.empty());
  CHECK(c.interface.empty());
}
