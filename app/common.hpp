#pragma once
// What every subcommand shares: turning an Error into a message and an exit code, progress
// bars on a terminal, and the registration signature.

#include <functional>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>

#include <moldcell/core/error.hpp>
#include <moldcell/core/progress.hpp>

namespace moldcell::app {

/// Exit codes: 0 ok, 2 bad input or usage, 3 device, 1 internal; 130 cancelled (SIGINT).
enum ExitCode : int { Ok = 0, Internal = 1, BadInput = 2, DeviceFailure = 3, Interrupted = 130 };

int exit_code(core::ErrorCode code);
/// Prints "moldcell: <message>" on stderr and returns the exit code for the error.
int report(const core::Error& error);

/// The action of the subcommand that was chosen on the command line.
using Runner = std::function<int()>;
/// Each subcommand file defines one of these; it adds its subcommand to `root` and, when the
/// subcommand is chosen, sets `chosen`.
using CommandAdder = void (*)(CLI::App& root, Runner& chosen);

/// Every cmd_*.cpp registers its adder with one namespace-scope object:
///   static const CommandRegistration registration{"inspect", &add_inspect_command};
/// so that adding a subcommand touches no other file. Commands appear sorted by name.
struct CommandRegistration {
  CommandRegistration(const char* name, CommandAdder adder);
};
/// The registered adders, sorted by command name.
std::vector<CommandAdder> registered_commands();

/// Runs a long-lived service (a simulated printer) until SIGINT or SIGTERM. SIGINT and SIGTERM
/// are blocked first, so that threads `start` creates inherit the mask and only the waiting thread
/// sees them; then `start` runs: a non-zero result is returned at once (its exit code). Otherwise
/// this waits for one of the two signals, runs `stop` and returns Ok.
int run_until_signal(const std::function<int()>& start, const std::function<void()>& stop);
/// A callback that prints each value on its own line on stdout and flushes (pty paths, for scripts
/// that read them). Thread-safe.
std::function<void(const std::string&)> stdout_line_printer();

/// A progress bar on stderr when it is a terminal; silent otherwise. Cancelled by SIGINT.
class TerminalProgress final : public core::Progress {
 public:
  TerminalProgress();
  ~TerminalProgress() override;
  void update(std::string_view stage, double fraction) override;
  bool cancelled() const override;
  /// Ends the current bar line.
  void finish();

 private:
  bool tty_;
  std::string stage_;
  int last_permille_ = -1;
  double stage_start_s_ = 0;
  bool drawn_ = false;
};

}  // namespace moldcell::app
