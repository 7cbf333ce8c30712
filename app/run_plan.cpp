#include "run_plan.hpp"

#include <iostream>
#include <variant>

#include <fmt/format.h>

#include <moldcell/core/atomic_file.hpp>
#include <moldcell/core/config.hpp>
#include <moldcell/core/mesh_io.hpp>
#include <moldcell/core/repair.hpp>
#include <moldcell/planner/mold_design.hpp>
#include <moldcell/planner/plan.hpp>
#include <moldcell/planner/plan_output.hpp>

namespace moldcell::app {

core::Result<core::CastingMaterialProfile> casting_material(const std::string& path, const char* kind,
                                                            core::CastingMaterialProfile fallback) {
  if (path.empty()) return fallback;
  if (auto c = core::check_input_file(path); !c) return tl::unexpected(c.error());
  auto m = core::load_material_profile(path);
  if (!m) return tl::unexpected(m.error());
  const auto* cast = std::get_if<core::CastingMaterialProfile>(&*m);
  if (!cast || cast->kind != kind)
    return core::fail(core::ErrorCode::Config, fmt::format("{}: is not a {} profile", path, kind));
  return *cast;
}

core::Result<PlanOutcome> plan_into_folder(const PlanRequest& request, core::Progress& progress) {
  const std::filesystem::path& dir = request.dir;
  {
    std::error_code ec;
    std::filesystem::create_directories(dir, ec);
    if (ec)
      return core::fail(core::ErrorCode::InvalidArgument,
                        fmt::format("{}: cannot create the folder: {}", dir.string(), ec.message()));
  }
  auto read = core::read_mesh(request.model);
  if (!read) return tl::unexpected(read.error());
  core::Mesh model = std::move(read->mesh);
  if (request.repair) {
    auto repaired = core::repair(model, {}, &progress);
    if (!repaired) return tl::unexpected(repaired.error());
    for (const auto& a : repaired->actions) std::cerr << "repair: " << a << '\n';
    model = std::move(repaired->mesh);
    if (!request.repaired_model.empty())
      if (auto w = core::write_mesh(model, request.repaired_model); !w) return tl::unexpected(w.error());
  }
  auto layout = planner::plan(model, request.model, request.params, progress);
  if (!layout) return tl::unexpected(layout.error());
  PlanOutcome out{std::move(*layout), std::nullopt, {}};
  if (request.mold) {
    auto d = planner::plan_mold(model, out.layout, request.params, request.silicone, request.resin,
                                request.printer, progress);
    if (!d) return tl::unexpected(d.error());
    out.design = std::move(*d);
  }

  out.report = planner::plan_report(out.layout, request.params);
  out.report["model"] = request.model;
  out.report["repaired"] = request.repair;
  out.report["stage"] = request.mold ? "mold" : "cut";
  if (out.design) {
    out.report["mold"] = planner::mold_report(*out.design);
    out.report["printer"] = request.printer.name;
    // The whole casting profiles the mold was planned with, so that the sheet reads pot life,
    // cure time and degassing beside the masses.
    out.report["materials"] =
        planner::materials_report(out.design->silicone_material, out.design->resin_material);
  }
  // The plan.json goes last: it is the index of a complete output folder. A previous run's is
  // removed first, so that a write failing part way never leaves an index beside files it does
  // not describe (each file itself is complete or absent: every write is atomic).
  {
    std::error_code ec;
    std::filesystem::remove(dir / "plan.json", ec);
    if (ec)
      return core::fail(core::ErrorCode::Io,
                        fmt::format("{}: cannot replace it: {}", (dir / "plan.json").string(), ec.message()));
  }
  if (auto w = planner::write_cut_layout_ply(dir / "cut_layout.ply", out.layout.membranes); !w)
    return tl::unexpected(w.error());
  if (auto w = planner::write_volume_vtu(dir / "volume.vtu", out.layout.volume.volume, out.layout.labels,
                                         &out.layout.cuts);
      !w)
    return tl::unexpected(w.error());
  if (out.design)
    if (auto w = planner::write_mold_files(dir, *out.design); !w) return tl::unexpected(w.error());
  if (auto w = core::write_json_file(out.report, dir / "plan.json"); !w) return tl::unexpected(w.error());
  return out;
}

}  // namespace moldcell::app
