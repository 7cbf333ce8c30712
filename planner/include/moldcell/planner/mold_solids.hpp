#pragma once
// The printable mold (paper §5, DESIGN.md planner step 10): from the cut layout, the silicone
// pieces as they will be cast, the two hard-shell halves and the two metamolds, built
// volumetrically (OpenVDB narrow-band level sets at `voxel_mm`) from the full-resolution model.
//
// Fields (all signed distances, negative inside, mm):
//   φ_M   the model, from the full input mesh;
//   φ_H   the silicone's outer surface: ∂H of the cut layout (the inflated convex hull; the
//         paper's height-field alternative is not built);
//   g     the partition: > 0 on silicone piece 1's side. Away from ∂H it is the bisector field
//         of the tet points' escape sides (the parting surface of the cut layout), displaced by
//         smooth noise for registration; next to ∂H it blends into the shell's split surface,
//         so that each piece meets ∂H exactly where its shell half holds it;
//   F_i   the additional membranes of side i, thickened to `fin_mm`;
//   the prism (base = silhouette of the hull along the resin direction, offset by `wall_mm`),
//   the split height field over the plane ⟂ the lift axis, channels (capsules), keys, notches.
// Parts:
//   silicone_i = H ∩ ¬M ∩ side_i ∖ F_i ∖ resin channels
//   metamold_i = H ∖ silicone_i ∖ silicone channels of container i   (positive, other piece, fins, pins)
//   shell_i    = prism ∖ H ∩ half_i ∖ channels ∖ notches ± keys
// Half 0 lifts off along +lift_axis, half 1 along −lift_axis; both split surfaces are height
// fields over the plane ⟂ lift_axis, so neither half has an undercut against its direction.
// Units: mm, in the model's frame unless a part's print transform says otherwise.

#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include <moldcell/core/config.hpp>
#include <moldcell/core/error.hpp>
#include <moldcell/core/math.hpp>
#include <moldcell/core/mesh.hpp>
#include <moldcell/core/profiles.hpp>
#include <moldcell/core/progress.hpp>
#include <moldcell/planner/stage_time.hpp>

namespace moldcell::planner {

/// What a channel is for.
enum class ChannelKind : std::uint8_t {
  ResinSprue = 0,  ///< resin pour: from M's top along the resin direction out through silicone and shell
  ResinVent = 1,   ///< air out of a trapped maximum of M (resin casting)
  SiliconeFunnel =
      2,  ///< silicone pour into container i: from the cavity's top out through shell_i / metamold_i
  SiliconeVent = 3,  ///< air out of a trapped maximum of silicone cavity i
};
std::string_view to_string(ChannelKind kind);

/// A straight cylindrical channel from `start` (on the cavity it serves) to `end` (outside the
/// parts it runs through). Resin channels are holes in both silicone pieces and both shells
/// (and solid pins of the metamolds, which make them); silicone channels are holes in
/// shell_i and metamold_i of their container only.
struct Channel {
  ChannelKind kind = ChannelKind::ResinSprue;
  int container = -1;  ///< 0 or 1 for silicone channels, −1 for resin channels
  core::Vec3 start, end;
  double diameter_mm = 0;
  /// Tunnels this channel makes through silicone piece 0 and 1 (each maximal stretch of its
  /// axis inside a piece that enters and leaves it adds one to the piece's genus).
  std::array<int, 2> through{0, 0};
  /// Extra diameter at `end` (a funnel cone over the last funnel_length_mm); 0 for none.
  double funnel_diameter_mm = 0;
  double funnel_length_mm = 0;
};

/// A rigid placement: print = rotation · (model − centre) + offset, with rotation rows r0, r1, r2.
struct Placement {
  std::array<core::Vec3, 3> rotation{core::Vec3{1, 0, 0}, core::Vec3{0, 1, 0}, core::Vec3{0, 0, 1}};
  core::Vec3 centre{};
  core::Vec3 offset{};
  core::Vec3 apply(const core::Vec3& p) const {
    const core::Vec3 q = p - centre;
    return core::Vec3{core::dot(rotation[0], q), core::dot(rotation[1], q), core::dot(rotation[2], q)} +
           offset;
  }
};

struct MoldSolidParams {
  /// Voxel size of the solids, mm: the cavity matches the model to about one voxel. Range
  /// [0.02, 10], default 0.25.
  double voxel_mm = 0.25;
  /// Most voxels in the box around the mold; a larger mold is built with coarser voxels (the
  /// size used is reported). Range [1e5, 2e9], default 4e8.
  double max_voxels = 4e8;
  /// Hard-shell wall thickness around the silicone, mm. Range [1, 50], default 6.
  double wall_mm = 6;
  /// Thickness of the metamold fins that make the additional membranes' slits, mm. Range
  /// [0.2, 10], default 1.2 (three 0.4 mm lines).
  double fin_mm = 1.2;
  /// Registration noise on the parting surface between the silicone pieces: amplitude and
  /// wavelength, mm (amplitude 0 turns it off). Ranges [0, 10] and [1, 500]; defaults 0.8, 12.
  double noise_amplitude_mm = 0.8;
  double noise_wavelength_mm = 12;
  /// The noise fades to zero within this distance of M, so the seam on the cast stays where the
  /// cut layout put it, mm. Range [0, 50], default 2.
  double noise_fade_mm = 2;
  /// Seed of the noise. Range [0, 1e9], default 1.
  int noise_seed = 1;
  /// Resin sprue and vent diameters, mm (resin sprues ≥ 10 mm, FDM vents ≥ 2 mm); both are
  /// capped at a third (sprue) and a fifth (vents) of the model's smallest side. Ranges [1, 50]
  /// and [1, 20]; defaults 10 and 3.
  double sprue_diameter_mm = 10;
  double vent_diameter_mm = 3;
  /// Silicone pour channel and air vent diameters, mm. Ranges [2, 50], [1, 20]; defaults 8, 3.
  double silicone_funnel_diameter_mm = 8;
  double silicone_vent_diameter_mm = 3;
  /// Funnel cones on the outside of pour channels: top diameter and length, mm (the top shrinks
  /// in proportion where a small model narrows its channel). Ranges [0, 100] each; defaults 20
  /// and 8.
  double funnel_top_diameter_mm = 20;
  double funnel_length_mm = 8;
  /// Registration keys between the shell halves (cones on half 1, sockets in half 0): count,
  /// base diameter and height, mm, and the clearance per side of the sockets, mm (FDM 0.2).
  /// Ranges [0, 12], [1, 30], [0.5, 30], [0, 1]; defaults 4, 3.5, 2.5, 0.2.
  int keys = 4;
  double key_diameter_mm = 3.5;
  double key_height_mm = 2.5;
  double key_clearance_mm = 0.2;
  /// Band notches for rubber bands or straps that clamp the shell halves: count (0, 1 or 2),
  /// width and depth, mm. Ranges [0, 2], [1, 30], [0.2, 10]; defaults 2, 6, 1.5.
  int band_notches = 2;
  double notch_width_mm = 6;
  double notch_depth_mm = 1.5;
  /// Meshing adaptivity of OpenVDB's volumeToMesh (0 = one quad per voxel face; higher merges
  /// flat regions into larger polygons). Range [0, 1], default 0.05.
  double adaptivity = 0.05;
  /// The silicone pieces overlap by this on each side of the parting surface, in voxels: each
  /// piece's meshed edge along the parting line is rounded, and the other piece covers M there
  /// (no groove in the cavity); pressed together in the shell the overlap seals the parting
  /// surface. Range [0, 2], default 0.5.
  double parting_overlap_voxels = 0.5;
  /// Closed shells of a part under this volume are dropped (voxel crumbs), mm³. Range [0, 1e6],
  /// default 0.5.
  double min_crumb_mm3 = 0.5;
  /// The silicone's outer surface (paper §5.1): "hull", the inflated convex hull ∂H of the cut
  /// layout (its margin is volume.mold_margin_mm), or "height_field", M offset by
  /// outer_offset_mm and filled along the shells' lift axis so that each line along it meets the
  /// surface in one segment (the halves lift off it), within ∂H: a thinner glove, more flexible
  /// and lighter on silicone. The paper fills along its resin direction, which is its lift axis;
  /// here the resin direction is chosen from the pieces the surface bounds. Default "hull".
  std::string outer_surface = "hull";
  /// The height field's offset from M, the least silicone thickness, mm. Range [1, 100],
  /// default 10.
  double outer_offset_mm = 10;
};
void describe(MoldSolidParams& p, core::FieldVisitor& v);

/// One printed or cast part.
struct MoldPart {
  std::string name;  ///< "shell_1", "metamold_2", "silicone_1", ...
  core::Mesh mesh;   ///< in the model's frame (assembled)
  Placement print;   ///< model frame → print frame (on the bed, z up, min z = 0)
  double volume_mm3 = 0;
  core::BBox bbox;        ///< in the model's frame
  core::BBox print_bbox;  ///< in the print frame
  bool printed = true;    ///< shells and metamolds; silicone pieces are cast
  bool fits = true;       ///< fits the printer's build volume (printed parts)
  std::string fit_note;   ///< why not, and the options (scale, split)
  std::size_t crumbs_dropped = 0;
};

/// A trapped-air point (a relevant max–saddle pair of the pour analysis) and its vent.
struct AirTrap {
  core::Vec3 position;
  double relevance_mm2 = 0;
  int channel = -1;  ///< index into MoldSolids::channels, −1 when no vent could be placed
};

struct PourPlan {
  core::Vec3 direction;  ///< "up" while pouring (unit)
  core::Vec3 tilt_axis;  ///< unit, ⟂ direction
  double tilt_deg = 0;
  double score_mm2 = 0;   ///< trapped-air score of `direction`
  core::Vec3 pour_point;  ///< the cavity's top: where the funnel or sprue starts
  std::vector<AirTrap> traps;
};

/// The handles of a silicone piece that its voxels had beyond the cut layout (where fins and
/// partition miss each other by less than a voxel), opened by extra slits, and the lumps of it
/// that no slit-free path reaches (given to the other piece, which they lie against).
struct HandleCuts {
  int cuts = 0;                ///< slits added
  std::size_t cut_voxels = 0;  ///< their area in voxel faces, before widening to the fin
  std::vector<core::Vec3> at;  ///< the centre of each slit, mm
  int detached = 0;            ///< lumps its voxels hold apart from the piece, given to the other
  double detached_mm3 = 0;
  /// Lumps the fins and the partition cut off the piece, given to the other piece they touch.
  int moved_lumps = 0;
};

struct MoldSolids {
  /// The four printed parts and the two cast silicone pieces: shell_1, shell_2, metamold_1,
  /// metamold_2, silicone_1, silicone_2 (index k of each pair goes with silicone piece k).
  std::array<MoldPart, 2> shell, metamold, silicone;
  std::vector<Channel> channels;
  core::Vec3 lift_axis;  ///< shell_1 lifts off along +lift_axis, shell_2 along −lift_axis
  PourPlan resin;        ///< the composite mold's pour; its direction is the prism axis
  std::array<PourPlan, 2> silicone_pour;
  double resin_score_plus_z_mm2 = 0;  ///< score of +Z on M, for comparison
  double silicone_angle_deg = 0;      ///< between the two silicone pour directions
  double voxel_mm = 0;                ///< used (≥ MoldSolidParams::voxel_mm)
  /// Fraction of the silicone's outer surface (∂H, or the height field) whose side in the cut
  /// layout's partition is not that of the shell half holding it (on ∂H the layout's ∂H1/∂H2 is
  /// not exactly the silhouette of the lift axis when d1 ≠ −d2); metamold lips cover it.
  double hull_relabelled_fraction = 0;
  /// The additional membranes as thickened into the fins (model frame); every fin cuts whichever
  /// piece it lies in, so both metamolds carry all of them.
  std::vector<std::array<core::Vec3, 3>> fins;
  /// The balls that widen the slits where fins meet the parting surface, and those of the handle
  /// cuts (centre, radius, mm).
  std::vector<std::pair<core::Vec3, double>> slit_balls;
  /// Handles opened per silicone piece.
  std::array<HandleCuts, 2> handle_cuts;
  std::vector<std::string> warnings;
  std::vector<StageTime> times;
};

struct CutLayout;

/// Builds the mold parts of `model` (the full-resolution input, closed and outward) around the
/// cut layout planned on it. `printer` gives the build volume and the nozzle.
/// Errors: InvalidArgument (a parameter out of range or an inconsistent layout), Internal
/// (OpenVDB failed or ran out of memory), Cancelled.
core::Result<MoldSolids> build_mold_solids(const core::Mesh& model, const CutLayout& layout,
                                           const MoldSolidParams& params, const struct PourParams& pour,
                                           const core::PrinterProfile& printer, core::Progress& progress);

}  // namespace moldcell::planner
