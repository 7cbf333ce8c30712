#include <moldcell/core/toolpath.hpp>

namespace moldcell::core {

std::string_view to_string(ExtrusionRole role) {
  switch (role) {
    case ExtrusionRole::ExternalPerimeter:
      return "External perimeter";
    case ExtrusionRole::Perimeter:
      return "Perimeter";
    case ExtrusionRole::InternalInfill:
      return "Internal infill";
    case ExtrusionRole::SolidInfill:
      return "Solid infill";
    case ExtrusionRole::TopSolidInfill:
      return "Top solid infill";
    case ExtrusionRole::BridgeInfill:
      return "Bridge infill";
    case ExtrusionRole::GapFill:
      return "Gap fill";
    case ExtrusionRole::Skirt:
      return "Skirt/Brim";
    case ExtrusionRole::SupportMaterial:
      return "Support material";
    case ExtrusionRole::SupportMaterialInterface:
      return "Support material interface";
  }
  return "Unknown";
}

}  // namespace moldcell::core
