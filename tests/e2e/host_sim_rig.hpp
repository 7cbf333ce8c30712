#pragma once
// A host session connected to a simulated printer over a real pty, and G-code programs whose
// print record can be compared with the file (tests/e2e and bench/stream share it).

#include <memory>
#include <string>
#include <vector>

#include <moldcell/core/error.hpp>
#include <moldcell/devices/printer_session.hpp>
#include <moldcell/sim/simulator.hpp>

namespace moldcell::e2e {

/// `n` commands: heat up (when `heat`; else travel moves only, no extrusion), home, then moves on a square
/// spiral inside a 200 mm bed with 25-30-byte payloads (the reference's realistic line length). No
/// M105/M110/M115/M155/M113/M73, so the host's own commands can be filtered out of the record.
devices::GcodeCommands make_program(std::size_t n, bool heat = true);

/// The host's own commands (M110, M115, M155, M113, M105, M73), which no job here contains.
bool host_command(const std::string& c);

/// The record's commands without the host's own.
std::vector<std::string> job_commands(const sim::PrintRecord& record);

struct RigOptions {
  std::string faults;  ///< sim fault spec
  bool advanced_ok = true;
  /// Host: more than one line in flight (ADVANCED_OK, or character counting without it).
  bool send_ahead = true;
  bool pace_baud = false;
  int baud = 250000;
  /// Simulated seconds per wall second: fast enough that motion never limits an unpaced test.
  double time_scale = 20000;
  sim::Dialect dialect{};
  double comm_timeout_s = 1;  ///< host ok timeout (short: the sim does not sleep)
  double busy_timeout_s = 0.5;
  /// Host: how long the handshake lets late oks of earlier hellos arrive (the unpaced simulator
  /// answers in microseconds).
  double hello_settle_s = 0.05;
  bool use_link = false;  ///< connect through SimParams::link_path (disconnect tests)
  std::uint64_t seed = 7;
  int rx_buffer_bytes = 128;
  int command_buffer_lines = 4;
  /// Host temperature interval (M155 S<n> autoreport, in the simulator's clock). At 20000x a
  /// 1 s autoreport is 20 lines per wall millisecond, which floods a paced link: 0 turns it off.
  double temperature_interval_s = 0.5;
};

struct Rig {
  std::unique_ptr<sim::SimulatedPrinter> sim;
  std::unique_ptr<devices::PrinterSession> host;
  std::string link;  ///< the symlink path when use_link
  ~Rig();
};

/// Starts the simulator and connects a session to it. Errors from either side.
core::Result<std::unique_ptr<Rig>> start_rig(const RigOptions& options);

}  // namespace moldcell::e2e
