#pragma once
// What every subcommand shares: turning an Error into a message and an exit code, progress
// bars on a terminal, and the registration signature.

#include <functional>
#include <mutex>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>

#include <moldcell/core/error.hpp>
#include <moldcell/core/progress.hpp>

namespace moldcell::app {

/// Exit codes: 0 ok, 2 bad input or usage, 3 device, 1 internal; 130 cancelled (SIGINT).
enum ExitCode : int { Ok = 0, Internal = 1, BadInput = 2, DeviceFailure = 3, Interrupted = 130 };

/// The one exit-code rule (README "Exit codes"): 2 for bad input, options or files (a file that
/// cannot be read or written, a full disk included), 3 for a device that fails or stops
/// answering, 130 for a cancelled run, 1 only for a bug.
int exit_code(core::ErrorCode code);
/// Prints "moldcell: <message>" on stderr and returns the exit code for the error.
int report(const core::Error& error);
/// Prints a command-line error as one line, "moldcell <command>: <what> (see moldcell <command>
/// --help)", and returns BadInput.
int report_usage_error(const CLI::App& root, const CLI::ParseError& error);

/// "1 hole", "2 holes": `n` and the noun, plural when n != 1 (`many` when the plural is not
/// `one` + "s"; "patch" takes "es").
std::string count(std::size_t n, std::string_view one, std::string_view many = {});

/// -v: subcommands add detail (stage times, counts) to what they print.
void set_verbose(bool on);
bool verbose();

/// Validators for option declarations, so that a bad value is a usage error before any work:
/// an input that is a readable regular file (never a FIFO, device or folder; core::check_input_file);
CLI::Validator input_file();
/// a printer port (core::check_port): tcp://HOST:PORT, or a device path that is not a folder;
CLI::Validator port_spec();
/// an output file whose folder exists and is writable, and that is not a folder (core::check_output_path);
CLI::Validator output_file();
/// a finite number in [min, max] (CLI::Range lets nan through).
CLI::Validator finite_in(double min, double max);
/// a whole number of at least `min` (CLI::NonNegativeNumber's message prints 1.8e308 in full).
CLI::Validator whole_at_least(long long min);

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
/// this waits for one of the two signals, runs `stop` and returns Interrupted after SIGINT
/// (Ctrl-C, as every command), Ok after SIGTERM (a service asked to stop).
int run_until_signal(const std::function<int()>& start, const std::function<void()>& stop);
/// A callback that prints each value on its own line on stdout and flushes (pty paths, for scripts
/// that read them). Thread-safe.
std::function<void(const std::string&)> stdout_line_printer();

/// A progress bar on stderr when it is a terminal; silent otherwise. Cancelled by SIGINT. Each
/// stage gets one bar that only moves forwards: a stage reported again after another one began,
/// or a smaller fraction, is not drawn again. With -v each stage's time is logged as it ends.
class TerminalProgress final : public core::Progress {
 public:
  TerminalProgress();
  ~TerminalProgress() override;
  void update(std::string_view stage, double fraction) override;
  bool cancelled() const override;
  /// Ends the current bar line.
  void finish();

 private:
  void end_stage();  // with mutex_ held
  void end_line();   // with mutex_ held

  // Stages may report from several threads (TBB loops): one update draws at a time, and a
  // smaller fraction that arrives late is not drawn.
  std::mutex mutex_;
  bool tty_;
  std::string stage_;
  std::vector<std::string> done_;  // stages that ended: never drawn again
  int last_permille_ = -1;
  double stage_start_s_ = 0;
  bool drawn_ = false;
};

}  // namespace moldcell::app
