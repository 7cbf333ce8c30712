#pragma once
// What the casting sheet says, read from disk: the mold stage of plan.json (parts, pieces,
// channels, pour plans, quantities, checks, warnings), the G-code headers of the sliced parts and
// the casting material profiles. Plain values; the sheet's steps and pictures are made from these
// alone, so every figure on the sheet has exactly one source.

#include <array>
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include <moldcell/core/error.hpp>
#include <moldcell/core/math.hpp>
#include <moldcell/core/profiles.hpp>

namespace moldcell::fabrication::sheet {

/// What the header and trailer of one part's G-code say.
struct GcodeSummary {
  std::filesystem::path file;
  std::string printer;               ///< "; printer = " of the trailer; empty when the file names none
  std::string filament;              ///< "; filament = " (the filament profile's name); may be empty
  double print_time_s = 0;           ///< ;TIME:
  double filament_m = 0;             ///< ;Filament used: …m
  std::optional<double> filament_g;  ///< "; filament used [g] = ", when present
  int layers = 0;                    ///< ;LAYER_COUNT:, 0 when absent
};

/// One printed or cast part of plan.json's mold.parts.
struct Part {
  std::string name;  ///< shell_1, metamold_2, silicone_1, ...
  std::string file;  ///< mesh file name inside the plan folder
  double volume_mm3 = 0;
  bool printed = false;
  bool fits = true;
  std::array<core::Vec3, 3> rotation_rows{};  ///< model frame → print frame: p' = R p + offset
  core::Vec3 offset_mm;
  core::Vec3 print_size_mm;  ///< size of the part as it sits on the bed
  core::BBox bbox_mm;        ///< in the model's frame (assembled)
  core::BBox print_bbox_mm;  ///< in the print frame; empty for cast parts
  std::optional<GcodeSummary> gcode;
};

/// One pour channel of plan.json's mold.channels.
struct Channel {
  std::string kind;             ///< resin_sprue, resin_vent, silicone_funnel, silicone_vent
  int container = -1;           ///< silicone piece it belongs to (1, 2), −1 for the resin channels
  core::Vec3 start_mm, end_mm;  ///< start at the cavity, end on the outside
  double diameter_mm = 0;
};

struct AirTrap {
  core::Vec3 position_mm;
  double relevance_mm2 = 0;
  int vent = -1;  ///< index into channels, −1 when no vent could be placed (tilt instead)
};

/// One pour plan of plan.json's mold.pour: resin, or one silicone piece.
struct Pour {
  core::Vec3 direction;  ///< "up" while pouring, unit
  core::Vec3 tilt_axis;  ///< unit, ⟂ direction; rotating direction by +tilt_deg about it tilts
  double tilt_deg = 0;
  core::Vec3 pour_point_mm;
  std::vector<AirTrap> traps;
  /// `direction` rotated by tilt_deg about tilt_axis (right-hand rule): "up" as the container leans.
  core::Vec3 tilted_up() const;
};

/// Masses and volumes of one cast (a silicone piece or the resin), as plan.json gives them.
struct Cast {
  double volume_ml = 0;  ///< volume of the space it fills, mL
  double mass_g = 0;     ///< volume × density, g
  double part_a_g = 0;   ///< A and B for mass_g, from the mix ratio, g
  double part_b_g = 0;
  double mix_g = 0;  ///< what to mix: mass_g plus the waste allowance, g
};

struct SiliconePiece {
  int piece = 0;  ///< 1 or 2
  std::string file;
  Cast cast;
  std::vector<core::Vec3> slits_mm;  ///< slits to open when demolding (handle cuts)
};

/// A casting material as far as it is known: name always (plan.json's mold.quantities), the
/// whole profile from plan.json's "materials", an override file or, for a plan.json written before
/// it carried its materials, core's built-in profile of that name.
struct Material {
  std::string name;
  std::optional<core::CastingMaterialProfile> profile;  ///< empty: pot life etc. not known
  /// Where the profile came from: "plan.json", the override file as given, "built-in default".
  std::string source;
};

struct SheetData {
  std::filesystem::path plan_dir;
  std::filesystem::path model_file;  ///< as plan.json gives it
  std::filesystem::path model_path;  ///< where it was found, empty when not found
  std::string plan_printer;          ///< printer profile the plan placed the parts for
  std::vector<Part> parts;
  std::vector<Channel> channels;
  std::vector<SiliconePiece> pieces;  ///< piece 1 then piece 2
  Pour resin_pour;
  std::array<Pour, 2> silicone_pours;
  core::Vec3 lift_axis;  ///< shell 1 lifts off along +lift_axis, shell 2 along −lift_axis
  double model_volume_ml = 0;
  double silicone_total_ml = 0;
  Cast resin;
  Material silicone_material, resin_material;
  /// Sentences about the materials for the sheet's warnings (an override whose density, mix
  /// ratio or waste allowance differ from the ones the masses were computed with).
  std::vector<std::string> material_warnings;
  bool checks_pass = true;
  std::vector<std::string> check_failures;   ///< mold.checks.failures
  std::vector<std::string> plan_warnings;    ///< mold.warnings
  std::vector<std::string> gcode_unmatched;  ///< *.gcode files in --gcode naming no part

  const Part* part(const std::string& name) const;
};

/// Reads plan_dir/plan.json (and finds the model), the casting materials included when it has
/// "materials". Errors: FileNotFound, Config (not JSON), Parse (a key of the mold stage missing or
/// of the wrong type, naming it; a material profile that does not read, of the other kind, or
/// with a name other than mold.quantities').
[[nodiscard]] core::Result<SheetData> read_plan(const std::filesystem::path& plan_dir);

/// Reads the header and trailer of a G-code file. Errors: FileNotFound, Io, Parse (a ;TIME: or
/// ;Filament used: that is not a number, or neither present).
[[nodiscard]] core::Result<GcodeSummary> read_gcode_summary(const std::filesystem::path& file);

/// Attaches every `dir/*.gcode` whose stem names a part. Errors: FileNotFound (dir), those of
/// read_gcode_summary.
[[nodiscard]] core::Result<void> attach_gcode(SheetData& data, const std::filesystem::path& dir);

/// Overrides the material profiles read from plan.json with the given files (either may be
/// empty), then, for a material still without a profile (a plan.json written before it carried
/// its materials), takes core's built-in silicone or resin when the name is theirs. Errors:
/// FileNotFound, Config (another kind, or a name other than plan.json's).
[[nodiscard]] core::Result<void> attach_materials(SheetData& data, const std::filesystem::path& silicone,
                                                  const std::filesystem::path& resin);

}  // namespace moldcell::fabrication::sheet
