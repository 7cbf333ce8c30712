// moldcell repair IN OUT: repair a mesh into a closed, manifold, outward, self-intersection-free solid.

#include <algorithm>
#include <cctype>
#include <filesystem>
#include <iostream>

#include <fmt/format.h>

#include <moldcell/core/atomic_file.hpp>
#include <moldcell/core/mesh_io.hpp>
#include <moldcell/core/repair.hpp>

#include "common.hpp"

namespace moldcell::app {
namespace {

struct RepairOptions {
  std::string input;
  std::string output;
  std::string config;
  bool json = false;
};

// A figure that was never computed (negative) is null, not 0.
nlohmann::json measured(double mm) {
  return mm >= 0 ? nlohmann::json(mm) : nlohmann::json(nullptr);
}

int run_repair(const RepairOptions& opt) {
  // Everything that can be checked before any work. OUT may be IN: the input is read whole first
  // and the output replaces it atomically.
  if (auto c = core::check_input_file(opt.input); !c) return report(c.error());
  if (auto c = core::check_output_path(opt.output); !c) return report(c.error());
  {
    std::string ext = std::filesystem::path(opt.output).extension().string();
    std::transform(ext.begin(), ext.end(), ext.begin(), [](unsigned char ch) { return std::tolower(ch); });
    if (ext != ".stl" && ext != ".obj" && ext != ".ply")
      return report({core::ErrorCode::InvalidArgument,
                     opt.output + ": unknown output format; use a .stl, .obj or .ply file name"});
  }
  core::RepairParams params;
  if (!opt.config.empty()) {
    auto p = core::load_config<core::RepairParams>(opt.config);
    if (!p) return report(p.error());
    params = *p;
  }
  auto read = core::read_mesh(opt.input);
  if (!read) return report(read.error());
  TerminalProgress progress;
  auto r = core::repair(read->mesh, params, &progress);
  progress.finish();
  if (!r) return report(core::Error{r.error().code, opt.input + ": cannot repair: " + r.error().message});
  if (auto w = core::write_mesh(r->mesh, opt.output); !w) return report(w.error());
  if (opt.json) {
    nlohmann::json j{{"input", opt.input},
                     {"output", opt.output},
                     {"actions", r->actions},
                     {"warnings", read->warnings},
                     {"voxel_remeshed", r->voxel_remeshed},
                     {"voxel_size_mm", r->voxel_size_mm},
                     {"voxel_volume_mm3", r->voxel_volume_mm3},
                     {"local_faces_cut", r->local_faces_cut},
                     {"hausdorff_max_mm", measured(r->hausdorff_max_mm)},
                     {"hausdorff_rms_mm", measured(r->hausdorff_rms_mm)},
                     {"before", core::to_json(r->before)},
                     {"after", core::to_json(r->after)},
                     {"config", core::to_json(params)}};
    std::cout << j.dump(2) << '\n';
    return Ok;
  }
  std::cout << fmt::format("{} -> {}\n", opt.input, opt.output);
  for (const auto& w : read->warnings) std::cout << "  warning: " << w << '\n';
  for (const auto& a : r->actions) std::cout << "  - " << a << '\n';
  std::cout << fmt::format("  before: {} triangles, {}: {}\n", r->before.triangles,
                           core::to_string(r->before.verdict), r->before.reason);
  std::cout << fmt::format("  after:  {} triangles, volume {:.1f} mm³, {}\n", r->after.triangles,
                           r->after.volume_mm3, core::to_string(r->after.verdict));
  if (r->hausdorff_max_mm >= 0)
    std::cout << fmt::format("  change: within {:.3f} mm of the input (two-sided Hausdorff), RMS {:.3f} mm\n",
                             r->hausdorff_max_mm, r->hausdorff_rms_mm);
  return Ok;
}

void add_repair_command(CLI::App& root, Runner& chosen) {
  auto opt = std::make_shared<RepairOptions>();
  auto* cmd =
      root.add_subcommand("repair", "Repair a mesh into a valid closed solid (writes .stl, .obj or .ply)");
  cmd->add_option("input", opt->input, "Mesh file to repair")->required();
  cmd->add_option("output", opt->output, "Repaired mesh (.stl, .obj or .ply)")->required();
  cmd->add_option("--config", opt->config, "JSON file with repair parameters (see configs/repair.json)");
  cmd->add_flag("--json", opt->json, "Print what was done as JSON");
  cmd->callback([&chosen, opt] { chosen = [opt] { return run_repair(*opt); }; });
}

const CommandRegistration registration{"repair", &add_repair_command};

}  // namespace
}  // namespace moldcell::app
