// moldcell print JOB.gcode --port PATH | --sim: stream one G-code file to one printer.
// With --sim an in-process simulated printer (the sim library) is started on a pty and the job
// goes to it through exactly the same serial code as to a real one.

#include <atomic>
#include <chrono>
#include <csignal>
#include <cstring>
#include <filesystem>
#include <iostream>
#include <optional>
#include <thread>

#include <fmt/format.h>
#include <poll.h>
#include <unistd.h>

#include <moldcell/core/log.hpp>
#include <moldcell/core/profiles.hpp>
#include <moldcell/devices/journal.hpp>
#include <moldcell/devices/preflight.hpp>
#include <moldcell/devices/printer_session.hpp>
#include <moldcell/devices/workcell.hpp>
#include <moldcell/sim/simulator.hpp>

#include "common.hpp"

namespace moldcell::app {
namespace {

struct PrintOptions {
  std::string job;
  std::string port;
  bool sim = false;
  std::string profile;
  int baud = 0;
  std::size_t first_line = 0;
  long long resume = -1;
  std::string journal;
  std::string transcript;
  bool no_send_ahead = false;
  double comm_timeout_s = 30;
  std::string sim_faults;
  double sim_time_scale = 1;
  bool sim_unpaced = false;
  bool sim_no_advanced_ok = false;
  std::string sim_record;
};

/// SIGTERM and SIGHUP stop a print as Ctrl-C does (heaters off, parked).
std::atomic<bool> g_stop_signal{false};
extern "C" void on_print_stop_signal(int) {
  g_stop_signal.store(true);
}

/// Draws the bar and remembers the last progress for the summary.
class CliObserver final : public devices::JobObserver {
 public:
  CliObserver(TerminalProgress& bar, std::string job) : bar_(bar), job_name_(std::move(job)) {}
  void on_warning(std::string_view text) override {
    bar_.finish();
    std::cerr << "moldcell: " << text << '\n';
  }
  void on_progress(const devices::JobProgress& p) override {
    last = p;
    bar_.update("print", p.fraction);
  }
  void on_cold_extrusion(const devices::ColdExtrusion& cold) override { cold_ = cold; }
  void on_state(devices::SessionState s) override {
    if (s == devices::SessionState::Resuming) cold_.reset();
    if (s == devices::SessionState::Paused || s == devices::SessionState::Cancelling)
      core::logger("devices")->info("printer {}", devices::to_string(s));
    if (s != devices::SessionState::Paused) return;
    if (!cold_) {
      std::cerr
          << "moldcell: the job is paused (parked, heaters kept); Ctrl-C stops it, and the summary gives "
             "the index to resume from\n";
      return;
    }
    // As OctoPrint does: say how to go on. At a terminal Enter reheats and resumes; otherwise
    // nobody can answer, so the job stops cleanly, resumable.
    const double target = cold_->job_target_c > 0 ? cold_->job_target_c : 0;
    if (isatty(STDIN_FILENO)) {
      std::cerr << fmt::format(
          "moldcell: press Enter to reheat{} and resume from line {} (command {}), or Ctrl-C to stop\n",
          target > 0 ? fmt::format(" to {:.0f} °C (M109)", target) : std::string(), cold_->source_line,
          cold_->index);
      awaiting_enter_ = true;
    } else {
      std::cerr << fmt::format(
          "moldcell: stdin is not a terminal, so the job stops here (parked, heaters off); resume it "
          "with: moldcell print {} --resume {}\n",
          job_name_, cold_->index);
      stop_requested_ = true;
    }
  }
  /// Enter was pressed at a cold-extrusion pause.
  void resumed() {
    awaiting_enter_ = false;
    std::cerr << "moldcell: reheating and resuming\n";
  }
  bool awaiting_enter() const { return awaiting_enter_.load(); }
  bool stop_requested() const { return stop_requested_.load(); }
  devices::JobProgress last;

  /// Crash-safe resume point (--journal): every acknowledgement goes to the journal (committed in
  /// batches), a reservation is made durable before the host may send past it, and the lines the
  /// session numbers for itself are recorded before they are written, as in `workcell run`.
  void journal_to(devices::Journal* journal, std::string job, std::size_t reserved,
                  devices::PrinterSession* s) {
    journal_ = journal;
    job_ = std::move(job);
    reserved_ = reserved;
    session_ = s;
  }
  void on_acknowledged(std::size_t index, std::uint64_t line_number) override {
    if (!journal_ || journal_error) return;
    journal_->acknowledged(job_, index, line_number);
    if (first_) {
      first_ = false;
      if (auto r = journal_->flush(); !r) fail(r.error());
    }
    if (index + 1 + kReserve / 2 > reserved_) {
      reserved_ = index + 1 + kReserve;
      if (auto r = journal_->reserve(job_, reserved_); !r) fail(r.error());
    }
  }
  void on_host_line(std::uint64_t line_number) override {
    if (!journal_ || journal_error) return;
    if (auto r = journal_->host_line(job_, static_cast<std::int64_t>(line_number)); !r) fail(r.error());
  }
  std::optional<core::Error> journal_error;
  static constexpr std::size_t kReserve = 512;

 private:
  void fail(const core::Error& e) {
    journal_error = e;
    session_->cancel();  // no durable record, no further line: stopped cleanly
  }
  TerminalProgress& bar_;
  std::string job_name_;
  std::optional<devices::ColdExtrusion> cold_;  // the stream thread only
  std::atomic<bool> awaiting_enter_{false};
  std::atomic<bool> stop_requested_{false};
  devices::Journal* journal_ = nullptr;
  std::string job_;
  std::size_t reserved_ = 0;
  devices::PrinterSession* session_ = nullptr;
  bool first_ = true;
};

int run_print(const PrintOptions& opt) {
  if (opt.sim == !opt.port.empty())
    return report({core::ErrorCode::InvalidArgument, "give exactly one of --port PATH and --sim"});
  if (opt.resume >= 0 && opt.first_line > 0)
    return report({core::ErrorCode::InvalidArgument, "give at most one of --resume and --first-line"});
  core::PrinterProfile profile;
  if (!opt.profile.empty()) {
    auto p = core::load_printer_profile(opt.profile);
    if (!p) return report(p.error());
    profile = *p;
  }
  if (opt.baud > 0) profile.baud = opt.baud;
  // Before anything moves (the port is not even opened): the job against the profile.
  auto program = devices::load_checked_job(opt.job, profile);
  if (!program) return report(program.error());
  const std::size_t first_line = opt.resume >= 0 ? static_cast<std::size_t>(opt.resume) : opt.first_line;
  if (first_line > program->commands.size())
    return report(
        {core::ErrorCode::InvalidArgument,
         fmt::format("{} {} is beyond the {} commands of {}", opt.resume >= 0 ? "--resume" : "--first-line",
                     first_line, program->commands.size(), opt.job)});

  std::unique_ptr<sim::SimulatedPrinter> simulator;
  devices::SessionParams params;
  params.profile = profile;
  params.transport.port = opt.port;
  params.transcript_path = opt.transcript;
  params.protocol.send_ahead = !opt.no_send_ahead;
  params.protocol.comm_timeout_s = opt.comm_timeout_s;
  if (opt.sim) {
    sim::SimParams sp;
    sp.printer = profile;
    sp.time_scale = opt.sim_time_scale;
    sp.pace_baud = !opt.sim_unpaced;
    sp.advanced_ok = !opt.sim_no_advanced_ok;
    sp.record_path = opt.sim_record;
    if (!opt.sim_faults.empty()) {
      auto f = sim::parse_faults(opt.sim_faults);
      if (!f) return report(f.error());
      sp.faults = *f;
    }
    auto s = sim::SimulatedPrinter::start(sp);
    if (!s) return report(s.error());
    simulator = std::move(*s);
    params.transport.port = simulator->port_path();
    // M155 S<n> counts in the simulator's clock: at high time scales autoreports would flood the
    // paced wire and starve the oks, so the host polls nothing then.
    if (opt.sim_time_scale > 10) params.protocol.temperature_interval_s = 0;
  }

  // --journal: refuse to print a job again from the start that a killed print left half done.
  std::unique_ptr<devices::Journal> journal;
  const std::string journal_job = std::filesystem::absolute(opt.job).lexically_normal().string();
  if (!opt.journal.empty()) {
    auto j = devices::Journal::open(opt.journal);
    if (!j) return report(j.error());
    journal = std::move(*j);
    devices::JournalJob row;
    row.name = journal_job;
    row.gcode = opt.job;
    row.digest = devices::command_digest(*program);
    row.command_count = program->commands.size();
    if (auto r = journal->add_job(row); !r) return report(r.error());
    auto existing = journal->job(journal_job);
    if (!existing) return report(existing.error());
    const auto& e = **existing;
    const bool unfinished =
        e.state == devices::JournalJobState::Printing ||
        ((e.state == devices::JournalJobState::Failed || e.state == devices::JournalJobState::Interrupted ||
          e.state == devices::JournalJobState::Cancelled) &&
         e.next_index > 0);
    if (unfinished && opt.resume < 0 && opt.first_line == 0) {
      // After a crash next_index is a lower bound of what was acknowledged; what the firmware
      // held unexecuted comes off as in JobResult::executed_index.
      const std::size_t hold =
          static_cast<std::size_t>(profile.command_buffer_lines + profile.planner_buffer_moves);
      const std::size_t known = e.state == devices::JournalJobState::Printing
                                    ? (e.next_index > hold ? e.next_index - hold : 0)
                                    : e.next_index;
      return report(
          {core::ErrorCode::InvalidArgument,
           fmt::format("{}: the journal {} says this job stopped ({}) after {} of {} commands were "
                       "acknowledged; {} are known to have run. Resume with --resume {} (reheat, home X "
                       "Y, return), or --resume 0 to print it again from the start",
                       opt.job, opt.journal,
                       e.state == devices::JournalJobState::Printing ? "the print was killed"
                                                                     : devices::to_string(e.state),
                       e.next_index, e.command_count, known, known)});
    }
  }

  auto session = devices::PrinterSession::open(params);
  if (!session) return report(session.error());
  const auto fw = (*session)->firmware();
  std::cerr << fmt::format("connected to {} on {} ({} baud{})\n",
                           fw.firmware_name.empty() ? "a printer" : fw.firmware_name,
                           opt.sim ? "a simulated printer" : opt.port, profile.baud,
                           opt.no_send_ahead ? ""
                           : fw.advanced_ok  ? ", send-ahead"
                                             : ", send-ahead by character counting");

  TerminalProgress bar;
  CliObserver observer(bar, opt.job);
  devices::JobParams job;
  job.program = std::move(*program);
  job.first_line = first_line;
  job.name = opt.job;
  if (opt.resume > 0) job.preamble = devices::resume_preamble(job.program, first_line, profile);

  // SIGINT (through TerminalProgress), SIGTERM and SIGHUP become a clean cancel: heaters off,
  // parked.
  g_stop_signal = false;
  std::signal(SIGTERM, on_print_stop_signal);
  std::signal(SIGHUP, on_print_stop_signal);
  std::atomic<bool> done{false};
  devices::PrinterSession* s = session->get();
  if (journal) {
    const std::size_t reserve_to = first_line + CliObserver::kReserve;
    if (auto r = journal->start_job(journal_job, opt.port.empty() ? "sim" : opt.port, first_line, reserve_to);
        !r)
      return report(r.error());
    observer.journal_to(journal.get(), journal_job, reserve_to, s);
  }
  std::thread watcher([&] {
    while (!done.load()) {
      if (bar.cancelled() || g_stop_signal.load() || observer.stop_requested()) {
        s->cancel();
        return;
      }
      if (!observer.awaiting_enter()) {
        std::this_thread::sleep_for(std::chrono::milliseconds(100));
        continue;
      }
      // A cold-extrusion pause at a terminal: a line on stdin resumes, its end stops.
      pollfd in{STDIN_FILENO, POLLIN, 0};
      if (::poll(&in, 1, 100) <= 0) continue;
      char buf[256];
      const ssize_t n = ::read(STDIN_FILENO, buf, sizeof buf);
      if (n <= 0) {
        s->cancel();
        return;
      }
      if (std::memchr(buf, '\n', static_cast<std::size_t>(n)) ||
          std::memchr(buf, '\r', static_cast<std::size_t>(n))) {
        observer.resumed();
        s->resume();
      }
    }
  });
  const devices::JobResult result = s->stream(job, observer);
  done = true;
  watcher.join();
  bar.finish();
  if (simulator) simulator->stop();

  std::signal(SIGTERM, SIG_DFL);
  std::signal(SIGHUP, SIG_DFL);
  if (journal) {
    const bool complete = result.state == devices::JobState::Completed && !observer.journal_error;
    const auto state = complete                                    ? devices::JournalJobState::Done
                       : result.state == devices::JobState::Failed ? devices::JournalJobState::Failed
                                                                   : devices::JournalJobState::Interrupted;
    const std::string why = observer.journal_error
                                ? "the journal could not be written: " + observer.journal_error->message
                            : result.error ? result.error->message
                                           : std::string();
    if (auto r = journal->finish_job(journal_job, state, complete ? result.next_index : result.executed_index,
                                     why);
        !r)
      return report(r.error());
  }

  const double rate =
      result.elapsed_s > 0 ? static_cast<double>(result.acknowledged()) / result.elapsed_s : 0;
  std::cout << fmt::format(
      "{}: {} of {} commands acknowledged, the first {} known to have run (resume index {}), "
      "{:.1f} s, {:.0f} lines/s, {} resend{} asked by the printer, {} lost ok{} recovered\n",
      devices::to_string(result.state), result.next_index, job.program.commands.size(), result.executed_index,
      result.executed_index, result.elapsed_s, rate, result.stats.resends_requested,
      result.stats.resends_requested == 1 ? "" : "s", result.stats.timeouts,
      result.stats.timeouts == 1 ? "" : "s");
  if (result.unknown_command_count > 0) {
    std::cout << fmt::format("the firmware did not know {} command{}:\n", result.unknown_command_count,
                             result.unknown_command_count == 1 ? "" : "s");
    for (const auto& u : result.unknown_commands)
      std::cout << fmt::format("  line {}: {}\n", u.source_line, u.command);
    if (result.unknown_command_count > result.unknown_commands.size())
      std::cout << fmt::format("  ... and {} more\n",
                               result.unknown_command_count - result.unknown_commands.size());
  }
  if (result.cold_extrusion_warnings > 0)
    std::cout << fmt::format("the firmware prevented {} cold extrusion{}\n", result.cold_extrusion_warnings,
                             result.cold_extrusion_warnings == 1 ? "" : "s");
  if (result.state != devices::JobState::Completed && result.executed_index < job.program.commands.size())
    std::cout << fmt::format("resume with: moldcell print {} --resume {} (reheats, homes X Y, returns)\n",
                             opt.job, result.executed_index);
  if (observer.journal_error) return report(*observer.journal_error);
  if (result.state == devices::JobState::Completed) return Ok;
  return report(*result.error);
}

void add_print_command(CLI::App& root, Runner& chosen) {
  auto opt = std::make_shared<PrintOptions>();
  auto* cmd = root.add_subcommand("print", "Stream a G-code file to one printer (or a simulated one)");
  cmd->add_option("job", opt->job, "G-code file")->required()->check(input_file());
  cmd->add_option("--port", opt->port, "Serial device, pty, /dev/serial/by-id/... or tcp://host:port")
      ->check(port_spec());
  cmd->add_flag("--sim", opt->sim, "Print to an in-process simulated printer");
  cmd->add_option("--profile", opt->profile, "Printer profile JSON (baud, buffers, bed)")
      ->check(input_file());
  cmd->add_option("--baud", opt->baud, "Baud rate (overrides the profile)")->check(CLI::Range(1200, 4000000));
  cmd->add_option("--first-line", opt->first_line,
                  "0-based index of the first command to send, nothing before it")
      ->check(whole_at_least(0));
  cmd->add_option(
         "--resume", opt->resume,
         "Resume a stopped print at this command index (the summary's resume index): reheat, home X Y, "
         "return, restore modes, continue")
      ->check(whole_at_least(0));
  cmd->add_option("--transcript", opt->transcript,
                  "Append every line sent and received to this file (flushed per line)")
      ->check(output_file());
  cmd->add_option(
         "--journal", opt->journal,
         "Crash-safe resume point in this journal (SQLite, as `workcell run` keeps): a job a killed print "
         "left unfinished is not printed again from the start")
      ->check(output_file());
  cmd->add_flag("--no-send-ahead", opt->no_send_ahead,
                "One line in flight (no ADVANCED_OK send-ahead, no character counting)");
  cmd->add_option("--comm-timeout", opt->comm_timeout_s,
                  "Seconds without an ok before M105 recovery (default 30)")
      ->check(finite_in(0.1, 86400));
  cmd->add_option("--sim-faults", opt->sim_faults, "Simulator fault spec, e.g. corrupt=0.001,lost_ok=0.0005");
  cmd->add_option("--sim-time-scale", opt->sim_time_scale, "Simulated seconds per wall second (default 1)")
      ->check(finite_in(0.01, 1e6));
  cmd->add_flag("--sim-unpaced", opt->sim_unpaced, "Do not pace the simulator's bytes at the baud rate");
  cmd->add_flag("--sim-no-advanced-ok", opt->sim_no_advanced_ok, "Simulator answers plain ok");
  cmd->add_option("--sim-record", opt->sim_record, "Write the simulator's print record (JSON lines) here")
      ->check(output_file());
  cmd->callback([&chosen, opt] { chosen = [opt] { return run_print(*opt); }; });
}

const CommandRegistration registration{"print", &add_print_command};

}  // namespace
}  // namespace moldcell::app
