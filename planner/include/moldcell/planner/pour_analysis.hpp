#pragma once
// Pour analysis (paper §5.2): where air stays trapped when a cavity is filled along a direction,
// and the choice of the two silicone pouring directions and the resin pouring direction.
//
// Input: the closed, outward-oriented boundary of the region the liquid fills (the resin cavity
// is M itself; a silicone cavity is the surface of one silicone piece). Units: mm.
//
// Persistence pairing. The height is f(x) = dot(x, dir). Vertices are taken by decreasing f
// (ties by index) and joined with their already-taken 1-ring neighbours (union–find). A vertex
// with no taken neighbour is a maximum; where components meet at a vertex s, every component but
// the one with the highest maximum dies and forms the pair (m, s). The component of the global
// maximum never dies: it is `top`, the pour point (sprue); the top of any further shell of the
// mesh never dies either and is not scored. A maximum traps air only where the surface is a
// ceiling: the area-weighted vertex normal n has dot(n, dir) > 0. Other maxima ("floor peaks",
// covered by the liquid) take part in the union–find but never count. Pairs with
// f(m) − f(s) ≤ 1e-9 × bbox diagonal (flat plateaus split by the index order) are not pairs.
//
// Relevance of a pair (m, s), c = f(s). Our reading of the paper, and why:
// * A is the part of the dying component above the saddle level: every face whose first-taken
//   vertex lies in the component, clipped to f > c with the linear interpolant of f (the exact
//   area of the superlevel set; faces lying flat at the saddle level add nothing, so the result
//   does not depend on how ties were ordered). This refines the vertex dual areas (1/3 of the
//   incident faces); the full area of those faces, kept per component, bounds it from above and
//   skips the evaluation of pairs that cannot reach the threshold.
// * T ("starting from the saddle, faces whose normal forms an angle less than α with the
//   direction") is read on the ceiling normal, i.e. the outward normal of the cavity, which at a
//   ceiling points into the mold wall above the liquid: a level ceiling has angle 0, a ceiling of
//   slope β has angle β. A ceiling flatter than α can be tilted to slope towards the saddle, so
//   the air under it runs out; steeper ones (the flanks of a dome, the walls of a chimney) keep
//   it. The opposite reading (the liquid-side normal, angle 180° − β at a ceiling) would put no
//   ceiling in T and no pocket could ever drain, so it cannot be meant. T is grown through shared
//   edges over faces of A with angle(n_face, dir) < α, from the faces of A incident to s. Where
//   the saddle lies on a level ceiling, the level faces of A are in T, so T crosses that ceiling
//   but only from s: a level ceiling is no free passage (tilted, it slopes one way), and a roof
//   that drains onto a ceiling ending in a wall away from s keeps its air.
// * Only ceiling faces (dot(n_face, dir) > 1e-6) can drain. The rest of A (vertical walls and
//   floors under the bubble) is wetted in proportion: relevance = area(A) × (ceiling area of A not
//   in T) / (ceiling area of A). So relevance = area(A) without tilt (α = 0) or when no ceiling
//   drains, as in the paper; relevance = 0 when every ceiling face of A drains — the literal
//   area(A − T) would keep the vertical wall under the high edge of a drained tilted roof.
// * A face counts in at most one relevant pair: a relevant pair claims the faces of A that did
//   not drain down to its saddle level, and a pocket that contains it (dies later, lower) counts
//   only the rest. Without this a dome on the roof of a larger pocket would be counted twice.
// These give: a dome in a ceiling (a pocket going up) is one relevant pair of relevance ≈ its
// area for any α below the slope of its flanks; a tilted flat roof of slope β is relevant for
// α < β and drains (relevance 0) for α > β; a convex cavity (a sphere) has no pair at all. Known
// limit (the paper's heuristic): the air is assumed to leave through the saddle only, and steep
// ceilings never drain, even where a tilt would turn them into floors.
//
// score(dir) = Σ relevance over the pairs with relevance ≥ relevance_threshold_mm2. Cost per
// direction: a sort and a union–find over the vertices, plus the faces of each dying component
// whose face-area bound reaches the threshold (small noise pairs cost O(1)).

#include <cstddef>
#include <cstdint>
#include <memory>
#include <span>
#include <vector>

#include <moldcell/core/config.hpp>
#include <moldcell/core/error.hpp>
#include <moldcell/core/math.hpp>
#include <moldcell/core/mesh.hpp>
#include <moldcell/core/progress.hpp>

namespace moldcell::planner {

namespace detail {
struct PourSurfaceData;  // adjacency, normals and areas; defined in pour_analysis.cpp
}  // namespace detail

struct PourParams {
  /// Tilt α the caster applies while pouring, degrees: ceilings flatter than α drain (see the
  /// header comment). Range [0, 45], default 10 (the paper leaves it unstated).
  double tilt_deg = 10.0;
  /// Pairs whose relevance is below this area are dropped, mm². Range [0, 1e6], default 0.5
  /// (the paper's "0.5 mm", read as an area).
  double relevance_threshold_mm2 = 0.5;
  /// Candidate silicone pouring directions, sampled on the sphere (Fibonacci, as for the parting
  /// directions). Range [6, 4096], default 64.
  int direction_samples = 64;
  /// Largest angle between the two silicone directions f1 and f2, degrees ("nearly aligned").
  /// Range [0, 90], default 20.
  double alignment_deg = 20.0;
  /// Opening (apex) angle of the cone around the bisector of f1 and f2 in which the resin
  /// direction is sampled, degrees; the half-angle is resin_cone_deg / 2. Range [0, 90],
  /// default 10 (paper: "opening angle of 10°", i.e. at most 5° from the bisector).
  double resin_cone_deg = 10.0;
  /// Directions sampled in the resin cone, the bisector included (1 = the bisector only).
  /// Range [1, 1000], default 24.
  int resin_cone_samples = 24;
};
void describe(PourParams& p, core::FieldVisitor& v);

/// One relevant max–saddle pair: air that stays trapped at `maximum` when pouring.
struct TrappedAir {
  core::Vec3 maximum;               ///< position of the maximum m, mm
  core::Vec3 saddle;                ///< position of the saddle s where its component dies, mm
  double height_mm = 0;             ///< persistence f(m) − f(s), mm (> 0)
  double area_mm2 = 0;              ///< area of A above the saddle level not claimed by a nested pair, mm²
  double ceiling_area_mm2 = 0;      ///< the part of area_mm2 on ceiling faces, mm²
  double drained_area_mm2 = 0;      ///< the part of ceiling_area_mm2 in T (drains with the tilt), mm²
  double relevance_mm2 = 0;         ///< area_mm2 × (ceiling − drained) / ceiling, mm² (≤ area_mm2)
  std::uint32_t max_vertex = 0;     ///< index of m in the mesh
  std::uint32_t saddle_vertex = 0;  ///< index of s in the mesh
};

/// Trapped air of one cavity along one direction.
struct PourScore {
  core::Vec3 direction;             ///< unit pour direction (the liquid level rises along it)
  double score_mm2 = 0;             ///< Σ relevance_mm2 of `trapped`, mm²
  core::Vec3 top;                   ///< position of the global maximum: the pour point / sprue, mm
  std::uint32_t top_vertex = 0;     ///< index of the global maximum (the first of a flat top)
  std::vector<TrappedAir> trapped;  ///< relevant pairs, most relevant first
  /// Ceiling max–saddle pairs of positive persistence before the relevance threshold (floor
  /// peaks not included).
  std::size_t pairs_total = 0;
  /// Unit, perpendicular to `direction`. Rotating `direction` by +tilt_deg about it (right-hand
  /// rule) leans it towards the saddle of trapped.front(), i.e. raises the saddle relative to the
  /// maximum so the bubble moves towards the saddle: normalize(cross(dir, horizontal part of
  /// (saddle − max))). Any perpendicular when nothing is trapped or the saddle is straight below.
  core::Vec3 tilt_axis;
};

/// A cavity prepared for scoring many directions: adjacency, face normals and areas are built
/// once. score() is const and may be called from several threads at once.
class PourSurface {
 public:
  /// Keeps a copy of what it needs from `cavity`. Precondition (asserted): every triangle index
  /// is < cavity.vertices.size(). Vertices no triangle uses are ignored.
  explicit PourSurface(const core::Mesh& cavity);
  /// Trapped air along `dir` (any non-zero length; asserted finite and non-zero). An empty mesh
  /// scores 0 with nothing trapped.
  PourScore score(const core::Vec3& dir, const PourParams& params) const;

 private:
  std::shared_ptr<const detail::PourSurfaceData> data_;
};

/// One-off PourSurface(cavity).score(dir, params).
PourScore pour_score(const core::Mesh& cavity, const core::Vec3& dir, const PourParams& params);

/// `count` unit directions spread uniformly on the sphere (Fibonacci lattice, the same as the
/// parting directions use), from near +Z to near −Z.
std::vector<core::Vec3> sphere_directions(int count);
/// Unit directions in the cone of apex angle `opening_deg` around `axis` (half-angle
/// opening_deg / 2): `axis` itself first, then count − 1 Fibonacci samples of the spherical cap
/// in order of increasing angle from the axis. Only {axis} when opening_deg is 0 or count is 1.
std::vector<core::Vec3> cone_directions(const core::Vec3& axis, double opening_deg, int count);

struct PourDirections {
  PourScore silicone[2];            ///< f1 on piece 1, f2 on piece 2
  PourScore resin;                  ///< r on the model M
  PourScore resin_plus_z;           ///< +Z on M, for comparison
  core::Vec3 bisector;              ///< unit bisector of f1 and f2 (the axis of the resin cone)
  double silicone_angle_deg = 0;    ///< angle between f1 and f2, degrees (≤ alignment_deg)
  double resin_offset_deg = 0;      ///< angle between r and the bisector, degrees (≤ resin_cone_deg / 2)
  int directions_tested = 0;        ///< silicone candidates scored on each piece
  int resin_directions_tested = 0;  ///< directions scored on M in the resin cone
};

/// Chooses f1, f2 among the candidates with angle(f1, f2) ≤ alignment_deg minimising
/// score_P1(f1) + score_P2(f2) (ties: the smaller angle, then the earlier candidates; the
/// Fibonacci order starts near +Z), then r = the lowest-scoring direction on M in the resin cone
/// around their bisector (ties: the one closest to the bisector). Candidates are
/// sphere_directions(direction_samples). Directions are scored in parallel (TBB).
/// Errors: InvalidArgument (an empty mesh, parameters out of range), InvalidMesh (a triangle
/// index out of range), Cancelled (progress.cancelled()).
core::Result<PourDirections> choose_pour_directions(const core::Mesh& piece1, const core::Mesh& piece2,
                                                    const core::Mesh& model, const PourParams& params,
                                                    core::Progress& progress);
/// The same with the silicone candidates given by the caller (for example only directions the
/// metamold can be filled from); they need not be unit length. An empty span means the sphere
/// samples. Errors as above, and InvalidArgument for a zero or non-finite candidate.
core::Result<PourDirections> choose_pour_directions(const core::Mesh& piece1, const core::Mesh& piece2,
                                                    const core::Mesh& model, const PourParams& params,
                                                    core::Progress& progress,
                                                    std::span<const core::Vec3> silicone_candidates);

}  // namespace moldcell::planner
