#pragma once
// Betti numbers of the cut complex (see cut_topology.hpp for the method).

#include <array>
#include <cstdint>
#include <vector>

#include <moldcell/planner/cut_topology.hpp>
#include <moldcell/planner/tet_volume.hpp>

#include "edge_graph.hpp"

namespace moldcell::planner {

struct CutComplex {
  CutTopology topology;
  /// Per point, its piece (index into topology.pieces).
  std::vector<std::int32_t> point_piece;
};

/// `cut` per edge id (non-zero = cut); `tet_neighbors` as from TetGen (-1 on the boundary);
/// `object_face_shell` per object face; `shells` their count.
CutComplex cut_complex(const TetVolume& volume, const std::vector<std::array<std::int32_t, 4>>& tet_neighbors,
                       const EdgeGraph& graph, const std::vector<std::array<std::uint32_t, 6>>& tet_edges,
                       const std::vector<std::uint8_t>& cut,
                       const std::vector<std::int32_t>& object_face_shell, int shells);

}  // namespace moldcell::planner
