#include "host_sim_rig.hpp"

#include <atomic>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <set>

#include <fmt/format.h>
#include <unistd.h>

namespace moldcell::e2e {

devices::GcodeCommands make_program(std::size_t n, bool heat) {
  std::string text;
  std::vector<std::string> head = {"M140 S60", "M104 S205", "M190 S60", "M109 S205",
                                   "G28",      "G90",       "M83",      "G1 Z0.3 F600"};
  if (!heat) head = {"G28", "G90", "M83", "G1 Z0.3 F600"};
  devices::GcodeCommands p;
  for (auto& h : head) {
    if (p.commands.size() == n) break;
    p.commands.push_back(h);
  }
  double z = 0.3;
  std::size_t i = 0;
  while (p.commands.size() < n) {
    // A square spiral around the bed centre; a layer change every 400 moves.
    const double a = static_cast<double>(i % 400) * 0.157;
    const double r = 20 + 60 * static_cast<double>(i % 400) / 400.0;
    const double x = 100 + r * std::cos(a), y = 100 + r * std::sin(a);
    if (i > 0 && i % 400 == 0) {
      z += 0.2;
      p.commands.push_back(fmt::format("G1 Z{:.2f} F600", z));
    } else {
      if (heat)
        p.commands.push_back(
            fmt::format("G1 X{:.3f} Y{:.3f} E{:.5f}", x, y, 0.01 + 0.0001 * static_cast<double>(i % 97)));
      else  // cold: travel moves of the same length, no extrusion
        p.commands.push_back(fmt::format("G1 X{:.3f} Y{:.3f} F{}", x, y, 3000 + 100 * (i % 60)));
    }
    ++i;
  }
  p.source_lines.resize(p.commands.size());
  for (std::size_t k = 0; k < p.source_lines.size(); ++k)
    p.source_lines[k] = static_cast<std::uint32_t>(k + 1);
  return p;
}

bool host_command(const std::string& c) {
  static const std::set<std::string> host_words{"M110", "M115", "M155", "M113", "M105", "M73"};
  return host_words.count(c.substr(0, c.find(' '))) > 0;
}

std::vector<std::string> job_commands(const sim::PrintRecord& record) {
  std::vector<std::string> out;
  for (const auto& c : record.commands)
    if (!host_command(c)) out.push_back(c);
  return out;
}

Rig::~Rig() {
  host.reset();
  if (sim) sim->stop();
}

core::Result<std::unique_ptr<Rig>> start_rig(const RigOptions& o) {
  static std::atomic<int> counter{0};
  auto rig = std::make_unique<Rig>();
  sim::SimParams sp;
  sp.printer.baud = o.baud;
  sp.printer.rx_buffer_bytes = o.rx_buffer_bytes;
  sp.printer.command_buffer_lines = o.command_buffer_lines;
  sp.time_scale = o.time_scale;
  sp.pace_baud = o.pace_baud;
  sp.advanced_ok = o.advanced_ok;
  sp.dialect = o.dialect;
  sp.seed = o.seed;
  if (!o.faults.empty()) {
    auto f = sim::parse_faults(o.faults);
    if (!f) return tl::unexpected(f.error());
    sp.faults = *f;
  }
  if (o.use_link) {
    rig->link = (std::filesystem::temp_directory_path() /
                 fmt::format("moldcell-e2e-{}-{}.tty", ::getpid(), counter.fetch_add(1)))
                    .string();
    sp.link_path = rig->link;
  }
  auto s = sim::SimulatedPrinter::start(sp);
  if (!s) return tl::unexpected(s.error());
  rig->sim = std::move(*s);

  devices::SessionParams hp;
  hp.transport.port = o.use_link ? rig->link : rig->sim->port_path();
  hp.profile = sp.printer;
  hp.protocol.comm_timeout_s = o.comm_timeout_s;
  hp.protocol.send_ahead = o.send_ahead;
  hp.protocol.busy_timeout_s = o.busy_timeout_s;
  hp.protocol.temperature_interval_s = o.temperature_interval_s;
  hp.protocol.long_command_timeout_s = 30;
  hp.handshake_timeout_s = 10;
  hp.hello_interval_s = 0.5;
  hp.hello_settle_s = o.hello_settle_s;
  // Debugging aid: MOLDCELL_E2E_TRANSCRIPT=/tmp/t.log appends every session's wire transcript.
  if (const char* t = std::getenv("MOLDCELL_E2E_TRANSCRIPT")) hp.transcript_path = t;
  auto h = devices::PrinterSession::open(hp);
  if (!h) return tl::unexpected(h.error());
  rig->host = std::move(*h);
  return rig;
}

}  // namespace moldcell::e2e
