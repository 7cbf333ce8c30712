#include "cut_topology_impl.hpp"

#include <algorithm>
#include <numeric>

#include <moldcell/core/error.hpp>

#include "union_find.hpp"

namespace moldcell::planner {
namespace {
// Local edges of the face opposite corner k (kTetEdges numbering).
constexpr int kFaceEdges[4][3] = {{3, 4, 5}, {1, 2, 5}, {0, 2, 4}, {0, 1, 3}};
}  // namespace

CutComplex cut_complex(const TetVolume& volume, const std::vector<std::array<std::int32_t, 4>>& tet_neighbors,
                       const EdgeGraph& graph, const std::vector<std::array<std::uint32_t, 6>>& tet_edges,
                       const std::vector<std::uint8_t>& cut,
                       const std::vector<std::int32_t>& object_face_shell, int shells) {
  const auto nv = volume.points.size();
  const auto ne = graph.edges.size();
  const auto nt = volume.tets.size();
  MOLDCELL_ASSERT(cut.size() == ne && tet_edges.size() == nt && tet_neighbors.size() == nt);

  // Pieces: components of the vertices over kept edges.
  UnionFind pieces_uf(nv);
  for (std::size_t e = 0; e < ne; ++e)
    if (!cut[e]) pieces_uf.unite(graph.edges[e][0], graph.edges[e][1]);
  std::vector<std::int32_t> piece;
  const int np = pieces_uf.labels(piece);

  // χ per piece and the complement components. Complement nodes: tets [0, nt), then the
  // outside of ∂H (nt), then the inside of each shell (nt + 1 + s). Removed faces and edges
  // always lie in a removed tet, so they need no node of their own: a removed interior face
  // joins its two tets (the tets around a cut edge are joined through the faces that contain
  // it), a removed boundary face joins its tet to the outside or to its shell's inside.
  std::vector<long long> chi(np, 0);
  for (std::size_t v = 0; v < nv; ++v) ++chi[piece[v]];
  for (std::size_t e = 0; e < ne; ++e)
    if (!cut[e]) --chi[piece[graph.edges[e][0]]];
  const auto outside = static_cast<std::uint32_t>(nt);
  UnionFind comp(nt + 1 + shells);
  // The shell of each object point, for the boundary faces and the pieces' contact with M.
  std::vector<std::int32_t> point_shell(nv, -1);
  for (std::size_t f = 0; f < volume.object_faces.size(); ++f)
    for (auto i : volume.object_faces[f]) point_shell[i] = object_face_shell[f];
  std::vector<std::uint8_t> tet_removed(nt, 0);
  for (std::size_t t = 0; t < nt; ++t) {
    std::uint8_t mask = 0;
    for (int e = 0; e < 6; ++e)
      if (cut[tet_edges[t][e]]) mask |= static_cast<std::uint8_t>(1u << e);
    tet_removed[t] = mask != 0;
    if (!mask) --chi[piece[volume.tets[t][0]]];
    for (int k = 0; k < 4; ++k) {
      const auto nb = tet_neighbors[t][k];
      if (nb >= 0 && static_cast<std::size_t>(nb) < t) continue;  // each face once
      const bool face_removed =
          (mask >> kFaceEdges[k][0] & 1) | (mask >> kFaceEdges[k][1] & 1) | (mask >> kFaceEdges[k][2] & 1);
      if (!face_removed) {
        ++chi[piece[volume.tets[t][(k + 1) % 4]]];
        continue;
      }
      // The removed open face is a face of this tet and of its neighbour (both removed).
      if (nb >= 0) {
        comp.unite(static_cast<std::uint32_t>(t), static_cast<std::uint32_t>(nb));
      } else {
        const auto corner = volume.tets[t][(k + 1) % 4];
        const bool on_hull = volume.point_kind[corner] == static_cast<std::uint8_t>(PointKind::Hull);
        const std::uint32_t node =
            on_hull ? outside : outside + 1 + static_cast<std::uint32_t>(point_shell[corner]);
        comp.unite(static_cast<std::uint32_t>(t), node);
      }
    }
  }
  // Boundary contact of the pieces; adjacency of pieces and complement components through the
  // (kept) corners of removed tets.
  std::vector<std::pair<std::uint32_t, std::int32_t>> links;  // (complement root, piece)
  for (std::size_t v = 0; v < nv; ++v) {
    if (volume.point_kind[v] == static_cast<std::uint8_t>(PointKind::Hull))
      links.emplace_back(comp.find(outside), piece[v]);
    else if (volume.point_kind[v] == static_cast<std::uint8_t>(PointKind::Object) && point_shell[v] >= 0)
      links.emplace_back(comp.find(outside + 1 + static_cast<std::uint32_t>(point_shell[v])), piece[v]);
  }
  for (std::size_t t = 0; t < nt; ++t) {
    if (!tet_removed[t]) continue;
    const auto root = comp.find(static_cast<std::uint32_t>(t));
    for (auto v : volume.tets[t]) links.emplace_back(root, piece[v]);
  }
  std::sort(links.begin(), links.end());
  links.erase(std::unique(links.begin(), links.end()), links.end());
  // Dense numbering of the complement components that exist.
  std::vector<std::uint32_t> roots;
  for (std::uint32_t x = 0; x < nt + 1 + shells; ++x)
    if ((x >= nt || tet_removed[x]) && comp.find(x) == x) roots.push_back(x);
  auto root_index = [&](std::uint32_t r) {
    return static_cast<std::uint32_t>(std::lower_bound(roots.begin(), roots.end(), r) - roots.begin());
  };
  const auto nk = static_cast<std::uint32_t>(roots.size());

  CutComplex out;
  std::vector<std::size_t> piece_vertices(np, 0), piece_tets(np, 0);
  std::vector<std::uint8_t> touches(np, 0);
  for (std::size_t v = 0; v < nv; ++v) {
    ++piece_vertices[piece[v]];
    if (volume.point_kind[v] == static_cast<std::uint8_t>(PointKind::Hull)) touches[piece[v]] = 1;
  }
  for (std::size_t t = 0; t < nt; ++t)
    if (!tet_removed[t]) ++piece_tets[piece[volume.tets[t][0]]];
  std::vector<PieceTopology> tops(np);
  for (int c = 0; c < np; ++c) {
    // S³ minus piece c: every complement component and every other piece, joined by links.
    UnionFind rest(nk + np);
    for (const auto& [r, p] : links)
      if (p != c) rest.unite(root_index(r), nk + static_cast<std::uint32_t>(p));
    std::size_t components = 0;
    for (std::uint32_t x = 0; x < nk + np; ++x)
      if (x != nk + static_cast<std::uint32_t>(c) && rest.find(x) == x) ++components;
    auto& top = tops[c];
    top.vertices = piece_vertices[c];
    top.tets = piece_tets[c];
    top.touches_hull = touches[c] != 0;
    top.b2 = static_cast<int>(components) - 1;
    top.b1 = static_cast<int>(1 - chi[c] + top.b2);
  }
  // Largest first; renumber the point labels to match.
  std::vector<int> order(np);
  std::iota(order.begin(), order.end(), 0);
  std::stable_sort(order.begin(), order.end(), [&](int a, int b) { return tops[a].tets > tops[b].tets; });
  std::vector<std::int32_t> rank(np);
  for (int i = 0; i < np; ++i) rank[order[i]] = i;
  for (int i = 0; i < np; ++i) {
    out.topology.pieces.push_back(tops[order[i]]);
    if (tops[order[i]].tets == 0) {
      ++out.topology.crumbs;
      continue;
    }
    if (tops[order[i]].b1 > 0) ++out.topology.pieces_with_handles;
    if (!tops[order[i]].touches_hull) ++out.topology.pieces_off_shell;
    if (tops[order[i]].b2 > 0) ++out.topology.pieces_with_voids;
  }
  out.point_piece.resize(nv);
  for (std::size_t v = 0; v < nv; ++v) out.point_piece[v] = rank[piece[v]];
  return out;
}

}  // namespace moldcell::planner
