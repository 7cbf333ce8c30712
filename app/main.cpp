// moldcell: model in, composite mold designed, parts sliced, printers driven.
// This file only wires the subcommands; each lives in its own cmd_*.cpp.

#include <exception>
#include <iostream>
#include <string>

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

  // The first word that is not an option names the command: say so when it names none (CLI11
  // would answer "A subcommand is required").
  for (int i = 1; i < argc; ++i) {
    const std::string word = argv[i];
    if (word.empty() || word[0] == '-') continue;
    std::string names;
    bool known = false;
    for (const CLI::App* sub : root.get_subcommands([](CLI::App*) { return true; })) {
      known = known || sub->check_name(word);
      names += (names.empty() ? "" : ", ") + sub->get_name();
    }
    if (!known) {
      std::cerr << "moldcell: unknown command '" << word << "' (commands: " << names << ")\n";
      return BadInput;
    }
    break;
  }
  try {
    root.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    // --help and --version print on stdout and succeed; a usage error is one line on stderr.
    if (e.get_exit_code() == static_cast<int>(CLI::ExitCodes::Success))
      return root.exit(e) == 0 ? Ok : BadInput;
    return report_usage_error(root, e);
  }
  set_verbose(verbose);
  moldcell::core::set_log_sink(std::make_shared<spdlog::sinks::stderr_color_sink_mt>(),
                               verbose ? spdlog::level::info : spdlog::level::warn);
  try {
    return chosen ? chosen() : BadInput;
  } catch (const std::exception& e) {
    std::cerr << "moldcell: internal error: " << e.what() << '\n';
    return Internal;
  }
}
