#pragma once
// Edge topology of a non-manifold triangle surface (the cut layout C), shared by membrane
// extraction (patches, orientation, polyline vertices) and smoothing (neighbour rings, feature
// polylines). Flat arrays only: a vertex→face incidence list, then per vertex its sorted ring of
// neighbours with the number of faces on each edge.

#include <array>
#include <cstddef>
#include <cstdint>
#include <functional>
#include <memory>
#include <vector>

namespace moldcell::planner::detail {

inline constexpr std::uint32_t kNoFace = 0xffffffffu;

struct MembraneTopology {
  /// Ring of vertex v: entries ring_begin(v) .. ring_end(v), neighbours sorted by id. Rings are
  /// stored at an upper bound of their size (two entries per incident face), without compaction.
  std::vector<std::uint32_t> slot_offset;  ///< per vertex + 1: incident faces before it
  std::vector<std::uint32_t> ring_count;   ///< per vertex: its number of neighbours
  std::unique_ptr<std::uint32_t[]> ring;
  /// Per ring entry: number of faces on the edge (saturates at 255).
  std::unique_ptr<std::uint8_t[]> ring_faces;
  /// Per ring entry: 1 when the edge is a feature edge: not exactly two faces, or two faces of
  /// different kinds.
  std::unique_ptr<std::uint8_t[]> ring_feature;
  /// Per face and edge slot i (edge faces[i]–faces[(i+1)%3]): the face across that edge when the
  /// edge is manifold and both faces have the same kind, else kNoFace.
  std::vector<std::array<std::uint32_t, 3>> face_neighbour;

  std::size_t ring_begin(std::size_t v) const { return 2 * std::size_t(slot_offset[v]); }
  std::size_t ring_end(std::size_t v) const { return ring_begin(v) + ring_count[v]; }
  bool on_feature(std::size_t v) const {
    for (auto k = ring_begin(v); k < ring_end(v); ++k)
      if (ring_feature[k]) return true;
    return false;
  }
};

MembraneTopology build_topology(const std::vector<std::array<std::uint32_t, 3>>& faces,
                                std::size_t point_count, const std::vector<std::uint8_t>& face_kind,
                                bool parallel);

/// Labels the patches (components of face_neighbour) in order of their first face and, when
/// `orient` is set, flips faces (and updates face_neighbour) so that neighbours in a patch
/// traverse their shared edge in opposite directions. Returns the number of patches.
std::uint32_t label_patches(std::vector<std::array<std::uint32_t, 3>>& faces, MembraneTopology& topology,
                            std::vector<std::uint32_t>& face_patch, bool orient);

/// Runs body(begin, end) over [0, n) in parallel chunks (TBB) or in one call.
void for_range(std::size_t n, bool parallel, const std::function<void(std::size_t, std::size_t)>& body);

}  // namespace moldcell::planner::detail
