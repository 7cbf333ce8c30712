// The workcell controller killed with SIGKILL in the middle of a 3-printer job, then restarted.
//
// Three simulated printers run as processes of their own (`moldcell workcell sim`), so they outlive
// the controller, as real printers do. The test checks the recovery policy of workcell.hpp exactly:
//  * after the kill, the journal brackets what each printer holds: every command it counts as
//    acknowledged is in the simulator's record, and the record holds nothing at or above the
//    journal's sent_limit;
//  * the restarted controller learns from each printer exactly how many commands it holds
//    ("recovered" event) and resumes there;
//  * at the end each simulator's record holds the job's commands exactly once, in order.

#include <catch2/catch.hpp>

#include <chrono>
#include <csignal>
#include <cstring>
#include <fstream>
#include <map>
#include <thread>

#include <fcntl.h>
#include <sys/wait.h>
#include <unistd.h>

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include <moldcell/devices/print_job.hpp>
#include <moldcell/devices/workcell.hpp>

#include "../devices/temp_dir.hpp"
#include "child_process.hpp"
#include "host_sim_rig.hpp"

using namespace moldcell;
using moldcell::e2e::host_command;
using moldcell::e2e::slurp;
using moldcell::e2e::spawn;
using moldcell::e2e::wait_exit;

namespace {

// A distinct command on every line, so any loss, repeat or reordering shows.
std::string make_job(int moves) {
  std::string g = "; generated for the workcell crash test\n; filament_type = PLA\n; nozzle_diameter = 0.4\n";
  g += "M104 S210\nM140 S60\nG28\nM109 S210\nG90\nM83\nG1 Z0.2 F3000\n";
  for (int i = 0; i < moves; ++i) {
    const double x = 20 + (i % 160) + 0.001 * i;
    const double y = 20 + (i / 160) % 160 + (i % 2) * 0.5;
    g += fmt::format("G1 X{:.3f} Y{:.3f} E0.02 F2400\n", x, y);
  }
  g += "M104 S0\nM140 S0\nM84\n";
  return g;
}

struct Record {
  std::vector<std::string> job;    // the record without host commands
  std::size_t before_restart = 0;  // job commands accepted before the second session's handshake
};

Record read_record(const std::filesystem::path& p) {
  Record r;
  std::ifstream in(p);
  std::string line;
  bool restarted = false;
  while (std::getline(in, line)) {
    const auto j = nlohmann::json::parse(line);
    if (!j.contains("cmd")) continue;
    const std::string c = j["cmd"].get<std::string>();
    if (host_command(c)) {
      // The first M110 after job commands is the restarted controller's hello.
      if (c.rfind("M110", 0) == 0 && !r.job.empty()) restarted = true;
      continue;
    }
    r.job.push_back(c);
    if (!restarted) ++r.before_restart;
  }
  return r;
}

}  // namespace

// A workcell of simulated printers that run apart (`moldcell workcell sim`), all printing copies
// of one generated job.
struct Cell {
  std::filesystem::path dir, file, journal;
  std::vector<std::string> names;
  devices::GcodeCommands program;
  e2e::WorkcellSims sims;

  Cell(const std::filesystem::path& d, std::vector<std::string> printer_names, bool reset_on_open, int moves,
       double time_scale = 500, bool autoreport = true, double temperature_interval_s = 2)
      : dir(d),
        file(d / "cell.json"),
        journal(d / "cell.json.journal.sqlite"),
        names(std::move(printer_names)) {
    const std::string gcode = make_job(moves);
    std::ofstream(d / "part.gcode") << gcode;
    program = devices::parse_gcode_commands(gcode);
    std::ofstream(d / "printer.json")
        << R"({"name": "Sim 200", "bed_x_mm": 200, "bed_y_mm": 200, "max_z_mm": 200,
      "baud": 250000, "rx_buffer_bytes": 256, "command_buffer_lines": 8})";
    nlohmann::json cell{
        {"name", "crash"}, {"printers", nlohmann::json::array()}, {"jobs", nlohmann::json::array()}};
    for (const auto& n : names)
      cell["printers"].push_back(
          {{"name", n},
           {"port", (d / (n + ".tty")).string()},
           {"profile", "printer.json"},
           {"material", "PLA"},
           {"temperature_interval_s", temperature_interval_s},
           // reset_on_open false: a native-USB board; true: an AVR/CH340 board that reboots on open.
           {"sim",
            {{"time_scale", time_scale},
             {"dialect", {{"reset_on_open", reset_on_open}, {"autoreport_temp", autoreport}}}}}});
    cell["jobs"].push_back({{"name", "part"}, {"gcode", "part.gcode"}, {"copies", names.size()}});
    std::ofstream(file) << cell.dump(2);
  }

  void start_sims() { REQUIRE(sims.start(file, dir, names)); }

  // Starts a controller and returns once every job is past a quarter.
  pid_t run_until_mid_job() {
    const pid_t controller = spawn({"workcell", "run", file.string()}, dir / "run1.log");
    bool mid_job = false;
    for (int i = 0; i < 3000 && !mid_job; ++i) {
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
      if (!std::filesystem::exists(journal)) continue;
      auto status = devices::read_workcell_status(journal);
      if (!status || status->jobs.size() != names.size()) continue;
      mid_job = true;
      for (const auto& j : status->jobs)
        mid_job =
            mid_job && j.state == devices::JournalJobState::Printing && j.next_index > j.command_count / 4;
    }
    INFO(slurp(dir / "run1.log"));
    REQUIRE(mid_job);
    return controller;
  }

  // Runs a controller and kills it with SIGKILL once every job is past a quarter.
  void run_and_kill() {
    const pid_t controller = run_until_mid_job();
    REQUIRE(kill(controller, SIGKILL) == 0);
    REQUIRE(wait_exit(controller, 10) == 128 + SIGKILL);
  }

  // The journal's job rows by printer.
  std::map<std::string, devices::JournalJob> jobs_by_printer(std::size_t events = 20) const {
    auto status = devices::read_workcell_status(journal, events);
    REQUIRE(status);
    std::map<std::string, devices::JournalJob> out;
    for (const auto& j : status->jobs) out[j.printer] = j;
    return out;
  }

  std::map<std::string, std::string> events_of_kind(const std::string& kind) const {
    auto status = devices::read_workcell_status(journal, 100);
    REQUIRE(status);
    std::map<std::string, std::string> out;  // job -> detail
    for (const auto& e : status->events)
      if (e.kind == kind) out[e.job] = e.detail;
    return out;
  }

  void stop_sims() { CHECK(sims.stop()); }
};

TEST_CASE(
    "SIGKILL of the workcell controller mid-job: the journal brackets each printer and the restart "
    "resumes exactly once",
    "[e2e][workcell][slow]") {
  test::TempDir dir("moldcell-cell");
  Cell cell(dir.path, {"s1", "s2", "s3"}, /*reset_on_open=*/false, 4000);
  for (const auto& c : cell.program.commands) REQUIRE(!host_command(c));  // the record filter is exact
  cell.start_sims();
  cell.run_and_kill();

  const auto by_printer = cell.jobs_by_printer();
  REQUIRE(by_printer.size() == 3);
  for (const auto& [printer, j] : by_printer) {
    CHECK(j.state == devices::JournalJobState::Printing);
    CHECK(j.next_index < j.command_count);
    CHECK(j.sent_limit >= j.next_index);
  }
  // `workcell status` reports the same journal to a user.
  const pid_t status_cmd = spawn({"workcell", "status", cell.file.string()}, dir.path / "status.log");
  CHECK(wait_exit(status_cmd, 30) == 0);
  CHECK(slurp(dir.path / "status.log").find("interrupted: last acknowledged command") != std::string::npos);

  // Second controller: recovers and finishes.
  const pid_t second = spawn({"workcell", "run", cell.file.string()}, dir.path / "run2.log");
  const int rc = wait_exit(second, 240);
  INFO(slurp(dir.path / "run2.log"));
  REQUIRE(rc == 0);
  for (const auto& [printer, j] : cell.jobs_by_printer()) {
    CHECK(j.state == devices::JournalJobState::Done);
    CHECK(j.next_index == j.command_count);
    CHECK(j.attempts == 2);
  }
  auto recovered = cell.events_of_kind("recovered");
  cell.stop_sims();
  for (const auto& n : cell.names) {
    INFO("printer " << n);
    const Record rec = read_record(dir.path / (n + ".jsonl"));
    const auto& journalled = by_printer.at(n);
    // After the kill, the journal brackets what the printer holds.
    CHECK(journalled.next_index <= rec.before_restart);
    CHECK(rec.before_restart <= journalled.sent_limit);
    // The restart found exactly that.
    REQUIRE(recovered.count(journalled.name));
    CHECK(recovered[journalled.name].find(fmt::format("holds commands [0, {})", rec.before_restart)) !=
          std::string::npos);
    // Every command exactly once, in order.
    CHECK(rec.job.size() == cell.program.commands.size());
    CHECK(rec.job == cell.program.commands);
  }
}

TEST_CASE(
    "SIGKILL while the host polls temperatures between job lines: the restart leaves the polls out and "
    "resumes exactly",
    "[e2e][workcell][slow]") {
  test::TempDir dir("moldcell-cell");
  // No autoreport: the session numbers an M105 of its own every 20 ms, so the lines the printer
  // holds past the last journalled acknowledgement are job commands and polls, mixed.
  Cell cell(dir.path, {"poll"}, /*reset_on_open=*/false, 4000, 500, /*autoreport=*/false, 0.02);
  cell.start_sims();
  cell.run_and_kill();
  const auto before = cell.jobs_by_printer().at("poll");
  REQUIRE(before.state == devices::JournalJobState::Printing);
  const pid_t second = spawn({"workcell", "run", cell.file.string()}, dir.path / "run2.log");
  const int rc = wait_exit(second, 120);
  INFO(slurp(dir.path / "run2.log"));
  REQUIRE(rc == 0);
  const auto after = cell.jobs_by_printer().at("poll");
  CHECK(after.state == devices::JournalJobState::Done);
  CHECK(after.attempts == 2);
  auto recovered = cell.events_of_kind("recovered");
  cell.stop_sims();
  const Record rec = read_record(dir.path / "poll.jsonl");
  REQUIRE(recovered.count(before.name));
  CHECK(recovered[before.name].find(fmt::format("holds commands [0, {})", rec.before_restart)) !=
        std::string::npos);
  CHECK(rec.job == cell.program.commands);
}

TEST_CASE(
    "a printer that reboots when its port opens is cancelled safely after a controller crash, never "
    "resumed blind",
    "[e2e][workcell][slow]") {
  test::TempDir dir("moldcell-cell");
  Cell cell(dir.path, {"avr"}, /*reset_on_open=*/true, 3000);
  cell.start_sims();
  cell.run_and_kill();
  const auto before = cell.jobs_by_printer().at("avr");
  REQUIRE(before.state == devices::JournalJobState::Printing);

  const pid_t second = spawn({"workcell", "run", cell.file.string()}, dir.path / "run2.log");
  const int rc = wait_exit(second, 120);
  INFO(slurp(dir.path / "run2.log"));
  CHECK(rc == 0);  // nothing failed: the job was cancelled by policy
  const auto after = cell.jobs_by_printer().at("avr");
  CHECK(after.state == devices::JournalJobState::Cancelled);
  CHECK(after.message.find("rebooted") != std::string::npos);
  CHECK(after.attempts == 1);  // not streamed again
  cell.stop_sims();

  // The record: job commands [0, k) from the first controller only, then the safe stop.
  const Record rec = read_record(dir.path / "avr.jsonl");
  CHECK(before.next_index <= rec.before_restart);
  CHECK(rec.before_restart <= before.sent_limit);
  REQUIRE(rec.job.size() >= rec.before_restart);
  const std::vector<std::string> prefix(
      cell.program.commands.begin(), cell.program.commands.begin() + static_cast<long>(rec.before_restart));
  CHECK(std::vector<std::string>(rec.job.begin(), rec.job.begin() + static_cast<long>(rec.before_restart)) ==
        prefix);
  const std::vector<std::string> tail(rec.job.begin() + static_cast<long>(rec.before_restart), rec.job.end());
  CHECK(tail == std::vector<std::string>{"M104 S0", "M140 S0", "M107", "M84"});
}

TEST_CASE(
    "moldcell workcell cancel stops the job a running controller streams, and the controller ends cleanly",
    "[e2e][workcell]") {
  test::TempDir dir("moldcell-cell");
  Cell cell(dir.path, {"s1"}, /*reset_on_open=*/false, 3000,
            /*time_scale=*/100);  // seconds left to cancel in
  cell.start_sims();
  const pid_t controller = cell.run_until_mid_job();
  const pid_t cancel =
      spawn({"workcell", "cancel", cell.file.string(), "--printer", "s1", "--reason", "operator stop"},
            dir.path / "cancel.log");
  CHECK(wait_exit(cancel, 60) == 0);
  INFO(slurp(dir.path / "cancel.log"));
  CHECK(slurp(dir.path / "cancel.log").find("part: cancelled at command") != std::string::npos);
  CHECK(wait_exit(controller, 60) == 0);
  const auto job = cell.jobs_by_printer().at("s1");
  CHECK(job.state == devices::JournalJobState::Cancelled);
  CHECK(job.message.find("operator stop") != std::string::npos);
  cell.stop_sims();
  // The printer holds the acknowledged commands and then the cancel script, nothing else.
  const Record rec = read_record(dir.path / "s1.jsonl");
  REQUIRE(rec.job.size() > job.next_index);
  CHECK(std::equal(rec.job.begin(), rec.job.begin() + static_cast<long>(job.next_index),
                   cell.program.commands.begin()));
  CHECK(rec.job.back() == "M84");
}
