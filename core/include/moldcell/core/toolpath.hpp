#pragma once
// core::Toolpath: what the slicer hands the G-code writer. Plain data in millimetres and
// seconds, in print order: layer by layer, path by path. The writer adds nothing but travel
// moves between paths (with the retraction each path asks for), fan, temperatures and the
// printer's start and end G-code.
//
// Invariants (the slicer keeps them, tests check them): layers have strictly increasing z;
// every path has at least two points; width, height and speed are positive; a closed path
// does not repeat its first point at the end (the writer closes it).

#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

#include <moldcell/core/math.hpp>

namespace moldcell::core {

/// What a path is for. The names are PrusaSlicer's `;TYPE:` names (to_string), which
/// G-code viewers colour and plugins read.
enum class ExtrusionRole : std::uint8_t {
  ExternalPerimeter,
  Perimeter,
  InternalInfill,
  SolidInfill,
  TopSolidInfill,
  BridgeInfill,
  GapFill,
  Skirt,
  SupportMaterial,
  SupportMaterialInterface,
};
/// "External perimeter", "Perimeter", ..., "Skirt/Brim", "Support material", ...
std::string_view to_string(ExtrusionRole role);

struct ExtrusionPath {
  ExtrusionRole role = ExtrusionRole::Perimeter;
  /// Extrusion width, mm (the line as it lies on the layer below).
  double width_mm = 0.45;
  /// Layer height the line is laid at, mm (bridges: the round strand's diameter).
  double height_mm = 0.2;
  /// Filament cross-section area laid per mm of path, mm² (width × height as a rounded
  /// rectangle for ordinary lines, a circle for bridges). The writer turns it into E.
  double area_mm2 = 0;
  /// Feed rate while extruding, mm/s (already slowed for cooling where needed).
  double speed_mm_s = 40;
  /// A loop: the writer returns to points.front() at the end.
  bool closed = false;
  /// Lift and retract before travelling to this path (the travel leaves the printed region
  /// or is long); otherwise the nozzle travels over printed material without retracting.
  bool retract_before = true;
  /// Index into Toolpath::objects (for `M486` object labels), or -1 for skirt/brim.
  int object = -1;
  /// Where the nozzle passes on its way to points.front() (avoid crossing perimeters), mm.
  std::vector<Vec2> travel_via;
  std::vector<Vec2> points;
};

struct ToolpathLayer {
  /// Top of the layer (the nozzle height), mm.
  double z_mm = 0;
  /// Thickness of the layer, mm.
  double height_mm = 0;
  /// Part-cooling fan, percent of full, for this layer.
  double fan_percent = 0;
  std::vector<ExtrusionPath> paths;
};

struct Toolpath {
  /// Names of the printed objects (file stems), in the order of their `M486` ids.
  std::vector<std::string> objects;
  std::vector<ToolpathLayer> layers;
};

}  // namespace moldcell::core
