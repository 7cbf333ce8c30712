#pragma once
// The labelled tetrahedral mold volume O (the space between the outer hull ∂H and the object
// surface M) and the per-edge cut flags that the membrane stage turns into a surface.
//
// Invariants (check_invariants() verifies all but the face orientations):
// - every tet index < points.size(); every tet is positively oriented:
//   dot(p1 - p0, cross(p2 - p0, p3 - p0)) > 0;
// - M is a subcomplex: object_faces are faces of tets, oriented out of the object (the normal
//   points into O); hull_faces are faces of tets oriented out of the hull (away from O);
// - point_kind: 0 interior of O, 1 on M, 2 on ∂H (no point is on both: the hull is offset by
//   the mold margin);
// - hull_side.size() == hull_faces.size(), each 1 (∂H1) or 2 (∂H2) once partitioned.
// Units: mm.

#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include <moldcell/core/math.hpp>
#include <moldcell/core/mesh.hpp>

namespace moldcell::planner {

/// Local tet edge numbering shared by every stage: edge e joins corners kTetEdges[e][0] and
/// kTetEdges[e][1]: 0=(0,1) 1=(0,2) 2=(0,3) 3=(1,2) 4=(1,3) 5=(2,3).
inline constexpr std::array<std::array<int, 2>, 6> kTetEdges{
    {{0, 1}, {0, 2}, {0, 3}, {1, 2}, {1, 3}, {2, 3}}};

enum class PointKind : std::uint8_t { Interior = 0, Object = 1, Hull = 2 };

struct TetVolume {
  std::vector<core::Vec3> points;                          ///< mm
  std::vector<std::array<std::uint32_t, 4>> tets;          ///< positively oriented
  std::vector<std::uint8_t> point_kind;                    ///< PointKind per point
  std::vector<std::array<std::uint32_t, 3>> object_faces;  ///< M, oriented out of the object
  std::vector<std::array<std::uint32_t, 3>> hull_faces;    ///< ∂H, oriented out of the hull
  std::vector<std::uint8_t> hull_side;                     ///< per hull face: 1 = ∂H1, 2 = ∂H2
};

/// The cut flags on the tet edges, per tet (an edge shared by several tets has the same flags in
/// each of them).
struct EdgeCuts {
  /// Per tet, bit e set when local edge e (kTetEdges) is crossed by a membrane.
  std::vector<std::uint8_t> tet_edge_mask;
  /// Per tet, bit e set when the cut of edge e is an additional membrane (0 = parting surface).
  /// Only meaningful where the mask bit is set.
  std::vector<std::uint8_t> tet_edge_kind;
};

/// Labels of the cut volume, for display (volume.vtu) and the quality figures.
struct VolumeLabels {
  /// Per point: the part of ∂H its escape path ends on (1 = ∂H1, 2 = ∂H2).
  std::vector<std::uint8_t> point_side;
  /// Per tet: 1 or 2, the side most of its corners escape to.
  std::vector<std::uint8_t> tet_side;
  /// Per tet: the silicone piece (0-based) after cutting along every membrane; the piece of the
  /// majority of its corners (a tet crossed by a membrane spans two pieces).
  std::vector<std::int32_t> tet_piece;
  int piece_count = 0;
};

/// M as a Mesh over the volume's points (vertices not on M are dropped; outward orientation).
core::Mesh object_surface_mesh(const TetVolume& volume);
/// ∂H as a Mesh (outward orientation).
core::Mesh hull_surface_mesh(const TetVolume& volume);

/// Empty when the invariants above hold, otherwise the first violation in one sentence.
std::string check_invariants(const TetVolume& volume);

}  // namespace moldcell::planner
