// Host against the simulator over a real pty: every fault class of the reference's catalogue
// (shared/reference/host-protocol.md §5), and the print record compared with the file.
// The simulator runs unpaced (pace_baud = false) with its clock RigOptions::time_scale (20000x)
// faster than wall time, so these are logic tests; throughput is measured in bench/stream.
// Durations a test needs on the wall are written as wall seconds times the time scale, and the
// host's timeouts are set through its params (never slept out): a case about lost lines or a
// silent printer runs with short timeouts and no temperature reports, whose interval would
// otherwise set the ok-timeout floor (interval + 1 s).

#include <algorithm>
#include <atomic>
#include <chrono>
#include <functional>
#include <thread>

#include <fmt/format.h>
#include <catch2/catch.hpp>

#include <moldcell/devices/preflight.hpp>

#include "host_sim_rig.hpp"

using namespace moldcell;
using namespace moldcell::devices;
using moldcell::e2e::job_commands;
using moldcell::e2e::make_program;
using moldcell::e2e::RigOptions;
using moldcell::e2e::start_rig;

namespace {

/// Records acknowledgements and checks they are contiguous and increasing.
class AckLog final : public JobObserver {
 public:
  void on_acknowledged(std::size_t index, std::uint64_t line) override {
    if (!acked.empty() && index != acked.back() + 1) contiguous = false;
    if (line <= last_line && !acked.empty()) contiguous = false;
    last_line = line;
    acked.push_back(index);
    if (on_ack) on_ack(index);
  }
  void on_state(SessionState s) override { states.push_back(s); }
  void on_progress(const JobProgress& p) override { last_progress = p; }
  std::vector<std::size_t> acked;
  std::vector<SessionState> states;
  std::uint64_t last_line = 0;
  bool contiguous = true;
  JobProgress last_progress;
  std::function<void(std::size_t)> on_ack;
};

/// Short host timeouts for a case that waits out timeouts: 0.3 s without temperature reports.
RigOptions quick_timeouts(RigOptions o) {
  o.temperature_interval_s = 0;
  o.comm_timeout_s = 0.3;
  o.busy_timeout_s = 0.3;
  return o;
}

JobParams job_of(const GcodeCommands& program, std::size_t first = 0) {
  JobParams j;
  j.program = program;
  j.first_line = first;
  j.send_m73 = true;
  j.name = "e2e";
  return j;
}

/// Streams `n` commands with `faults` and requires a completed job whose record equals the file,
/// command for command: the record holds what ran, and no fragment of a line cut by an RX flush
/// ran (a tail that is no command, `66 Y87.813 E0.03329`, is answered `Unknown command` and kept
/// apart in PrintRecord::fragments). `summary` (optional) receives the simulator's totals (faults
/// injected, drops, fragments).
JobResult print_exactly(RigOptions options, std::size_t n = 3000, sim::SimSummary* summary = nullptr) {
  auto rig = start_rig(options);
  REQUIRE(rig);
  const GcodeCommands program = make_program(n);
  AckLog log;
  JobResult r = (*rig)->host->stream(job_of(program), log);
  INFO((r.error ? r.error->message : std::string("no error")));
  REQUIRE(r.state == JobState::Completed);
  CHECK(r.next_index == n);
  CHECK(log.acked.size() == n);
  CHECK(log.contiguous);
  CHECK(log.last_progress.fraction == Approx(1.0));
  const sim::PrintRecord full = (*rig)->sim->record();
  const std::vector<std::string> record = job_commands(full);
  std::size_t same = 0;
  while (same < record.size() && same < program.commands.size() && record[same] == program.commands[same])
    ++same;
  INFO("the record and the file agree on the first "
       << same << " commands; then the record has '"
       << (same < record.size() ? record[same] : std::string("-")) << "'");
  REQUIRE(record.size() == program.commands.size());
  CHECK(record == program.commands);
  CHECK(full.summary.fragments_executed == 0);
  CHECK(full.summary.fragments_refused == full.fragments.size());
  // Each line kept out of the record was refused by the firmware, none ran.
  CHECK(full.summary.unreadable_lines == full.unreadable.size());
  CHECK(full.fragments.size() + full.unreadable.size() <= full.summary.unknown_commands);
  if (summary) *summary = full.summary;
  return r;
}

std::uint64_t injected(const sim::SimSummary& s, const std::string& kind) {
  const auto it = s.faults_injected.find(kind);
  return it == s.faults_injected.end() ? 0 : it->second;
}

/// One line in flight: plain oks and no character counting.
RigOptions ping_pong(RigOptions o) {
  o.advanced_ok = false;
  o.send_ahead = false;
  return o;
}

/// Plain oks, send-ahead by character counting.
RigOptions char_counting(RigOptions o) {
  o.advanced_ok = false;
  return o;
}

RigOptions with_faults(const std::string& faults, RigOptions o = {}) {
  o.faults = faults;
  return o;
}

/// One row of the fault catalogue that must end with the record equal to the file: the rig, and
/// what else must show (that the fault was injected, that the host acted on it).
struct FaultCase {
  std::string name;
  RigOptions rig;
  std::size_t lines = 3000;
  std::function<void(const JobResult&, const sim::SimSummary&)> check;
};

std::vector<FaultCase> fault_table() {
  using R = const JobResult&;
  using S = const sim::SimSummary&;
  std::vector<FaultCase> t;
  t.push_back({"clean, send-ahead", {}, 3000, [](R r, S) {
                 CHECK(r.stats.send_ahead);
                 CHECK(r.stats.max_lines_in_flight > 1);
                 CHECK(r.stats.max_bytes_in_flight <= 127);
               }});
  t.push_back({"clean, ping-pong", ping_pong({}), 3000, [](R r, S) {
                 CHECK_FALSE(r.stats.send_ahead);
                 CHECK(r.stats.max_lines_in_flight == 1);
               }});
  t.push_back({"F1 F35 corrupted bytes, send-ahead", with_faults("corrupt=0.0005"), 3000, [](R r, S s) {
                 CHECK(injected(s, "corrupt") > 0);
                 CHECK(r.stats.resends_requested > 0);
               }});
  t.push_back({"F1 corrupted bytes, ping-pong", ping_pong(with_faults("corrupt=0.0005")), 3000,
               [](R r, S) { CHECK(r.stats.resends_requested > 0); }});
  t.push_back({"clean, character counting", char_counting({}), 3000, [](R r, S) {
                 CHECK(r.stats.char_counting);
                 CHECK(r.stats.max_lines_in_flight > 1);
                 CHECK(r.stats.max_bytes_in_flight <= 128 - 1 - 8);
               }});
  t.push_back({"F1 corrupted bytes, character counting", char_counting(with_faults("corrupt=0.0005")), 3000,
               [](R r, S s) {
                 CHECK(injected(s, "corrupt") > 0);
                 CHECK(r.stats.resends_requested > 0);
                 CHECK(r.stats.max_lines_in_flight > 1);
               }});
  t.push_back({"F2 F3 lost lines, character counting", char_counting(with_faults("drop_line=0.005")), 3000,
               [](R r, S) { CHECK(r.stats.resends_requested > 0); }});
  t.push_back({"F11 F12 lost oks, character counting",
               quick_timeouts(char_counting(with_faults("lost_ok=0.002"))), 3000,
               [](R, S s) { CHECK(injected(s, "lost_ok") > 0); }});
  t.push_back({"F2 F3 lost lines with lines in flight", with_faults("drop_line=0.005"), 3000,
               [](R r, S) { CHECK(r.stats.resends_requested > 0); }});
  // Ping-pong: each loss costs an ok timeout (nothing follows the lost line).
  t.push_back({"F2 lost lines, ping-pong", quick_timeouts(ping_pong(with_faults("drop_line=0.002"))), 3000,
               [](R r, S) { CHECK(r.stats.timeouts > 0); }});
  {
    RigOptions o = with_faults("corrupt=0.0005");
    o.dialect.ok_after_resend = false;
    t.push_back({"F4 no ok after Resend", o, 3000, [](R r, S) { CHECK(r.stats.resends_requested > 0); }});
  }
  {
    RigOptions o = with_faults("corrupt=0.0005");
    o.dialect.resend_repeat = 3;
    t.push_back({"F6 the same Resend repeated", o, 3000, [](R r, S) { CHECK(r.stats.resends_ignored > 0); }});
  }
  {
    RigOptions o = ping_pong(with_faults("corrupt=0.0005"));
    o.dialect.resend_format = "teacup";
    t.push_back({"F7 Teacup rs", o, 3000, [](R r, S) { CHECK(r.stats.resends_requested > 0); }});
  }
  t.push_back({"F5 F9 spurious resends, of the never-sent line too",
               with_faults("resend=0.003,resend_current@500,resend_current@1500"), 3000,
               [](R r, S) { CHECK(r.stats.resends_ignored > 0); }});
  t.push_back({"F5 F9 spurious resends, ping-pong",
               ping_pong(with_faults("resend=0.003,resend_current@500,resend_current@1500")), 3000,
               [](R, S s) { CHECK(injected(s, "resend") > 0); }});
  t.push_back({"F11 F12 lost oks, send-ahead", with_faults("lost_ok=0.002"), 3000,
               [](R, S s) { CHECK(injected(s, "lost_ok") > 0); }});
  t.push_back({"F11 F12 F13 lost oks and corruption, ping-pong",
               ping_pong(with_faults("lost_ok=0.001,corrupt=0.0002")), 2000,
               [](R r, S) { CHECK(r.stats.timeouts > 0); }});
  {
    // 0.1 s of silence on the wall (below the 0.3 s ok timeout), then 0.8 s (two timeouts, each
    // answered with a numbered M105, then the printer comes back).
    RigOptions o = quick_timeouts({});
    o.faults = fmt::format("stall@800:{},stall@2000:{}", 0.1 * o.time_scale, 0.8 * o.time_scale);
    t.push_back({"F15 F16 stalls, with and without busy keepalives", o, 3000, [](R r, S) {
                   CHECK(r.stats.timeouts >= 1);
                   CHECK(r.stats.busy_lines > 0);  // M109/M190/G28 blocked with keepalives, no false timeout
                 }});
  }
  t.push_back({"F17 wait lines while printing", with_faults("wait=0.01"), 3000,
               [](R, S s) { CHECK(injected(s, "wait") > 0); }});
  t.push_back({"F17 wait lines, ping-pong", ping_pong(with_faults("wait=0.01")), 3000,
               [](R, S s) { CHECK(injected(s, "wait") > 0); }});
  {
    // A duplicate comes from re-sending a line the printer has: the ok of a resent line lost, so
    // the timeout re-sends it (F13), and Marlin drops the copy without an ok.
    RigOptions o =
        ping_pong(with_faults("resend@100,lost_ok@100,resend@200,lost_ok@200,resend@300,lost_ok@300"));
    o.temperature_interval_s = 0;
    o.comm_timeout_s = o.busy_timeout_s = 0.1;
    o.dialect.duplicate_window = true;
    t.push_back({"F18 Marlin's silent duplicate drop", o, 400, [](R r, S s) {
                   CHECK(s.duplicates_dropped > 0);
                   CHECK(r.stats.timeouts > 0);
                 }});
  }
  t.push_back({"F19 lying ADVANCED_OK counters", with_faults("bad_counters=0.01"), 3000,
               [](R r, S) { CHECK(r.stats.max_bytes_in_flight <= 127); }});
  t.push_back({"F20 RX overflow bursts", with_faults("rx_overflow=0.0002"), 3000,
               [](R, S s) { CHECK(s.rx_bytes_dropped > 0); }});
  t.push_back({"F23 F26 garbage, glued oks, NULs and Latin-1 noise",
               with_faults("glue=0.01,noise=0.01,garbage@1000:32"), 3000, [](R, S s) {
                 CHECK(injected(s, "glue") > 0);
                 CHECK(injected(s, "noise") > 0);
                 CHECK(injected(s, "garbage") > 0);
               }});
  t.push_back({"F23 F26 noise, ping-pong", ping_pong(with_faults("glue=0.01,noise=0.01,garbage@1000:32")),
               3000, [](R, S s) { CHECK(injected(s, "noise") > 0); }});
  return t;
}

/// The job fails with `code`, a message containing `text`, and the record is a prefix of the
/// file that covers every acknowledged command.
/// `script_after` (optional) receives what the printer ran after the file's prefix (the host's
/// own pause or cancel script); without it nothing may follow.
JobResult fails_cleanly(RigOptions options, core::ErrorCode code, const std::string& text,
                        std::size_t n = 3000, std::vector<std::string>* script_after = nullptr) {
  auto rig = start_rig(options);
  REQUIRE(rig);
  const GcodeCommands program = make_program(n);
  AckLog log;
  JobResult r = (*rig)->host->stream(job_of(program), log);
  REQUIRE(r.state == JobState::Failed);
  REQUIRE(r.error);
  INFO(r.error->message);
  CHECK(r.error->code == code);
  CHECK_THAT(r.error->message, Catch::Contains(text, Catch::CaseSensitive::No));
  CHECK(log.contiguous);
  CHECK(log.acked.size() == r.acknowledged());
  const auto record = job_commands((*rig)->sim->record());
  REQUIRE(record.size() >= r.next_index);
  REQUIRE(record.size() <= n);
  std::size_t same = 0;
  while (same < record.size() && record[same] == program.commands[same]) ++same;
  INFO("the record is the file's first " << same << " commands, then '"
                                         << (same < record.size() ? record[same] : std::string("-")) << "'");
  CHECK(same >= r.next_index);
  if (script_after)
    script_after->assign(record.begin() + static_cast<std::ptrdiff_t>(same), record.end());
  else
    CHECK(same == record.size());
  return r;
}

}  // namespace

TEST_CASE("the fault catalogue: each case prints the file exactly, and the fault was injected",
          "[e2e][fault]") {
  for (const FaultCase& c : fault_table()) {
    DYNAMIC_SECTION(c.name) {
      sim::SimSummary summary;
      const JobResult r = print_exactly(c.rig, c.lines, &summary);
      if (c.check) c.check(r, summary);
    }
  }
}

TEST_CASE(
    "acceptance: marlin-1.1, 1 corrupted line in 1,000, 20,000 lines: no fragment, the record equals the "
    "job, "
    "no timeout stall",
    "[e2e][fault][marlin-1.1]") {
  RigOptions o;
  auto dialect = sim::dialect_preset("marlin-1.1");
  REQUIRE(dialect);
  o.dialect = *dialect;
  o.advanced_ok = false;
  o.faults = "corrupt=0.000026";  // a per-byte rate: 1 - (1 - 2.6e-5)^38 = 1 line in 1,000
  o.temperature_interval_s = 0;
  sim::SimSummary summary;
  const JobResult r = print_exactly(o, 20000, &summary);
  CHECK(injected(summary, "corrupt") >= 8);
  CHECK(r.stats.resends_requested >= 8);
  CHECK(summary.fragments_executed == 0);
  CHECK(r.stats.timeouts == 0);
  // No M73 to a firmware without Cap:PROGRESS: the only unknown commands are cut tails and lines
  // whose N was damaged, which ran nothing.
  CHECK(summary.unknown_commands == summary.fragments_refused + summary.unreadable_lines);
}

TEST_CASE(
    "marlin-1.1 paced like an 8-bit board: corrupted lines never leave an executed fragment, one line at a "
    "time, counting characters or with ADVANCED_OK",
    "[e2e][fault][marlin-1.1]") {
  enum class Mode { PingPong, CharCounting, AdvancedOk };
  for (Mode mode : {Mode::PingPong, Mode::CharCounting, Mode::AdvancedOk}) {
    INFO((mode == Mode::PingPong       ? "ping-pong"
          : mode == Mode::CharCounting ? "character counting"
                                       : "ADVANCED_OK"));
    RigOptions o;
    auto dialect = sim::dialect_preset("marlin-1.1");
    REQUIRE(dialect);
    o.dialect = *dialect;
    o.advanced_ok = mode == Mode::AdvancedOk;
    o.send_ahead = mode != Mode::PingPong;
    o.pace_baud = true;
    o.baud = 250000;
    o.time_scale = 1000;
    o.temperature_interval_s = 0;
    o.faults = "corrupt=0.0003";  // per byte: about 1 line in 90
    sim::SimSummary summary;
    const JobResult r = print_exactly(o, 700, &summary);
    CHECK(injected(summary, "corrupt") >= 3);
    CHECK(r.stats.char_counting == (mode == Mode::CharCounting));
    if (mode == Mode::PingPong) {
      CHECK(r.stats.timeouts == 0);
      CHECK(r.stats.max_lines_in_flight == 1);
      CHECK(summary.fragments_refused == 0);  // one line in flight: nothing behind it to cut
    } else {
      // Send-ahead into a firmware that flushes on errors: a Resend: cut by a second flush can
      // only be recovered by the communication timeout (seen in about one run in ten).
      CHECK(r.stats.timeouts <= 1);
      CHECK(r.stats.max_lines_in_flight > 1);
    }
  }
}

TEST_CASE("F8: a resend older than the history aborts with a clear error", "[e2e][fault]") {
  RigOptions o;
  o.faults = "resend_old@2000:1000";
  fails_cleanly(o, core::ErrorCode::Device, "older than");
}

TEST_CASE("F10: endless resend of one line is communication stuck", "[e2e][fault]") {
  RigOptions o;
  o.faults = "rerequest@1000";
  fails_cleanly(o, core::ErrorCode::Device, "communication stuck");
}

TEST_CASE("F14: a printer gone silent fails the job with a timeout", "[e2e][fault]") {
  RigOptions o;
  o.faults = "awol@1500";
  auto r = fails_cleanly(quick_timeouts(o), core::ErrorCode::Timeout, "Too many consecutive timeouts");
  CHECK(r.next_index < 1500);
}

TEST_CASE("F21: an external reset aborts the job, it resumes from the bookmark", "[e2e][fault]") {
  RigOptions o;
  o.faults = "reset@1500";
  auto rig = start_rig(o);
  REQUIRE(rig);
  const GcodeCommands program = make_program(3000);
  AckLog log;
  JobResult r = (*rig)->host->stream(job_of(program), log);
  REQUIRE(r.state == JobState::Failed);
  CHECK_THAT(r.error->message, Catch::Contains("reset"));
  CHECK(r.next_index < 1500);
  CHECK((*rig)->host->state() == SessionState::Operational);  // re-synchronised: M110, autoreports
  // The reset turned the heaters off: the resumed job reheats and re-homes X and Y first (without
  // the preamble the firmware refuses the cold extrusion and the host pauses).
  AckLog log2;
  JobParams resumed = job_of(program, r.next_index);
  resumed.preamble = resume_preamble(program, r.next_index, core::PrinterProfile{});
  REQUIRE_FALSE(resumed.preamble.empty());
  JobResult r2 = (*rig)->host->stream(resumed, log2);
  REQUIRE(r2.state == JobState::Completed);
  CHECK(r2.next_index == program.commands.size());
  // Record = file[0, a) + preamble + file[next_index, n): what the printer took but never
  // acknowledged (its queue at the reset) is at most BUFSIZE + the window.
  const auto record = job_commands((*rig)->sim->record());
  const std::size_t tail = program.commands.size() - r.next_index, pre = resumed.preamble.size();
  REQUIRE(record.size() >= program.commands.size() + pre);
  const std::size_t a = record.size() - tail - pre;
  CHECK(a >= r.next_index);
  CHECK(a - r.next_index <= 8);
  CHECK(std::equal(record.begin(), record.begin() + a, program.commands.begin()));
  CHECK(std::equal(record.end() - tail, record.end(), program.commands.begin() + r.next_index));
}

TEST_CASE("F22: reset on open and a bootloader that eats the first hellos", "[e2e][fault]") {
  RigOptions o;
  o.dialect.reset_on_open = true;
  o.dialect.boot_delay_s = 1.5;
  o.time_scale = 1;  // the bootloader window is wall time here
  o.busy_timeout_s = 3;
  auto rig = start_rig(o);
  REQUIRE(rig);           // the handshake got through the 1.5 s of discarded hellos
  GcodeCommands program;  // a few short moves: at 1x they take real time
  for (int i = 0; i < 30; ++i)
    program.commands.push_back(fmt::format("G1 X{} Y{} F12000", 10 + i % 5, 10 + i % 7));
  program.source_lines.assign(program.commands.size(), 1);
  AckLog log;
  JobResult r = (*rig)->host->stream(job_of(program), log);
  REQUIRE(r.state == JobState::Completed);
  CHECK(job_commands((*rig)->sim->record()) == program.commands);
}

TEST_CASE("F24: USB disconnect fails fast, the job resumes on the new tty", "[e2e][fault]") {
  RigOptions o;
  o.faults = fmt::format("disconnect@1500:{}", 0.5 * o.time_scale);  // away for 0.5 s of wall time
  o.use_link = true;
  auto rig = start_rig(o);
  REQUIRE(rig);
  const GcodeCommands program = make_program(2500, false);
  AckLog log;
  JobResult r = (*rig)->host->stream(job_of(program), log);
  REQUIRE(r.state == JobState::Failed);
  CHECK(r.error->code == core::ErrorCode::Device);
  CHECK((*rig)->host->state() == SessionState::Error);
  CHECK(r.next_index < 1500);
  core::Result<void> again = core::fail(core::ErrorCode::Device, "not tried");
  for (int i = 0; i < 50 && !again; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
    again = (*rig)->host->reconnect();
  }
  REQUIRE(again);
  AckLog log2;
  JobResult r2 = (*rig)->host->stream(job_of(program, r.next_index), log2);
  REQUIRE(r2.state == JobState::Completed);
  const auto record = job_commands((*rig)->sim->record());
  const std::size_t tail = program.commands.size() - r.next_index;
  REQUIRE(record.size() >= program.commands.size());
  const std::size_t a = record.size() - tail;
  CHECK(a - r.next_index <= 8);
  CHECK(std::equal(record.begin(), record.begin() + a, program.commands.begin()));
  CHECK(std::equal(record.begin() + a, record.end(), program.commands.begin() + r.next_index));
}

TEST_CASE("F27: thermal runaway halts the printer and fails the job", "[e2e][fault]") {
  RigOptions o;
  o.faults = "thermal_runaway@200";
  o.time_scale = 200;
  // The hot end cools as the heater fails: the firmware refuses cold extrusion first, and the
  // host pauses (retract, lift, park) until the runaway halts the printer.
  std::vector<std::string> after;
  fails_cleanly(o, core::ErrorCode::Device, "halted", 3000, &after);
  for (const auto& c : after) {
    INFO(c);
    CHECK((c == "M83" || c == "G91" || c == "G90" || c.rfind("G1 ", 0) == 0));
  }
}

TEST_CASE("F28: Marlin's Stopped state fails the job", "[e2e][fault]") {
  RigOptions o;
  o.faults = "stop@1000";
  fails_cleanly(o, core::ErrorCode::Device, "stopped");
}

TEST_CASE("F30: M112 goes out at once, with and without the emergency parser", "[e2e][fault]") {
  for (bool ep : {true, false}) {
    RigOptions o;
    o.dialect.emergency_parser = ep;
    o.time_scale = 5;  // moves take real time: the queue is full when M112 goes out
    auto rig = start_rig(o);
    REQUIRE(rig);
    const GcodeCommands program = make_program(3000, false);
    AckLog log;
    auto* host = (*rig)->host.get();
    log.on_ack = [&](std::size_t i) {
      if (i == 50) std::thread([host] { (void)host->emergency_stop(); }).detach();
    };
    JobResult r = host->stream(job_of(program), log);
    REQUIRE(r.state == JobState::Failed);
    CHECK_THAT(r.error->message, Catch::Contains("emergency"));
    CHECK(host->state() == SessionState::Error);
    CHECK(r.next_index < 200);
    for (int i = 0; i < 100 && !(*rig)->sim->status().killed; ++i)
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
    CHECK((*rig)->sim->status().killed);
  }
}

TEST_CASE("F31: pause parks and resume returns, the job stays exact", "[e2e][pause]") {
  RigOptions o;
  auto rig = start_rig(o);
  REQUIRE(rig);
  const GcodeCommands program = make_program(2000);
  AckLog log;
  auto* host = (*rig)->host.get();
  std::atomic<bool> paused_once{false};
  log.on_ack = [&](std::size_t i) {
    if (i == 1000 && !paused_once.exchange(true)) {
      host->pause();
      host->pause();  // no double pause
    }
  };
  class Watch final : public JobObserver {};
  std::thread resumer([&] {
    for (int i = 0; i < 400; ++i) {
      if (host->state() == SessionState::Paused) {
        std::this_thread::sleep_for(std::chrono::milliseconds(100));
        host->resume();
        return;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(25));
    }
  });
  JobResult r = host->stream(job_of(program), log);
  resumer.join();
  REQUIRE(r.state == JobState::Completed);
  CHECK(std::count(log.states.begin(), log.states.end(), SessionState::Paused) == 1);
  CHECK(std::count(log.states.begin(), log.states.end(), SessionState::Pausing) == 1);
  CHECK(log.contiguous);
  // Record = file[0, k) + park + return + file[k, n).
  const auto record = job_commands((*rig)->sim->record());
  std::size_t k = 0;
  while (k < program.commands.size() && record[k] == program.commands[k]) ++k;
  REQUIRE(k >= 1000);
  REQUIRE(k < program.commands.size());
  const std::size_t extra = record.size() - program.commands.size();
  CHECK(extra >= 6);
  CHECK(std::equal(record.begin() + k + extra, record.end(), program.commands.begin() + k));
  const std::vector<std::string> scripts(record.begin() + k, record.begin() + k + extra);
  CHECK(std::find(scripts.begin(), scripts.end(), "G91") != scripts.end());
  CHECK(std::any_of(scripts.begin(), scripts.end(),
                    [](const std::string& c) { return c.rfind("G92 E", 0) == 0 || c == "M83"; }));
}

TEST_CASE("F31: cancel turns heaters off and parks", "[e2e][pause]") {
  RigOptions o;
  auto rig = start_rig(o);
  REQUIRE(rig);
  const GcodeCommands program = make_program(3000);
  AckLog log;
  auto* host = (*rig)->host.get();
  log.on_ack = [&](std::size_t i) {
    if (i == 500) host->cancel();
  };
  JobResult r = host->stream(job_of(program), log);
  REQUIRE(r.state == JobState::Cancelled);
  CHECK(r.error->code == core::ErrorCode::Cancelled);
  CHECK(host->state() == SessionState::Operational);
  const auto record = job_commands((*rig)->sim->record());
  REQUIRE(record.size() > r.next_index);
  CHECK(std::equal(record.begin(), record.begin() + r.next_index, program.commands.begin()));
  const std::vector<std::string> tail(record.begin() + r.next_index, record.end());
  CHECK(std::find(tail.begin(), tail.end(), "M104 S0") != tail.end());
  CHECK(std::find(tail.begin(), tail.end(), "M140 S0") != tail.end());
  CHECK(tail.back() == "M84");
  const auto st = (*rig)->sim->status();
  CHECK(st.hotend_target_c == 0);
  CHECK(st.bed_target_c == 0);
}

TEST_CASE("F35 soak: 200,000 lines with mixed faults, zero lost, duplicated or reordered",
          "[e2e][soak][slow]") {
  RigOptions o;
  o.faults =
      "corrupt=0.00002,drop_line=0.0003,lost_ok=0.0003,resend=0.0002,wait=0.0005,glue=0.0005,noise=0.0005,"
      "rx_overflow=0.000005,stall@50000:1,stall@150000:1";
  o.comm_timeout_s = 1;
  auto r = print_exactly(o, 200000);
  CHECK(r.stats.resends_requested > 50);
  WARN(fmt::format("soak: {} lines sent, {} resends ({} collapsed), {} timeouts, {:.1f} s",
                   r.stats.lines_sent, r.stats.resends_requested, r.stats.resends_ignored, r.stats.timeouts,
                   r.elapsed_s));
}
