// moldcell sheet PLAN_DIR [--gcode DIR] [--silicone F] [--resin F] -o SHEET_DIR: the casting sheet
// of a planned mold (HTML with the pictures embedded, Markdown with the pictures beside it, JSON);
// the materials' figures come from plan.json, --silicone/--resin override them.

#include <filesystem>
#include <iostream>

#include <fmt/format.h>

#include <moldcell/core/atomic_file.hpp>
#include <moldcell/fabrication/casting_sheet.hpp>

#include "common.hpp"

namespace moldcell::app {
namespace {

struct SheetOptions {
  std::string plan_dir;
  std::string gcode_dir;
  std::string output_dir;
  std::string silicone, resin;
  int width = fabrication::CastingSheetParams{}.picture_width;
  bool json = false;
};

// A folder that must exist and hold the inputs.
core::Result<void> check_input_folder(const std::filesystem::path& dir, const char* what) {
  std::error_code ec;
  if (!std::filesystem::exists(dir, ec))
    return core::fail(core::ErrorCode::FileNotFound,
                      fmt::format("{}: no such folder ({})", dir.string(), what));
  if (!std::filesystem::is_directory(dir, ec))
    return core::fail(core::ErrorCode::InvalidArgument,
                      fmt::format("{}: is not a folder ({})", dir.string(), what));
  return {};
}

int run_sheet(const SheetOptions& opt) {
  // Everything that can be checked before any work.
  if (auto c = check_input_folder(opt.plan_dir, "the output of moldcell plan"); !c) return report(c.error());
  if (auto c = core::check_input_file(std::filesystem::path(opt.plan_dir) / "plan.json"); !c)
    return report(c.error());
  if (!opt.gcode_dir.empty())
    if (auto c = check_input_folder(opt.gcode_dir, "the G-code of the parts"); !c) return report(c.error());
  for (const auto* f : {&opt.silicone, &opt.resin})
    if (!f->empty())
      if (auto c = core::check_input_file(*f); !c) return report(c.error());
  if (auto c = core::check_output_folder(opt.output_dir); !c) return report(c.error());
  fabrication::CastingSheetParams params;
  params.picture_width = opt.width;
  params.silicone_profile = opt.silicone;
  params.resin_profile = opt.resin;
  if (auto c = fabrication::check_params(params); !c)
    return report({c.error().code, "--width: " + c.error().message});

  auto files = fabrication::write_casting_sheet(opt.plan_dir, opt.gcode_dir, opt.output_dir, params);
  if (!files) return report(files.error());

  if (opt.json) {
    nlohmann::json pictures = nlohmann::json::array();
    for (const auto& p : files->pictures) pictures.push_back(p.string());
    nlohmann::json j{{"html", files->html.string()}, {"markdown", files->markdown.string()},
                     {"json", files->json.string()}, {"pictures", pictures},
                     {"steps", files->steps},        {"warnings", files->warnings},
                     {"render_s", files->render_s},  {"total_s", files->total_s}};
    std::cout << j.dump(2) << '\n';
    return Ok;
  }
  std::cout << fmt::format("{} ({}, {}, {:.1f} s)\n", files->html.string(), count(files->steps, "step"),
                           count(files->pictures.size(), "picture"), files->total_s);
  std::cout << fmt::format("  also {} and {}, pictures beside them\n", files->markdown.filename().string(),
                           files->json.filename().string());
  for (const auto& w : files->warnings) std::cout << "  warning: " << w << '\n';
  return Ok;
}

void add_sheet_command(CLI::App& root, Runner& chosen) {
  auto opt = std::make_shared<SheetOptions>();
  auto* cmd =
      root.add_subcommand("sheet", "Write the casting sheet (HTML, Markdown, JSON) of a planned mold");
  cmd->add_option("plan", opt->plan_dir, "Folder written by moldcell plan (plan.json and the part meshes)")
      ->required();
  cmd->add_option("--gcode", opt->gcode_dir,
                  "Folder of the parts' G-code (shell_1.gcode, ...): print times, filament and printers");
  cmd->add_option("--silicone", opt->silicone,
                  "Silicone profile (configs/materials/) overriding plan.json's: pot life, cure time; must "
                  "be the plan's material");
  cmd->add_option("--resin", opt->resin,
                  "Resin profile overriding plan.json's: pot life, cure time; must be the plan's material");
  cmd->add_option("--width", opt->width, "Picture width, pixels (200-4000; height 3/4 of it)")
      ->check(CLI::Range(200, 4000));
  cmd->add_option("-o,--output", opt->output_dir, "Folder to write the sheet into (created when missing)")
      ->required();
  cmd->add_flag("--json", opt->json, "Print the summary as JSON");
  cmd->callback([&chosen, opt] { chosen = [opt] { return run_sheet(*opt); }; });
}

const CommandRegistration registration{"sheet", &add_sheet_command};

}  // namespace
}  // namespace moldcell::app
