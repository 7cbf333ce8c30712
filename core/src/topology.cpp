#include "topology.hpp"

#include <algorithm>
#include <array>
#include <unordered_map>

namespace moldcell::core::detail {

EdgeTable build_edge_table(const Mesh& mesh, const std::vector<bool>& skip_face) {
  struct Record {
    std::uint64_t key;
    std::uint32_t face;
    bool forward;
  };
  std::vector<Record> records;
  records.reserve(mesh.triangles.size() * 3);
  for (std::size_t f = 0; f < mesh.triangles.size(); ++f) {
    if (skip_face[f]) continue;
    const auto& t = mesh.triangles[f];
    for (int k = 0; k < 3; ++k) {
      const std::uint32_t u = t[static_cast<std::size_t>(k)], v = t[static_cast<std::size_t>((k + 1) % 3)];
      if (u == v) continue;
      const std::uint32_t a = std::min(u, v), b = std::max(u, v);
      records.push_back({(std::uint64_t{a} << 32) | b, static_cast<std::uint32_t>(f), u == a});
    }
  }
  std::sort(records.begin(), records.end(), [](const Record& x, const Record& y) {
    return x.key != y.key ? x.key < y.key : x.face < y.face;
  });
  EdgeTable table;
  table.half_edges.reserve(records.size());
  for (std::size_t i = 0; i < records.size();) {
    std::size_t j = i;
    while (j < records.size() && records[j].key == records[i].key) ++j;
    Edge e;
    e.a = static_cast<std::uint32_t>(records[i].key >> 32);
    e.b = static_cast<std::uint32_t>(records[i].key & 0xFFFFFFFFu);
    e.faces = static_cast<std::uint32_t>(j - i);
    e.first = static_cast<std::uint32_t>(table.half_edges.size());
    e.opposite = e.faces == 2 && records[i].forward != records[i + 1].forward;
    for (std::size_t k = i; k < j; ++k) table.half_edges.push_back({records[k].face, records[k].forward});
    table.edges.push_back(e);
    i = j;
  }
  return table;
}

std::size_t count_duplicate_faces(const Mesh& mesh) {
  std::vector<std::array<std::uint32_t, 3>> sorted;
  sorted.reserve(mesh.triangles.size());
  for (auto t : mesh.triangles) {
    std::sort(t.begin(), t.end());
    if (t[0] != t[1] && t[1] != t[2]) sorted.push_back(t);
  }
  std::sort(sorted.begin(), sorted.end());
  std::size_t dup = 0;
  for (std::size_t i = 1; i < sorted.size(); ++i) dup += sorted[i] == sorted[i - 1];
  return dup;
}

std::size_t count_nonmanifold_vertices(const Mesh& mesh, const std::vector<bool>& skip_face,
                                       const EdgeTable& edges) {
  // CSR vertex -> faces.
  const std::size_t nv = mesh.vertices.size();
  std::vector<std::uint32_t> offset(nv + 1, 0);
  for (std::size_t f = 0; f < mesh.triangles.size(); ++f)
    if (!skip_face[f])
      for (auto v : mesh.triangles[f]) ++offset[v + 1];
  for (std::size_t i = 0; i < nv; ++i) offset[i + 1] += offset[i];
  std::vector<std::uint32_t> faces(offset[nv]);
  std::vector<std::uint32_t> fill(offset.begin(), offset.end() - 1);
  for (std::size_t f = 0; f < mesh.triangles.size(); ++f)
    if (!skip_face[f])
      for (auto v : mesh.triangles[f]) faces[fill[v]++] = static_cast<std::uint32_t>(f);

  auto edge_faces = [&](std::uint32_t u, std::uint32_t v) -> std::uint32_t {
    const std::uint32_t a = std::min(u, v), b = std::max(u, v);
    auto it = std::lower_bound(edges.edges.begin(), edges.edges.end(), std::pair{a, b},
                               [](const Edge& e, const std::pair<std::uint32_t, std::uint32_t>& k) {
                                 return e.a != k.first ? e.a < k.first : e.b < k.second;
                               });
    return it != edges.edges.end() && it->a == a && it->b == b ? it->faces : 0;
  };

  std::size_t count = 0;
  std::vector<std::pair<std::uint32_t, std::uint32_t>> spokes;  // (other endpoint, local face)
  for (std::uint32_t v = 0; v < nv; ++v) {
    const std::uint32_t begin = offset[v], end = offset[v + 1];
    const std::uint32_t n = end - begin;
    if (n < 2) continue;
    spokes.clear();
    for (std::uint32_t i = 0; i < n; ++i) {
      const auto& t = mesh.triangles[faces[begin + i]];
      for (auto w : t)
        if (w != v) spokes.push_back({w, i});
    }
    std::sort(spokes.begin(), spokes.end());
    DisjointSets fans(n);
    std::uint32_t groups = n;
    for (std::size_t i = 0; i + 1 < spokes.size(); ++i)
      if (spokes[i].first == spokes[i + 1].first && edge_faces(v, spokes[i].first) == 2)
        groups -= fans.unite(spokes[i].second, spokes[i + 1].second);
    count += groups > 1;
  }
  return count;
}

std::vector<std::vector<std::uint32_t>> boundary_loops(const EdgeTable& edges) {
  // Directed boundary edges, oriented as their single face walks them.
  std::unordered_multimap<std::uint32_t, std::uint32_t> next;
  for (const auto& e : edges.edges) {
    if (e.faces != 1) continue;
    const auto& h = edges.half_edges[e.first];
    if (h.forward)
      next.emplace(e.a, e.b);
    else
      next.emplace(e.b, e.a);
  }
  std::vector<std::vector<std::uint32_t>> loops;
  while (!next.empty()) {
    auto it = next.begin();
    const std::uint32_t start = it->first;
    std::vector<std::uint32_t> loop{start};
    std::uint32_t cur = it->second;
    next.erase(it);
    while (cur != start) {
      loop.push_back(cur);
      auto n = next.find(cur);
      if (n == next.end()) break;  // an open chain through a non-manifold vertex
      cur = n->second;
      next.erase(n);
    }
    loops.push_back(std::move(loop));
  }
  return loops;
}

std::vector<std::uint32_t> face_components(std::size_t face_count, const EdgeTable& edges) {
  DisjointSets sets(face_count);
  for (const auto& e : edges.edges)
    for (std::uint32_t k = 1; k < e.faces; ++k)
      sets.unite(edges.half_edges[e.first].face, edges.half_edges[e.first + k].face);
  std::vector<std::uint32_t> id(face_count);
  std::unordered_map<std::uint32_t, std::uint32_t> compact;
  for (std::size_t f = 0; f < face_count; ++f) {
    const auto root = sets.find(static_cast<std::uint32_t>(f));
    auto [it, inserted] = compact.try_emplace(root, static_cast<std::uint32_t>(compact.size()));
    id[f] = it->second;
  }
  return id;
}

}  // namespace moldcell::core::detail
