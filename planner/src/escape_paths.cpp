#include "escape_paths.hpp"

#include <algorithm>
#include <atomic>
#include <cmath>

#include <fmt/format.h>
#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

namespace moldcell::planner {

void describe(EscapePathParams& p, core::FieldVisitor& v) {
  v.field("weighted", p.weighted);
  v.field("weight_epsilon_mm2", p.weight_epsilon_mm2, {.min = 1e-6, .max = 1e4});
  v.field("interface_exclusion_rel", p.interface_exclusion_rel, {.min = 0, .max = 0.5});
  v.field("offset_bias", p.offset_bias);
  v.field("side_filter_rounds", p.side_filter_rounds, {.min = 0, .max = 20});
}

namespace {

// Jacobi rounds of the majority filter; destinations keep their side.
void filter_sides(const EdgeGraph& graph, const ShortestPathForest& forest, int rounds,
                  std::vector<std::uint8_t>& side) {
  std::vector<std::uint8_t> next;
  for (int round = 0; round < rounds; ++round) {
    next = side;
    std::size_t flipped = 0;
    for (std::uint32_t v = 0; v < side.size(); ++v) {
      if (forest.predecessor[v] == kNone) continue;
      std::uint32_t same = 0, other = 0;
      for (auto k = graph.adj_offset[v]; k < graph.adj_offset[v + 1]; ++k)
        (side[graph.adj_target[k]] == side[v] ? same : other) += 1;
      if (other > same) {
        next[v] = static_cast<std::uint8_t>(3 - side[v]);
        ++flipped;
      }
    }
    side.swap(next);
    if (flipped == 0) break;
  }
}

}  // namespace

namespace {
// Edge midpoints closer to M than this many edge lengths get an exact closest-point query.
constexpr double kExactWithinEdges = 4.0;
}  // namespace

core::Result<DistanceField> distance_to_object(const TetVolume& volume, const EdgeGraph& graph,
                                               const SurfaceIndex& object, core::Progress& progress) {
  DistanceField field;
  const auto n = volume.points.size();
  field.point.assign(n, 0.0);
  std::vector<SurfaceIndex::Closest> closest(n);
  std::atomic<bool> cancelled{false};
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 2048), [&](const auto& r) {
    if (progress.cancelled()) cancelled = true;
    if (cancelled) return;
    for (auto i = r.begin(); i != r.end(); ++i) {
      if (volume.point_kind[i] == static_cast<std::uint8_t>(PointKind::Object)) {
        closest[i] = {volume.points[i], kNone};
        continue;
      }
      closest[i] = object.closest(volume.points[i]);
      field.point[i] = core::norm(closest[i].point - volume.points[i]);
    }
  });
  if (cancelled) return core::fail(core::ErrorCode::Cancelled, "planning cancelled");
  progress.update("distances", 0.3);
  field.edge_midpoint.assign(graph.edges.size(), 0.0);
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, graph.edges.size(), 4096), [&](const auto& r) {
    if (progress.cancelled()) cancelled = true;
    if (cancelled) return;
    for (auto e = r.begin(); e != r.end(); ++e) {
      const auto [a, b] = graph.edges[e];
      const double length = core::norm(volume.points[a] - volume.points[b]);
      const double near = std::min(field.point[a], field.point[b]);
      if (near > kExactWithinEdges * length) {
        // Far from M the weight hardly varies along the edge: the mean of the ends is within
        // length²/(8·near) < length/32 of the midpoint's distance, and within half an edge
        // (the distance is 1-Lipschitz) across the medial axis, where it has a kink.
        field.edge_midpoint[e] = 0.5 * (field.point[a] + field.point[b]);
        continue;
      }
      const core::Vec3 mid = (volume.points[a] + volume.points[b]) * 0.5;
      // The closest point of the farther end is a good hint.
      const auto& hint = field.point[a] >= field.point[b] ? closest[a] : closest[b];
      const auto c = hint.face == kNone ? object.closest(mid) : object.closest(mid, hint);
      field.edge_midpoint[e] = core::norm(c.point - mid);
    }
  });
  if (cancelled) return core::fail(core::ErrorCode::Cancelled, "planning cancelled");
  progress.update("distances", 1.0);
  return field;
}

std::vector<std::uint8_t> hull_point_sides(const TetVolume& volume) {
  std::vector<std::uint8_t> side(volume.points.size(), 0);
  for (std::size_t f = 0; f < volume.hull_faces.size(); ++f)
    for (auto i : volume.hull_faces[f]) side[i] |= volume.hull_side[f];
  return side;
}

core::Result<EscapePaths> escape_paths(const TetVolume& volume, const EdgeGraph& graph, const DistanceField& distance,
                                       const EscapePathParams& params) {
  MOLDCELL_ASSERT(volume.hull_side.size() == volume.hull_faces.size());
  EscapePaths out;
  out.hull_point_side = hull_point_sides(volume);
  const auto n = volume.points.size();

  std::vector<double> weight(graph.edges.size());
  for (std::size_t e = 0; e < graph.edges.size(); ++e) {
    const auto [a, b] = graph.edges[e];
    const double length = core::norm(volume.points[a] - volume.points[b]);
    const double d = distance.edge_midpoint[e];
    weight[e] = params.weighted ? length / (d * d + params.weight_epsilon_mm2) : length;
  }

  // Destinations: hull points farther than the exclusion distance from the interface.
  std::vector<std::uint32_t> interface_points, hull_points;
  core::BBox hull_box;
  for (std::uint32_t i = 0; i < n; ++i) {
    if (out.hull_point_side[i] == 0) continue;
    hull_points.push_back(i);
    hull_box.extend(volume.points[i]);
    if (out.hull_point_side[i] == 3) interface_points.push_back(i);
  }
  const double exclusion = params.interface_exclusion_rel * hull_box.diagonal();
  std::vector<std::uint32_t> sources;
  for (auto i : hull_points) {
    if (out.hull_point_side[i] == 3) continue;
    double nearest = std::numeric_limits<double>::infinity();
    for (auto j : interface_points) nearest = std::min(nearest, core::norm(volume.points[i] - volume.points[j]));
    if (nearest >= exclusion) sources.push_back(i);
  }
  if (sources.empty()) {
    // A tiny hull or a huge exclusion: fall back to every hull point off the interface.
    for (auto i : hull_points)
      if (out.hull_point_side[i] != 3) sources.push_back(i);
  }
  if (sources.empty())
    return core::fail(core::ErrorCode::InvalidMesh, "the hull has no point clear of the parting interface");

  // λ_w: weighted length of the straight path from w out to ∂F along the distance gradient:
  // ∫_{d_w}^{R} ds / (s² + ε) = (atan(R/√ε) − atan(d_w/√ε)) / √ε.
  double radius = 0;
  for (auto i : hull_points) radius = std::max(radius, distance.point[i]);
  out.offset_radius_mm = radius;
  std::vector<double> offset(sources.size(), 0.0);
  if (params.offset_bias) {
    const double se = std::sqrt(params.weight_epsilon_mm2);
    for (std::size_t k = 0; k < sources.size(); ++k) {
      const double dw = distance.point[sources[k]];
      offset[k] = params.weighted ? (std::atan(radius / se) - std::atan(dw / se)) / se : radius - dw;
      offset[k] = std::max(0.0, offset[k]);
    }
  }
  out.source_count = sources.size();
  out.forest = multi_source_dijkstra(graph, weight, sources, offset);
  out.point_side.assign(n, 0);
  std::size_t unreachable = 0;
  for (std::size_t i = 0; i < n; ++i) {
    const auto w = out.forest.destination[i];
    if (w == kNone) {
      ++unreachable;
      continue;
    }
    out.point_side[i] = out.hull_point_side[w];
  }
  if (unreachable > 0)
    return core::fail(core::ErrorCode::InvalidMesh,
                      fmt::format("{} points of the mold volume cannot reach the hull (a sealed void cannot be cast)",
                                  unreachable));
  filter_sides(graph, out.forest, params.side_filter_rounds, out.point_side);
  return out;
}

}  // namespace moldcell::planner
