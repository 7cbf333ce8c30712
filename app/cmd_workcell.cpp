// moldcell workcell run|status|sim: several printers from one JSON file, a queue, concurrent
// printing, live status, and a journal that survives the controller being killed.

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <csignal>
#include <cstdio>
#include <iostream>
#include <memory>
#include <mutex>
#include <thread>

#include <unistd.h>

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include <moldcell/devices/transport.hpp>
#include <moldcell/devices/workcell.hpp>
#include <moldcell/sim/simulator.hpp>

#include "common.hpp"

namespace moldcell::app {
namespace {

/// SIGTERM and SIGHUP stop `workcell run` as Ctrl-C does.
std::atomic<bool> g_stop_signal{false};
extern "C" void on_workcell_stop_signal(int) {
  g_stop_signal.store(true);
}

/// Ctrl-C (through TerminalProgress) or a stop signal.
class StopSignals final : public core::Progress {
 public:
  explicit StopSignals(const TerminalProgress& interrupt) : interrupt_(interrupt) {}
  void update(std::string_view, double) override {}
  bool cancelled() const override { return interrupt_.cancelled() || g_stop_signal.load(); }

 private:
  const TerminalProgress& interrupt_;
};

struct WorkcellOptions {
  std::string file;
  std::string on_interrupted = "resume";
  bool json = false;
  // workcell sim; workcell cancel (--printer)
  std::string printer;
  std::string record;
  // workcell cancel
  std::string job;
  std::string reason = "cancelled by the user";
  double wait_s = 60;
};

// A printer's "sim" object: SimParams' scalar fields and dialect, plus "faults" (a spec string)
// and "seed". The simulated machine is the printer's own profile.
core::Result<sim::SimParams> sim_params(const devices::Workcell& cell, const devices::WorkcellPrinter& p) {
  const std::string ctx = fmt::format("{}: printer {}: sim", cell.file.string(), p.name);
  nlohmann::json j = nlohmann::json::parse(p.sim_json);
  sim::SimParams params;
  params.printer = p.profile;
  std::string faults;
  if (j.contains("faults")) {
    if (!j["faults"].is_string())
      return core::fail(core::ErrorCode::Config, ctx + ": \"faults\" must be a string");
    faults = j["faults"].get<std::string>();
    j.erase("faults");
  }
  if (j.contains("seed")) {
    if (!j["seed"].is_number_unsigned())
      return core::fail(core::ErrorCode::Config, ctx + ": \"seed\" must be a whole number >= 0");
    params.seed = j["seed"].get<std::uint64_t>();
    j.erase("seed");
  }
  // `"dialect": {"firmware": "marlin-1.1"}` applies that firmware's preset first.
  if (auto r = sim::read_sim_config(j, params, ctx); !r) return tl::unexpected(r.error());
  auto spec = sim::parse_faults(faults);
  if (!spec) return tl::unexpected(core::Error{spec.error().code, ctx + ": " + spec.error().message});
  params.faults = *spec;
  return params;
}

std::string progress_text(std::size_t next, std::size_t total) {
  return total ? fmt::format("{}/{} ({:.1f}%)", next, total,
                             100.0 * static_cast<double>(next) / static_cast<double>(total))
               : std::string("-");
}

// Live status on a terminal: one line per printer, redrawn in place.
class StatusBoard {
 public:
  StatusBoard(const devices::WorkcellRunner& runner, std::size_t lines)
      : runner_(runner), lines_(lines), tty_(isatty(STDERR_FILENO) != 0) {
    if (tty_) thread_ = std::thread([this] { loop(); });
  }
  ~StatusBoard() { stop(); }
  void stop() {
    {
      std::lock_guard lock(mutex_);
      stopping_ = true;
    }
    wake_.notify_all();
    if (thread_.joinable()) thread_.join();
  }

 private:
  void loop() {
    std::unique_lock lock(mutex_);
    bool drawn = false;
    while (!stopping_) {
      draw(drawn);
      drawn = true;
      wake_.wait_for(lock, std::chrono::milliseconds(500));
    }
    draw(drawn);
  }
  void draw(bool redraw) {
    std::string out;
    if (redraw) out += fmt::format("\x1b[{}A", lines_);
    for (const auto& s : runner_.snapshot()) {
      std::string line =
          fmt::format("{:<12.12} {:<10} {:<16.16} {:<22}", s.printer, s.state, s.job.empty() ? "-" : s.job,
                      s.total ? progress_text(s.next_index, s.total) : "-");
      if (s.hotend_c > 0) line += fmt::format(" {:5.1f}°C/{:4.1f}°C", s.hotend_c, s.bed_c);
      if (s.remaining_s >= 0) line += fmt::format(" {:.0f} s left", s.remaining_s);
      if (!s.message.empty()) line += "  " + s.message;
      out += "\x1b[2K" + line.substr(0, 200) + "\n";
    }
    std::fputs(out.c_str(), stderr);
    std::fflush(stderr);
  }

  const devices::WorkcellRunner& runner_;
  std::size_t lines_;
  bool tty_;
  std::mutex mutex_;
  std::condition_variable wake_;
  bool stopping_ = false;
  std::thread thread_;
};

nlohmann::json job_json(const devices::JournalJob& j) {
  return {{"name", j.name},
          {"gcode", j.gcode},
          {"state", devices::to_string(j.state)},
          {"printer", j.printer},
          {"next_index", j.next_index},
          {"last_line_number", j.last_line_number},
          {"sent_limit", j.sent_limit},
          {"command_count", j.command_count},
          {"attempts", j.attempts},
          {"message", j.message}};
}

void print_report(const devices::WorkcellReport& r, bool json) {
  if (json) {
    nlohmann::json out{{"jobs", nlohmann::json::array()},
                       {"events", nlohmann::json::array()},
                       {"done", r.done},
                       {"failed", r.failed},
                       {"cancelled", r.cancelled},
                       {"queued", r.queued},
                       {"interrupted", r.interrupted},
                       {"running", r.running},
                       {"controller_pid", r.controller_pid}};
    for (const auto& j : r.jobs) out["jobs"].push_back(job_json(j));
    for (const auto& e : r.events)
      out["events"].push_back({{"time", e.time_unix_s},
                               {"job", e.job},
                               {"printer", e.printer},
                               {"kind", e.kind},
                               {"detail", e.detail}});
    std::cout << out.dump(2) << '\n';
    return;
  }
  for (const auto& j : r.jobs) {
    std::cout << fmt::format("{:<16} {:<10} {:<12} {}", j.name, devices::to_string(j.state),
                             j.printer.empty() ? "-" : j.printer,
                             progress_text(j.next_index, j.command_count));
    if (j.state == devices::JournalJobState::Printing && r.controller_pid != 0)
      std::cout << fmt::format("  running (pid {}): command {} acknowledged", r.controller_pid, j.next_index);
    else if (j.state == devices::JournalJobState::Printing)
      std::cout << fmt::format(
          "  interrupted: last acknowledged command {} (line {}), nothing sent from {} on", j.next_index,
          j.last_line_number, j.sent_limit);
    if (!j.message.empty()) std::cout << "  " << j.message;
    // Routine protocol events are counted here and logged (-v shows them live), not warned.
    if (auto st = r.job_stats.find(j.name); st != r.job_stats.end())
      std::cout << fmt::format("  ({} resend{} asked by the printer, {} lost ok{} recovered)",
                               st->second.resends_requested, st->second.resends_requested == 1 ? "" : "s",
                               st->second.timeouts, st->second.timeouts == 1 ? "" : "s");
    std::cout << '\n';
  }
  for (const auto& e : r.events)
    std::cout << fmt::format("  event {} {} {}: {}\n", e.kind, e.job, e.printer.empty() ? "-" : e.printer,
                             e.detail);
  if (r.controller_pid > 0)
    std::cout << fmt::format("controller: running (pid {})\n", r.controller_pid);
  else if (r.controller_pid < 0)
    std::cout << "controller: running (pid unknown)\n";
  std::cout << fmt::format("{} done, {} failed, {} cancelled, {} waiting", r.done, r.failed, r.cancelled,
                           r.queued);
  if (r.running) std::cout << fmt::format(", {} running", r.running);
  if (r.interrupted)
    std::cout << fmt::format(", {} interrupted (resumed or cancelled by the next `workcell run`)",
                             r.interrupted);
  std::cout << '\n';
}

int run_workcell(const WorkcellOptions& o) {
  auto cell = devices::load_workcell(o.file);
  if (!cell) return report(cell.error());
  // In-process simulators for "sim" printers without a port; they stop with the controller.
  std::vector<std::unique_ptr<sim::SimulatedPrinter>> sims;
  for (auto& p : cell->printers) {
    if (p.sim_json.empty() || !p.port.empty()) continue;
    auto params = sim_params(*cell, p);
    if (!params) return report(params.error());
    auto s = sim::SimulatedPrinter::start(*params);
    if (!s) return report(s.error());
    p.port = (*s)->port_path();
    sims.push_back(std::move(*s));
  }
  devices::WorkcellRunParams params;
  params.on_interrupted = o.on_interrupted;
  devices::WorkcellRunner runner(*cell, params);
  // SIGINT, SIGTERM and SIGHUP stop every running job cleanly (drained, heaters off, parked) and
  // leave it interrupted in the journal: the next `workcell run` resumes it.
  TerminalProgress interrupt;
  g_stop_signal = false;
  std::signal(SIGTERM, on_workcell_stop_signal);
  std::signal(SIGHUP, on_workcell_stop_signal);
  StopSignals stop(interrupt);
  StatusBoard board(runner, cell->printers.size());
  auto result = runner.run(stop);
  board.stop();
  std::signal(SIGTERM, SIG_DFL);
  std::signal(SIGHUP, SIG_DFL);
  for (auto& s : sims) s->stop();
  if (!result) return report(result.error());
  print_report(*result, o.json);
  if (!o.json)
    std::cout << fmt::format("journal {}: {} in {}, {}, {:.3f} s in commits\n", cell->journal_path.string(),
                             count(result->journal.acknowledgements, "acknowledgement"),
                             count(result->journal.batches, "batch", "batches"),
                             count(result->journal.reservations, "reservation"), result->journal.commit_s);
  for (const auto& e : result->errors) std::cerr << "moldcell: " << e << '\n';
  if (!result->errors.empty()) return Internal;
  if (stop.cancelled()) return Interrupted;
  if (result->failed > 0) return DeviceFailure;
  if (result->interrupted > 0) {
    std::cerr << "moldcell: " << result->interrupted
              << " job(s) interrupted (see their message); the next `workcell run` resumes them\n";
    return DeviceFailure;
  }
  if (result->queued > 0) {
    std::cerr << "moldcell: " << result->queued
              << " job(s) still waiting: no working printer that fits them is free (see workcell status)\n";
    return DeviceFailure;
  }
  return Ok;
}

int run_status(const WorkcellOptions& o) {
  // Only the journal path and the ports: a finished job whose G-code moved still shows.
  auto info = devices::read_workcell_file_info(o.file);
  if (!info) return report(info.error());
  auto result = devices::read_workcell_status(info->journal_path);
  if (result) print_report(*result, o.json);
  // Who owns each port (one owner per port: a second controller is refused), journal or not.
  if (!o.json)
    for (const auto& [name, port] : info->printers)
      if (auto h = port.empty() ? std::nullopt : devices::port_holder(port))
        std::cout << fmt::format("printer {}: port {} held by pid {}{}{}\n", name, port, h->pid,
                                 h->command.empty() ? "" : ": ", h->command);
  if (!result) return report(result.error());
  return Ok;
}

// Asks the journal for a cancel and, while a controller runs, waits until it has stopped the job.
int run_cancel(const WorkcellOptions& o) {
  auto cell = devices::load_workcell(o.file);
  if (!cell) return report(cell.error());
  auto ticket = devices::request_workcell_cancel(cell->journal_path, o.job, o.printer, o.reason);
  if (!ticket) return report(ticket.error());
  if (ticket->cancelled) {
    std::cout << fmt::format("{}: cancelled before it started\n", ticket->job);
    return Ok;
  }
  if (!ticket->controller_running) {
    std::cout << fmt::format(
        "{}: no controller is running; the next `workcell run` turns the printer's heaters and "
        "motors off instead of resuming it\n",
        ticket->job);
    return Ok;
  }
  const auto until = std::chrono::steady_clock::now() + std::chrono::duration<double>(o.wait_s);
  while (true) {
    auto status = devices::read_workcell_status(cell->journal_path, 0);
    if (!status) return report(status.error());
    for (const auto& j : status->jobs) {
      if (j.name != ticket->job) continue;
      if (j.state == devices::JournalJobState::Queued || j.state == devices::JournalJobState::Printing) break;
      std::cout << fmt::format("{}: {} at command {} of {}{}\n", j.name, devices::to_string(j.state),
                               j.next_index, j.command_count,
                               j.message.empty() ? "" : " (" + j.message + ")");
      return j.state == devices::JournalJobState::Cancelled ? Ok : DeviceFailure;
    }
    if (std::chrono::steady_clock::now() >= until) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
  std::cout << fmt::format("{}: cancel requested; the controller has not stopped it within {:.0f} s\n",
                           ticket->job, o.wait_s);
  return DeviceFailure;
}

// One "sim" printer of the file as a process of its own, its pty linked at the printer's port:
// a simulated printer that outlives the controller (crash-recovery dry runs and tests).
int run_sim_printer(const WorkcellOptions& o) {
  auto cell = devices::load_workcell(o.file);
  if (!cell) return report(cell.error());
  const devices::WorkcellPrinter* printer = nullptr;
  for (const auto& p : cell->printers)
    if (p.name == o.printer) printer = &p;
  if (!printer) return report({core::ErrorCode::InvalidArgument, o.file + ": no printer named " + o.printer});
  if (printer->sim_json.empty() || printer->port.empty())
    return report({core::ErrorCode::InvalidArgument,
                   fmt::format("{}: printer {} needs both \"sim\" and \"port\" (the link path) to run apart",
                               o.file, o.printer)});
  auto params = sim_params(*cell, *printer);
  if (!params) return report(params.error());
  params->link_path = printer->port;
  params->record_path = o.record;
  params->on_port = stdout_line_printer();
  std::unique_ptr<sim::SimulatedPrinter> simulator;
  return run_until_signal(
      [&] {
        auto started = sim::SimulatedPrinter::start(*params);
        if (!started) return report(started.error());
        simulator = std::move(*started);
        return static_cast<int>(Ok);
      },
      [&] { simulator->stop(); });
}

void add_workcell_command(CLI::App& root, Runner& chosen) {
  auto* cmd =
      root.add_subcommand("workcell", "Run several printers from a workcell file, with a crash-safe journal");
  cmd->require_subcommand(1);

  auto run_opts = std::make_shared<WorkcellOptions>();
  auto* run =
      cmd->add_subcommand("run", "Print every queued job on the printers that fit it; resume after a crash");
  run->add_option("file", run_opts->file, "Workcell file (JSON)")->required()->check(input_file());
  run->add_option(
         "--on-interrupted", run_opts->on_interrupted,
         "Jobs the previous controller left streaming: resume (exactly where the printer is, when it can "
         "say) or cancel")
      ->check(CLI::IsMember({"resume", "cancel"}));
  run->add_flag("--json", run_opts->json, "Print the final report as JSON");
  run->callback([&chosen, run_opts] { chosen = [run_opts] { return run_workcell(*run_opts); }; });

  auto status_opts = std::make_shared<WorkcellOptions>();
  auto* status =
      cmd->add_subcommand("status", "Show the journal: every job, the line each printer reached, events");
  status->add_option("file", status_opts->file, "Workcell file (JSON)")->required()->check(input_file());
  status->add_flag("--json", status_opts->json, "Print as JSON");
  status->callback([&chosen, status_opts] { chosen = [status_opts] { return run_status(*status_opts); }; });

  auto cancel_opts = std::make_shared<WorkcellOptions>();
  auto* cancel = cmd->add_subcommand(
      "cancel",
      "Cancel a job (by name, or whatever --printer is printing): the running controller drains it, turns "
      "the heaters and fan off, parks and turns the motors off; it is never resumed or reprinted");
  cancel->add_option("file", cancel_opts->file, "Workcell file (JSON)")->required()->check(input_file());
  cancel->add_option("job", cancel_opts->job, "Job name (as in `workcell status`)");
  cancel->add_option("--printer", cancel_opts->printer, "Cancel the job printing on this printer instead");
  cancel->add_option("--reason", cancel_opts->reason, "Recorded in the journal");
  cancel->add_option("--wait", cancel_opts->wait_s, "How long to wait for the controller to stop it, s")
      ->check(finite_in(0, 3600));
  cancel->callback([&chosen, cancel_opts] { chosen = [cancel_opts] { return run_cancel(*cancel_opts); }; });

  auto sim_opts = std::make_shared<WorkcellOptions>();
  auto* simc =
      cmd->add_subcommand("sim",
                          "Run one \"sim\" printer of the file as a separate process (its pty linked "
                          "at the printer's port) until SIGINT/SIGTERM");
  simc->add_option("file", sim_opts->file, "Workcell file (JSON)")->required()->check(input_file());
  simc->add_option("printer", sim_opts->printer, "Printer name")->required();
  simc->add_option("--record", sim_opts->record, "Write the print record (JSON lines) here on exit")
      ->check(output_file());
  simc->callback([&chosen, sim_opts] { chosen = [sim_opts] { return run_sim_printer(*sim_opts); }; });
}

const CommandRegistration registration{"workcell", &add_workcell_command};

}  // namespace
}  // namespace moldcell::app
