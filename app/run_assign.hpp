#pragma once
// Which printer of the workcell prints which mold part: a part goes to a printer whose build
// volume holds it (its bounding box in one of the six axis-aligned orientations the slicer may
// choose), and the parts are shared so that the printers finish about together (longest first,
// each to the printer with the least volume to print so far: Graham's LPT rule).

#include <cstddef>
#include <string>
#include <vector>

#include <moldcell/core/error.hpp>
#include <moldcell/core/math.hpp>

namespace moldcell::app {

/// A part to print.
struct PartToPrint {
  std::string name;
  /// Bounding-box size, mm.
  core::Vec3 size_mm;
  /// Solid volume, mm³ (the load it puts on a printer).
  double volume_mm3 = 0;
};

/// A printer's build volume.
struct PrinterVolume {
  std::string name;
  double bed_x_mm = 0, bed_y_mm = 0, max_z_mm = 0;
};

/// True when a box of `size_mm` fits `printer` in one of the six axis-aligned orientations.
bool fits(const core::Vec3& size_mm, const PrinterVolume& printer);

/// The printer index of each part (in the order of `parts`). `excluded[i]` lists printers part i
/// may not go to (the slicer refused it there). Errors: InvalidArgument naming the first part no
/// printer holds, its size and every printer's build volume.
core::Result<std::vector<std::size_t>> assign_parts(
    const std::vector<PartToPrint>& parts, const std::vector<PrinterVolume>& printers,
    const std::vector<std::vector<std::size_t>>& excluded = {});

}  // namespace moldcell::app
