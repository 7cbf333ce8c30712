// moldcell print JOB.gcode --port PATH | --sim: stream one G-code file to one printer.
// With --sim an in-process simulated printer (the sim library) is started on a pty and the job
// goes to it through exactly the same serial code as to a real one.

#include <atomic>
#include <chrono>
#include <iostream>
#include <thread>

#include <fmt/format.h>

#include <moldcell/core/log.hpp>
#include <moldcell/core/profiles.hpp>
#include <moldcell/devices/printer_session.hpp>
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
  std::string transcript;
  bool no_send_ahead = false;
  double comm_timeout_s = 30;
  std::string sim_faults;
  double sim_time_scale = 1;
  bool sim_unpaced = false;
  bool sim_no_advanced_ok = false;
  std::string sim_record;
};

/// Draws the bar and remembers the last progress for the summary.
class CliObserver final : public devices::JobObserver {
 public:
  explicit CliObserver(TerminalProgress& bar) : bar_(bar) {}
  void on_progress(const devices::JobProgress& p) override {
    last = p;
    bar_.update("print", p.fraction);
  }
  void on_state(devices::SessionState s) override {
    if (s == devices::SessionState::Paused || s == devices::SessionState::Cancelling)
      core::logger("devices")->warn("printer {}", devices::to_string(s));
  }
  devices::JobProgress last;

 private:
  TerminalProgress& bar_;
};

int run_print(const PrintOptions& opt) {
  if (opt.sim == !opt.port.empty()) return report({core::ErrorCode::InvalidArgument, "give exactly one of --port PATH and --sim"});
  auto program = devices::load_gcode_commands(opt.job);
  if (!program) return report(program.error());
  if (opt.first_line > program->commands.size())
    return report({core::ErrorCode::InvalidArgument,
                   fmt::format("--first-line {} is beyond the {} commands of {}", opt.first_line,
                               program->commands.size(), opt.job)});

  core::PrinterProfile profile;
  if (!opt.profile.empty()) {
    auto p = core::load_printer_profile(opt.profile);
    if (!p) return report(p.error());
    profile = *p;
  }
  if (opt.baud > 0) profile.baud = opt.baud;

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

  auto session = devices::PrinterSession::open(params);
  if (!session) return report(session.error());
  const auto fw = (*session)->firmware();
  std::cerr << fmt::format("connected to {} on {} ({} baud{})\n", fw.firmware_name.empty() ? "a printer" : fw.firmware_name,
                           opt.sim ? "a simulated printer" : opt.port, profile.baud,
                           fw.advanced_ok && !opt.no_send_ahead ? ", send-ahead" : "");

  TerminalProgress bar;
  CliObserver observer(bar);
  devices::JobParams job;
  job.program = std::move(*program);
  job.first_line = opt.first_line;
  job.name = opt.job;

  // SIGINT (through TerminalProgress) becomes a clean cancel: heaters off, parked.
  std::atomic<bool> done{false};
  devices::PrinterSession* s = session->get();
  std::thread watcher([&] {
    while (!done.load()) {
      if (bar.cancelled()) {
        s->cancel();
        return;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(100));
    }
  });
  const devices::JobResult result = s->stream(job, observer);
  done = true;
  watcher.join();
  bar.finish();
  if (simulator) simulator->stop();

  const double rate = result.elapsed_s > 0 ? static_cast<double>(result.acknowledged()) / result.elapsed_s : 0;
  std::cout << fmt::format("{}: {} of {} commands acknowledged (resume index {}), {:.1f} s, {:.0f} lines/s, "
                           "{} resends, {} timeouts\n",
                           devices::to_string(result.state), result.next_index, job.program.commands.size(),
                           result.next_index, result.elapsed_s, rate, result.stats.resends_requested,
                           result.stats.timeouts);
  if (result.state == devices::JobState::Completed) return Ok;
  return report(*result.error);
}

void add_print_command(CLI::App& root, Runner& chosen) {
  auto opt = std::make_shared<PrintOptions>();
  auto* cmd = root.add_subcommand("print", "Stream a G-code file to one printer (or a simulated one)");
  cmd->add_option("job", opt->job, "G-code file")->required()->check(CLI::ExistingFile);
  cmd->add_option("--port", opt->port, "Serial device, pty, /dev/serial/by-id/... or tcp://host:port");
  cmd->add_flag("--sim", opt->sim, "Print to an in-process simulated printer");
  cmd->add_option("--profile", opt->profile, "Printer profile JSON (baud, buffers, bed)");
  cmd->add_option("--baud", opt->baud, "Baud rate (overrides the profile)");
  cmd->add_option("--first-line", opt->first_line, "Resume: 0-based index of the first command to send");
  cmd->add_option("--transcript", opt->transcript, "Append every line sent and received to this file");
  cmd->add_flag("--no-send-ahead", opt->no_send_ahead, "One line in flight even when ADVANCED_OK is offered");
  cmd->add_option("--comm-timeout", opt->comm_timeout_s, "Seconds without an ok before M105 recovery (default 30)");
  cmd->add_option("--sim-faults", opt->sim_faults, "Simulator fault spec, e.g. corrupt=0.001,lost_ok=0.0005");
  cmd->add_option("--sim-time-scale", opt->sim_time_scale, "Simulated seconds per wall second (default 1)");
  cmd->add_flag("--sim-unpaced", opt->sim_unpaced, "Do not pace the simulator's bytes at the baud rate");
  cmd->add_flag("--sim-no-advanced-ok", opt->sim_no_advanced_ok, "Simulator answers plain ok");
  cmd->add_option("--sim-record", opt->sim_record, "Write the simulator's print record (JSON lines) here");
  cmd->callback([&chosen, opt] { chosen = [opt] { return run_print(*opt); }; });
}

const CommandRegistration registration{"print", &add_print_command};

}  // namespace
}  // namespace moldcell::app
