#include "perimeters.hpp"

#include <cmath>
#include <numbers>

namespace moldcell::fabrication {
namespace {

void append_axis(const Paths& area, double min_w, double max_w, double min_len, double resolution,
                 std::vector<ThickPolyline>& out) {
  if (area.empty()) return;
  MedialAxisParams mp;
  mp.min_width_mm = min_w;
  mp.max_width_mm = max_w;
  mp.min_length_mm = min_len;
  mp.resolution_mm = resolution;
  for (auto& t : medial_axis(area, mp)) out.push_back(std::move(t));
}

}  // namespace

double line_spacing(double width_mm, double height_mm) {
  return width_mm - height_mm * (1 - std::numbers::pi / 4);
}

double line_area(double width_mm, double height_mm) {
  if (width_mm <= height_mm) return std::numbers::pi * width_mm * width_mm / 4;  // a round strand
  return height_mm * (width_mm - height_mm * (1 - std::numbers::pi / 4));
}

IslandPerimeters make_perimeters(const Paths& island, const PerimeterParams& p) {
  IslandPerimeters out;
  const double w = p.width_mm;
  const double s = line_spacing(w, p.layer_height_mm);
  const double min_gap = 0.2 * w;

  // External loop region: the island shrunk to the loop's centre line, with parts narrower
  // than w + s opened away (they go to thin walls).
  Paths region = offset(offset(island, -(w / 2 + s / 2)), s / 2);
  if (p.perimeters == 0) {
    out.infill_area = island;
    out.travel_area = offset(island, -w / 2);
    return out;
  }
  // What the external loop leaves uncovered; most islands have none beyond corner slivers, and
  // the area comparison spares them the boolean and the Voronoi diagram.
  const double sliver_mm2 = 0.5 * w * w;
  if (p.thin_walls) {
    const Paths covered = offset(region, w / 2);
    if (area_mm2(island) - area_mm2(covered) > sliver_mm2) {
      const Paths thin = opening(difference(island, covered), min_gap / 2);
      append_axis(thin, min_gap, w + s, w, p.resolution_mm, out.thin_walls);
    }
  }
  out.travel_area = region;
  Paths last = region;
  for (int k = 0; k < p.perimeters && !last.empty(); ++k) {
    out.loops.push_back(simplify(last, p.resolution_mm));
    if (k + 1 == p.perimeters) break;
    Paths next = offset(offset(last, -(s + s / 2)), s / 2);
    if (p.gap_fill) {
      // Between loop k and loop k+1 (or the island's middle where k+1 vanished).
      const Paths inside = offset(last, -s / 2), next_outer = offset(next, s / 2);
      if (area_mm2(inside) - area_mm2(next_outer) > sliver_mm2) {
        const Paths gap = difference(inside, next_outer);
        append_axis(opening(gap, min_gap / 2), min_gap, 2 * s, w, p.resolution_mm, out.gap_fill);
      }
    }
    last = std::move(next);
  }
  // Inside the innermost loop: its inner edge lies s/2 in; what is narrower than two lines is
  // gap fill (sparse infill would leave such a strip empty), the rest is infill.
  const Paths inner = offset(last, -s / 2);
  const Paths inner_open = opening(inner, s);
  if (p.gap_fill && area_mm2(inner) - area_mm2(inner_open) > sliver_mm2) {
    const Paths gap = difference(inner, offset(inner_open, s / 4));
    append_axis(opening(gap, min_gap / 2), min_gap, 2 * s, w, p.resolution_mm, out.gap_fill);
  }
  out.infill_area = inner_open.empty() ? Paths{} : offset(inner_open, p.infill_overlap_mm);
  return out;
}

}  // namespace moldcell::fabrication
