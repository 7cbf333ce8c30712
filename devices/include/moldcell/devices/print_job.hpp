#pragma once
// A print job as the host streams it: the command list of a G-code file, what the caller is told
// while it runs, and what it returns. The command list defines what a "command index" is, for
// the session, the workcell journal and the tests alike.
//
// "Acknowledged" (exact semantics, used for journalling and resume):
//   a command is acknowledged once the firmware has confirmed that it accepted the line into its
//   command queue: a plain `ok` attributed to it (the oldest line in flight), an ADVANCED_OK
//   `ok N<n> ...` with n >= its line number, or a `Resend: r` with r > its line number (the firmware
//   says it holds everything before r). Marlin's ok means "queued", not "executed": up to BUFSIZE
//   commands plus the planner's moves (16 by default) may not have run when the link dies.
//   The firmware accepts numbered lines only in order, so the acknowledged commands of one
//   stream() are always the contiguous range [first_line, next_index) and the observer sees each
//   of them exactly once, in increasing order.

#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include <moldcell/core/error.hpp>

namespace moldcell::devices {

/// The commands of a G-code program, in order.
struct GcodeCommands {
  /// One entry per command: comments (`;...`) stripped, surrounding blanks trimmed, blank lines
  /// skipped, a leading `N<n>` and trailing `*<checksum>` (a pre-numbered file) removed.
  std::vector<std::string> commands;
  /// 1-based line of the source file each command came from (same size as `commands`).
  std::vector<std::uint32_t> source_lines;
};

/// Splits G-code text into commands (see GcodeCommands). Never fails.
GcodeCommands parse_gcode_commands(std::string_view text);
/// Reads a G-code file into commands. Errors: FileNotFound, Io, Parse (a command with bytes
/// outside printable ASCII, which has no checksum a firmware would agree on).
core::Result<GcodeCommands> load_gcode_commands(const std::filesystem::path& path);

struct JobParams {
  /// The commands to stream (from load_gcode_commands or parse_gcode_commands).
  GcodeCommands program;
  /// Resume point: the 0-based index of the first command to send (0 = from the start).
  /// Range 0..program.commands.size(); default 0.
  std::size_t first_line = 0;
  /// Send `M73 P<percent>` to the printer each time the progress crosses a whole percent, unless
  /// the program carries its own M73 lines, and only to a firmware that takes M73 (M115 says
  /// `Cap:PROGRESS:1`, or the profile's m73_progress). Default true.
  bool send_m73 = true;
  /// Commands sent before command `first_line` (a resumed print: preflight.hpp resume_preamble).
  /// Default empty.
  std::vector<std::string> preamble;
  /// Name shown in logs and errors (usually the file name). Default empty.
  std::string name;
};

enum class SessionState {
  Disconnected,  ///< no link
  Connecting,    ///< port open, handshake running
  Operational,   ///< connected and idle
  Printing,      ///< streaming a job
  Pausing,       ///< pause requested: draining in-flight lines, then parking
  Paused,        ///< parked, heaters as configured
  Resuming,      ///< returning to the pause position
  Cancelling,    ///< stopping: in-flight lines drained, heaters off, parked
  Error,         ///< fatal printer error or lost link: needs reconnect (and maybe a printer reset)
};
std::string_view to_string(SessionState state);

/// Temperatures as last reported by the printer (autoreport, M105 or heating progress), °C.
struct PrinterStatus {
  double hotend_c = 0;
  double hotend_target_c = 0;
  double bed_c = 0;
  double bed_target_c = 0;
  /// Session clock time of the report, s since the session opened.
  double time_s = 0;
};

struct JobProgress {
  /// Acknowledged commands of the program / all commands, 0..1 (a resumed job starts above 0).
  double fraction = 0;
  /// Wall time streaming this job, pauses excluded, s.
  double elapsed_s = 0;
  /// Estimated time left, s: the program's `M73 R` when it has them, else linear extrapolation
  /// of this stream's rate; negative when no estimate exists yet.
  double remaining_s = -1;
  std::size_t acknowledged = 0;  ///< commands acknowledged in this stream
  std::size_t next_index = 0;    ///< index of the first command not yet acknowledged
  std::size_t total = 0;         ///< commands in the program
};

/// The firmware refused to extrude (`cold extrusion prevented`) and the session paused the job.
struct ColdExtrusion {
  /// The first command refused (index into program.commands) and its 1-based file line: the
  /// true resume point, since the moves from it on ran without extruding.
  std::size_t index = 0;
  std::uint32_t source_line = 0;
  double hotend_c = 0;       ///< the hot end's temperature when it was refused, °C
  double job_target_c = 0;   ///< the job's last hot-end target (M104/M109) before it, °C; 0: none
  double min_extrude_c = 0;  ///< the profile's minimum extrusion temperature, °C
};

/// Receives events from stream(), on the thread that called stream(). Keep callbacks short: they
/// run inside the I/O loop. Defaults do nothing.
class JobObserver {
 public:
  virtual ~JobObserver() = default;
  /// Command `index` (into program.commands) was acknowledged (see the top of this file) as wire
  /// line number `line_number`. Called exactly once per acknowledged command, in increasing order.
  virtual void on_acknowledged(std::size_t index, std::uint64_t line_number) {
    (void)index, (void)line_number;
  }
  /// At most a few times a second, and once at the end.
  virtual void on_progress(const JobProgress& progress) { (void)progress; }
  /// New temperatures arrived.
  virtual void on_status(const PrinterStatus& status) { (void)status; }
  /// The session changed state.
  virtual void on_state(SessionState state) { (void)state; }
  /// A line the printer sent that the host only logs (echo:, //action:, Unknown command, ...).
  virtual void on_message(std::string_view line) { (void)line; }
  /// The firmware warned about the job and the session acted (`cold extrusion prevented`: the job
  /// is paused; a meaning-changing command it does not know: the job stops). `text` says why.
  virtual void on_warning(std::string_view text) { (void)text; }
  /// The job is pausing because the firmware refused to extrude (after on_warning says why).
  /// PrinterSession::resume() then reheats to the job's target (M109), returns to where the
  /// refused command started and sends the job again from it; cancel() stops the job with
  /// JobResult::executed_index at that command.
  virtual void on_cold_extrusion(const ColdExtrusion& cold) { (void)cold; }
  /// The session numbered a line of its own between job commands (a temperature poll, the M105
  /// of an ok timeout, M73, a pause or cancel script line) as wire line `line_number`. Called
  /// just before its bytes are written, so a record kept here (the workcell journal, which maps
  /// the printer's line counter to command indices) is never behind the wire.
  virtual void on_host_line(std::uint64_t line_number) { (void)line_number; }
};

enum class JobState {
  Completed,  ///< every command acknowledged
  Cancelled,  ///< cancel() was called; the printer was parked and its heaters turned off
  Failed,     ///< device error, fatal printer error, timeout or reset; `error` says which
};
std::string_view to_string(JobState state);

struct JobStats {
  std::uint64_t lines_sent = 0;         ///< numbered lines written, retransmissions included
  std::uint64_t bytes_sent = 0;         ///< bytes written
  std::uint64_t resends_requested = 0;  ///< Resend/rs requests acted on
  std::uint64_t resends_ignored = 0;    ///< duplicate or stale Resend requests collapsed
  std::uint64_t lines_retransmitted = 0;
  std::uint64_t timeouts = 0;           ///< communication or ok timeouts handled
  std::uint64_t busy_lines = 0;         ///< `busy:` keepalives seen
  std::uint64_t errors_reported = 0;    ///< `Error:`/`!!` lines seen
  std::size_t max_lines_in_flight = 0;  ///< the largest number of unacknowledged lines on the wire
  std::size_t max_bytes_in_flight = 0;  ///< the largest number of unacknowledged bytes on the wire
  std::uint64_t foreign_oks = 0;        ///< oks of lines not ours (RX-flush fragments), not counted
  bool send_ahead = false;              ///< send-ahead (ADVANCED_OK or character counting) at the end
  bool char_counting = false;           ///< that send-ahead counted characters (no ADVANCED_OK)
};

/// A job command the firmware answered with `Unknown command`.
struct UnknownCommand {
  std::size_t index = 0;          ///< command index in the program
  std::uint32_t source_line = 0;  ///< 1-based line of the G-code file
  std::string command;            ///< the command as sent
};

struct JobResult {
  JobState state = JobState::Failed;
  /// The acknowledged commands: exactly the range [first_index, next_index). next_index is the
  /// `first_line` to resume from.
  std::size_t first_index = 0;
  std::size_t next_index = 0;
  std::size_t acknowledged() const { return next_index - first_index; }
  /// Commands [first_index, executed_index) are known to have run: next_index minus what the
  /// firmware may still have held unexecuted when the job stopped (its command queue, BUFSIZE,
  /// plus its planner's blocks, from the profile). The index to resume from after a failure. Equal
  /// to next_index for a completed or cancelled job (the firmware ran what it had), except for a
  /// job stopped while paused for a cold extrusion: its first refused command (the moves from it
  /// on ran without extruding).
  std::size_t executed_index = 0;
  /// Job commands the firmware did not know (each `Unknown command` reply), in order; the total
  /// is unknown_command_count (the list keeps the first 100).
  std::vector<UnknownCommand> unknown_commands;
  std::size_t unknown_command_count = 0;
  /// `cold extrusion prevented` warnings the firmware sent.
  std::size_t cold_extrusion_warnings = 0;
  /// The job was stopped while paused for a cold extrusion (executed_index is its first refused
  /// command).
  bool stopped_cold = false;
  /// Why the job failed or was cancelled (Device, Timeout, Cancelled, ...); empty when Completed.
  std::optional<core::Error> error;
  /// Streaming time, pauses excluded, s.
  double elapsed_s = 0;
  /// The link itself failed (a read or write error, a hang-up: USB unplugged, the device
  /// re-enumerated), not the printer: it may still hold its state, so reconnecting and asking it
  /// where it is (workcell.hpp, probe_last_line) can resume the job exactly.
  bool link_lost = false;
  JobStats stats;
};

}  // namespace moldcell::devices
