#include "run_assign.hpp"

#include <algorithm>
#include <array>
#include <numeric>

#include <fmt/format.h>

namespace moldcell::app {

bool fits(const core::Vec3& s, const PrinterVolume& p) {
  const std::array<std::array<double, 3>, 6> turns{
      {{s.x, s.y, s.z}, {s.y, s.x, s.z}, {s.x, s.z, s.y}, {s.z, s.x, s.y}, {s.y, s.z, s.x}, {s.z, s.y, s.x}}};
  return std::any_of(turns.begin(), turns.end(), [&](const auto& t) {
    return t[0] <= p.bed_x_mm && t[1] <= p.bed_y_mm && t[2] <= p.max_z_mm;
  });
}

core::Result<std::vector<std::size_t>> assign_parts(const std::vector<PartToPrint>& parts,
                                                    const std::vector<PrinterVolume>& printers,
                                                    const std::vector<std::vector<std::size_t>>& excluded) {
  std::vector<std::size_t> order(parts.size());
  std::iota(order.begin(), order.end(), 0);
  std::stable_sort(order.begin(), order.end(),
                   [&](std::size_t a, std::size_t b) { return parts[a].volume_mm3 > parts[b].volume_mm3; });
  std::vector<double> load(printers.size(), 0);
  std::vector<std::size_t> out(parts.size(), 0);
  for (const std::size_t i : order) {
    const auto& part = parts[i];
    std::size_t best = printers.size();
    for (std::size_t p = 0; p < printers.size(); ++p) {
      const bool barred =
          i < excluded.size() && std::find(excluded[i].begin(), excluded[i].end(), p) != excluded[i].end();
      if (barred || !fits(part.size_mm, printers[p])) continue;
      if (best == printers.size() || load[p] < load[best]) best = p;
    }
    if (best == printers.size()) {
      std::vector<std::string> options;
      for (const auto& p : printers)
        options.push_back(
            fmt::format("{} {:.0f} × {:.0f} × {:.0f} mm", p.name, p.bed_x_mm, p.bed_y_mm, p.max_z_mm));
      return core::fail(
          core::ErrorCode::InvalidArgument,
          fmt::format("{} ({:.1f} × {:.1f} × {:.1f} mm) fits no printer of the workcell ({}); "
                      "scale the model down, or add a printer with a larger build volume",
                      part.name, part.size_mm.x, part.size_mm.y, part.size_mm.z, fmt::join(options, ", ")));
    }
    out[i] = best;
    load[best] += part.volume_mm3;
  }
  return out;
}

}  // namespace moldcell::app
