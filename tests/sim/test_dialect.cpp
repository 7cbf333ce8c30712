// The marlin-1.1 dialect (stock Marlin 1.1.9 on an 8-bit board) next to the marlin-2.1 default:
// capabilities and unknown commands, RX-flush fragments that execute unchecked, and the time the
// board spends per command.

#include <catch2/catch.hpp>

#include <fmt/format.h>

#include "sim_fixture.hpp"

using namespace moldcell;
using namespace moldcell::sim;
using namespace moldcell::sim::test;

namespace {

SimParams marlin_1_1(bool paced) {
  SimParams p = fast_params();
  REQUIRE(apply_firmware(p, "marlin-1.1"));
  p.pace_baud = paced;
  return p;
}

/// Short moves (0.1-0.2 mm), as in the measurements on the real firmware.
std::vector<std::string> short_moves(int n) {
  std::vector<std::string> out;
  double x = 50, y = 50;
  for (int i = 0; i < n; ++i) {
    x += (i % 2) ? 0.1 : 0.2;
    y += (i % 3) ? 0.1 : -0.1;
    out.push_back(fmt::format("G1 X{:.3f} Y{:.3f} E0.00500 F1800", x, y));
  }
  return out;
}

double wire_lines_per_s(const std::vector<std::string>& commands, int first_n, int baud) {
  double bytes = 0;
  for (std::size_t i = 0; i < commands.size(); ++i)
    bytes += frame(first_n + static_cast<int>(i), commands[i]).size();
  return baud / 10.0 / (bytes / static_cast<double>(commands.size()));
}

/// Lines/s of `commands` numbered from 1 (0 when the stream failed).
double stream_rate(PtyClient& client, const std::vector<std::string>& commands, std::size_t window_bytes) {
  const WindowResult r = stream_window(client, commands, {.window_bytes = window_bytes});
  return r.completed ? r.lines_per_s : 0;
}

}  // namespace

TEST_CASE("the marlin-1.1 preset: firmware name, buffers, no ADVANCED_OK", "[sim][dialect]") {
  SimParams p;
  REQUIRE(apply_firmware(p, "marlin-1.1"));
  CHECK(p.dialect.firmware == "marlin-1.1");
  CHECK_FALSE(p.advanced_ok);
  CHECK(p.printer.rx_buffer_bytes == 128);
  CHECK(p.printer.command_buffer_lines == 4);
  CHECK(p.printer.baud == 250000);
  CHECK_FALSE(p.dialect.checksum_requires_line_number);
  CHECK(p.dialect.move_cpu_s > 0);
  // The default stays the acceptance firmware.
  SimParams q;
  REQUIRE(apply_firmware(q, "marlin-2.1"));
  CHECK(q.dialect.checksum_requires_line_number);
  CHECK(q.advanced_ok);
  CHECK(q.dialect.command_cpu_s == 0);
  auto bad = dialect_preset("marlin-3");
  REQUIRE_FALSE(bad);
  CHECK(bad.error().code == core::ErrorCode::Config);
  // A sim config selects it; the other keys override the preset.
  SimParams r;
  REQUIRE(read_sim_config(nlohmann::json::parse(R"({"dialect": {"firmware": "marlin-1.1", "m73": true}})"), r,
                          "t"));
  CHECK(r.dialect.firmware == "marlin-1.1");
  CHECK(r.dialect.m73);
  CHECK_FALSE(r.dialect.g21);
  CHECK_FALSE(r.advanced_ok);
  SimParams s;
  CHECK_FALSE(read_sim_config(nlohmann::json::parse(R"({"dialect": {"firmware": "repetier"}})"), s, "t"));
}

TEST_CASE("marlin-1.1: no Cap:PROGRESS, M73 G20 G21 unknown, off-bed moves clamped, cold extrusion refused",
          "[sim][dialect][pty]") {
  SimFixture sim(marlin_1_1(false));
  sim.client->send(1, "M115");
  std::vector<std::string> seen;
  REQUIRE(sim.client->wait_for([](const std::string& l) { return l == "ok"; }, 10, &seen));
  REQUIRE_FALSE(seen.empty());
  CHECK(starts_with(seen[0], "FIRMWARE_NAME:Marlin 1.1.9"));
  CHECK(count_prefix(seen, "Cap:PROGRESS") == 0);
  CHECK(count_prefix(seen, "Cap:ADVANCED_OK:0") == 1);
  CHECK(count_prefix(seen, "Cap:EMERGENCY_PARSER:0") == 1);
  const char* unknown[] = {"M73 P0", "G20", "G21"};
  for (int i = 0; i < 3; ++i) {
    sim.client->send(2 + i, unknown[i]);
    std::vector<std::string> reply;
    REQUIRE(sim.client->wait_for([](const std::string& l) { return l == "ok"; }, 10, &reply));
    CHECK(std::count(reply.begin(), reply.end(), fmt::format("echo:Unknown command: \"{}\"", unknown[i])) ==
          1);
  }
  sim.client->send(5, "G1 X500 Y-20 F6000");
  std::vector<std::string> moved;
  REQUIRE(sim.client->wait_for([](const std::string& l) { return l == "ok"; }, 10, &moved));
  CHECK(moved.size() == 1);  // silently
  sim.client->send(6, "G1 X10 E5");
  std::vector<std::string> cold;
  REQUIRE(sim.client->wait_for([](const std::string& l) { return l == "ok"; }, 10, &cold));
  CHECK(std::count(cold.begin(), cold.end(), "echo: cold extrusion prevented") == 1);
  const auto rec = sim.printer->record();
  CHECK(rec.summary.unknown_commands == 3);
  CHECK(rec.summary.clamped_moves == 1);
  CHECK(rec.summary.cold_extrusions_prevented == 1);
  CHECK(rec.fragments.empty());
}

TEST_CASE("marlin-2.1 keeps Cap:PROGRESS:0, M73 and G21", "[sim][dialect][pty]") {
  SimFixture sim(fast_params());
  sim.client->send(1, "M115");
  std::vector<std::string> seen;
  REQUIRE(sim.client->wait_for([](const std::string& l) { return starts_with(l, "ok N1"); }, 10, &seen));
  CHECK(starts_with(seen[0], "FIRMWARE_NAME:Marlin 2.1"));
  CHECK(std::count(seen.begin(), seen.end(), "Cap:PROGRESS:0") == 1);
  sim.client->send(2, "M73 P10");
  sim.client->send(3, "G21");
  std::vector<std::string> more;
  REQUIRE(sim.client->wait_for([](const std::string& l) { return starts_with(l, "ok N3"); }, 10, &more));
  CHECK(count_prefix(more, "echo:Unknown") == 0);
}

TEST_CASE("marlin-1.1: after an RX flush the rest of a line on the wire runs unchecked, and is recorded",
          "[sim][dialect][pty]") {
  // At 250000 baud (40 us a byte) N1's 1 ms of CPU time lets N2 (a bad checksum) and the head of
  // N3 pile up in the RX buffer; the error on N2 flushes it about 16 bytes into N3, whose rest
  // arrives without its N and is executed: spaces then a move, or the tail of a move.
  SECTION("a fragment that moves, on the wall's link and on one 10x faster") {
    SimParams p = marlin_1_1(true);
    p.link_time_scale = GENERATE(1.0, 10.0);
    SimFixture sim(p);
    sim.client->write_raw(frame(1, "M106 S100") + "N2 G1 X5*0\n" +
                          frame(3, std::string(23, ' ') + "G1 X20 Y30"));
    const auto lines = sim.sync();
    CHECK(count_prefix(lines, "Error:checksum mismatch, Last Line: 1") == 1);
    CHECK(std::count(lines.begin(), lines.end(), "Resend: 2") == 1);
    const auto rec = sim.printer->record();
    REQUIRE(rec.fragments == std::vector<std::string>{"G1 X20 Y30"});
    CHECK(rec.summary.fragments_executed == 1);
    CHECK(rec.summary.rx_flushes == 1);
    CHECK(std::count(rec.commands.begin(), rec.commands.end(), "G1 X20 Y30") == 1);
    CHECK(sim.printer->status().position.x == 20);
    CHECK(sim.printer->status().position.y == 30);
    CHECK(sim.printer->status().last_line == 1);
  }
  SECTION("a fragment that is an unknown command") {
    SimFixture sim(marlin_1_1(true));
    const std::string n3 = "G1 X20 Y30 E0.03329 F1800";
    sim.client->write_raw(frame(1, "M106 S100") + "N2 G1 X5*0\n" + frame(3, n3));
    const auto lines = sim.sync();
    const auto rec = sim.printer->record();
    REQUIRE(rec.fragments.size() == 1);
    const std::string& f = rec.fragments[0];
    CHECK_FALSE(f.empty());
    CHECK(n3.size() > f.size());
    CHECK(n3.compare(n3.size() - f.size(), f.size(), f) == 0);
    CHECK(std::count(lines.begin(), lines.end(), "echo:Unknown command: \"" + f + "\"") == 1);
    CHECK(sim.printer->status().position.x == 0);
    // It ran nothing: kept apart from the commands, counted as refused.
    CHECK(std::count(rec.commands.begin(), rec.commands.end(), f) == 0);
    CHECK(rec.summary.fragments_refused == 1);
    CHECK(rec.summary.fragments_executed == 0);
  }
  SECTION("marlin-2.1 refuses the same tail (checksum without line number)") {
    SimParams p = fast_params();
    SimFixture sim(p);
    sim.client->write_raw("    G1 X20 Y30*12\n");
    const auto lines = sim.sync();
    CHECK(count_prefix(lines, "Error:No Line Number with checksum") == 1);
    CHECK(sim.printer->record().fragments.empty());
  }
}

TEST_CASE(
    "marlin-1.1 spends an 8-bit board's time per command: ~118 lines/s one at a time, ~150 with "
    "send-ahead at 250000 baud",
    "[sim][dialect][pty]") {
  const auto moves = short_moves(300);
  const double wire = wire_lines_per_s(moves, 1, 250000);
  double ping = 0, ahead = 0;
  {
    SimFixture sim(marlin_1_1(true));
    ping = stream_rate(*sim.client, moves, 0);
  }
  {
    SimFixture sim(marlin_1_1(true));
    ahead = stream_rate(*sim.client, moves, 127);
  }
  INFO(fmt::format("ping-pong {:.0f} lines/s, send-ahead {:.0f} lines/s, wire {:.0f} lines/s", ping, ahead,
                   wire));
  CHECK(ping > 90);
  CHECK(ping < 135);
  CHECK(ping < 0.3 * wire);
  CHECK(ahead > 130);
  CHECK(ahead < 170);
  // The acceptance firmware answers ping-pong close to the wire.
  SimParams p = fast_params();
  p.pace_baud = true;
  p.printer.baud = 250000;
  SimFixture fast(p);
  const double fast_ping = stream_rate(*fast.client, moves, 0);
  INFO(fmt::format("marlin-2.1 ping-pong {:.0f} lines/s", fast_ping));
  CHECK(fast_ping > 1.5 * ping);
}

TEST_CASE("marlin-1.1 with 1 corrupted line in 1,000: a careful host gets no fragment and an exact record",
          "[sim][dialect][pty]") {
  // The paced link and the board's CPU at 20x the wall: the same byte-against-CPU timeline as
  // the real board, in seconds.
  SimParams p = marlin_1_1(true);
  p.link_time_scale = 20;
  p.time_scale = 1e5;
  p.faults = *parse_faults("corrupt=0.000025");  // per byte: ~1 line in 1,000 of ~40 bytes
  p.seed = 11;
  SimFixture sim(p);
  const auto moves = short_moves(5000);
  const WindowResult r =
      stream_window(*sim.client, moves, {.window_bytes = 127, .timeout_s = 5, .resend_quiet_s = 0.005});
  INFO(fmt::format("{} resends, {:.0f} lines/s", r.resends, r.lines_per_s));
  REQUIRE(r.completed);
  const auto rec = sim.printer->record();
  CHECK(rec.summary.checksum_errors >= 2);
  CHECK(r.resends >= 2);
  CHECK(rec.fragments.empty());
  CHECK(rec.summary.fragments_executed == 0);
  std::vector<std::string> job(rec.commands.begin() + 1, rec.commands.end());  // without the M110
  CHECK(job == moves);
}
