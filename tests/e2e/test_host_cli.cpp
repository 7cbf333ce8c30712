// `moldcell print` and `moldcell sim` as processes: the pre-flight refusal that leaves the port
// untouched, SIGTERM stopping a print as Ctrl-C does, and the acceptance run of a 20,000-line job
// through `moldcell sim --time-scale 1000` with corrupt, lost_ok and resend faults.

#include <catch2/catch.hpp>

#include <cctype>
#include <chrono>
#include <csignal>
#include <cstring>
#include <fstream>
#include <regex>
#include <thread>

#include <fcntl.h>
#include <poll.h>
#include <stdlib.h>
#include <sys/wait.h>
#include <unistd.h>

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include <moldcell/devices/journal.hpp>
#include <moldcell/devices/transport.hpp>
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

bool wait_for_file(const std::filesystem::path& p, double timeout_s) {
  const auto end = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
  while (std::chrono::steady_clock::now() < end) {
    if (std::filesystem::exists(p)) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  return false;
}

struct RecordFile {
  std::vector<std::string> commands;  ///< what ran, host commands left out
  /// Lines kept apart because they ran nothing: tails of lines an RX flush cut (`55` of `...*55`)
  /// and lines whose N was damaged (`n462 G1 ...`), each answered `Unknown command`.
  std::uint64_t not_commands = 0;
  std::uint64_t unknown = 0;             ///< the simulator's count of `Unknown command` replies
  std::uint64_t fragments_executed = 0;  ///< the simulator's count of cut tails that ran
};

/// A `--record` file, read as it is: commands, fragments and unreadable lines apart.
RecordFile read_record_file(const std::filesystem::path& p) {
  RecordFile r;
  std::ifstream in(p);
  std::string line;
  while (std::getline(in, line)) {
    const auto j = nlohmann::json::parse(line);
    if (j.contains("summary")) {
      r.unknown = j["summary"].value("unknown_commands", std::uint64_t{0});
      r.fragments_executed = j["summary"].value("fragments_executed", std::uint64_t{0});
    }
    if (j.contains("fragment") || j.contains("unreadable")) ++r.not_commands;
    if (!j.contains("cmd")) continue;
    const std::string c = j["cmd"].get<std::string>();
    if (!host_command(c)) r.commands.push_back(c);
  }
  return r;
}

std::string gcode_of(const devices::GcodeCommands& program) {
  std::string text;
  for (const auto& c : program.commands) text += c + "\n";
  return text;
}

// A pty pair standing for a printer that never answers: the master end, to see what reached it.
struct SilentPrinter {
  int master = -1;
  std::string port;
  SilentPrinter() {
    master = posix_openpt(O_RDWR | O_NOCTTY | O_NONBLOCK);
    REQUIRE(master >= 0);
    REQUIRE(grantpt(master) == 0);
    REQUIRE(unlockpt(master) == 0);
    port = ptsname(master);
  }
  ~SilentPrinter() { ::close(master); }
};

}  // namespace

TEST_CASE("moldcell print refuses a job the printer cannot run with its line number, exit 2, port untouched",
          "[e2e][cli]") {
  test::TempDir dir("moldcell-cli");
  const SilentPrinter printer;
  const std::string& slave = printer.port;
  const int keep = ::open(slave.c_str(), O_RDWR | O_NOCTTY);
  for (const std::string& body :
       {std::string("G28\nM117 ") + std::string(150, 'x') + "\nG1 X10 Y10\n",
        std::string("G28\nG1 X10 Y10\nG1 X500 Y10\n"), std::string("; nothing\n")}) {
    const auto job = dir.write("job.gcode", body);
    const auto log = dir.path / "print.log";
    std::filesystem::remove(log);
    const pid_t pid = spawn({"print", job.string(), "--port", slave}, log);
    CHECK(wait_exit(pid, 20) == 2);
    const std::string err = slurp(log);
    INFO(err);
    CHECK((err.find("line ") != std::string::npos || err.find("no commands") != std::string::npos));
    char buf[256];
    CHECK(::read(printer.master, buf, sizeof buf) <= 0);  // not one byte reached the printer
  }
  const auto folder_log = dir.path / "folder.log";
  CHECK(wait_exit(spawn({"print", dir.path.string(), "--port", slave}, folder_log), 20) == 2);
  ::close(keep);
}

TEST_CASE("SIGTERM and SIGHUP stop moldcell print as Ctrl-C does: heaters off, parked, exit 130",
          "[e2e][cli]") {
  for (int sig : {SIGTERM, SIGHUP}) {
    test::TempDir dir("moldcell-cli");
    const auto link = dir.path / "printer.tty";
    const auto record = dir.path / "record.jsonl";
    const pid_t simulator = spawn(
        {"sim", "--time-scale", "20", "--no-pace", "--link", link.string(), "--record", record.string()},
        dir.path / "sim.log");
    REQUIRE(wait_for_file(link, 10));
    const auto program = e2e::make_program(5000, false);
    const auto job = dir.write("job.gcode", gcode_of(program));
    const auto log = dir.path / "print.log";
    const pid_t print = spawn({"print", job.string(), "--port", link.string()}, log);
    std::this_thread::sleep_for(std::chrono::milliseconds(1500));
    ::kill(print, sig);
    CHECK(wait_exit(print, 30) == 130);
    ::kill(simulator, SIGTERM);
    REQUIRE(wait_exit(simulator, 20) == 0);
    INFO(slurp(log));
    const auto cmds = read_record_file(record).commands;
    REQUIRE(!cmds.empty());
    CHECK(cmds.size() < program.commands.size());
    // The cancel script ran after the job's last line: heaters off, fan off, park, motors off.
    const auto off = std::find(cmds.begin(), cmds.end(), "M104 S0");
    REQUIRE(off != cmds.end());
    CHECK(std::find(off, cmds.end(), "M84") != cmds.end());
    CHECK_THAT(slurp(log), Catch::Contains("resume with: moldcell print"));
  }
}

TEST_CASE(
    "acceptance: moldcell sim --time-scale 1000 and moldcell print --port, 20,000 lines with corrupt, "
    "lost_ok "
    "and resend faults: the record equals the job",
    "[e2e][cli]") {
  test::TempDir dir("moldcell-cli");
  const auto link = dir.path / "printer.tty";
  const auto record = dir.path / "record.jsonl";
  const pid_t simulator = spawn(
      {"sim", "--time-scale", "1000", "--baud", "2000000", "--faults",
       "corrupt=0.00003,lost_ok=0.0005,resend=0.001", "--link", link.string(), "--record", record.string()},
      dir.path / "sim.log");
  REQUIRE(wait_for_file(link, 10));
  const auto program = e2e::make_program(20000);
  const auto job = dir.write("job.gcode", gcode_of(program));
  const auto log = dir.path / "print.log";
  const auto t0 = std::chrono::steady_clock::now();
  const int rc = wait_exit(
      spawn({"print", job.string(), "--port", link.string(), "--baud", "2000000", "--comm-timeout", "1"},
            log),
      120);
  const double wall_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  ::kill(simulator, SIGTERM);
  REQUIRE(wait_exit(simulator, 20) == 0);
  INFO(slurp(log) << "\n" << slurp(dir.path / "sim.log"));
  REQUIRE(rc == 0);
  const RecordFile file = read_record_file(record);
  const auto& cmds = file.commands;
  std::size_t same = 0;
  while (same < cmds.size() && same < program.commands.size() && cmds[same] == program.commands[same]) ++same;
  INFO("the record and the job agree on the first " << same << " commands; then the record has '"
                                                    << (same < cmds.size() ? cmds[same] : std::string("-"))
                                                    << "'");
  REQUIRE(cmds.size() == program.commands.size());
  CHECK(cmds == program.commands);
  CHECK(file.not_commands <= file.unknown);  // each one was refused, none ran
  CHECK(file.fragments_executed == 0);
  // The resends and lost oks are routine: counted in the summary, not printed as warnings.
  const std::string out = slurp(log);
  std::smatch resends;
  REQUIRE(std::regex_search(out, resends, std::regex("([0-9]+) resends? asked by the printer")));
  CHECK(std::stoul(resends[1]) > 0);
  CHECK(out.find("[warning]") == std::string::npos);
  WARN(fmt::format("20,000 lines through moldcell sim + print in {:.1f} s", wall_s));
}

TEST_CASE("workcell status names the process that holds a printer's port, and says the controller runs",
          "[e2e][cli]") {
  test::TempDir dir("moldcell-cli");
  const SilentPrinter printer;
  const std::string& slave = printer.port;
  dir.write("printer.json", "{}");
  const auto file = dir.write("cell.json", fmt::format(R"({{"name": "c", "journal": "cell.sqlite",
    "printers": [{{"name": "mk3", "port": "{}", "profile": "printer.json"}}], "jobs": []}})",
                                                       slave));
  devices::TransportParams tp;
  tp.port = slave;
  auto held = devices::open_transport(tp);  // this process owns the port now
  REQUIRE(held);
  auto journal = devices::Journal::open(dir.path / "cell.sqlite");  // and the journal: a controller
  REQUIRE(journal);
  const auto log = dir.path / "status.log";
  CHECK(wait_exit(spawn({"workcell", "status", file.string()}, log), 20) == 0);
  const std::string out = slurp(log);
  INFO(out);
  CHECK_THAT(out, Catch::Contains(fmt::format("printer mk3: port {} held by pid {}", slave, ::getpid())));
  CHECK_THAT(out, Catch::Contains(fmt::format("controller: running (pid {})", ::getpid())));
  (*held)->close();
}

TEST_CASE(
    "moldcell print --journal: a print killed with SIGKILL leaves a true resume point, is not printed again "
    "from the start, and resumes from it",
    "[e2e][cli]") {
  test::TempDir dir("moldcell-cli");
  const auto link = dir.path / "printer.tty";
  const auto record = dir.path / "record.jsonl";
  const pid_t simulator = spawn({"sim", "--time-scale", "100", "--no-pace", "--no-reset-on-open", "--link",
                                 link.string(), "--record", record.string()},
                                dir.path / "sim.log");
  REQUIRE(wait_for_file(link, 10));
  const auto program = e2e::make_program(6000, false);
  const auto job = dir.write("job.gcode", gcode_of(program));
  const auto journal = dir.path / "print.sqlite";
  const pid_t first = spawn({"print", job.string(), "--port", link.string(), "--journal", journal.string()},
                            dir.path / "print1.log");
  std::this_thread::sleep_for(std::chrono::milliseconds(1000));
  ::kill(first, SIGKILL);
  wait_exit(first, 10);
  auto status = devices::read_workcell_status(journal, 0);
  REQUIRE(status);
  REQUIRE(status->jobs.size() == 1);
  const auto killed = status->jobs[0];
  CHECK(killed.state == devices::JournalJobState::Printing);
  CHECK(killed.next_index > 0);
  CHECK(killed.next_index < program.commands.size());
  CHECK(killed.sent_limit >= killed.next_index);
  // Again without a resume point: refused, with the index to resume from.
  const auto log2 = dir.path / "print2.log";
  CHECK(
      wait_exit(spawn({"print", job.string(), "--port", link.string(), "--journal", journal.string()}, log2),
                30) == 2);
  CHECK_THAT(slurp(log2), Catch::Contains("--resume"));
  const std::size_t resume = killed.next_index > 20 ? killed.next_index - 20 : 0;
  const auto log3 = dir.path / "print3.log";
  CHECK(wait_exit(spawn({"print", job.string(), "--port", link.string(), "--journal", journal.string(),
                         "--resume", std::to_string(resume)},
                        log3),
                  60) == 0);
  INFO(slurp(log3));
  auto done = devices::read_workcell_status(journal, 0);
  REQUIRE(done);
  CHECK(done->jobs[0].state == devices::JournalJobState::Done);
  CHECK(done->jobs[0].attempts == 2);
  ::kill(simulator, SIGTERM);
  REQUIRE(wait_exit(simulator, 20) == 0);
  // The printer got every command of the job; the ones between the resume point and the kill twice.
  const auto cmds = read_record_file(record).commands;
  CHECK(std::equal(program.commands.end() - static_cast<std::ptrdiff_t>(program.commands.size() - resume),
                   program.commands.end(),
                   cmds.end() - static_cast<std::ptrdiff_t>(program.commands.size() - resume)));
}

namespace {

/// A job that heats without waiting and extrudes at once: the firmware refuses the first move.
std::string cold_start_job(int moves) {
  std::string g = "M104 S200\nG28\nG90\nM83\nG1 Z0.3 F600\n";
  for (int i = 0; i < moves; ++i)
    g += fmt::format("G1 X{:.2f} Y{:.2f} E0.05 F1200\n", 20 + i % 100 + 0.01 * i, 20 + (i / 100) * 2.0);
  return g;
}

/// The number after `--resume ` in `text` (-1 when there is none).
long resume_index(const std::string& text) {
  const auto at = text.rfind("--resume ");
  return at == std::string::npos ? -1 : std::strtol(text.c_str() + at + 9, nullptr, 10);
}

bool wait_for_text(const std::filesystem::path& log, const std::string& text, double timeout_s) {
  const auto end = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
  while (std::chrono::steady_clock::now() < end) {
    if (slurp(log).find(text) != std::string::npos) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  return false;
}

std::size_t count_of(const std::string& text, const std::string& what) {
  std::size_t n = 0;
  for (auto at = text.find(what); at != std::string::npos; at = text.find(what, at + 1)) ++n;
  return n;
}

}  // namespace

TEST_CASE(
    "a cold-extrusion pause says why; without a terminal the job stops resumable, and --resume reheats "
    "and finishes it",
    "[e2e][cli]") {
  test::TempDir dir("moldcell-cli");
  const auto link = dir.path / "printer.tty";
  const auto record = dir.path / "record.jsonl";
  const pid_t simulator = spawn({"sim", "--time-scale", "100", "--no-pace", "--no-reset-on-open", "--link",
                                 link.string(), "--record", record.string()},
                                dir.path / "sim.log");
  REQUIRE(wait_for_file(link, 10));
  const auto program = devices::parse_gcode_commands(cold_start_job(300));
  const auto job = dir.write("job.gcode", cold_start_job(300));
  const auto journal = dir.path / "print.sqlite";
  const auto log1 = dir.path / "print1.log";
  const int rc1 = wait_exit(
      spawn({"print", job.string(), "--port", link.string(), "--journal", journal.string()}, log1), 60);
  const std::string out1 = slurp(log1);
  INFO(out1);
  CHECK(rc1 == 130);  // stopped cleanly, interrupted
  CHECK_THAT(out1, Catch::Contains("refused to extrude at line 6 of the job") &&
                       Catch::Contains("the job's last target is 200 °C") &&
                       Catch::Contains("stdin is not a terminal"));
  const long k = resume_index(out1);
  CHECK(k == 5);  // the first extruding move: it and everything after it ran dry
  auto status = devices::read_workcell_status(journal, 0);
  REQUIRE(status);
  REQUIRE(status->jobs.size() == 1);
  CHECK(status->jobs[0].state == devices::JournalJobState::Interrupted);
  CHECK(static_cast<long>(status->jobs[0].next_index) == k);

  const auto log2 = dir.path / "print2.log";
  const int rc2 = wait_exit(spawn({"print", job.string(), "--port", link.string(), "--journal",
                                   journal.string(), "--resume", std::to_string(k)},
                                  log2),
                            120);
  const std::string out2 = slurp(log2);
  INFO(out2);
  CHECK(rc2 == 0);
  CHECK(out2.find("refused to extrude") == std::string::npos);
  ::kill(simulator, SIGTERM);
  REQUIRE(wait_exit(simulator, 20) == 0);
  const auto cmds = read_record_file(record).commands;
  // The second print reheated (M109 to the job's target) before it sent command k again.
  const auto reheat = std::find(cmds.rbegin(), cmds.rend(), "M109 S200");
  REQUIRE(reheat != cmds.rend());
  const auto tail = static_cast<std::ptrdiff_t>(program.commands.size()) - k;
  REQUIRE(std::distance(cmds.rbegin(), reheat) >= tail);
  CHECK(std::equal(program.commands.begin() + k, program.commands.end(), cmds.end() - tail));
}

TEST_CASE(
    "at a terminal, Enter resumes a cold-extrusion pause: reheat to the job's target, the refused moves "
    "again, the job completes",
    "[e2e][cli]") {
  test::TempDir dir("moldcell-cli");
  const auto link = dir.path / "printer.tty";
  const auto record = dir.path / "record.jsonl";
  const pid_t simulator =
      spawn({"sim", "--time-scale", "100", "--no-pace", "--link", link.string(), "--record", record.string()},
            dir.path / "sim.log");
  REQUIRE(wait_for_file(link, 10));
  const auto program = devices::parse_gcode_commands(cold_start_job(300));
  const auto job = dir.write("job.gcode", cold_start_job(300));
  const SilentPrinter terminal;  // a pty: the print's stdin is its slave, the test types on the master
  const auto log = dir.path / "print.log";
  const pid_t print = spawn({"print", job.string(), "--port", link.string()}, log, terminal.port);
  const bool prompted =
      wait_for_text(log, "press Enter to reheat to 200 °C (M109) and resume from line 6", 60);
  INFO(slurp(log));
  REQUIRE(prompted);
  REQUIRE(::write(terminal.master, "\n", 1) == 1);
  const int rc = wait_exit(print, 120);
  ::kill(simulator, SIGTERM);
  REQUIRE(wait_exit(simulator, 20) == 0);
  const std::string out = slurp(log);
  INFO(out);
  CHECK(rc == 0);
  CHECK(count_of(out, "refused to extrude") == 1);
  CHECK_THAT(out, Catch::Contains("reheating and resuming") && Catch::Contains("completed: "));
  const auto cmds = read_record_file(record).commands;
  const auto reheat = std::find(cmds.begin(), cmds.end(), "M109 S200");
  REQUIRE(reheat != cmds.end());
  // After the reheat: every command from the first refused one (index 5) to the end, in order.
  const std::vector<std::string> after(reheat, cmds.end());
  std::vector<std::string> job_after;
  for (const auto& c : after)
    if (c.rfind("G1 X", 0) == 0 && c.find(" E0.05 ") != std::string::npos) job_after.push_back(c);
  const std::vector<std::string> expected(program.commands.begin() + 5, program.commands.end());
  CHECK(job_after == expected);
}
