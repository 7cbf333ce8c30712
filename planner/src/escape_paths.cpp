#include "escape_paths.hpp"

#include <algorithm>
#include <array>
#include <atomic>
#include <cmath>
#include <limits>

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
// Edge midpoints closer to M than this many edge lengths are measured against the faces of M
// around the closest points of the edge's ends.
constexpr double kExactWithinEdges = 4.0;

// Squared distance from p to the triangle (a, b, c) (Ericson, Real-Time Collision Detection 5.1.5).
double squared_distance(const core::Vec3& p, const core::Vec3& a, const core::Vec3& b, const core::Vec3& c) {
  const core::Vec3 ab = b - a, ac = c - a, ap = p - a;
  const double d1 = core::dot(ab, ap), d2 = core::dot(ac, ap);
  auto sq = [](const core::Vec3& v) { return core::dot(v, v); };
  if (d1 <= 0 && d2 <= 0) return sq(ap);
  const core::Vec3 bp = p - b;
  const double d3 = core::dot(ab, bp), d4 = core::dot(ac, bp);
  if (d3 >= 0 && d4 <= d3) return sq(bp);
  const double vc = d1 * d4 - d3 * d2;
  if (vc <= 0 && d1 >= 0 && d3 <= 0) return sq(ap - ab * (d1 / (d1 - d3)));
  const core::Vec3 cp = p - c;
  const double d5 = core::dot(ab, cp), d6 = core::dot(ac, cp);
  if (d6 >= 0 && d5 <= d6) return sq(cp);
  const double vb = d5 * d2 - d1 * d6;
  if (vb <= 0 && d2 >= 0 && d6 <= 0) return sq(ap - ac * (d2 / (d2 - d6)));
  const double va = d3 * d6 - d5 * d4;
  if (va <= 0 && d4 - d3 >= 0 && d5 - d6 >= 0)
    return sq(bp - (c - b) * ((d4 - d3) / ((d4 - d3) + (d5 - d6))));
  const double denom = 1 / (va + vb + vc);
  return sq(ap - ab * (vb * denom) - ac * (vc * denom));
}

// Faces of M around each of its vertices (CSR).
struct VertexFaces {
  std::vector<std::uint32_t> offset, face;
  explicit VertexFaces(const core::Mesh& mesh) : offset(mesh.vertices.size() + 1, 0) {
    for (const auto& t : mesh.triangles)
      for (auto v : t) ++offset[v + 1];
    for (std::size_t i = 0; i + 1 < offset.size(); ++i) offset[i + 1] += offset[i];
    face.resize(offset.back());
    std::vector<std::uint32_t> fill(offset.begin(), offset.end() - 1);
    for (std::uint32_t f = 0; f < mesh.triangles.size(); ++f)
      for (auto v : mesh.triangles[f]) face[fill[v]++] = f;
  }
};
}  // namespace

core::Result<DistanceField> distance_to_object(const TetVolume& volume, const EdgeGraph& graph,
                                               const SurfaceIndex& object, const core::Mesh& object_mesh,
                                               core::Progress& progress) {
  DistanceField field;
  const auto n = volume.points.size();
  field.point.assign(n, 0.0);
  std::vector<SurfaceIndex::Closest> closest(n);
  // Object points are the first vertices of the volume, numbered as in object_mesh.
  MOLDCELL_ASSERT(object_mesh.vertices.size() <= n);
  const VertexFaces around(object_mesh);
  // Points in breadth-first layers from M: each point's query is hinted by the closest point of a
  // neighbour one layer nearer to M (the hint bounds the tree search).
  std::vector<std::uint32_t> order, layer_begin{0}, hint_of(n, kNone);
  order.reserve(n);
  std::vector<std::uint8_t> seen(n, 0);
  for (std::uint32_t i = 0; i < n; ++i)
    if (volume.point_kind[i] == static_cast<std::uint8_t>(PointKind::Object)) order.push_back(i), seen[i] = 1;
  layer_begin.push_back(static_cast<std::uint32_t>(order.size()));
  for (std::size_t l = 0; layer_begin[l + 1] > layer_begin[l]; ++l) {
    for (auto k = layer_begin[l]; k < layer_begin[l + 1]; ++k)
      for (auto j = graph.adj_offset[order[k]]; j < graph.adj_offset[order[k] + 1]; ++j) {
        const auto w = graph.adj_target[j];
        if (!seen[w]) seen[w] = 1, hint_of[w] = order[k], order.push_back(w);
      }
    layer_begin.push_back(static_cast<std::uint32_t>(order.size()));
  }
  for (std::uint32_t i = 0; i < n; ++i)
    if (!seen[i]) order.push_back(i);  // not connected to M: unhinted queries
  layer_begin.push_back(static_cast<std::uint32_t>(order.size()));
  std::atomic<bool> cancelled{false};
  for (std::size_t l = 0; l + 1 < layer_begin.size(); ++l) {
    tbb::parallel_for(
        tbb::blocked_range<std::size_t>(layer_begin[l], layer_begin[l + 1], 1024), [&](const auto& r) {
          if (progress.cancelled()) cancelled = true;
          if (cancelled) return;
          for (auto k = r.begin(); k != r.end(); ++k) {
            const auto i = order[k];
            if (volume.point_kind[i] == static_cast<std::uint8_t>(PointKind::Object)) {
              closest[i] = {volume.points[i], kNone};
              continue;
            }
            SurfaceIndex::Closest hint{};
            bool hinted = false;
            if (const auto h = hint_of[i]; h != kNone) {
              if (closest[h].face != kNone)
                hint = closest[h], hinted = true;
              else if (h < object_mesh.vertices.size() && around.offset[h + 1] > around.offset[h])
                hint = {volume.points[h], around.face[around.offset[h]]}, hinted = true;
            }
            closest[i] = hinted ? object.closest(volume.points[i], hint) : object.closest(volume.points[i]);
            field.point[i] = core::norm(closest[i].point - volume.points[i]);
          }
        });
  }
  if (cancelled) return core::fail(core::ErrorCode::Cancelled, "planning cancelled");
  progress.update("distances", 0.3);
  field.edge_midpoint.assign(graph.edges.size(), 0.0);
  // The faces around the vertices near end x: x itself on M, else the corners of its closest face.
  auto near_vertices = [&](std::uint32_t x, std::array<std::uint32_t, 3>& out) -> int {
    if (closest[x].face == kNone) return out[0] = x, 1;
    out = object_mesh.triangles[closest[x].face];
    return 3;
  };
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
      // Near M the closest point of the midpoint lies among the faces around the closest points of
      // the ends (the edge is short against the features of M): a few exact point–triangle
      // distances instead of a tree query (an upper bound; within 0.1% of an edge on average).
      const core::Vec3 mid = (volume.points[a] + volume.points[b]) * 0.5;
      double best = std::numeric_limits<double>::infinity();
      std::array<std::uint32_t, 3> ring{};
      for (auto x : {a, b}) {
        const int k = near_vertices(x, ring);
        for (int i = 0; i < k; ++i)
          for (auto j = around.offset[ring[i]]; j < around.offset[ring[i] + 1]; ++j) {
            const auto& t = object_mesh.triangles[around.face[j]];
            best = std::min(best, squared_distance(mid, object_mesh.vertices[t[0]],
                                                   object_mesh.vertices[t[1]], object_mesh.vertices[t[2]]));
          }
      }
      field.edge_midpoint[e] =
          std::isfinite(best) ? std::sqrt(best) : core::norm(object.closest(mid).point - mid);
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

core::Result<EscapePaths> escape_paths(const TetVolume& volume, const EdgeGraph& graph,
                                       const DistanceField& distance, const EscapePathParams& params) {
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
    for (auto j : interface_points)
      nearest = std::min(nearest, core::norm(volume.points[i] - volume.points[j]));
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
    return core::fail(
        core::ErrorCode::InvalidMesh,
        fmt::format("{} points of the mold volume cannot reach the hull (a sealed void cannot be cast)",
                    unreachable));
  filter_sides(graph, out.forest, params.side_filter_rounds, out.point_side);
  return out;
}

}  // namespace moldcell::planner
