#include "path_order.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

namespace moldcell::fabrication {
namespace {

double dist2(core::Vec2 a, core::Vec2 b) {
  const core::Vec2 d = a - b;
  return dot(d, d);
}

struct Hit {
  double t;
  std::size_t contour;
  std::size_t edge;
  core::Vec2 point;
};

// Proper crossings of segment p→q with the contours' edges (endpoints excluded).
std::vector<Hit> crossings(const std::vector<Polyline>& contours, core::Vec2 p, core::Vec2 q) {
  std::vector<Hit> hits;
  const core::Vec2 d = q - p;
  const double minx = std::min(p.x, q.x), maxx = std::max(p.x, q.x);
  const double miny = std::min(p.y, q.y), maxy = std::max(p.y, q.y);
  for (std::size_t c = 0; c < contours.size(); ++c) {
    const Polyline& poly = contours[c];
    const std::size_t n = poly.size();
    for (std::size_t i = 0; i < n; ++i) {
      const core::Vec2 a = poly[i], b = poly[(i + 1) % n];
      if (std::max(a.x, b.x) < minx || std::min(a.x, b.x) > maxx || std::max(a.y, b.y) < miny ||
          std::min(a.y, b.y) > maxy)
        continue;
      const core::Vec2 e = b - a;
      const double den = cross(d, e);
      if (std::abs(den) < 1e-12) continue;
      const double t = cross(a - p, e) / den;
      const double u = cross(a - p, d) / den;
      if (t > 1e-6 && t < 1 - 1e-6 && u >= 0 && u <= 1) hits.push_back({t, c, i, p + d * t});
    }
  }
  std::sort(hits.begin(), hits.end(), [](const Hit& a, const Hit& b) { return a.t < b.t; });
  return hits;
}

// The shorter way along closed contour `poly` from a point on edge `from` to a point on edge `to`.
std::vector<core::Vec2> walk(const Polyline& poly, const Hit& a, const Hit& b) {
  const std::size_t n = poly.size();
  std::vector<core::Vec2> fwd{a.point}, bwd{a.point};
  // Forward: vertices from+1 ... to.
  for (std::size_t i = (a.edge + 1) % n;; i = (i + 1) % n) {
    fwd.push_back(poly[i]);
    if (i == b.edge) break;
    if (fwd.size() > n + 2) break;
  }
  fwd.push_back(b.point);
  // Backward: vertices from ... to+1.
  for (std::size_t i = a.edge;; i = (i + n - 1) % n) {
    bwd.push_back(poly[i]);
    if (i == (b.edge + 1) % n) break;
    if (bwd.size() > n + 2) break;
  }
  bwd.push_back(b.point);
  return length_mm(fwd) <= length_mm(bwd) ? fwd : bwd;
}

// Travel from p to q inside an island: empty `via` and true when the straight line stays
// inside; a detour along the crossed contours when it is short enough; false otherwise.
bool route(const IslandWork& island, const std::vector<Polyline>& contours,
           const std::vector<Polyline>& walls, core::Vec2 p, core::Vec2 q, const OrderParams& params,
           std::vector<core::Vec2>& via) {
  via.clear();
  if (crossings(walls, p, q).empty()) return contains(island.area, (p + q) * 0.5);
  if (!params.avoid_crossing_perimeters) return false;
  const auto hits = crossings(contours, p, q);
  if (hits.empty() || hits.size() % 2 != 0) return false;
  // Per contour, the first and the last crossing; contours in the order the line meets them.
  std::vector<std::pair<std::size_t, std::size_t>> spans;  // (first hit, last hit) indices
  for (std::size_t i = 0; i < hits.size(); ++i) {
    bool seen = false;
    for (auto& s : spans)
      if (hits[s.first].contour == hits[i].contour) {
        s.second = i;
        seen = true;
      }
    if (!seen) spans.emplace_back(i, i);
  }
  double last_t = 0;
  for (const auto& [f, l] : spans) {
    if (f == l || hits[f].t < last_t) return false;
    const auto w = walk(contours[hits[f].contour], hits[f], hits[l]);
    via.insert(via.end(), w.begin(), w.end());
    last_t = hits[l].t;
  }
  Polyline full{p};
  full.insert(full.end(), via.begin(), via.end());
  full.push_back(q);
  const double straight = norm(q - p);
  if (length_mm(full) > straight * (1 + params.max_detour_percent / 100) + 1e-9) {
    via.clear();
    return false;
  }
  return true;
}

core::Vec2 path_end(const core::ExtrusionPath& p) {
  return p.closed ? p.points.front() : p.points.back();
}

double segment_distance2(core::Vec2 p, core::Vec2 a, core::Vec2 b) {
  const core::Vec2 ab = b - a;
  const double len2 = dot(ab, ab);
  const double t = len2 > 0 ? std::clamp(dot(p - a, ab) / len2, 0.0, 1.0) : 0.0;
  return dist2(p, a + ab * t);
}

double loop_distance2(core::Vec2 p, const Polyline& loop) {
  double best = std::numeric_limits<double>::infinity();
  for (std::size_t i = 0; i < loop.size(); ++i)
    best = std::min(best, segment_distance2(p, loop[i], loop[(i + 1) % loop.size()]));
  return best;
}

double nearest_vertex2(core::Vec2 p, const std::vector<core::Vec2>& pts) {
  double best = std::numeric_limits<double>::infinity();
  for (const auto& q : pts) best = std::min(best, dist2(p, q));
  return best;
}

}  // namespace

std::vector<std::vector<std::pair<int, Path>>> perimeter_trees(const std::vector<Paths>& loops,
                                                               bool external_first) {
  // parent[k][i]: index at depth k−1 of the loop that loop i at depth k hangs under.
  std::vector<std::vector<Polyline>> lines(loops.size());
  for (std::size_t k = 0; k < loops.size(); ++k)
    for (const auto& c : loops[k]) lines[k].push_back(to_polyline(c));
  std::vector<std::vector<std::vector<std::size_t>>> children(loops.size());
  for (std::size_t k = 0; k < loops.size(); ++k) children[k].resize(loops[k].size());
  for (std::size_t k = 1; k < loops.size(); ++k)
    for (std::size_t i = 0; i < lines[k].size(); ++i) {
      if (lines[k][i].empty() || lines[k - 1].empty()) continue;
      std::size_t best = 0;
      double best_d = std::numeric_limits<double>::infinity();
      for (std::size_t j = 0; j < lines[k - 1].size(); ++j) {
        const double d = loop_distance2(lines[k][i].front(), lines[k - 1][j]);
        if (d < best_d) best_d = d, best = j;
      }
      children[k - 1][best].push_back(i);
    }
  // Children in a nearest-neighbour chain, starting next to the parent's first point.
  auto chain_children = [&](std::size_t k, std::size_t i) {
    auto& kids = children[k][i];
    core::Vec2 from = lines[k][i].front();
    for (std::size_t a = 0; a < kids.size(); ++a) {
      std::size_t best = a;
      double best_d = std::numeric_limits<double>::infinity();
      for (std::size_t b = a; b < kids.size(); ++b) {
        const double d = nearest_vertex2(from, lines[k + 1][kids[b]]);
        if (d < best_d) best_d = d, best = b;
      }
      std::swap(kids[a], kids[best]);
      from = lines[k + 1][kids[a]].front();
    }
  };
  std::vector<std::vector<std::pair<int, Path>>> trees;
  auto visit = [&](auto&& self, std::size_t k, std::size_t i,
                   std::vector<std::pair<int, Path>>& out) -> void {
    if (external_first) out.emplace_back(static_cast<int>(k), loops[k][i]);
    if (k + 1 < loops.size()) {
      chain_children(k, i);
      for (std::size_t c : children[k][i]) self(self, k + 1, c, out);
    }
    if (!external_first) out.emplace_back(static_cast<int>(k), loops[k][i]);
  };
  if (!loops.empty())
    for (std::size_t i = 0; i < loops[0].size(); ++i) {
      trees.emplace_back();
      visit(visit, 0, i, trees.back());
    }
  return trees;
}

void place_seam(core::ExtrusionPath& loop, SeamPosition seam, core::Vec2 reference, core::Vec2 position) {
  auto& pts = loop.points;
  const std::size_t n = pts.size();
  if (n < 3) return;
  std::size_t best = 0;
  double best_score = std::numeric_limits<double>::infinity();
  for (std::size_t i = 0; i < n; ++i) {
    double score = 0;
    if (seam == SeamPosition::Nearest) {
      score = dist2(pts[i], position);
    } else if (seam == SeamPosition::Rear) {
      score = -pts[i].y + 1e-3 * pts[i].x;
    } else {
      // Aligned: close to the object's reference point, preferring concave corners (a seam
      // hides in them) by up to 2 mm.
      const core::Vec2 a = pts[(i + n - 1) % n], b = pts[i], c = pts[(i + 1) % n];
      const core::Vec2 u = b - a, v = c - b;
      const double nu = norm(u), nv = norm(v);
      double bonus = 0;
      if (nu > 1e-9 && nv > 1e-9) {
        const double turn = std::atan2(cross(u, v), dot(u, v));  // > 0: left turn (convex for CCW)
        if (turn < 0) bonus = std::min(1.0, -turn / (M_PI / 2)) * 2.0;
      }
      score = std::sqrt(dist2(b, reference)) - bonus;
    }
    if (score < best_score) {
      best_score = score;
      best = i;
    }
  }
  std::rotate(pts.begin(), pts.begin() + static_cast<std::ptrdiff_t>(best), pts.end());
}

void order_islands(std::vector<IslandWork>& islands, const OrderParams& params, core::Vec2& position,
                   std::vector<core::ExtrusionPath>& out) {
  std::vector<char> done(islands.size(), 0);
  for (std::size_t k = 0; k < islands.size(); ++k) {
    std::size_t next = 0;
    double best = std::numeric_limits<double>::infinity();
    for (std::size_t i = 0; i < islands.size(); ++i)
      if (!done[i] && dist2(islands[i].anchor, position) < best) {
        best = dist2(islands[i].anchor, position);
        next = i;
      }
    done[next] = 1;
    IslandWork& island = islands[next];
    std::vector<Polyline> contours, walls;
    for (const auto& c : island.travel_area) contours.push_back(to_polyline(c));
    for (const auto& c : island.area) walls.push_back(to_polyline(c));
    bool first = true;
    auto emit = [&](core::ExtrusionPath&& p) {
      const core::Vec2 start = p.points.front();
      if (first) {
        p.retract_before = true;
        first = false;
      } else if (norm(start - position) <= params.retract_before_travel_mm) {
        p.retract_before = false;
      } else {
        p.retract_before = !route(island, contours, walls, position, start, params, p.travel_via);
      }
      position = path_end(p);
      out.push_back(std::move(p));
    };
    std::vector<char> tree_done(island.perimeter_trees.size(), 0);
    for (std::size_t t = 0; t < island.perimeter_trees.size(); ++t) {
      std::size_t pick = 0;
      double d_best = std::numeric_limits<double>::infinity();
      for (std::size_t i = 0; i < island.perimeter_trees.size(); ++i) {
        if (tree_done[i] || island.perimeter_trees[i].empty()) continue;
        const double d = nearest_vertex2(position, island.perimeter_trees[i].front().points);
        if (d < d_best) d_best = d, pick = i;
      }
      tree_done[pick] = 1;
      for (auto& p : island.perimeter_trees[pick]) {
        if (p.closed) place_seam(p, params.seam, params.seam_reference, position);
        emit(std::move(p));
      }
    }
    for (auto& group : island.groups) {
      std::vector<char> used(group.size(), 0);
      for (std::size_t c = 0; c < group.size(); ++c) {
        std::size_t pick = 0;
        bool flip = false;
        double d_best = std::numeric_limits<double>::infinity();
        for (std::size_t i = 0; i < group.size(); ++i) {
          if (used[i]) continue;
          const double d0 = dist2(group[i].points.front(), position);
          if (d0 < d_best) {
            d_best = d0, pick = i, flip = false;
          }
          if (!group[i].closed) {
            const double d1 = dist2(group[i].points.back(), position);
            if (d1 < d_best) d_best = d1, pick = i, flip = true;
          }
        }
        used[pick] = 1;
        core::ExtrusionPath p = std::move(group[pick]);
        if (flip) std::reverse(p.points.begin(), p.points.end());
        if (p.closed) place_seam(p, SeamPosition::Nearest, params.seam_reference, position);
        emit(std::move(p));
      }
    }
  }
}

}  // namespace moldcell::fabrication
