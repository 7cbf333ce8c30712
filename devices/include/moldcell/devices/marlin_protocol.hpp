#pragma once
// The Marlin host protocol without any I/O: framing, response parsing and the ok/resend state
// machine (window, history, resends, timeouts), driven by explicit time. PrinterSession feeds it
// from a Transport; tests feed it scripted transcripts. Reference: shared/reference/
// host-protocol.md §3.

#include <cstddef>
#include <cstdint>
#include <deque>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include <moldcell/core/config.hpp>
#include <moldcell/core/error.hpp>
#include <moldcell/devices/print_job.hpp>

namespace moldcell::devices {

/// XOR of every byte of `text` (the part of a line before `*`).
int checksum(std::string_view text);
/// The exact wire bytes of a numbered command: `N<n> <command>*<cs>\n`.
std::string frame_line(std::uint64_t line_number, std::string_view command);

/// Removes `\r`, NULs and surrounding blanks and maps non-ASCII bytes (Latin-1) to '?'.
/// `had_nul` (optional) is set when NULs were present (a sign of line corruption).
std::string clean_line(std::string_view raw, bool* had_nul = nullptr);
/// Splits glued responses into separate lines (`ok` without its newline before the next line,
/// `File deleted:x.gcook`).
std::vector<std::string> split_glued(std::string_view line);

enum class ResponseKind {
  Ok,            ///< `ok`, `ok 12`, `ok N12 P15 B3`, `ok T:...`
  Resend,        ///< `Resend: n`, `Resend:n`, `Resend: N:n`, `rs n`, `rs Nn ...`
  Error,         ///< `Error:...`, `!! ...`, `fatal:...`
  Busy,          ///< `echo:busy: processing`, `busy:...`
  Wait,          ///< `wait` (Marlin NO_TIMEOUTS)
  Start,         ///< `start` (the firmware booted)
  Temperature,   ///< an autoreport / heating line `T:... B:...` without ok
  FirmwareInfo,  ///< `FIRMWARE_NAME:...` (M115)
  Capability,    ///< `Cap:NAME:0|1`
  Action,        ///< `//action:<name> ...`
  Other,         ///< echo:, Unknown command, SD messages, debug text
};

enum class ErrorClass {
  None,
  CommResend,      ///< line number / checksum error: a Resend follows
  CommNoResend,    ///< `No Line Number with checksum`: no resend comes; simulate an ok
  Sd,              ///< SD card error: ignored by the stream
  UnknownCommand,  ///< logged, not fatal
  Fatal,           ///< kill(), thermal runaway, MINTEMP/MAXTEMP, heating failed, fatal:
  Stopped,         ///< `Printer stopped due to errors ... M999`
  Unknown,         ///< any other error: the job fails (OctoPrint's default is to disconnect)
};

struct Temperatures {
  std::optional<double> hotend_c, hotend_target_c, bed_c, bed_target_c;
};

struct Response {
  ResponseKind kind = ResponseKind::Other;
  std::string text;                      ///< the cleaned line
  std::optional<std::uint64_t> ok_line;  ///< N of `ok N..` / `ok 12`
  std::optional<int> planner_free;       ///< P of ADVANCED_OK
  std::optional<int> buffer_free;        ///< B of ADVANCED_OK
  std::uint64_t resend_line = 0;         ///< for Resend
  ErrorClass error_class = ErrorClass::None;
  Temperatures temperatures;  ///< from `T:`/`B:` fields (ok or autoreport)
  std::string name;           ///< Capability name, Action name
  bool flag = false;          ///< Capability value
};

/// Parses one cleaned response line.
Response parse_response(std::string_view line);
/// Classifies the text of an error line (without the `Error:` prefix it still works).
ErrorClass classify_error(std::string_view text);

struct ProtocolParams {
  /// Firmware RX buffer, bytes: the un-acknowledged bytes on the wire never exceed it (minus one
  /// byte of margin). Range 16..65536; default 128 (AVR Marlin).
  int rx_buffer_bytes = 128;
  /// Firmware command queue depth (Marlin BUFSIZE): send-ahead keeps at most BUFSIZE-1 lines in
  /// flight. Range 1..64; default 4.
  int command_buffer_lines = 4;
  /// Send ahead: with ADVANCED_OK (`ok N.. P.. B..`) up to its B and BUFSIZE-1 lines; without it
  /// (Marlin 1.1) by character counting, as Repetier-Host and Pronterface do: the bytes of the
  /// unacknowledged lines stay below rx_buffer_bytes minus char_count_margin_bytes, and every ok
  /// acknowledges the oldest line. false (or ADVANCED_OK counters that looked wrong): exactly one
  /// line in flight (ping-pong). Default true.
  bool send_ahead = true;
  /// Character counting: RX bytes kept free besides the 1 byte of the firmware's ring buffer,
  /// for the lines the host writes without a credit (M108 on cancel). Range 0..1024; default 8.
  int char_count_margin_bytes = 8;
  /// A `Resend:` not followed by an ok within this time gets a simulated ok (firmware dialect), s.
  /// Range 0.05..5; default 0.5.
  double resend_ok_timeout_s = 0.5;
  /// No ok for this long while lines are in flight is a timeout (M105 recovery), s. Range 0.2..600;
  /// default 30.
  double comm_timeout_s = 30;
  /// The same once the firmware has sent `busy:` keepalives (it asked for M113 S2), s. Range
  /// 0.2..60; default 3.
  double busy_timeout_s = 3;
  /// Timeout while a long-running command (G4 G28 G29 G30 G32 M400 M226 M600 M109 M190 M191 M116)
  /// waits for its ok without keepalives, s (a G4 adds its dwell). Range 1..86400; default 900.
  double long_command_timeout_s = 900;
  /// Interval of temperature autoreports/polls, s: the effective timeout is at least this + 1 s.
  /// 0 turns reports and polls off (and the floor with them). Range 0..60; default 2.
  double temperature_interval_s = 2;
  /// Consecutive timeouts after which the link is declared dead, while printing / idle.
  /// Range 1..100; defaults 5 / 2.
  int max_timeouts_printing = 5;
  int max_timeouts_idle = 2;
  /// The same line requested this many times in a row is "communication stuck". Range 2..1000;
  /// default 10.
  int max_consecutive_resends = 10;
  /// Numbered lines kept for resends. Range 16..100000; default 512.
  int history_lines = 512;
  /// Link speed, baud (8N1): after a `Resend:` the host waits for the bytes still on the wire to
  /// arrive (each one can make Marlin 1.1.x flush its RX buffer again) before it re-sends, so the
  /// resent line is never cut by that flush. 0: unknown (no wait; a PrinterSession sets its
  /// link's baud). Range 0..4000000; default 0.
  int baud = 0;
  /// A `Resend:` for the resent line still in flight may be an echo of the earlier cascade (then
  /// the line's own ok follows) or a new loss (then nothing follows): without that ok within this
  /// time the line is sent again, s. Range 0.01..5; default 0.1.
  double resend_settle_s = 0.1;
};
void describe(ProtocolParams& p, core::FieldVisitor& v);

/// Tag of the numbered M105 the protocol sends on its own to recover from a lost ok.
inline constexpr std::int64_t kProbeTag = -2;
/// Tag of any other host command (handshake, polls, pause scripts) whose ack nobody waits for.
inline constexpr std::int64_t kHostTag = -1;

/// One line for the wire.
struct Outgoing {
  std::string bytes;            ///< exact bytes, newline included
  std::uint64_t line = 0;       ///< its line number
  std::int64_t tag = 0;         ///< >= 0: a job command index; < 0: a host command id
  bool retransmission = false;  ///< re-sent from the history
};

struct ProtocolEvent {
  enum class Kind {
    Acked,     ///< numbered line `line` with `tag` was acknowledged
    Response,  ///< a parsed line the session may care about (temperatures, caps, action, echo)
    Reset,     ///< `start` after the handshake: the printer rebooted
    Failed,    ///< fatal: `error` says why (stuck, history lost, timeouts, fatal printer error)
  };
  Kind kind = Kind::Response;
  std::uint64_t line = 0;
  std::int64_t tag = 0;
  Response response;
  core::Error error;
  /// For Response: tag of the oldest unacknowledged line when it arrived (the command whose
  /// output it is, on a firmware that answers in order), if any.
  std::optional<std::int64_t> oldest_tag;
};

/// The ok/resend state machine (reference §3.3, §3.4). Not thread-safe; time is passed in.
class HostProtocol {
 public:
  explicit HostProtocol(ProtocolParams params);

  /// Queues a command to be numbered and sent after those already queued (`tag` see Outgoing).
  void enqueue(std::string command, std::int64_t tag);
  /// Queues a command ahead of everything not yet sent (recovery probes, pause scripts).
  void enqueue_front(std::string command, std::int64_t tag);
  /// Drops queued commands that were not sent yet; returns how many were dropped.
  std::size_t clear_queue();
  /// Restarts numbering: clears history, in-flight lines and the queue, and queues the canonical
  /// `N0 M110 N0` (tag `tag`) to be sent first.
  void reset_numbering(std::int64_t tag);

  /// The next line to write now, if the window allows one (retransmissions first).
  std::optional<Outgoing> next_output(double now_s);
  /// Feeds one received line (raw; it is cleaned and split here).
  void on_line(std::string_view raw, double now_s);
  /// Runs the timers (resend-ok, ok timeout). Call after waking up.
  void on_tick(double now_s);
  /// When on_tick next has something to do (or +inf).
  double next_deadline_s() const;
  /// Events since the last call, in order.
  std::vector<ProtocolEvent> take_events();

  /// Printing changes the timeout policy (M105 recovery, more consecutive timeouts allowed, `wait`).
  void set_printing(bool printing) { printing_ = printing; }
  /// Whether more than one line may be in flight: ADVANCED_OK send-ahead or character counting.
  bool send_ahead_active() const { return advanced_window() || char_counting(); }
  /// Send-ahead by character counting: on, and the firmware offered no ADVANCED_OK (or its
  /// counters looked wrong, which falls back to ping-pong instead).
  bool char_counting() const { return params_.send_ahead && !advanced_ok_ && !advanced_ok_broken_; }
  /// Whether ok lines carried ADVANCED_OK fields (and the counters looked consistent).
  bool advanced_ok_seen() const { return advanced_ok_; }
  /// Nothing queued and nothing waiting for an ok.
  bool idle() const { return queue_.empty() && in_flight_.empty() && resend_from_ == next_line_; }
  std::size_t queued() const { return queue_.size(); }
  std::size_t lines_in_flight() const { return in_flight_.size(); }
  std::uint64_t next_line_number() const { return next_line_; }
  /// Tag of the oldest line sent and not yet acknowledged (the one the firmware is working on,
  /// whose output arrives before its ok), if any.
  std::optional<std::int64_t> oldest_in_flight_tag() const;
  const JobStats& stats() const { return stats_; }
  const ProtocolParams& params() const { return params_; }

 private:
  struct Sent {
    std::uint64_t line;
    std::size_t bytes;
    bool retransmission;
  };
  struct Queued {
    std::string command;
    std::int64_t tag;
  };
  struct HistoryEntry {
    std::string bytes;
    std::int64_t tag;
    bool long_running;
    double extra_timeout_s;
    bool is_m105;
  };

  bool advanced_window() const { return advanced_ok_ && params_.send_ahead; }
  std::size_t line_limit() const;
  std::size_t byte_limit() const;
  void check_foreign_line(const Response& r, double now_s);
  void handle(const Response& r, double now_s);
  void handle_ok(const Response& r, double now_s);
  void handle_resend(std::uint64_t r, double now_s);
  void accept_resend(std::uint64_t r, double now_s);
  void ack_through(std::uint64_t line);
  void ack_oldest();
  void push_in_flight(std::uint64_t line, std::size_t bytes, bool retransmission, double now_s);
  void fail(core::ErrorCode code, std::string message);
  bool window_allows(std::size_t bytes, bool probe = false) const;
  double ok_timeout_s() const;
  const HistoryEntry* history_at(std::uint64_t line) const;

  ProtocolParams params_;
  std::deque<Queued> queue_;
  std::deque<HistoryEntry> history_;  ///< exact bytes of lines [history_base_, next_line_)
  std::uint64_t history_base_ = 0;
  std::deque<Sent> in_flight_;  ///< sent, not yet acknowledged, oldest first
  std::size_t bytes_in_flight_ = 0;
  std::uint64_t next_line_ = 0;      ///< number the next new line gets
  std::uint64_t resend_from_ = 0;    ///< next history line to retransmit (== next_line_: none)
  std::uint64_t acked_through_ = 0;  ///< lines < this are acknowledged
  bool numbering_started_ = false;

  bool advanced_ok_ = false;
  bool advanced_ok_broken_ = false;
  int buffer_free_ = -1;  ///< B of the last ADVANCED_OK (-1: none yet)
  int extra_credit_ = 0;  ///< 1: one line beyond the window (timeout, wait); reset by an ok

  bool awaiting_resend_ok_ = false;
  bool have_stale_resend_ = false;  ///< a Resend older than the history, fatal unless `start` follows
  std::uint64_t stale_resend_ = 0;
  double stale_resend_deadline_ = 0;
  double resend_ok_deadline_ = 0;
  std::uint64_t last_resend_ = 0;
  bool have_last_resend_ = false;
  int same_resend_count_ = 0;
  std::uint64_t echoes_left_ = 0;        ///< duplicate Resend echoes still expected from the cascade
  bool error_since_resend_ = false;      ///< an Error: line arrived since the last accepted Resend
  bool last_error_line_number_ = false;  ///< that error was a line-number error (a cascade echo)
  /// Character counting: oks still to come for lines the firmware took that are not ours (the
  /// tail of a line cut by an RX flush, answered `Unknown command` and then `ok`): not counted.
  int foreign_oks_ = 0;

  // After an accepted Resend: one line in flight until the resent line is acknowledged, then one
  // more per acknowledgement up to the window (ramp_limit_ 0: no ramp).
  std::size_t ramp_limit_ = 0;
  std::uint64_t ramp_line_ = 0;    ///< the resent line that must be acknowledged first
  double resend_quiet_until_ = 0;  ///< nothing is re-sent before (bytes still on the wire)
  bool echo_check_ = false;        ///< a Resend for the resent line in flight: echo or loss?
  double echo_check_deadline_ = 0;

  bool printing_ = false;
  bool busy_seen_ = false;
  double last_ok_s_ = 0;
  double last_rx_s_ = 0;
  int consecutive_timeouts_ = 0;
  bool retransmitted_on_timeout_ = false;
  bool failed_ = false;

  std::vector<ProtocolEvent> events_;
  JobStats stats_;
};

}  // namespace moldcell::devices
