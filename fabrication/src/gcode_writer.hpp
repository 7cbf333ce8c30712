#pragma once
// The G-code writer: a Toolpath in, Marlin G-code text out, with the tags that downstream tools
// read (../shared/reference/gcode-conventions.md): a PrusaSlicer-style body (`;LAYER_CHANGE`,
// `;Z:`, `;HEIGHT:`, `;TYPE:`, `;WIDTH:`), a Cura-style header with real values (`;FLAVOR:`,
// `;TIME:`, `;Filament used:`, `;LAYER_COUNT:`, `;MINX:`…), `M73` progress, `M486` object
// labels, and a PrusaSlicer-style footer followed by the resolved settings.
//
// Only commands stock Marlin 2 (and Klipper, RepRapFirmware in Marlin mode) understand are
// written: G1, G21, G90, M83, M104/M109, M140/M190, M106/M107, M201/M203/M204/M205, M73,
// M486; whatever else is in the printer's start/end G-code is the profile's choice.

#include <string>
#include <string_view>

#include <moldcell/core/error.hpp>
#include <moldcell/core/profiles.hpp>
#include <moldcell/core/toolpath.hpp>
#include <moldcell/fabrication/slicer.hpp>

namespace moldcell::fabrication {

/// Marlin's command buffer (MAX_CMD_SIZE 96) holds a line of at most this many bytes.
constexpr std::size_t kMaxLineBytes = 96;

/// `{name}` placeholders of the printer's start/end G-code replaced by their values:
/// {bed_temp_c}, {nozzle_temp_c}, {first_layer_bed_temp_c}, {first_layer_nozzle_temp_c},
/// {bed_x_mm}, {bed_y_mm}, {max_z_mm}, {layer_height_mm}, {first_layer_height_mm},
/// {nozzle_diameter_mm}, {filament_diameter_mm}. Errors: Config naming the unknown
/// placeholder (or an unclosed `{`) and `key` (start_gcode / end_gcode).
[[nodiscard]] core::Result<std::string> substitute_placeholders(std::string_view text, std::string_view key,
                                                                const core::PrinterProfile& printer,
                                                                const core::FilamentProfile& material,
                                                                const SliceParams& params);

struct WrittenGcode {
  std::string text;
  std::size_t lines = 0;
  double time_s = 0;
  double filament_mm = 0;
  std::size_t retractions = 0;
};

/// Errors: Config (placeholders, a start/end G-code line over kMaxLineBytes), Parse (from the
/// estimate, never expected on our own output).
[[nodiscard]] core::Result<WrittenGcode> write_gcode(const core::Toolpath& toolpath,
                                                     const core::PrinterProfile& printer,
                                                     const core::FilamentProfile& material,
                                                     const SliceParams& params);

}  // namespace moldcell::fabrication
