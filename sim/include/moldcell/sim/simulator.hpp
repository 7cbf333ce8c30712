#pragma once
// A simulated Marlin printer (2.1 by default, or 1.1) on a pseudo-terminal (DESIGN.md "devices and sim",
// shared/reference/host-protocol.md §4.2). The host opens the pty slave with the same serial code
// it uses for a real printer. Three layers are modelled separately so that faults can be injected
// at each one:
//
//  * link: bytes are paced at the baud rate (10 bits per byte, 8N1, on wall time) in both
//    directions; a bounded RX buffer of `rx_buffer_bytes` drops what overflows it (UART bridge);
//  * protocol (Marlin 2.1): line number checked before the checksum, `*` required with `N`,
//    M110 takes its own N argument, a line numbered last_N or last_N-1 is dropped silently (no
//    ok), an error drains the RX buffer and answers `Error:...Last Line: n` + `Resend: n+1` + ok,
//    `ok` (or `ok N<n> P<p> B<b>` with ADVANCED_OK) when a command leaves the command queue;
//  * machine: a BUFSIZE command ring, a planner of `planner_buffer_moves` blocks with Marlin's
//    classic-jerk junctions and trapezoidal acceleration (see motion.hpp), first-order thermal
//    models, homing, software endstops (bed limits), cold-extrusion prevention, M112 kill.
//
// The layers are separate classes (sim/src): link.hpp (pty, symlink, paced wire, wire faults),
// protocol.hpp (Marlin's serial reader: RX buffer, checks, resends, ok format), machine.hpp (the
// firmware loop: command ring, planner, heaters); simulator.cpp wires them together and runs them
// on runner.hpp's shared event loop.
//
// Simulated time runs `time_scale` times faster than wall time (motion, heating, dwell, stalls,
// keepalives); byte pacing is the wire and stays on wall time, and so is the CPU time a board
// spends per command (Dialect::command_cpu_s). Backpressure: the firmware loop waits while its
// output cannot be written (more than Dialect::tx_buffer_bytes on the wire, or a host that does
// not read the pty), so at a fast time scale temperature reports and replies never queue up
// beyond the wire; the stepper and the heaters run on meanwhile.
//
// Dialects: Dialect's defaults are Marlin 2.1 (the acceptance firmware); dialect_preset /
// apply_firmware("marlin-1.1") give stock Marlin 1.1.9 on an 8-bit board, whose RX flush on a line
// error lets the tail of a line still on the wire run unchecked (PrintRecord::fragments).
//
// Execution model. A move's ok comes when it enters the planner (capacity planner_buffer_moves-1
// blocks, the executing one included, as Marlin's ring); the command ring holds
// command_buffer_lines commands, the executing one included, and the firmware reads its RX buffer
// only while the ring has room. The head block starts when the machine is idle and either
// planner_buffer_moves-2 blocks are known after it (the planner of a well-fed printer), or the
// command at the head of the ring blocks (G4, G28, M400, M109, ...: the planner is flushed), or
// 20 ms of wall time passed without that (a starved planner: Marlin's first-move delay). With a
// host that keeps up, the simulated motion time is therefore a function of the program alone.
//
// Every printer of a process runs on one shared event-loop thread (ppoll on all ptys, waking at
// the earliest line end or timer of any of them, rounded up by 0.1 ms so that close deadlines
// share a wake-up); byte due times are computed exactly, so pacing is unaffected by wake-up lag.
//
// Deviations from Marlin 2.1, on purpose: a numbered M110 takes effect when validated only
// (Marlin applies it again when it executes, which breaks a host streaming past an un-acked
// M110); the ADVANCED_OK reply after a Resend carries N<last_N> (Marlin prints the N of whatever
// command is at the ring's head). Not simulated: SD card (Cap:SDCARD:0, M20..M30 are unknown
// commands), M600, EEPROM (M500..M504), mesh levelling (G29), multiple extruders.

#include <cstdint>
#include <filesystem>
#include <functional>
#include <map>
#include <memory>
#include <string>
#include <string_view>
#include <vector>

#include <moldcell/core/config.hpp>
#include <moldcell/core/error.hpp>
#include <moldcell/core/math.hpp>
#include <moldcell/core/profiles.hpp>

namespace moldcell::sim {

/// Every fault the simulator can inject (shared/reference/host-protocol.md §5 names the cases).
enum class FaultKind {
  /// "corrupt": flip one bit of a received byte (F1, F35). Rate per byte; at most one byte per
  /// line and never a line end, so Marlin's XOR checksum always detects it.
  Corrupt,
  /// "rx_overflow": drop a run of up to 16 received bytes of a line (possibly its newline), as an
  /// overflowing RX buffer does (F20). Rate per byte. A real overflow of the bounded RX buffer
  /// (a host sending beyond it) drops bytes as well, fault or not.
  RxOverflow,
  DropLine,       ///< "drop_line": a whole received line is lost on the wire (F2, F3).
  LostOk,         ///< "lost_ok": the ok of a command is never sent (F11, F12, F13).
  Resend,         ///< "resend": a spurious checksum error + Resend for a line that arrived intact.
  ResendOld,      ///< "resend_old": ask for a line `value` (default 200) lines back (F8).
  ResendCurrent,  ///< "resend_current": `Resend:` for the next, never-sent line number (F9).
  Rerequest,      ///< "rerequest": from then on, answer every line with a resend of the same line (F10).
  /// "stall": after the line, the link carries no bytes either way for `value` s (default 5);
  /// the machine keeps running (F15, F16).
  Stall,
  /// "awol": after the line, the link goes silent for good and input is swallowed, until a
  /// reset (F14).
  Awol,
  /// "disconnect": the pty disappears (the host reads EOF/EIO) and a new one, with a new name,
  /// appears after `value` s (default 2) (F24). A USB-powered board (Dialect::usb_powered) lost
  /// power: it boots again when the new pty is opened (or at once if it does not reset on open);
  /// a self-powered one kept running.
  Disconnect,
  Reset,           ///< "reset": external reset: state lost, `start` banner again (F21).
  ThermalRunaway,  ///< "thermal_runaway": the hot end stops heating; Marlin's runaway kill follows (F27).
  Stop,            ///< "stop": Marlin's Stopped state until M999 (F28).
  Glue,            ///< "glue": the ok is glued to the preceding output line without a newline (F26).
  Noise,           ///< "noise": NULs, a stray CR and a Latin-1 byte are sent before an output line (F26).
  Garbage,         ///< "garbage": `value` (default 16) random bytes as from a wrong baud rate (F23).
  BadCounters,     ///< "bad_counters": an ADVANCED_OK reply carries wrong P/B values (F19).
  Wait,            ///< "wait": a `wait` line (Marlin NO_TIMEOUTS) is sent (F17).
};

/// The spec name of a fault kind ("corrupt", "rx_overflow", ...).
std::string_view to_string(FaultKind kind);

/// One item of a fault spec: either a rate or a single trigger at a received line number.
struct FaultItem {
  FaultKind kind = FaultKind::Corrupt;
  /// Probability per received line (per received byte for corrupt and rx_overflow), 0..1;
  /// 0 when the item is a one-shot `@N` trigger.
  double rate = 0;
  /// Received line number (the host's N) that triggers a one-shot item; -1 for rate items.
  std::int64_t at_line = -1;
  /// The optional `:value` (seconds for stall/disconnect, lines for resend_old, bytes for
  /// garbage); negative when not given (the kind's default applies).
  double value = -1;
};

/// A fault plan. Spec syntax: comma-separated items, each `name=rate` (probability per received
/// line, or per received byte for `corrupt` and `rx_overflow`) or `name@N` (once, when the line
/// numbered N is first received), either with an optional `:value`:
///   corrupt=0.001,lost_ok=0.0005,resend=0.0002,stall@5000:3,disconnect@20000,thermal_runaway@1000
/// Names are those of FaultKind. Whitespace around items is ignored; an empty spec has no faults.
/// Random decisions come from one RNG seeded with SimParams::seed, so a run is reproducible for a
/// given host behaviour.
struct FaultSpec {
  std::vector<FaultItem> items;
  bool empty() const { return items.empty(); }
};

/// Parses a fault spec. Errors: Config naming every unknown fault name and every malformed item.
core::Result<FaultSpec> parse_faults(std::string_view spec);
/// The spec text of a plan (parse_faults(format_faults(s)) == s).
std::string format_faults(const FaultSpec& spec);

/// Firmware dialect knobs (host-protocol.md §4.2 protocol layer). Defaults are Marlin 2.1 (the
/// acceptance firmware); dialect_preset("marlin-1.1") gives stock Marlin 1.1.9 on an 8-bit board.
struct Dialect {
  /// The firmware imitated: "marlin-2.1" or "marlin-1.1". Names the firmware in the banner and in
  /// M115's FIRMWARE_NAME; the behaviour is set by the other knobs (see dialect_preset). Default
  /// "marlin-2.1".
  std::string firmware = "marlin-2.1";
  /// A line with a `*` checksum but no `N` is refused with `Error:No Line Number with checksum`
  /// (Marlin 2). false (Marlin 1.1): it is executed, its text up to the `*`: this is how the tail
  /// of a line cut by an RX flush runs unchecked. Default true.
  bool checksum_requires_line_number = true;
  /// M73 (set progress) is accepted; false: `Unknown command` (Marlin 1.1 without
  /// LCD_SET_PROGRESS_MANUALLY). Default true.
  bool m73 = true;
  /// M115 lists `Cap:PROGRESS:0` (Marlin 2 always prints it); false: no PROGRESS line at all.
  /// Default true.
  bool cap_progress = true;
  /// G21 (millimetres) is accepted as a no-op; false: G21 is an unknown command too. G20 (inches)
  /// is an unknown command in both (stock Marlin has no INCH_MODE_SUPPORT). Default true.
  bool g21 = true;
  /// Marlin's TX buffer, bytes: the firmware loop (command processing, replies, autoreports)
  /// blocks while more than this much of its output has not crossed the wire, and while the host
  /// does not take bytes from the pty. 0: every write blocks until sent (AVR TX_BUFFER_SIZE 0);
  /// range 0..65536; default 256.
  int tx_buffer_bytes = 256;
  /// Wall seconds the board's CPU spends on each command before it acts on it (parsing, queue
  /// bookkeeping); only with SimParams::pace_baud (it is a property of the real-time link, like
  /// the baud rate). Range 0..1; default 0 (a 32-bit board keeps up with the wire).
  double command_cpu_s = 0;
  /// Wall seconds a G0-G3 command costs instead of command_cpu_s (the planner's junction and
  /// trapezoid maths on an AVR); only with pace_baud; range 0..1; default 0.
  double move_cpu_s = 0;
  /// Send `ok` after `Resend:` (Marlin 2 does; some builds and Prusa #331 do not: F4). Default true.
  bool ok_after_resend = true;
  /// Resend syntax: "marlin" (`Resend: n`) or "teacup" (`rs n`). Default "marlin".
  std::string resend_format = "marlin";
  /// How many `Resend:` lines one error produces (Repetier sends 2-3: F6); range 1..5; default 1.
  int resend_repeat = 1;
  /// Marlin's duplicate window: lines numbered last_N or last_N-1 are dropped silently, without
  /// ok (F18). Default true.
  bool duplicate_window = true;
  /// Emergency parser: M112/M108/M410 act on arrival, before the queue (F30). Default true.
  bool emergency_parser = true;
  /// Host keepalive interval (M113), simulated s; `echo:busy: processing` while a command blocks
  /// longer than this; 0 disables it; range 0..60; default 2.
  double busy_interval_s = 2;
  /// Marlin NO_TIMEOUTS: `wait` when the queue is empty and nothing arrived for this long,
  /// simulated s; 0 disables it; range 0..60; default 0 (off, as in stock Marlin).
  double wait_interval_s = 0;
  /// Reset on open (DTR): when the host opens the port the board reboots, discards input for
  /// `boot_delay_s` and prints the `start` banner (F22). Default true (AVR/CH340 boards).
  bool reset_on_open = true;
  /// Bootloader window after a reset during which input is discarded, simulated s; range 0..10;
  /// default 0.
  double boot_delay_s = 0;
  /// Offer temperature autoreports (Cap:AUTOREPORT_TEMP, M155). false: an older build that
  /// answers M155 as an unknown command, so a host polls with M105. Default true.
  bool autoreport_temp = true;
  /// The board is powered over USB: a disconnect fault cuts its power, so its queue, position
  /// and heaters are lost and it boots again when it reappears. false: a board with its own
  /// supply, which keeps executing what it holds while the link is away and keeps its line
  /// counter (output meanwhile is lost). Default true.
  bool usb_powered = true;
};
void describe(Dialect& d, core::FieldVisitor& v);

/// The names dialect_preset accepts: "marlin-2.1", "marlin-1.1".
std::vector<std::string> dialect_names();
/// The knobs of a named firmware. "marlin-2.1": Dialect{}. "marlin-1.1" (stock 1.1.9 on an
/// ATmega2560): no "No Line Number with checksum" check (flushed-line fragments execute), no
/// duplicate window, no emergency parser, M73 and G20/G21 unknown, no Cap:PROGRESS, a blocking TX
/// (tx_buffer_bytes 0) and 1 ms per command / 6.6 ms per move of CPU time (measured: 0.1-0.2 mm
/// moves at ~118 lines/s one at a time and ~150 lines/s with send-ahead at 250000 baud).
/// Errors: Config for an unknown name.
core::Result<Dialect> dialect_preset(std::string_view name);

struct SimParams {
  /// The printer modelled: bed, speeds, accelerations, jerks, thermal constants, baud, buffers.
  core::PrinterProfile printer;
  /// Simulated seconds per wall second (motion, heating, dwell, stalls); range 0.01..1e6; default 1.
  double time_scale = 1;
  /// Pace bytes at printer.baud (wall time) in both directions; false for fast logic tests.
  bool pace_baud = true;
  /// With pace_baud: the wire and the board's CPU time (Dialect::command_cpu_s, move_cpu_s) run
  /// this many times faster than the wall, so a paced test of thousands of lines keeps the exact
  /// byte-against-CPU timeline (RX flushes, fragments) and still takes seconds. 1: real time (the
  /// printer as a host sees it over a real link). Range 1..1000; default 1.
  double link_time_scale = 1;
  /// Faults to inject (empty: a perfect printer).
  FaultSpec faults;
  /// Offer and send ADVANCED_OK replies (`ok N<n> P<planner free> B<queue free>`). Default true.
  bool advanced_ok = true;
  /// Firmware dialect.
  Dialect dialect;
  /// Seed of the fault RNG.
  std::uint64_t seed = 1;
  /// Ambient temperature, °C; the heaters start and cool towards it; default 22.
  double ambient_c = 22;
  /// If set: a symlink kept pointing at the current pty slave and re-pointed after a disconnect
  /// (like /dev/serial/by-id/...); removed while disconnected and on stop().
  std::filesystem::path link_path;
  /// If set: the print record is written there on stop() as JSON lines (see write_record).
  std::filesystem::path record_path;
  /// Called from the simulator thread with the new slave path when a pty appears (at start and
  /// after a disconnect fault). Must not call back into the simulator.
  std::function<void(const std::string& port_path)> on_port;
};
/// Config reader description of the scalar fields (printer, faults and callbacks are set apart).
void describe(SimParams& p, core::FieldVisitor& v);

/// Makes `params` the named firmware: dialect = dialect_preset(name), and for "marlin-1.1" also
/// what the board implies outside the dialect: no ADVANCED_OK, a 128-byte RX buffer, BUFSIZE 4,
/// 250000 baud. "marlin-2.1" sets the dialect only. Errors: Config for an unknown name.
core::Result<void> apply_firmware(SimParams& params, std::string_view name);
/// Applies a SimParams JSON object (the fields of describe) over `params`; when it names
/// `"dialect": {"firmware": ...}`, that firmware is applied first (apply_firmware), so the other
/// keys override the preset. Errors: Config (unknown keys, bad values, unknown firmware).
core::Result<void> read_sim_config(const nlohmann::json& j, SimParams& params, const std::string& context);

/// One extruding block as executed: XYZ motion with positive filament advance.
struct ExtrusionMove {
  core::Vec3 start;          ///< mm, machine coordinates
  core::Vec3 end;            ///< mm
  double filament_mm = 0;    ///< filament advanced (after M221 flow), mm
  double feedrate_mm_s = 0;  ///< nominal speed of the block after limits, mm/s
  double layer_z_mm = 0;     ///< z of the end point, mm
};

/// Totals of a run.
struct SimSummary {
  std::uint64_t lines_received = 0;           ///< complete lines taken from the RX buffer (valid or not)
  std::uint64_t commands_executed = 0;        ///< == PrintRecord::commands.size()
  std::uint64_t line_number_errors = 0;       ///< `Line Number is not Last Line Number+1`
  std::uint64_t checksum_errors = 0;          ///< `checksum mismatch` (injected ones included)
  std::uint64_t missing_checksum_errors = 0;  ///< `No Checksum with line number`
  std::uint64_t duplicates_dropped = 0;       ///< lines numbered last_N or last_N-1, dropped silently
  std::uint64_t resends_sent = 0;             ///< `Resend:` lines written
  std::uint64_t oks_sent = 0;
  std::uint64_t rx_bytes_dropped = 0;  ///< by RX-buffer overflow (real or injected)
  std::uint64_t unknown_commands = 0;
  std::uint64_t cold_extrusions_prevented = 0;
  std::uint64_t clamped_moves = 0;  ///< moves clipped to the bed by software endstops
  /// RX flushes (line errors) that cut a line in the middle: the rest of it arrives as a fragment.
  std::uint64_t rx_flushes = 0;
  /// Fragments (the tail of a line cut by an RX flush) taken for execution, unchecked, that
  /// start with a command word and ran; each is in PrintRecord::fragments and in commands.
  std::uint64_t fragments_executed = 0;
  /// Fragments without a command word (`66 Y87.813 E0.03329`), answered `Unknown command`: they
  /// ran nothing, and are in PrintRecord::fragments only, not in commands.
  std::uint64_t fragments_refused = 0;
  /// Other unnumbered lines without a command word (PrintRecord::unreadable), answered `Unknown
  /// command`.
  std::uint64_t unreadable_lines = 0;
  std::map<std::string, std::uint64_t> faults_injected;  ///< by FaultKind name
  double print_time_s = 0;   ///< motion + dwell + homing + heating/user waits, simulated s
  double motion_time_s = 0;  ///< sum of the executed planner blocks' trapezoid durations, s
  double dwell_time_s = 0;   ///< G4
  double homing_time_s = 0;  ///< G28
  double wait_time_s = 0;    ///< M109/M190/M0/M600 waits
  double elapsed_s = 0;      ///< simulated clock from the first command to the last one finished
  double filament_mm = 0;    ///< net filament advanced by executed moves, mm
  int layer_count = 0;       ///< distinct z heights (0.001 mm) at which filament was extruded
  core::BBox extents;        ///< bbox of the extruding moves, mm
  bool killed = false;       ///< M112 or a thermal-runaway kill happened
  int disconnects = 0;
  int resets = 0;  ///< reboots (start banner) after the first
};

struct PrintRecord {
  /// Every command accepted for execution (taken into the command ring; a kill or reset later
  /// discards what had not run yet), in order, exactly as
  /// the host sent it minus the `N<n> ` prefix and `*checksum`, comments stripped and whitespace
  /// trimmed; M110 and host-injected commands (M105 polls) included. Each accepted line appears
  /// exactly once, whatever resends, duplicates and faults happened. An unnumbered line without
  /// a command word ran nothing and is not here (it is in fragments or unreadable).
  std::vector<std::string> commands;
  /// Every fragment taken (the tail of a line cut by an RX flush, arriving without its `N<n>` and
  /// taken unchecked), in order: one with a command word (`G1 X20 Y30`, which moves) ran and is in
  /// commands too (SimSummary::fragments_executed); one without (`66 Y87.813 E0.03329`) was
  /// answered `Unknown command` and ran nothing (SimSummary::fragments_refused). A correct host
  /// against marlin-1.1 sends so that none ran; against marlin-2.1 this stays empty.
  std::vector<std::string> fragments;
  /// Other unnumbered lines without a command word, answered `Unknown command` (a line whose
  /// `N` was damaged on the wire: `n462 G1 ...`; the line itself is re-sent), in order.
  std::vector<std::string> unreadable;
  /// Every extruding move (positive filament, nonzero XYZ length), in execution order.
  std::vector<ExtrusionMove> moves;
  SimSummary summary;
};

/// Writes a record as JSON lines: one `{"cmd": "..."}` per command, one `{"fragment": "..."}`
/// per fragment, one `{"unreadable": "..."}` per unreadable line, one
/// `{"move": [x0,y0,z0,x1,y1,z1], "e": mm, "f": mm/s, "z": mm}` per extruding move, then one
/// `{"summary": {...}}` line. Errors: Io.
core::Result<void> write_record(const PrintRecord& record, const std::filesystem::path& path);

/// What the simulator is doing right now.
struct SimStatus {
  std::string port_path;        ///< current slave path; empty while disconnected
  bool host_connected = false;  ///< a host holds the slave open
  bool killed = false;          ///< halted (M112, thermal runaway); needs a reset (reopen)
  bool stopped = false;         ///< Marlin Stopped state (M999 clears it)
  std::int64_t last_line = 0;   ///< last accepted line number (last_N)
  int queue_length = 0;         ///< commands in the ring
  int planner_length = 0;       ///< blocks in the planner
  double hotend_c = 0, hotend_target_c = 0;
  double bed_c = 0, bed_target_c = 0;
  core::Vec3 position;    ///< mm
  double sim_time_s = 0;  ///< simulated clock since start
  /// Output written by the firmware that the host has not read yet (on the wire or held while
  /// the pty is full), bytes. Bounded by backpressure: Dialect::tx_buffer_bytes plus what one
  /// pass of the firmware loop writes.
  std::size_t tx_backlog_bytes = 0;
};

class SimulatedPrinter {
 public:
  /// Opens a pty, starts the background thread and returns once the slave path exists.
  /// Errors: Config (bad params), Io (no pty, cannot create the link symlink).
  static core::Result<std::unique_ptr<SimulatedPrinter>> start(const SimParams& params);
  ~SimulatedPrinter();
  SimulatedPrinter(const SimulatedPrinter&) = delete;
  SimulatedPrinter& operator=(const SimulatedPrinter&) = delete;

  /// Current pty slave path (empty while a disconnect fault has the device away).
  std::string port_path() const;
  /// Stops the thread, closes the pty, removes the link and writes record_path if set. Idempotent.
  void stop();
  /// A snapshot of the record so far (thread-safe).
  PrintRecord record() const;
  SimStatus status() const;

  class Impl;

 private:
  explicit SimulatedPrinter(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

}  // namespace moldcell::sim
