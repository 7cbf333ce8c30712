// The serial protocol over a real pty: banner, M115, Marlin's check order, RX drain, duplicates,
// ok pacing with the command queue and planner.

#include <catch2/catch.hpp>

#include "sim_fixture.hpp"

using namespace moldcell;
using namespace moldcell::sim;
using namespace moldcell::sim::test;

TEST_CASE("the printer boots with a banner when the port opens and answers M115", "[sim][pty]") {
  SimFixture sim(fast_params(), false);
  std::vector<std::string> banner;
  REQUIRE(sim.client->wait_for([](const std::string& l) { return l == "start"; }, 10, &banner));
  sim.client->send(0, "M110 N0");
  REQUIRE(sim.client->wait_for([](const std::string& l) { return l == "ok N0 P15 B3"; }, 10, &banner));
  CHECK(count_prefix(banner, "echo:Marlin") == 1);
  sim.client->send(1, "M115");
  std::vector<std::string> reply;
  REQUIRE(sim.client->wait_for([](const std::string& l) { return starts_with(l, "ok"); }, 10, &reply));
  REQUIRE(reply.size() > 3);
  CHECK(starts_with(reply[0], "FIRMWARE_NAME:Marlin"));
  CHECK(reply[0].find("PROTOCOL_VERSION:1.0") != std::string::npos);
  CHECK(reply[0].find("EXTRUDER_COUNT:1") != std::string::npos);
  CHECK(std::count(reply.begin(), reply.end(), "Cap:EMERGENCY_PARSER:1") == 1);
  CHECK(std::count(reply.begin(), reply.end(), "Cap:AUTOREPORT_TEMP:1") == 1);
  CHECK(std::count(reply.begin(), reply.end(), "Cap:ADVANCED_OK:1") == 1);
  CHECK(count_prefix(reply, "area:{full:{min:{x:0.00,y:0.00,z:0.00},max:{x:200.00,y:200.00,z:200.00}}") == 1);
  CHECK(reply.back() == "ok N1 P15 B3");
}

TEST_CASE("the line number is checked before the checksum, and errors ask for a resend", "[sim][pty]") {
  SimFixture sim(fast_params());
  // Wrong number and wrong checksum: Marlin reports the line number.
  sim.client->write_raw("N5 G1 X1*0\n");
  auto lines = sim.sync();
  CHECK(count_prefix(lines, "Error:Line Number is not Last Line Number+1, Last Line: 0") == 1);
  CHECK(count_prefix(lines, "Error:checksum") == 0);
  CHECK(std::count(lines.begin(), lines.end(), "Resend: 1") == 1);
  CHECK(std::count(lines.begin(), lines.end(), "ok N0 P15 B4") == 1);
  // Right number, wrong checksum.
  sim.client->write_raw("N1 G1 X1*0\n");
  lines = sim.sync();
  CHECK(count_prefix(lines, "Error:checksum mismatch, Last Line: 0") == 1);
  CHECK(std::count(lines.begin(), lines.end(), "Resend: 1") == 1);
  // A number without a checksum.
  sim.client->write_raw("N1 G1 X1\n");
  lines = sim.sync();
  CHECK(count_prefix(lines, "Error:No Checksum with line number, Last Line: 0") == 1);
  // A checksum without a number: an error, no resend, no ok.
  sim.client->write_raw("G1 X1*56\n");
  lines = sim.sync();
  CHECK(count_prefix(lines, "Error:No Line Number with checksum") == 1);
  CHECK(count_prefix(lines, "Resend") == 0);
  CHECK(lines.size() == 2);
  // Finally the good line is taken.
  sim.client->send(1, "G1 X1");
  REQUIRE(sim.client->wait_for([](const std::string& l) { return l == "ok N1 P14 B3"; }, 10));
  const auto rec = sim.printer->record();
  CHECK(rec.summary.line_number_errors == 1);
  CHECK(rec.summary.checksum_errors == 1);
  CHECK(rec.summary.missing_checksum_errors == 1);
  CHECK(std::count(rec.commands.begin(), rec.commands.end(), "G1 X1") == 1);
}

TEST_CASE("M110 takes its own N argument as the new last line", "[sim][pty]") {
  SimFixture sim(fast_params());
  sim.client->send(7, "M110 N100");
  REQUIRE(sim.client->wait_for([](const std::string& l) { return starts_with(l, "ok N7"); }, 10));
  sim.client->send(101, "G92 E0");
  REQUIRE(sim.client->wait_for([](const std::string& l) { return starts_with(l, "ok N101"); }, 10));
  CHECK(sim.printer->status().last_line == 101);
}

TEST_CASE("a line numbered last_N or last_N-1 is dropped silently, without an ok", "[sim][pty]") {
  SimFixture sim(fast_params());
  sim.client->send(1, "G92 E0");
  REQUIRE(sim.client->wait_for([](const std::string& l) { return starts_with(l, "ok N1"); }, 10));
  sim.client->send(2, "M107");
  REQUIRE(sim.client->wait_for([](const std::string& l) { return starts_with(l, "ok N2"); }, 10));
  sim.client->send(2, "M107");
  sim.client->send(1, "G92 E0");
  const auto lines = sim.sync();
  CHECK(lines.size() == 1);  // only the M105 answer
  const auto rec = sim.printer->record();
  CHECK(rec.summary.duplicates_dropped == 2);
  CHECK(std::count(rec.commands.begin(), rec.commands.end(), "M107") == 1);
}

TEST_CASE("a line error drains the RX buffer: bytes waiting there are lost, one resend", "[sim][pty]") {
  SimParams p = fast_params();
  SimFixture sim(p);
  // M0 blocks the queue head until M108 (emergency parser); three more fill the 4-slot ring.
  sim.client->send(1, "M0");
  sim.client->send(2, "G92 E0");
  sim.client->send(3, "M107");
  sim.client->send(4, "M107");
  REQUIRE(sim.client->wait_for([](const std::string& l) { return l == "//action:prompt_show"; }, 10));
  // These wait in the RX buffer: a bad line and two good ones behind it, then M108.
  std::string burst = "N5 M107*0\n" + frame(6, "M107") + frame(7, "M107") + "M108\n";
  sim.client->write_raw(burst);
  std::vector<std::string> seen;
  REQUIRE(sim.client->wait_for([](const std::string& l) { return starts_with(l, "Resend:"); }, 10, &seen));
  CHECK(seen.back() == "Resend: 5");
  const auto lines = sim.sync();
  // Lines 6 and 7 were drained with the error: no line-number errors for them.
  CHECK(count_prefix(lines, "Resend:") == 0);
  CHECK(count_prefix(lines, "Error:") == 0);
  const auto rec = sim.printer->record();
  CHECK(rec.summary.checksum_errors == 1);
  CHECK(rec.summary.line_number_errors == 0);
}

TEST_CASE("lines still on the wire after an error each cause another resend (paced link)", "[sim][pty]") {
  SimParams p = fast_params();
  p.pace_baud = true;
  p.printer.baud = 115200;
  SimFixture sim(p);
  std::string burst = frame(1, "G92 E0") + "N2 M107*0\n" + frame(3, "M107") + frame(4, "M107");
  sim.client->write_raw(burst);
  const auto lines = sim.sync();
  CHECK(std::count(lines.begin(), lines.end(), "Resend: 2") == 3);
  CHECK(count_prefix(lines, "Error:checksum mismatch, Last Line: 1") == 1);
  CHECK(count_prefix(lines, "Error:Line Number is not Last Line Number+1, Last Line: 1") == 2);
}

TEST_CASE("oks come as queue slots free: the planner and the command ring fill", "[sim][pty]") {
  SimParams p = fast_params();
  p.time_scale = 0.01;               // long moves: nothing finishes during the test
  p.printer.rx_buffer_bytes = 4096;  // room for the whole burst
  SimFixture sim(p);
  std::string burst;
  for (int i = 1; i <= 30; ++i) burst += frame(i, "G1 X" + std::to_string(i % 2 ? 150 : 50) + " F600");
  sim.client->write_raw(burst);
  std::vector<std::string> oks;
  for (int i = 0; i < 15; ++i) {
    auto l = sim.client->wait_for([](const std::string& s) { return starts_with(s, "ok"); }, 10);
    REQUIRE(l);
    oks.push_back(*l);
  }
  // Each move that entered the planner was acked; P counts the free planner blocks down.
  for (int i = 0; i < 15; ++i)
    CHECK(starts_with(oks[i], "ok N" + std::to_string(i + 1) + " P" + std::to_string(14 - i) + " "));
  const auto st = sim.printer->status();
  CHECK(st.planner_length == 15);
  CHECK(st.queue_length == 4);
  const auto rec = sim.printer->record();
  CHECK(rec.summary.oks_sent == 16);  // 15 moves + the handshake's M110
  CHECK(rec.summary.rx_bytes_dropped == 0);
}

TEST_CASE("without ADVANCED_OK the ok is bare, unknown commands are echoed", "[sim][pty]") {
  SimParams p = fast_params();
  p.advanced_ok = false;
  SimFixture sim(p);
  sim.client->send(1, "G29 P1");
  std::vector<std::string> seen;
  REQUIRE(sim.client->wait_for([](const std::string& l) { return starts_with(l, "ok"); }, 10, &seen));
  CHECK(seen.back() == "ok");
  CHECK(std::count(seen.begin(), seen.end(), "echo:Unknown command: \"G29 P1\"") == 1);
}

TEST_CASE("the RX buffer drops what overflows it when the host sends too much", "[sim][pty]") {
  SimParams p = fast_params();
  p.time_scale = 0.01;
  SimFixture sim(p);
  std::string burst;
  for (int i = 1; i <= 40; ++i) burst += frame(i, "G1 X" + std::to_string(i % 2 ? 150 : 50) + " F600");
  sim.client->write_raw(burst);
  for (int i = 0; i < 15; ++i)
    REQUIRE(sim.client->wait_for([](const std::string& s) { return starts_with(s, "ok"); }, 10));
  // 15 in the planner, 4 in the ring, 128 bytes in RX; the rest fell on the floor.
  for (int i = 0; i < 100 && sim.printer->record().summary.rx_bytes_dropped == 0; ++i)
    sim.client->read_line(0.01);
  CHECK(sim.printer->record().summary.rx_bytes_dropped > 0);
}
