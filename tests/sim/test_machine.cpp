// The machine model over the pty: heating waits, cold extrusion, bed limits, homing, M112,
// time scale.

#include <catch2/catch.hpp>

#include <cstdlib>

#include "sim_fixture.hpp"

using namespace moldcell;
using namespace moldcell::sim;
using namespace moldcell::sim::test;

namespace {
double field(const std::string& line, const std::string& key) {
  const std::size_t at = line.find(key);
  REQUIRE(at != std::string::npos);
  return std::strtod(line.c_str() + at + key.size(), nullptr);
}
}  // namespace

TEST_CASE("M109 reports the temperature every second while it heats, then acks", "[sim][machine]") {
  SimParams p = fast_params();
  p.time_scale = 100;
  SimFixture sim(p);
  sim.client->send(1, "M109 S200");
  std::vector<std::string> seen;
  REQUIRE(sim.client->wait_for([](const std::string& l) { return starts_with(l, "ok N1"); }, 30, &seen));
  std::vector<double> temps;
  for (const auto& l : seen)
    if (starts_with(l, " T:") || starts_with(l, "T:")) temps.push_back(field(l, "T:"));
  // τ = 40 s from 22 °C to within 1 °C of 200 °C is ~207 s, plus 10 s residency.
  CHECK(temps.size() > 150);
  CHECK(std::is_sorted(temps.begin(), temps.end()));
  CHECK(temps.back() > 198);
  CHECK(count_prefix(seen, "echo:busy: processing") > 50);
  CHECK(std::count_if(seen.begin(), seen.end(),
                      [](const std::string& l) { return l.find("W:?") != std::string::npos; }) > 100);
  const auto st = sim.printer->status();
  CHECK(st.hotend_target_c == 200);
  CHECK(st.hotend_c == Approx(200).margin(1));
  const auto s = sim.printer->record().summary;
  CHECK(s.wait_time_s == Approx(40 * std::log(178.0) + 10).epsilon(0.02));
}

TEST_CASE("M105 and M155 report temperatures, M190 heats the bed", "[sim][machine]") {
  SimParams p = fast_params();
  p.time_scale = 1000;
  SimFixture sim(p);
  sim.client->send(1, "M140 S60");
  REQUIRE(sim.client->wait_for([](const std::string& l) { return starts_with(l, "ok N1"); }, 10));
  sim.client->send(2, "M190 S60");
  REQUIRE(sim.client->wait_for([](const std::string& l) { return starts_with(l, "ok N2"); }, 60));
  const auto lines = sim.sync();
  CHECK(field(lines.back(), "B:") == Approx(60).margin(1));
  CHECK(field(lines.back(), "/") == 0);  // hot end target
  sim.client->send(3, "M155 S1");
  REQUIRE(sim.client->wait_for([](const std::string& l) { return starts_with(l, "ok N3"); }, 10));
  std::vector<std::string> seen;
  for (int i = 0; i < 3; ++i)
    REQUIRE(sim.client->wait_for([](const std::string& l) { return starts_with(l, " T:"); }, 10, &seen));
  CHECK(count_prefix(seen, "ok") == 0);
}

TEST_CASE("cold extrusion is refused but the head still moves", "[sim][machine]") {
  SimFixture sim(fast_params());
  sim.client->send(1, "G1 X10 Y10 E5 F3000");
  std::vector<std::string> seen;
  REQUIRE(sim.client->wait_for([](const std::string& l) { return starts_with(l, "ok N1"); }, 10, &seen));
  CHECK(std::count(seen.begin(), seen.end(), "echo: cold extrusion prevented") == 1);
  sim.client->send(2, "M400");
  REQUIRE(sim.client->wait_for([](const std::string& l) { return starts_with(l, "ok N2"); }, 10));
  const auto rec = sim.printer->record();
  CHECK(rec.moves.empty());
  CHECK(rec.summary.cold_extrusions_prevented == 1);
  CHECK(rec.summary.filament_mm == 0);
  CHECK(sim.printer->status().position.x == 10);
}

TEST_CASE("software endstops clamp moves to the bed, M114 reports the position", "[sim][machine]") {
  SimParams p = fast_params();
  p.printer.bed_x_mm = 180;
  SimFixture sim(p);
  sim.client->send(1, "G1 X500 Y-20 Z5 F6000");
  REQUIRE(sim.client->wait_for([](const std::string& l) { return starts_with(l, "ok N1"); }, 10));
  sim.client->send(2, "M114");
  std::vector<std::string> seen;
  REQUIRE(sim.client->wait_for([](const std::string& l) { return starts_with(l, "ok N2"); }, 10, &seen));
  CHECK(count_prefix(seen, "X:180.00 Y:0.00 Z:5.00 E:0.00 Count X:14400 Y:0 Z:2000") == 1);
  CHECK(sim.printer->record().summary.clamped_moves == 1);
  // Homing takes the axes back to 0 and takes time.
  sim.client->send(3, "G28");
  REQUIRE(sim.client->wait_for([](const std::string& l) { return starts_with(l, "ok N3"); }, 10));
  CHECK(sim.printer->status().position.x == 0);
  CHECK(sim.printer->status().position.z == 0);
  CHECK(sim.printer->record().summary.homing_time_s > 180.0 / 50);
}

TEST_CASE("M112 halts the printer, it answers nothing until it is reset by reopening", "[sim][machine]") {
  SimFixture sim(fast_params());
  sim.client->send(1, "M109 S200");  // blocks the queue: only the emergency parser sees M112
  sim.client->write_raw("M112\n");
  REQUIRE(sim.client->wait_for(
      [](const std::string& l) { return l == "Error:Printer halted. kill() called!"; }, 10));
  sim.client->send(2, "M105");
  sim.client->write_raw("M105\n");
  CHECK_FALSE(sim.client->wait_for([](const std::string& l) { return starts_with(l, "ok"); }, 0.3));
  CHECK(sim.printer->status().killed);
  // Reopening the port resets the board (DTR): banner, then it works again.
  sim.reopen();
  REQUIRE(handshake(*sim.client));
  CHECK_FALSE(sim.printer->status().killed);
  CHECK(sim.printer->record().summary.resets == 1);
}

TEST_CASE("time scale: simulated dwell and motion run faster than the wall", "[sim][machine]") {
  SimParams p = fast_params();
  p.time_scale = 10000;
  SimFixture sim(p);
  sim.client->send(1, "G4 S300");
  sim.client->send(2, "G1 X200 F60");  // 200 s at 1 mm/s
  sim.client->send(3, "M400");
  REQUIRE(sim.client->wait_for([](const std::string& l) { return starts_with(l, "ok N3"); }, 20));
  const auto s = sim.printer->record().summary;
  CHECK(s.dwell_time_s == 300);
  CHECK(s.motion_time_s == Approx(200).epsilon(0.01));
  CHECK(sim.printer->status().sim_time_s > 500);
}
