#pragma once
// Layer slicing: the heights of the layers, and each layer's cross-section of a closed mesh as
// Clipper polygons.
//
// Every layer is cut at its middle height (as PrusaSlicer does). A vertex exactly on the plane
// counts as below it, so each triangle crossing the plane gives exactly one segment, and
// neighbouring triangles compute the shared edge's crossing from the same two vertices in the
// same order: on a closed, manifold surface the segments chain exactly, by edge, into loops.
// What does not chain (non-manifold input, gaps) is joined end to end within the closing radius
// and reported, and such a layer is closed morphologically by the same radius; loops are then
// unioned with the non-zero rule (outer contours counter-clockwise from outward triangles).

#include <string>
#include <vector>

#include <moldcell/core/mesh.hpp>
#include <moldcell/core/progress.hpp>

#include "clipper_util.hpp"

namespace moldcell::fabrication {

struct LayerHeights {
  std::vector<double> top_z_mm;    ///< nozzle height of each layer
  std::vector<double> height_mm;   ///< thickness of each layer
  std::vector<double> slice_z_mm;  ///< where the layer is cut (its middle)
};

/// Layers from z = 0 up to `object_height_mm`: the first of `first_layer_mm`, the rest of
/// `layer_mm`, as long as a layer's middle lies below the top (a 20 mm cube at 0.2 mm gets 100
/// layers, the last one's top at 20.0 mm).
LayerHeights layer_heights(double object_height_mm, double first_layer_mm, double layer_mm);

struct SliceReport {
  std::size_t open_chains = 0;    ///< chains that did not close by topology
  std::size_t closed_by_gap = 0;  ///< of those, closed by joining ends within the radius
  std::size_t dropped_open = 0;   ///< left open (not printed)
};

/// Cross-sections of `mesh` at the given heights, in parallel (TBB). `closing_radius_mm` closes
/// gaps; contours are simplified to `resolution_mm`. Cancellation is polled per layer (an
/// empty result then).
std::vector<Paths> slice_mesh(const core::Mesh& mesh, const std::vector<double>& slice_z_mm,
                              double closing_radius_mm, double resolution_mm, SliceReport* report,
                              core::Progress* progress);

}  // namespace moldcell::fabrication
