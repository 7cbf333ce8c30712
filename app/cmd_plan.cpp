// moldcell plan MODEL -o DIR [--config FILE] [--repair] [--stage cut|mold] [--printer FILE]
// [--silicone FILE] [--resin FILE]: the cut layout (issue 3) and the printable mold (issue 9).

#include <filesystem>
#include <iostream>
#include <optional>

#include <fmt/format.h>

#include <moldcell/core/atomic_file.hpp>
#include <moldcell/core/config.hpp>
#include <moldcell/core/profiles.hpp>
#include <moldcell/planner/mold_design.hpp>
#include <moldcell/planner/plan.hpp>

#include "common.hpp"
#include "run_plan.hpp"

namespace moldcell::app {
namespace {

struct PlanOptions {
  std::string input;
  std::string output_dir;
  std::string config;
  std::string stage = "mold";
  std::string printer, silicone, resin;
  bool repair = false;
};

int run_plan(const PlanOptions& opt) {
  planner::PlanParams params;
  if (!opt.config.empty()) {
    if (auto c = core::check_input_file(opt.config); !c) return report(c.error());
    auto loaded = core::load_config<planner::PlanParams>(opt.config);
    if (!loaded) return report(loaded.error());
    params = *loaded;
  }
  core::PrinterProfile printer;
  if (!opt.printer.empty()) {
    if (auto c = core::check_input_file(opt.printer); !c) return report(c.error());
    auto p = core::load_printer_profile(opt.printer);
    if (!p) return report(p.error());
    printer = *p;
  }
  auto silicone = casting_material(opt.silicone, "silicone", core::default_silicone());
  if (!silicone) return report(silicone.error());
  auto resin = casting_material(opt.resin, "resin", core::default_resin());
  if (!resin) return report(resin.error());
  // The output folder is checked before any planning: it may exist (as a folder) or be created
  // in a writable folder.
  const std::filesystem::path dir(opt.output_dir);
  if (auto c = core::check_output_folder(dir); !c) return report(c.error());
  std::error_code exists_ec;
  if (std::filesystem::is_directory(dir, exists_ec))
    for (const char* name : {"plan.json", "cut_layout.ply", "volume.vtu"})
      if (auto c = core::check_output_path(dir / name); !c) return report(c.error());
  if (auto c = core::check_input_file(opt.input); !c) return report(c.error());
  PlanRequest request;
  request.model = opt.input;
  request.dir = dir;
  request.params = params;
  request.printer = printer;
  request.silicone = *silicone;
  request.resin = *resin;
  request.repair = opt.repair;
  request.mold = opt.stage == "mold";
  TerminalProgress progress;
  auto planned = plan_into_folder(request, progress);
  progress.finish();
  if (!planned) return report(planned.error());
  const planner::CutLayout* layout = &planned->layout;
  const std::optional<planner::MoldDesign>& design = planned->design;

  const auto& q = layout->quality;
  const auto& d = layout->directions;
  const auto& topo = q.topology;
  double total = 0;
  for (const auto& t : layout->times) total += t.seconds;
  // The user's words first; the paper's (M, crumbs, additional edges, off the shell) under -v
  // and in plan.json (README "Glossary").
  std::cout << fmt::format(
      "opens along   ({:.3f}, {:.3f}, {:.3f}) and ({:.3f}, {:.3f}, {:.3f}); {:.2f}% of the "
      "surface is seen from neither\n",
      d.d1.x, d.d1.y, d.d1.z, d.d2.x, d.d2.y, d.d2.z, 100 * d.hidden_fraction_pair);
  std::cout << fmt::format(
      "cuts          {} through the silicone, membrane area {:.2f} × the model's surface\n",
      count(q.membrane_patches, "cut"), q.membrane_area_ratio);
  std::vector<std::string> problems;
  if (topo.pieces_with_handles)
    problems.push_back(count(topo.pieces_with_handles, "piece") + " with a handle");
  if (topo.pieces_with_voids) problems.push_back(count(topo.pieces_with_voids, "piece") + " around a hollow");
  if (topo.pieces_off_shell)
    problems.push_back(count(topo.pieces_off_shell, "piece") + " not held by the shell");
  std::cout << fmt::format("pieces        {}: {}\n",
                           count(topo.pieces.size() - topo.crumbs, "silicone piece"),
                           topo.all_balls() ? "each comes off the model whole"
                                            : fmt::format("NOT demoldable ({})", fmt::join(problems, ", ")));
  if (verbose()) {
    std::cout << fmt::format(
        "directions    d1 ({:.3f}, {:.3f}, {:.3f})  d2 ({:.3f}, {:.3f}, {:.3f})  hidden {:.2f}%\n", d.d1.x,
        d.d1.y, d.d1.z, d.d2.x, d.d2.y, d.d2.z, 100 * d.hidden_fraction_pair);
    std::cout << fmt::format("volume        {} points, {} tets\n", layout->volume.volume.points.size(),
                             layout->volume.volume.tets.size());
    std::cout << fmt::format(
        "membranes     {} parting + {} additional edges, {}, area {:.2f} x M ({:.0f} mm²)\n",
        layout->parting_edges, layout->additional_edges, count(q.membrane_patches, "patch"),
        q.membrane_area_ratio, q.membrane_area_mm2);
    const auto& c = layout->completion;
    if (params.completion.enabled)
      std::cout << fmt::format(
          "completion    {} of {} additional edges pruned ({}), {} merged{}, {} cut with {}\n",
          c.pruned_edges, c.paper_edges, count(c.pruned_patches, "tiny patch"),
          count(c.merged_pieces, "floating piece"),
          c.unmerged_floating_pieces
              ? fmt::format(" ({} enclosed by the parting surface stay)", c.unmerged_floating_pieces)
              : std::string(),
          count(c.handles, "handle"), count(c.completion_edges, "edge"));
    std::cout << fmt::format("pieces        {} + {} ({} with handles, {} with voids, {} off the shell): {}\n",
                             topo.pieces.size() - topo.crumbs, count(topo.crumbs, "crumb"),
                             topo.pieces_with_handles, topo.pieces_with_voids, topo.pieces_off_shell,
                             topo.all_balls() ? "every piece is a topological ball" : "NOT demoldable");
    std::cout << fmt::format("angle at M    median {:.1f} deg", q.median_angle_deg);
    if (q.median_angle_unweighted_deg >= 0)
      std::cout << fmt::format(" (unweighted paths: {:.1f} deg)", q.median_angle_unweighted_deg);
    std::cout << '\n';
  } else {
    std::cout << fmt::format("angle         the cuts meet the model at {:.0f}° (median; 90° is square)\n",
                             q.median_angle_deg);
  }
  if (design) {
    const auto& s = design->solids;
    const auto& r = s.resin;
    std::cout << fmt::format("mold          voxels {:.3g} mm; shells lift along ±({:.3f}, {:.3f}, {:.3f})\n",
                             s.voxel_mm, s.lift_axis.x, s.lift_axis.y, s.lift_axis.z);
    std::cout << fmt::format(
        "resin pour    up ({:.3f}, {:.3f}, {:.3f}), tilt {:.0f}°: trapped-air score {:.1f} mm² "
        "(+Z: {:.1f} mm²), {}\n",
        r.direction.x, r.direction.y, r.direction.z, r.tilt_deg, r.score_mm2, s.resin_score_plus_z_mm2,
        count(r.traps.size(), "vent"));
    for (int k = 0; k < 2; ++k)
      std::cout << fmt::format("silicone {}    {:.1f} mL = {:.1f} g ({:.1f} g A + {:.1f} g B), {} mix\n",
                               k + 1, design->silicone[k].volume_ml, design->silicone[k].mass_g,
                               design->silicone[k].part_a_g, design->silicone[k].part_b_g,
                               design->silicone_material.name);
    std::cout << fmt::format("resin         {:.1f} mL = {:.1f} g ({:.1f} g A + {:.1f} g B), {}\n",
                             design->resin.volume_ml, design->resin.mass_g, design->resin.part_a_g,
                             design->resin.part_b_g, design->resin_material.name);
    std::cout << fmt::format("checks        {}\n", design->checks.pass ? "all pass" : "FAILED");
    for (const auto& f : design->checks.failures) std::cout << "  failed: " << f << '\n';
    for (const auto& w : s.warnings) std::cout << "warning: " << w << '\n';
    for (const auto& t : design->times) total += t.seconds;
  }
  std::cout << fmt::format(
      "time          {:.1f} s\noutputs       {} (plan.json, cut_layout.ply, volume.vtu{})\n", total,
      dir.string(), design ? ", shell_1/2.stl, metamold_1/2.stl, silicone_1/2.stl, assembly.ply" : "");
  return Ok;
}

void add_plan_command(CLI::App& root, Runner& chosen) {
  auto opt = std::make_shared<PlanOptions>();
  auto* cmd =
      root.add_subcommand("plan", "Plan a two-piece composite mold: cut layout, printable parts, pour plan");
  cmd->add_option("model", opt->input, "Model file (STL, OBJ, OFF, PLY, optionally .gz), mm")->required();
  cmd->add_option("-o,--output", opt->output_dir, "Output directory")->required();
  cmd->add_option("--config", opt->config, "Planner config (JSON; see configs/planner.json)");
  cmd->add_flag("--repair", opt->repair,
                "Repair the model first (holes, orientation, self-intersections, voids)");
  cmd->add_option("--stage", opt->stage, "Stop after the cut layout (cut) or build the printable mold (mold)")
      ->check(CLI::IsMember({"cut", "mold"}))
      ->capture_default_str();
  cmd->add_option(
      "--printer", opt->printer,
      "Printer profile JSON for the build volume (configs/printers/); default: a generic 200 mm printer");
  cmd->add_option(
      "--silicone", opt->silicone,
      "Silicone profile JSON (configs/materials/); default: silicone_platinum_25a.json (1A:1B, 1.08 g/cm³)");
  cmd->add_option(
      "--resin", opt->resin,
      "Resin profile JSON (configs/materials/); default: epoxy_resin.json (100A:45B, 1.12 g/cm³)");
  cmd->callback([&chosen, opt] { chosen = [opt] { return run_plan(*opt); }; });
}

const CommandRegistration registration{"plan", &add_plan_command};

}  // namespace
}  // namespace moldcell::app
