#include <catch2/catch.hpp>

#include <moldcell/sim/motion.hpp>

using namespace moldcell;
using namespace moldcell::sim;

TEST_CASE("trapezoid durations match the closed forms", "[sim][motion]") {
  // 100 mm at 50 mm/s, 1000 mm/s², from and to rest: 2 × 0.05 s ramps over 1.25 mm each.
  CHECK(trapezoid_time_s(100, 0, 50, 0, 1000) == Approx(0.1 + (100 - 2.5) / 50));
  // Too short to reach the cruise speed: a triangle with peak sqrt(a·L).
  CHECK(trapezoid_time_s(1, 0, 100, 0, 1000) == Approx(2 * std::sqrt(1000 * 1.0) / 1000));
  // Entered and left at the cruise speed: plain distance over speed.
  CHECK(trapezoid_time_s(10, 20, 20, 20, 500) == Approx(0.5));
  CHECK(trapezoid_time_s(0, 0, 10, 0, 100) == 0);
}

TEST_CASE("the planner applies axis limits and classic jerk", "[sim][motion]") {
  core::PrinterProfile pr;
  Planner planner(MotionLimits::from_profile(pr));
  // 100 mm along X at 500 mm/s: limited to max_speed_x (200).
  REQUIRE(planner.push({100, 0, 0, 0}, 500));
  // A move along Z is limited to Z's speed and acceleration.
  REQUIRE(planner.push({0, 0, 5, 0}, 100));
  REQUIRE_FALSE(planner.push({0, 0, 0, 0}, 100));
  const Block x = planner.pop();
  CHECK(x.nominal_mm_s == Approx(200));
  CHECK(x.accel_mm_s2 == Approx(pr.travel_accel_mm_s2));
  // From rest the X move may start at the X jerk only.
  CHECK(x.entry_mm_s == Approx(pr.jerk_xy_mm_s));
  // The corner X→Z: X must stop to within its jerk and Z start within its own.
  CHECK(x.exit_mm_s <= pr.jerk_z_mm_s + 1e-9);
  const Block z = planner.pop();
  CHECK(z.nominal_mm_s == Approx(pr.max_speed_z_mm_s));
  CHECK(z.accel_mm_s2 == Approx(pr.max_accel_z_mm_s2));
  CHECK(z.exit_mm_s == Approx(kMinimumPlannerSpeed));
  CHECK(planner.empty());
}

TEST_CASE("collinear segments keep their speed through the junction", "[sim][motion]") {
  core::PrinterProfile pr;
  Planner planner(MotionLimits::from_profile(pr));
  for (int i = 0; i < 10; ++i) REQUIRE(planner.push({10, 0, 0, 0}, 50));
  const Block first = planner.pop();
  const Block second = planner.pop();
  // 10 mm at 1000 mm/s² reaches 50 mm/s, and a straight junction needs no slow-down.
  CHECK(first.exit_mm_s == Approx(50));
  CHECK(second.entry_mm_s == Approx(50));
  CHECK(second.duration_s == Approx(10.0 / 50));
}
