#include "run_workcell.hpp"

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <csignal>
#include <cstdio>
#include <iostream>
#include <memory>
#include <mutex>
#include <thread>

#include <unistd.h>

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include <moldcell/devices/workcell.hpp>
#include <moldcell/sim/simulator.hpp>

#include "common.hpp"

namespace moldcell::app {
namespace {

/// SIGTERM and SIGHUP stop `workcell run` as Ctrl-C does.
std::atomic<bool> g_stop_signal{false};
extern "C" void on_workcell_stop_signal(int) {
  g_stop_signal.store(true);
}

/// Ctrl-C (through TerminalProgress) or a stop signal.
class StopSignals final : public core::Progress {
 public:
  explicit StopSignals(const TerminalProgress& interrupt) : interrupt_(interrupt) {}
  void update(std::string_view, double) override {}
  bool cancelled() const override { return interrupt_.cancelled() || g_stop_signal.load(); }

 private:
  const TerminalProgress& interrupt_;
};

std::string progress_text(std::size_t next, std::size_t total) {
  return total ? fmt::format("{}/{} ({:.1f}%)", next, total,
                             100.0 * static_cast<double>(next) / static_cast<double>(total))
               : std::string("-");
}

// Live status: on a terminal one line per printer, redrawn in place every 0.5 s; otherwise (a log,
// a pipe), when plain_interval_s > 0, one plain line per printer every plain_interval_s.
class StatusBoard {
 public:
  StatusBoard(const devices::WorkcellRunner& runner, std::size_t lines, double plain_interval_s)
      : runner_(runner),
        lines_(lines),
        tty_(isatty(STDERR_FILENO) != 0),
        plain_interval_s_(plain_interval_s) {
    if (tty_ || plain_interval_s_ > 0) thread_ = std::thread([this] { loop(); });
  }
  ~StatusBoard() { stop(); }
  void stop() {
    {
      std::lock_guard lock(mutex_);
      stopping_ = true;
    }
    wake_.notify_all();
    if (thread_.joinable()) thread_.join();
  }

 private:
  void loop() {
    std::unique_lock lock(mutex_);
    bool drawn = false;
    const auto period = tty_ ? std::chrono::milliseconds(500)
                             : std::chrono::milliseconds(static_cast<long>(1000 * plain_interval_s_));
    while (!stopping_) {
      if (tty_ || drawn) draw(drawn);
      drawn = true;
      wake_.wait_for(lock, period, [this] { return stopping_; });
    }
    if (tty_) draw(drawn);
  }
  void draw(bool redraw) {
    std::string out;
    if (redraw && tty_) out += fmt::format("\x1b[{}A", lines_);
    for (const auto& s : runner_.snapshot()) {
      std::string line =
          fmt::format("{:<12.12} {:<10} {:<16.16} {:<22}", s.printer, s.state, s.job.empty() ? "-" : s.job,
                      s.total ? progress_text(s.next_index, s.total) : "-");
      if (s.hotend_c > 0) line += fmt::format(" {:5.1f}°C/{:4.1f}°C", s.hotend_c, s.bed_c);
      if (s.remaining_s >= 0) line += fmt::format(" {:.0f} s left", s.remaining_s);
      if (!s.message.empty()) line += "  " + s.message;
      out += (tty_ ? "\x1b[2K" : "") + line.substr(0, 200) + "\n";
    }
    std::fputs(out.c_str(), stderr);
    std::fflush(stderr);
  }

  const devices::WorkcellRunner& runner_;
  std::size_t lines_;
  bool tty_;
  double plain_interval_s_;
  std::mutex mutex_;
  std::condition_variable wake_;
  bool stopping_ = false;
  std::thread thread_;
};

}  // namespace

core::Result<sim::SimParams> sim_params(const devices::Workcell& cell, const devices::WorkcellPrinter& p) {
  const std::string ctx = fmt::format("{}: printer {}: sim", cell.file.string(), p.name);
  nlohmann::json j = nlohmann::json::parse(p.sim_json);
  sim::SimParams params;
  params.printer = p.profile;
  std::string faults;
  if (j.contains("faults")) {
    if (!j["faults"].is_string())
      return core::fail(core::ErrorCode::Config, ctx + ": \"faults\" must be a string");
    faults = j["faults"].get<std::string>();
    j.erase("faults");
  }
  if (j.contains("seed")) {
    if (!j["seed"].is_number_unsigned())
      return core::fail(core::ErrorCode::Config, ctx + ": \"seed\" must be a whole number >= 0");
    params.seed = j["seed"].get<std::uint64_t>();
    j.erase("seed");
  }
  // `"dialect": {"firmware": "marlin-1.1"}` applies that firmware's preset first.
  if (auto r = sim::read_sim_config(j, params, ctx); !r) return tl::unexpected(r.error());
  auto spec = sim::parse_faults(faults);
  if (!spec) return tl::unexpected(core::Error{spec.error().code, ctx + ": " + spec.error().message});
  params.faults = *spec;
  return params;
}

nlohmann::json job_json(const devices::JournalJob& j) {
  return {{"name", j.name},
          {"gcode", j.gcode},
          {"state", devices::to_string(j.state)},
          {"printer", j.printer},
          {"next_index", j.next_index},
          {"last_line_number", j.last_line_number},
          {"sent_limit", j.sent_limit},
          {"command_count", j.command_count},
          {"attempts", j.attempts},
          {"message", j.message}};
}

nlohmann::json report_json(const devices::WorkcellReport& r) {
  nlohmann::json out{{"jobs", nlohmann::json::array()},
                     {"events", nlohmann::json::array()},
                     {"done", r.done},
                     {"failed", r.failed},
                     {"cancelled", r.cancelled},
                     {"queued", r.queued},
                     {"interrupted", r.interrupted},
                     {"running", r.running},
                     {"controller_pid", r.controller_pid}};
  for (const auto& j : r.jobs) out["jobs"].push_back(job_json(j));
  for (const auto& e : r.events)
    out["events"].push_back({{"time", e.time_unix_s},
                             {"job", e.job},
                             {"printer", e.printer},
                             {"kind", e.kind},
                             {"detail", e.detail}});
  return out;
}

void print_report(const devices::WorkcellReport& r, bool json) {
  if (json) {
    std::cout << report_json(r).dump(2) << '\n';
    return;
  }
  for (const auto& j : r.jobs) {
    std::cout << fmt::format("{:<16} {:<10} {:<12} {}", j.name, devices::to_string(j.state),
                             j.printer.empty() ? "-" : j.printer,
                             progress_text(j.next_index, j.command_count));
    if (j.state == devices::JournalJobState::Printing && r.controller_pid != 0)
      std::cout << fmt::format("  running (pid {}): command {} acknowledged", r.controller_pid, j.next_index);
    else if (j.state == devices::JournalJobState::Printing)
      std::cout << fmt::format(
          "  interrupted: last acknowledged command {} (line {}), nothing sent from {} on", j.next_index,
          j.last_line_number, j.sent_limit);
    if (!j.message.empty()) std::cout << "  " << j.message;
    // Routine protocol events are counted here and logged (-v shows them live), not warned.
    if (auto st = r.job_stats.find(j.name); st != r.job_stats.end())
      std::cout << fmt::format("  ({} resend{} asked by the printer, {} lost ok{} recovered)",
                               st->second.resends_requested, st->second.resends_requested == 1 ? "" : "s",
                               st->second.timeouts, st->second.timeouts == 1 ? "" : "s");
    std::cout << '\n';
  }
  for (const auto& e : r.events)
    std::cout << fmt::format("  event {} {} {}: {}\n", e.kind, e.job, e.printer.empty() ? "-" : e.printer,
                             e.detail);
  if (r.controller_pid > 0)
    std::cout << fmt::format("controller: running (pid {})\n", r.controller_pid);
  else if (r.controller_pid < 0)
    std::cout << "controller: running (pid unknown)\n";
  std::cout << fmt::format("{} done, {} failed, {} cancelled, {} waiting", r.done, r.failed, r.cancelled,
                           r.queued);
  if (r.running) std::cout << fmt::format(", {} running", r.running);
  if (r.interrupted)
    std::cout << fmt::format(", {} interrupted (resumed or cancelled by the next `workcell run`)",
                             r.interrupted);
  std::cout << '\n';
}

core::Result<DriveOutcome> drive_workcell(devices::Workcell& cell, const DriveOptions& options) {
  // In-process simulators for "sim" printers without a port; they stop with the controller.
  std::vector<std::unique_ptr<sim::SimulatedPrinter>> sims;
  for (auto& p : cell.printers) {
    if (p.sim_json.empty() || !p.port.empty()) continue;
    auto params = sim_params(cell, p);
    if (!params) return tl::unexpected(params.error());
    if (!options.record_dir.empty()) params->record_path = options.record_dir / (p.name + ".jsonl");
    auto s = sim::SimulatedPrinter::start(*params);
    if (!s) return tl::unexpected(s.error());
    p.port = (*s)->port_path();
    sims.push_back(std::move(*s));
  }
  devices::WorkcellRunner runner(cell, options.run);
  TerminalProgress interrupt;
  g_stop_signal = false;
  std::signal(SIGTERM, on_workcell_stop_signal);
  std::signal(SIGHUP, on_workcell_stop_signal);
  StopSignals stop(interrupt);
  StatusBoard board(runner, cell.printers.size(), options.plain_status_interval_s);
  auto result = runner.run(stop);
  board.stop();
  std::signal(SIGTERM, SIG_DFL);
  std::signal(SIGHUP, SIG_DFL);
  for (auto& s : sims) s->stop();
  if (!result) return tl::unexpected(result.error());
  return DriveOutcome{std::move(*result), stop.cancelled()};
}

int drive_exit_code(const DriveOutcome& outcome, const std::string& again) {
  const auto& result = outcome.report;
  for (const auto& e : result.errors) std::cerr << "moldcell: " << e << '\n';
  if (!result.errors.empty()) return Internal;
  if (outcome.stopped) return Interrupted;
  if (result.failed > 0) return DeviceFailure;
  if (result.interrupted > 0) {
    std::cerr << "moldcell: " << result.interrupted << " job(s) interrupted (see their message); the next "
              << again << " resumes them\n";
    return DeviceFailure;
  }
  if (result.queued > 0) {
    std::cerr << "moldcell: " << result.queued
              << " job(s) still waiting: no working printer that fits them is free (see workcell status)\n";
    return DeviceFailure;
  }
  return Ok;
}

}  // namespace moldcell::app
