// Print-time estimate: analytic trapezoids, per-axis limits, classic-jerk junctions, dwell and
// homing, E bookkeeping, limit commands, layer counting, per-line times and parse errors.

#include <catch2/catch.hpp>

#include <chrono>
#include <cmath>
#include <numbers>
#include <string>

#include <moldcell/fabrication/gcode_estimate.hpp>

using namespace moldcell;
using fabrication::estimate_gcode;
using fabrication::EstimateParams;
using fabrication::GcodeEstimate;

namespace {

/// A printer whose only active limits are the 1000 mm/s² print/travel acceleration: axis limits far
/// away, no jerk (so moves start and end at rest).
core::PrinterProfile open_printer() {
  core::PrinterProfile p;
  p.max_speed_x_mm_s = p.max_speed_y_mm_s = p.max_speed_z_mm_s = p.max_speed_e_mm_s = 1000;
  p.max_accel_x_mm_s2 = p.max_accel_y_mm_s2 = p.max_accel_z_mm_s2 = p.max_accel_e_mm_s2 = 100000;
  p.print_accel_mm_s2 = p.travel_accel_mm_s2 = 1000;
  p.jerk_xy_mm_s = p.jerk_z_mm_s = p.jerk_e_mm_s = 0;
  return p;
}

/// Time of a move of length d reaching cruise speed v under acceleration a, entered at v0 and left
/// at v1 (the textbook trapezoid; requires that v is reached).
double trapezoid_s(double d, double v, double a, double v0 = 0, double v1 = 0) {
  const double d_acc = (v * v - v0 * v0) / (2 * a), d_dec = (v * v - v1 * v1) / (2 * a);
  if (d_acc + d_dec > d) FAIL("trapezoid_s: the cruise speed is not reached");
  return (v - v0) / a + (d - d_acc - d_dec) / v + (v - v1) / a;
}

GcodeEstimate run(const std::string& gcode, const core::PrinterProfile& printer = open_printer(),
                  const EstimateParams& params = {}) {
  auto r = estimate_gcode(gcode, printer, params);
  if (!r) FAIL(r.error().message);
  return *r;
}

}  // namespace

TEST_CASE("a long move from rest to rest is the trapezoid", "[fabrication][gcode_estimate]") {
  // 100 mm at 100 mm/s, 1000 mm/s²: 0.1 s up, 90 mm cruise, 0.1 s down.
  const auto e = run("G1 X100 F6000\n");
  CHECK(e.time_s == Approx(1.1).epsilon(1e-9));
  CHECK(e.time_s == Approx(trapezoid_s(100, 100, 1000)).epsilon(1e-9));
  CHECK(e.lines == 1);

  SECTION("with jerk the move starts and ends at the jerk speed") {
    auto p = open_printer();
    p.jerk_xy_mm_s = 10;
    CHECK(run("G1 X100 F6000\n", p).time_s == Approx(trapezoid_s(100, 100, 1000, 10, 10)).epsilon(1e-9));
  }
  SECTION("a diagonal move: the speed is along the path, not per axis") {
    CHECK(run("G1 X60 Y80 F6000\n").time_s == Approx(1.1).epsilon(1e-9));
  }
  SECTION("inches (G20) scale lengths and F") {
    // 1 inch at 60 in/min = 25.4 mm at 25.4 mm/s.
    CHECK(run("G20\nG1 X1 F60\n").time_s == Approx(trapezoid_s(25.4, 25.4, 1000)).epsilon(1e-9));
  }
}

TEST_CASE("a short move never reaches cruise speed (triangle)", "[fabrication][gcode_estimate]") {
  // 2 mm at 1000 mm/s²: peak sqrt(a·d) = 44.7 mm/s < 100, t = 2·sqrt(d/a).
  const auto e = run("G1 X2 F6000\n");
  CHECK(e.time_s == Approx(2 * std::sqrt(2.0 / 1000)).epsilon(1e-9));
  CHECK(e.time_s > 2.0 / 100);  // slower than the commanded speed throughout
}

TEST_CASE("per-axis speed and acceleration limits", "[fabrication][gcode_estimate]") {
  auto p = open_printer();
  p.max_speed_z_mm_s = 5;
  SECTION("a Z move is limited by max_speed_z") {
    CHECK(run("G1 Z10 F6000\n", p).time_s == Approx(trapezoid_s(10, 5, 1000)).epsilon(1e-9));
  }
  SECTION("and by max_accel_z") {
    p.max_accel_z_mm_s2 = 100;
    CHECK(run("G1 Z10 F6000\n", p).time_s == Approx(trapezoid_s(10, 5, 100)).epsilon(1e-9));
  }
  SECTION("a diagonal XZ move: Z's share limits the whole move") {
    // 30 mm in X, 40 mm in Z: Z gets 4/5 of the speed, so the path speed is 5 / 0.8 = 6.25 mm/s.
    CHECK(run("G1 X30 Z40 F6000\n", p).time_s == Approx(trapezoid_s(50, 6.25, 1000)).epsilon(1e-9));
  }
  SECTION("a retraction uses the E limits and the retract acceleration") {
    p.max_speed_e_mm_s = 40;
    // F3000 = 50 mm/s, cut to 40 by E; M204 R500 (under max_accel_e).
    CHECK(run("M204 R500\nG1 E-5 F3000\n", p).time_s == Approx(trapezoid_s(5, 40, 500)).epsilon(1e-9));
  }
}

TEST_CASE("junction speeds of a square follow the classic jerk", "[fabrication][gcode_estimate]") {
  const std::string square = "G1 X50 F6000\nG1 Y50\nG1 X0\nG1 Y0\n";
  // A 90° corner at 100 mm/s: the axis that stops and the one that starts may each jump by the
  // jerk, so every corner (and the start and the end) is taken at exactly the jerk speed.
  auto p = open_printer();
  p.jerk_xy_mm_s = 10;
  EstimateParams params;
  params.per_line = true;
  const auto e = run(square, p, params);
  const double side = trapezoid_s(50, 100, 1000, 10, 10);
  CHECK(e.time_s == Approx(4 * side).epsilon(1e-9));
  REQUIRE(e.line_end_s.size() == 4);
  CHECK(e.line_end_s[0] == Approx(side).epsilon(1e-9));
  CHECK(e.line_end_s[1] - e.line_end_s[0] == Approx(side).epsilon(1e-9));

  SECTION("without jerk every corner is a full stop") {
    CHECK(run(square).time_s == Approx(4 * trapezoid_s(50, 100, 1000)).epsilon(1e-9));
  }
  SECTION("M205 X sets the XY jerk") {
    CHECK(run("M205 X10\n" + square).time_s == Approx(4 * side).epsilon(1e-9));
  }
  SECTION("collinear moves do not slow down at their junction") {
    CHECK(run("G1 X50 F6000\nG1 X100\n").time_s == Approx(1.1).epsilon(1e-9));
  }
  SECTION("look-ahead over many tiny segments (beyond one planning window)") {
    std::string s = "G1 F6000\n";
    for (int i = 1; i <= 1000; ++i) s += "G1 X" + std::to_string(i * 0.1) + "\n";
    CHECK(run(s).time_s == Approx(1.1).epsilon(1e-6));
  }
  SECTION("a reversal stops the axis") {
    // There and back: the junction is a full stop whatever the jerk (100 mm/s change > 10).
    CHECK(run("G1 X50 F6000\nG1 X0\n", p).time_s == Approx(2 * side).epsilon(1e-9));
  }
}

TEST_CASE("dwell and homing add their time", "[fabrication][gcode_estimate]") {
  const double move = run("G1 X100 F6000\n").time_s;
  CHECK(run("G1 X100 F6000\nG4 P500\n").time_s == Approx(move + 0.5).epsilon(1e-9));
  CHECK(run("G4 S1.5\n").time_s == Approx(1.5).epsilon(1e-12));
  EstimateParams params;
  params.homing_s = 7.5;
  CHECK(run("G28\n", open_printer(), params).time_s == Approx(7.5).epsilon(1e-12));
  // G28 X homes X to 0, so the second move is 100 mm again.
  CHECK(run("G1 X100 F6000\nG28 X\nG1 X100\n", open_printer(), params).time_s ==
        Approx(2 * move + 7.5).epsilon(1e-9));
  // Heating waits cost nothing.
  CHECK(run("M109 S215\nM190 S60\n").time_s == 0);
}

TEST_CASE("filament: relative and absolute E agree, G92 resets", "[fabrication][gcode_estimate]") {
  const auto absolute = run("M82\nG1 X10 E1 F1200\nG1 X20 E2\nG1 E1.2 F2100\nG1 E2\nG1 X30 E3 F1200\n");
  const auto relative = run("M83\nG1 X10 E1 F1200\nG1 X20 E1\nG1 E-0.8 F2100\nG1 E0.8\nG1 X30 E1 F1200\n");
  CHECK(absolute.filament_mm == Approx(3).epsilon(1e-12));
  CHECK(relative.filament_mm == Approx(3).epsilon(1e-12));
  CHECK(absolute.time_s == Approx(relative.time_s).epsilon(1e-12));
  // G91 makes E relative too, as in Marlin.
  CHECK(run("M82\nG91\nG1 X10 E1 F1200\nG1 X10 E1\n").filament_mm == Approx(2).epsilon(1e-12));

  CHECK(run("G1 X10 E5 F1200\nG1 X20 E5\n").filament_mm == Approx(5).epsilon(1e-12));
  CHECK(run("G1 X10 E5 F1200\nG92 E0\nG1 X20 E5\n").filament_mm == Approx(10).epsilon(1e-12));
  // G92 X: later absolute moves are measured from the new origin (X50 goes on 50 mm forward, where
  // without the G92 it would reverse).
  CHECK(run("G1 X100 F6000\nG92 X0\nG1 X50\n").time_s == Approx(trapezoid_s(150, 100, 1000)).epsilon(1e-9));
}

TEST_CASE("M201 M203 M204 M220 change the result", "[fabrication][gcode_estimate]") {
  const std::string travel = "G1 X100 F6000\n";
  const std::string print = "G1 X100 E5 F6000\n";
  CHECK(run("M203 X50\n" + travel).time_s == Approx(trapezoid_s(100, 50, 1000)).epsilon(1e-9));
  CHECK(run("M201 X200\n" + travel).time_s == Approx(trapezoid_s(100, 100, 200)).epsilon(1e-9));
  // P is the printing acceleration (moves with E), T the travel one.
  CHECK(run("M204 P500\n" + print).time_s == Approx(trapezoid_s(100, 100, 500)).epsilon(1e-9));
  CHECK(run("M204 P500\n" + travel).time_s == Approx(1.1).epsilon(1e-9));
  CHECK(run("M204 T500\n" + travel).time_s == Approx(trapezoid_s(100, 100, 500)).epsilon(1e-9));
  CHECK(run("M204 S500\n" + travel).time_s == Approx(trapezoid_s(100, 100, 500)).epsilon(1e-9));
  // The profile's own print acceleration is the starting value.
  auto p = open_printer();
  p.print_accel_mm_s2 = 250;
  CHECK(run(print, p).time_s == Approx(trapezoid_s(100, 100, 250)).epsilon(1e-9));
  CHECK(run(travel, p).time_s == Approx(1.1).epsilon(1e-9));
  // M220 scales the feed rate.
  CHECK(run("M220 S50\n" + travel).time_s == Approx(trapezoid_s(100, 50, 1000)).epsilon(1e-9));
}

TEST_CASE("arcs are run as one-millimetre chords", "[fabrication][gcode_estimate]") {
  // At 10 mm/s no chord corner exceeds a 10 mm/s jerk and no axis exceeds its jerk, so the move
  // runs at constant speed: the chord length over the speed, 62 chords for a full circle of
  // radius 10 (62.8 mm).
  auto p = open_printer();
  p.jerk_xy_mm_s = 10;
  p.jerk_e_mm_s = 1;  // above the arc's 0.8 mm/s E speed
  const double chord = 20 * std::sin(std::numbers::pi / 62);
  const auto full = run("G1 X10 Y0 F600\nG4 P0\nG2 X10 Y0 I-10 J0 E5\n", p);
  CHECK(full.time_s - run("G1 X10 Y0 F600\n", p).time_s == Approx(62 * chord / 10).epsilon(1e-9));
  CHECK(full.filament_mm == Approx(5).epsilon(1e-12));
  // A half circle by R: 31 chords of the same length.
  CHECK(run("G3 X20 Y0 R10 F600\n", p).time_s == Approx(31 * chord / 10).epsilon(1e-9));
}

TEST_CASE("layers are counted by tag, else by extrusion heights", "[fabrication][gcode_estimate]") {
  CHECK(
      run(";LAYER_CHANGE\nG1 Z0.2 X1 E1\n;LAYER_CHANGE\r\n;LAYER_CHANGE_NOT\n; LAYER_CHANGE\n;LAYER_CHANGE\n")
          .layer_count == 3);
  // No tags: Z 0.2, 0.4, 0.6 extruded (0.6 twice); Z 1.0 is a travel and Z 0.8 only a retraction.
  CHECK(run("G1 Z0.2\nG1 X10 E1 F1200\nG1 Z0.4\nG1 X0 E2\nG1 Z0.6\nG1 X10 E3\nG1 Y10 E4\n"
            "G1 Z0.8\nG1 E3\nG1 Z1.0\nG1 X0\n")
            .layer_count == 3);
}

TEST_CASE("per-line times are non-decreasing and end at the total", "[fabrication][gcode_estimate]") {
  EstimateParams params;
  params.per_line = true;
  auto p = open_printer();
  p.jerk_xy_mm_s = 8;
  const std::string g =
      "; start\nG28\nG1 Z0.2 F720\nG1 X10 Y10 F6000\nG1 X50 E2 F1800\nG4 P500\nG1 Y50 E4\n"
      "M117 text 1.2.3 is not parsed\nG1 X10 E6\nG1 E5 F2100\n\nG1 X80 Y80 F9000\nM400\nG1 E6";
  const auto e = run(g, p, params);
  REQUIRE(e.lines == 14);
  REQUIRE(e.line_end_s.size() == e.lines);
  for (std::size_t i = 1; i < e.line_end_s.size(); ++i) CHECK(e.line_end_s[i] >= e.line_end_s[i - 1]);
  CHECK(e.line_end_s.front() == 0);
  CHECK(e.line_end_s[1] == Approx(params.homing_s));
  CHECK(e.line_end_s[5] - e.line_end_s[4] == Approx(0.5).epsilon(1e-9));  // the G4 line
  CHECK(e.line_end_s.back() == Approx(e.time_s).epsilon(1e-12));
  CHECK(e.time_s > params.homing_s + 0.5);
}

TEST_CASE("line syntax: numbers, line numbers, checksums, comments", "[fabrication][gcode_estimate]") {
  const double t = run("G1 X100 F6000\n").time_s;
  CHECK(run("N10 G1 X100 F6000*71\n").time_s == Approx(t).epsilon(1e-12));
  CHECK(run("G1 X100 (inline) F6000 ; comment X500\n").time_s == Approx(t).epsilon(1e-12));
  CHECK(run("G1X100F6000\r\n").time_s == Approx(t).epsilon(1e-12));
  CHECK(run("g1 x100 f6000\n").time_s == Approx(t).epsilon(1e-12));
  CHECK(run("G1 X+100.000 F6000.\n").time_s == Approx(t).epsilon(1e-12));
  CHECK(run("M83\nG1 X1 E.2 F600\nG1 X2 E-.05\n").filament_mm == Approx(0.15).epsilon(1e-12));
  CHECK(run("M83\nG1 X1 E0.1234567890123456789 F600\n").filament_mm == Approx(0.1234567890123456789));
  // Commands that are not ours are skipped whatever their text.
  CHECK(run("M862.3 P \"MK3S\"\nM117 1.2.3\nT0\nG29.1 X1.2.3\n").time_s == 0);
  CHECK(run("").lines == 0);
  CHECK(run("G1 X1\nG1 X2").lines == 2);
}

TEST_CASE("a bad number is a Parse error naming the line", "[fabrication][gcode_estimate]") {
  const auto p = open_printer();
  auto check_error = [&](const std::string& g, const std::string& message) {
    auto r = estimate_gcode(g, p);
    REQUIRE_FALSE(r);
    CHECK(r.error().code == core::ErrorCode::Parse);
    CHECK_THAT(r.error().message, Catch::StartsWith(message));
  };
  check_error("G1 X1\n; fine\nG1 X1.2.3 Y4\n", "line 3: cannot read 'X1.2.3'");
  check_error("G1 X-\n", "line 1: cannot read 'X-'");
  check_error("G1 X1e-3\n", "line 1: cannot read 'X1e-3'");
  check_error("G1 X1,5\n", "line 1: cannot read 'X1,5'");
  check_error("M204 P1000\nM204 S--5\n", "line 2: cannot read 'S--5'");
  check_error("G1 X 10\n", "line 1: cannot read '10'");
}

TEST_CASE("a million-line program is estimated", "[fabrication][gcode_estimate]") {
  // Alternating X and Y moves: with no jerk every 90° corner is a full stop, so the total is the
  // sum of independent trapezoids (or triangles, below v²/a = 1.6 mm) at 40 mm/s and 1000 mm/s².
  auto rest_to_rest_s = [](double d, double v, double a) {
    return d >= v * v / a ? trapezoid_s(d, v, a) : 2 * std::sqrt(d / a);
  };
  std::string g = "M83\nG1 Z0.2 F720\n;LAYER_CHANGE\n";
  double expected_s = rest_to_rest_s(0.2, 12, 1000);
  constexpr int kMoves = 1000000 - 3;
  g.reserve(static_cast<std::size_t>(kMoves) * 32);
  double x = 0, y = 0;
  for (int i = 0; i < kMoves; ++i) {
    const double target = 10 + (i % 7) + 0.125;
    double& axis = i % 2 == 0 ? x : y;
    expected_s += rest_to_rest_s(std::abs(target - axis), 40, 1000);
    axis = target;
    g += (i % 2 == 0) ? "G1 X" : "G1 Y";
    g += std::to_string(10 + (i % 7)) + ".125 E0.03125 F2400\n";
  }
  EstimateParams params;
  params.per_line = true;
  const auto start = std::chrono::steady_clock::now();
  const auto e = run(g, open_printer(), params);
  const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  INFO("throughput: " << e.lines / secs / 1e6 << " million lines/s");
  CHECK(e.lines == 1000000);
  CHECK(e.line_end_s.size() == e.lines);
  CHECK(e.filament_mm == Approx(kMoves * 0.03125).epsilon(1e-9));
  CHECK(e.layer_count == 1);
  CHECK(e.time_s == Approx(expected_s).epsilon(1e-9));
  CHECK(e.line_end_s[500000] > 0.45 * e.time_s);
  CHECK(e.line_end_s.back() == Approx(e.time_s).epsilon(1e-12));
}
