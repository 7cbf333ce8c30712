#pragma once
// The optional external engine of `moldcell slice --engine prusaslicer`: the `prusa-slicer` CLI
// (Debian package prusa-slicer, written against 2.5.0) run as a child process with our settings
// translated into its config. It serves as a reference to compare our engine against (time,
// memory, print-time estimate, filament) and as a fallback for models our engine refuses.
//
// The translation keeps PrusaSlicer's algorithms where they are the same in kind as ours and
// switches off the ones that ours does not have, so that both engines print the same thing:
// the classic perimeter generator (constant-width loops, thin walls, gap fill — ours; Arachne's
// variable-width walls would make it a different slicer), every extrusion width written out,
// no extra perimeters on slopes, no overhang flow, no small-perimeter slowdown, no forced solid
// infill of small areas, rectilinear skins, support under bridges too, retraction only when a
// travel leaves the infilled area, the fan always on at the material's speed. What remains
// different: PrusaSlicer 2.5 cannot auto-orient FFF parts (`auto_orient` is ignored; parts are
// printed as they lie in their files) and always detects bridges (`bridges` is ignored).

#include <filesystem>
#include <string>
#include <vector>

#include <moldcell/core/error.hpp>
#include <moldcell/core/profiles.hpp>
#include <moldcell/fabrication/slicer.hpp>

namespace moldcell::fabrication {

/// The PrusaSlicer config (.ini text, one `key = value` line per option, newlines in G-code
/// escaped as `\n`) equivalent to `p` on `printer` with `material`. Our start/end G-code
/// placeholders become PrusaSlicer's (`{first_layer_nozzle_temp_c}` → `[first_layer_temperature]`,
/// `{max_z_mm}` → `[max_print_height]`; `{bed_x_mm}` and `{bed_y_mm}`, which it lacks, are written
/// as numbers). Pure text: no file is read or written.
[[nodiscard]] std::string prusaslicer_config(const SliceParams& p, const core::PrinterProfile& printer,
                                             const core::FilamentProfile& material);

struct ExternalSliceResult {
  /// The whole program PrusaSlicer wrote (its estimate and filament use are in its footer).
  std::string gcode;
  /// Wall time of the child process, s.
  double wall_s = 0;
  /// CPU time of the child (user + system, all its threads), s: steadier than wall_s on a
  /// loaded machine.
  double cpu_s = 0;
  /// Peak resident memory of the child, kB (wait4's ru_maxrss). Linux counts the caller's
  /// resident size at the fork into it, so the figure is meaningful when the caller is small
  /// next to PrusaSlicer (as `moldcell slice` and bench_slicer are).
  long peak_rss_kb = 0;
  /// Everything the child printed on stdout and stderr.
  std::string log;
};

/// Runs `prusa-slicer --export-gcode --load CFG --merge -o OUT parts...` in a private temporary
/// folder (also its --datadir, so neither HOME nor the user's PrusaSlicer profiles are used),
/// waits for it and returns the G-code. Several parts are merged into one plate and arranged on
/// the bed by PrusaSlicer, `part_spacing_mm` apart. No shell is involved: the executable is
/// looked up on PATH here (a name with a '/' is taken as a path) and started with fork/execv;
/// the folder is removed afterwards, whatever happens.
///
/// Errors: Unsupported "prusa-slicer is not installed (Debian package prusa-slicer); use the
/// default engine" when `executable` is not found; FileNotFound for a missing part file; Io when
/// the temporary folder or the config cannot be written; with the last lines of its output when
/// it fails: InvalidArgument (the parts do not fit on the bed), InvalidMesh (it could not read or
/// slice the geometry), Internal (anything else). It repairs open meshes silently where ours
/// refuses them.
[[nodiscard]] core::Result<ExternalSliceResult> slice_with_prusaslicer(
    const std::vector<std::filesystem::path>& part_files, const SliceParams& p,
    const core::PrinterProfile& printer, const core::FilamentProfile& material,
    const std::string& executable = "prusa-slicer");

}  // namespace moldcell::fabrication
