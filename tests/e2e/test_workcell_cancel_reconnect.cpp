// The workcell against simulated printers in this process: a user cancelling a running job
// (`workcell cancel`), and printers whose link drops mid-job (the catalogue's F24 disconnect and
// reappearance under a new pty, reached through a stable link path as /dev/serial/by-id is).

#include <catch2/catch.hpp>

#include <algorithm>
#include <chrono>
#include <fstream>
#include <optional>
#include <thread>

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include <moldcell/devices/workcell.hpp>

#include "../devices/temp_dir.hpp"
#include "host_sim_rig.hpp"

using namespace moldcell;

namespace {

constexpr double kTimeScale = 1000;

struct SimSpec {
  std::string name;
  std::string faults;
  bool usb_powered = true;
};

// Simulated printers (each behind a link path) and a workcell file with one job pinned to each.
struct LiveCell {
  test::TempDir dir{"moldcell-cell"};
  std::vector<std::unique_ptr<sim::SimulatedPrinter>> sims;
  devices::GcodeCommands program;
  devices::Workcell cell;

  LiveCell(const std::vector<SimSpec>& printers, const std::vector<std::pair<std::string, std::string>>& jobs,
           devices::GcodeCommands part = e2e::make_program(2000))
      : program(std::move(part)) {
    std::string gcode;
    for (const auto& c : program.commands) gcode += c + "\n";
    dir.write("part.gcode", gcode);
    dir.write("printer.json", R"({"name": "Sim 200", "bed_x_mm": 200, "bed_y_mm": 200, "max_z_mm": 200,
      "baud": 250000, "rx_buffer_bytes": 256, "command_buffer_lines": 8})");
    nlohmann::json file{
        {"name", "live"}, {"printers", nlohmann::json::array()}, {"jobs", nlohmann::json::array()}};
    for (const auto& spec : printers) {
      sim::SimParams sp;
      sp.printer.bed_x_mm = sp.printer.bed_y_mm = sp.printer.max_z_mm = 200;
      sp.printer.baud = 250000;
      sp.printer.rx_buffer_bytes = 256;
      sp.printer.command_buffer_lines = 8;
      sp.time_scale = kTimeScale;
      sp.pace_baud = false;
      sp.dialect.reset_on_open = false;  // native USB: a resume is possible
      sp.dialect.usb_powered = spec.usb_powered;
      sp.link_path = dir.path / (spec.name + ".tty");
      auto faults = sim::parse_faults(spec.faults);
      REQUIRE(faults);
      sp.faults = *faults;
      auto s = sim::SimulatedPrinter::start(sp);
      REQUIRE(s);
      sims.push_back(std::move(*s));
      file["printers"].push_back({{"name", spec.name},
                                  {"port", sp.link_path.string()},
                                  {"profile", "printer.json"},
                                  {"material", "PLA"}});
    }
    for (const auto& [job, printer] : jobs)
      file["jobs"].push_back(
          {{"name", job}, {"gcode", "part.gcode"}, {"material", "PLA"}, {"printer", printer}});
    auto loaded = devices::load_workcell(dir.write("cell.json", file.dump(2)));
    REQUIRE(loaded);
    cell = std::move(*loaded);
  }

  std::vector<std::string> record(std::size_t printer) const {
    return e2e::job_commands(sims[printer]->record());
  }

  devices::JournalJob job(const std::string& name) const {
    auto status = devices::read_workcell_status(cell.journal_path, 0);
    REQUIRE(status);
    for (const auto& j : status->jobs)
      if (j.name == name) return j;
    FAIL("no job " << name);
    return {};
  }

  std::vector<devices::JournalEvent> events() const {
    auto status = devices::read_workcell_status(cell.journal_path, 200);
    REQUIRE(status);
    return status->events;
  }
};

devices::WorkcellRunParams quick_params() {
  devices::WorkcellRunParams p;
  p.cancel_poll_s = 0.05;
  p.probe_timeout_s = 2;
  p.reconnect_timeout_s = 20;
  return p;
}

bool starts(const std::string& s, const std::string& prefix) {
  return s.rfind(prefix, 0) == 0;
}

}  // namespace

TEST_CASE(
    "workcell cancel: a running job is parked with its heaters off, the journal says cancelled, and no "
    "later run prints it again",
    "[e2e][workcell]") {
  LiveCell live({{"p1", ""}, {"p2", ""}}, {{"a", "p1"}, {"b", "p2"}, {"c", "p1"}});
  const std::size_t n = live.program.commands.size();
  {
    devices::WorkcellRunner runner(live.cell, quick_params());
    core::CancelFlag never;
    std::optional<core::Result<devices::WorkcellReport>> result;
    std::thread controller([&] { result = runner.run(never); });
    bool mid_job = false;
    for (int i = 0; i < 2000 && !mid_job; ++i) {
      std::this_thread::sleep_for(std::chrono::milliseconds(5));
      const auto snap = runner.snapshot();
      mid_job = snap[0].state == "printing" && snap[0].job == "a" && snap[0].next_index > 300;
    }
    REQUIRE(mid_job);
    // Nothing is printing on p3; c is queued behind a.
    CHECK_FALSE(devices::request_workcell_cancel(live.cell.journal_path, "", "p3"));
    auto ticket = devices::request_workcell_cancel(live.cell.journal_path, "", "p1", "the nozzle clogged");
    REQUIRE(ticket);
    CHECK(ticket->job == "a");
    CHECK(ticket->controller_running);
    CHECK_FALSE(ticket->cancelled);
    controller.join();
    REQUIRE(result);
    REQUIRE(*result);
  }
  const auto a = live.job("a");
  CHECK(a.state == devices::JournalJobState::Cancelled);
  CHECK_THAT(a.message, Catch::Contains("the nozzle clogged"));
  CHECK(a.attempts == 1);
  CHECK(a.next_index > 300);
  CHECK(a.next_index < n);
  CHECK(live.job("b").state == devices::JournalJobState::Done);
  CHECK(live.record(1) == live.program.commands);
  // p1 holds exactly the acknowledged commands (the lines in flight were drained), then the
  // cancel script: heaters and fan off, lift, park, motors off.
  const auto rec = live.record(0);
  REQUIRE(rec.size() > a.next_index);
  CHECK(
      std::equal(rec.begin(), rec.begin() + static_cast<long>(a.next_index), live.program.commands.begin()));
  const std::vector<std::string> tail(rec.begin() + static_cast<long>(a.next_index), rec.end());
  CHECK(std::find(tail.begin(), tail.end(), "M104 S0") != tail.end());
  CHECK(std::find(tail.begin(), tail.end(), "M140 S0") != tail.end());
  CHECK(std::find(tail.begin(), tail.end(), "M107") != tail.end());
  CHECK(tail.back() == "M84");
  CHECK(std::none_of(tail.begin(), tail.end(), [](const std::string& c) {
    return starts(c, "G1 X") && c.find('E') != std::string::npos;
  }));
  const auto st = live.sims[0]->status();
  CHECK(st.hotend_target_c == 0);
  CHECK(st.bed_target_c == 0);

  // c never started (p1 takes one job per run); with no controller running it is cancelled at once.
  REQUIRE(live.job("c").state == devices::JournalJobState::Queued);
  auto queued = devices::request_workcell_cancel(live.cell.journal_path, "c", "");
  REQUIRE(queued);
  CHECK(queued->cancelled);
  CHECK_FALSE(devices::request_workcell_cancel(live.cell.journal_path, "a", ""));  // already ended

  // A second run prints nothing again: no job is left, and p1 receives nothing.
  {
    devices::WorkcellRunner runner(live.cell, quick_params());
    core::CancelFlag never;
    auto again = runner.run(never);
    REQUIRE(again);
    CHECK(again->cancelled == 2);
    CHECK(again->done == 1);
    CHECK(again->queued == 0);
  }
  CHECK(live.job("a").attempts == 1);
  CHECK(live.job("c").attempts == 0);
  CHECK(live.record(0) == rec);
}

TEST_CASE(
    "a workcell printer that disconnects mid-job is found again and probed: a self-powered board resumes "
    "exactly, a USB-powered one that rebooted is stopped safely",
    "[e2e][workcell][fault]") {
  const std::string away = fmt::format("disconnect@1000:{}", 0.3 * kTimeScale);  // 0.3 s away on the wall
  LiveCell live({{"own_psu", away, /*usb_powered=*/false}, {"usb_bus", away, /*usb_powered=*/true}},
                {{"a", "own_psu"}, {"b", "usb_bus"}});
  devices::WorkcellRunner runner(live.cell, quick_params());
  core::CancelFlag never;
  auto report = runner.run(never);
  REQUIRE(report);
  const auto events = live.events();
  auto detail_of = [&](const std::string& kind, const std::string& job) {
    for (const auto& e : events)
      if (e.kind == kind && e.job == job) return e.detail;
    return std::string();
  };

  // The board that kept running: it told the probe which line it holds, and the job went on from
  // there — every command exactly once, in order.
  const auto a = live.job("a");
  INFO(a.message);
  CHECK(a.state == devices::JournalJobState::Done);
  CHECK(a.attempts == 2);
  CHECK(a.next_index == live.program.commands.size());
  CHECK_FALSE(detail_of("disconnected", "a").empty());
  CHECK_THAT(detail_of("recovered", "a"), Catch::Contains("disconnected: the printer holds commands [0, "));
  CHECK(live.sims[0]->record().summary.disconnects == 1);
  CHECK(live.record(0) == live.program.commands);

  // The board that lost power with the link restarted its line counter: never resumed blind.
  const auto b = live.job("b");
  INFO(b.message);
  CHECK(b.state == devices::JournalJobState::Cancelled);
  CHECK(b.attempts == 1);
  CHECK_THAT(b.message, Catch::Contains("disconnected and not resumable") && Catch::Contains("restarted"));
  const auto rec = live.record(1);
  REQUIRE(rec.size() >= 4);
  const std::vector<std::string> tail(rec.end() - 4, rec.end());
  CHECK(tail == std::vector<std::string>{"M104 S0", "M140 S0", "M107", "M84"});
  CHECK(std::equal(rec.begin(), rec.end() - 4, live.program.commands.begin()));
  CHECK(rec.size() - 4 >= b.next_index);
}

namespace {

/// Cancels (as Ctrl-C does) once the first simulator has taken `after` job commands.
class StopAfter final : public core::Progress {
 public:
  StopAfter(const LiveCell& cell, std::size_t after) : cell_(cell), after_(after) {}
  void update(std::string_view, double) override {}
  bool cancelled() const override { return cell_.record(0).size() >= after_; }

 private:
  const LiveCell& cell_;
  std::size_t after_;
};

}  // namespace

TEST_CASE(
    "a stopped controller (Ctrl-C, SIGTERM) leaves its jobs interrupted and resumable, and the next run "
    "resumes them with a reheat and rehome preamble",
    "[e2e][workcell]") {
  LiveCell live({{"a", ""}}, {{"part", "a"}});
  const std::size_t n = live.program.commands.size();
  {
    devices::WorkcellRunner runner(live.cell, quick_params());
    StopAfter stop(live, 600);
    auto report = runner.run(stop);
    REQUIRE(report);
  }
  const auto stopped = live.job("part");
  INFO(stopped.message);
  REQUIRE(stopped.state == devices::JournalJobState::Interrupted);
  CHECK_THAT(stopped.message, Catch::Contains("resumes it there"));
  CHECK(stopped.next_index >= 500);
  CHECK(stopped.next_index < n);
  const auto first = live.record(0);
  // Stopped cleanly: heaters off and parked after the job's last command that went out.
  CHECK(std::find(first.begin(), first.end(), "M104 S0") != first.end());
  {
    devices::WorkcellRunner runner(live.cell, quick_params());
    core::NullProgress never;
    auto report = runner.run(never);
    REQUIRE(report);
    CHECK(report->done == 1);
  }
  const auto done = live.job("part");
  CHECK(done.state == devices::JournalJobState::Done);
  CHECK(done.attempts == 2);
  const auto all = live.record(0);
  const auto preamble =
      std::find(all.begin() + static_cast<std::ptrdiff_t>(first.size()), all.end(), "G28 X Y");
  REQUIRE(preamble != all.end());
  // After the preamble: exactly the job from the resume point on.
  const auto tail_start = all.end() - static_cast<std::ptrdiff_t>(n - stopped.next_index);
  CHECK(tail_start > preamble);
  CHECK(std::equal(tail_start, all.end(),
                   live.program.commands.begin() + static_cast<std::ptrdiff_t>(stopped.next_index)));
  // Every command before the resume point had already gone to the printer in the first run.
  CHECK(std::equal(live.program.commands.begin(),
                   live.program.commands.begin() + static_cast<std::ptrdiff_t>(stopped.next_index),
                   first.begin()));
}

namespace {

/// quick_params() with a journal whose `write` SQLite refuses (JournalParams::fail_write).
devices::WorkcellRunParams failing_journal(const std::string& write) {
  devices::WorkcellRunParams p = quick_params();
  p.journal.fail_write = [write](std::string_view w) { return w == write; };
  return p;
}

bool mentions(const std::vector<std::string>& errors, const std::string& text) {
  return std::any_of(errors.begin(), errors.end(),
                     [&](const std::string& e) { return e.find(text) != std::string::npos; });
}

}  // namespace

TEST_CASE("a job the journal cannot start fails visibly and nothing of it reaches the printer",
          "[e2e][workcell][journal]") {
  LiveCell live({{"p1", ""}}, {{"a", "p1"}});
  devices::WorkcellRunner runner(live.cell, failing_journal("start_job"));
  core::CancelFlag never;
  auto report = runner.run(never);
  REQUIRE(report);
  INFO(fmt::format("{} errors", report->errors.size()));
  CHECK(mentions(report->errors, "job a was not started on p1"));
  CHECK(mentions(report->errors, "readonly"));  // SQLite's own refusal, passed on
  CHECK(live.record(0).empty());                // no job command was sent
  CHECK(live.job("a").state == devices::JournalJobState::Queued);
  CHECK(live.job("a").attempts == 0);
}

TEST_CASE(
    "a job end the journal cannot record is reported, and a journal failure during the recovery that "
    "follows still turns the heaters off",
    "[e2e][workcell][journal]") {
  LiveCell live({{"p1", ""}}, {{"a", "p1"}});
  const std::size_t n = live.program.commands.size();
  {
    devices::WorkcellRunner runner(live.cell, failing_journal("finish_job"));
    core::CancelFlag never;
    auto report = runner.run(never);
    REQUIRE(report);
    CHECK(mentions(report->errors, "job a ended done"));
    CHECK(mentions(report->errors, "the journal could not record it"));
  }
  CHECK(live.record(0) == live.program.commands);
  // The end was not recorded: the journal still has the job streaming, as after a crash.
  CHECK(live.job("a").state == devices::JournalJobState::Printing);
  const auto heated = live.sims[0]->status();
  REQUIRE(heated.hotend_target_c > 0);  // the job heats and leaves its heaters on
  REQUIRE(heated.bed_target_c > 0);

  // The next run probes the printer (it holds every command) but cannot record the position:
  // it must not print on, and it must not leave the heaters on either.
  {
    devices::WorkcellRunner runner(live.cell, failing_journal("set_position"));
    core::CancelFlag never;
    auto report = runner.run(never);
    REQUIRE(report);
    CHECK(mentions(report->errors, "readonly"));
  }
  const auto rec = live.record(0);
  REQUIRE(rec.size() > n);
  CHECK(std::equal(live.program.commands.begin(), live.program.commands.end(), rec.begin()));
  const std::vector<std::string> after(rec.begin() + static_cast<long>(n), rec.end());
  CHECK(after == std::vector<std::string>{"M104 S0", "M140 S0", "M107", "M84"});
  const auto st = live.sims[0]->status();
  CHECK(st.hotend_target_c == 0);
  CHECK(st.bed_target_c == 0);
  const auto a = live.job("a");
  CHECK(a.state == devices::JournalJobState::Cancelled);
  CHECK_THAT(a.message, Catch::Contains("the journal could not record it"));
}

TEST_CASE(
    "a cold extrusion in workcell run ends the job interrupted at the first refused move, and the next run "
    "reheats and finishes it",
    "[e2e][workcell]") {
  std::string text = "M104 S200\nG28\nG90\nM83\nG1 Z0.3 F600\n";  // no M109: the first move is refused
  for (int i = 0; i < 400; ++i)
    text += fmt::format("G1 X{:.2f} Y{:.2f} E0.05 F1200\n", 20 + i % 100 + 0.01 * i, 30.0);
  LiveCell live({{"p1", ""}}, {{"a", "p1"}}, devices::parse_gcode_commands(text));
  const std::size_t n = live.program.commands.size();
  {
    devices::WorkcellRunner runner(live.cell, quick_params());
    core::CancelFlag never;
    auto report = runner.run(never);
    REQUIRE(report);
    CHECK(report->errors.empty());
    CHECK(report->interrupted == 1);
  }
  const auto a = live.job("a");
  INFO(a.message);
  CHECK(a.state == devices::JournalJobState::Interrupted);
  CHECK(a.next_index == 5);  // the first extruding move: it and those after it ran dry
  CHECK_THAT(a.message, Catch::Contains("refused to extrude at line 6") && Catch::Contains("target 200"));
  const auto parked = live.sims[0]->status();
  CHECK(parked.hotend_target_c == 0);  // parked with the heaters off, not left waiting hot
  const std::size_t before = live.record(0).size();
  {
    devices::WorkcellRunner runner(live.cell, quick_params());
    core::CancelFlag never;
    auto report = runner.run(never);
    REQUIRE(report);
    CHECK(report->done == 1);
  }
  CHECK(live.job("a").state == devices::JournalJobState::Done);
  const auto rec = live.record(0);
  REQUIRE(rec.size() > before + (n - 5));
  const std::vector<std::string> resumed(rec.begin() + static_cast<long>(before), rec.end());
  // Reheated to the job's target before the refused move went again, then the rest in order.
  const auto reheat = std::find(resumed.begin(), resumed.end(), "M109 S200");
  REQUIRE(reheat != resumed.end());
  CHECK(std::equal(live.program.commands.begin() + 5, live.program.commands.end(),
                   rec.end() - static_cast<long>(n - 5)));
}
