#pragma once
// One connected printer: open + handshake, stream a job, pause/resume/cancel, emergency stop.
// Every wait is poll()-based on the transport's descriptor and a wake-up eventfd, so a session
// costs no CPU while nothing arrives and dozens run in one process.

#include <filesystem>
#include <map>
#include <memory>
#include <string>
#include <string_view>
#include <vector>

#include <moldcell/core/config.hpp>
#include <moldcell/core/error.hpp>
#include <moldcell/core/profiles.hpp>
#include <moldcell/devices/marlin_protocol.hpp>
#include <moldcell/devices/print_job.hpp>
#include <moldcell/devices/transport.hpp>

namespace moldcell::devices {

struct SessionParams {
  /// The link (port spec, DTR/RTS, reset delay). `transport.baud` 0 means `profile.baud`.
  TransportParams transport = [] {
    TransportParams t;
    t.baud = 0;
    return t;
  }();
  /// The printer: baud, RX buffer and BUFSIZE (for the send window), bed size (parking).
  core::PrinterProfile profile;
  /// Protocol timing and window. rx_buffer_bytes / command_buffer_lines 0 mean the profile's.
  ProtocolParams protocol = [] {
    ProtocolParams q;
    q.rx_buffer_bytes = 0;
    q.command_buffer_lines = 0;
    return q;
  }();
  /// Time for the whole handshake (hello until the M115 reply ends), s. Range 1..120; default 10.
  double handshake_timeout_s = 10;
  /// Hello (`N0 M110 N0`) repeat interval while the printer is silent (a resetting board eats
  /// the first ones), s. Range 0.1..10; default 1.
  double hello_interval_s = 1;
  /// After the first ok, how long late oks of earlier hellos may take to arrive before numbering
  /// starts (the settling ends earlier after 0.1 s of silence), s. Range 0.01..5; default 0.3.
  double hello_settle_s = 0.3;
  /// Append every line sent and received, with a time stamp, to this file. Default empty (none).
  std::filesystem::path transcript_path;
  /// Pause: lift Z by this much, mm (clamped to the profile's max_z_mm). Range 0..100; default 10.
  double park_lift_mm = 10;
  /// Pause/cancel: park position, mm; negative = the bed's front-left (X 0) / back (Y bed_y_mm).
  double park_x_mm = 0;
  double park_y_mm = -1;
  /// Travel feed for parking and returning, mm/min. Range 60..60000; default 6000.
  double park_feed_mm_min = 6000;
  /// Filament retracted on pause and restored on resume, mm. Range 0..20; default 1.
  double pause_retract_mm = 1;
  /// Turn the heaters off while paused (restored, waiting, on resume). Default false (kept on).
  bool pause_heaters_off = false;
  /// How long pause/cancel wait for lines already in flight to be acknowledged, s. Default 30.
  double drain_timeout_s = 30;
};
void describe(SessionParams& p, core::FieldVisitor& v);

/// What the firmware said about itself in the M115 reply and during the handshake.
struct FirmwareInfo {
  std::string banner;                        ///< the FIRMWARE_NAME line (empty when none came)
  std::string firmware_name;                 ///< value of FIRMWARE_NAME
  std::map<std::string, bool> capabilities;  ///< Cap:NAME:0/1
  bool advanced_ok = false;                  ///< ok lines carry N.. P.. B..
  bool capability(const std::string& name) const {
    auto it = capabilities.find(name);
    return it != capabilities.end() && it->second;
  }
};

class PrinterSession {
 public:
  /// Opens the port and handshakes: waits for `start` or an ok to the repeated hello, then
  /// `M110 N0`, `M115` (capabilities), and arms temperature autoreport (`M155`) when offered,
  /// `M113 S2` busy keepalives when offered. Errors: Device (port), Io (transcript), Timeout (no
  /// answer within handshake_timeout_s), InvalidArgument (params).
  static core::Result<std::unique_ptr<PrinterSession>> open(const SessionParams& params);
  ~PrinterSession();
  PrinterSession(const PrinterSession&) = delete;
  PrinterSession& operator=(const PrinterSession&) = delete;

  /// Streams `job` from `job.first_line`, blocking until it completes, is cancelled or fails.
  /// Events go to `observer` on this thread. After a failure the session is in state Error
  /// (reconnect() to go on) unless only the job, not the link, failed.
  JobResult stream(const JobParams& job, JobObserver& observer);

  /// Sends one command while no job streams and returns the lines received before its ok.
  /// Errors: Device, Timeout, Unsupported (called during stream()).
  core::Result<std::vector<std::string>> execute(std::string_view command, double timeout_s = 30);

  /// Thread-safe requests, acted on by the I/O loop of stream() within milliseconds.
  /// pause: stop sending job lines, drain, retract, lift, park (heaters per params).
  void pause();
  /// resume: heaters back (if turned off), return to the pause position, continue the job. After
  /// a cold-extrusion pause: reheat to the job's last hot-end target (M109), return to where the
  /// first refused command started and send the job again from it (those lines are the
  /// session's own: JobObserver::on_host_line, not acknowledged again).
  void resume();
  /// cancel: stop sending job lines, drain, heaters and fan off, lift, park, motors off.
  void cancel();
  /// Sends M112 at once (bare and numbered, without waiting for a credit), then heaters off; the
  /// job fails and the session goes to Error (the printer needs a reset). Works while idle too.
  /// Errors (idle only): Device when the bytes could not be written — the stop was NOT sent.
  /// While a job streams the request is asynchronous and the job's error says whether it went.
  core::Result<void> emergency_stop();

  /// Closes and reopens the port (the same spec: a by-id path or symlink may now point to a new
  /// tty) and handshakes again. Errors as open().
  core::Result<void> reconnect();
  /// Closes the link.
  void close();

  SessionState state() const;
  FirmwareInfo firmware() const;
  PrinterStatus status() const;
  const SessionParams& params() const;

  struct Impl;

 private:
  explicit PrinterSession(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

}  // namespace moldcell::devices
