#pragma once
// Planning a model's mold into a folder: what `moldcell plan` and `moldcell run` share (read the
// model, repair it when asked, plan the cut layout and the printable parts, write every plan file
// with plan.json last).

#include <filesystem>
#include <optional>
#include <string>

#include <nlohmann/json.hpp>

#include <moldcell/core/error.hpp>
#include <moldcell/core/profiles.hpp>
#include <moldcell/core/progress.hpp>
#include <moldcell/planner/mold_design.hpp>
#include <moldcell/planner/plan.hpp>

namespace moldcell::app {

/// A casting material profile of `kind` ("silicone" or "resin") read from `path`, or `fallback`
/// when `path` is empty. Errors: FileNotFound, InvalidArgument (not a regular file), Config (not
/// a profile of that kind).
core::Result<core::CastingMaterialProfile> casting_material(const std::string& path, const char* kind,
                                                            core::CastingMaterialProfile fallback);

/// What to plan and where.
struct PlanRequest {
  /// The model file, as the user named it (plan.json's "model").
  std::string model;
  /// The output folder; created when missing.
  std::filesystem::path dir;
  planner::PlanParams params;
  /// The build volume the parts are checked against.
  core::PrinterProfile printer;
  core::CastingMaterialProfile silicone = core::default_silicone();
  core::CastingMaterialProfile resin = core::default_resin();
  /// Repair the model first (its actions are printed on stderr as "repair: ...").
  bool repair = false;
  /// When not empty and `repair` is set, the repaired model is written there (STL).
  std::filesystem::path repaired_model;
  /// Build the printable mold after the cut layout (`--stage mold`); false stops at the layout.
  bool mold = true;
};

/// What was planned; the files are in PlanRequest::dir.
struct PlanOutcome {
  planner::CutLayout layout;
  std::optional<planner::MoldDesign> design;
  /// plan.json as written.
  nlohmann::json report;
};

/// Reads, repairs (when asked) and plans the model, then writes cut_layout.ply, volume.vtu, the
/// mold files and plan.json (with the casting materials, planner::materials_report) last: a previous
/// plan.json is removed first, so that a folder with a plan.json always holds a complete plan. Errors: those
/// of reading, repair and planning (InvalidMesh, Unsupported, Cancelled, ...), Io.
core::Result<PlanOutcome> plan_into_folder(const PlanRequest& request, core::Progress& progress);

}  // namespace moldcell::app
