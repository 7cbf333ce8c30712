#pragma once
// The whole MoldDesign (DESIGN.md planner steps 10–11): the cut layout's solids, pour plan,
// quantities and checks, and the files `moldcell plan` writes for them.
//
// Files (all written to a temporary name in DIR and renamed into place):
//   shell_1.stl, shell_2.stl, metamold_1.stl, metamold_2.stl   printed parts, binary STL, placed
//                                                              for printing (z up, on the bed)
//   silicone_1.stl, silicone_2.stl                             the pieces as cast, slits and
//                                                              channels included (model frame)
//   assembly.ply                                               every part assembled, coloured
//                                                              per face (binary PLY)

#include <array>
#include <filesystem>
#include <string>

#include <nlohmann/json.hpp>

#include <moldcell/core/error.hpp>
#include <moldcell/core/profiles.hpp>
#include <moldcell/planner/mold_checks.hpp>
#include <moldcell/planner/mold_solids.hpp>
#include <moldcell/planner/plan.hpp>
#include <moldcell/planner/removability.hpp>

namespace moldcell::planner {

/// Volume and masses of one pour of a two-part material.
struct CastQuantity {
  double volume_ml = 0;
  double mass_g = 0;    ///< volume × density
  double part_a_g = 0;  ///< mass × ratio / (ratio + 1)
  double part_b_g = 0;
  double mix_g = 0;  ///< mass with the material's waste allowance, to mix
};

struct MoldDesign {
  MoldSolids solids;
  MoldChecks checks;
  Removability removability;             ///< M1, from the cut layout
  std::array<CastQuantity, 2> silicone;  ///< per piece
  CastQuantity resin;                    ///< the cast, channels up to the shell's top included
  double model_volume_ml = 0;
  core::CastingMaterialProfile silicone_material, resin_material;
  std::vector<StageTime> times;
};

/// Quantity of `volume_mm3` of `material`.
CastQuantity cast_quantity(double volume_mm3, const core::CastingMaterialProfile& material);

/// Builds the solids, the pour plan, the quantities and the checks for a planned cut layout.
/// Errors: those of build_mold_solids and check_mold, Cancelled.
core::Result<MoldDesign> plan_mold(const core::Mesh& model, const CutLayout& layout, const PlanParams& params,
                                   const core::CastingMaterialProfile& silicone,
                                   const core::CastingMaterialProfile& resin,
                                   const core::PrinterProfile& printer, core::Progress& progress);

/// The "mold" section of plan.json: parts (file, volume, bbox, print placement, fit), channels
/// per silicone piece, pour directions, quantities, checks, removability, times, warnings.
nlohmann::json mold_report(const MoldDesign& design);

/// Writes the six STL files and assembly.ply into `dir`. Errors: Io.
core::Result<void> write_mold_files(const std::filesystem::path& dir, const MoldDesign& design);

/// The output file names of write_mold_files, in order.
std::vector<std::string> mold_file_names();

}  // namespace moldcell::planner
