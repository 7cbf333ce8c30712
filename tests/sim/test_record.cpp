// The print record equals the program, and the simulated time agrees with an independent
// trapezoidal calculation.

#include <catch2/catch.hpp>

#include <cmath>
#include <csignal>
#include <cstdlib>
#include <fstream>
#include <set>
#include <sstream>

#include <sys/wait.h>
#include <unistd.h>

#include <nlohmann/json.hpp>

#include "example_program.hpp"
#include "reference_motion.hpp"
#include "sim_fixture.hpp"

using namespace moldcell;
using namespace moldcell::sim;
using namespace moldcell::sim::test;

namespace {

std::string read_file(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

struct ExpectedMove {
  double x0, y0, z0, x1, y1, z1, e;
};

/// The extruding moves of a program with absolute XYZ and relative E (as the generator writes).
std::vector<ExpectedMove> expected_moves(const std::vector<std::string>& commands) {
  std::vector<ExpectedMove> out;
  double pos[3] = {0, 0, 0};
  for (const std::string& c : commands) {
    if (c.rfind("G28", 0) == 0) {
      const bool any = c.size() > 3;
      for (int i = 0; i < 3; ++i)
        if (!any || c.find("XYZ"[i]) != std::string::npos) pos[i] = 0;
      continue;
    }
    if (c.rfind("G0 ", 0) != 0 && c.rfind("G1 ", 0) != 0) continue;
    double next[3] = {pos[0], pos[1], pos[2]}, e = 0;
    std::istringstream words(c.substr(3));
    std::string w;
    while (words >> w) {
      const double v = std::strtod(w.c_str() + 1, nullptr);
      if (w[0] == 'X') next[0] = v;
      if (w[0] == 'Y') next[1] = v;
      if (w[0] == 'Z') next[2] = v;
      if (w[0] == 'E') e = v;
    }
    const double len = std::hypot(next[0] - pos[0], next[1] - pos[1], next[2] - pos[2]);
    if (e > 0 && len > 1e-9) out.push_back({pos[0], pos[1], pos[2], next[0], next[1], next[2], e});
    for (int i = 0; i < 3; ++i) pos[i] = next[i];
  }
  return out;
}

std::vector<std::string> job_commands(const PrintRecord& r) {
  std::vector<std::string> out;
  for (const auto& c : r.commands)
    if (c != "M105" && c != "M110 N0") out.push_back(c);
  return out;
}

void check_record_matches(const PrintRecord& rec, const std::vector<std::string>& program) {
  CHECK(job_commands(rec) == program);
  const auto expected = expected_moves(program);
  REQUIRE(rec.moves.size() == expected.size());
  double filament = 0;
  std::set<long> layers;
  for (std::size_t i = 0; i < expected.size(); ++i) {
    const ExpectedMove& e = expected[i];
    const ExtrusionMove& m = rec.moves[i];
    INFO("move " << i);
    CHECK(m.start.x == Approx(e.x0).margin(1e-9));
    CHECK(m.start.y == Approx(e.y0).margin(1e-9));
    CHECK(m.end.x == Approx(e.x1).margin(1e-9));
    CHECK(m.end.y == Approx(e.y1).margin(1e-9));
    CHECK(m.end.z == Approx(e.z1).margin(1e-9));
    CHECK(m.filament_mm == Approx(e.e).margin(1e-9));
    filament += e.e;
    layers.insert(std::lround(e.z1 * 1000));
  }
  CHECK(rec.summary.layer_count == static_cast<int>(layers.size()));
  // The net filament: the extruding moves plus retractions and unretractions.
  double net = filament;
  for (const std::string& c : program)
    if ((c.rfind("G1 E", 0) == 0)) net += std::strtod(c.c_str() + 4, nullptr);
  CHECK(rec.summary.filament_mm == Approx(net).epsilon(1e-6));
}

}  // namespace

TEST_CASE("the bundled example is the generator's output", "[sim][record]") {
  CHECK(read_file(std::string(MOLDCELL_SOURCE_DIR) + "/examples/gcode/ring.gcode") ==
        generate_example_program());
}

TEST_CASE("the print record of the bundled example equals its moves", "[sim][record][pty]") {
  const auto program =
      program_commands(read_file(std::string(MOLDCELL_SOURCE_DIR) + "/examples/gcode/ring.gcode"));
  REQUIRE(program.size() > 500);
  SimParams p = fast_params();
  const auto record_path = std::filesystem::temp_directory_path() /
                           ("moldcell-sim-record-" + std::to_string(::getpid()) + ".jsonl");
  p.record_path = record_path;
  SimFixture sim(p);
  const StreamResult r = stream(*sim.client, program);
  REQUIRE(r.completed);
  sim.printer->stop();
  const PrintRecord rec = sim.printer->record();
  check_record_matches(rec, program);
  CHECK(rec.summary.extents.min.z == Approx(0.3));
  CHECK(rec.summary.extents.max.x == Approx(100 + 17));
  CHECK(rec.summary.checksum_errors == 0);
  CHECK(rec.summary.homing_time_s > 0);
  CHECK(rec.summary.wait_time_s > 0);
  CHECK(rec.summary.print_time_s == Approx(rec.summary.motion_time_s + rec.summary.dwell_time_s +
                                           rec.summary.homing_time_s + rec.summary.wait_time_s));
  // The record file: one JSON object per line, commands, moves, then the summary.
  std::ifstream in(record_path);
  std::string line;
  std::size_t commands = 0, moves = 0, summaries = 0;
  while (std::getline(in, line)) {
    const auto j = nlohmann::json::parse(line);
    commands += j.contains("cmd");
    moves += j.contains("move");
    if (j.contains("summary")) {
      ++summaries;
      CHECK(j["summary"]["layer_count"] == rec.summary.layer_count);
    }
  }
  CHECK(commands == rec.commands.size());
  CHECK(moves == rec.moves.size());
  CHECK(summaries == 1);
  std::filesystem::remove(record_path);
}

TEST_CASE("a generated program of thousands of moves: record equality and trapezoid time",
          "[sim][record][pty][slow]") {
  ExampleProgramParams e;
  e.segments = 90;
  e.layers = 16;
  e.perimeters = 3;
  e.radius_mm = 30;
  const auto program = program_commands(generate_example_program(e));
  SimParams p = fast_params();
  p.time_scale = 2000;
  SimFixture sim(p);
  const StreamResult r = stream(*sim.client, program, {.tickle_s = 0.3, .resend_ok_s = 0.1, .limit_s = 120});
  REQUIRE(r.completed);
  sim.printer->stop();
  const PrintRecord rec = sim.printer->record();
  REQUIRE(rec.moves.size() > 4000);
  check_record_matches(rec, program);
  const double reference = reference_motion_time_s(program, p.printer);
  INFO("simulated " << rec.summary.motion_time_s << " s, reference " << reference << " s");
  CHECK(rec.summary.motion_time_s == Approx(reference).epsilon(0.01));
}

TEST_CASE("simulated time agrees with the reference under other limits and relative moves",
          "[sim][record][pty]") {
  // Short zig-zags (corners at every move), a slow Z axis and low accelerations.
  std::vector<std::string> program = {"M204 P600 T1500", "M83", "G1 Z0.2 F300"};
  for (int i = 0; i < 300; ++i) {
    const double x = 50 + (i % 2 ? 20 : 0) + 0.1 * i, y = 50 + 0.35 * i;
    program.push_back("G1 X" + std::to_string(x) + " Y" + std::to_string(y) + " E0.05 F" +
                      (i % 3 ? "3000" : "1800"));
    if (i % 50 == 49) program.push_back("G1 Z" + std::to_string(0.2 + 0.2 * (i / 50 + 1)) + " E-0.4 F600");
  }
  program.push_back("G91");
  program.push_back("G1 X-10 Y-10 F9000");
  program.push_back("G4 P100");
  program.push_back("G1 Z5 F600");
  SimParams p = fast_params();
  p.printer.jerk_xy_mm_s = 8;
  p.printer.max_accel_x_mm_s2 = 800;
  p.printer.min_extrude_temp_c = 0;  // no heating for this one
  SimFixture sim(p);
  const StreamResult r = stream(*sim.client, program);
  REQUIRE(r.completed);
  sim.printer->stop();
  const auto s = sim.printer->record().summary;
  const double reference = reference_motion_time_s(program, p.printer);
  INFO("simulated " << s.motion_time_s << " s, reference " << reference << " s");
  CHECK(s.motion_time_s == Approx(reference).epsilon(0.01));
  CHECK(s.dwell_time_s == Approx(0.1));
}

namespace {

/// `moldcell sim ARGS...` with its stdout on a pipe; the first line it prints is the pty path.
struct SimProcess {
  pid_t pid = -1;
  int out = -1;
  std::string path;
  explicit SimProcess(std::vector<std::string> args) {
    int fds[2];
    REQUIRE(::pipe(fds) == 0);
    pid = ::fork();
    REQUIRE(pid >= 0);
    if (pid == 0) {
      ::dup2(fds[1], 1);
      ::close(fds[0]);
      std::vector<char*> argv{const_cast<char*>(MOLDCELL_BINARY), const_cast<char*>("sim")};
      for (auto& a : args) argv.push_back(a.data());
      argv.push_back(nullptr);
      ::execv(MOLDCELL_BINARY, argv.data());
      ::_exit(127);
    }
    ::close(fds[1]);
    out = fds[0];
    char c;
    while (::read(out, &c, 1) == 1 && c != '\n') path += c;
  }
  /// SIGTERM; the exit status.
  int stop() {
    ::kill(pid, SIGTERM);
    int status = 0;
    ::waitpid(pid, &status, 0);
    pid = -1;
    return status;
  }
  ~SimProcess() {
    if (pid > 0) stop();
    if (out >= 0) ::close(out);
  }
};

}  // namespace

TEST_CASE("moldcell sim prints the pty path, serves it, and writes the record on SIGTERM",
          "[sim][cli][pty]") {
  const auto record_path =
      std::filesystem::temp_directory_path() / ("moldcell-sim-cli-" + std::to_string(::getpid()) + ".jsonl");
  std::filesystem::remove(record_path);
  SimProcess sim({"--no-pace", "--time-scale", "1000", "--record", record_path.string()});
  REQUIRE(starts_with(sim.path, "/dev/pts/"));
  {
    PtyClient client(sim.path);
    REQUIRE(client.is_open());
    REQUIRE(handshake(client));
    client.send(1, "G92 E0");
    REQUIRE(client.wait_for([](const std::string& l) { return starts_with(l, "ok N1"); }, 10));
  }
  const int status = sim.stop();
  CHECK(WIFEXITED(status));
  CHECK(WEXITSTATUS(status) == 0);
  const std::string record = read_file(record_path.string());
  CHECK(record.find("{\"cmd\":\"G92 E0\"}") != std::string::npos);
  CHECK(record.find("\"summary\"") != std::string::npos);
  std::filesystem::remove(record_path);
}

TEST_CASE("moldcell sim --no-reset-on-open: the board keeps its line counter across host connections",
          "[sim][cli][pty]") {
  SimProcess sim({"--no-pace", "--time-scale", "1000", "--no-reset-on-open"});
  REQUIRE(starts_with(sim.path, "/dev/pts/"));
  {
    PtyClient client(sim.path);
    REQUIRE(client.is_open());
    client.send(0, "M110 N0");  // no banner to wait for: it booted before anyone listened
    REQUIRE(client.wait_for([](const std::string& l) { return starts_with(l, "ok"); }, 10));
    client.send(1, "G92 E0");
    REQUIRE(client.wait_for([](const std::string& l) { return starts_with(l, "ok N1"); }, 10));
  }
  PtyClient again(sim.path);
  REQUIRE(again.is_open());
  // A reboot would have reset the counter to 0 (N2 then gets a line-number error and Resend: 1).
  again.send(2, "G92 E1");
  std::vector<std::string> seen;
  REQUIRE(again.wait_for([](const std::string& l) { return starts_with(l, "ok N2"); }, 10, &seen));
  for (const auto& l : seen) CHECK_FALSE(starts_with(l, "start"));
  const int status = sim.stop();
  CHECK(WIFEXITED(status));
  CHECK(WEXITSTATUS(status) == 0);
}
