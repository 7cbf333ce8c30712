#pragma once
// Step 8 of the planner (paper §4.3, DESIGN.md step 8): the cut layout C as a triangle surface,
// extracted from the 6 cut flags of every tet by a non-manifold marching-tetrahedra table of all
// 64 cases (× the parting/additional kind of each cut edge).
//
// The construction, and why it is consistent across shared faces by construction:
//
// 1. Candidate vertices of a tet (local numbering, used by MarchingCase):
//      0–5  midpoint of local edge e (kTetEdges numbering),
//      6–9  centroid of face f = 6 + i, the face opposite corner i,
//      10   centroid of the tet.
//    A global vertex is identified by its edge (corner pair), face (corner triple) or tet, so two
//    tets that use the same edge midpoint or face centre share that vertex.
// 2. Each face's trace (the segments of C on that face) is a function of the face alone: which of
//    its 3 edges are cut and with which kind.
//      0 cut edges: nothing;
//      1 cut edge e: the segment m_e–c_f (the membrane reaches into the face and ends at its
//        centre: an open membrane);
//      2 cut edges e, g of the same kind: the segment m_e–m_g (classic marching tetrahedra);
//      2 cut edges of different kinds: m_e–c_f and m_g–c_f (a patch boundary through the centre);
//      3 cut edges: m_e–c_f, m_g–c_f, m_h–c_f (three regions of the face meet at its centre).
//    Both tets sharing a face therefore see the same segments, and every segment is used by
//    exactly one triangle of each tet: across an interior face C is closed; on M or ∂H the
//    segments are C's boundary there.
// 3. Inside the tet the face segments are joined up:
//    - if every midpoint and centre on them has at most two segments and all segments of a
//      connected chain share a kind, each chain is triangulated by itself: a closed loop as a
//      polygon (3 midpoints: the tet corner cut off; 4 midpoints: the quad between two edge
//      pairs), an open chain (it ends at the centres of two 1-cut faces) as the polygon closed by
//      the chord between its ends, which is a free boundary inside the tet;
//    - otherwise (a face centre with three segments, or a kind change along the chain) every
//      segment is coned to the tet centre: a 3-cut face gives a junction line from its centre to
//      the tet centre, a 1-cut face a free-boundary edge from its centre to the tet centre.
//
// Of the 64 masks, the 15 that a labelling of the 4 corners can produce (the Bell number;
// 0, 7, 25, 30, 31, 42, 45, 47, 51, 52, 55, 59, 61, 62, 63) give surfaces without free
// boundaries that separate the labelled corners; the other 49 contain a face with exactly one cut
// edge and give open membranes whose free boundary runs through the tet's interior. See the
// mold-planner notes §8.1.
//
// Units: mm (those of the volume).

#include <array>
#include <cstdint>
#include <vector>

#include <moldcell/core/config.hpp>
#include <moldcell/core/error.hpp>
#include <moldcell/core/math.hpp>
#include <moldcell/core/progress.hpp>
#include <moldcell/planner/tet_volume.hpp>

namespace moldcell::planner {

/// Which membrane a face of C belongs to (cut_layout.ply colours: parting blue, additional red).
enum class MembraneKind : std::uint8_t { Parting = 0, Additional = 1 };

/// What holds a vertex of C in place during smoothing.
enum class MembranePoint : std::uint8_t {
  Interior = 0,  ///< inside the volume, on one patch: smoothed freely
  Object = 1,    ///< on M: slides along M (re-projected)
  Hull = 2,      ///< on ∂H: slides along ∂H (re-projected)
  Polyline = 3,  ///< inside the volume on a feature polyline: where patches meet (non-manifold
                 ///< edge or kind change) or where a membrane ends (free boundary)
};

/// The cut layout C: a possibly non-manifold, possibly open triangle surface.
/// Invariants: every index < points.size(); face_kind, face_patch and face_tet have one entry per
/// face, point_constraint one per point; faces of one patch are connected through manifold edges
/// (exactly two faces) of the same kind and, when it is orientable, consistently oriented.
struct MembraneSurface {
  std::vector<core::Vec3> points;                   ///< mm
  std::vector<std::array<std::uint32_t, 3>> faces;  ///< triangles
  std::vector<std::uint8_t> face_kind;              ///< MembraneKind per face
  std::vector<std::uint32_t> face_patch;            ///< patch id per face, 0 .. patch_count-1
  std::vector<std::uint32_t> face_tet;              ///< the tet the face was extracted in
  std::vector<std::uint8_t> point_constraint;       ///< MembranePoint per point
  std::uint32_t patch_count = 0;
};

struct MembraneParams {
  /// Flip faces so that each orientable patch is consistently oriented (nicer shading in
  /// MeshLab; the area-weighted normals of the quality figures need it). Default true.
  bool orient_patches = true;
  /// Use all cores (TBB) for the per-vertex topology passes. The result is identical either
  /// way. Default true.
  bool parallel = true;
};
void describe(MembraneParams& p, core::FieldVisitor& v);

/// One entry of the marching table: the triangles of C inside a tet, over the local vertex
/// numbering above (0–5 edge midpoints, 6–9 face centres, 10 tet centre).
struct MarchingCase {
  static constexpr int kMaxTriangles = 12;
  std::uint8_t triangle_count = 0;
  std::array<std::array<std::uint8_t, 3>, kMaxTriangles> triangles{};
  std::array<std::uint8_t, kMaxTriangles> triangle_kind{};  ///< MembraneKind per triangle
  std::uint16_t used_vertices = 0;                          ///< bit l set when local vertex l is used
};

/// The three edges of face f (the face opposite corner f), in kTetEdges numbering.
inline constexpr std::array<std::array<int, 3>, 4> kTetFaceEdges{
    {{3, 4, 5}, {1, 2, 5}, {0, 2, 4}, {0, 1, 3}}};
inline constexpr int kTetCentre = 10;
inline constexpr int kLocalVertexCount = 11;

/// The table entry for a tet with cut edges `cut_mask` (6 bits) of which `additional_mask` are
/// additional membranes (bits outside cut_mask are ignored).
const MarchingCase& marching_case(std::uint8_t cut_mask, std::uint8_t additional_mask);

/// Extracts C from the cut flags. point_constraint is Object/Hull for the midpoints of edges and
/// centres of faces that lie on object_faces/hull_faces, Polyline for vertices on feature edges
/// inside the volume, Interior otherwise. Faces are ordered by tet.
/// Errors: InvalidArgument (cut arrays not one entry per tet, an index out of range),
/// Cancelled (progress->cancelled()).
core::Result<MembraneSurface> extract_membranes(const TetVolume& volume, const EdgeCuts& cuts,
                                                const MembraneParams& params = {},
                                                core::Progress* progress = nullptr);

}  // namespace moldcell::planner
