#include "topological_completion.hpp"

#include <algorithm>
#include <cmath>
#include <functional>
#include <limits>
#include <numeric>
#include <queue>
#include <tuple>
#include <utility>

#include <moldcell/core/error.hpp>

#include "union_find.hpp"

namespace moldcell::planner {

void describe(CompletionParams& p, core::FieldVisitor& v) {
  v.field("enabled", p.enabled);
  v.field("min_patch_area_rel", p.min_patch_area_rel, {.min = 0, .max = 1});
  v.field("merge_floating", p.merge_floating);
}

namespace {

// Local edges of the face opposite corner k (kTetEdges numbering): the link edges of corner k.
constexpr int kOppositeEdges[4][3] = {{3, 4, 5}, {1, 2, 5}, {0, 2, 4}, {0, 1, 3}};

bool is_hull(const TetVolume& volume, std::uint32_t v) {
  return volume.point_kind[v] == static_cast<std::uint8_t>(PointKind::Hull);
}

// Tets around each point (CSR).
struct PointTets {
  std::vector<std::uint32_t> offset, tet;
  PointTets(std::size_t n, const std::vector<std::array<std::uint32_t, 4>>& tets) : offset(n + 1, 0) {
    for (const auto& t : tets)
      for (auto v : t) ++offset[v + 1];
    for (std::size_t i = 0; i < n; ++i) offset[i + 1] += offset[i];
    tet.resize(offset[n]);
    std::vector<std::uint32_t> fill(offset.begin(), offset.end() - 1);
    for (std::uint32_t t = 0; t < tets.size(); ++t)
      for (auto v : tets[t]) tet[fill[v]++] = t;
  }
};

// The growth of R, for all selected pieces at once (pieces never share an uncut edge, so their
// regions never meet).
class BallGrowth {
 public:
  BallGrowth(const TetVolume& volume, const EdgeGraph& graph,
             const std::vector<std::array<std::uint32_t, 6>>& tet_edges, std::span<const double> priority,
             std::vector<EdgeCut>& cut)
      : volume_(volume),
        graph_(graph),
        tet_edges_(tet_edges),
        priority_(priority),
        cut_(cut),
        point_tets_(volume.points.size(), volume.tets),
        state_(volume.points.size(), kUnseen),
        slot_(volume.points.size(), -1) {}

  void seed(std::uint32_t v) {
    add(v, /*force=*/true);  // no region neighbours yet: R = {v}
  }

  GrowthResult run() {
    for (;;) {
      while (!frontier_.empty()) {
        const auto v = frontier_.top().second;
        frontier_.pop();
        if (state_[v] != kQueued) continue;
        if (!add(v, false)) {
          state_[v] = kBlocked;
          blocked_.push({priority_[v], v});
        }
      }
      // Every frontier vertex waits: force the one of least distance.
      while (!blocked_.empty() && state_[blocked_.top().second] != kBlocked) blocked_.pop();
      if (blocked_.empty()) break;
      const auto v = blocked_.top().second;
      blocked_.pop();
      ++result_.forced_vertices;
      add(v, true);
    }
    return result_;
  }

 private:
  enum : std::uint8_t { kUnseen, kQueued, kBlocked, kIn };
  using Entry = std::pair<double, std::uint32_t>;
  using MinHeap = std::priority_queue<Entry, std::vector<Entry>, std::greater<Entry>>;

  std::uint32_t find(std::uint32_t x) {
    while (parent_[x] != x) x = parent_[x] = parent_[parent_[x]];
    return x;
  }

  // Adds v to R when K(W) is connected, or, with `force`, after cutting the edges from v to every
  // component of K(W) but the largest. Returns whether v was added.
  bool add(std::uint32_t v, bool force) {
    region_.clear();
    region_edge_.clear();
    for (auto k = graph_.adj_offset[v]; k < graph_.adj_offset[v + 1]; ++k) {
      const auto w = graph_.adj_target[k];
      if (state_[w] != kIn || cut_[graph_.adj_edge[k]] != EdgeCut::None) continue;
      slot_[w] = static_cast<std::int32_t>(region_.size());
      region_.push_back(w);
      region_edge_.push_back(graph_.adj_edge[k]);
    }
    MOLDCELL_ASSERT(force || !region_.empty());
    const auto n = static_cast<std::uint32_t>(region_.size());
    parent_.resize(n);
    std::iota(parent_.begin(), parent_.end(), 0u);
    std::uint32_t components = n;
    for (auto i = point_tets_.offset[v]; i < point_tets_.offset[v + 1] && components > 1; ++i) {
      const auto t = point_tets_.tet[i];
      const auto& tet = volume_.tets[t];
      const int corner = static_cast<int>(std::find(tet.begin(), tet.end(), v) - tet.begin());
      for (int e : kOppositeEdges[corner]) {
        const auto sa = slot_[tet[kTetEdges[e][0]]], sb = slot_[tet[kTetEdges[e][1]]];
        if (sa < 0 || sb < 0 || cut_[tet_edges_[t][e]] != EdgeCut::None) continue;
        const auto ra = find(static_cast<std::uint32_t>(sa)), rb = find(static_cast<std::uint32_t>(sb));
        if (ra != rb) parent_[ra] = rb, --components;
      }
    }
    if (components > 1) {
      if (!force) {
        for (auto w : region_) slot_[w] = -1;
        return false;
      }
      // Keep the largest component (ties: the one reaching the least distance).
      size_.assign(n, 0);
      least_.assign(n, std::numeric_limits<double>::infinity());
      for (std::uint32_t i = 0; i < n; ++i) {
        const auto r = find(i);
        ++size_[r];
        least_[r] = std::min(least_[r], priority_[region_[i]]);
      }
      std::uint32_t keep = find(0);
      for (std::uint32_t i = 0; i < n; ++i)
        if (find(i) == i && (size_[i] > size_[keep] || (size_[i] == size_[keep] && least_[i] < least_[keep])))
          keep = i;
      for (std::uint32_t i = 0; i < n; ++i)
        if (find(i) != keep) {
          cut_[region_edge_[i]] = EdgeCut::Topological;
          ++result_.cut_edges;
        }
    }
    for (auto w : region_) slot_[w] = -1;
    state_[v] = kIn;
    for (auto k = graph_.adj_offset[v]; k < graph_.adj_offset[v + 1]; ++k) {
      const auto x = graph_.adj_target[k];
      if ((state_[x] == kUnseen || state_[x] == kBlocked) && cut_[graph_.adj_edge[k]] == EdgeCut::None) {
        state_[x] = kQueued;
        frontier_.push({priority_[x], x});
      }
    }
    return true;
  }

  const TetVolume& volume_;
  const EdgeGraph& graph_;
  const std::vector<std::array<std::uint32_t, 6>>& tet_edges_;
  std::span<const double> priority_;
  std::vector<EdgeCut>& cut_;
  PointTets point_tets_;
  std::vector<std::uint8_t> state_;
  std::vector<std::int32_t> slot_;  // index in region_ of a region neighbour of the vertex being added
  std::vector<std::uint32_t> region_, region_edge_, parent_, size_;
  std::vector<double> least_;
  MinHeap frontier_, blocked_;
  GrowthResult result_;
};

}  // namespace

CutComplex cut_complex(const CutVolume& cv, const std::vector<EdgeCut>& cut) {
  std::vector<std::uint8_t> flags(cut.size());
  for (std::size_t e = 0; e < cut.size(); ++e) flags[e] = cut[e] != EdgeCut::None;
  return cut_complex(cv.volume, cv.tet_neighbors, cv.graph, cv.tet_edges, flags, cv.object_face_shell,
                     cv.shells);
}

// Σ V_t / (2|e|): the Voronoi dual facet of e spans, with the two half edges, pyramids of volume
// |e| A / 3 (A the facet's area); each tet shares its volume equally among its six edges.
std::vector<double> edge_dual_area(const TetVolume& volume, const EdgeGraph& graph,
                                   const std::vector<std::array<std::uint32_t, 6>>& tet_edges) {
  const auto& p = volume.points;
  std::vector<double> tet_volume_sum(graph.edges.size(), 0.0);
  for (std::size_t t = 0; t < volume.tets.size(); ++t) {
    const auto& tet = volume.tets[t];
    const double v =
        core::dot(p[tet[1]] - p[tet[0]], core::cross(p[tet[2]] - p[tet[0]], p[tet[3]] - p[tet[0]])) / 6;
    for (auto e : tet_edges[t]) tet_volume_sum[e] += v;
  }
  for (std::size_t e = 0; e < graph.edges.size(); ++e) {
    const double length = core::norm(p[graph.edges[e][0]] - p[graph.edges[e][1]]);
    tet_volume_sum[e] = length > 0 ? tet_volume_sum[e] / (2 * length) : 0;
  }
  return tet_volume_sum;
}

PruneResult prune_small_patches(const std::vector<std::array<std::uint32_t, 6>>& tet_edges,
                                const std::vector<double>& edge_area, double min_area_mm2,
                                std::vector<EdgeCut>& cut) {
  PruneResult out;
  // Dense numbering of the additional edges, then patches over the tets.
  std::vector<std::uint32_t> index(cut.size(), kNone), edge_of;
  for (std::uint32_t e = 0; e < cut.size(); ++e)
    if (cut[e] == EdgeCut::Additional)
      index[e] = static_cast<std::uint32_t>(edge_of.size()), edge_of.push_back(e);
  out.edges = edge_of.size();
  if (edge_of.empty()) return out;
  UnionFind patches(edge_of.size());
  for (const auto& ids : tet_edges) {
    std::uint32_t first = kNone;
    for (auto e : ids) {
      if (index[e] == kNone) continue;
      if (first == kNone)
        first = index[e];
      else
        patches.unite(first, index[e]);
    }
  }
  std::vector<std::int32_t> patch;
  const int np = patches.labels(patch);
  out.patches = static_cast<std::size_t>(np);
  std::vector<double> area(np, 0.0);
  for (std::size_t i = 0; i < edge_of.size(); ++i) area[patch[i]] += edge_area[edge_of[i]];
  out.patch_area_mm2 = area;
  std::sort(out.patch_area_mm2.begin(), out.patch_area_mm2.end(), std::greater<>());
  for (int k = 0; k < np; ++k) {
    out.area_mm2 += area[k];
    if (area[k] < min_area_mm2) ++out.pruned_patches, out.pruned_area_mm2 += area[k];
  }
  for (std::size_t i = 0; i < edge_of.size(); ++i)
    if (area[patch[i]] < min_area_mm2) {
      cut[edge_of[i]] = EdgeCut::None;
      ++out.pruned_edges;
    }
  return out;
}

MergeResult merge_floating_pieces(const TetVolume& volume, const EdgeGraph& graph,
                                  std::vector<EdgeCut>& cut) {
  MergeResult out;
  const auto nv = volume.points.size();
  UnionFind uf(nv);
  for (std::size_t e = 0; e < cut.size(); ++e)
    if (cut[e] == EdgeCut::None) uf.unite(graph.edges[e][0], graph.edges[e][1]);
  std::vector<std::int32_t> piece;
  const auto np = static_cast<std::size_t>(uf.labels(piece));
  std::vector<std::uint8_t> reached(np, 0);
  for (std::uint32_t v = 0; v < nv; ++v)
    if (is_hull(volume, v)) reached[piece[v]] = 1;
  out.floating = np - static_cast<std::size_t>(std::count(reached.begin(), reached.end(), 1));
  if (out.floating == 0) return out;
  // Pieces joined by additional edges, both directions: (piece, neighbour piece, edge).
  struct Link {
    std::int32_t from, to;
    std::uint32_t edge;
    bool operator<(const Link& o) const { return std::tie(from, to, edge) < std::tie(o.from, o.to, o.edge); }
  };
  std::vector<Link> links;
  for (std::uint32_t e = 0; e < cut.size(); ++e) {
    if (cut[e] != EdgeCut::Additional) continue;
    const auto a = piece[graph.edges[e][0]], b = piece[graph.edges[e][1]];
    if (a == b) continue;
    links.push_back({a, b, e});
    links.push_back({b, a, e});
  }
  std::sort(links.begin(), links.end());
  std::vector<std::size_t> first(np + 1, 0);
  for (const auto& l : links) ++first[l.from + 1];
  for (std::size_t p = 0; p < np; ++p) first[p + 1] += first[p];
  // Breadth first from the pieces on ∂H: each floating piece reached gets the piece it was
  // reached from as parent.
  std::vector<std::int32_t> parent(np, -1);
  std::queue<std::int32_t> queue;
  for (std::size_t p = 0; p < np; ++p)
    if (reached[p]) queue.push(static_cast<std::int32_t>(p));
  while (!queue.empty()) {
    const auto p = queue.front();
    queue.pop();
    for (auto i = first[p]; i < first[p + 1]; ++i) {
      const auto q = links[i].to;
      if (reached[q]) continue;
      reached[q] = 1;
      parent[q] = p;
      ++out.merged;
      queue.push(q);
    }
  }
  for (const auto& l : links)
    if (parent[l.from] == l.to) {
      cut[l.edge] = EdgeCut::None;
      ++out.uncut_edges;
    }
  out.unmerged = out.floating - out.merged;
  return out;
}

GrowthResult grow_balls(const TetVolume& volume, const EdgeGraph& graph,
                        const std::vector<std::array<std::uint32_t, 6>>& tet_edges,
                        std::span<const double> priority, const std::vector<std::int32_t>& point_piece,
                        const std::vector<std::uint8_t>& grow, std::vector<EdgeCut>& cut) {
  const auto nv = volume.points.size();
  MOLDCELL_ASSERT(priority.size() == nv && point_piece.size() == nv && cut.size() == graph.edges.size());
  // Seed of each piece: its ∂H point of least distance, else (floating) its point of least distance.
  std::vector<std::uint32_t> seed(grow.size(), kNone);
  std::vector<std::uint8_t> seed_on_hull(grow.size(), 0);
  for (std::uint32_t v = 0; v < nv; ++v) {
    const auto p = point_piece[v];
    if (!grow[p]) continue;
    const bool hull = is_hull(volume, v);
    auto& s = seed[p];
    if (s == kNone || (hull && !seed_on_hull[p]) ||
        (hull == static_cast<bool>(seed_on_hull[p]) && priority[v] < priority[s])) {
      s = v;
      seed_on_hull[p] = hull;
    }
  }
  if (std::all_of(seed.begin(), seed.end(), [](auto s) { return s == kNone; })) return {};
  BallGrowth growth(volume, graph, tet_edges, priority, cut);
  for (auto s : seed)
    if (s != kNone) growth.seed(s);
  return growth.run();
}

Completion complete_cut_layout(const CutVolume& cv, std::span<const double> priority, double object_area_mm2,
                               const CompletionParams& params, std::vector<EdgeCut>& cut) {
  Completion out;
  auto& s = out.stats;
  const auto area = edge_dual_area(cv.volume, cv.graph, cv.tet_edges);
  const double min_area = params.enabled ? params.min_patch_area_rel * object_area_mm2 : 0.0;
  const auto pruned = prune_small_patches(cv.tet_edges, area, min_area, cut);
  s.paper_edges = pruned.edges;
  s.paper_patches = pruned.patches;
  s.paper_area_mm2 = pruned.area_mm2;
  for (double a : pruned.patch_area_mm2)
    s.patch_area_rel.push_back(object_area_mm2 > 0 ? a / object_area_mm2 : 0.0);
  s.pruned_edges = pruned.pruned_edges;
  s.pruned_patches = pruned.pruned_patches;
  s.pruned_area_mm2 = pruned.pruned_area_mm2;
  if (!params.enabled) {
    out.complex = cut_complex(cv, cut);
    return out;
  }
  if (params.merge_floating) {
    const auto merged = merge_floating_pieces(cv.volume, cv.graph, cut);
    s.floating_pieces = merged.floating;
    s.merged_pieces = merged.merged;
    s.merge_uncut_edges = merged.uncut_edges;
    s.unmerged_floating_pieces = merged.unmerged;
  }
  auto before = cut_complex(cv, cut);
  std::vector<std::uint8_t> grow(before.topology.pieces.size(), 0);
  for (std::size_t p = 0; p < grow.size(); ++p)
    if (before.topology.pieces[p].b1 > 0) {
      grow[p] = 1;
      ++s.pieces_with_handles;
      s.handles += static_cast<std::size_t>(before.topology.pieces[p].b1);
    }
  if (s.pieces_with_handles == 0) {
    out.complex = std::move(before);
    return out;
  }
  const auto grown = grow_balls(cv.volume, cv.graph, cv.tet_edges, priority, before.point_piece, grow, cut);
  s.completion_edges = grown.cut_edges;
  s.forced_vertices = grown.forced_vertices;
  for (std::size_t e = 0; e < cut.size(); ++e)
    if (cut[e] == EdgeCut::Topological) s.completion_area_mm2 += area[e];
  out.complex = cut_complex(cv, cut);
  return out;
}

}  // namespace moldcell::planner
