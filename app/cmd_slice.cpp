// moldcell slice PART... -o OUT.gcode: slice closed parts into one Marlin G-code program.

#include <iostream>

#include <fmt/format.h>

#include <moldcell/core/atomic_file.hpp>
#include <moldcell/core/profiles.hpp>
#include <moldcell/fabrication/gcode_estimate.hpp>
#include <moldcell/fabrication/prusaslicer.hpp>
#include <moldcell/fabrication/slicer.hpp>

#include "common.hpp"
#include "run_slice.hpp"

namespace moldcell::app {
namespace {

struct SliceOptions {
  std::vector<std::string> parts;
  std::string printer;
  std::string material;
  std::string config;
  std::string output;
  std::string engine = "moldcell";
  bool json = false;
};

std::string duration(double s) {
  const long t = std::lround(s);
  return t >= 3600 ? fmt::format("{}h {:02}m", t / 3600, (t / 60) % 60)
                   : fmt::format("{}m {:02}s", t / 60, t % 60);
}

int run_slice(const SliceOptions& opt) {
  // Everything that can be checked before any work.
  if (auto c = core::check_output_path(opt.output); !c) return report(c.error());
  for (const auto& p : opt.parts)
    if (auto c = core::check_input_file(p); !c) return report(c.error());
  auto loaded_printer = printer_profile_file(opt.printer);
  if (!loaded_printer) return report(loaded_printer.error());
  const core::PrinterProfile& printer = *loaded_printer;
  auto loaded_material = filament_profile_file(opt.material);
  if (!loaded_material) return report(loaded_material.error());
  const core::FilamentProfile& material = *loaded_material;
  auto loaded_params = slice_params_file(opt.config, printer);
  if (!loaded_params) return report(loaded_params.error());
  const fabrication::SliceParams& params = *loaded_params;

  std::string gcode;
  fabrication::SliceStats stats;
  std::vector<fabrication::PlacedPart> placed;
  if (opt.engine == "prusaslicer") {
    std::vector<std::filesystem::path> files(opt.parts.begin(), opt.parts.end());
    auto r = fabrication::slice_with_prusaslicer(files, params, printer, material);
    if (!r) return report(r.error());
    auto est = fabrication::estimate_gcode(r->gcode, printer);
    if (!est) return report(est.error());
    stats.layer_count = est->layer_count;
    stats.gcode_lines = est->lines;
    stats.print_time_s = est->time_s;
    stats.filament_mm = est->filament_mm;
    const auto use = fabrication::filament_use(est->filament_mm, printer, material);
    stats.filament_cm3 = use.cm3;
    stats.filament_g = use.g;
    stats.filament_cost = use.cost;
    if (auto w = core::write_file_atomic(opt.output, r->gcode); !w) return report(w.error());
    gcode = std::move(r->gcode);
  } else {
    TerminalProgress progress;
    auto r = slice_files(opt.parts, printer, material, params, opt.output, &progress);
    progress.finish();
    if (!r) return report(r.error());
    gcode = std::move(r->gcode);
    stats = std::move(r->stats);
    placed = std::move(r->parts);
  }

  if (opt.json) {
    nlohmann::json j{{"output", opt.output},
                     {"engine", opt.engine},
                     {"printer", printer.name},
                     {"filament", material.name},
                     {"layers", stats.layer_count},
                     {"gcode_lines", stats.gcode_lines},
                     {"print_time_s", stats.print_time_s},
                     {"filament_mm", stats.filament_mm},
                     {"filament_g", stats.filament_g},
                     {"filament_cost", stats.filament_cost},
                     {"retractions", stats.retractions},
                     {"warnings", stats.warnings},
                     {"config", core::to_json(params)}};
    nlohmann::json stages = nlohmann::json::object();
    for (const auto& [name, s] : stats.stage_s) stages[name] = s;
    j["stage_s"] = stages;
    nlohmann::json parts = nlohmann::json::array();
    for (const auto& p : placed)
      parts.push_back({{"name", p.name},
                       {"rotation", p.rotation},
                       {"bbox_min_mm", {p.bbox.min.x, p.bbox.min.y, p.bbox.min.z}},
                       {"bbox_max_mm", {p.bbox.max.x, p.bbox.max.y, p.bbox.max.z}},
                       {"overhang_area_before_mm2", p.overhang_area_before_mm2},
                       {"overhang_area_mm2", p.overhang_area_mm2}});
    j["parts"] = parts;
    std::cout << j.dump(2) << '\n';
    return Ok;
  }
  std::cout << fmt::format("{} ({} engine, {}, {})\n", opt.output, opt.engine, printer.name, material.name);
  for (const auto& p : placed) {
    const core::Vec3 s = p.bbox.size();
    std::cout << fmt::format("  {}: {:.1f} × {:.1f} × {:.1f} mm at x {:.1f}, y {:.1f}", p.name, s.x, s.y, s.z,
                             p.bbox.min.x, p.bbox.min.y);
    if (p.overhang_area_before_mm2 > p.overhang_area_mm2 + 1e-6)
      std::cout << fmt::format(", turned to need support under {:.0f} mm² instead of {:.0f} mm²",
                               p.overhang_area_mm2, p.overhang_area_before_mm2);
    std::cout << '\n';
  }
  std::cout << fmt::format("  {}, {}, print time {}, filament {:.2f} m ({:.1f} g)\n",
                           count(stats.layer_count, "layer"), count(stats.gcode_lines, "line"),
                           duration(stats.print_time_s), stats.filament_mm / 1000, stats.filament_g);
  for (const auto& w : stats.warnings) std::cout << "  warning: " << w << '\n';
  return Ok;
}

void add_slice_command(CLI::App& root, Runner& chosen) {
  auto opt = std::make_shared<SliceOptions>();
  auto* cmd = root.add_subcommand("slice", "Slice closed parts into Marlin G-code for one printer");
  cmd->add_option("parts", opt->parts, "Part files (STL, OBJ, OFF, PLY); all go on one bed")->required();
  cmd->add_option("--printer", opt->printer,
                  "Printer profile JSON (configs/printers/); default: a generic 200 mm Marlin printer");
  cmd->add_option("--material", opt->material, "Filament profile JSON (configs/materials/); default: PLA");
  cmd->add_option("--config", opt->config, "Slice settings JSON (see configs/slicer.json)");
  cmd->add_option("-o,--output", opt->output, "G-code file to write")->required();
  cmd->add_option("--engine", opt->engine,
                  "moldcell (default) or prusaslicer (runs the prusa-slicer program)")
      ->check(CLI::IsMember({"moldcell", "prusaslicer"}));
  cmd->add_flag("--json", opt->json, "Print the summary as JSON");
  cmd->callback([&chosen, opt] { chosen = [opt] { return run_slice(*opt); }; });
}

const CommandRegistration registration{"slice", &add_slice_command};

}  // namespace
}  // namespace moldcell::app
