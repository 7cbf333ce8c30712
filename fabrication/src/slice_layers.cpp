#include "slice_layers.hpp"

#include <algorithm>
#include <atomic>
#include <cmath>

#include <tbb/parallel_for.h>

namespace moldcell::fabrication {
namespace {

struct Segment {
  std::uint64_t start_edge;  // the edge the contour enters the triangle through
  std::uint64_t end_edge;    // the edge it leaves through
  core::Vec2 start, end;
};

std::uint64_t edge_key(std::uint32_t a, std::uint32_t b) {
  if (a > b) std::swap(a, b);
  return (static_cast<std::uint64_t>(a) << 32) | b;
}

// The crossing of edge (a, b) with the plane, computed from the lower index first so that both
// triangles of the edge get the same bits.
core::Vec2 crossing(const core::Mesh& m, std::uint32_t a, std::uint32_t b, double z) {
  if (a > b) std::swap(a, b);
  const core::Vec3& p = m.vertices[a];
  const core::Vec3& q = m.vertices[b];
  const double t = (z - p.z) / (q.z - p.z);
  return {p.x + t * (q.x - p.x), p.y + t * (q.y - p.y)};
}

// Chains a layer's segments into loops (closed) and chains that stayed open.
void chain(std::vector<Segment>& segs, std::vector<Polyline>& loops, std::vector<Polyline>& open) {
  std::vector<std::pair<std::uint64_t, std::uint32_t>> by_start;
  by_start.reserve(segs.size());
  for (std::uint32_t i = 0; i < segs.size(); ++i) by_start.emplace_back(segs[i].start_edge, i);
  std::sort(by_start.begin(), by_start.end());
  std::vector<char> used(segs.size(), 0);
  auto next_of = [&](std::uint64_t edge) -> std::int64_t {
    auto it = std::lower_bound(by_start.begin(), by_start.end(), std::make_pair(edge, std::uint32_t{0}));
    for (; it != by_start.end() && it->first == edge; ++it)
      if (!used[it->second]) return it->second;
    return -1;
  };
  for (std::uint32_t s = 0; s < segs.size(); ++s) {
    if (used[s]) continue;
    used[s] = 1;
    Polyline line{segs[s].start, segs[s].end};
    const std::uint64_t first_edge = segs[s].start_edge;
    std::uint64_t edge = segs[s].end_edge;
    bool closed = false;
    while (true) {
      if (edge == first_edge) {
        closed = true;
        break;
      }
      const std::int64_t n = next_of(edge);
      if (n < 0) break;
      used[n] = 1;
      line.push_back(segs[n].end);
      edge = segs[n].end_edge;
    }
    if (closed) {
      line.pop_back();  // the last point repeats the first
      if (line.size() >= 3) loops.push_back(std::move(line));
    } else {
      open.push_back(std::move(line));
    }
  }
}

// Joins open chains end to start within `radius`; chains that close are moved to `loops`.
void close_open(std::vector<Polyline>& open, std::vector<Polyline>& loops, double radius, SliceReport& rep) {
  rep.open_chains += open.size();
  bool joined = true;
  while (joined && !open.empty()) {
    joined = false;
    for (std::size_t i = 0; i < open.size(); ++i) {
      const core::Vec2 end = open[i].back();
      if (open[i].size() >= 3 && norm(open[i].front() - end) <= radius) {
        loops.push_back(std::move(open[i]));
        open.erase(open.begin() + static_cast<std::ptrdiff_t>(i));
        ++rep.closed_by_gap;
        joined = true;
        break;
      }
      std::size_t best = open.size();
      double best_d = radius;
      for (std::size_t j = 0; j < open.size(); ++j) {
        if (j == i) continue;
        const double d = norm(open[j].front() - end);
        if (d <= best_d) {
          best_d = d;
          best = j;
        }
      }
      if (best < open.size()) {
        open[i].insert(open[i].end(), open[best].begin(), open[best].end());
        open.erase(open.begin() + static_cast<std::ptrdiff_t>(best));
        joined = true;
        break;
      }
    }
  }
  rep.dropped_open += open.size();
}

}  // namespace

LayerHeights layer_heights(double object_height_mm, double first_layer_mm, double layer_mm) {
  LayerHeights h;
  double bottom = 0;
  double height = first_layer_mm;
  // 1e-9 keeps a 20.0 mm cube from getting a 101st layer through rounding of 0.2 sums.
  while (bottom + height * 0.5 < object_height_mm - 1e-9) {
    h.top_z_mm.push_back(bottom + height);
    h.height_mm.push_back(height);
    h.slice_z_mm.push_back(bottom + height * 0.5);
    bottom = first_layer_mm + layer_mm * static_cast<double>(h.top_z_mm.size() - 1);
    height = layer_mm;
  }
  return h;
}

std::vector<Paths> slice_mesh(const core::Mesh& mesh, const std::vector<double>& slice_z_mm,
                              double closing_radius_mm, double resolution_mm, SliceReport* report,
                              core::Progress* progress) {
  const std::size_t n_layers = slice_z_mm.size();
  std::vector<Paths> out(n_layers);
  if (n_layers == 0 || mesh.triangles.empty()) return out;

  // Triangles by layer (CSR): triangle t crosses layer l when zmin <= z_l < zmax.
  std::vector<std::uint32_t> count(n_layers + 1, 0);
  std::vector<std::pair<std::uint32_t, std::uint32_t>> range(mesh.triangles.size());
  for (std::size_t t = 0; t < mesh.triangles.size(); ++t) {
    const auto& tri = mesh.triangles[t];
    const double z0 = mesh.vertices[tri[0]].z, z1 = mesh.vertices[tri[1]].z, z2 = mesh.vertices[tri[2]].z;
    const double lo = std::min({z0, z1, z2}), hi = std::max({z0, z1, z2});
    const auto first = static_cast<std::uint32_t>(std::lower_bound(slice_z_mm.begin(), slice_z_mm.end(), lo) -
                                                  slice_z_mm.begin());
    const auto last = static_cast<std::uint32_t>(std::lower_bound(slice_z_mm.begin(), slice_z_mm.end(), hi) -
                                                 slice_z_mm.begin());
    range[t] = {first, last};
    for (std::uint32_t l = first; l < last; ++l) ++count[l + 1];
  }
  for (std::size_t l = 0; l < n_layers; ++l) count[l + 1] += count[l];
  std::vector<std::uint32_t> tris(count[n_layers]);
  {
    std::vector<std::uint32_t> fill(count.begin(), count.end() - 1);
    for (std::size_t t = 0; t < mesh.triangles.size(); ++t)
      for (std::uint32_t l = range[t].first; l < range[t].second; ++l)
        tris[fill[l]++] = static_cast<std::uint32_t>(t);
  }

  std::vector<SliceReport> reports(n_layers);
  std::atomic<std::size_t> done{0};
  std::atomic<bool> cancelled{false};
  tbb::parallel_for(std::size_t{0}, n_layers, [&](std::size_t l) {
    if (cancelled.load(std::memory_order_relaxed)) return;
    const double z = slice_z_mm[l];
    std::vector<Segment> segs;
    segs.reserve(count[l + 1] - count[l]);
    for (std::uint32_t k = count[l]; k < count[l + 1]; ++k) {
      const auto& tri = mesh.triangles[tris[k]];
      std::uint32_t down[2] = {0, 0}, up[2] = {0, 0};
      bool has_down = false, has_up = false;
      for (int e = 0; e < 3; ++e) {
        const std::uint32_t a = tri[e], b = tri[(e + 1) % 3];
        const bool a_below = mesh.vertices[a].z <= z, b_below = mesh.vertices[b].z <= z;
        if (a_below && !b_below) {
          up[0] = a, up[1] = b, has_up = true;
        } else if (!a_below && b_below) {
          down[0] = a, down[1] = b, has_down = true;
        }
      }
      if (!has_up || !has_down) continue;
      // Seen from outside the triangle runs counter-clockwise; the contour (material on its
      // left) enters where an edge goes down through the plane and leaves where one goes up.
      segs.push_back({edge_key(down[0], down[1]), edge_key(up[0], up[1]), crossing(mesh, down[0], down[1], z),
                      crossing(mesh, up[0], up[1], z)});
    }
    std::vector<Polyline> loops, open;
    chain(segs, loops, open);
    const bool had_open = !open.empty();
    if (had_open) close_open(open, loops, closing_radius_mm, reports[l]);
    Paths paths;
    paths.reserve(loops.size());
    for (const auto& loop : loops) paths.push_back(to_path(loop));
    Paths u = union_(paths);
    // A closed, manifold surface chains exactly; only a layer that had gaps is closed further.
    if (had_open && closing_radius_mm > 0) u = closing(u, closing_radius_mm);
    out[l] = simplify(u, resolution_mm);
    const std::size_t d = ++done;
    if (progress && (d % 16 == 0)) {
      if (progress->cancelled()) cancelled = true;
    }
  });
  if (cancelled) return {};
  if (report)
    for (const auto& r : reports) {
      report->open_chains += r.open_chains;
      report->closed_by_gap += r.closed_by_gap;
      report->dropped_open += r.dropped_open;
    }
  return out;
}

}  // namespace moldcell::fabrication
