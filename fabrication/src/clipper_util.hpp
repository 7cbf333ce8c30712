#pragma once
// Clipper (polyclipping 6.4) in millimetres: the fixed-point scale, conversions and the
// boolean and offset operations the slicer uses everywhere. Polygons follow Clipper's
// convention: outer contours counter-clockwise (positive area), holes clockwise; every Paths
// value handed between stages is the output of a union (no overlaps, non-zero fill).

#include <vector>

#include <polyclipping/clipper.hpp>

#include <moldcell/core/math.hpp>

namespace moldcell::fabrication {

namespace cl = ClipperLib;
using Path = cl::Path;
using Paths = cl::Paths;
/// An open line in mm (infill, gap fill, thin walls).
using Polyline = std::vector<core::Vec2>;

/// Clipper units per mm: 1 unit = 1 nm, as PrusaSlicer's scale.
constexpr double kScale = 1e6;

inline cl::cInt to_units(double mm) {
  return static_cast<cl::cInt>(std::llround(mm * kScale));
}
inline double to_mm(cl::cInt units) {
  return static_cast<double>(units) / kScale;
}
inline cl::IntPoint to_point(const core::Vec2& p) {
  return {to_units(p.x), to_units(p.y)};
}
inline core::Vec2 to_vec(const cl::IntPoint& p) {
  return {to_mm(p.X), to_mm(p.Y)};
}
Polyline to_polyline(const Path& path);
Path to_path(const Polyline& line);

/// Union with the non-zero rule (overlaps merged, orientation normalised).
Paths union_(const Paths& a);
Paths union_(const Paths& a, const Paths& b);
Paths difference(const Paths& a, const Paths& b);
Paths intersection(const Paths& a, const Paths& b);
/// Outward (delta > 0) or inward (delta < 0) offset by delta_mm; miter joins limited to 3×
/// delta, round joins for `round`.
Paths offset(const Paths& a, double delta_mm, bool round = false);
/// Morphological opening (shrink then grow): drops parts narrower than 2 × r_mm.
Paths opening(const Paths& a, double r_mm);
/// Morphological closing (grow then shrink): closes gaps narrower than 2 × r_mm.
Paths closing(const Paths& a, double r_mm);
/// Signed area in mm² (outers positive, holes negative).
double area_mm2(const Paths& a);
double area_mm2(const Path& a);
/// Length of a closed path, mm.
double perimeter_mm(const Path& a);
/// Length of an open polyline, mm.
double length_mm(const Polyline& line);
/// Douglas–Peucker-like cleanup: drops points closer than tol_mm to the line through their
/// neighbours (Clipper's CleanPolygons), and paths that degenerate.
Paths simplify(const Paths& a, double tol_mm);
/// Douglas–Peucker: the fewest points of `line` that stay within tol_mm of it (a closed loop
/// keeps its first point). What the G-code writer emits, so no move is shorter than needed.
Polyline simplify_polyline(const Polyline& line, double tol_mm, bool closed);
/// The parts of open lines inside `area` (Clipper open-path clipping).
std::vector<Polyline> clip_lines(const std::vector<Polyline>& lines, const Paths& area);
/// Outer contours with their holes: one entry per island, [0] the outer contour (CCW), the
/// rest its holes (CW).
std::vector<Paths> islands(const Paths& a);
/// Whether a point lies inside (or on) the area.
bool contains(const Paths& area, const core::Vec2& p);

}  // namespace moldcell::fabrication
