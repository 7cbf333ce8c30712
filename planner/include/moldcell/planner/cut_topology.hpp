#pragma once
// Topology of the silicone pieces after cutting the mold volume along every membrane.
//
// How it is computed: the cut complex X is the tet complex of O minus the open star of every
// cut edge (every edge, triangle and tet that contains a cut edge is removed; no vertex is).
// X deformation-retracts onto O minus the membranes, because the removed simplices are exactly
// the ones the marching-tetrahedra membrane passes through. The pieces are the connected
// components of X (union-find over the kept edges). For each piece P, with Z2 coefficients:
//   b0(P) = 1,  b3(P) = 0 (a proper subcomplex of R³),
//   b2(P) = b0(S³ \ P) − 1 (Alexander duality), counted by union-find over the removed
//           simplices, the other pieces, the outside of ∂H and the inside of each shell of M,
//   b1(P) = b0 − χ(P) + b2, χ(P) = V − E + F − T over P's simplices.
// Everything is linear in the size of the complex. A piece can come off when it is a ball:
// connected, touching ∂H (the shell), b1 = 0 (no handle around the object) and b2 = 0 (no
// enclosed void). A void inside a piece is silicone wrapped all round something: a shell of M the
// piece alone surrounds (debris such as a zero-volume shell left at a thin tip by a voxel rebuild:
// core::tiny_shells), or a membrane blister, a closed slit around a crumb, which the metamold
// cannot form (its fin would float inside the silicone).

#include <vector>

namespace moldcell::planner {

struct PieceTopology {
  std::size_t vertices = 0;
  std::size_t tets = 0;  ///< tets of the piece that no membrane crosses
  bool touches_hull = false;
  int b1 = 0;  ///< handles (loops that cannot be contracted in the piece)
  int b2 = 0;  ///< enclosed voids: shells of M or membrane blisters wrapped whole
};

struct CutTopology {
  std::vector<PieceTopology> pieces;  ///< by size, largest first
  /// Every piece is connected by construction; these summarise the pass criterion.
  int pieces_with_handles = 0;  ///< b1 > 0
  int pieces_off_shell = 0;     ///< no contact with ∂H (floating silicone)
  int pieces_with_voids = 0;    ///< b2 > 0 (silicone enclosing a void)
  /// Pieces without a single whole tet: points whose every edge is cut, a crumb of less than
  /// one tet of silicone wrapped in membranes. Listed in `pieces` but not in the counts above.
  int crumbs = 0;
  /// Every piece (crumbs aside) is a ball that comes off its shell: b1 = 0, b2 = 0, on ∂H.
  bool all_balls() const {
    return pieces_with_handles == 0 && pieces_off_shell == 0 && pieces_with_voids == 0;
  }
};

}  // namespace moldcell::planner
