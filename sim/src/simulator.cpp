// The simulated printer: the three layers (link.hpp, protocol.hpp, machine.hpp) wired together,
// the life cycle (boot, reset, disconnect, kill), the faults that act on accepted lines, and the
// printer's step on the shared event loop (runner.hpp).
//
// Times are wall seconds since start (double); simulated time is wall time × time_scale, so a
// simulated duration d lasts d / time_scale on the wall. Machine events and byte arrivals are
// processed at their exact due times, in time order, so the simulated timeline does not depend
// on how late the thread wakes.

#include <moldcell/sim/simulator.hpp>

#include <algorithm>
#include <atomic>
#include <filesystem>
#include <mutex>

#include <fmt/format.h>

#include <moldcell/core/log.hpp>

#include "fault_plan.hpp"
#include "gcode.hpp"
#include "link.hpp"
#include "machine.hpp"
#include "protocol.hpp"
#include "runner.hpp"
#include "util.hpp"

namespace moldcell::sim {

using detail::kInf;

class SimulatedPrinter::Impl final : public detail::EventSource,
                                     private detail::ProtocolHost,
                                     private detail::MachineHost {
 public:
  explicit Impl(const SimParams& p)
      : p_(p),
        scale_(p.time_scale),
        faults_(p_.faults, p_.seed, summary_),
        link_(p_, faults_, summary_),
        protocol_(p_, faults_, summary_, *this),
        machine_(p_, summary_, record_, *this) {}

  ~Impl() override { stop(); }

  core::Result<void> open_initial() {
    if (auto r = link_.open(); !r) return r;
    t0_wall_ = detail::wall_clock();
    if (p_.on_port) p_.on_port(link_.port_path());
    // A board that does not reset on open booted at power-on, before any host listened.
    if (!p_.dialect.reset_on_open) {
      reboot(0, false);
      boot_end_ = kInf;  // its banner went to nobody
    }
    return {};
  }

  core::Result<void> start_running() {
    auto r = detail::Runner::shared();
    if (!r) return tl::unexpected(r.error());
    runner_ = *r;
    runner_->add(this);
    return {};
  }

  void stop() {
    if (stopped_.exchange(true)) return;
    if (runner_) runner_->remove(this);
    runner_.reset();
    std::lock_guard lk(mu_);
    link_.close();
    record_.summary = summary_;
    machine_.fill_summary(record_.summary);
    if (!p_.record_path.empty()) {
      if (auto r = write_record(record_, p_.record_path); !r)
        core::logger("sim")->error("{}", r.error().message);
    }
  }

  std::string port_path() const {
    std::lock_guard lk(mu_);
    return link_.port_path();
  }

  PrintRecord record() const {
    std::lock_guard lk(mu_);
    PrintRecord r = record_;
    r.summary = summary_;
    machine_.fill_summary(r.summary);
    return r;
  }

  SimStatus status() const {
    std::lock_guard lk(mu_);
    SimStatus s;
    s.port_path = link_.port_path();
    s.host_connected = link_.host_connected();
    s.last_line = protocol_.last_line();
    const double now_sim = (detail::wall_clock() - t0_wall_) * scale_;
    machine_.fill_status(s, now_sim);
    s.sim_time_s = now_sim;
    s.tx_backlog_bytes = link_.backlog_bytes();
    return s;
  }

  // ---------------------------------------------------------------- the event loop's step
  double step(double wall, const detail::MasterPoll& mp, int& fd, short& events) override {
    std::lock_guard lk(mu_);
    const double now = wall - t0_wall_;
    service(now, mp);
    fd = -1;
    events = 0;
    if (link_.master() >= 0 && link_.host_connected()) {
      fd = link_.master();
      events = link_.poll_events(now);
    }
    return t0_wall_ + std::min(next_event_time(), link_.next_deadline(now));
  }

 private:
  /// The next machine timer, or the next line end on the wire: bytes before it change nothing
  /// visible until it arrives, so the thread need not wake for each of them (they are still
  /// delivered in time order, at their own due times).
  double next_event_time() const { return std::min(next_timer(), link_.next_line_end_due()); }

  double next_timer() const { return std::min({machine_.next_time(), reappear_at_, boot_end_}); }

  void service(double now, const detail::MasterPoll& mp) {
    switch (link_.check_connection(now, mp, t0_wall_)) {
      case detail::Link::Change::Opened:
        if (p_.dialect.reset_on_open) reboot(now, booted_once_);
        break;
      case detail::Link::Change::Closed:
      case detail::Link::Change::None:
        break;
    }
    if (link_.master() >= 0 && link_.host_connected() && link_.can_read(now) &&
        (mp.readable || !mp.valid || mp.fd != link_.master()))
      link_.read(now);
    // Output the host took since the last round frees a loop blocked on it.
    link_.flush(now);
    // Timers and byte arrivals, in time order.
    for (int guard = 0; guard < 1000000; ++guard) {
      const double tm = next_timer();
      const double tw = link_.next_byte_due();
      const double t = std::min(tm, tw);
      if (!(t <= now)) break;
      if (tw <= tm) {
        const char c = link_.pop_byte();
        deliver(c, tw);
        // Only a completed line (or an emergency command) can change the machine's state.
        if ((c == '\n' || c == '\r') && powered_) machine_.pump(t);
      } else {
        // The loop's own work first: a loop that was blocked on its output goes on with its
        // command before a report due meanwhile takes the wire again (Marlin's loop does both in
        // one pass, so reports cannot starve the commands).
        if (powered_) machine_.pump(t);
        on_timers(tm);
        if (powered_) machine_.pump(t);
      }
    }
    link_.flush(now);
  }

  void deliver(char c, double t) {
    if (t < boot_window_end_ || machine_.killed() || !powered_) return;
    protocol_.deliver(c, t);
  }

  void on_timers(double t) {
    if (boot_end_ <= t) banner(t);
    if (reappear_at_ <= t) reappear(t);
    machine_.on_timers(t);
  }

  // ---------------------------------------------------------------- life cycle
  void reboot(double t, bool count_reset) {
    if (count_reset) ++summary_.resets;
    booted_once_ = true;
    powered_ = true;
    link_.clear_silence();
    protocol_.clear_rx();
    protocol_.reset();
    machine_.reboot(t);
    boot_window_end_ = t + p_.dialect.boot_delay_s / scale_;
    boot_end_ = boot_window_end_;
  }

  void banner(double t) {
    boot_end_ = kInf;
    emit("start", t);
    emit("echo:" + detail::firmware_name(p_.dialect), t);
    emit("echo: Last Updated: 2023-07-20 | Author: (moldcell, simulated printer)", t);
    emit("echo:Compiled: Jul 20 2023", t);
    emit(fmt::format("echo: Free Memory: 2048  PlannerBufferBytes: {}", machine_.planner_capacity() * 80), t);
  }

  void disconnect(double t, double after_s) {
    ++summary_.disconnects;
    link_.disconnect(t);
    reappear_at_ = t + after_s / scale_;
    // A USB-powered board loses power with its connection; a self-powered one runs on.
    if (p_.dialect.usb_powered) {
      powered_ = false;
      protocol_.clear_rx();
      machine_.halt();
    }
  }

  void reappear(double t) {
    reappear_at_ = kInf;
    if (auto r = link_.reappear(); !r) core::logger("sim")->error("{}", r.error().message);
    if (link_.master() < 0) return;
    if (p_.on_port) p_.on_port(link_.port_path());
    if (!p_.dialect.reset_on_open && p_.dialect.usb_powered) reboot(t, true);
  }

  // ---------------------------------------------------------------- output
  void emit(std::string line, double t) override {
    if (!link_.can_write() || !powered_) return;
    if (faults_.fire_line(FaultKind::Noise, protocol_.last_line())) {
      // NULs, a Latin-1 byte and a CRLF-terminated line before the real one.
      link_.write(std::string("\0\0\x80\r\n", 5), t);
      line += '\r';
    }
    line += '\n';
    link_.write(line, t);
  }

  // ---------------------------------------------------------------- ProtocolHost
  bool can_take_line(double t) const override { return machine_.can_take_line(t); }

  void accept(std::string body, std::int64_t n, bool fragment, double t) override {
    detail::Command c;
    c.text = std::move(body);
    c.n = n;
    c.lost_ok = faults_.fire_line(FaultKind::LostOk, n);
    // An unnumbered line without a command word (the tail `66 Y87.813 E0.03329` of a line cut by
    // an RX flush, or a line whose `N` was damaged: `n462 G1 ...`) is answered `Unknown command`
    // and runs nothing: it is not a command of the record. One with a command word runs.
    const bool runs = n >= 0 || parse_gcode(c.text).has_value();
    if (runs) record_.commands.push_back(c.text);
    if (fragment) {
      record_.fragments.push_back(c.text);
      ++(runs ? summary_.fragments_executed : summary_.fragments_refused);
    } else if (!runs) {
      record_.unreadable.push_back(c.text);
      ++summary_.unreadable_lines;
    }
    machine_.accept(std::move(c), t);
    // Faults that act after the line was taken.
    if (const FaultItem* f = faults_.fire_line_item(FaultKind::Stall, n))
      link_.stall_until(t + (f->value >= 0 ? f->value : 5) / scale_);
    if (faults_.fire_line(FaultKind::Awol, n)) link_.go_awol();
    if (faults_.fire_line(FaultKind::ThermalRunaway, n)) machine_.break_hotend(t);
    if (faults_.fire_line(FaultKind::Stop, n)) machine_.enter_stopped(t);
    if (faults_.fire_line(FaultKind::Wait, n)) emit("wait", t);
    if (const FaultItem* f = faults_.fire_line_item(FaultKind::Garbage, n)) {
      const int count = static_cast<int>(f->value >= 0 ? f->value : 16);
      std::string g;
      for (int i = 0; i < count; ++i)
        g += static_cast<char>(std::uniform_int_distribution<int>(0x80, 0xfe)(faults_.rng()));
      emit(g, t);
    }
    if (faults_.fire_line(FaultKind::ResendCurrent, n) && n >= 0) {
      emit(p_.dialect.resend_format == "teacup" ? fmt::format("rs {}", n + 1)
                                                : fmt::format("Resend: {}", n + 1),
           t);
      ++summary_.resends_sent;
    }
    if (const FaultItem* f = faults_.fire_line_item(FaultKind::Disconnect, n))
      disconnect(t, f->value >= 0 ? f->value : 2);
  }

  void emergency(Emergency e, double t) override {
    switch (e) {
      case Emergency::Kill:
        machine_.kill(t, {});
        break;
      case Emergency::Release:
        machine_.release(true);
        break;
      case Emergency::QuickStop:
        machine_.quickstop(t);
        break;
      case Emergency::PromptResponse:
        machine_.release(false);
        break;
    }
  }

  bool halted() const override { return machine_.killed(); }
  void external_reset(double t) override { reboot(t, true); }
  Free free_slots() const override {
    return {machine_.planner_free(), machine_.queue_free(), machine_.planner_capacity(),
            machine_.queue_capacity()};
  }

  // ---------------------------------------------------------------- MachineHost
  void send_ok(std::int64_t n, double t) override { protocol_.send_ok(n, t); }
  void read_rx(double t) override { protocol_.read_rx(t); }
  bool rx_pending() const override { return !protocol_.rx_empty(); }
  void request_resend(double t) override { protocol_.request_resend(t); }
  void set_last_line(std::int64_t n) override { protocol_.set_last_line(n); }
  double writer_free_at() const override { return link_.writer_free_at(); }
  void flush_rx() override { protocol_.clear_rx(); }

  const SimParams p_;
  const double scale_;
  mutable std::mutex mu_;
  std::shared_ptr<detail::Runner> runner_;
  std::atomic<bool> stopped_{false};
  double t0_wall_ = 0;
  bool booted_once_ = false;
  bool powered_ = false;
  double reappear_at_ = kInf;
  double boot_end_ = kInf, boot_window_end_ = 0;

  PrintRecord record_;
  SimSummary summary_;
  detail::FaultPlan faults_;
  detail::Link link_;
  detail::Protocol protocol_;
  detail::Machine machine_;
};

// ------------------------------------------------------------------ SimulatedPrinter

SimulatedPrinter::SimulatedPrinter(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}

SimulatedPrinter::~SimulatedPrinter() {
  if (impl_) impl_->stop();
}

core::Result<std::unique_ptr<SimulatedPrinter>> SimulatedPrinter::start(const SimParams& params) {
  if (!(params.time_scale >= 0.01 && params.time_scale <= 1e6))
    return core::fail(core::ErrorCode::Config,
                      fmt::format("sim: time_scale {} is outside 0.01..1e6", params.time_scale));
  if (!(params.link_time_scale >= 1 && params.link_time_scale <= 1000))
    return core::fail(core::ErrorCode::Config,
                      fmt::format("sim: link_time_scale {} is outside 1..1000", params.link_time_scale));
  if (params.printer.baud <= 0)
    return core::fail(core::ErrorCode::Config,
                      fmt::format("sim: baud {} must be positive", params.printer.baud));
  if (params.dialect.resend_format != "marlin" && params.dialect.resend_format != "teacup")
    return core::fail(core::ErrorCode::Config, "sim: resend_format '" + params.dialect.resend_format +
                                                   "' is not one of marlin, teacup");
  if (params.dialect.tx_buffer_bytes < 0 || params.dialect.command_cpu_s < 0 || params.dialect.move_cpu_s < 0)
    return core::fail(core::ErrorCode::Config,
                      "sim: tx_buffer_bytes, command_cpu_s and move_cpu_s must be >= 0");
  if (!params.record_path.empty()) {
    const auto parent = params.record_path.parent_path();
    std::error_code ec;
    if (std::filesystem::is_directory(params.record_path, ec))
      return core::fail(core::ErrorCode::Config,
                        "sim: --record " + params.record_path.string() + " is a folder");
    if (!parent.empty() && !std::filesystem::is_directory(parent, ec))
      return core::fail(core::ErrorCode::Config, "sim: --record " + params.record_path.string() +
                                                     ": the folder " + parent.string() + " does not exist");
  }
  auto impl = std::make_unique<Impl>(params);
  if (auto r = impl->open_initial(); !r) return tl::unexpected(r.error());
  if (auto r = impl->start_running(); !r) return tl::unexpected(r.error());
  return std::unique_ptr<SimulatedPrinter>(new SimulatedPrinter(std::move(impl)));
}

std::string SimulatedPrinter::port_path() const {
  return impl_->port_path();
}
void SimulatedPrinter::stop() {
  impl_->stop();
}
PrintRecord SimulatedPrinter::record() const {
  return impl_->record();
}
SimStatus SimulatedPrinter::status() const {
  return impl_->status();
}

}  // namespace moldcell::sim
