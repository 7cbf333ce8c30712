#include "membrane_edges.hpp"

#include <algorithm>
#include <atomic>

#include <tbb/blocked_range.h>
#include <tbb/enumerable_thread_specific.h>
#include <tbb/parallel_for.h>

namespace moldcell::planner {

void describe(MembraneEdgeParams& p, core::FieldVisitor& v) {
  v.field("additional_membranes", p.additional_membranes);
  v.field("boundary_path_samples", p.boundary_path_samples, {.min = 2, .max = 4096});
}

namespace {
using core::Vec3;

struct LoopPoint {
  Vec3 p;
  double clearance;      ///< distance to M: the open ball of this radius misses M
  std::uint32_t vertex;  ///< volume point id, kNone for boundary-path samples
};

struct Scratch {
  std::vector<LoopPoint> a, b;
  std::vector<std::uint32_t> on_object;  ///< loop points that are vertices of M
  std::vector<std::uint32_t> hits;
  MembraneEdgeStats stats;
};

// Steps from every point to its destination in the forest.
std::vector<std::uint32_t> forest_depth(const ShortestPathForest& forest) {
  const auto n = forest.predecessor.size();
  std::vector<std::uint32_t> depth(n, kNone);
  std::vector<std::uint32_t> chain;
  for (std::uint32_t i = 0; i < n; ++i) {
    std::uint32_t v = i;
    while (v != kNone && depth[v] == kNone) {
      chain.push_back(v);
      v = forest.predecessor[v];
    }
    std::uint32_t d = v == kNone ? 0 : depth[v] + 1;
    for (auto it = chain.rbegin(); it != chain.rend(); ++it) depth[*it] = d++;
    chain.clear();
  }
  return depth;
}

class LoopTester {
 public:
  LoopTester(const TetVolume& volume, const DistanceField& distance, const EscapePaths& paths,
             const std::vector<std::uint32_t>& depth, const core::Mesh& object_mesh,
             const SurfaceIndex& object, const HullQuery& hull, const MembraneEdgeParams& params)
      : volume_(volume),
        distance_(distance),
        paths_(paths),
        depth_(depth),
        object_mesh_(object_mesh),
        object_(object),
        hull_(hull),
        params_(params) {}

  /// Whether the spanning surface of the loop through (u, v) crosses M.
  bool crosses(std::uint32_t u, std::uint32_t v, Scratch& s) const {
    const auto& pred = paths_.forest.predecessor;
    const auto& dest = paths_.forest.destination;
    s.a.clear();
    s.b.clear();
    s.on_object.clear();
    if (dest[u] == dest[v]) {
      // Same tree: the loop closes at the lowest common ancestor.
      std::uint32_t x = u, y = v;
      while (depth_[x] > depth_[y]) push(s.a, x), x = pred[x];
      while (depth_[y] > depth_[x]) push(s.b, y), y = pred[y];
      while (x != y) push(s.a, x), push(s.b, y), x = pred[x], y = pred[y];
      push(s.a, x);
      push(s.b, x);
    } else {
      for (std::uint32_t x = u; x != kNone; x = pred[x]) push(s.a, x);
      for (std::uint32_t y = v; y != kNone; y = pred[y]) push(s.b, y);
      boundary_path(s);
    }
    ++s.stats.loops_tested;
    for (const auto* side : {&s.a, &s.b})
      for (const auto& lp : *side)
        if (lp.vertex != kNone &&
            volume_.point_kind[lp.vertex] == static_cast<std::uint8_t>(PointKind::Object))
          s.on_object.push_back(lp.vertex);
    return stitch_crosses(s);
  }

 private:
  void push(std::vector<LoopPoint>& side, std::uint32_t x) const {
    side.push_back({volume_.points[x], distance_.point[x], x});
  }

  // The chord between the two destinations projected radially onto ∂H, split at its middle:
  // the first half continues side a, the second (reversed) side b; both end at the middle sample.
  void boundary_path(Scratch& s) const {
    const Vec3 wa = s.a.back().p, wb = s.b.back().p;
    const int k = std::clamp(static_cast<int>(std::ceil(core::norm(wb - wa) / hull_.step_mm)), 2,
                             params_.boundary_path_samples);
    const int mid = k / 2;
    auto sample = [&](int i) {
      const Vec3 q = wa + (wb - wa) * (static_cast<double>(i) / k);
      const Vec3 dir = core::normalized(q - hull_.centre);
      const auto t = hull_.surface->first_hit(hull_.centre, dir);
      return LoopPoint{t ? hull_.centre + dir * *t : q, hull_.clearance_mm, kNone};
    };
    for (int i = 1; i <= mid; ++i) s.a.push_back(sample(i));
    for (int i = k - 1; i >= mid; --i) s.b.push_back(sample(i));
  }

  // Greedy shortest-diagonal stitching of the strip between sides a and b (a[0]-b[0] is the
  // edge, both sides end at the same point): the classic contour-stitching approximation of
  // the minimal surface spanning the loop.
  bool stitch_crosses(Scratch& s) const {
    std::size_t i = 0, j = 0;
    const auto na = s.a.size(), nb = s.b.size();
    while (i + 1 < na || j + 1 < nb) {
      bool advance_a;
      if (i + 1 >= na)
        advance_a = false;
      else if (j + 1 >= nb)
        advance_a = true;
      else
        advance_a = core::norm(s.a[i + 1].p - s.b[j].p) <= core::norm(s.a[i].p - s.b[j + 1].p);
      const LoopPoint& p0 = s.a[i];
      const LoopPoint& p1 = advance_a ? s.a[i + 1] : s.b[j + 1];
      const LoopPoint& p2 = s.b[j];
      advance_a ? ++i : ++j;
      if (triangle_crosses(p0, p1, p2, s)) return true;
    }
    return false;
  }

  static bool inside_ball(const LoopPoint& c, const LoopPoint& x, const LoopPoint& y) {
    const double r2 = c.clearance * c.clearance;
    const Vec3 dx = x.p - c.p, dy = y.p - c.p;
    return core::dot(dx, dx) < r2 && core::dot(dy, dy) < r2;
  }

  bool triangle_crosses(const LoopPoint& p0, const LoopPoint& p1, const LoopPoint& p2, Scratch& s) const {
    if ((p0.vertex != kNone && (p0.vertex == p1.vertex || p0.vertex == p2.vertex)) ||
        (p1.vertex != kNone && p1.vertex == p2.vertex))
      return false;
    ++s.stats.triangles_built;
    // Near ∂H the loop only closes up: M keeps at least the hull clearance from ∂H, and the
    // chords there (boundary-path samples, paths ending far apart on the hull) would report
    // crossings that say nothing about how the paths pass M. The strip is tested where one of
    // the triangle's corners is closer to M than ∂H is.
    if (std::min({p0.clearance, p1.clearance, p2.clearance}) >= hull_.clearance_mm) return false;
    // Conservative rejection: the triangle lies in a ball around a corner that misses M.
    if (inside_ball(p0, p1, p2) || inside_ball(p1, p0, p2) || inside_ball(p2, p0, p1)) return false;
    ++s.stats.triangles_exact;
    if (s.on_object.empty()) return object_.intersects(p0.p, p1.p, p2.p);
    // Touching M at the loop's own object vertices (the edge may lie on M) is not a crossing.
    s.hits.clear();
    object_.intersected_faces(p0.p, p1.p, p2.p, s.hits);
    for (auto f : s.hits) {
      const auto& t = object_mesh_.triangles[f];
      const bool touches = std::any_of(t.begin(), t.end(), [&](std::uint32_t c) {
        return std::find(s.on_object.begin(), s.on_object.end(), c) != s.on_object.end();
      });
      if (!touches) return true;
    }
    return false;
  }

  const TetVolume& volume_;
  const DistanceField& distance_;
  const EscapePaths& paths_;
  const std::vector<std::uint32_t>& depth_;
  const core::Mesh& object_mesh_;
  const SurfaceIndex& object_;
  const HullQuery& hull_;
  const MembraneEdgeParams& params_;
};

}  // namespace

core::Result<MembraneEdges> membrane_edges(const TetVolume& volume, const EdgeGraph& graph,
                                           const DistanceField& distance, const EscapePaths& paths,
                                           const core::Mesh& object_mesh, const SurfaceIndex& object,
                                           const HullQuery& hull, const MembraneEdgeParams& params,
                                           core::Progress& progress) {
  MembraneEdges out;
  const auto ne = graph.edges.size();
  out.cut.assign(ne, EdgeCut::None);
  const auto depth = forest_depth(paths.forest);
  const LoopTester tester(volume, distance, paths, depth, object_mesh, object, hull, params);
  tbb::enumerable_thread_specific<Scratch> scratch;
  std::atomic<bool> cancelled{false};
  std::atomic<std::size_t> done{0};
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, ne, 4096), [&](const auto& r) {
    if (cancelled || progress.cancelled()) {
      cancelled = true;
      return;
    }
    auto& s = scratch.local();
    for (auto e = r.begin(); e != r.end(); ++e) {
      const auto [u, v] = graph.edges[e];
      if (paths.point_side[u] != paths.point_side[v]) {
        out.cut[e] = EdgeCut::Parting;
        ++s.stats.parting;
      } else if (params.additional_membranes && tester.crosses(u, v, s)) {
        out.cut[e] = EdgeCut::Additional;
        ++s.stats.additional;
      }
    }
    const auto finished = done.fetch_add(r.size()) + r.size();
    progress.update("membranes", static_cast<double>(finished) / ne);
  });
  if (cancelled) return core::fail(core::ErrorCode::Cancelled, "planning cancelled");
  for (const auto& s : scratch) {
    out.stats.parting += s.stats.parting;
    out.stats.additional += s.stats.additional;
    out.stats.loops_tested += s.stats.loops_tested;
    out.stats.triangles_built += s.stats.triangles_built;
    out.stats.triangles_exact += s.stats.triangles_exact;
  }
  return out;
}

EdgeCuts tet_edge_cuts(const std::vector<std::array<std::uint32_t, 6>>& tet_edges,
                       const std::vector<EdgeCut>& cut) {
  EdgeCuts cuts;
  cuts.tet_edge_mask.assign(tet_edges.size(), 0);
  cuts.tet_edge_kind.assign(tet_edges.size(), 0);
  for (std::size_t t = 0; t < tet_edges.size(); ++t)
    for (int e = 0; e < 6; ++e) {
      const auto c = cut[tet_edges[t][e]];
      if (c == EdgeCut::None) continue;
      cuts.tet_edge_mask[t] |= static_cast<std::uint8_t>(1u << e);
      if (c != EdgeCut::Parting) cuts.tet_edge_kind[t] |= static_cast<std::uint8_t>(1u << e);
    }
  return cuts;
}

}  // namespace moldcell::planner
