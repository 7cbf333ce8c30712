#pragma once
// Driving a workcell: what `moldcell workcell run` and `moldcell run` share (in-process
// simulators for "sim" printers without a port, the runner with its journal, stop signals, the
// live status board, and the report).

#include <filesystem>
#include <string>

#include <nlohmann/json.hpp>

#include <moldcell/core/error.hpp>
#include <moldcell/devices/workcell.hpp>
#include <moldcell/sim/simulator.hpp>

namespace moldcell::app {

/// A printer's "sim" object: SimParams' scalar fields and dialect, plus "faults" (a spec string)
/// and "seed". The simulated machine is the printer's own profile. Errors: Config naming the
/// printer.
core::Result<sim::SimParams> sim_params(const devices::Workcell& cell, const devices::WorkcellPrinter& p);

/// One journal job as JSON (`workcell status --json`).
nlohmann::json job_json(const devices::JournalJob& j);
/// A workcell report as JSON (`workcell run --json`, `workcell status --json`).
nlohmann::json report_json(const devices::WorkcellReport& r);
/// Prints a workcell report on stdout, as a table or as JSON.
void print_report(const devices::WorkcellReport& r, bool json);

/// How drive_workcell runs the cell.
struct DriveOptions {
  devices::WorkcellRunParams run;
  /// When not empty, each in-process simulator writes its print record to
  /// `record_dir/<printer>.jsonl` when it stops (the folder must exist).
  std::filesystem::path record_dir;
  /// When stderr is not a terminal: a status line per printer every this many seconds; 0 = none
  /// (on a terminal the board is redrawn in place every 0.5 s whatever this is).
  double plain_status_interval_s = 0;
};

/// What a drive ended with.
struct DriveOutcome {
  devices::WorkcellReport report;
  /// Ctrl-C, SIGTERM or SIGHUP stopped it (running jobs left interrupted, resumable).
  bool stopped = false;
};

/// Starts an in-process simulator for every "sim" printer without a port, runs every queued job
/// (resuming interrupted ones) with a live status board on a terminal, and stops the simulators.
/// SIGINT, SIGTERM and SIGHUP stop every running job cleanly (drained, heaters off, parked) and
/// leave it interrupted in the journal: the next run resumes it. Errors: those of the simulators
/// and of WorkcellRunner::run.
core::Result<DriveOutcome> drive_workcell(devices::Workcell& cell, const DriveOptions& options);

/// The exit code of a finished drive (README "Exit codes"): 1 when the journal could not record
/// an outcome, 130 when stopped by a signal, 3 when a job failed, is interrupted or still waits
/// for a printer, else 0; the reasons go to stderr. `again` is the command that resumes.
int drive_exit_code(const DriveOutcome& outcome, const std::string& again);

}  // namespace moldcell::app
