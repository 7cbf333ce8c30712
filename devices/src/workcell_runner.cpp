// Running a workcell: one thread per printer, the journal, crash recovery (policy in workcell.hpp).

#include <moldcell/devices/workcell.hpp>

#include <algorithm>
#include <chrono>
#include <condition_variable>
#include <map>
#include <thread>

#include <fmt/format.h>

#include <moldcell/core/log.hpp>
#include <moldcell/devices/discovery.hpp>
#include <moldcell/devices/marlin_protocol.hpp>
#include <moldcell/devices/preflight.hpp>
#include <moldcell/devices/printer_session.hpp>
#include <moldcell/devices/transport.hpp>

namespace moldcell::devices {
namespace {

using core::ErrorCode;
using core::fail;

double steady_now() {
  using namespace std::chrono;
  return duration<double>(steady_clock::now().time_since_epoch()).count();
}

// Heaters, fan and motors off: what a cancelled interrupted job leaves behind.
constexpr const char* kSafeStop[] = {"M104 S0", "M140 S0", "M107", "M84"};

}  // namespace

core::Result<ProbeResult> probe_last_line(const std::string& port, int baud, bool dtr,
                                          std::int64_t probe_line, double timeout_s) {
  TransportParams tp;
  tp.port = port;
  tp.baud = baud;
  tp.dtr = dtr;
  tp.rts = dtr;
  auto link = open_transport(tp);
  if (!link) return tl::unexpected(link.error());
  ProbeResult result;
  // The newline ends whatever half line the dead controller left in the firmware's buffer.
  const std::string probe = "\n" + frame_line(static_cast<std::uint64_t>(probe_line), "M105");
  if (auto w = (*link)->write(probe.data(), probe.size(), timeout_s); !w) return tl::unexpected(w.error());
  const double deadline = steady_now() + timeout_s;
  std::string pending;
  char buf[512];
  while (steady_now() < deadline) {
    auto n = (*link)->read(buf, sizeof buf, std::max(0.01, deadline - steady_now()));
    if (!n) return tl::unexpected(n.error());
    pending.append(buf, *n);
    std::size_t nl;
    while ((nl = pending.find('\n')) != std::string::npos) {
      const std::string raw = pending.substr(0, nl);
      pending.erase(0, nl + 1);
      for (const auto& piece : split_glued(clean_line(raw))) {
        if (piece.empty()) continue;
        if (result.transcript.size() < 2000) result.transcript += piece + " | ";
        const Response r = parse_response(piece);
        if (r.kind == ResponseKind::Start) {
          result.reset = true;
          (*link)->close();
          return result;
        }
        if (r.kind == ResponseKind::Resend) {
          result.last_line = static_cast<std::int64_t>(r.resend_line) - 1;
          (*link)->close();
          return result;
        }
      }
    }
  }
  (*link)->close();
  return result;
}

struct WorkcellRunner::Impl {
  const Workcell& cell;
  WorkcellRunParams params;
  std::unique_ptr<Journal> journal;
  std::unique_ptr<JobQueue> queue;
  std::map<std::string, std::size_t> job_index;
  std::map<std::string, std::vector<JournalJob>> interrupted;  // by printer name
  // Jobs a stopped controller left Interrupted (parked, heaters off): resumed with a preamble.
  std::map<std::string, std::vector<JournalJob>> resumable;  // by printer name
  std::vector<std::string> errors;                           // guarded by mutex: see report_error
  std::map<std::string, JobStats> job_stats;                 // guarded by mutex

  mutable std::mutex mutex;  // guards snaps, live, live_job, user_cancels, ports, identities
  std::vector<PrinterSnapshot> snaps;
  std::vector<PrinterSession*> live;
  std::vector<std::string> live_job;                   // the job each live session streams
  std::map<std::string, std::string> user_cancels;     // `workcell cancel` requests: job -> reason
  std::vector<std::string> ports;                      // where each printer is now (re-discovery may move it)
  std::vector<std::optional<UsbIdentity>> identities;  // seen at connect, for re-discovery
  std::atomic<bool> cancelling{false};
  std::shared_ptr<spdlog::logger> log = core::logger("devices");

  Impl(const Workcell& c, WorkcellRunParams p) : cell(c), params(std::move(p)) {}

  void set_snap(std::size_t p, const std::function<void(PrinterSnapshot&)>& f) {
    std::lock_guard lock(mutex);
    f(snaps[p]);
  }

  void event(const std::string& kind, const std::string& job, const std::string& printer,
             const std::string& detail) {
    log->info("{} {} on {}: {}", kind, job, printer, detail);
    if (auto r = journal->log_event({0, job, printer, kind, detail}); !r) log->warn("{}", r.error().message);
  }

  /// A problem the journal may not show (it could not be written): run() returns it.
  void report_error(const std::string& message) {
    log->error("{}", message);
    std::lock_guard lock(mutex);
    errors.push_back(message);
  }

  // Records the end of a job; a journal that cannot be written is reported but cannot stop the
  // other printers.
  void finish(const std::string& job, JournalJobState state, std::size_t next, const std::string& msg,
              const std::string& printer) {
    if (auto r = journal->finish_job(job, state, next, msg); !r)
      report_error(fmt::format("job {} ended {} ({}), but the journal could not record it: {}", job,
                               to_string(state), msg, r.error().message));
    event(std::string(to_string(state)), job, printer, msg.empty() ? fmt::format("{} commands", next) : msg);
  }

  std::optional<std::string> user_cancel(const std::string& job) const {
    std::lock_guard lock(mutex);
    auto it = user_cancels.find(job);
    if (it == user_cancels.end()) return std::nullopt;
    return it->second;
  }

  std::string port_of(std::size_t p) const {
    std::lock_guard lock(mutex);
    return ports[p];
  }

  // The USB device behind a port (for finding it again after it re-enumerates), if it is one.
  static std::optional<UsbIdentity> usb_identity_of(const std::string& port) {
    if (port.rfind("tcp://", 0) == 0) return std::nullopt;
    std::error_code ec;
    const auto target = std::filesystem::canonical(port, ec);
    if (ec) return std::nullopt;
    auto listed = list_serial_ports();
    if (!listed) return std::nullopt;
    for (const auto& info : *listed) {
      if (!info.usb || info.usb->serial_number.empty()) continue;
      if (std::filesystem::canonical(info.path, ec) == target) return info.usb;
    }
    return std::nullopt;
  }

  // Where printer p is now: its port when it exists again, else the serial port of the USB
  // device with the same identity, else nothing.
  std::optional<std::string> present_port(std::size_t p) const {
    const std::string port = port_of(p);
    std::error_code ec;
    if (port.rfind("tcp://", 0) == 0 || std::filesystem::exists(port, ec)) return port;
    std::optional<UsbIdentity> id;
    {
      std::lock_guard lock(mutex);
      id = identities[p];
    }
    if (!id) return std::nullopt;
    auto listed = list_serial_ports();
    if (!listed) return std::nullopt;
    for (const auto& info : *listed)
      if (info.usb && info.usb->vid == id->vid && info.usb->pid == id->pid &&
          info.usb->serial_number == id->serial_number)
        return info.stable_path.empty() ? info.path : info.stable_path;
    return std::nullopt;
  }

  core::Result<std::unique_ptr<PrinterSession>> connect(std::size_t p) {
    set_snap(p, [](PrinterSnapshot& s) { s.state = "connecting"; });
    SessionParams sp;
    sp.transport.port = port_of(p);
    sp.transport.dtr = params.dtr;
    sp.transport.rts = params.dtr;
    sp.profile = cell.printers[p].profile;
    sp.protocol.temperature_interval_s = cell.printers[p].temperature_interval_s;
    sp.handshake_timeout_s = params.handshake_timeout_s;
    auto s = PrinterSession::open(sp);
    if (!s) {
      set_snap(p, [&](PrinterSnapshot& snap) {
        snap.state = "offline";
        snap.message = s.error().message;
      });
      return s;
    }
    set_snap(p, [](PrinterSnapshot& snap) { snap.state = "idle"; });
    bool known;
    {
      std::lock_guard lock(mutex);
      known = identities[p].has_value();
    }
    if (!known) {
      auto id = usb_identity_of(sp.transport.port);
      std::lock_guard lock(mutex);
      identities[p] = id;
    }
    return s;
  }

  class Tracker final : public JobObserver {
   public:
    Tracker(Impl& impl, std::size_t printer, std::string job, std::size_t sent_limit, PrinterSession& session)
        : impl_(impl), printer_(printer), job_(std::move(job)), sent_limit_(sent_limit), session_(session) {}
    void on_acknowledged(std::size_t index, std::uint64_t line_number) override {
      impl_.journal->acknowledged(job_, index, line_number);
      // The first (index, line number) pair of a stream is what maps the printer's line counter
      // to command indices after a crash: make it durable at once.
      if (first_) {
        first_ = false;
        if (auto r = impl_.journal->flush(); !r) fail_journal(r.error());
      }
      const std::size_t half = static_cast<std::size_t>(impl_.params.reserve_ahead) / 2;
      if (index + 1 + half > sent_limit_ && !journal_error_) {
        sent_limit_ = index + 1 + static_cast<std::size_t>(impl_.params.reserve_ahead);
        if (auto r = impl_.journal->reserve(job_, sent_limit_); !r) fail_journal(r.error());
      }
    }
    void on_host_line(std::uint64_t line_number) override {
      // Not a job command: recovery must not count it when it maps the printer's line counter.
      if (journal_error_) return;
      if (auto r = impl_.journal->host_line(job_, static_cast<std::int64_t>(line_number)); !r)
        fail_journal(r.error());
    }
    void on_progress(const JobProgress& p) override {
      impl_.set_snap(printer_, [&](PrinterSnapshot& s) {
        s.next_index = p.next_index;
        s.elapsed_s = p.elapsed_s;
        s.remaining_s = p.remaining_s;
      });
    }
    void on_status(const PrinterStatus& st) override {
      impl_.set_snap(printer_, [&](PrinterSnapshot& s) {
        s.hotend_c = st.hotend_c;
        s.bed_c = st.bed_c;
      });
    }
    void on_cold_extrusion(const ColdExtrusion& cold) override {
      // Nobody is at the printer to say when it is hot again: the job stops cleanly (parked,
      // heaters off) and stays resumable from the first refused command.
      cold_ = cold;
      session_.cancel();
    }
    const std::optional<core::Error>& journal_error() const { return journal_error_; }
    const std::optional<ColdExtrusion>& cold() const { return cold_; }

   private:
    // Without a durable reservation the host may not send further: stop the job cleanly.
    void fail_journal(const core::Error& e) {
      if (!journal_error_) {
        journal_error_ = e;
        session_.cancel();
      }
    }
    Impl& impl_;
    std::size_t printer_;
    std::string job_;
    std::size_t sent_limit_;
    PrinterSession& session_;
    bool first_ = true;
    std::optional<core::Error> journal_error_;
    std::optional<ColdExtrusion> cold_;
  };

  // Streams cell.jobs[j] from `first` on an open session. Returns false when the session is no
  // longer usable.
  bool print(std::size_t p, std::size_t j, std::size_t first, std::unique_ptr<PrinterSession>& session_ptr,
             bool with_preamble = false) {
    const auto& job = cell.jobs[j];
    const auto& printer = cell.printers[p];
    PrinterSession& session = *session_ptr;
    // Before anything moves: the job against this printer's profile (bed, command limit).
    if (auto check = preflight_check(job.program, printer.profile, job.name); !check) {
      finish(job.name, JournalJobState::Failed, first, check.error().message, printer.name);
      set_snap(p, [&](PrinterSnapshot& s) { s.message = job.name + ": " + check.error().message; });
      return true;
    }
    const std::size_t reserve_to = first + static_cast<std::size_t>(params.reserve_ahead);
    if (auto r = journal->start_job(job.name, printer.name, first, reserve_to); !r) {
      // Nothing is sent without a durable reservation; the job is not lost silently either.
      const std::string msg =
          fmt::format("job {} was not started on {}: the journal could not record it ({})", job.name,
                      printer.name, r.error().message);
      report_error(msg);
      set_snap(p, [&](PrinterSnapshot& s) { s.message = msg; });
      return true;
    }
    event(first == 0 ? "started" : "resumed", job.name, printer.name,
          fmt::format("from command {} of {}", first, job.program.commands.size()));
    set_snap(p, [&](PrinterSnapshot& s) {
      s.state = "printing";
      s.job = job.name;
      s.next_index = first;
      s.total = job.program.commands.size();
      s.message.clear();
    });
    Tracker tracker(*this, p, job.name, reserve_to, session);
    JobParams jp;
    jp.program = job.program;
    jp.first_line = first;
    jp.send_m73 = false;  // extra numbered lines would blur the line-number -> command-index map
    jp.name = job.name;
    if (with_preamble) jp.preamble = resume_preamble(job.program, first, printer.profile);
    {
      std::lock_guard lock(mutex);
      live[p] = &session;
      live_job[p] = job.name;
    }
    if (cancelling.load() || user_cancel(job.name)) session.cancel();
    const JobResult result = session.stream(jp, tracker);
    {
      std::lock_guard lock(mutex);
      live[p] = nullptr;
      live_job[p].clear();
      job_stats[job.name] = result.stats;
    }
    if (result.stats.resends_requested + result.stats.timeouts > 0)
      log->info("{} on {}: {} resends asked by the printer, {} lost oks recovered", job.name, printer.name,
                result.stats.resends_requested, result.stats.timeouts);
    const auto by_user = user_cancel(job.name);
    if (result.state == JobState::Failed && result.link_lost && !tracker.journal_error() && !by_user &&
        !cancelling.load() && params.reconnect_timeout_s > 0)
      return reconnect_and_resume(p, j, result, session_ptr);
    std::string msg;
    JournalJobState state = JournalJobState::Failed;
    if (tracker.journal_error()) {
      msg = "the journal could not be written, so the job was stopped: " + tracker.journal_error()->message;
    } else if (result.state == JobState::Completed) {
      state = JournalJobState::Done;
    } else if (result.state == JobState::Cancelled && result.stopped_cold && tracker.cold() && !by_user) {
      state = JournalJobState::Interrupted;
      msg = fmt::format(
          "interrupted: the firmware refused to extrude at line {} (the hot end at {:.0f} °C, the job's "
          "target {:.0f} °C); parked, heaters off after command {} of {}; the next `workcell run` resumes "
          "it there (reheat, home X Y, return)",
          tracker.cold()->source_line, tracker.cold()->hotend_c, tracker.cold()->job_target_c,
          result.executed_index, job.program.commands.size());
    } else if (result.state == JobState::Cancelled && cancelling.load() && !by_user) {
      // The controller was told to stop (Ctrl-C, SIGTERM, SIGHUP): the job was stopped cleanly
      // and can go on where it stopped.
      state = JournalJobState::Interrupted;
      msg = fmt::format(
          "interrupted by the controller's stop: parked, heaters off after command {} of {}; the next "
          "`workcell run` resumes it there (reheat, home X Y, return)",
          result.executed_index, job.program.commands.size());
    } else if (result.state == JobState::Cancelled) {
      state = JournalJobState::Cancelled;
      msg = by_user ? fmt::format("{}: stopped at command {} of {}; heaters and fan off, parked, motors off",
                                  *by_user, result.next_index, job.program.commands.size())
                    : (result.error ? result.error->message : "cancelled");
    } else {
      msg = result.error ? result.error->message : "failed";
    }
    finish(job.name, state, state == JournalJobState::Interrupted ? result.executed_index : result.next_index,
           msg, printer.name);
    set_snap(p, [&](PrinterSnapshot& s) {
      s.state = "idle";
      s.next_index = result.next_index;
      if (state != JournalJobState::Done) s.message = job.name + ": " + msg;
    });
    return session.state() != SessionState::Error;
  }

  // The link of printer p dropped while it streamed job j: the job stays Printing in the journal
  // (its acknowledgements flushed) while the printer is looked for; once it is back it is probed
  // and resumed exactly, or cancelled safely (recover()). Returns whether a session is usable.
  bool reconnect_and_resume(std::size_t p, std::size_t j, const JobResult& result,
                            std::unique_ptr<PrinterSession>& session) {
    const auto& job = cell.jobs[j];
    const auto& printer = cell.printers[p];
    if (auto r = journal->flush(); !r) log->error("{}", r.error().message);
    const std::string lost = result.error ? result.error->message : "the link was lost";
    event("disconnected", job.name, printer.name,
          fmt::format("{}; waiting up to {:.0f} s for the printer to come back", lost,
                      params.reconnect_timeout_s));
    set_snap(p, [&](PrinterSnapshot& s) {
      s.state = "reconnecting";
      s.message = lost;
    });
    session.reset();
    const double deadline = steady_now() + params.reconnect_timeout_s;
    std::optional<std::string> port;
    while (!(port = present_port(p)) && steady_now() < deadline && !cancelling.load() &&
           !user_cancel(job.name))
      std::this_thread::sleep_for(std::chrono::milliseconds(100));
    auto row = journal->job(job.name);
    if (!row || !*row) {
      log->error("{}", row ? "job " + job.name + " vanished from the journal" : row.error().message);
      return false;
    }
    if (!port) {
      const std::string why =
          user_cancel(job.name) ? *user_cancel(job.name) + " while the printer was away"
          : cancelling.load()
              ? std::string("the controller was stopped while the printer was away")
              : fmt::format("it did not come back within {:.0f} s", params.reconnect_timeout_s);
      finish(job.name, JournalJobState::Failed, (*row)->next_index, lost + "; " + why, printer.name);
      set_snap(p, [](PrinterSnapshot& s) { s.state = "offline"; });
      return false;
    }
    if (*port != port_of(p)) {
      event("note", job.name, printer.name, fmt::format("found again at {} (same USB serial number)", *port));
      std::lock_guard lock(mutex);
      ports[p] = *port;
    }
    recover(p, **row, session, "disconnected");
    return session && session->state() != SessionState::Error;
  }

  // Heaters and motors off on a printer whose job cannot be resumed.
  void cancel_interrupted(std::size_t p, const JournalJob& row, std::size_t next, const std::string& why,
                          std::unique_ptr<PrinterSession>& session) {
    const auto& printer = cell.printers[p];
    set_snap(p, [&](PrinterSnapshot& s) {
      s.state = "cancelling";
      s.job = row.name;
    });
    if (!session) {
      auto s = connect(p);
      if (!s) {
        finish(row.name, JournalJobState::Failed, next,
               fmt::format("{}; the printer could not be reached to turn its heaters off: {}", why,
                           s.error().message),
               printer.name);
        return;
      }
      session = std::move(*s);
    }
    for (const char* command : kSafeStop) {
      if (auto r = session->execute(command, 10); !r) {
        finish(row.name, JournalJobState::Failed, next,
               fmt::format("{}; `{}` failed while cancelling: {}", why, command, r.error().message),
               printer.name);
        return;
      }
    }
    finish(row.name, JournalJobState::Cancelled, next, why, printer.name);
    set_snap(p, [](PrinterSnapshot& s) { s.state = "idle"; });
  }

  // Returns true when the printer printed (or finished) a job during recovery. `context` says
  // why the job stopped streaming: "interrupted" (a controller died) or "disconnected".
  bool recover(std::size_t p, const JournalJob& row, std::unique_ptr<PrinterSession>& session,
               const std::string& context = "interrupted") {
    const auto& printer = cell.printers[p];
    const std::string bracket = fmt::format(
        "the journal had commands [0, {}) acknowledged and none sent at or "
        "above {} of {}",
        row.next_index, row.sent_limit, row.command_count);
    auto it = job_index.find(row.name);
    if (it == job_index.end()) {
      cancel_interrupted(p, row, row.next_index,
                         fmt::format("interrupted; the job is no longer in {}, so it cannot be resumed ({})",
                                     cell.file.string(), bracket),
                         session);
      return false;
    }
    if (auto reason = user_cancel(row.name)) {
      cancel_interrupted(p, row, row.next_index,
                         fmt::format("{} ({}; not resumed: {})", *reason, context, bracket), session);
      return false;
    }
    if (params.on_interrupted == "cancel" && context == "interrupted") {
      cancel_interrupted(p, row, row.next_index,
                         "interrupted; cancelled by on_interrupted=cancel (" + bracket + ")", session);
      return false;
    }
    set_snap(p, [&](PrinterSnapshot& s) {
      s.state = "recovering";
      s.job = row.name;
      s.next_index = row.next_index;
      s.total = row.command_count;
    });
    const std::int64_t probe_line = std::max<std::int64_t>(row.last_line_number, 0) + 100000 +
                                    static_cast<std::int64_t>(row.sent_limit - row.next_index);
    auto probe =
        probe_last_line(port_of(p), printer.profile.baud, params.dtr, probe_line, params.probe_timeout_s);
    std::string why;
    std::optional<std::size_t> k;
    if (!probe) {
      why = "the printer could not be probed: " + probe.error().message;
    } else if (probe->reset) {
      why = "the printer rebooted when its port was opened (its queue and position are lost)";
    } else if (!probe->last_line) {
      why =
          fmt::format("the printer did not report its last line number within {} s", params.probe_timeout_s);
    } else if (*probe->last_line < row.last_line_number) {
      why = fmt::format(
          "the printer's line counter is back at {} (the journal had line {} acknowledged): it "
          "restarted and lost what it held",
          *probe->last_line, row.last_line_number);
    } else if (row.last_line_number < 0) {
      why = fmt::format(
          "the printer holds line {}, but no acknowledgement was journalled yet to map it to a command",
          *probe->last_line);
    } else {
      // Lines above the last journalled acknowledgement, less those the session numbered for
      // itself (polls, recovery M105s), are the commands the printer holds beyond next_index.
      auto own = journal->host_lines(row.name, row.last_line_number);
      if (!own) {
        // Without them the position is not certain: stopped safely like any unknown position.
        report_error(own.error().message);
        cancel_interrupted(
            p, row, row.next_index,
            context + " and not resumable: the journal could not be read (" + own.error().message + ")",
            session);
        return false;
      }
      const auto own_held =
          std::count_if(own->begin(), own->end(), [&](std::int64_t l) { return l <= *probe->last_line; });
      const std::int64_t candidate =
          static_cast<std::int64_t>(row.next_index) + (*probe->last_line - row.last_line_number) - own_held;
      if (candidate < static_cast<std::int64_t>(row.next_index) ||
          candidate > static_cast<std::int64_t>(row.sent_limit) ||
          candidate > static_cast<std::int64_t>(row.command_count))
        why = fmt::format(
            "the printer holds line {}, which maps to command {} outside what could have been sent",
            *probe->last_line, candidate);
      else
        k = static_cast<std::size_t>(candidate);
    }
    if (!k) {
      cancel_interrupted(p, row, row.next_index,
                         context + " and not resumable: " + why + " (" + bracket + ")", session);
      return false;
    }
    const std::string found = fmt::format("the printer holds commands [0, {}) (its last line is {}); {}", *k,
                                          *probe->last_line, bracket);
    if (auto r = journal->set_position(row.name, *k, *probe->last_line); !r) {
      // The resume could not be recorded: do not print on, and never leave the heaters on.
      report_error(r.error().message);
      cancel_interrupted(p, row, row.next_index,
                         context + "; the printer holds " + std::to_string(*k) +
                             " commands, but the journal could not record it (" + r.error().message + ")",
                         session);
      return false;
    }
    event("recovered", row.name, printer.name, context + ": " + found);
    if (*k == row.command_count) {
      finish(row.name, JournalJobState::Done, *k,
             "every command reached the printer before the controller stopped", printer.name);
      return true;
    }
    if (!session) {
      auto s = connect(p);
      if (!s) {
        finish(row.name, JournalJobState::Failed, *k,
               "recovered, but the printer could not be reconnected: " + s.error().message, printer.name);
        return false;
      }
      session = std::move(*s);
    }
    print(p, it->second, *k, session);
    return true;
  }

  void serve(std::size_t p) {
    const auto& printer = cell.printers[p];
    std::unique_ptr<PrinterSession> session;
    bool printed = false;
    for (const auto& row : interrupted[printer.name]) printed = recover(p, row, session) || printed;
    if (session && session->state() == SessionState::Error) session.reset();
    for (const auto& row : resumable[printer.name]) {
      if (cancelling.load()) break;
      auto it = job_index.find(row.name);
      if (it == job_index.end() || cell.jobs[it->second].digest != row.digest) {
        finish(row.name, JournalJobState::Failed, row.next_index,
               "interrupted; its G-code is no longer the one journalled, so it cannot be resumed",
               printer.name);
        continue;
      }
      if (auto reason = user_cancel(row.name)) {
        finish(row.name, JournalJobState::Cancelled, row.next_index, *reason, printer.name);
        continue;
      }
      if (!session) {
        auto s = connect(p);
        if (!s) {
          log->warn("{} is offline: {}; job {} stays interrupted", printer.name, s.error().message, row.name);
          return;
        }
        session = std::move(*s);
      }
      printed = true;
      if (!print(p, it->second, row.next_index, session, true)) {
        set_snap(p, [&](PrinterSnapshot& s) { s.state = "offline"; });
        return;
      }
    }
    while (!cancelling.load() && (printer.continuous || !printed)) {
      auto j = queue->take(p);
      if (!j) break;
      if (auto reason = user_cancel(cell.jobs[*j].name)) {
        finish(cell.jobs[*j].name, JournalJobState::Cancelled, 0, *reason + " before it started", "");
        continue;
      }
      if (!session) {
        auto s = connect(p);
        if (!s) {
          queue->give_back(*j);
          log->warn("{} is offline: {}", printer.name, s.error().message);
          return;
        }
        session = std::move(*s);
      }
      printed = true;
      if (!print(p, *j, 0, session)) {
        set_snap(p, [&](PrinterSnapshot& s) { s.state = "offline"; });
        return;
      }
    }
    if (session) session->close();
    set_snap(p, [](PrinterSnapshot& s) {
      if (s.state != "offline") s.state = "done";
    });
  }
};

WorkcellRunner::WorkcellRunner(const Workcell& cell, WorkcellRunParams params)
    : impl_(std::make_unique<Impl>(cell, std::move(params))) {
  impl_->snaps.resize(cell.printers.size());
  impl_->live.resize(cell.printers.size(), nullptr);
  impl_->live_job.resize(cell.printers.size());
  impl_->identities.resize(cell.printers.size());
  for (const auto& printer : cell.printers) impl_->ports.push_back(printer.port);
  for (std::size_t p = 0; p < cell.printers.size(); ++p) {
    impl_->snaps[p].printer = cell.printers[p].name;
    impl_->snaps[p].state = "idle";
  }
}

WorkcellRunner::~WorkcellRunner() = default;

std::vector<PrinterSnapshot> WorkcellRunner::snapshot() const {
  std::lock_guard lock(impl_->mutex);
  return impl_->snaps;
}

namespace {

WorkcellReport make_report(const std::vector<JournalJob>& rows) {
  WorkcellReport report;
  for (const auto& r : rows) {
    report.jobs.push_back(r);
    switch (r.state) {
      case JournalJobState::Done:
        ++report.done;
        break;
      case JournalJobState::Failed:
        ++report.failed;
        break;
      case JournalJobState::Cancelled:
        ++report.cancelled;
        break;
      case JournalJobState::Queued:
        ++report.queued;
        break;
      case JournalJobState::Printing:
        ++report.interrupted;
        break;
      case JournalJobState::Interrupted:
        ++report.interrupted;
        break;
    }
  }
  return report;
}

}  // namespace

core::Result<WorkcellReport> WorkcellRunner::run(core::Progress& cancel) {
  auto& impl = *impl_;
  const double t0 = steady_now();
  const auto& cell = impl.cell;
  for (const auto& printer : cell.printers)
    if (printer.port.empty())
      return fail(ErrorCode::InvalidArgument,
                  fmt::format("printer {} has no port (a \"sim\" printer whose simulator was not started)",
                              printer.name));
  auto journal = Journal::open(cell.journal_path, impl.params.journal);
  if (!journal) return tl::unexpected(journal.error());
  impl.journal = std::move(*journal);
  for (std::size_t j = 0; j < cell.jobs.size(); ++j) {
    const auto& job = cell.jobs[j];
    impl.job_index[job.name] = j;
    JournalJob row;
    row.name = job.name;
    row.gcode = job.gcode.string();
    row.digest = job.digest;
    row.command_count = job.program.commands.size();
    row.position = static_cast<int>(j);
    if (auto r = impl.journal->add_job(row); !r) return tl::unexpected(r.error());
  }
  auto rows = impl.journal->jobs();
  if (!rows) return tl::unexpected(rows.error());
  auto requests = impl.journal->cancel_requests();
  if (!requests) return tl::unexpected(requests.error());
  impl.user_cancels = *requests;

  std::map<std::string, std::size_t> printer_index;
  for (std::size_t p = 0; p < cell.printers.size(); ++p) printer_index[cell.printers[p].name] = p;
  const FitPlan fits = plan_fits(cell);
  std::map<std::size_t, std::string> unfit(fits.unfit.begin(), fits.unfit.end());
  std::vector<std::size_t> queued;
  for (const auto& row : *rows) {
    if (row.state == JournalJobState::Printing) {
      if (printer_index.count(row.printer)) {
        impl.interrupted[row.printer].push_back(row);
      } else {
        impl.finish(row.name, JournalJobState::Failed, row.next_index,
                    fmt::format("interrupted on printer {}, which is no longer in {}; its state is unknown",
                                row.printer, cell.file.string()),
                    row.printer);
      }
      continue;
    }
    if (row.state == JournalJobState::Interrupted) {
      if (auto c = impl.user_cancels.find(row.name); c != impl.user_cancels.end())
        impl.finish(row.name, JournalJobState::Cancelled, row.next_index, c->second, row.printer);
      else if (printer_index.count(row.printer))
        impl.resumable[row.printer].push_back(row);
      else
        impl.finish(row.name, JournalJobState::Failed, row.next_index,
                    fmt::format("interrupted on printer {}, which is no longer in {}", row.printer,
                                cell.file.string()),
                    row.printer);
      continue;
    }
    if (row.state != JournalJobState::Queued) continue;
    if (auto c = impl.user_cancels.find(row.name); c != impl.user_cancels.end()) {
      impl.finish(row.name, JournalJobState::Cancelled, 0, c->second + " before it started", "");
      continue;
    }
    auto it = impl.job_index.find(row.name);
    if (it == impl.job_index.end()) continue;  // journalled by an earlier version of the file
    if (auto u = unfit.find(it->second); u != unfit.end()) {
      impl.finish(row.name, JournalJobState::Failed, 0, u->second, "");
      continue;
    }
    queued.push_back(it->second);
  }
  std::sort(queued.begin(), queued.end());
  impl.queue = std::make_unique<JobQueue>(cell, std::move(queued));

  std::vector<std::thread> threads;
  std::atomic<std::size_t> running{cell.printers.size()};
  for (std::size_t p = 0; p < cell.printers.size(); ++p)
    threads.emplace_back([&impl, &running, p] {
      impl.serve(p);
      running.fetch_sub(1);
    });
  std::vector<std::string> cancelled(cell.printers.size());  // the job whose cancel was sent, per printer
  double next_poll = steady_now();
  while (running.load() > 0) {
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
    if (steady_now() >= next_poll) {
      // `workcell cancel` writes its requests into the journal: act on new ones.
      next_poll = steady_now() + impl.params.cancel_poll_s;
      if (auto r = impl.journal->cancel_requests(); r) {
        std::lock_guard lock(impl.mutex);
        for (const auto& [job, reason] : *r)
          if (!impl.user_cancels.count(job)) impl.log->info("cancel requested for {}: {}", job, reason);
        impl.user_cancels = *r;
      } else {
        impl.log->warn("{}", r.error().message);
      }
    }
    const bool all = cancel.cancelled();
    if (all) impl.cancelling.store(true);
    std::lock_guard lock(impl.mutex);
    for (std::size_t p = 0; p < impl.live.size(); ++p)
      if (impl.live[p] && cancelled[p] != impl.live_job[p] &&
          (all || impl.user_cancels.count(impl.live_job[p]))) {
        impl.live[p]->cancel();
        cancelled[p] = impl.live_job[p];
      }
  }
  for (auto& t : threads) t.join();
  if (auto r = impl.journal->flush(); !r) return tl::unexpected(r.error());
  auto final_rows = impl.journal->jobs();
  if (!final_rows) return tl::unexpected(final_rows.error());
  WorkcellReport report = make_report(*final_rows);
  {
    std::lock_guard lock(impl.mutex);
    report.errors = impl.errors;
    report.job_stats = impl.job_stats;
  }
  report.elapsed_s = steady_now() - t0;
  report.journal = impl.journal->stats();
  return report;
}

core::Result<CancelTicket> request_workcell_cancel(const std::filesystem::path& journal_path,
                                                   const std::string& job, const std::string& printer,
                                                   const std::string& reason) {
  if (job.empty() == printer.empty())
    return fail(ErrorCode::InvalidArgument, "name either a job or a printer (--printer) to cancel");
  if (!std::filesystem::exists(journal_path))
    return fail(ErrorCode::FileNotFound,
                journal_path.string() + ": no journal yet (the workcell has not run)");
  // Holding the lock means no controller runs: a queued job can then be cancelled at once.
  JournalParams jp;
  auto journal = Journal::open(journal_path, jp);
  const bool controller_running = !journal && journal.error().code == ErrorCode::Device;
  if (!journal && !controller_running) return tl::unexpected(journal.error());
  if (controller_running) {
    jp.exclusive = false;
    journal = Journal::open(journal_path, jp);
    if (!journal) return tl::unexpected(journal.error());
  }
  auto rows = (*journal)->jobs();
  if (!rows) return tl::unexpected(rows.error());
  const JournalJob* target = nullptr;
  for (const auto& r : *rows)
    if (job.empty() ? (r.state == JournalJobState::Printing && r.printer == printer) : r.name == job)
      target = &r;
  if (!target)
    return fail(ErrorCode::InvalidArgument,
                job.empty() ? fmt::format("{}: nothing is printing on {}", journal_path.string(), printer)
                            : fmt::format("{}: no job named {}", journal_path.string(), job));
  if (target->state != JournalJobState::Queued && target->state != JournalJobState::Printing &&
      target->state != JournalJobState::Interrupted)
    return fail(ErrorCode::InvalidArgument,
                fmt::format("job {} already ended ({})", target->name, to_string(target->state)));
  if (!controller_running && target->state != JournalJobState::Printing) {
    // Queued, or Interrupted (parked, heaters off): nothing runs it, so it is cancelled at once.
    const bool started = target->state == JournalJobState::Interrupted;
    const std::string why = started ? reason : reason + " before it started";
    if (auto r = (*journal)->finish_job(target->name, JournalJobState::Cancelled, target->next_index, why);
        !r)
      return tl::unexpected(r.error());
    if (auto r = (*journal)->log_event({0, target->name, "", "cancelled", why}); !r)
      return tl::unexpected(r.error());
    return CancelTicket{target->name, false, true};
  }
  if (auto r = (*journal)->request_cancel(target->name, reason); !r) return tl::unexpected(r.error());
  if (auto r =
          (*journal)->log_event({0, target->name, target->printer, "note", "cancel requested: " + reason});
      !r)
    return tl::unexpected(r.error());
  return CancelTicket{target->name, controller_running, false};
}

core::Result<WorkcellReport> read_workcell_status(const std::filesystem::path& journal_path,
                                                  std::size_t events) {
  if (!std::filesystem::exists(journal_path))
    return fail(
        ErrorCode::FileNotFound,
        journal_path.string() + ": no journal yet (the workcell has not run; start it with `workcell run`)");
  JournalParams jp;
  jp.exclusive = false;
  auto journal = Journal::open(journal_path, jp);
  if (!journal) return tl::unexpected(journal.error());
  auto rows = (*journal)->jobs();
  if (!rows) return tl::unexpected(rows.error());
  auto report = make_report(*rows);
  report.controller_pid = journal_holder(journal_path);
  if (report.controller_pid != 0) {
    // A controller holds the journal: its Printing jobs are running, not interrupted.
    for (const auto& r : *rows)
      if (r.state == JournalJobState::Printing) {
        ++report.running;
        --report.interrupted;
      }
  }
  auto recent = (*journal)->events(events);
  if (!recent) return tl::unexpected(recent.error());
  report.events = std::move(*recent);
  return report;
}

}  // namespace moldcell::devices
