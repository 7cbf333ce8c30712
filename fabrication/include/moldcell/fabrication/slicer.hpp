#pragma once
// The FDM slicer: closed solids in, Marlin G-code out (`moldcell slice`).
//
// Stages, each in its own file under src/: placement (auto-orientation that minimises
// supported area, arrangement on the bed), layer slicing (triangle–plane intersection chained
// into closed polygons, Clipper unions, layers in parallel), regions (perimeters, thin walls
// and gap fill, top/bottom skins by comparing neighbouring layers, bridges, sparse infill),
// supports, skirt and brim, path ordering with travel that avoids crossing perimeters, the
// G-code writer, and the time/filament estimate (gcode_estimate.hpp).

#include <array>
#include <string>
#include <vector>

#include <moldcell/core/config.hpp>
#include <moldcell/core/error.hpp>
#include <moldcell/core/mesh.hpp>
#include <moldcell/core/profiles.hpp>
#include <moldcell/core/progress.hpp>
#include <moldcell/core/toolpath.hpp>

namespace moldcell::fabrication {

/// Every setting of a slice; configs/slicer.json spells them out at their defaults. Widths of 0
/// are derived from the nozzle (PrusaSlicer's defaults: 1.125 × nozzle, first layer 1.2 ×).
struct SliceParams {
  /// Layer height, mm; 0.04..0.8 × nozzle (checked against the printer); default 0.2.
  double layer_height_mm = 0.2;
  /// First layer height, mm; 0.04..0.8 × nozzle; default 0.2.
  double first_layer_height_mm = 0.2;
  /// Extrusion width of every line, mm; 0 = 1.125 × nozzle; else 0.5..3 × nozzle.
  double extrusion_width_mm = 0;
  /// Extrusion width on the first layer, mm; 0 = 1.2 × nozzle.
  double first_layer_extrusion_width_mm = 0;

  /// Number of perimeter loops; 0..20; default 2.
  int perimeters = 2;
  /// Print the outermost loop first (better dimensions) instead of last (better overhangs).
  bool external_perimeters_first = false;
  /// Where loops start: "aligned" (the same corner layer after layer, hidden in concave
  /// corners where possible), "nearest" (closest to the nozzle), "rear" (largest y).
  std::string seam_position = "aligned";
  /// Walls narrower than two lines get a single centre line (thin walls), and gaps between
  /// perimeters get gap fill, so a 1.2 mm fin prints on every layer.
  bool thin_walls = true;
  bool gap_fill = true;

  /// Solid layers at the top and the bottom of every part; 0..50; defaults 5 and 4.
  int top_solid_layers = 5;
  int bottom_solid_layers = 4;
  /// Sparse infill density, percent; 0..100; default 15.
  double infill_density_percent = 15;
  /// Sparse infill pattern: "rectilinear", "grid" or "gyroid".
  std::string infill_pattern = "grid";
  /// Direction of infill lines on even layers, degrees; default 45 (odd layers turn by 90).
  double infill_angle_deg = 45;
  /// How far infill reaches into the innermost perimeter, percent of the width; default 25.
  double infill_overlap_percent = 25;
  /// Top and bottom skins reach this far beyond the edge of the surface they cover into the
  /// infill, mm, so they are anchored (PrusaSlicer's fixed 3 mm); default 3.
  double solid_infill_margin_mm = 3;
  /// Solid areas over empty space, and the first solid layer over sparse infill, are printed
  /// as bridges (round strands, straight across).
  bool bridges = true;
  /// Bridge flow: strand cross-section relative to the nozzle's circle; 0.5..2; default 1.
  double bridge_flow_ratio = 1;

  /// Generate support under overhangs.
  bool support_material = true;
  /// A surface needs support when it leans more than this from the vertical, degrees (a flat
  /// ceiling is 90); 0..89; default 55.
  double support_angle_deg = 55;
  /// Empty layers between the support's top and the part, so it comes off; 0..10; default 1.
  int support_z_gap_layers = 1;
  /// Horizontal clearance between support and part, mm; default 0.6.
  double support_xy_gap_mm = 0.6;
  /// Support infill density, percent; 5..100; default 15.
  double support_density_percent = 15;
  /// Dense interface layers at the top of the support; 0..10; default 2.
  int support_interface_layers = 2;

  /// Skirt loops around all parts on the first layers; 0..20; default 1; at this distance, mm.
  int skirt_loops = 1;
  double skirt_distance_mm = 3;
  int skirt_height_layers = 1;
  /// Brim width around each part on the first layer, mm; 0 = none; default 0.
  double brim_width_mm = 0;

  /// Speeds, mm/s (capped by the printer's axis limits).
  double external_perimeter_speed_mm_s = 25;
  double perimeter_speed_mm_s = 45;
  double infill_speed_mm_s = 80;
  double solid_infill_speed_mm_s = 60;
  double top_solid_infill_speed_mm_s = 40;
  double gap_fill_speed_mm_s = 30;
  double bridge_speed_mm_s = 25;
  double support_speed_mm_s = 50;
  double travel_speed_mm_s = 150;
  double first_layer_speed_mm_s = 20;

  /// Retract before travels longer than this, mm (travels inside printed area never retract).
  double retract_before_travel_mm = 2;
  /// Lift the nozzle by this much while travelling after a retraction (z-hop), mm; default 0.
  double retract_lift_mm = 0;
  /// Travel moves go around holes inside the part rather than across them, where the detour is
  /// at most `avoid_crossing_max_detour_percent` longer than the straight line.
  bool avoid_crossing_perimeters = true;
  double avoid_crossing_max_detour_percent = 200;

  /// Cooling: below this layer time the fan ramps from the material's fan speed to 100 %, s.
  double fan_below_layer_time_s = 60;
  /// Below this layer time printing slows down (not below min_print_speed_mm_s), s.
  double slowdown_below_layer_time_s = 10;
  double min_print_speed_mm_s = 10;

  /// Rotate each part so that the least area needs support (a shell half stands on its flat
  /// base); parts are then arranged on the bed with this spacing, mm.
  bool auto_orient = true;
  double part_spacing_mm = 6;
  /// M73 P/R progress lines (Marlin LCD), and M486 object labels (cancel one object).
  bool progress_m73 = true;
  bool label_objects = true;
  /// Contours and the emitted moves are simplified to this deviation, mm; gaps in open slices up to
  /// `slice_closing_radius_mm` are closed.
  double resolution_mm = 0.0125;
  double slice_closing_radius_mm = 0.049;
};
void describe(SliceParams& p, core::FieldVisitor& v);

struct SlicePart {
  /// Shown in G-code object labels and messages (the file name).
  std::string name;
  core::Mesh mesh;
};

/// Where a part went.
struct PlacedPart {
  std::string name;
  /// Rotation applied (about the part's centre, as a 3×3 row-major matrix) and the final
  /// bounding box on the bed, mm.
  std::array<double, 9> rotation{1, 0, 0, 0, 1, 0, 0, 0, 1};
  core::BBox bbox;
  /// Downward-facing area steeper than the support angle, before and after orientation, mm².
  double overhang_area_before_mm2 = 0;
  double overhang_area_mm2 = 0;
};

struct SliceStats {
  int layer_count = 0;
  std::size_t gcode_lines = 0;
  double print_time_s = 0;  ///< the estimate written to ;TIME: and the footer
  double filament_mm = 0;   ///< net filament length
  double filament_cm3 = 0;
  double filament_g = 0;
  double filament_cost = 0;
  std::size_t retractions = 0;
  /// Wall time per stage, s: check, placement, slicing, perimeters, skins, supports, toolpaths,
  /// gcode (the estimate included).
  std::vector<std::pair<std::string, double>> stage_s;
  /// Things the user should know (a tiny part skipped at this layer height, open contours
  /// closed), one sentence each.
  std::vector<std::string> warnings;
};

struct SliceResult {
  std::string gcode;
  core::Toolpath toolpath;
  std::vector<PlacedPart> parts;
  SliceStats stats;
};

/// Checks the params against the printer (layer height vs nozzle, widths); the same checks
/// slice() makes first. Errors: Config, naming the key.
[[nodiscard]] core::Result<void> check_params(const SliceParams& params, const core::PrinterProfile& printer);

/// Slices closed, outward, self-intersection-free parts (core::validate's verdict Ready) into
/// one G-code program. Errors: InvalidMesh (a part open or self-intersecting, with the pointer
/// to `moldcell repair`; a part that vanishes at this layer height), InvalidArgument (a part
/// that does not fit the build volume, naming its size and the bed), Config, Cancelled.
[[nodiscard]] core::Result<SliceResult> slice(const std::vector<SlicePart>& parts,
                                              const core::PrinterProfile& printer,
                                              const core::FilamentProfile& material,
                                              const SliceParams& params, core::Progress* progress = nullptr);

}  // namespace moldcell::fabrication
