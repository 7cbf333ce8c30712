// moldcell workcell run|status|sim: several printers from one JSON file, a queue, concurrent
// printing, live status, and a journal that survives the controller being killed.

#include <chrono>
#include <iostream>
#include <memory>
#include <thread>

#include <unistd.h>

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include <moldcell/devices/transport.hpp>
#include <moldcell/devices/workcell.hpp>
#include <moldcell/sim/simulator.hpp>

#include "common.hpp"
#include "run_workcell.hpp"

namespace moldcell::app {
namespace {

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

int run_workcell(const WorkcellOptions& o) {
  auto cell = devices::load_workcell(o.file);
  if (!cell) return report(cell.error());
  DriveOptions drive;
  drive.run.on_interrupted = o.on_interrupted;
  auto outcome = drive_workcell(*cell, drive);
  if (!outcome) return report(outcome.error());
  const auto& result = outcome->report;
  print_report(result, o.json);
  if (!o.json)
    std::cout << fmt::format("journal {}: {} in {}, {}, {:.3f} s in commits\n", cell->journal_path.string(),
                             count(result.journal.acknowledgements, "acknowledgement"),
                             count(result.journal.batches, "batch", "batches"),
                             count(result.journal.reservations, "reservation"), result.journal.commit_s);
  return drive_exit_code(*outcome, "`workcell run`");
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
