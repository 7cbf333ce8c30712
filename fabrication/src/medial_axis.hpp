#pragma once
// Medial axis of the thin parts of a region, with the local wall thickness along it: the centre
// lines along which thin walls (fins too narrow for two perimeters) and gap fill are printed.
//
// Computed as PrusaSlicer's MedialAxis (src/libslic3r/Geometry/MedialAxis.cpp) does: Boost.Polygon's
// Voronoi diagram of the region's boundary segments; the medial axis is the part of the diagram
// inside the region without the secondary edges (those between a segment and its own endpoint).
// Every point of a Voronoi edge is equidistant from the two boundary features (segments or
// polygon vertices) whose cells it separates, so its local wall thickness is twice that distance.
// Of that axis the function keeps:
//  - the parts where the thickness lies in [min_width, max_width] (edges are cut exactly where
//    they cross those bounds);
//  - edges along which the half thickness changes by at most 0.6 mm per mm of axis: between two
//    boundary features facing each other (the angle they subtend at the axis is at least 106°).
//    This drops the bisectors running from the axis to every convex corner (slope sin(angle / 2):
//    0.71 at a 90° corner, ~1 at the flat corners of a curved or wiggly boundary), while keeping
//    straight, tapered, curved and wavy walls (sides tilted by up to 37° from the axis), their
//    bends (slope ≤ 0.2) and T junctions (≤ 0.35), and sharp tips (corners under 74°), which are
//    followed into the point while the wall is at least min_width thick. PrusaSlicer's test - the
//    two segments are not adjacent and close to antiparallel - is the same idea for segment pairs.
// The edges are then joined into chains, short spurs pruned, and free ends at narrow tips
// extended along the axis to half the local width short of the boundary.
//
// Precision: Boost.Polygon wants 32-bit integer coordinates. The boundary is shifted to its
// bounding box's minimum and rounded to 0.1 µm units (1e4 per mm; a region spanning more than
// 2^30 of them, 107 m, gets the smallest coarser unit that fits). Before that it is simplified
// (Douglas–Peucker) to `resolution_mm`, which moves the axis by at most that and the width by at
// most twice that, and matters for speed: Boost's circle events between nearly parallel segments
// (the two sides of a thin wall, consecutive segments of a densely sampled curve) fall back to
// multiprecision arithmetic. Curved (parabolic) edges are discretised to `resolution_mm` chord
// error.

#include <vector>

#include "clipper_util.hpp"

namespace moldcell::fabrication {

/// A polyline whose width varies along it: width_mm[i] is the wall thickness at points[i].
struct ThickPolyline {
  /// Points in mm. A closed loop does not repeat its first point: the closing segment
  /// points.back() → points.front() is implied (as in a Clipper Path).
  Polyline points;
  /// Wall thickness at each point, mm; same size as `points`.
  std::vector<double> width_mm;
  /// A loop (a thin ring).
  bool closed = false;
};

struct MedialAxisParams {
  /// Branches where the wall is thinner than this are dropped, mm (> 0). Default 0.1.
  double min_width_mm = 0.1;
  /// Only the parts of the axis where the wall is at most this thick are returned (thin parts);
  /// the caller prints thicker parts with perimeters, mm (≥ min_width_mm). Default 0.9.
  double max_width_mm = 0.9;
  /// Spurs (short branches from a junction to a free end at a convex corner) shorter than this
  /// are pruned; chains shorter than this after end extension (isolated pieces, short links
  /// between two junctions) dropped, mm. Default 0.5.
  double min_length_mm = 0.5;
  /// Tolerance of the boundary simplification, of the discretisation of curved edges (chord
  /// error) and of the output simplification (in position and width), mm (> 0). Default 0.0125.
  double resolution_mm = 0.0125;
};

/// The medial axis of the thin parts of `area` (a Clipper union, holes allowed), as chains of
/// maximal length (junctions split chains; at a junction the two longest continuations are kept
/// together), with each point's local width = 2 × distance to the boundary, clamped to
/// [min_width, max_width]. A chain ends at a junction, where the wall gets thicker than
/// max_width or thinner than min_width, or at a narrow tip. Tip ends - those where the boundary
/// straight ahead is within 1.5 local widths, and those cut at min_width - are extended along the
/// axis to the boundary minus half the local width (never by more than max_width, and only into
/// a part that keeps narrowing), so that a strip is printed full length: a w × L strip gives one
/// chain of length L − w, whose round-capped extrusion spans L. Chains are simplified to
/// `resolution_mm`. Returns nothing for empty input or max_width < min_width.
/// Cost: O(n log n) for n boundary vertices after simplification, dominated by Boost; a 100 mm fin
/// with 2000 wiggly boundary vertices takes 5-7 ms.
std::vector<ThickPolyline> medial_axis(const Paths& area, const MedialAxisParams& params);

/// Length in mm, including the closing segment of a loop.
double length_mm(const ThickPolyline& line);

}  // namespace moldcell::fabrication
