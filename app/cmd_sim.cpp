// moldcell sim: a simulated Marlin 2 printer on a pty, until SIGINT/SIGTERM.

#include <iostream>
#include <memory>

#include <fmt/format.h>

#include <moldcell/core/profiles.hpp>
#include <moldcell/sim/simulator.hpp>

#include "common.hpp"

namespace moldcell::app {
namespace {

struct SimOptions {
  std::string printer;
  std::string dialect = "marlin-2.1";
  std::string faults;
  double time_scale = 1;
  int baud = 0;
  bool no_advanced_ok = false;
  bool no_pace = false;
  bool no_reset_on_open = false;
  std::string link;
  std::string record;
  std::uint64_t seed = 1;
};

int run_sim(const SimOptions& o) {
  sim::SimParams params;
  if (!o.printer.empty()) {
    auto profile = core::load_printer_profile(o.printer);
    if (!profile) return report(profile.error());
    params.printer = *profile;
  }
  // The firmware first: --baud and --no-advanced-ok override what it implies.
  if (auto r = sim::apply_firmware(params, o.dialect); !r) return report(r.error());
  auto faults = sim::parse_faults(o.faults);
  if (!faults) return report(faults.error());
  params.faults = *faults;
  params.time_scale = o.time_scale;
  if (o.baud > 0) params.printer.baud = o.baud;
  if (o.no_advanced_ok) params.advanced_ok = false;
  params.pace_baud = !o.no_pace;
  params.link_path = o.link;
  params.record_path = o.record;
  params.seed = o.seed;
  if (o.no_reset_on_open) params.dialect.reset_on_open = false;
  // The path goes to stdout, one line each time a pty appears (again after a disconnect fault).
  params.on_port = stdout_line_printer();

  std::unique_ptr<sim::SimulatedPrinter> printer;
  const int rc = run_until_signal(
      [&] {
        auto started = sim::SimulatedPrinter::start(params);
        if (!started) return report(started.error());
        printer = std::move(*started);
        return static_cast<int>(Ok);
      },
      [&] { printer->stop(); });
  if (rc != Ok) return rc;
  const sim::SimSummary s = printer->record().summary;
  std::cerr << fmt::format(
      "sim: {} lines received, {} commands, {} line-number / {} checksum errors, {} resends, {} faults; "
      "{} fragments executed, {} refused; print time {:.1f} s (motion {:.1f} s), filament {:.1f} mm, {} "
      "layers\n",
      s.lines_received, s.commands_executed, s.line_number_errors, s.checksum_errors, s.resends_sent,
      [&] {
        std::uint64_t n = 0;
        for (const auto& [k, v] : s.faults_injected) n += v;
        return n;
      }(),
      s.fragments_executed, s.fragments_refused, s.print_time_s, s.motion_time_s, s.filament_mm,
      s.layer_count);
  return Ok;
}

void add_sim_command(CLI::App& root, Runner& chosen) {
  auto opts = std::make_shared<SimOptions>();
  auto* cmd = root.add_subcommand("sim", "Run a simulated Marlin printer on a pty (prints the pty path)");
  cmd->add_option("--printer", opts->printer, "Printer profile JSON (configs/printers/*.json)")
      ->check(input_file());
  cmd->add_option(
         "--dialect", opts->dialect,
         "Firmware imitated: marlin-2.1 (default) or marlin-1.1 (stock 1.1.9 on an 8-bit board: 128-byte RX, "
         "BUFSIZE 4, no ADVANCED_OK, 250000 baud, flushed-line fragments executed, AVR command times)")
      ->check(CLI::IsMember(sim::dialect_names()));
  cmd->add_option(
      "--faults", opts->faults,
      "Fault plan, e.g. corrupt=0.001,lost_ok=0.0005,stall@5000:3,disconnect@20000 "
      "(names: corrupt rx_overflow drop_line lost_ok resend resend_old resend_current rerequest stall "
      "awol disconnect reset thermal_runaway stop glue noise garbage bad_counters wait)");
  cmd->add_option("--time-scale", opts->time_scale, "Simulated seconds per wall second")
      ->check(finite_in(0.01, 1e6));
  cmd->add_option("--baud", opts->baud, "Baud rate (default: the profile's)")
      ->check(CLI::Range(1200, 4000000));
  cmd->add_flag("--no-advanced-ok", opts->no_advanced_ok, "Plain 'ok' replies instead of ADVANCED_OK");
  cmd->add_flag("--no-pace", opts->no_pace, "Do not pace bytes at the baud rate");
  cmd->add_flag(
      "--no-reset-on-open", opts->no_reset_on_open,
      "A board that does not reboot when the port opens (native USB): it boots at start and keeps its "
      "state across host connections");
  cmd->add_option(
      "--link", opts->link,
      "Keep a symlink here pointing at the current pty (like /dev/serial/by-id); the path must not exist "
      "(nothing there is ever replaced)");
  cmd->add_option("--record", opts->record,
                  "Write the print record (JSON lines) here on exit (its folder must exist)")
      ->check(output_file());
  cmd->add_option("--seed", opts->seed, "Seed of the fault generator");
  cmd->callback([&chosen, opts] { chosen = [opts] { return run_sim(*opts); }; });
}

const CommandRegistration registration{"sim", &add_sim_command};

}  // namespace
}  // namespace moldcell::app
