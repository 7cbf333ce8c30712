#pragma once
// Independent checks of the printable mold (issue 9 item 4; mold-planner-notes §6.2 M2 and M5),
// computed from the parts' triangle meshes only. Nothing here shares construction code with the
// builder (mold_solids): the parts are voxelised by a winding-number scanline rasteriser of
// this file, not by OpenVDB, so a defect of the builder's level sets or of its meshing shows up
// here instead of being reproduced.
//
// The check grid: voxel centres on a lattice of spacing `grid_voxel_mm` (the builder's voxel,
// coarsened only when the mold would need more than `max_grid_mvoxels` million voxels) in a
// frame whose third axis is the lift axis, offset from the builder's lattice by fractions of a
// voxel (a centre lying exactly on a face two parts share could be claimed by neither); a voxel
// belongs to a part when its centre lies inside the part's mesh (positive winding number along
// a grid line). Flood fills are 6-connected. Parts that touch only along a line (an edge meeting
// a face) are not a reliable seal: their meshes' chamfered edges leave a groove there that the
// fill finds, as a print's tolerance would.
//
//  a. every part: closed, manifold, outward (core::validate), exact self-intersections, shells,
//     genus (Euler characteristic), volume, area, bounding box;
//  b. container i = shell_i ∪ metamold_i, with the silicone channels of container i plugged
//     (capsules of their diameter, funnel included, plus one voxel), encloses exactly silicone
//     piece i: the free voxels a flood fill from outside the grid does not reach have the volume
//     of the piece's voxels within `volume_tolerance_rel` (voxels against voxels: a voxel count
//     differs from a mesh volume by up to ½ voxel × the area of flat faces), and differ from the
//     piece's voxels by less than that fraction of its volume further than one voxel from its
//     surface;
//  c. the composite mold (shell_1 ∪ shell_2 ∪ silicone_1 ∪ silicone_2) with every resin channel
//     plugged leaks nowhere: a flood fill from outside reaches no voxel inside M; and each
//     resin channel really connects: inside its capsule, with only its own plug removed, free
//     voxels join the model's interior to the outside;
//  d. cavity fidelity: two-sided Hausdorff distance between M and the cavity surface, the
//     points of the silicone triangles that face the space the resin fills (a probe 1.5 voxels
//     out along the normal, from the triangle's centre and from the point, lands there) and do
//     not lie against the other piece (within ½ builder voxel of its surface with no resin
//     beyond) or inside it (the pieces overlap at the parting surface). The resin space is M's
//     voxels and the free voxels a flood from M reaches without passing a slit (half the fin plus
//     a voxel from a fin triangle, a voxel beyond a slit ball) or a hairline gap between the
//     pieces (passages of two voxels or less between them are closed), grown back by a voxel.
//     Sampled at vertices and at least one point per builder voxel² of every triangle, exact
//     point–mesh distances (CGAL AABB trees); points within 2.5 voxels of a resin channel's capsule (its
//     plug's margin and the probe), within fin_mm/2 + 2 voxels of a fin triangle or 2 voxels of a slit ball
//     (a slit's edge, where meshing rounds its crease with the parting surface) are left out;
//  e. printed walls: per shell and metamold, morphological opening by a ball of radius
//     nozzle_mm (core = voxels whose nozzle_mm-ball holds only part voxels; kept = voxels within
//     nozzle_mm + ½ voxel of the core). `opening_loss_mm3` is the volume not kept (it includes
//     the rounding of convex edges); `thin_wall_mm3`, the gate, is the part of it with no core
//     voxel within 2·nozzle_mm + 1 voxel: material of walls thinner than two nozzle widths, not
//     edge rounding. Walls ≥ 2·nozzle_mm are never flagged; walls thinner than about
//     2·nozzle_mm − 1 voxel always are. Voxels within fin_mm/2 + 1 voxel of a fin are left out;
//  f. lift-off: shell 0 moves along +lift_axis, shell 1 along −lift_axis. The grid's lines along
//     the lift axis stand for rays from the shell: a voxel of the shell (with its six neighbours
//     in the shell) that has a voxel of the other parts (shell 1−i and both silicone pieces, with
//     its six neighbours in them) anywhere ahead in its direction is an undercut (the one-voxel
//     erosion keeps contact faces parallel to the lift axis from counting); reported as voxels
//     and as the projected area of the blocked lines;
//  g. each silicone piece is one shell of genus Σ over channels of `through[piece]`;
//  h. M2 (scored, not a gate): local silicone thickness from the exact Euclidean distance
//     transform D of each piece: the medial surface is the ridge of D (central-difference
//     |∇D| ≤ ½: the nearest boundary points seen from there are ≥ 120° apart); a voxel's local
//     thickness is 2·D − 1 voxel at the medial voxel reached by steepest ascent of D from it.
//     Minimum (over the medial surface), 1st percentile and volume fraction thinner than
//     thin_silicone_mm (over the volume); thicknesses ≥ 2·thin_silicone_mm are not resolved.
//
// Units: mm, mm², mm³, in the mold frame of the inputs. Tolerances given in voxels are the
// builder's voxels (`MoldCheckInput::voxel_mm`); margins of the grid checks are grid voxels.

#include <array>
#include <string>
#include <utility>
#include <vector>

#include <nlohmann/json.hpp>

#include <moldcell/core/config.hpp>
#include <moldcell/core/error.hpp>
#include <moldcell/core/math.hpp>
#include <moldcell/core/mesh.hpp>
#include <moldcell/core/progress.hpp>
#include <moldcell/planner/mold_solids.hpp>

namespace moldcell::planner {

struct MoldCheckParams {
  /// Largest relative volume difference between container i's cavity and silicone piece i
  /// (check b); also the bound on their voxels differing further than one voxel from the
  /// piece's surface, as a fraction of its volume. Range [1e-4, 0.5], default 0.01.
  double volume_tolerance_rel = 0.01;
  /// Largest two-sided Hausdorff distance between M and the cavity (check d), in builder voxels.
  /// Range [0.1, 10], default 1.
  double hausdorff_max_voxels = 1.0;
  /// Silicone thinner than this is thin (M2, check h), mm. Range [0.1, 100], default 3.
  double thin_silicone_mm = 3.0;
  /// Nozzle (extrusion) width; printed walls must be at least twice this (check e), mm. 0 takes
  /// the printer's (MoldCheckInput::nozzle_mm, from the printer profile). Range [0, 5], default 0.
  double nozzle_mm = 0;
  /// Largest volume of thin wall (`thin_wall_mm3`) a printed part may have and pass, mm³.
  /// Range [0, 1e6], default 1.
  double thin_wall_max_mm3 = 1.0;
  /// Largest projected undercut area a shell may have and pass (check f), mm². Range [0, 1e6],
  /// default 0.
  double undercut_max_mm2 = 0.0;
  /// Run the exact self-intersection test on every part (check a). Default true.
  bool self_intersections = true;
  /// The check grid holds at most this many million voxels; a mold that would need more is
  /// checked on a coarser grid (MoldChecks::grid_voxel_mm says which). Range [1, 4000],
  /// default 300 (about 0.7 GB).
  int max_grid_mvoxels = 300;
};
void describe(MoldCheckParams& p, core::FieldVisitor& v);

/// The parts to check, all in the mold frame (mm). Pointers must stay valid during the call;
/// `channels` and `fins` may be null (none).
struct MoldCheckInput {
  const core::Mesh* model = nullptr;  ///< full-resolution model M, closed and outward
  std::array<const core::Mesh*, 2> silicone{nullptr, nullptr};
  std::array<const core::Mesh*, 2> shell{nullptr, nullptr};
  std::array<const core::Mesh*, 2> metamold{nullptr, nullptr};
  const std::vector<Channel>* channels = nullptr;
  core::Vec3 lift_axis{0, 0, 1};  ///< shell 0 lifts along +lift_axis, shell 1 along −lift_axis
  double voxel_mm = 0.25;         ///< the builder's voxel size; tolerances are in these voxels
  double fin_mm = 1.2;            ///< metamold fin thickness
  double nozzle_mm = 0.4;         ///< the printer's nozzle (MoldCheckParams::nozzle_mm overrides it)
  /// The membrane triangles that were thickened into fins (mid-surfaces of the fins).
  const std::vector<std::array<core::Vec3, 3>>* fins = nullptr;
  /// Balls (centre, radius, mm) that widen the fins' slits where they meet the parting surface;
  /// like the slits, excluded from the cavity's fidelity. May be null.
  const std::vector<std::pair<core::Vec3, double>>* slit_balls = nullptr;
};

/// Check a: one part's mesh.
struct PartCheck {
  std::string name;  ///< silicone_1, silicone_2, shell_1, shell_2, metamold_1, metamold_2
  std::size_t triangles = 0;
  bool closed = false;
  bool manifold = false;
  bool outward = false;
  long long self_intersections = -1;  ///< intersecting face pairs; −1 when not checked
  int shells = 0;
  int genus = -1;  ///< sum over shells of (2 − χ)/2; −1 when a shell is not closed and oriented
  double volume_mm3 = 0;
  double area_mm2 = 0;
  core::BBox bbox;
  double grid_volume_mm3 = 0;  ///< voxels of the part in the check grid × voxel volume
  bool pass = false;           ///< closed, manifold, outward, no self-intersection
};

/// Check b: container i against silicone piece i.
struct ContainerCheck {
  double cavity_mm3 = 0;         ///< free voxels the outside flood does not reach
  double silicone_mm3 = 0;       ///< volume of the silicone piece's mesh
  double silicone_grid_mm3 = 0;  ///< volume of its voxels
  double volume_error_rel = 0;   ///< |cavity − silicone voxels| / silicone voxels
  double excess_mm3 = 0;         ///< cavity voxels more than one voxel outside the piece
  double missing_mm3 = 0;        ///< piece voxels more than one voxel inside it that are not cavity
  bool open = false;             ///< the outside flood reaches the piece
  core::Vec3 open_point{};       ///< where it does, a piece voxel next to free space (mm)
  bool pass = false;
};

/// Check c, per resin channel.
struct ChannelConnection {
  int index = 0;  ///< into MoldCheckInput::channels
  ChannelKind kind = ChannelKind::ResinSprue;
  bool connected = false;
};

/// Check c.
struct LeakCheck {
  long long leak_voxels = 0;  ///< voxels inside M that the outside flood reaches
  double leak_mm3 = 0;
  core::Vec3 leak_point{};  ///< one of them (mm), when there is a leak
  std::vector<ChannelConnection> channels;
  bool pass = false;  ///< no leak and every resin channel connected
};

/// Check d.
struct CavityFidelity {
  double model_to_cavity_max_mm = 0;
  double model_to_cavity_rms_mm = 0;
  double cavity_to_model_max_mm = 0;
  double cavity_to_model_rms_mm = 0;
  double max_mm = 0;         ///< two-sided Hausdorff distance
  double rms_mm = 0;         ///< over the samples of both directions
  core::Vec3 worst_point{};  ///< sample where the maximum is attained (mm)
  std::size_t model_samples = 0;
  std::size_t cavity_samples = 0;
  std::size_t excluded_samples = 0;  ///< in channel openings or fin slits
  std::size_t cavity_triangles = 0;  ///< silicone triangles facing the cavity
  bool pass = false;
};

/// Check e, per shell and metamold.
struct WallCheck {
  std::string part;
  double opening_loss_mm3 = 0;  ///< lost in the opening (fins excluded), edge rounding included
  double thin_wall_mm3 = 0;     ///< of that, material of walls thinner than 2 × nozzle_mm
  core::Vec3 thin_point{};      ///< one thin voxel (mm), when there is one
  bool pass = false;
};

/// Check f, per shell.
struct LiftCheck {
  int shell = 0;
  long long blocked_voxels = 0;
  double blocked_volume_mm3 = 0;
  long long blocked_lines = 0;  ///< grid lines along the lift axis with an undercut
  double blocked_area_mm2 = 0;  ///< their projected area
  core::Vec3 blocked_point{};   ///< one blocked voxel (mm), when there is one
  bool pass = false;
};

/// Check g, per silicone piece.
struct SiliconeTopology {
  int piece = 0;
  int shells = 0;
  int genus = -1;
  int declared_through = 0;  ///< Σ over channels of through[piece]
  bool pass = false;
};

/// Check h (M2), per silicone piece. Not a gate.
struct SiliconeThickness {
  int piece = 0;
  double min_thickness_mm = 0;  ///< over the medial surface
  bool min_at_least = false;    ///< no medial voxel thinner than the resolved range: min ≥ the value
  core::Vec3 min_point{};       ///< medial voxel of the minimum (mm)
  double p1_thickness_mm = 0;   ///< 1st percentile of local thickness over the volume
  bool p1_at_least = false;     ///< above the resolved range (2 × thin_silicone_mm): p1 ≥ the value
  double thin_volume_mm3 = 0;   ///< volume thinner than thin_silicone_mm
  double thin_fraction = 0;     ///< that over the piece's voxel volume
};

struct MoldChecks {
  double voxel_mm = 0;       ///< the builder's voxel (tolerances)
  double grid_voxel_mm = 0;  ///< the check grid's voxel
  double nozzle_mm = 0;      ///< the nozzle check e held the walls to (twice this)
  std::array<int, 3> grid_size{0, 0, 0};
  std::vector<PartCheck> parts;  ///< silicone_1, silicone_2, shell_1, shell_2, metamold_1, metamold_2
  std::array<ContainerCheck, 2> containers;
  LeakCheck leak;
  CavityFidelity cavity;
  std::vector<WallCheck> walls;  ///< shell_0, shell_1, metamold_0, metamold_1
  std::array<LiftCheck, 2> lift;
  std::array<SiliconeTopology, 2> silicone_topology;
  std::array<SiliconeThickness, 2> silicone_thickness;
  std::vector<std::pair<std::string, double>> stage_seconds;  ///< wall-clock time per stage
  bool pass = false;                                          ///< every gate (a–g) passed
  std::vector<std::string> failures;                          ///< one sentence per failed check
  std::vector<std::string> warnings;  ///< checks that ran at a coarser resolution than asked
};

/// Runs checks a–h. Errors: InvalidArgument (a null or empty part, a non-positive voxel or fin
/// size, a zero lift axis, bad parameters), Unsupported (the grid would exceed the memory bound
/// even when coarsened), Cancelled, Internal (out of memory, a CGAL failure). A mold that fails
/// a check is not an error: `pass` is false and `failures` says why.
core::Result<MoldChecks> check_mold(const MoldCheckInput& input, const MoldCheckParams& params,
                                    core::Progress& progress);

/// The checks as JSON (the `checks` object of plan.json's mold section).
nlohmann::json to_json(const MoldChecks& checks);

}  // namespace moldcell::planner
