// moldcell plan MODEL -o DIR [--config FILE] [--repair]: the cut layout (issue 3).

#include <filesystem>
#include <iostream>

#include <fmt/format.h>

#include <moldcell/core/config.hpp>
#include <moldcell/core/mesh_io.hpp>
#include <moldcell/core/repair.hpp>
#include <moldcell/planner/plan.hpp>
#include <moldcell/planner/plan_output.hpp>

#include "common.hpp"

namespace moldcell::app {
namespace {

struct PlanOptions {
  std::string input;
  std::string output_dir;
  std::string config;
  bool repair = false;
};

int run_plan(const PlanOptions& opt) {
  planner::PlanParams params;
  if (!opt.config.empty()) {
    auto loaded = core::load_config<planner::PlanParams>(opt.config);
    if (!loaded) return report(loaded.error());
    params = *loaded;
  }
  auto read = core::read_mesh(opt.input);
  if (!read) return report(read.error());
  core::Mesh model = std::move(read->mesh);
  TerminalProgress progress;
  if (opt.repair) {
    auto repaired = core::repair(model, {}, &progress);
    if (!repaired) return report(repaired.error());
    for (const auto& a : repaired->actions) std::cerr << "repair: " << a << '\n';
    model = std::move(repaired->mesh);
  }
  auto layout = planner::plan(model, opt.input, params, progress);
  progress.finish();
  if (!layout) return report(layout.error());

  const std::filesystem::path dir(opt.output_dir);
  std::error_code ec;
  std::filesystem::create_directories(dir, ec);
  if (ec) return report({core::ErrorCode::Io, fmt::format("cannot create {}: {}", dir.string(), ec.message())});
  auto json = planner::plan_report(*layout, params);
  json["model"] = opt.input;
  json["repaired"] = opt.repair;
  if (auto w = core::write_json_file(json, dir / "plan.json"); !w) return report(w.error());
  if (auto w = planner::write_cut_layout_ply(dir / "cut_layout.ply", layout->membranes); !w) return report(w.error());
  if (auto w = planner::write_volume_vtu(dir / "volume.vtu", layout->volume.volume, layout->labels, &layout->cuts); !w)
    return report(w.error());

  const auto& q = layout->quality;
  const auto& d = layout->directions;
  double total = 0;
  for (const auto& t : layout->times) total += t.seconds;
  std::cout << fmt::format("directions    d1 ({:.3f}, {:.3f}, {:.3f})  d2 ({:.3f}, {:.3f}, {:.3f})  hidden {:.2f}%\n",
                           d.d1.x, d.d1.y, d.d1.z, d.d2.x, d.d2.y, d.d2.z, 100 * d.hidden_fraction_pair);
  std::cout << fmt::format("volume        {} points, {} tets\n", layout->volume.volume.points.size(),
                           layout->volume.volume.tets.size());
  std::cout << fmt::format("membranes     {} parting + {} additional edges, {} patches, area {:.2f} x object\n",
                           layout->parting_edges, layout->additional_edges, q.membrane_patches,
                           q.membrane_area_ratio);
  const auto& c = layout->completion;
  if (params.completion.enabled)
    std::cout << fmt::format(
        "completion    {} of {} additional edges pruned ({} tiny patches), {} floating pieces merged{}, "
        "{} handles cut with {} edges\n",
        c.pruned_edges, c.paper_edges, c.pruned_patches, c.merged_pieces,
        c.unmerged_floating_pieces ? fmt::format(" ({} enclosed by the parting surface stay)", c.unmerged_floating_pieces)
                                   : std::string(),
        c.handles, c.completion_edges);
  std::cout << fmt::format("pieces        {} + {} crumbs ({} with handles, {} off the shell): {}\n",
                           q.topology.pieces.size() - q.topology.crumbs, q.topology.crumbs,
                           q.topology.pieces_with_handles, q.topology.pieces_off_shell,
                           q.topology.all_balls() ? "every piece is a topological ball" : "NOT demoldable");
  std::cout << fmt::format("angle at M    median {:.1f} deg", q.median_angle_deg);
  if (q.median_angle_unweighted_deg >= 0)
    std::cout << fmt::format(" (unweighted paths: {:.1f} deg)", q.median_angle_unweighted_deg);
  std::cout << fmt::format("\ntime          {:.1f} s\noutputs       {} (cut_layout.ply, volume.vtu, plan.json)\n",
                           total, dir.string());
  return Ok;
}

void add_plan_command(CLI::App& root, Runner& chosen) {
  auto opt = std::make_shared<PlanOptions>();
  auto* cmd = root.add_subcommand("plan", "Plan the cut layout of a two-piece composite mold");
  cmd->add_option("model", opt->input, "Model file (STL, OBJ, OFF, PLY, optionally .gz), mm")->required();
  cmd->add_option("-o,--output", opt->output_dir, "Output directory")->required();
  cmd->add_option("--config", opt->config, "Planner config (JSON; see configs/planner.json)");
  cmd->add_flag("--repair", opt->repair, "Repair the model first (holes, orientation, self-intersections, voids)");
  cmd->callback([&chosen, opt] { chosen = [opt] { return run_plan(*opt); }; });
}

const CommandRegistration registration{"plan", &add_plan_command};

}  // namespace
}  // namespace moldcell::app
