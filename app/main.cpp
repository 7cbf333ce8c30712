// moldcell: model in, composite mold designed, parts sliced, printers driven.
// This file only wires the subcommands; each lives in its own cmd_*.cpp.

#include <exception>
#include <iostream>

#include <spdlog/sinks/stdout_color_sinks.h>

#include <moldcell/core/log.hpp>

#include "common.hpp"

int main(int argc, char** argv) {
  using namespace moldcell::app;
  CLI::App root{"moldcell - composite mold design, slicing and printer control"};
  root.require_subcommand(1);
  root.set_version_flag("--version", std::string("moldcell 0.1.0"));
  bool verbose = false;
  root.add_flag("-v,--verbose", verbose, "Log progress details to stderr");

  Runner chosen;
  for (CommandAdder add : registered_commands()) add(root, chosen);

  try {
    root.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    const int rc = root.exit(e);
    return rc == 0 ? Ok : BadInput;
  }
  moldcell::core::set_log_sink(std::make_shared<spdlog::sinks::stderr_color_sink_mt>(),
                               verbose ? spdlog::level::info : spdlog::level::warn);
  try {
    return chosen ? chosen() : BadInput;
  } catch (const std::exception& e) {
    std::cerr << "moldcell: internal error: " << e.what() << '\n';
    return Internal;
  }
}
