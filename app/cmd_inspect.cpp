// moldcell inspect FILE [--json]: the validation report and verdict.

#include <chrono>
#include <iostream>

#include <fmt/format.h>

#include <moldcell/core/mesh_io.hpp>
#include <moldcell/core/validate.hpp>

#include "common.hpp"

namespace moldcell::app {
namespace {

struct InspectOptions {
  std::string input;
  bool json = false;
  bool no_self_intersections = false;
};

int run_inspect(const InspectOptions& opt) {
  TerminalProgress progress;
  const auto start = std::chrono::steady_clock::now();
  auto read = core::read_mesh(opt.input);
  if (!read) return report(read.error());
  if (verbose())
    std::cerr << fmt::format("moldcell: read {}: {}{}, {} triangles in {:.2f} s\n", opt.input,
                             core::to_string(read->format), read->gzipped ? " (gzip)" : "",
                             read->mesh.triangles.size(),
                             std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count());
  core::ValidateParams params;
  params.check_self_intersections = !opt.no_self_intersections;
  auto rep = core::validate(read->mesh, params, &progress);
  progress.finish();
  if (!rep) return report(rep.error());
  if (opt.json) {
    auto j = core::to_json(*rep);
    j["file"] = opt.input;
    j["format"] = std::string(core::to_string(read->format));
    j["gzipped"] = read->gzipped;
    j["warnings"] = read->warnings;
    std::cout << j.dump(2) << '\n';
  } else {
    std::cout << core::format_report(*rep, opt.input);
    for (const auto& w : read->warnings) std::cout << "  warning              " << w << '\n';
  }
  // The report is the product: a mesh that is not ready still inspects successfully, but a
  // rejected one exits 2 so scripts can stop on it.
  return rep->verdict == core::Verdict::Rejected ? BadInput : Ok;
}

void add_inspect_command(CLI::App& root, Runner& chosen) {
  auto opt = std::make_shared<InspectOptions>();
  auto* cmd = root.add_subcommand("inspect", "Validate a mesh: topology, genus, defects and a verdict");
  cmd->add_option("file", opt->input, "Mesh file (STL, OBJ, OFF, PLY, optionally .gz)")->required();
  cmd->add_flag("--json", opt->json, "Print the report as JSON");
  cmd->add_flag("--no-self-intersections", opt->no_self_intersections,
                "Skip the exact self-intersection test");
  cmd->callback([&chosen, opt] { chosen = [opt] { return run_inspect(*opt); }; });
}

const CommandRegistration registration{"inspect", &add_inspect_command};

}  // namespace
}  // namespace moldcell::app
