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

using namespace moldcell;

namespace {


// Starts `moldcell args...` with stdout/stderr to `log`; returns its pid.
pid_t spawn(const std::vector<std::string>& args, const std::filesystem::path& log) {
  const pid_t pid = fork();
  if (pid == 0) {
    const int fd = ::open(log.c_str(), O_WRONLY | O_CREAT | O_APPEND, 0644);
    dup2(fd, 1);
    dup2(fd, 2);
    setpgid(0, 0);
    std::vector<char*> argv{const_cast<char*>(MOLDCELL_BINARY)};
    for (const auto& a : args) argv.push_back(const_cast<char*>(a.c_str()));
    argv.push_back(nullptr);
    execv(MOLDCELL_BINARY, argv.data());
    _exit(127);
  }
  return pid;
}

// Waits for `pid` up to `timeout_s`; returns its exit status, or -1 after killing it on timeout.
int wait_exit(pid_t pid, double timeout_s) {
  const auto end = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
  while (std::chrono::steady_clock::now() < end) {
    int status = 0;
    if (waitpid(pid, &status, WNOHANG) == pid) return WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  kill(pid, SIGKILL);
  waitpid(pid, nullptr, 0);
  return -1;
}

std::string slurp(const std::filesystem::path& p) {
  std::ifstream in(p);
  return std::string(std::istreambuf_iterator<char>(in), {});
}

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

// Commands the host adds on its own (handshake, autoreport and keepalive setup, polls, progress).
bool host_command(const std::string& c) {
  for (const char* prefix : {"M110", "M115", "M155", "M113", "M105", "M73"})
    if (c.rfind(prefix, 0) == 0 && (c.size() == std::strlen(prefix) || c[std::strlen(prefix)] == ' ')) return true;
  return false;
}

struct Record {
  std::vector<std::string> job;  // the record without host commands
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

TEST_CASE("SIGKILL of the workcell controller mid-job: the journal brackets each printer and the restart "
          "resumes exactly once",
          "[e2e][workcell][slow]") {
  test::TempDir dir("moldcell-cell");
  const auto& d = dir.path;
  const std::string gcode = make_job(4000);
  std::ofstream(d / "part.gcode") << gcode;
  const auto program = devices::parse_gcode_commands(gcode);
  for (const auto& c : program.commands) REQUIRE(!host_command(c));  // the record filter is exact

  std::ofstream(d / "printer.json") << R"({"name": "Sim 200", "bed_x_mm": 200, "bed_y_mm": 200, "max_z_mm": 200,
    "baud": 250000, "rx_buffer_bytes": 256, "command_buffer_lines": 8})";
  nlohmann::json cell{{"name", "crash"}, {"printers", nlohmann::json::array()}, {"jobs", nlohmann::json::array()}};
  const std::vector<std::string> names{"s1", "s2", "s3"};
  for (const auto& n : names)
    cell["printers"].push_back({{"name", n},
                                {"port", (d / (n + ".tty")).string()},
                                {"profile", "printer.json"},
                                {"material", "PLA"},
                                // A native-USB board: opening the port does not reset it.
                                {"sim", {{"time_scale", 500}, {"dialect", {{"reset_on_open", false}}}}}});
  cell["jobs"].push_back({{"name", "part"}, {"gcode", "part.gcode"}, {"copies", 3}});
  const auto cell_file = d / "cell.json";
  std::ofstream(cell_file) << cell.dump(2);
  const auto journal_path = std::filesystem::path(cell_file.string() + ".journal.sqlite");

  std::map<std::string, pid_t> sims;
  for (const auto& n : names)
    sims[n] = spawn({"workcell", "sim", cell_file.string(), n, "--record", (d / (n + ".jsonl")).string()},
                    d / (n + ".log"));
  for (const auto& n : names) {
    for (int i = 0; i < 500 && !std::filesystem::exists(d / (n + ".tty")); ++i)
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    REQUIRE(std::filesystem::exists(d / (n + ".tty")));
  }

  // First controller: killed once every printer is well into its job.
  const pid_t first = spawn({"workcell", "run", cell_file.string()}, d / "run1.log");
  bool mid_job = false;
  for (int i = 0; i < 3000 && !mid_job; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
    if (!std::filesystem::exists(journal_path)) continue;
    auto status = devices::read_workcell_status(journal_path);
    if (!status || status->jobs.size() != 3) continue;
    mid_job = true;
    for (const auto& j : status->jobs)
      mid_job = mid_job && j.state == devices::JournalJobState::Printing && j.next_index > j.command_count / 4;
  }
  INFO(slurp(d / "run1.log"));
  REQUIRE(mid_job);
  REQUIRE(kill(first, SIGKILL) == 0);
  REQUIRE(wait_exit(first, 10) == 128 + SIGKILL);

  auto after_kill = devices::read_workcell_status(journal_path);
  REQUIRE(after_kill);
  std::map<std::string, devices::JournalJob> by_printer;
  for (const auto& j : after_kill->jobs) {
    CHECK(j.state == devices::JournalJobState::Printing);
    CHECK(j.next_index < j.command_count);
    CHECK(j.sent_limit >= j.next_index);
    by_printer[j.printer] = j;
  }
  REQUIRE(by_printer.size() == 3);
  // `workcell status` reports the same journal to a user.
  const pid_t status_cmd = spawn({"workcell", "status", cell_file.string()}, d / "status.log");
  CHECK(wait_exit(status_cmd, 30) == 0);
  CHECK(slurp(d / "status.log").find("interrupted: last acknowledged command") != std::string::npos);

  // Second controller: recovers and finishes.
  const pid_t second = spawn({"workcell", "run", cell_file.string()}, d / "run2.log");
  const int rc = wait_exit(second, 240);
  INFO(slurp(d / "run2.log"));
  REQUIRE(rc == 0);
  auto final_status = devices::read_workcell_status(journal_path, 100);
  REQUIRE(final_status);
  std::map<std::string, std::string> recovered;  // job -> detail
  for (const auto& e : final_status->events)
    if (e.kind == "recovered") recovered[e.job] = e.detail;
  for (const auto& j : final_status->jobs) {
    CHECK(j.state == devices::JournalJobState::Done);
    CHECK(j.next_index == j.command_count);
    CHECK(j.attempts == 2);
  }

  for (auto& [n, pid] : sims) {
    kill(pid, SIGTERM);
    CHECK(wait_exit(pid, 30) == 0);
  }
  for (const auto& n : names) {
    INFO("printer " << n);
    const Record rec = read_record(d / (n + ".jsonl"));
    const auto& journalled = by_printer.at(n);
    // After the kill, the journal brackets what the printer holds.
    CHECK(journalled.next_index <= rec.before_restart);
    CHECK(rec.before_restart <= journalled.sent_limit);
    // The restart found exactly that.
    REQUIRE(recovered.count(journalled.name));
    CHECK(recovered[journalled.name].find(fmt::format("holds commands [0, {})", rec.before_restart)) !=
          std::string::npos);
    // Every command exactly once, in order.
    CHECK(rec.job.size() == program.commands.size());
    CHECK(rec.job == program.commands);
  }
}
