#pragma once
// Coverage of one layer (tests only): does the toolpath fill the part's cross-section, and
// does it stay inside it?
//
// Both sides are rasterised on one grid of square pixels (a pixel belongs to a shape when its
// centre does), independently of fabrication/:
// - the section: the mesh cut by the plane z (triangle–plane intersection; a vertex exactly at
//   z counts as above), the edges filled row by row with the nonzero winding rule straight from
//   the scanline crossings (no chaining into loops). Edges are oriented from the triangle order,
//   so overlapping outward shells fill as their union and holes stay empty.
// - the toolpath: each extrusion segment as a capsule (a segment swept by a disc) of its
//   `;WIDTH:`, or of the default width when it has none.
// Then two exact Euclidean distance transforms (Felzenszwalb–Huttenlocher, separable) give,
// for every section pixel, the distance to the nearest toolpath pixel and, for every toolpath
// pixel, the distance to the nearest section pixel (pixel centre to pixel centre).
//
// Meshes and segments must be in the same frame: the bed's (the placed parts).
// Cost: about 4 M pixels for a 100 × 100 mm section at 0.05 mm, which takes ~0.1 s.

#include <vector>

#include <moldcell/core/math.hpp>
#include <moldcell/core/mesh.hpp>

#include "gcode_check.hpp"

namespace moldcell::test {

/// One edge of a cross-section, oriented so that the solid is on its left (for an outward
/// mesh), i.e. outer boundaries run counter-clockwise.
struct SectionEdge {
  core::Vec2 a, b;
};

/// The edges where the plane z cuts the mesh's triangles (zero-length ones dropped).
std::vector<SectionEdge> cross_section(const core::Mesh& mesh, double z_mm);

/// Area enclosed by the edges (shoelace over the oriented edges, exact for a closed mesh;
/// negative for an inward mesh), mm².
double section_area_mm2(const std::vector<SectionEdge>& edges);

struct CoverageReport {
  /// Section pixels × pixel area, mm².
  double section_area_mm2 = 0;
  /// Section pixels that are toolpath pixels, mm².
  double covered_area_mm2 = 0;
  /// Section pixels farther than the tolerance from every toolpath pixel (not covered by the
  /// toolpath dilated by the tolerance), mm².
  double uncovered_area_mm2 = 0;
  /// Toolpath pixels farther than the tolerance from every section pixel (outside the section
  /// dilated by the tolerance), mm²: skirts, brims and supports count here.
  double overflow_area_mm2 = 0;
  /// Largest distance from an uncovered section pixel to the nearest toolpath pixel, mm; 0
  /// when nothing is uncovered, +inf when there is a section but no toolpath. About half the
  /// width of the widest gap between lines.
  double max_uncovered_distance_mm = 0;
  /// Largest distance from any section pixel to the nearest toolpath pixel, mm (<= tolerance
  /// exactly when nothing is uncovered); 0 without a section.
  double max_section_distance_mm = 0;
  /// Toolpath pixels × pixel area, mm².
  double toolpath_area_mm2 = 0;
  /// Pixel size used, mm: the one asked for, unless the grid would exceed 100 M pixels (then
  /// coarser, so the grid fits).
  double pixel_mm = 0;
};

/// Coverage of the section of `mesh` at `z_mm` (slicers cut at the middle of the layer) by
/// `segments` (e.g. ParsedLayer::segments, filtered by Segment::object for one part).
/// default_width_mm: width of segments without `;WIDTH:`; pixel_mm > 0; tolerance_mm >= 0.
CoverageReport layer_coverage(const core::Mesh& mesh, double z_mm, const std::vector<Segment>& segments,
                              double default_width_mm, double pixel_mm = 0.05, double tolerance_mm = 0.45);

/// The same for a section given as edges (e.g. built by hand in a test).
CoverageReport layer_coverage(const std::vector<SectionEdge>& section, const std::vector<Segment>& segments,
                              double default_width_mm, double pixel_mm = 0.05, double tolerance_mm = 0.45);

}  // namespace moldcell::test
