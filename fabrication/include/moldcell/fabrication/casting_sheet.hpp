#pragma once
// The casting sheet: the numbered steps from printed parts to a finished cast, with pictures
// rendered from the plan's meshes (core/render), written as a self-contained HTML page (pictures
// embedded, opens offline, prints on A4), Markdown (pictures as PNG files beside it) and JSON.
// Every quantity comes from plan.json and the G-code headers; none is typed in twice.
//
// Pot life, cure time, degassing and exotherm come from the material profiles plan.json records
// ("materials": the whole profiles the mold was planned with). `silicone_profile` /
// `resin_profile` override them; a profile whose name differs from the one plan.json records is
// refused: its figures belong to another material than the masses on the sheet. A plan.json
// written before it carried its materials names them only: core's built-in silicone and resin
// are recognised by their names, any other material's figures are said to be unknown, never
// guessed.

#include <filesystem>
#include <string>
#include <string_view>
#include <vector>

#include <moldcell/core/error.hpp>

namespace moldcell::fabrication {

struct CastingSheetParams {
  /// Width of the rendered pictures, pixels (height follows at 3:4). Range [200, 4000]. Default 900.
  int picture_width = 900;
  /// Silicone material profile (configs/materials/, kind "silicone", the plan's material) to take
  /// pot life, cure time and degassing from instead of plan.json's. Empty: plan.json's.
  std::filesystem::path silicone_profile;
  /// Resin material profile (kind "resin", the plan's material) instead of plan.json's. Empty:
  /// plan.json's.
  std::filesystem::path resin_profile;
};

/// Checks the ranges of `p` (not the profile files). Errors: InvalidArgument naming the field.
[[nodiscard]] core::Result<void> check_params(const CastingSheetParams& p);

/// What write_casting_sheet() wrote (absolute or as given, inside out_dir).
struct CastingSheetFiles {
  std::filesystem::path html;                   ///< casting_sheet.html
  std::filesystem::path markdown;               ///< casting_sheet.md
  std::filesystem::path json;                   ///< casting_sheet.json
  std::vector<std::filesystem::path> pictures;  ///< the PNG files the Markdown links
  /// Sentences for the person running the command: failed plan checks, parts without G-code,
  /// figures the sheet could not give (each is on the sheet too).
  std::vector<std::string> warnings;
  std::size_t steps = 0;  ///< numbered steps on the sheet
  double render_s = 0;    ///< time spent reading meshes and rendering pictures, s
  double total_s = 0;     ///< time of the whole call, s
};

/// Reads `plan_dir/plan.json` and the part meshes it names, and, when `gcode_dir` is not empty,
/// every `*.gcode` in it: a file whose stem is a part name of plan.json (shell_1.gcode,
/// metamold_2.gcode, ...) is that part's print, with printer, time and filament read from its
/// header (`;TIME:`, `;Filament used:`) and trailer (`; printer = `, `; filament used [g] = `);
/// writes the sheet into `out_dir` (created when missing), each file to a temporary name
/// renamed into place.
/// Errors: InvalidArgument (params out of range), FileNotFound (plan.json, a part mesh, the
/// G-code folder, a profile), Parse (plan.json without the mold stage's keys, its materials not
/// profiles of the plan's materials, a G-code header that does not parse), Config (a profile of
/// another kind or material), Io (writing).
[[nodiscard]] core::Result<CastingSheetFiles> write_casting_sheet(const std::filesystem::path& plan_dir,
                                                                  const std::filesystem::path& gcode_dir,
                                                                  const std::filesystem::path& out_dir,
                                                                  const CastingSheetParams& params = {});

/// Escapes &, <, >, " and ' for HTML text and attributes (the sheet, the run's index.html).
std::string html_escape(std::string_view text);

}  // namespace moldcell::fabrication
