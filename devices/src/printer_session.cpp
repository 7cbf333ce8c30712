// PrinterSession: the I/O loop around HostProtocol (handshake, streaming, pause/resume/cancel,
// emergency stop, transcript). One thread does all I/O; other threads only set request flags
// and wake it through an eventfd.

#include <moldcell/devices/printer_session.hpp>

#include <algorithm>
#include <atomic>
#include <cctype>
#include <chrono>
#include <cmath>
#include <fstream>
#include <limits>
#include <mutex>

#include <fmt/format.h>
#include <poll.h>
#include <sys/eventfd.h>
#include <unistd.h>

#include <moldcell/core/log.hpp>

#include "gcode_words.hpp"
#include "machine_tracker.hpp"

namespace moldcell::devices {

void describe(SessionParams& p, core::FieldVisitor& v) {
  v.object("transport", [&](core::FieldVisitor& t) { describe(p.transport, t); });
  v.object("protocol", [&](core::FieldVisitor& t) { describe(p.protocol, t); });
  v.field("handshake_timeout_s", p.handshake_timeout_s, {1, 120});
  v.field("hello_interval_s", p.hello_interval_s, {0.1, 10});
  v.field("hello_settle_s", p.hello_settle_s, {0.01, 5});
  std::string transcript = p.transcript_path.string();
  v.field("transcript_path", transcript);
  p.transcript_path = transcript;
  v.field("park_lift_mm", p.park_lift_mm, {0, 100});
  v.field("park_x_mm", p.park_x_mm, {-1, 2000});
  v.field("park_y_mm", p.park_y_mm, {-1, 2000});
  v.field("park_feed_mm_min", p.park_feed_mm_min, {60, 60000});
  v.field("pause_retract_mm", p.pause_retract_mm, {0, 20});
  v.field("pause_heaters_off", p.pause_heaters_off);
  v.field("drain_timeout_s", p.drain_timeout_s, {0.1, 3600});
}

namespace {

constexpr std::int64_t kHandshakeTag = -10;
constexpr std::int64_t kIdentifyTag = -11;
constexpr std::int64_t kPollTag = -12;
constexpr std::int64_t kExecuteTag = -13;
constexpr double kInf = std::numeric_limits<double>::infinity();

enum Request : unsigned { kPause = 1, kResume = 2, kCancel = 4, kEmergency = 8 };

}  // namespace

struct PrinterSession::Impl {
  explicit Impl(SessionParams p) : params(std::move(p)), protocol(resolved_protocol(params)) {}
  ~Impl() {
    if (wake_fd >= 0) ::close(wake_fd);
  }

  static ProtocolParams resolved_protocol(const SessionParams& p) {
    ProtocolParams q = p.protocol;
    if (q.rx_buffer_bytes <= 0) q.rx_buffer_bytes = p.profile.rx_buffer_bytes;
    if (q.command_buffer_lines <= 0) q.command_buffer_lines = p.profile.command_buffer_lines;
    q.rx_buffer_bytes = std::max(q.rx_buffer_bytes, 16);
    q.baud = p.transport.baud > 0 ? p.transport.baud : p.profile.baud;
    q.command_buffer_lines = std::max(q.command_buffer_lines, 1);
    return q;
  }

  SessionParams params;
  HostProtocol protocol;
  std::unique_ptr<Transport> transport;
  int wake_fd = -1;
  std::chrono::steady_clock::time_point t0 = std::chrono::steady_clock::now();
  std::ofstream transcript;
  std::string rx_partial;
  std::vector<char> rx_buffer = std::vector<char>(1 << 16);

  std::atomic<unsigned> requests{0};
  std::atomic<bool> streaming{false};
  std::mutex io_mutex;  // held by whichever thread drives the I/O (stream, execute, open)

  mutable std::mutex state_mutex;  // guards the three below
  SessionState state_ = SessionState::Disconnected;
  FirmwareInfo firmware_;
  PrinterStatus status_;

  bool autoreport = false;
  JobObserver* observer = nullptr;  // during stream()
  // Per-operation outcome, set by event handling.
  std::optional<core::Error> failure;
  bool printer_reset = false;
  std::int64_t waiting_tag = 0;
  bool waited_acked = false;
  std::vector<std::string>* collect = nullptr;
  // Job bookkeeping during stream().
  std::size_t job_next = 0;
  const GcodeCommands* program = nullptr;
  double m73_remaining_s = -1;
  double m73_at_s = 0;
  bool poll_pending = false;
  // Firmware warnings during stream().
  std::size_t job_cold_warnings = 0;
  bool cold_pause_requested = false;
  // The first command the firmware refused to extrude, while the job is paused for it, and the
  // job's hot-end target before it.
  std::optional<std::size_t> cold_index;
  double cold_target_c = 0;
  std::size_t job_unknown_count = 0;
  std::vector<UnknownCommand> job_unknown;
  std::optional<core::Error> job_stop;

  double now() const { return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count(); }

  void set_state(SessionState s) {
    {
      std::lock_guard lock(state_mutex);
      if (state_ == s) return;
      state_ = s;
    }
    core::logger("devices")->info("{}: {}", params.transport.port, to_string(s));
    if (observer) observer->on_state(s);
  }
  SessionState state() const {
    std::lock_guard lock(state_mutex);
    return state_;
  }

  void log_line(char direction, std::string_view text) {
    if (!transcript.is_open()) return;
    transcript << fmt::format("{:10.4f} {} ", now(), direction) << text;
    if (text.empty() || text.back() != '\n') transcript << '\n';
    transcript.flush();  // per line: a killed host leaves a transcript that is not behind the wire
  }

  void wake() {
    if (wake_fd >= 0) {
      const std::uint64_t one = 1;
      [[maybe_unused]] auto n = ::write(wake_fd, &one, sizeof one);
    }
  }

  core::Result<void> write_raw(const std::string& bytes) {
    log_line('>', bytes);
    return transport->write(bytes.data(), bytes.size(), 10.0);
  }

  /// Writes what the protocol allows, waits up to `max_wait_s` for input or a wake-up, feeds
  /// every complete line to the protocol and runs its timers. Errors: Device (link lost).
  /// Everything the window allows now, in one write (one syscall, one wake-up of the reader).
  core::Result<void> send_allowed(double t) {
    std::string batch;
    while (auto out = protocol.next_output(t)) {
      log_line('>', out->bytes);
      if (observer && out->tag < 0 && !out->retransmission) observer->on_host_line(out->line);
      batch += out->bytes;
    }
    if (batch.empty()) return {};
    return transport->write(batch.data(), batch.size(), 10.0);
  }

  core::Result<void> pump(double max_wait_s) {
    double t = now();
    if (auto r = send_allowed(t); !r) return r;
    const double deadline = protocol.next_deadline_s();
    double wait = std::min(max_wait_s, deadline - t);
    if (wait < 0) wait = 0;
    pollfd fds[2] = {{transport->poll_fd(), POLLIN, 0}, {wake_fd, POLLIN, 0}};
    const int rc = ::poll(fds, 2, static_cast<int>(std::ceil(wait * 1000.0)));
    if (rc > 0 && (fds[1].revents & POLLIN)) {
      std::uint64_t v;
      [[maybe_unused]] auto n = ::read(wake_fd, &v, sizeof v);
    }
    if (rc > 0 && fds[0].revents) {
      auto got = transport->read(rx_buffer.data(), rx_buffer.size(), 0);
      if (!got) return tl::unexpected(got.error());
      const double t_rx = now();
      std::string_view chunk(rx_buffer.data(), *got);
      std::size_t pos = 0;
      while (pos < chunk.size()) {
        const auto nl = chunk.find('\n', pos);
        if (nl == std::string_view::npos) {
          rx_partial.append(chunk.substr(pos));
          break;
        }
        std::string_view line = chunk.substr(pos, nl - pos);
        if (!rx_partial.empty()) {
          rx_partial.append(line);
          log_line('<', rx_partial);
          protocol.on_line(rx_partial, t_rx);
          rx_partial.clear();
        } else {
          log_line('<', line);
          protocol.on_line(line, t_rx);
        }
        pos = nl + 1;
      }
      if (rx_partial.size() > 4096) {  // a runaway line without newline: line noise
        protocol.on_line(rx_partial, t_rx);
        rx_partial.clear();
      }
    }
    protocol.on_tick(now());
    handle_events();
    // Lines freed by what just arrived go out at once (turnaround), not after the next wait.
    return send_allowed(now());
  }

  void update_status(const Temperatures& temps) {
    PrinterStatus s;
    {
      std::lock_guard lock(state_mutex);
      if (temps.hotend_c) status_.hotend_c = *temps.hotend_c;
      if (temps.hotend_target_c) status_.hotend_target_c = *temps.hotend_target_c;
      if (temps.bed_c) status_.bed_c = *temps.bed_c;
      if (temps.bed_target_c) status_.bed_target_c = *temps.bed_target_c;
      status_.time_s = now();
      s = status_;
    }
    if (observer) observer->on_status(s);
  }

  void on_job_ack(std::size_t index, std::uint64_t line) {
    MOLDCELL_ASSERT(program && index == job_next);
    job_next = index + 1;
    const std::string& cmd = program->commands[index];
    if (command_word(cmd) == "M73") {
      if (auto r = parameter(cmd, 'R')) {
        m73_remaining_s = *r * 60.0;
        m73_at_s = now();
      }
    }
    observer->on_acknowledged(index, line);
  }

  void handle_events() {
    for (ProtocolEvent& e : protocol.take_events()) {
      switch (e.kind) {
        case ProtocolEvent::Kind::Acked:
          if (e.tag >= 0) {
            if (program) on_job_ack(static_cast<std::size_t>(e.tag), e.line);
          } else if (e.tag == kPollTag) {
            poll_pending = false;
          }
          if (waiting_tag != 0 && e.tag == waiting_tag) waited_acked = true;
          break;
        case ProtocolEvent::Kind::Failed:
          if (!failure) failure = e.error;
          break;
        case ProtocolEvent::Kind::Reset:
          if (state() != SessionState::Connecting) {
            printer_reset = true;
            if (!failure)
              failure =
                  core::Error{core::ErrorCode::Device, params.transport.port +
                                                           ": the printer reset itself ('start' received); "
                                                           "its state is lost"};
          }
          break;
        case ProtocolEvent::Kind::Response:
          handle_response(e.response, e.oldest_tag);
          break;
      }
    }
  }

  /// Firmware warnings about the job (item: surfaced, not just logged).
  void check_job_warning(const Response& r, std::optional<std::int64_t> tag) {
    if (!program || !observer) return;
    const std::string t = lower_text(r.text);
    if (t.find("cold extrusion prevented") != std::string::npos) {
      ++job_cold_warnings;
      if (!cold_pause_requested && state() == SessionState::Printing) {
        cold_pause_requested = true;
        requests.fetch_or(kPause);
        PrinterStatus st;
        {
          std::lock_guard lock(state_mutex);
          st = status_;
        }
        // The move refused is the one the firmware was taking when it said so: the oldest in flight.
        const std::size_t total = program->commands.size();
        ColdExtrusion cold;
        cold.index = tag && *tag >= 0 && static_cast<std::size_t>(*tag) < total
                         ? static_cast<std::size_t>(*tag)
                         : std::min(job_next, total);
        cold.source_line = total ? program->source_lines[std::min(cold.index, total - 1)] : 0;
        MachineTracker before;
        for (std::size_t i = 0; i < cold.index; ++i) before.apply(program->commands[i]);
        cold.job_target_c = before.hotend_target_c();
        cold.hotend_c = st.hotend_c;
        cold.min_extrude_c = params.profile.min_extrude_temp_c;
        cold_index = cold.index;
        cold_target_c = cold.job_target_c;
        const std::string why = fmt::format(
            "{}: the firmware refused to extrude at line {} of the job ('{}'): the hot end is at {:.0f} °C, "
            "the job's last target is {:.0f} °C (minimum extrusion temperature {:.0f} °C); the job is paused",
            params.transport.port, cold.source_line, r.text, cold.hotend_c, cold.job_target_c,
            cold.min_extrude_c);
        core::logger("devices")->info("{}", why);
        observer->on_warning(why);
        observer->on_cold_extrusion(cold);
      }
      return;
    }
    const auto at = t.find("unknown command");
    if (at == std::string::npos) return;
    ++job_unknown_count;
    if (!tag || *tag < 0 || static_cast<std::size_t>(*tag) >= program->commands.size()) return;
    const auto index = static_cast<std::size_t>(*tag);
    const std::string& cmd = program->commands[index];
    // `Unknown command: "n462 G1 X9..."`: not the job's command but our line with its `N`
    // damaged on the wire (Marlin 1.1 runs a line without N unchecked); the line itself is
    // re-sent when the printer asks for it. Line noise, not a command the firmware lacks.
    const auto q1 = r.text.find('"');
    const auto q2 = r.text.rfind('"');
    if (q1 != std::string::npos && q2 > q1 + 1 && r.text.substr(q1 + 1, q2 - q1 - 1) != cmd) {
      --job_unknown_count;
      core::logger("devices")->info("{}: a damaged line reached the printer as '{}'", params.transport.port,
                                    r.text);
      return;
    }
    if (job_unknown.size() < 100) job_unknown.push_back({index, program->source_lines[index], cmd});
    // Commands that change what every later line means: without them the job prints garbage.
    static const char* const kMeaningChanging[] = {"G20", "G18", "G19", "M149"};
    const std::string word = command_word(cmd);
    for (const char* w : kMeaningChanging) {
      if (word != w || job_stop) continue;
      job_stop =
          core::Error{core::ErrorCode::Device,
                      fmt::format("{}: the firmware does not know '{}' (line {} of the job) and every later "
                                  "line depends on it; the job is stopped",
                                  params.transport.port, cmd, program->source_lines[index])};
      requests.fetch_or(kCancel);
      core::logger("devices")->error("{}", job_stop->message);
      observer->on_warning(job_stop->message);
    }
  }

  static std::string lower_text(std::string_view s) {
    std::string out(s);
    for (char& c : out) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
    return out;
  }

  void handle_response(const Response& r, std::optional<std::int64_t> tag = std::nullopt) {
    if (r.temperatures.hotend_c || r.temperatures.bed_c) update_status(r.temperatures);
    if (r.kind == ResponseKind::Error || r.kind == ResponseKind::Other) check_job_warning(r, tag);
    switch (r.kind) {
      case ResponseKind::FirmwareInfo: {
        std::lock_guard lock(state_mutex);
        firmware_.banner = r.text;
        const auto start = r.text.find(':');
        const auto end = r.text.find(" SOURCE_CODE_URL");
        const auto end2 = r.text.find(" PROTOCOL_VERSION");
        firmware_.firmware_name = r.text.substr(start + 1, std::min(end, end2) - start - 1);
        break;
      }
      case ResponseKind::Capability: {
        std::lock_guard lock(state_mutex);
        firmware_.capabilities[r.name] = r.flag;
        break;
      }
      case ResponseKind::Action:
        if (r.name == "pause") {
          requests.fetch_or(kPause);
        } else if (r.name == "resume") {
          requests.fetch_or(kResume);
        } else if (r.name == "cancel") {
          requests.fetch_or(kCancel);
        } else if (r.name == "paused" && state() == SessionState::Printing) {
          firmware_paused = true;
          set_state(SessionState::Paused);
        } else if (r.name == "resumed" && firmware_paused) {
          firmware_paused = false;
          set_state(SessionState::Printing);
        }
        if (observer) observer->on_message(r.text);
        break;
      case ResponseKind::Error:
        // Line errors (a Resend follows, or an ok is simulated) are routine: counted in the job's
        // stats and logged; the rest is a warning.
        if (r.error_class == ErrorClass::CommResend || r.error_class == ErrorClass::CommNoResend ||
            r.error_class == ErrorClass::UnknownCommand)
          core::logger("devices")->info("{}: {}", params.transport.port, r.text);
        else
          core::logger("devices")->warn("{}: {}", params.transport.port, r.text);
        if (observer) observer->on_message(r.text);
        if (collect) collect->push_back(r.text);
        break;
      case ResponseKind::Temperature:
        break;
      default:
        if (observer) observer->on_message(r.text);
        if (collect) collect->push_back(r.text);
        break;
    }
  }
  bool firmware_paused = false;

  /// Pumps until `tag` is acknowledged, the protocol fails or `timeout_s` passes.
  core::Result<void> wait_for(std::int64_t tag, double timeout_s, const char* what) {
    waiting_tag = tag;
    waited_acked = false;
    const double deadline = now() + timeout_s;
    while (!waited_acked) {
      if (failure) break;
      const double left = deadline - now();
      if (left <= 0) {
        waiting_tag = 0;
        return core::fail(core::ErrorCode::Timeout, fmt::format("{}: no answer to {} within {:.1f} s",
                                                                params.transport.port, what, timeout_s));
      }
      if (auto r = pump(left); !r) {
        waiting_tag = 0;
        return r;
      }
    }
    waiting_tag = 0;
    if (failure) return tl::unexpected(*failure);
    return {};
  }

  /// Pumps until nothing is queued or in flight (or the protocol fails / time runs out).
  core::Result<void> drain(double timeout_s) {
    const double deadline = now() + timeout_s;
    while (!protocol.idle() && !failure) {
      const double left = deadline - now();
      if (left <= 0)
        return core::fail(core::ErrorCode::Timeout,
                          params.transport.port + ": lines in flight were not acknowledged");
      if (auto r = pump(std::min(left, 0.25)); !r) return r;
    }
    if (failure) return tl::unexpected(*failure);
    return {};
  }

  core::Result<void> connect() {
    set_state(SessionState::Connecting);
    failure.reset();
    printer_reset = false;
    rx_partial.clear();
    {
      std::lock_guard lock(state_mutex);
      firmware_ = FirmwareInfo{};
    }
    const double deadline = now() + params.handshake_timeout_s;
    // Hello twice at once (boot garbage can eat the first), again every hello_interval_s and
    // after `start`, until an ok arrives.
    const std::string hello = frame_line(0, "M110 N0");
    for (int i = 0; i < 2; ++i)
      if (auto r = write_raw(hello); !r) return r;
    double next_hello = now() + params.hello_interval_s;
    bool connected = false;
    while (!connected) {
      const double t = now();
      if (t >= deadline)
        return core::fail(
            core::ErrorCode::Timeout,
            fmt::format("{}: no answer to the hello (M110) within {:.0f} s; is this a printer, and "
                        "is the baud rate ({}) right?",
                        params.transport.port, params.handshake_timeout_s, params.transport.baud));
      if (t >= next_hello) {
        if (auto r = write_raw(hello); !r) return r;
        next_hello = t + params.hello_interval_s;
      }
      auto got = transport->read(rx_buffer.data(), rx_buffer.size(), std::min(next_hello, deadline) - t);
      if (!got) return tl::unexpected(got.error());
      rx_partial.append(rx_buffer.data(), *got);
      std::size_t nl;
      while ((nl = rx_partial.find('\n')) != std::string::npos) {
        const std::string line = clean_line(std::string_view(rx_partial).substr(0, nl));
        rx_partial.erase(0, nl + 1);
        log_line('<', line);
        for (const std::string& part : split_glued(line)) {
          const Response resp = parse_response(part);
          if (resp.kind == ResponseKind::Ok) connected = true;
          if (resp.kind == ResponseKind::Start && !connected) {
            if (auto r = write_raw(hello); !r) return r;
            next_hello = now() + params.hello_interval_s;
          }
        }
      }
    }
    // Let the oks of earlier hellos arrive before numbering starts, so none is taken for the
    // ok of a numbered line.
    const double settle_until = std::min(deadline, now() + params.hello_settle_s);
    for (double t = now(); t < settle_until; t = now()) {
      auto got = transport->read(rx_buffer.data(), rx_buffer.size(), std::min(0.1, settle_until - t));
      if (!got) return tl::unexpected(got.error());
      if (*got == 0) break;
      rx_partial.append(rx_buffer.data(), *got);
      std::size_t nl;
      while ((nl = rx_partial.find('\n')) != std::string::npos) {
        log_line('<', clean_line(std::string_view(rx_partial).substr(0, nl)));
        rx_partial.erase(0, nl + 1);
      }
    }
    rx_partial.clear();
    return identify(deadline);
  }

  /// M110 N0, M115, autoreport and busy keepalive setup; the numbered part of the handshake.
  core::Result<void> identify(double deadline) {
    protocol.set_printing(false);
    protocol.reset_numbering(kHandshakeTag);
    // M110's ok first: a line sent with it would reach a firmware whose counter is not reset yet
    // (after a reboot it answers N1 with `Resend: 1` and runs the line twice).
    if (auto r = wait_for(kHandshakeTag, std::max(0.5, deadline - now()), "M110"); !r) return r;
    protocol.enqueue("M115", kIdentifyTag);
    if (auto r = wait_for(kIdentifyTag, std::max(0.5, deadline - now()), "M115"); !r) return r;
    FirmwareInfo fw = firmware();
    autoreport = fw.capability("AUTOREPORT_TEMP") && params.protocol.temperature_interval_s > 0;
    if (autoreport)
      protocol.enqueue(
          fmt::format("M155 S{}",
                      std::max(1, static_cast<int>(std::lround(params.protocol.temperature_interval_s)))),
          kHostTag);
    if (fw.capability("BUSY_PROTOCOL")) protocol.enqueue("M113 S2", kHostTag);
    if (auto r = drain(std::max(0.5, deadline - now())); !r) return r;
    {
      std::lock_guard lock(state_mutex);
      firmware_.advanced_ok = protocol.advanced_ok_seen();
    }
    set_state(SessionState::Operational);
    return {};
  }

  FirmwareInfo firmware() const {
    std::lock_guard lock(state_mutex);
    return firmware_;
  }

  void emergency_write() {
    // Out of band: no credit, no window. Bare and numbered (OctoPrint does both), then heaters off.
    const std::string bytes =
        "M112\n" + frame_line(protocol.next_line_number(), "M112") + "M104 S0\nM140 S0\n";
    std::string why = "the link is closed";
    bool sent = false;
    if (transport && transport->poll_fd() >= 0) {
      if (auto r = write_raw(bytes); r)
        sent = true;
      else
        why = r.error().message;
    }
    protocol.clear_queue();
    if (!failure)
      failure =
          sent ? core::Error{core::ErrorCode::Device, params.transport.port + ": emergency stop (M112) sent"}
               : core::Error{core::ErrorCode::Device, params.transport.port +
                                                          ": the emergency stop (M112) could NOT be sent (" +
                                                          why + "); cut the printer's power"};
    set_state(SessionState::Error);
  }

  JobResult run(const JobParams& job, JobObserver& obs);
  void queue_script(const std::vector<std::string>& lines) {
    for (const auto& l : lines) protocol.enqueue(l, kHostTag);
  }
  std::vector<std::string> pause_script(const MachineTracker& m) const;
  std::vector<std::string> resume_script(const MachineTracker& m) const;
  std::vector<std::string> cold_resume_script(const GcodeCommands& program, std::size_t index,
                                              const MachineTracker& now) const;
  std::vector<std::string> cancel_script(const MachineTracker& m) const;
  double park_x() const { return params.park_x_mm < 0 ? 0 : params.park_x_mm; }
  double park_y() const { return params.park_y_mm < 0 ? params.profile.bed_y_mm : params.park_y_mm; }
};

std::vector<std::string> PrinterSession::Impl::pause_script(const MachineTracker& m) const {
  std::vector<std::string> s;
  if (params.pause_retract_mm > 0) {
    s.push_back("M83");
    s.push_back(fmt::format("G1 E-{:.3f} F2400", params.pause_retract_mm));
  }
  const double lift = std::clamp(params.profile.max_z_mm - m.z(), 0.0, params.park_lift_mm);
  s.push_back("G91");
  if (lift > 0) s.push_back(fmt::format("G1 Z{:.3f} F600", lift));
  s.push_back("G90");
  s.push_back(fmt::format("G1 X{:.3f} Y{:.3f} F{:.0f}", park_x(), park_y(), params.park_feed_mm_min));
  if (params.pause_heaters_off) {
    s.push_back("M104 S0");
    s.push_back("M140 S0");
  }
  return s;
}

std::vector<std::string> PrinterSession::Impl::resume_script(const MachineTracker& m) const {
  std::vector<std::string> s;
  if (params.pause_heaters_off) {
    if (m.bed_target_c() > 0) s.push_back(fmt::format("M140 S{:.0f}", m.bed_target_c()));
    if (m.hotend_target_c() > 0) s.push_back(fmt::format("M109 S{:.0f}", m.hotend_target_c()));
    if (m.bed_target_c() > 0) s.push_back(fmt::format("M190 S{:.0f}", m.bed_target_c()));
  }
  s.push_back("G90");
  s.push_back(fmt::format("G1 X{:.3f} Y{:.3f} F{:.0f}", m.x(), m.y(), params.park_feed_mm_min));
  s.push_back(fmt::format("G1 Z{:.3f} F600", m.z()));
  if (params.pause_retract_mm > 0) {
    s.push_back("M83");
    s.push_back(fmt::format("G1 E{:.3f} F2400", params.pause_retract_mm));
  }
  if (!m.relative_extrusion()) {
    s.push_back("M82");
    s.push_back(fmt::format("G92 E{:.5f}", m.e()));
  } else {
    s.push_back("M83");
  }
  if (m.relative_positioning()) s.push_back("G91");
  s.push_back(fmt::format("G1 F{:.0f}", m.feed_mm_min()));
  return s;
}

std::vector<std::string> PrinterSession::Impl::cold_resume_script(const GcodeCommands& program,
                                                                  std::size_t index,
                                                                  const MachineTracker& now) const {
  // Back to the state before the first refused command, hot: that command and the ones after it
  // ran without extruding and are sent again.
  MachineTracker before;
  for (std::size_t i = 0; i < index; ++i) before.apply(program.commands[i]);
  const double target = cold_target_c > 0 ? cold_target_c : now.hotend_target_c();
  std::vector<std::string> s;
  if (target > 0) s.push_back(fmt::format("M109 S{:.0f}", target));
  for (auto& line : resume_script(before)) s.push_back(std::move(line));
  return s;
}

std::vector<std::string> PrinterSession::Impl::cancel_script(const MachineTracker& m) const {
  std::vector<std::string> s{"M104 S0", "M140 S0", "M107"};
  const double lift = std::clamp(params.profile.max_z_mm - m.z(), 0.0, params.park_lift_mm);
  s.push_back("G91");
  if (lift > 0) s.push_back(fmt::format("G1 Z{:.3f} F600", lift));
  s.push_back("G90");
  s.push_back(fmt::format("G1 X{:.3f} Y{:.3f} F{:.0f}", park_x(), park_y(), params.park_feed_mm_min));
  s.push_back("M84");
  return s;
}

JobResult PrinterSession::Impl::run(const JobParams& job, JobObserver& obs) {
  JobResult result;
  const std::size_t total = job.program.commands.size();
  result.first_index = result.next_index = std::min(job.first_line, total);
  if (job.first_line > total) {
    result.error =
        core::Error{core::ErrorCode::InvalidArgument,
                    fmt::format("first_line {} is beyond the {} commands of the job", job.first_line, total)};
    return result;
  }
  if (state() != SessionState::Operational) {
    result.error =
        core::Error{core::ErrorCode::Device, params.transport.port + ": the printer is not connected (" +
                                                 std::string(to_string(state())) + ")"};
    return result;
  }
  observer = &obs;
  program = &job.program;
  job_next = job.first_line;
  m73_remaining_s = -1;
  failure.reset();
  printer_reset = false;
  firmware_paused = false;
  poll_pending = false;
  job_cold_warnings = 0;
  cold_pause_requested = false;
  cold_index.reset();
  cold_target_c = 0;
  job_unknown_count = 0;
  job_unknown.clear();
  job_stop.reset();
  requests.fetch_and(kEmergency);  // stale pause/resume/cancel requests do not carry over
  const bool file_has_m73 = std::any_of(job.program.commands.begin(), job.program.commands.end(),
                                        [](const std::string& c) { return command_word(c) == "M73"; });
  // M73 only for a firmware that takes it (Cap:PROGRESS:1, or the profile says so): Marlin 1.1
  // answers every one with `Unknown command`.
  const bool send_m73 =
      job.send_m73 && !file_has_m73 && (firmware().capability("PROGRESS") || params.profile.m73_progress);
  const JobStats stats_before = protocol.stats();

  MachineTracker machine;
  for (std::size_t i = 0; i < job.first_line; ++i) machine.apply(job.program.commands[i]);
  for (const std::string& c : job.preamble) {
    machine.apply(c);
    protocol.enqueue(c, kHostTag);
  }
  std::size_t next_queue = job.first_line;
  int last_m73 = -1;
  const double start_s = now();
  double paused_s = 0, pause_began_s = 0;
  double next_poll_s = start_s + params.protocol.temperature_interval_s;
  double next_progress_s = start_s;
  bool cancelling = false;
  enum class Phase { Streaming, Draining, Parked, Scripted } phase = Phase::Streaming;
  SessionState after_script = SessionState::Printing;

  protocol.set_printing(true);
  set_state(SessionState::Printing);

  auto progress = [&](bool force) {
    const double t = now();
    if (!force && t < next_progress_s) return;
    next_progress_s = t + 0.25;
    JobProgress p;
    p.total = total;
    p.next_index = job_next;
    p.acknowledged = job_next - job.first_line;
    p.fraction = total ? static_cast<double>(job_next) / static_cast<double>(total) : 1.0;
    p.elapsed_s = t - start_s - paused_s - (state() == SessionState::Paused ? t - pause_began_s : 0);
    if (m73_remaining_s >= 0) {
      p.remaining_s = std::max(0.0, m73_remaining_s - (t - m73_at_s));
    } else if (p.acknowledged > 0 && p.elapsed_s > 0) {
      p.remaining_s =
          static_cast<double>(total - job_next) * p.elapsed_s / static_cast<double>(p.acknowledged);
    }
    obs.on_progress(p);
  };

  while (true) {
    if (failure) break;
    const unsigned req = requests.exchange(0);
    if (req & kEmergency) {
      emergency_write();
      break;
    }
    const SessionState st = state();
    if ((req & kCancel) && !cancelling) {
      cancelling = true;
      protocol.clear_queue();
      if (firmware().capability("EMERGENCY_PARSER")) (void)write_raw("M108\n");  // break a heat-up wait
      if (st == SessionState::Paused) paused_s += now() - pause_began_s;
      set_state(SessionState::Cancelling);
      phase = Phase::Draining;
    } else if ((req & kPause) && !cancelling && st == SessionState::Printing) {
      set_state(SessionState::Pausing);
      phase = Phase::Draining;
    } else if ((req & kResume) && !cancelling && st == SessionState::Paused) {
      paused_s += now() - pause_began_s;
      set_state(SessionState::Resuming);
      if (firmware_paused) {
        firmware_paused = false;
        phase = Phase::Streaming;
        set_state(SessionState::Printing);
      } else if (cold_index) {
        queue_script(cold_resume_script(job.program, *cold_index, machine));
        for (std::size_t i = *cold_index; i < next_queue; ++i)
          protocol.enqueue(job.program.commands[i], kHostTag);
        core::logger("devices")->info("{}: resuming from command {} after reheating", params.transport.port,
                                      *cold_index);
        cold_index.reset();
        cold_pause_requested = false;
        after_script = SessionState::Printing;
        phase = Phase::Scripted;
      } else {
        queue_script(resume_script(machine));
        cold_pause_requested = false;
        after_script = SessionState::Printing;
        phase = Phase::Scripted;
      }
    }

    if (phase == Phase::Streaming && state() == SessionState::Printing) {
      while (protocol.queued() < 2 && next_queue < total) {
        const std::string& cmd = job.program.commands[next_queue];
        if (send_m73) {
          const int pct = static_cast<int>(100 * next_queue / std::max<std::size_t>(total, 1));
          if (pct > last_m73) {
            last_m73 = pct;
            protocol.enqueue(fmt::format("M73 P{}", pct), kHostTag);
          }
        }
        machine.apply(cmd);
        protocol.enqueue(cmd, static_cast<std::int64_t>(next_queue));
        ++next_queue;
      }
      if (!autoreport && params.protocol.temperature_interval_s > 0 && !poll_pending &&
          now() >= next_poll_s) {
        protocol.enqueue("M105", kPollTag);
        poll_pending = true;
        next_poll_s = now() + params.protocol.temperature_interval_s;
      }
      if (job_next == total && protocol.idle()) {
        if (send_m73 && last_m73 < 100) {
          last_m73 = 100;
          protocol.enqueue("M73 P100", kHostTag);
          continue;
        }
        result.state = JobState::Completed;
        break;
      }
    } else if (phase == Phase::Draining && protocol.idle()) {
      if (cancelling) {
        queue_script(cancel_script(machine));
        after_script = SessionState::Operational;
      } else {
        queue_script(pause_script(machine));
        after_script = SessionState::Paused;
      }
      phase = Phase::Scripted;
    } else if (phase == Phase::Scripted && protocol.idle()) {
      if (cancelling) {
        result.state = job_stop ? JobState::Failed : JobState::Cancelled;
        result.error =
            job_stop ? *job_stop : core::Error{core::ErrorCode::Cancelled, "the job was cancelled"};
        break;
      }
      if (after_script == SessionState::Paused) pause_began_s = now();
      set_state(after_script);
      phase = after_script == SessionState::Paused ? Phase::Parked : Phase::Streaming;
    }

    if (auto r = pump(0.25); !r) {
      failure = r.error();
      result.link_lost = true;
      break;
    }
    progress(false);
  }

  protocol.set_printing(false);
  const bool stopped_by_job = job_stop && result.state == JobState::Failed && result.error;
  // What the firmware may still have held, unexecuted, when it stopped: its command queue and
  // the planner's blocks (`ok` means queued, not run).
  const std::size_t may_hold = static_cast<std::size_t>(std::max(0, params.profile.command_buffer_lines) +
                                                        std::max(0, params.profile.planner_buffer_moves));
  result.executed_index = job_next;
  if (result.state != JobState::Completed && result.state != JobState::Cancelled) {
    result.state = JobState::Failed;
    if (!stopped_by_job)
      result.error =
          failure ? *failure : core::Error{core::ErrorCode::Internal, "the job stopped without a reason"};
    if (!stopped_by_job)
      result.executed_index = std::max(job.first_line, job_next >= may_hold ? job_next - may_hold : 0);
    if (job_next < total)
      result.error->message += fmt::format(
          " (job '{}': {} of {} commands acknowledged; known to have run: the first {}; resume at index {})",
          job.name, job_next, total, result.executed_index, result.executed_index);
  }
  if (cold_index && result.state != JobState::Completed) {
    // Stopped while paused for a cold extrusion: the moves from the refused one on ran dry.
    result.executed_index = std::min(result.executed_index, *cold_index);
    result.stopped_cold = true;
    if (result.state == JobState::Cancelled)
      result.error = core::Error{
          core::ErrorCode::Cancelled,
          fmt::format(
              "the job stopped at its cold-extrusion pause: parked, heaters off; the first {} commands "
              "ran (resume at index {})",
              result.executed_index, result.executed_index)};
  }
  result.unknown_commands = job_unknown;
  result.unknown_command_count = job_unknown_count;
  result.cold_extrusion_warnings = job_cold_warnings;
  result.next_index = job_next;
  result.elapsed_s = now() - start_s - paused_s;
  const JobStats& s = protocol.stats();
  result.stats = s;
  result.stats.lines_sent -= stats_before.lines_sent;
  result.stats.bytes_sent -= stats_before.bytes_sent;
  result.stats.resends_requested -= stats_before.resends_requested;
  result.stats.resends_ignored -= stats_before.resends_ignored;
  result.stats.lines_retransmitted -= stats_before.lines_retransmitted;
  result.stats.timeouts -= stats_before.timeouts;
  result.stats.busy_lines -= stats_before.busy_lines;
  result.stats.errors_reported -= stats_before.errors_reported;
  result.stats.foreign_oks -= stats_before.foreign_oks;
  result.stats.send_ahead = protocol.send_ahead_active();
  result.stats.char_counting = protocol.char_counting();
  progress(true);

  if (result.state == JobState::Failed && stopped_by_job) {
    set_state(SessionState::Operational);  // the job was stopped cleanly; the printer is fine
  } else if (result.state == JobState::Failed) {
    const bool link_alive = transport && transport->poll_fd() >= 0 && state() != SessionState::Error;
    if (printer_reset && link_alive) {
      // The printer rebooted: re-sync numbering and autoreports so the session can go on.
      failure.reset();
      printer_reset = false;
      if (auto r = identify(now() + params.handshake_timeout_s); !r) set_state(SessionState::Error);
    } else {
      protocol.clear_queue();
      set_state(SessionState::Error);
    }
  } else {
    set_state(SessionState::Operational);
  }
  observer = nullptr;
  program = nullptr;
  return result;
}

// ---------------------------------------------------------------------------------------------

PrinterSession::PrinterSession(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
PrinterSession::~PrinterSession() {
  close();
}

core::Result<std::unique_ptr<PrinterSession>> PrinterSession::open(const SessionParams& params) {
  SessionParams p = params;
  if (p.transport.baud <= 0) p.transport.baud = p.profile.baud;
  auto impl = std::make_unique<Impl>(p);
  impl->wake_fd = ::eventfd(0, EFD_NONBLOCK | EFD_CLOEXEC);
  if (impl->wake_fd < 0) return core::fail(core::ErrorCode::Internal, "eventfd failed");
  if (!p.transcript_path.empty()) {
    impl->transcript.open(p.transcript_path, std::ios::app);
    if (!impl->transcript)
      return core::fail(core::ErrorCode::Io, p.transcript_path.string() + ": cannot write the transcript");
  }
  auto transport = open_transport(p.transport);
  if (!transport) return tl::unexpected(transport.error());
  impl->transport = std::move(*transport);
  std::lock_guard lock(impl->io_mutex);
  if (auto r = impl->connect(); !r) {
    impl->transport->close();
    return tl::unexpected(r.error());
  }
  return std::unique_ptr<PrinterSession>(new PrinterSession(std::move(impl)));
}

JobResult PrinterSession::stream(const JobParams& job, JobObserver& observer) {
  std::lock_guard lock(impl_->io_mutex);
  impl_->streaming = true;
  JobResult r = impl_->run(job, observer);
  impl_->streaming = false;
  return r;
}

core::Result<std::vector<std::string>> PrinterSession::execute(std::string_view command, double timeout_s) {
  std::unique_lock lock(impl_->io_mutex, std::try_to_lock);
  if (!lock.owns_lock()) return core::fail(core::ErrorCode::Unsupported, "execute() while a job streams");
  if (impl_->state() != SessionState::Operational)
    return core::fail(core::ErrorCode::Device, impl_->params.transport.port + ": not connected");
  std::vector<std::string> lines;
  impl_->collect = &lines;
  impl_->failure.reset();
  impl_->protocol.enqueue(std::string(command), kExecuteTag);
  auto r = impl_->wait_for(kExecuteTag, timeout_s, "the command");
  impl_->collect = nullptr;
  if (!r) {
    if (impl_->failure) impl_->set_state(SessionState::Error);
    return tl::unexpected(r.error());
  }
  return lines;
}

void PrinterSession::pause() {
  impl_->requests.fetch_or(kPause);
  impl_->wake();
}
void PrinterSession::resume() {
  impl_->requests.fetch_or(kResume);
  impl_->wake();
}
void PrinterSession::cancel() {
  impl_->requests.fetch_or(kCancel);
  impl_->wake();
}

core::Result<void> PrinterSession::emergency_stop() {
  std::unique_lock lock(impl_->io_mutex, std::try_to_lock);
  if (lock.owns_lock()) {
    impl_->failure.reset();
    impl_->emergency_write();
    const core::Error e = *impl_->failure;
    if (e.message.find("could NOT") != std::string::npos) return tl::unexpected(e);
    return {};
  }
  impl_->requests.fetch_or(kEmergency);
  impl_->wake();
  return {};
}

core::Result<void> PrinterSession::reconnect() {
  std::lock_guard lock(impl_->io_mutex);
  impl_->set_state(SessionState::Disconnected);
  if (auto r = impl_->transport->reopen(); !r) return r;
  if (auto r = impl_->connect(); !r) {
    impl_->set_state(SessionState::Error);
    return r;
  }
  return {};
}

void PrinterSession::close() {
  if (!impl_) return;
  std::lock_guard lock(impl_->io_mutex);
  if (impl_->transport) impl_->transport->close();
  impl_->set_state(SessionState::Disconnected);
}

SessionState PrinterSession::state() const {
  return impl_->state();
}
FirmwareInfo PrinterSession::firmware() const {
  return impl_->firmware();
}
PrinterStatus PrinterSession::status() const {
  std::lock_guard lock(impl_->state_mutex);
  return impl_->status_;
}
const SessionParams& PrinterSession::params() const {
  return impl_->params;
}

}  // namespace moldcell::devices
