#pragma once
// A workcell: several printers declared in one JSON file, a queue of jobs, each job given to a free
// printer whose profile fits it, all printers streaming concurrently (one thread per printer, each
// with its own PrinterSession), live status, and a journal (journal.hpp) that survives the
// controller being killed.
//
// Workcell file (every key documented in configs/workcell/README.md):
//   { "name": "bench",
//     "journal": "bench.journal.sqlite",            (relative to the file; default <file>.journal.sqlite)
//     "printers": [ { "name": "mk3", "port": "/dev/serial/by-id/usb-Prusa...", "profile":
//     "../printers/x.json",
//                     "material": "PLA" },
//                   { "name": "sim-a", "sim": { "time_scale": 50, "faults": "" }, "profile": "...",
//                     "material": "PLA", "continuous": true } ],
//     "jobs": [ { "name": "shell_a", "gcode": "a.gcode", "copies": 1, "material": "PLA",
//                 "nozzle_diameter_mm": 0.4, "printer": "" } ] }
// A printer has "port" (a real printer), "sim" (a simulated one) or both (a simulator run as a
// process of its own, `moldcell workcell sim FILE NAME`, which keeps a link to its pty at `port` and
// outlives the controller). devices never starts simulators (it may not include sim): the
// application starts one per printer that has "sim" and no "port", and fills in `port`.
//
// RECOVERY POLICY (what happens to a job that was streaming when the controller died)
//   The firmware's `ok` means "queued", not "executed", and the journal's acknowledgement count is
//   written in batches, so after a crash the journal only knows next_index <= k <= sent_limit,
//   where k is the number of commands the printer accepted. Resuming from next_index would print
//   up to a window of lines twice; resuming from sent_limit would skip some. Neither is acceptable,
//   so on restart the controller asks the printer itself, before any handshake (which would reset
//   its line counter):
//     1. open the port and send one numbered probe line whose number cannot be the next one
//        (`N<last+100000> M105*cs`, preceded by a newline that terminates any half-written line);
//     2. a Marlin-style firmware that was not reset answers `Error:Line Number is not Last Line
//        Number+1, Last Line: n` / `Resend: n+1`: it holds every line up to n and nothing after;
//     3. n maps to a command index through the journalled (index, line number) of the last
//        acknowledgement; k = next_index + (n - last_line_number) - (host lines in between);
//     4. if next_index <= k <= sent_limit, the job resumes at command k after the normal handshake:
//        every command reaches the printer exactly once. The printer kept its position,
//        temperatures and modes (it was never reset), so nothing needs restoring.
//   Otherwise the position is unknowable — the board rebooted (a `start` banner; AVR/CH340
//   boards reset when the port opens), answered nothing, answered `ok` to the probe (a firmware
//   that ignores line numbers), or reported n outside the bracket — and the job is cancelled:
//   heaters off, fan off, motors off; the journal records next_index, sent_limit and why. It is
//   never re-run automatically (a half-printed part is on the bed). With on_interrupted = "cancel"
//   every interrupted job is cancelled that way without probing.
//   The same probe serves a printer whose link drops mid-job (USB unplugged, re-enumerated): the
//   job stays Printing in the journal while the controller waits up to reconnect_timeout_s for
//   the port to come back (the same path, or — for a USB device whose identity was seen at
//   connect — whatever port now carries the same VID:PID and serial number), then probes it and
//   resumes at exactly k, or cancels it safely when the board rebooted (a USB-powered board lost
//   power with the link).
//
// CANCEL (`workcell cancel`, request_workcell_cancel): a request is journalled; the controller
//   streaming the job stops it cleanly within a second (lines in flight drained, heaters and fan
//   off, lift, park, motors off) and the journal says cancelled, with the commands acknowledged.
//   A job with a request is never started, resumed or re-run: a queued one is cancelled before it
//   starts; one a dead controller left streaming is stopped safely by the next `workcell run`.
//
//   Lines the session numbers for itself between job commands (temperature polls of a printer
//   without autoreport, the M105 of an ok timeout) are journalled durably before they are sent
//   (JobObserver::on_host_line, Journal::host_line), and step 3 leaves those above the last
//   acknowledgement out of the count.

#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include <moldcell/core/config.hpp>
#include <moldcell/core/error.hpp>
#include <moldcell/core/math.hpp>
#include <moldcell/core/profiles.hpp>
#include <moldcell/core/progress.hpp>
#include <moldcell/devices/journal.hpp>
#include <moldcell/devices/print_job.hpp>

namespace moldcell::devices {

/// What a G-code program needs from a printer, from its header comments and its moves.
struct JobRequirements {
  /// Filament type from `; filament_type = PLA` (PrusaSlicer/Orca), `;MATERIAL:` or
  /// `; material = ` headers; empty when the file does not say.
  std::string material;
  /// From `; nozzle_diameter = 0.4` or `;EXTRUDER_TRAIN.0.NOZZLE.DIAMETER:0.4`; 0 when not given.
  double nozzle_diameter_mm = 0;
  /// From `; filament_diameter = 1.75`; 0 when not given.
  double filament_diameter_mm = 0;
  /// Box of the extruding moves (the part), mm, machine coordinates; empty for a program that
  /// extrudes nothing.
  core::BBox part_extents;
  /// Box of every move end point (travel included), mm.
  core::BBox motion_extents;
};

/// Scans G-code text (G90/G91, M82/M83, G92 and G28 tracked; G2/G3 by their end points).
JobRequirements analyze_gcode(std::string_view text);

struct WorkcellPrinter {
  /// Unique name shown in status lines and stored in the journal.
  std::string name;
  /// Serial port, by-id path, pty link or tcp://host:port. Empty for an in-process "sim" printer
  /// until the application has started its simulator.
  std::string port;
  /// The "sim" object as JSON text (simulator settings, read by the application); empty for a
  /// real printer.
  std::string sim_json;
  /// Printer profile path (resolved against the workcell file's folder) and its content.
  std::filesystem::path profile_path;
  core::PrinterProfile profile;
  /// Filament loaded, e.g. "PLA" (compared case-insensitively with a job's material); a path
  /// ending in .json names a filament profile whose "name" is used.
  std::string material;
  /// Take another job after finishing one (a belt printer, or an ejection script in end_gcode).
  /// false: one job per run, because somebody has to clear the bed. Default false.
  bool continuous = false;
  /// Temperature autoreport interval (M155), or poll interval (numbered M105 between job lines)
  /// for a firmware without autoreport, s; 0 = none. Range 0..60; default 2.
  double temperature_interval_s = 2;
};

struct WorkcellJob {
  /// Unique name; copies get "#2", "#3", ... appended to all but the first.
  std::string name;
  /// G-code path (resolved against the workcell file's folder).
  std::filesystem::path gcode;
  /// What it needs: from the file, overridden by the job entry's "material" /
  /// "nozzle_diameter_mm" / "filament_diameter_mm".
  JobRequirements needs;
  /// Only this printer may take it; empty = any that fits.
  std::string printer;
  /// The commands and their digest (command_digest).
  GcodeCommands program;
  std::string digest;
};

struct Workcell {
  std::string name;
  std::filesystem::path file;
  std::filesystem::path journal_path;
  std::vector<WorkcellPrinter> printers;
  std::vector<WorkcellJob> jobs;
};

/// Reads a workcell file, its printer profiles and job G-code. Errors: FileNotFound (the file, a
/// profile or a G-code file, named), Config (unknown keys, a printer with both or neither of
/// "port"/"sim", duplicate names, a job pinned to an unknown printer), Parse (bad G-code).
core::Result<Workcell> load_workcell(const std::filesystem::path& path);

/// What `workcell status` needs from a workcell file without reading its profiles and G-code (a
/// finished job whose G-code moved still shows): the journal path and each printer's name and
/// port (empty for an in-process sim). Errors: FileNotFound, Parse, Config (not a JSON object).
struct WorkcellFileInfo {
  std::filesystem::path journal_path;
  std::vector<std::pair<std::string, std::string>> printers;  ///< name, port
};
core::Result<WorkcellFileInfo> read_workcell_file_info(const std::filesystem::path& path);

/// A stable digest of a command list (FNV-1a 64 over the commands, hex).
std::string command_digest(const GcodeCommands& program);

/// Why `printer` cannot print `job`; empty when it fits. Bed: the part's extents lie within
/// [0, bed] on X and Y (0.5 mm tolerance) and below max_z_mm; nozzle within 0.01 mm; filament
/// diameter within 0.05 mm; material equal ignoring case. Requirements the job leaves open match.
std::string fit_problem(const WorkcellJob& job, const WorkcellPrinter& printer);

/// Job indices each printer could take, and the jobs no printer fits (with every printer's reason).
struct FitPlan {
  std::vector<std::vector<std::size_t>> candidates;        ///< per printer, in queue order
  std::vector<std::pair<std::size_t, std::string>> unfit;  ///< job index, reason
};
FitPlan plan_fits(const Workcell& cell);

/// The queue: each free printer takes the first queued job that fits it. Thread-safe.
class JobQueue {
 public:
  JobQueue(const Workcell& cell, std::vector<std::size_t> queued_jobs);
  /// The next job for printer `p` (index into cell.jobs), or nullopt when none that fits it is
  /// left. Removes it from the queue.
  std::optional<std::size_t> take(std::size_t printer);
  /// Puts a taken job back in its queue position (its printer went offline before starting it).
  void give_back(std::size_t job);
  /// Jobs still queued.
  std::vector<std::size_t> remaining() const;

 private:
  const Workcell& cell_;
  FitPlan fits_;
  mutable std::mutex mutex_;
  std::vector<std::size_t> queue_;
};

struct WorkcellRunParams {
  /// What to do with a job that was streaming when the previous controller died: "resume"
  /// (probe the printer, resume exactly where it is when that is certain, else cancel) or
  /// "cancel" (always cancel). Default "resume".
  std::string on_interrupted = "resume";
  /// Commands reserved (journalled sent_limit) ahead of the last acknowledgement; a new
  /// reservation is made when fewer than half remain. Range 64..100000; default 512 (the
  /// session never has more than BUFSIZE-1 <= 63 lines in flight).
  int reserve_ahead = 512;
  /// How long the recovery probe waits for the printer's answer, s. Range 0.5..60; default 5.
  double probe_timeout_s = 5;
  /// Handshake time per printer, s. Range 1..120; default 10.
  double handshake_timeout_s = 10;
  /// Drive DTR on open (asserting it resets AVR/CH340 boards, which makes a resume impossible).
  /// Default true (what every host does; a board that resets is then cancelled on recovery).
  bool dtr = true;
  /// How long to wait for a printer whose link dropped mid-job to come back before the job
  /// fails, s; 0 fails it at once. Range 0..3600; default 60.
  double reconnect_timeout_s = 60;
  /// How often the journal is checked for cancel requests (`workcell cancel`), s. Range
  /// 0.05..10; default 0.25.
  double cancel_poll_s = 0.25;
  JournalParams journal;
};
void describe(WorkcellRunParams& p, core::FieldVisitor& v);

/// One printer's line of the live status.
struct PrinterSnapshot {
  std::string printer;
  /// "connecting", "idle", "printing", "recovering", "cancelling", "offline", "done".
  std::string state;
  std::string job;
  std::size_t next_index = 0;
  std::size_t total = 0;
  double hotend_c = 0;
  double bed_c = 0;
  double elapsed_s = 0;
  double remaining_s = -1;
  /// The last problem (offline reason, failed job).
  std::string message;
};

struct WorkcellReport {
  std::vector<JournalJob> jobs;  ///< every job of the journal, in queue order
  std::size_t done = 0, failed = 0, cancelled = 0, queued = 0;
  /// Jobs left streaming by a controller that died (state Printing while nobody runs the cell),
  /// and jobs a stopped controller (Ctrl-C, SIGTERM, SIGHUP) left Interrupted, resumable.
  std::size_t interrupted = 0;
  /// Jobs streaming under the controller that holds the journal now (read_workcell_status).
  std::size_t running = 0;
  /// The process id of the controller holding the journal; 0 when none runs.
  int controller_pid = 0;
  /// Problems the journal may not show because it could not be written (a job it could not
  /// start, an end it could not record); WorkcellRunner::run only. Non-empty: the run failed.
  std::vector<std::string> errors;
  /// The protocol counts of each job streamed by this run (its last stream): resends the printer
  /// asked for, lost oks recovered, ... (WorkcellRunner::run only; they are logged, not warned).
  std::map<std::string, JobStats> job_stats;
  /// The latest journal events, oldest first (read_workcell_status only).
  std::vector<JournalEvent> events;
  double elapsed_s = 0;
  JournalStats journal;
};

class WorkcellRunner {
 public:
  WorkcellRunner(const Workcell& cell, WorkcellRunParams params);
  ~WorkcellRunner();
  /// Opens the journal, recovers interrupted jobs, queues the rest and prints until the queue is
  /// empty or nothing left fits a working printer. `cancel.cancelled()` (polled) cancels every
  /// running job cleanly. Errors: Io (journal), Config (a journalled job's file changed),
  /// InvalidArgument (params), Device (the journal is held by another controller).
  core::Result<WorkcellReport> run(core::Progress& cancel);
  /// Thread-safe snapshot for live status lines.
  std::vector<PrinterSnapshot> snapshot() const;

  struct Impl;

 private:
  std::unique_ptr<Impl> impl_;
};

/// Journal contents for `workcell status`, with the last `events` events (opens read-only; works
/// while a controller runs). Errors: FileNotFound (no journal yet), Io.
core::Result<WorkcellReport> read_workcell_status(const std::filesystem::path& journal_path,
                                                  std::size_t events = 20);

/// What request_workcell_cancel did.
struct CancelTicket {
  std::string job;                  ///< the job the request is for
  bool controller_running = false;  ///< a controller holds the journal and will act on it
  bool cancelled = false;           ///< already cancelled (a queued job, no controller running)
};
/// Asks for a job to be cancelled — by name (`job`), or whichever job is printing on `printer` —
/// through the journal at `journal_path` (see CANCEL above). With no controller running, a queued
/// job is cancelled at once. Errors: FileNotFound (no journal), InvalidArgument (no such job,
/// nothing printing on that printer, the job already ended, or neither or both of job and printer
/// given), Io.
core::Result<CancelTicket> request_workcell_cancel(const std::filesystem::path& journal_path,
                                                   const std::string& job, const std::string& printer,
                                                   const std::string& reason = "cancelled by the user");

/// The outcome of a recovery probe (exposed for tests and `workcell status --probe`).
struct ProbeResult {
  /// The printer's last accepted line number, when it answered with a resend request.
  std::optional<std::int64_t> last_line;
  /// It printed a `start` banner: it rebooted and lost its state.
  bool reset = false;
  /// What it said, for the journal.
  std::string transcript;
};
/// Asks a printer for its last accepted line number without disturbing it (see the policy
/// above). `probe_line` must exceed any number sent before. Errors: FileNotFound, Device.
core::Result<ProbeResult> probe_last_line(const std::string& port, int baud, bool dtr,
                                          std::int64_t probe_line, double timeout_s);

}  // namespace moldcell::devices
