#include <catch2/catch.hpp>

#include <cmath>
#include <vector>

#include "clipper_util.hpp"
#include "infill.hpp"

using namespace moldcell::fabrication;
using moldcell::core::Vec2;

namespace {

constexpr double kPi = 3.14159265358979323846;

Path rect(double x0, double y0, double x1, double y1) {
  return to_path(Polyline{{x0, y0}, {x1, y0}, {x1, y1}, {x0, y1}});
}

Path circle(Vec2 c, double r, int n = 96) {
  Polyline p;
  for (int i = 0; i < n; ++i) {
    const double a = 2 * kPi * i / n;
    p.push_back({c.x + r * std::cos(a), c.y + r * std::sin(a)});
  }
  return to_path(p);
}

Paths rotated(const Paths& in, double deg) {
  const double a = deg * kPi / 180, c = std::cos(a), s = std::sin(a);
  Paths out;
  for (const auto& path : in) {
    Polyline p = to_polyline(path);
    for (auto& q : p) q = {c * q.x - s * q.y, s * q.x + c * q.y};
    out.push_back(to_path(p));
  }
  return union_(out);
}

Paths shifted(const Paths& in, Vec2 d) {
  Paths out;
  for (const auto& path : in) {
    Polyline p = to_polyline(path);
    for (auto& q : p) q += d;
    out.push_back(to_path(p));
  }
  return out;
}

double total_length(const std::vector<Polyline>& lines) {
  double s = 0;
  for (const auto& l : lines) s += length_mm(l);
  return s;
}

Vec2 dir_of(double deg) {
  return {std::cos(deg * kPi / 180), std::sin(deg * kPi / 180)};
}

/// Length of the segments parallel to `deg` (the lines proper, without connectors).
double parallel_length(const std::vector<Polyline>& lines, double deg) {
  const Vec2 d = dir_of(deg);
  double s = 0;
  for (const auto& l : lines)
    for (std::size_t i = 1; i < l.size(); ++i) {
      const Vec2 e = l[i] - l[i - 1];
      const double len = norm(e);
      if (len > 0 && std::abs(cross(d, e)) < 1e-6 * len) s += len;
    }
  return s;
}

std::size_t parallel_segments(const std::vector<Polyline>& lines, double deg) {
  const Vec2 d = dir_of(deg);
  std::size_t n = 0;
  for (const auto& l : lines)
    for (std::size_t i = 1; i < l.size(); ++i) {
      const Vec2 e = l[i] - l[i - 1];
      const double len = norm(e);
      if (len > 1e-9 && std::abs(cross(d, e)) < 1e-6 * len) ++n;
    }
  return n;
}

/// The lines thickened to their extrusion width (butt ends).
Paths thickened(const std::vector<Polyline>& lines, double width) {
  cl::ClipperOffset o;
  for (const auto& l : lines) o.AddPath(to_path(l), cl::jtSquare, cl::etOpenButt);
  Paths out;
  o.Execute(out, 0.5 * width * kScale);
  return union_(out);
}

/// Whether every point of every segment (sampled every `step` mm) satisfies pred.
template <class Pred>
bool all_samples(const std::vector<Polyline>& lines, double step, Pred&& pred) {
  for (const auto& l : lines)
    for (std::size_t i = 1; i < l.size(); ++i) {
      const Vec2 a = l[i - 1], b = l[i];
      const int n = static_cast<int>(norm(b - a) / step) + 1;
      for (int k = 0; k <= n; ++k)
        if (!pred(a + (b - a) * (static_cast<double>(k) / n))) return false;
    }
  return true;
}

/// Distance from p to the nearest vertex of `lines`.
double nearest_vertex(const std::vector<Polyline>& lines, const Vec2& p) {
  double best = std::numeric_limits<double>::infinity();
  for (const auto& l : lines)
    for (const auto& q : l) best = std::min(best, norm(q - p));
  return best;
}

double angle_diff_deg(double a, double b) {
  const double d = std::fmod(std::abs(a - b), 180.0);
  return std::min(d, 180 - d);
}

}  // namespace

TEST_CASE("infill pattern names parse", "[fabrication][infill]") {
  CHECK(parse_infill_pattern("rectilinear") == InfillPattern::Rectilinear);
  CHECK(parse_infill_pattern("grid") == InfillPattern::Grid);
  CHECK(parse_infill_pattern("gyroid") == InfillPattern::Gyroid);
  CHECK_FALSE(parse_infill_pattern("honeycomb").has_value());
  CHECK_FALSE(parse_infill_pattern("Grid").has_value());
  CHECK_FALSE(parse_infill_pattern("").has_value());
}

TEST_CASE("solid rectilinear fills a square with parallel lines inside it", "[fabrication][infill]") {
  const Paths area{rect(0, 0, 20, 20)};
  const Paths grown = offset(area, 1e-3);
  for (const double angle : {0.0, 45.0, 30.0, 90.0}) {
    INFO("angle " << angle);
    InfillParams p;
    p.spacing_mm = 0.45;
    p.angle_deg = angle;
    p.connect = false;
    const auto lines = fill_area(area, p);
    REQUIRE(lines.size() > 30);
    CHECK(total_length(lines) == Approx(400 / 0.45).epsilon(0.03));
    // Unconnected: every polyline is one segment along the angle, at least a line width long.
    for (const auto& l : lines) {
      REQUIRE(l.size() == 2);
      const Vec2 e = l[1] - l[0];
      CHECK(std::abs(cross(dir_of(angle), e)) < 1e-6 * norm(e));
      CHECK(norm(e) >= p.line_width_mm - 1e-9);
    }
    CHECK(all_samples(lines, 0.5, [&](const Vec2& q) { return contains(grown, q); }));
  }
}

TEST_CASE("solid rectilinear leaves no gaps", "[fabrication][infill]") {
  const double w = 0.45;
  const Paths square{rect(0, 0, 20, 20)};
  const Paths disk{circle({0, 0}, 12)};
  const Paths ring = difference(Paths{rect(-15, -10, 15, 10)}, Paths{circle({3, 1}, 5)});
  for (const Paths* area : {&square, &disk, &ring})
    for (const bool connect : {false, true})
      for (const double angle : {0.0, 45.0, 17.0}) {
        INFO("area " << area_mm2(*area) << " connect " << connect << " angle " << angle);
        InfillParams p;
        p.spacing_mm = w;
        p.line_width_mm = w;
        p.angle_deg = angle;
        p.connect = connect;
        const auto lines = fill_area(*area, p);
        // Every point farther than w/2 from the boundary lies under some line.
        const Paths core = offset(*area, -0.5 * w);
        const double uncovered = area_mm2(difference(core, thickened(lines, w)));
        CHECK(uncovered < 1e-3 * area_mm2(core));
        // And the lines do not pile up: extruded area at most that of the area grown by w/2.
        CHECK(total_length(lines) * w < 1.02 * area_mm2(offset(*area, 0.5 * w)));
      }
}

TEST_CASE("sparse infill with gaps really has gaps", "[fabrication][infill]") {
  // The coverage measure above must be able to fail: at twice the spacing half stays empty.
  const Paths area{rect(0, 0, 20, 20)};
  InfillParams p;
  p.spacing_mm = 0.9;
  const auto lines = fill_area(area, p);
  const Paths core = offset(area, -0.225);
  const double uncovered = area_mm2(difference(core, thickened(lines, 0.45)));
  CHECK(uncovered > 0.4 * area_mm2(core));
}

TEST_CASE("connected rectilinear forms zig-zags along the boundary", "[fabrication][infill]") {
  const Paths area{rect(0, 0, 20, 20)};
  // A square is one zig-zag while its edges are 20° or more away from the lines (at 60° the line
  // ends are 2 spacings apart along the horizontal edges).
  for (const double angle : {0.0, 30.0, 45.0, 60.0, 120.0, 160.0}) {
    InfillParams p;
    p.spacing_mm = 0.45;
    p.angle_deg = angle;
    CHECK(fill_area(area, p).size() == 1);
  }
  InfillParams p;
  p.spacing_mm = 0.45;
  p.angle_deg = 45;
  const auto lines = fill_area(area, p);
  const std::size_t segments = parallel_segments(lines, 45);
  REQUIRE(segments > 50);
  CHECK(lines.size() * 10 < segments);
  CHECK(parallel_length(lines, 45) == Approx(400 / 0.45).epsilon(0.03));
  // Connectors lie on the boundary: on the grown area but not in the shrunk one.
  const Paths grown = offset(area, 1e-3), shrunk = offset(area, -1e-3);
  const Vec2 d = dir_of(45);
  std::size_t connectors = 0;
  for (const auto& l : lines)
    for (std::size_t i = 1; i < l.size(); ++i) {
      const Vec2 e = l[i] - l[i - 1];
      const Vec2 mid = (l[i] + l[i - 1]) * 0.5;
      CHECK(contains(grown, mid));
      if (std::abs(cross(d, e)) < 1e-6 * norm(e)) continue;
      ++connectors;
      CHECK_FALSE(contains(shrunk, mid));
      CHECK(norm(e) <= 3 * p.spacing_mm + 1e-9);
    }
  CHECK(connectors > 50);
}

TEST_CASE("infill of a square with a hole stays out of the hole", "[fabrication][infill]") {
  const Path hole_sq = rect(10, 10, 20, 20);
  const Path hole_disk = circle({15, 15}, 5, 64);
  for (const Path* hole : {&hole_sq, &hole_disk})
    for (const auto pattern : {InfillPattern::Rectilinear, InfillPattern::Grid, InfillPattern::Gyroid})
      for (const double angle : {45.0, 0.0, 10.0}) {
        INFO("pattern " << static_cast<int>(pattern) << " angle " << angle);
        const Paths area = difference(Paths{rect(0, 0, 30, 30)}, Paths{*hole});
        REQUIRE(area.size() == 2);
        InfillParams p;
        p.pattern = pattern;
        p.spacing_mm = pattern == InfillPattern::Grid ? 1.8 : 0.9;
        p.angle_deg = angle;
        const auto lines = fill_area(area, p);
        REQUIRE(!lines.empty());
        const Paths hole_inside = offset(Paths{*hole}, -1e-3);
        // Some connector runs along the hole (so the check below sees connectors), and no
        // segment, connector or line, enters the hole.
        const Paths hole_band = difference(offset(Paths{*hole}, 1e-3), hole_inside);
        bool along_hole = false;
        for (const auto& l : lines)
          for (std::size_t i = 1; i < l.size(); ++i) {
            const Vec2 mid = (l[i] + l[i - 1]) * 0.5;
            CHECK_FALSE(contains(hole_inside, mid));
            if (contains(hole_band, mid) && contains(hole_band, l[i]) && contains(hole_band, l[i - 1]))
              along_hole = true;
          }
        CHECK(along_hole);
        CHECK(all_samples(lines, 0.2, [&](const Vec2& q) { return !contains(hole_inside, q); }));
        const Paths grown = offset(area, 1e-3);
        CHECK(all_samples(lines, 0.5, [&](const Vec2& q) { return contains(grown, q); }));
      }
}

TEST_CASE("grid lays two perpendicular directions", "[fabrication][infill]") {
  const Paths area{rect(0, 0, 40, 30)};
  InfillParams p;
  p.pattern = InfillPattern::Grid;
  p.spacing_mm = 2 * 1.5;
  p.angle_deg = 45;
  p.connect = false;
  const auto lines = fill_area(area, p);
  CHECK(total_length(lines) == Approx(2 * 1200 / 3.0).epsilon(0.03));
  const double along = parallel_length(lines, 45), across = parallel_length(lines, 135);
  CHECK(along == Approx(1200 / 3.0).epsilon(0.04));
  CHECK(across == Approx(1200 / 3.0).epsilon(0.04));
  CHECK(along + across == Approx(total_length(lines)).epsilon(1e-9));

  // Connected: the two directions are joined along the boundary only, never across a crossing,
  // so every non-line segment lies on the boundary.
  p.connect = true;
  const auto joined = fill_area(area, p);
  CHECK(joined.size() * 4 < lines.size());
  const Paths shrunk = offset(area, -1e-3);
  for (const auto& l : joined)
    for (std::size_t i = 1; i < l.size(); ++i) {
      const Vec2 e = l[i] - l[i - 1];
      if (std::abs(cross(dir_of(45), e)) < 1e-6 * norm(e) || std::abs(cross(dir_of(135), e)) < 1e-6 * norm(e))
        continue;
      CHECK_FALSE(contains(shrunk, (l[i] + l[i - 1]) * 0.5));
    }
}

TEST_CASE("gyroid length matches the spacing at every height", "[fabrication][infill]") {
  const Paths area{rect(0, 0, 40, 40)};
  const Paths grown = offset(area, 1e-3);
  InfillParams p;
  p.pattern = InfillPattern::Gyroid;
  p.spacing_mm = 2;
  p.connect = false;
  const double period = 2 * kPi * 0.42 * p.spacing_mm;
  double previous_length = 0;
  int changes = 0;
  for (int i = 0; i < 24; ++i) {
    p.z_mm = period * i / 24;
    INFO("z " << p.z_mm);
    const auto lines = fill_area(area, p);
    const double len = total_length(lines);
    CHECK(len == Approx(1600 / p.spacing_mm).epsilon(0.15));
    CHECK(all_samples(lines, 0.5, [&](const Vec2& q) { return contains(grown, q); }));
    if (i > 0 && std::abs(len - previous_length) > 1e-6) ++changes;
    previous_length = len;
  }
  CHECK(changes > 12);
}

TEST_CASE("gyroid shifts with z and repeats with its period", "[fabrication][infill]") {
  const Paths area{rect(0, 0, 30, 30)};
  InfillParams p;
  p.pattern = InfillPattern::Gyroid;
  p.spacing_mm = 2;
  p.connect = false;
  p.z_mm = 1.0;
  const auto a = fill_area(area, p);
  p.z_mm = 1.2;
  const auto b = fill_area(area, p);
  p.z_mm = 1.0 + 2 * kPi * 0.42 * p.spacing_mm;
  const auto c = fill_area(area, p);
  // Mean distance from b's vertices (inside, away from the boundary) to a's vertices.
  double sum_ab = 0, max_ac = 0;
  int n = 0;
  for (const auto& l : b)
    for (const auto& q : l)
      if (q.x > 2 && q.x < 28 && q.y > 2 && q.y < 28) sum_ab += nearest_vertex(a, q), ++n;
  for (const auto& l : c)
    for (const auto& q : l)
      if (q.x > 2 && q.x < 28 && q.y > 2 && q.y < 28) max_ac = std::max(max_ac, nearest_vertex(a, q));
  REQUIRE(n > 100);
  CHECK(sum_ab / n > 0.05);
  CHECK(max_ac < 0.05);
}

TEST_CASE("gyroid samples finely enough and connects along the boundary", "[fabrication][infill]") {
  const Paths area{circle({0, 0}, 20)};
  InfillParams p;
  p.pattern = InfillPattern::Gyroid;
  p.spacing_mm = 3;
  p.z_mm = 0.7;
  p.connect = false;
  const auto loose = fill_area(area, p);
  p.connect = true;
  const auto joined = fill_area(area, p);
  CHECK(joined.size() * 2 < loose.size());
  CHECK(total_length(joined) > total_length(loose));
  CHECK(total_length(joined) < total_length(loose) * 1.25);
  for (const auto& l : loose)
    for (std::size_t i = 1; i < l.size(); ++i) CHECK(norm(l[i] - l[i - 1]) < 2.0);
}

TEST_CASE("infill is deterministic", "[fabrication][infill]") {
  const Paths area = difference(Paths{rect(0, 0, 30, 20)}, Paths{circle({12, 9}, 4)});
  for (const auto pattern : {InfillPattern::Rectilinear, InfillPattern::Grid, InfillPattern::Gyroid}) {
    InfillParams p;
    p.pattern = pattern;
    p.spacing_mm = 1.3;
    p.z_mm = 3.3;
    const auto a = fill_area(area, p), b = fill_area(area, p);
    REQUIRE(!a.empty());
    CHECK(a == b);
  }
}

TEST_CASE("rectilinear lines sit at world positions", "[fabrication][infill]") {
  for (const double angle : {0.0, 45.0, 63.0}) {
    INFO("angle " << angle);
    const double s = 0.8;
    const Vec2 d = dir_of(angle), n{-d.y, d.x};
    const Paths a{rect(0.13, 0.27, 15.13, 12.27)};
    InfillParams p;
    p.spacing_mm = s;
    p.angle_deg = angle;
    p.connect = false;
    const auto la = fill_area(a, p);
    REQUIRE(!la.empty());
    // Every line lies on p·n = k s.
    for (const auto& l : la) {
      const double k = dot(l[0], n) / s;
      CHECK(std::abs(k - std::round(k)) < 1e-6);
    }
    // The same square moved by one spacing across the lines: its lines in the common part are
    // lines of the first square.
    const auto lb = fill_area(shifted(a, n * s), p);
    const Paths common = offset(intersection(a, shifted(a, n * s)), -0.5);
    int matched = 0;
    for (const auto& l : lb) {
      const double k = dot(l[0], n) / s;
      CHECK(std::abs(k - std::round(k)) < 1e-6);
      const Vec2 mid = (l[0] + l[1]) * 0.5;
      if (!contains(common, mid)) continue;
      bool found = false;
      for (const auto& m : la)
        if (std::abs(dot(m[0] - mid, n)) < 1e-6) found = true;
      CHECK(found);
      ++matched;
    }
    CHECK(matched > 5);
  }
}

TEST_CASE("gyroid sits at world positions", "[fabrication][infill]") {
  const Paths a{rect(0, 0, 25, 25)};
  const Paths b = shifted(a, {3.7, -1.3});
  InfillParams p;
  p.pattern = InfillPattern::Gyroid;
  p.spacing_mm = 1.5;
  p.z_mm = 2.1;
  p.connect = false;
  const auto la = fill_area(a, p), lb = fill_area(b, p);
  int n = 0;
  double worst = 0;
  for (const auto& l : lb)
    for (const auto& q : l)
      if (q.x > 5 && q.x < 23 && q.y > 1 && q.y < 20) worst = std::max(worst, nearest_vertex(la, q)), ++n;
  REQUIRE(n > 100);
  CHECK(worst < 1e-5);
}

TEST_CASE("infill rejects empty areas and bad spacing", "[fabrication][infill]") {
  InfillParams p;
  CHECK(fill_area({}, p).empty());
  p.spacing_mm = 0;
  CHECK(fill_area(Paths{rect(0, 0, 10, 10)}, p).empty());
  p.spacing_mm = std::nan("");
  CHECK(fill_area(Paths{rect(0, 0, 10, 10)}, p).empty());
  // Chords shorter than a line width (here across a 0.3 mm strip) are dropped.
  InfillParams q;
  q.angle_deg = 0;
  CHECK(fill_area(Paths{rect(0, 0, 0.3, 10)}, q).empty());
  CHECK(!fill_area(Paths{rect(0, 0, 0.6, 10)}, q).empty());
}

TEST_CASE("bridge lines run across the gap between anchors", "[fabrication][infill]") {
  // Two pads 10 mm apart; the bridge spans the gap between them.
  const Paths pads{rect(0, 0, 10, 30), rect(20, 0, 30, 30)};
  const Paths gap{rect(10, 0, 20, 30)};
  CHECK(angle_diff_deg(bridge_angle_deg(gap, union_(pads)), 0) < 1);
  // A bridge that overlaps its anchors by 1 mm.
  CHECK(angle_diff_deg(bridge_angle_deg(Paths{rect(9, 0, 21, 30)}, union_(pads)), 0) < 1);
  // Rotated by 33° (not on the 5° grid).
  CHECK(angle_diff_deg(bridge_angle_deg(rotated(gap, 33), rotated(pads, 33)), 33) < 1);
  // Short pads far apart: anchoring beats the shorter span along the pads.
  const Paths short_pads{rect(0, 0, 10, 8), rect(30, 0, 40, 8)};
  const Paths wide_gap{rect(10, 0, 30, 8)};
  CHECK(angle_diff_deg(bridge_angle_deg(wide_gap, union_(short_pads)), 0) < 1);
  CHECK(angle_diff_deg(bridge_angle_deg(rotated(wide_gap, -20), rotated(short_pads, -20)), 160) < 1);
  // Pads along the x axis instead: lines along y.
  const Paths pads_y{rect(0, 0, 30, 10), rect(0, 20, 30, 30)};
  CHECK(angle_diff_deg(bridge_angle_deg(Paths{rect(0, 10, 30, 20)}, union_(pads_y)), 90) < 1);
  // A hole in a ceiling anchored all round: every direction anchors, the shortest span wins (a
  // 10 × 30 slot is crossed the short way).
  const Paths frame = difference(Paths{rect(-5, -5, 15, 35)}, Paths{rect(0, 0, 10, 30)});
  CHECK(angle_diff_deg(bridge_angle_deg(Paths{rect(0, 0, 10, 30)}, frame), 0) < 1);
  CHECK(bridge_angle_deg({}, pads) == 0);
}
