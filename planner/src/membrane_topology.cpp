#include "membrane_topology.hpp"

#include <algorithm>
#include <utility>

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

namespace moldcell::planner::detail {
namespace {

// The slot i of face t whose edge t[i]–t[(i+1)%3] joins a and b (either direction), or -1.
int edge_slot(const std::array<std::uint32_t, 3>& t, std::uint32_t a, std::uint32_t b) {
  for (int i = 0; i < 3; ++i) {
    const auto u = t[i], w = t[(i + 1) % 3];
    if ((u == a && w == b) || (u == b && w == a)) return i;
  }
  return -1;
}

}  // namespace

void for_range(std::size_t n, bool parallel, const std::function<void(std::size_t, std::size_t)>& body) {
  if (!parallel || n < 4096) {
    body(0, n);
    return;
  }
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 1024),
                    [&](const tbb::blocked_range<std::size_t>& r) { body(r.begin(), r.end()); });
}

MembraneTopology build_topology(const std::vector<std::array<std::uint32_t, 3>>& faces,
                                std::size_t point_count, const std::vector<std::uint8_t>& face_kind,
                                bool parallel) {
  const std::size_t nf = faces.size();
  MembraneTopology topo;
  // Vertex → face incidence (CSR), faces in increasing order per vertex.
  auto& offset = topo.slot_offset;
  offset.assign(point_count + 1, 0);
  for (const auto& t : faces)
    for (auto v : t) ++offset[v + 1];
  for (std::size_t v = 0; v < point_count; ++v) offset[v + 1] += offset[v];
  std::unique_ptr<std::uint32_t[]> incident(new std::uint32_t[offset.back()]);
  {
    std::vector<std::uint32_t> cursor(offset.begin(), offset.end() - 1);
    for (std::size_t f = 0; f < nf; ++f)
      for (auto v : faces[f]) incident[cursor[v]++] = static_cast<std::uint32_t>(f);
  }

  topo.face_neighbour.assign(nf, {kNoFace, kNoFace, kNoFace});
  // At most two ring entries per incident face (uninitialised: only counted entries are read).
  const std::size_t slots = 2 * std::size_t(offset.back());
  topo.ring.reset(new std::uint32_t[slots]);
  topo.ring_faces.reset(new std::uint8_t[slots]);
  topo.ring_feature.reset(new std::uint8_t[slots]);
  topo.ring_count.assign(point_count, 0);

  for_range(point_count, parallel, [&](std::size_t begin, std::size_t end) {
    std::vector<std::pair<std::uint32_t, std::uint32_t>> pairs;  // (neighbour, face)
    for (std::size_t v = begin; v < end; ++v) {
      pairs.clear();
      for (auto k = offset[v]; k < offset[v + 1]; ++k) {
        const auto f = incident[k];
        for (auto w : faces[f])
          if (w != v) pairs.emplace_back(w, f);
      }
      std::sort(pairs.begin(), pairs.end());
      pairs.erase(std::unique(pairs.begin(), pairs.end()), pairs.end());
      const std::size_t out = topo.ring_begin(v);
      std::uint32_t n = 0;
      for (std::size_t i = 0; i < pairs.size();) {
        std::size_t j = i;
        while (j < pairs.size() && pairs[j].first == pairs[i].first) ++j;
        const std::size_t count = j - i;
        const auto w = pairs[i].first;
        const bool manifold_same_kind =
            count == 2 && face_kind[pairs[i].second] == face_kind[pairs[i + 1].second];
        topo.ring[out + n] = w;
        topo.ring_faces[out + n] = static_cast<std::uint8_t>(std::min<std::size_t>(count, 255));
        topo.ring_feature[out + n] = manifold_same_kind ? 0 : 1;
        ++n;
        if (manifold_same_kind && v < w) {
          const auto f1 = pairs[i].second, f2 = pairs[i + 1].second;
          const auto vv = static_cast<std::uint32_t>(v);
          const int s1 = edge_slot(faces[f1], vv, w), s2 = edge_slot(faces[f2], vv, w);
          if (s1 >= 0 && s2 >= 0) {
            topo.face_neighbour[f1][s1] = f2;
            topo.face_neighbour[f2][s2] = f1;
          }
        }
        i = j;
      }
      topo.ring_count[v] = n;
    }
  });
  return topo;
}

std::uint32_t label_patches(std::vector<std::array<std::uint32_t, 3>>& faces, MembraneTopology& topology,
                            std::vector<std::uint32_t>& face_patch, bool orient) {
  auto& nb = topology.face_neighbour;
  face_patch.assign(faces.size(), kNoFace);
  std::uint32_t patches = 0;
  std::vector<std::uint32_t> stack;
  for (std::size_t seed = 0; seed < faces.size(); ++seed) {
    if (face_patch[seed] != kNoFace) continue;
    const std::uint32_t id = patches++;
    face_patch[seed] = id;
    stack.push_back(static_cast<std::uint32_t>(seed));
    while (!stack.empty()) {
      const auto f = stack.back();
      stack.pop_back();
      for (int s = 0; s < 3; ++s) {
        const auto g = nb[f][s];
        if (g == kNoFace || face_patch[g] != kNoFace) continue;
        face_patch[g] = id;
        stack.push_back(g);
        if (!orient) continue;
        const auto a = faces[f][s], b = faces[f][(s + 1) % 3];
        const int sg = edge_slot(faces[g], a, b);
        if (sg >= 0 && faces[g][sg] == a) {
          // g runs along the shared edge in the same direction as f: flip it. Reversing
          // (g0, g1, g2) to (g0, g2, g1) turns edge slots (0, 1, 2) into old (2, 1, 0).
          std::swap(faces[g][1], faces[g][2]);
          std::swap(nb[g][0], nb[g][2]);
        }
      }
    }
  }
  return patches;
}

}  // namespace moldcell::planner::detail
