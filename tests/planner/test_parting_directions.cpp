// Parting directions: the grid search and its local refinement.

#include <algorithm>
#include <cmath>
#include <numbers>

#include <catch2/catch.hpp>

#include <moldcell/core/progress.hpp>
#include <moldcell/planner/parting_directions.hpp>

#include "planner_fixtures.hpp"

using namespace moldcell;
using namespace moldcell::planner;

namespace {

double angle_deg(const core::Vec3& a, const core::Vec3& b) {
  return std::acos(std::clamp(core::dot(core::normalized(a), core::normalized(b)), -1.0, 1.0)) * 180 /
         std::numbers::pi;
}

// Rodrigues' rotation about the unit `axis`.
core::Vec3 rotate(const core::Vec3& v, const core::Vec3& axis, double angle_deg) {
  const double a = angle_deg * std::numbers::pi / 180;
  return v * std::cos(a) + core::cross(axis, v) * std::sin(a) +
         axis * (core::dot(axis, v) * (1 - std::cos(a)));
}

PartingDirections directions(const core::Mesh& mesh, bool refine, PartingDirectionParams params = {}) {
  core::NullProgress none;
  params.refine = refine;
  auto d = parting_directions(mesh, params, none);
  REQUIRE(d.has_value());
  return *d;
}

}  // namespace

TEST_CASE("the refined pair lies on a torus's axis where the grid's pair is off it",
          "[planner][directions]") {
  // The torus's axis is z in the file, 7.2° from the nearest grid direction; rotated by 37° about
  // (1, 2, 0) it is 8° from the nearest one. Both pairs hide nothing: the hidden area is flat
  // around the axis, and the tie-break (seeing M head-on) takes the refinement onto it.
  const core::Vec3 about = core::normalized(core::Vec3{1, 2, 0});
  for (const double turn : {0.0, 37.0}) {
    INFO("torus turned by " << turn << "°");
    core::Mesh torus = testing::load_model("procedural/torus.stl");
    for (auto& v : torus.vertices) v = rotate(v, about, turn);
    const core::Vec3 axis = rotate({0, 0, 1}, about, turn);
    double nearest_grid = 180;
    for (const auto& g : direction_grid(PartingDirectionParams{}.direction_samples))
      nearest_grid = std::min({nearest_grid, angle_deg(g, axis), angle_deg(g, axis * -1.0)});
    REQUIRE(nearest_grid > 5);

    const auto coarse = directions(torus, false);
    const auto fine = directions(torus, true);
    auto off_axis = [&](const PartingDirections& d) {
      return std::max(std::min(angle_deg(d.d1, axis), angle_deg(d.d1, axis * -1.0)),
                      std::min(angle_deg(d.d2, axis), angle_deg(d.d2, axis * -1.0)));
    };
    INFO("grid pair " << off_axis(coarse) << "° off the axis, refined " << off_axis(fine) << "° after "
                      << fine.refine_evaluations << " evaluations");
    CHECK(off_axis(coarse) >= nearest_grid - 1e-9);
    CHECK(off_axis(fine) < 1.0);
    CHECK(core::dot(fine.d1, fine.d2) < -0.999);  // on opposite sides
    CHECK(fine.hidden_fraction_pair <= coarse.hidden_fraction_pair + 1e-12);
    CHECK(fine.facing_fraction_pair > coarse.facing_fraction_pair);
    CHECK(coarse.refine_evaluations == 0);
    CHECK(fine.refine_evaluations > 0);
  }
}

TEST_CASE("the refinement hides no more than the grid's pair and keeps the least pair angle",
          "[planner][directions]") {
  const core::Mesh knot = testing::load_model("procedural/trefoil_knot_tube.stl");
  PartingDirectionParams params;
  params.direction_samples = 64;
  params.visibility_samples = 3000;
  for (const double least : {90.0, 150.0}) {
    INFO("min_pair_angle_deg " << least);
    params.min_pair_angle_deg = least;
    const auto coarse = directions(knot, false, params);
    const auto fine = directions(knot, true, params);
    CHECK(angle_deg(fine.d1, fine.d2) >= least - 1e-6);
    CHECK(core::norm(fine.d1) == Approx(1));
    CHECK(core::norm(fine.d2) == Approx(1));
    CHECK(fine.hidden_fraction_pair <= coarse.hidden_fraction_pair + 1e-12);
    CHECK(fine.hidden_fraction_pair <= std::min(fine.hidden_fraction_d1, fine.hidden_fraction_d2) + 1e-12);
    CHECK(fine.facing_fraction_pair > 0);
    CHECK(fine.facing_fraction_pair <= 1);
  }
}
