// The simulated printer: a pty front end, a byte-paced link, Marlin 2.1's serial protocol and
// a machine model (command ring, planner, heaters). One thread per printer sleeps in poll() until
// the next byte, timer or block end is due; nothing busy-waits.
//
// Times are wall seconds since start (double); simulated time is wall time × time_scale, so a
// simulated duration d lasts d / time_scale on the wall. Machine events are processed at their
// exact due times, in order with the byte arrivals, so the simulated timeline does not depend on
// how late the thread wakes.

#include <moldcell/sim/simulator.hpp>

#include <fcntl.h>
#include <poll.h>
#include <sys/eventfd.h>
#include <termios.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstring>
#include <deque>
#include <limits>
#include <mutex>
#include <optional>
#include <random>
#include <set>
#include <thread>

#include <fmt/format.h>

#include <moldcell/core/log.hpp>
#include <moldcell/sim/motion.hpp>

#include "gcode.hpp"

namespace moldcell::sim {

class Runner;

namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();
constexpr const char* kFirmware = "Marlin 2.1.2.1 (moldcell simulator)";
/// Marlin's MAX_CMD_SIZE: characters of a line beyond it are discarded.
constexpr std::size_t kMaxLine = 95;
/// Bytes read from the pty but not yet delivered over the simulated wire: the host driver's
/// transmit buffer. Beyond it the host's write() blocks, as on a real port.
constexpr std::size_t kWireBacklog = 4096;
/// Output kept while the host does not read; beyond it output is dropped.
constexpr std::size_t kTxBacklog = 1 << 20;
/// How long an idle machine waits for more planner blocks before it starts with the ones it
/// has (Marlin's BLOCK_DELAY_FOR_1ST_MOVE plays this role), wall s.
constexpr double kGatherWall = 0.02;
/// How often the pty is checked for a host opening it while none holds it, wall s.
constexpr double kOpenPollWall = 0.01;
/// Marlin defaults: TEMP_WINDOW / TEMP_BED_WINDOW (°C), TEMP_RESIDENCY_TIME /
/// TEMP_BED_RESIDENCY_TIME (s), THERMAL_PROTECTION_PERIOD (s) and HYSTERESIS (°C),
/// WATCH_TEMP_PERIOD (s), EXTRUDE_MAXLENGTH (mm).
constexpr double kTempWindow = 1, kHotendResidency = 10, kBedResidency = 10;
constexpr double kRunawayPeriod = 40, kRunawayHysteresis = 4, kWatchPeriod = 20;
constexpr double kExtrudeMaxLength = 200;
/// Homing: HOMING_FEEDRATE_MM_M {50*60, 50*60, 4*60} as mm/s, HOMING_BUMP_MM, HOMING_BUMP_DIVISOR.
constexpr double kHomeSpeed[3] = {50, 50, 4}, kHomeBump[3] = {5, 5, 2}, kHomeBumpDivisor[3] = {2, 2, 4};
/// Steps per mm for M114's Count line (Marlin's DEFAULT_AXIS_STEPS_PER_UNIT).
constexpr double kStepsPerMm[3] = {80, 80, 400};
/// Marlin's ARC_SUPPORT: MM_PER_ARC_SEGMENT.
constexpr double kArcSegmentMm = 1;

double wall_clock() {
  using namespace std::chrono;
  return duration<double>(steady_clock::now().time_since_epoch()).count();
}

std::string trim(std::string_view s) {
  while (!s.empty() && (s.front() == ' ' || s.front() == '\t')) s.remove_prefix(1);
  while (!s.empty() && (s.back() == ' ' || s.back() == '\t')) s.remove_suffix(1);
  return std::string(s);
}

long leading_long(std::string_view s, std::size_t pos) {
  // strtol semantics on a non-terminated view: optional sign, digits; 0 when none.
  long v = 0;
  bool neg = false;
  if (pos < s.size() && (s[pos] == '-' || s[pos] == '+')) neg = s[pos++] == '-';
  while (pos < s.size() && s[pos] >= '0' && s[pos] <= '9') v = v * 10 + (s[pos++] - '0');
  return neg ? -v : v;
}

/// First-order heater: the temperature approaches the target (heater on) or the ambient.
struct Heater {
  double temp_c = 22, target_c = 0, tau_s = 40, ambient_c = 22, max_c = 285;
  double t_sim = 0;
  bool broken = false;  ///< thermal-runaway fault: no heating power any more

  double goal() const { return target_c > 0 && !broken ? target_c : ambient_c; }
  void advance(double t) {
    if (t <= t_sim) return;
    const double g = goal();
    temp_c = g + (temp_c - g) * std::exp(-(t - t_sim) / tau_s);
    t_sim = t;
  }
  /// Simulated seconds from now until |temp - target| <= window (inf when it never gets there).
  double time_to_window(double window) const {
    const double gap = std::abs(temp_c - target_c);
    if (gap <= window) return 0;
    if (broken || target_c <= 0) return kInf;
    return tau_s * std::log(gap / window);
  }
  /// Simulated seconds until the temperature falls to `level` (inf if it never does).
  double time_to_fall_to(double level) const {
    const double g = goal();
    if (temp_c <= level) return 0;
    if (g >= level) return kInf;
    return tau_s * std::log((temp_c - g) / (level - g));
  }
  int power() const {
    if (target_c <= 0 || broken) return 0;
    return temp_c < target_c - 2 ? 127 : 64;
  }
};

enum class HeadState { Fresh, Moving, Drain, Timed, Temp, User };

struct Command {
  std::string text;       ///< without N and checksum
  std::int64_t n = -1;    ///< line number, -1 when unnumbered
  bool lost_ok = false;   ///< a lost_ok fault eats this command's ok
};

/// The geometry of a planner block, kept beside it for the record.
struct MoveMeta {
  core::Vec3 start, end;
  double filament_mm = 0;
};

struct TxChunk {
  std::string bytes;
  double due = 0;  ///< wall time when its last byte has crossed the wire
};

struct WireByte {
  char c;
  double due;  ///< wall time when the byte is in the firmware's RX register
};

}  // namespace

/// The event loop shared by every simulated printer of the process: one thread sleeps in ppoll
/// on all their ptys until the earliest deadline of any of them, then lets each handle what is
/// due. Created with the first printer and gone with the last, so 32 printers cost one thread
/// and their wake-ups coincide.
class Runner {
 public:
  static std::shared_ptr<Runner> shared();
  ~Runner();
  void add(SimulatedPrinter::Impl* printer);
  /// Returns once the loop will not touch `printer` again.
  void remove(SimulatedPrinter::Impl* printer);

 private:
  Runner();
  void run();
  void wake();

  std::mutex mu_;  // the printer list; held while the printers are stepped, not while polling
  std::vector<SimulatedPrinter::Impl*> printers_;
  int wake_fd_ = -1;
  std::atomic<bool> quit_{false};
  std::thread thread_;
};

class SimulatedPrinter::Impl {
  friend class Runner;

 public:
  explicit Impl(const SimParams& p)
      : p_(p), scale_(p.time_scale), rng_(p.seed), planner_(MotionLimits::from_profile(p.printer)) {
    byte_s_ = p.pace_baud ? 10.0 / p.printer.baud : 0.0;
    bufsize_ = std::max(1, p.printer.command_buffer_lines);
    planner_capacity_ = std::max(1, p.printer.planner_buffer_moves - 1);
    rx_capacity_ = static_cast<std::size_t>(std::max(1, p.printer.rx_buffer_bytes));
    hotend_.tau_s = p.printer.hotend_time_constant_s;
    bed_.tau_s = p.printer.bed_time_constant_s;
    hotend_.max_c = p.printer.max_hotend_temp_c;
    bed_.max_c = p.printer.max_bed_temp_c;
    for (Heater* h : {&hotend_, &bed_}) h->temp_c = h->ambient_c = p.ambient_c;
    fired_.assign(p.faults.items.size(), false);
    busy_interval_s_ = p.dialect.busy_interval_s;
  }

  ~Impl() { stop(); }

  core::Result<void> open_initial() {
    auto m = open_pty();
    if (!m) return tl::unexpected(m.error());
    master_ = *m;
    port_path_ = slave_name_of(master_);
    if (auto r = update_link(); !r) return r;
    t0_wall_ = wall_clock();
    if (p_.on_port) p_.on_port(port_path_);
    // A board that does not reset on open booted at power-on, before any host listened.
    if (!p_.dialect.reset_on_open) {
      reboot(0, false);
      boot_end_ = kInf;  // its banner went to nobody
    }
    return {};
  }

  void start_running() {
    runner_ = Runner::shared();
    if (runner_) runner_->add(this);
  }

  void stop() {
    if (stopped_.exchange(true)) return;
    if (runner_) runner_->remove(this);
    runner_.reset();
    std::lock_guard lk(mu_);
    if (master_ >= 0) ::close(master_);
    if (spare_master_ >= 0) ::close(spare_master_);
    master_ = spare_master_ = -1;
    if (!p_.link_path.empty()) {
      std::error_code ec;
      std::filesystem::remove(p_.link_path, ec);
    }
    finish_summary();
    if (!p_.record_path.empty()) {
      if (auto r = write_record(record_, p_.record_path); !r)
        core::logger("sim")->error("{}", r.error().message);
    }
  }

  std::string port_path() const {
    std::lock_guard lk(mu_);
    return port_path_;
  }

  PrintRecord record() const {
    std::lock_guard lk(mu_);
    PrintRecord r = record_;
    r.summary = summary_;
    fill_summary(r.summary);
    return r;
  }

  SimStatus status() const {
    std::lock_guard lk(mu_);
    SimStatus s;
    s.port_path = port_path_;
    s.host_connected = host_connected_;
    s.killed = killed_;
    s.stopped = marlin_stopped_;
    s.last_line = last_n_;
    s.queue_length = static_cast<int>(ring_.size());
    s.planner_length = static_cast<int>(planner_.size()) + (executing_ ? 1 : 0);
    Heater h = hotend_, b = bed_;
    const double now_sim = (wall_clock() - t0_wall_) * scale_;
    h.advance(now_sim);
    b.advance(now_sim);
    s.hotend_c = h.temp_c;
    s.hotend_target_c = h.target_c;
    s.bed_c = b.temp_c;
    s.bed_target_c = b.target_c;
    s.position = pos_;
    s.sim_time_s = now_sim;
    return s;
  }

 private:
  // ---------------------------------------------------------------- pty
  core::Result<int> open_pty() {
    const int m = ::posix_openpt(O_RDWR | O_NOCTTY | O_NONBLOCK | O_CLOEXEC);
    if (m < 0) return core::fail(core::ErrorCode::Io, std::string("posix_openpt: ") + std::strerror(errno));
    if (::grantpt(m) != 0 || ::unlockpt(m) != 0) {
      ::close(m);
      return core::fail(core::ErrorCode::Io, std::string("cannot unlock the pty: ") + std::strerror(errno));
    }
    // Raw, no echo, at the printer's baud (what the host will set anyway). Opening and closing
    // the slave once puts the master in the hung-up state, which is how a host opening the port
    // later is noticed.
    const std::string name = slave_name_of(m);
    const int s = ::open(name.c_str(), O_RDWR | O_NOCTTY | O_CLOEXEC);
    if (s >= 0) {
      termios t{};
      if (::tcgetattr(s, &t) == 0) {
        ::cfmakeraw(&t);
        ::cfsetspeed(&t, B115200);
        ::tcsetattr(s, TCSANOW, &t);
      }
      ::close(s);
    }
    return m;
  }

  static std::string slave_name_of(int m) {
    char buf[128];
    if (::ptsname_r(m, buf, sizeof buf) != 0) return {};
    return buf;
  }

  core::Result<void> update_link() {
    if (p_.link_path.empty()) return {};
    std::error_code ec;
    std::filesystem::remove(p_.link_path, ec);
    if (port_path_.empty()) return {};
    std::filesystem::create_symlink(port_path_, p_.link_path, ec);
    if (ec)
      return core::fail(core::ErrorCode::Io, "cannot create the link " + p_.link_path.string() + ": " + ec.message());
    return {};
  }

  // ---------------------------------------------------------------- main loop
  /// What the last ppoll said about the master (not valid when it was not polled).
  struct MasterPoll {
    bool valid = false;
    int fd = -1;  ///< the master that was polled (it may have been replaced since)
    bool hup = false;
    bool readable = true;  ///< POLLIN, or not asked for
  };

  /// One round of the shared loop: handles everything due by `wall` and says what to wait for.
  /// Returns the absolute wall time of the next deadline; `fd`/`events` the master to poll
  /// (fd < 0: none).
  double step(double wall, const MasterPoll& mp, int& fd, short& events) {
    std::lock_guard lk(mu_);
    const double now = wall - t0_wall_;
    service(now, mp);
    fd = -1;
    events = 0;
    if (master_ >= 0 && host_connected_) {
      fd = master_;
      if (can_read(now)) events |= POLLIN;
      if (!tx_pending_.empty()) events |= POLLOUT;
    }
    return t0_wall_ + next_deadline(now);
  }

  bool stalled(double now) const { return now < stall_end_; }
  bool can_read(double now) const { return awol_ || (!stalled(now) && wire_in_.size() < kWireBacklog); }

  double next_deadline(double now) const {
    double t = next_event_time();
    if (!tx_.empty() && tx_pending_.empty()) t = std::min(t, std::max(tx_.front().due, stall_end_));
    if (master_ >= 0 && !host_connected_) t = std::min(t, std::max(now, next_open_check_));
    if (stalled(now)) t = std::min(t, stall_end_);
    return t;
  }

  /// The next machine timer, or the next line end on the wire: bytes before it change nothing
  /// visible until it arrives, so the thread need not wake for each of them (they are still
  /// delivered in time order, at their own due times).
  double next_event_time() const {
    double t = next_machine_time();
    if (!wire_in_.empty()) {
      const double due = wire_ends_.empty() ? wire_in_.back().due : wire_ends_.front();
      t = std::min(t, std::max(due, stall_end_));
    }
    return t;
  }

  double next_machine_time() const {
    double t = std::min({exec_end_, head_wake_, busy_next_, report_next_, autoreport_next_, gather_deadline_,
                         wait_next_, runaway_at_, reappear_at_, boot_end_});
    return t;
  }

  void service(double now, const MasterPoll& mp) {
    check_connection(now, mp);
    if (master_ >= 0 && host_connected_ && can_read(now) && (mp.readable || !mp.valid || mp.fd != master_))
      read_master(now);
    // Machine timers and byte arrivals, in time order.
    for (int guard = 0; guard < 1000000; ++guard) {
      const double tm = next_machine_time();
      const double tw = wire_in_.empty() ? kInf : std::max(wire_in_.front().due, stall_end_);
      const double t = std::min(tm, tw);
      if (!(t <= now)) break;
      if (tw <= tm) {
        const char c = wire_in_.front().c;
        wire_in_.pop_front();
        if ((c == '\n' || c == '\r') && !wire_ends_.empty()) wire_ends_.pop_front();
        deliver(c, tw);
        // Only a completed line (or an emergency command) can change the machine's state.
        if (c == '\n' || c == '\r') pump(t);
      } else {
        on_timers(tm);
        pump(t);
      }
    }
    flush_tx(now);
  }

  void check_connection(double now, const MasterPoll& mp) {
    if (master_ < 0) return;
    bool hup = mp.hup;
    if (!mp.valid || mp.fd != master_) {
      if (!host_connected_ && now < next_open_check_) return;
      // On a grid of absolute wall time, so that idle printers share their wake-ups.
      next_open_check_ = (std::floor((now + t0_wall_) / kOpenPollWall) + 1) * kOpenPollWall - t0_wall_;
      pollfd pf{master_, POLLIN, 0};
      ::poll(&pf, 1, 0);
      hup = (pf.revents & POLLHUP) != 0;
    }
    if (host_connected_ && hup) {
      host_connected_ = false;
      tx_.clear();
      tx_pending_.clear();
      // Drain what the host wrote before closing; it still crossed the wire.
      if (can_read(now)) read_master(now);
    } else if (!host_connected_ && !hup) {
      host_connected_ = true;
      tx_free_ = now;
      if (p_.dialect.reset_on_open) reboot(now, booted_once_);
    }
  }

  void read_master(double now) {
    char buf[4096];
    const std::size_t room = awol_ ? sizeof buf : kWireBacklog - wire_in_.size();
    const ssize_t r = ::read(master_, buf, std::min(room, sizeof buf));
    if (r <= 0) return;
    if (awol_) return;  // swallowed
    for (ssize_t i = 0; i < r; ++i) wire_receive(buf[i], now);
  }

  // ---------------------------------------------------------------- link layer (in)
  /// A byte read from the pty; wire faults are applied per line, then the bytes are scheduled.
  void wire_receive(char c, double now) {
    wire_line_ += c;
    if (c != '\n' && c != '\r' && wire_line_.size() < 256) return;
    std::string line;
    line.swap(wire_line_);
    const std::int64_t n = (line.size() > 1 && line[0] == 'N') ? leading_long(line, 1) : -1;
    if (fire_line(FaultKind::DropLine, n)) return;
    // Corruption: one flipped bit in at most one byte per line, never in or into a line end, so
    // that the XOR checksum always sees it (two flips of the same bit would cancel).
    if (line.size() > 2 && fire_byte_any(FaultKind::Corrupt, n, line.size() - 1)) {
      const std::size_t at = std::uniform_int_distribution<std::size_t>(0, line.size() - 2)(rng_);
      for (;;) {
        const char c = static_cast<char>(line[at] ^ (1 << std::uniform_int_distribution<int>(0, 6)(rng_)));
        if (c != '\n' && c != '\r') {
          line[at] = c;
          break;
        }
      }
    }
    if (line.size() > 1 && fire_byte_any(FaultKind::RxOverflow, n, line.size())) {
      // As when the RX buffer overflowed: a run of bytes is lost (possibly the newline). A run
      // whose bytes XOR to zero would slip past the checksum; it is shortened by one.
      const std::size_t at = std::uniform_int_distribution<std::size_t>(0, line.size() - 1)(rng_);
      std::size_t len = std::uniform_int_distribution<std::size_t>(1, std::min<std::size_t>(16, line.size() - at))(rng_);
      int x = 0;
      for (std::size_t i = at; i < at + len; ++i) x ^= static_cast<unsigned char>(line[i]);
      if (x == 0 && len > 1) --len;
      line.erase(at, len);
      summary_.rx_bytes_dropped += len;
    }
    for (char b : line) {
      wire_free_ = std::max(wire_free_, now) + byte_s_;
      wire_in_.push_back({b, wire_free_});
      if (b == '\n' || b == '\r') wire_ends_.push_back(wire_free_);
    }
  }

  /// A byte reaches the firmware's UART at time t.
  void deliver(char c, double t) {
    if (t < boot_window_end_ || killed_ || !powered_) return;
    last_rx_ = t;
    if (p_.dialect.emergency_parser) emergency_scan(c, t);
    if (killed_) return;
    if (rx_.size() >= rx_capacity_) {
      ++summary_.rx_bytes_dropped;
      return;
    }
    rx_.push_back(c);
    drain_rx(t);
  }

  /// Marlin's get_serial_commands: read RX while the command ring has room.
  void drain_rx(double t) {
    while (!rx_.empty() && static_cast<int>(ring_.size()) < bufsize_ && !killed_) {
      const char c = rx_.front();
      rx_.pop_front();
      assemble(c, t);
    }
  }

  void assemble(char c, double t) {
    if (c == '\n' || c == '\r') {
      std::string line;
      line.swap(line_);
      in_comment_ = false;
      if (!line.empty()) process_line(line, t);
      return;
    }
    if (in_comment_) return;
    if (c == ';') {
      in_comment_ = true;
      return;
    }
    if (line_.size() < kMaxLine) line_ += c;
  }

  // Marlin's emergency parser, run on every byte as it arrives (before the RX buffer).
  void emergency_scan(char c, double t) {
    if (c != '\n' && c != '\r') {
      if (ep_line_.size() < 48) ep_line_ += c;
      return;
    }
    std::string_view s = ep_line_;
    while (!s.empty() && s.front() == ' ') s.remove_prefix(1);
    if (!s.empty() && s.front() == 'N') {
      std::size_t i = 1;
      while (i < s.size() && s[i] >= '0' && s[i] <= '9') ++i;
      s.remove_prefix(i);
      while (!s.empty() && s.front() == ' ') s.remove_prefix(1);
    }
    auto is_cmd = [&](std::string_view cmd) {
      return s.substr(0, cmd.size()) == cmd &&
             (s.size() == cmd.size() || s[cmd.size()] == ' ' || s[cmd.size()] == '*');
    };
    if (is_cmd("M112")) {
      kill(t, {});
    } else if (is_cmd("M108")) {
      user_released_ = true;
      heat_break_ = true;
    } else if (is_cmd("M410")) {
      quickstop(t);
    } else if (is_cmd("M876")) {
      user_released_ = true;
    }
    ep_line_.clear();
  }

  // ---------------------------------------------------------------- protocol layer
  void process_line(std::string_view raw, double t) {
    ++summary_.lines_received;
    std::string_view cmd = raw;
    while (!cmd.empty() && cmd.front() == ' ') cmd.remove_prefix(1);
    if (cmd.empty()) return;
    std::int64_t n = -1;
    std::string body;
    if (cmd.front() == 'N') {
      n = leading_long(cmd, 1);
      const bool m110 = cmd.find("M110") != std::string_view::npos;
      if (m110 && cmd.size() > 4) {
        const std::size_t n2 = cmd.find('N', 4);
        if (n2 != std::string_view::npos) n = leading_long(cmd, n2 + 1);
      }
      if (rerequest_) {
        ++summary_.checksum_errors;
        line_error("checksum mismatch, Last Line: ", t);
        return;
      }
      if (n != last_n_ + 1 && !m110) {
        if (p_.dialect.duplicate_window && (n == last_n_ || n == last_n_ - 1)) {
          ++summary_.duplicates_dropped;
          return;
        }
        ++summary_.line_number_errors;
        line_error("Line Number is not Last Line Number+1, Last Line: ", t);
        return;
      }
      const std::size_t star = cmd.rfind('*');
      if (star == std::string_view::npos) {
        ++summary_.missing_checksum_errors;
        line_error("No Checksum with line number, Last Line: ", t);
        return;
      }
      int cs = 0;
      for (std::size_t i = 0; i < star; ++i) cs ^= static_cast<unsigned char>(cmd[i]);
      if (leading_long(cmd, star + 1) != cs) {
        ++summary_.checksum_errors;
        line_error("checksum mismatch, Last Line: ", t);
        return;
      }
      // The line is intact: protocol faults keyed to it.
      const std::int64_t line_n = leading_long(cmd, 1);
      if (fire_line(FaultKind::Resend, line_n)) {
        ++summary_.checksum_errors;
        line_error("checksum mismatch, Last Line: ", t);
        return;
      }
      if (fire_line(FaultKind::Rerequest, line_n)) {
        rerequest_ = true;
        ++summary_.checksum_errors;
        line_error("checksum mismatch, Last Line: ", t);
        return;
      }
      if (const FaultItem* f = fire_line_item(FaultKind::ResendOld, line_n)) {
        const auto back = static_cast<std::int64_t>(f->value >= 0 ? f->value : 200);
        last_n_ = std::max<std::int64_t>(0, line_n - back - 1);
        ++summary_.line_number_errors;
        line_error("Line Number is not Last Line Number+1, Last Line: ", t);
        return;
      }
      if (fire_line(FaultKind::Reset, line_n)) {
        reboot(t, true);
        return;
      }
      last_n_ = n;
      std::string_view rest = cmd.substr(1);
      if (!rest.empty() && (rest.front() == '-' || rest.front() == '+')) rest.remove_prefix(1);
      while (!rest.empty() && rest.front() >= '0' && rest.front() <= '9') rest.remove_prefix(1);
      const std::size_t star2 = rest.rfind('*');
      body = trim(rest.substr(0, star2));
      n = line_n;
    } else {
      if (cmd.find('*') != std::string_view::npos) {
        emit(fmt::format("Error:No Line Number with checksum, Last Line: {}", last_n_), t);
        return;
      }
      body = trim(cmd);
    }
    if (body.empty()) return;
    accept(std::move(body), n, t);
  }

  void line_error(const char* message, double t) {
    emit(fmt::format("Error:{}{}", message, last_n_), t);
    // Marlin drains the whole RX buffer and forgets the partial line before asking again.
    rx_.clear();
    line_.clear();
    in_comment_ = false;
    request_resend(last_n_ + 1, t);
  }

  void request_resend(std::int64_t n, double t) {
    for (int i = 0; i < std::max(1, p_.dialect.resend_repeat); ++i) {
      emit(p_.dialect.resend_format == "teacup" ? fmt::format("rs {}", n) : fmt::format("Resend: {}", n), t);
      ++summary_.resends_sent;
    }
    if (p_.dialect.ok_after_resend) send_ok(last_n_, t);
  }

  void accept(std::string body, std::int64_t n, double t) {
    if (first_command_s_ < 0) first_command_s_ = t * scale_;
    Command c;
    c.text = std::move(body);
    c.n = n;
    c.lost_ok = fire_line(FaultKind::LostOk, n);
    record_.commands.push_back(c.text);
    ring_.push_back(std::move(c));
    // Faults that act after the line was taken.
    if (const FaultItem* f = fire_line_item(FaultKind::Stall, n)) stall_end_ = t + (f->value >= 0 ? f->value : 5) / scale_;
    if (fire_line(FaultKind::Awol, n)) awol_ = true, stall_end_ = kInf;
    if (fire_line(FaultKind::ThermalRunaway, n)) {
      hotend_.advance(t * scale_);  // heated until now; from now on it only cools
      hotend_.broken = true;
    }
    if (fire_line(FaultKind::Stop, n)) enter_stopped(t);
    if (fire_line(FaultKind::Wait, n)) emit("wait", t);
    if (const FaultItem* f = fire_line_item(FaultKind::Garbage, n)) {
      const int count = static_cast<int>(f->value >= 0 ? f->value : 16);
      std::string g;
      for (int i = 0; i < count; ++i) g += static_cast<char>(std::uniform_int_distribution<int>(0x80, 0xfe)(rng_));
      emit(g, t);
    }
    if (fire_line(FaultKind::ResendCurrent, n) && n >= 0) {
      emit(p_.dialect.resend_format == "teacup" ? fmt::format("rs {}", n + 1) : fmt::format("Resend: {}", n + 1), t);
      ++summary_.resends_sent;
    }
    if (const FaultItem* f = fire_line_item(FaultKind::Disconnect, n)) disconnect(t, f->value >= 0 ? f->value : 2);
  }

  void send_ok(std::int64_t n, double t) {
    std::string ok = "ok";
    if (p_.advanced_ok) {
      int planner_free = planner_capacity_ - static_cast<int>(planner_.size()) - (executing_ ? 1 : 0);
      int queue_free = bufsize_ - static_cast<int>(ring_.size());
      if (fire_line(FaultKind::BadCounters, n)) {
        planner_free = std::uniform_int_distribution<int>(0, 2 * planner_capacity_)(rng_);
        queue_free = std::uniform_int_distribution<int>(0, bufsize_ + 4)(rng_);
      }
      if (n >= 0) ok += fmt::format(" N{}", n);
      ok += fmt::format(" P{} B{}", std::max(0, planner_free), std::max(0, queue_free));
    }
    ++summary_.oks_sent;
    if (fire_line(FaultKind::Glue, n)) {
      emit("echo:Active Extruder: 0" + ok, t);
      return;
    }
    emit(ok, t);
  }

  // ---------------------------------------------------------------- link layer (out)
  void emit(std::string line, double t) {
    if (!host_connected_ || master_ < 0 || awol_ || !powered_) return;
    if (fire_line(FaultKind::Noise, last_n_)) {
      // NULs, a Latin-1 byte and a CRLF-terminated line before the real one.
      emit_bytes(std::string("\0\0\x80\r\n", 5), t);
      line += '\r';
    }
    line += '\n';
    emit_bytes(line, t);
  }

  void emit_bytes(const std::string& bytes, double t) {
    if (tx_backlog_ + bytes.size() > kTxBacklog) return;
    const double start = std::max(t, tx_free_);
    tx_free_ = start + byte_s_ * static_cast<double>(bytes.size());
    tx_backlog_ += bytes.size();
    if (!tx_.empty() && tx_.back().due >= tx_free_ - 1e-9) {
      tx_.back().bytes += bytes;
      tx_.back().due = tx_free_;
    } else {
      tx_.push_back({bytes, tx_free_});
    }
  }

  void flush_tx(double now) {
    if (master_ < 0 || !host_connected_ || stalled(now)) return;
    while (!tx_.empty() && tx_.front().due <= now && tx_pending_.size() < 65536) {
      tx_pending_ += tx_.front().bytes;
      tx_backlog_ -= tx_.front().bytes.size();
      tx_.pop_front();
    }
    while (!tx_pending_.empty()) {
      const ssize_t w = ::write(master_, tx_pending_.data(), tx_pending_.size());
      if (w <= 0) break;
      tx_pending_.erase(0, static_cast<std::size_t>(w));
    }
  }

  // ---------------------------------------------------------------- faults
  /// A one-shot item for line n, or a rate item drawn once for this line.
  const FaultItem* fire_line_item(FaultKind kind, std::int64_t n) {
    for (std::size_t i = 0; i < p_.faults.items.size(); ++i) {
      const FaultItem& f = p_.faults.items[i];
      if (f.kind != kind) continue;
      bool hit = false;
      if (f.at_line >= 0) {
        hit = !fired_[i] && n == f.at_line;
      } else if (f.rate > 0) {
        hit = std::uniform_real_distribution<double>(0, 1)(rng_) < f.rate;
      }
      if (hit) {
        fired_[i] = true;
        ++summary_.faults_injected[std::string(to_string(kind))];
        return &f;
      }
    }
    return nullptr;
  }
  bool fire_line(FaultKind kind, std::int64_t n) { return fire_line_item(kind, n) != nullptr; }

  /// A per-byte rate over a whole line of `bytes` bytes (one event at most per line); a one-shot
  /// item fires on its line.
  bool fire_byte_any(FaultKind kind, std::int64_t n, std::size_t bytes) {
    for (std::size_t i = 0; i < p_.faults.items.size(); ++i) {
      const FaultItem& f = p_.faults.items[i];
      if (f.kind != kind || bytes == 0) continue;
      bool hit = false;
      if (f.at_line >= 0)
        hit = !fired_[i] && n == f.at_line;
      else if (f.rate > 0)
        hit = std::uniform_real_distribution<double>(0, 1)(rng_) < 1 - std::pow(1 - f.rate, double(bytes));
      if (hit) {
        fired_[i] = true;
        ++summary_.faults_injected[std::string(to_string(kind))];
        return true;
      }
    }
    return false;
  }

  void disconnect(double t, double after_s) {
    ++summary_.disconnects;
    // Take the replacement pty first so that it gets a new name, like a re-enumerated device.
    auto spare = open_pty();
    if (master_ >= 0) ::close(master_);
    master_ = -1;
    spare_master_ = spare ? *spare : -1;
    host_connected_ = false;
    tx_.clear();
    tx_pending_.clear();
    tx_backlog_ = 0;
    wire_in_.clear();
    wire_ends_.clear();
    wire_line_.clear();
    port_path_.clear();
    update_link();
    reappear_at_ = t + after_s / scale_;
    // A USB-powered board loses power with its connection; a self-powered one runs on.
    if (p_.dialect.usb_powered) {
      powered_ = false;
      halt_machine();
    }
  }

  void reappear(double t) {
    reappear_at_ = kInf;
    if (spare_master_ < 0) {
      auto m = open_pty();
      if (!m) {
        core::logger("sim")->error("{}", m.error().message);
        return;
      }
      spare_master_ = *m;
    }
    master_ = spare_master_;
    spare_master_ = -1;
    port_path_ = slave_name_of(master_);
    if (auto r = update_link(); !r) core::logger("sim")->error("{}", r.error().message);
    if (p_.on_port) p_.on_port(port_path_);
    if (!p_.dialect.reset_on_open && p_.dialect.usb_powered) reboot(t, true);
  }

  // ---------------------------------------------------------------- machine: life cycle
  void reboot(double t, bool count_reset) {
    if (count_reset) ++summary_.resets;
    booted_once_ = true;
    powered_ = true;
    killed_ = false;
    marlin_stopped_ = false;
    awol_ = false;
    rerequest_ = false;
    if (std::isinf(stall_end_)) stall_end_ = 0;
    halt_machine();
    line_.clear();
    ep_line_.clear();
    in_comment_ = false;
    last_n_ = 0;
    relative_ = false;
    relative_e_ = false;
    feed_mm_s_ = 25;
    feed_percent_ = flow_percent_ = 100;
    autoreport_s_ = 0;
    busy_interval_s_ = p_.dialect.busy_interval_s;
    planner_.set_limits(MotionLimits::from_profile(p_.printer));
    const double ts = t * scale_;
    for (Heater* h : {&hotend_, &bed_}) {
      h->advance(ts);
      h->target_c = 0;
      h->broken = false;
    }
    boot_window_end_ = t + p_.dialect.boot_delay_s / scale_;
    boot_end_ = boot_window_end_;
    arm_wait(t);
  }

  void banner(double t) {
    boot_end_ = kInf;
    emit("start", t);
    emit(std::string("echo:") + kFirmware, t);
    emit("echo: Last Updated: 2023-07-20 | Author: (moldcell, simulated printer)", t);
    emit("echo:Compiled: Jul 20 2023", t);
    emit(fmt::format("echo: Free Memory: 2048  PlannerBufferBytes: {}", planner_capacity_ * 80), t);
  }

  void kill(double t, std::vector<std::string> messages) {
    for (const std::string& m : messages) emit(m, t);
    emit("Error:Printer halted. kill() called!", t);
    killed_ = true;
    summary_.killed = true;
    halt_machine();
    const double ts = t * scale_;
    for (Heater* h : {&hotend_, &bed_}) {
      h->advance(ts);
      h->target_c = 0;
    }
  }

  /// Everything in motion or queued is gone (kill, reset, power loss).
  void halt_machine() {
    ring_.clear();
    rx_.clear();
    planner_.clear();
    metas_.clear();
    pending_segments_.clear();
    executing_ = false;
    head_ = HeadState::Fresh;
    exec_end_ = head_wake_ = busy_next_ = report_next_ = autoreport_next_ = gather_deadline_ = kInf;
    wait_next_ = runaway_at_ = kInf;
  }

  void enter_stopped(double t) {
    marlin_stopped_ = true;
    const double ts = t * scale_;
    for (Heater* h : {&hotend_, &bed_}) {
      h->advance(ts);
      h->target_c = 0;
    }
    emit("Error:Printer stopped due to errors. Fix the error and use M999 to restart.", t);
  }

  void quickstop(double t) {
    planner_.clear();
    metas_.clear();
    if (executing_) {
      executing_ = false;
      exec_end_ = kInf;
      last_done_s_ = t * scale_;
    }
    if (head_ == HeadState::Moving) pending_segments_.clear();
  }

  // ---------------------------------------------------------------- machine: timers
  void on_timers(double t) {
    if (boot_end_ <= t) banner(t);
    if (reappear_at_ <= t) reappear(t);
    if (runaway_at_ <= t) {
      runaway_at_ = kInf;
      kill(t, {runaway_heating_ ? "Error:Heating failed, system stopped! Heater_ID: 0"
                                : "Error:Thermal Runaway, system stopped! Heater_ID: 0"});
    }
    if (autoreport_next_ <= t) {
      emit(fmt::format(" {}", temperatures(t)), t);
      autoreport_next_ = t + autoreport_s_ / scale_;
    }
    if (wait_next_ <= t) {
      if (ring_.empty()) emit("wait", t);
      wait_next_ = t + p_.dialect.wait_interval_s / scale_;
    }
  }

  void arm_wait(double t) {
    wait_next_ = p_.dialect.wait_interval_s > 0 ? t + p_.dialect.wait_interval_s / scale_ : kInf;
  }

  std::string temperatures(double t) {
    const double ts = t * scale_;
    hotend_.advance(ts);
    bed_.advance(ts);
    return fmt::format("T:{:.2f} /{:.2f} B:{:.2f} /{:.2f} @:{} B@:{}", hotend_.temp_c, hotend_.target_c, bed_.temp_c,
                       bed_.target_c, hotend_.power(), bed_.power());
  }

  // ---------------------------------------------------------------- machine: execution
  /// Runs everything that can happen at time t: block ends and starts, the head command.
  void pump(double t) {
    if (killed_ || !powered_) return;
    for (int guard = 0; guard < 100000; ++guard) {
      bool progress = false;
      if (executing_ && exec_end_ <= t) {
        executing_ = false;
        last_done_s_ = exec_end_ * scale_;
        exec_end_ = kInf;
        progress = true;
      }
      if (!executing_ && !planner_.empty()) {
        if (static_cast<int>(planner_.size()) >= std::max(1, planner_capacity_ - 1) || head_needs_drain() ||
            gather_deadline_ <= t) {
          start_block(t);
          progress = true;
        } else if (gather_deadline_ == kInf) {
          gather_deadline_ = t + kGatherWall;
        }
      }
      if (!ring_.empty() && step_head(t)) progress = true;
      if (!progress) break;
    }
    if (executing_ || planner_.empty()) gather_deadline_ = kInf;
    // Keepalive while the head command blocks.
    if (head_ == HeadState::Fresh || ring_.empty()) {
      busy_next_ = kInf;
    } else {
      while (busy_next_ <= t) {
        emit(head_ == HeadState::User ? "echo:busy: paused for user" : "echo:busy: processing", t);
        busy_next_ += busy_interval_s_ / scale_;
      }
    }
    if (head_ == HeadState::Temp) {
      while (report_next_ <= t) {
        emit(fmt::format(" {}{}", temperatures(t), wait_suffix(t)), t);
        report_next_ += 1 / scale_;
      }
    } else {
      report_next_ = kInf;
    }
    arm_runaway(t);
  }

  bool head_needs_drain() const {
    return !ring_.empty() && head_ != HeadState::Fresh && head_ != HeadState::Moving;
  }

  void start_block(double t) {
    gather_deadline_ = kInf;
    const Block b = planner_.pop();
    const MoveMeta m = metas_.front();
    metas_.pop_front();
    executing_ = true;
    exec_end_ = t + b.duration_s / scale_;
    summary_.motion_time_s += b.duration_s;
    summary_.filament_mm += b.delta_mm[3];
    const core::Vec3 d = m.end - m.start;
    if (m.filament_mm > 0 && core::norm(d) > 1e-9) {
      ExtrusionMove e{m.start, m.end, m.filament_mm, b.nominal_mm_s, m.end.z};
      record_.moves.push_back(e);
      summary_.extents.extend(m.start);
      summary_.extents.extend(m.end);
      layers_.insert(static_cast<std::int64_t>(std::llround(m.end.z * 1000)));
    }
  }

  /// Advances the command at the head of the ring. Returns true when something changed.
  bool step_head(double t) {
    Command& c = ring_.front();
    // The head stays where it is in the deque while it executes, so the parse (which views
    // c.text) stays valid until complete().
    if (head_ == HeadState::Fresh) head_gcode_ = parse_gcode(c.text);
    const std::optional<Gcode>& g = head_gcode_;
    switch (head_) {
      case HeadState::Fresh:
        return begin_command(c, g, t);
      case HeadState::Moving: {
        bool pushed = false;
        while (!pending_segments_.empty() &&
               static_cast<int>(planner_.size()) + (executing_ ? 1 : 0) < planner_capacity_) {
          push_segment(pending_segments_.front(), t);
          pending_segments_.pop_front();
          pushed = true;
        }
        if (pending_segments_.empty()) return complete(t);
        return pushed;
      }
      case HeadState::Drain:
        if (planner_.empty() && !executing_) return after_drain(c, g, t);
        return false;
      case HeadState::Timed:
        if (head_wake_ <= t) return complete(t);
        return false;
      case HeadState::Temp:
        if (heat_break_ || head_wake_ <= t) {
          summary_.wait_time_s += t * scale_ - wait_start_s_;
          return complete(t);
        }
        return false;
      case HeadState::User:
        if (user_released_) {
          summary_.wait_time_s += t * scale_ - wait_start_s_;
          return complete(t);
        }
        return false;
    }
    return false;
  }

  bool complete(double t, bool ok = true) {
    const Command c = std::move(ring_.front());
    head_ = HeadState::Fresh;
    head_wake_ = kInf;
    // Marlin sends the ok while the command still holds its ring slot.
    if (ok && !c.lost_ok) send_ok(c.n, t);
    ring_.pop_front();
    last_done_s_ = std::max(last_done_s_, t * scale_);
    if (ring_.empty()) arm_wait(t);
    drain_rx(t);
    return true;
  }

  void block_on(HeadState s, double t) {
    head_ = s;
    busy_next_ = busy_interval_s_ > 0 ? t + busy_interval_s_ / scale_ : kInf;
  }

  bool begin_command(Command& c, const std::optional<Gcode>& g, double t) {
    if (!g) return unknown(c, t);
    const Gcode& gc = *g;
    if (gc.letter == 'G') {
      switch (gc.code) {
        case 0:
        case 1:
        case 2:
        case 3:
          if (marlin_stopped_) {
            emit("Printer stopped due to errors. Fix the error and use M999 to restart.", t);
            return complete(t);
          }
          plan_move(gc);
          block_on(HeadState::Moving, t);
          return step_head(t) || true;
        case 4:
        case 28:
          block_on(HeadState::Drain, t);
          return step_head(t) || true;
        case 21:
          return complete(t);
        case 90:
          relative_ = false;
          relative_e_ = false;
          return complete(t);
        case 91:
          relative_ = true;
          relative_e_ = true;
          return complete(t);
        case 92:
          for (int a = 0; a < 3; ++a)
            if (gc.has("XYZ"[a])) pos_[a] = gc.get("XYZ"[a], 0);
          if (gc.has('E')) e_pos_ = gc.get('E', 0);
          return complete(t);
        default:
          return unknown(c, t);
      }
    }
    if (gc.letter == 'T') {
      if (gc.code != 0) emit(fmt::format("echo:T{} Invalid extruder", gc.code), t);
      return complete(t);
    }
    const double ts = t * scale_;
    switch (gc.code) {
      case 0:
      case 1:
        emit("//action:prompt_end", t);
        emit("//action:prompt_begin M0/1 Break Called", t);
        emit("//action:prompt_button Continue", t);
        emit("//action:prompt_show", t);
        user_released_ = false;
        wait_start_s_ = ts;
        block_on(HeadState::User, t);
        return true;
      case 17:
      case 82:
      case 83:
      case 73:
      case 117:
      case 300:
        if (gc.code == 82) relative_e_ = false;
        if (gc.code == 83) relative_e_ = true;
        if (gc.code == 73 && gc.has('P')) progress_percent_ = gc.get('P', 0);
        if (gc.code == 117) lcd_message_ = std::string(gc.args);
        return complete(t);
      case 18:
      case 84:
      case 400:
        block_on(HeadState::Drain, t);
        return step_head(t) || true;
      case 104:
      case 140:
      case 109:
      case 190: {
        Heater& h = (gc.code == 104 || gc.code == 109) ? hotend_ : bed_;
        h.advance(ts);
        const bool wait = gc.code == 109 || gc.code == 190;
        if (gc.has('S') || gc.has('R')) {
          const double v = gc.has('S') ? gc.get('S', 0) : gc.get('R', 0);
          h.target_c = std::clamp(v, 0.0, std::max(0.0, h.max_c - 15));
        }
        if (marlin_stopped_) h.target_c = 0;
        if (!wait || h.target_c <= 0) return complete(t);
        // M109 S waits only while heating; R waits either way (Marlin).
        if (gc.has('S') && h.temp_c >= h.target_c - kTempWindow) return complete(t);
        heat_break_ = false;
        wait_start_s_ = ts;
        const double reach = h.time_to_window(kTempWindow);
        const double residency = &h == &hotend_ ? kHotendResidency : kBedResidency;
        head_wake_ = t + (reach + residency) / scale_;
        residency_start_ = t + reach / scale_;
        report_next_ = t + 1 / scale_;
        block_on(HeadState::Temp, t);
        return true;
      }
      case 105:
        // Marlin prints the temperatures on the ok line itself, without ADVANCED_OK fields.
        if (!c.lost_ok) {
          ++summary_.oks_sent;
          emit("ok " + temperatures(t), t);
        }
        return complete(t, false);
      case 106:
        fan_ = gc.has('S') ? std::clamp(gc.get('S', 255), 0.0, 255.0) : 255;
        return complete(t);
      case 107:
        fan_ = 0;
        return complete(t);
      case 108:
      case 876:
        user_released_ = true;
        heat_break_ = true;
        return complete(t);
      case 110:
        // A numbered M110 took effect when it was validated. (Marlin applies it again here, which
        // breaks a host that streams on before the M110's ok; we do not copy that.)
        if (c.n < 0 && gc.has('N')) last_n_ = static_cast<std::int64_t>(gc.get('N', 0));
        return complete(t);
      case 112:
        kill(t, {});
        return true;
      case 113:
        if (gc.has('S')) busy_interval_s_ = std::clamp(gc.get('S', 2), 0.0, 60.0);
        else emit(fmt::format("echo:M113 S{}", busy_interval_s_), t);
        return complete(t);
      case 114:
        emit(fmt::format("X:{:.2f} Y:{:.2f} Z:{:.2f} E:{:.2f} Count X:{} Y:{} Z:{}", pos_.x, pos_.y, pos_.z, e_pos_,
                         std::lround(pos_.x * kStepsPerMm[0]), std::lround(pos_.y * kStepsPerMm[1]),
                         std::lround(pos_.z * kStepsPerMm[2])),
             t);
        return complete(t);
      case 115:
        report_capabilities(t);
        return complete(t);
      case 118:
        emit(std::string(gc.args.substr(0, 2) == "E1" ? "echo:" : "") + std::string(gc.args), t);
        return complete(t);
      case 155:
        if (!p_.dialect.autoreport_temp) return unknown(c, t);
        autoreport_s_ = std::clamp(gc.get('S', 0), 0.0, 60.0);
        autoreport_next_ = autoreport_s_ > 0 ? t + autoreport_s_ / scale_ : kInf;
        return complete(t);
      case 201:
      case 203:
      case 204:
      case 205: {
        MotionLimits m = planner_.limits();
        for (int a = 0; a < 4; ++a) {
          const char l = "XYZE"[a];
          if (!gc.has(l)) continue;
          const double v = gc.get(l, 0);
          if (gc.code == 201 && v > 0) m.max_accel_mm_s2[a] = v;
          if (gc.code == 203 && v > 0) m.max_speed_mm_s[a] = v;
          if (gc.code == 205 && v >= 0) m.jerk_mm_s[a] = v;
        }
        if (gc.code == 205 && gc.has('X') && !gc.has('Y')) m.jerk_mm_s[1] = m.jerk_mm_s[0];
        if (gc.code == 204) {
          if (gc.has('S')) m.print_accel_mm_s2 = m.travel_accel_mm_s2 = gc.get('S', 0);
          if (gc.has('P')) m.print_accel_mm_s2 = gc.get('P', 0);
          if (gc.has('T')) m.travel_accel_mm_s2 = gc.get('T', 0);
          if (gc.has('R')) m.retract_accel_mm_s2 = gc.get('R', 0);
          m.print_accel_mm_s2 = std::max(1.0, m.print_accel_mm_s2);
          m.travel_accel_mm_s2 = std::max(1.0, m.travel_accel_mm_s2);
          m.retract_accel_mm_s2 = std::max(1.0, m.retract_accel_mm_s2);
        }
        planner_.set_limits(m);
        return complete(t);
      }
      case 220:
        if (gc.has('S')) feed_percent_ = std::clamp(gc.get('S', 100), 10.0, 999.0);
        return complete(t);
      case 221:
        if (gc.has('S')) flow_percent_ = std::clamp(gc.get('S', 100), 10.0, 999.0);
        return complete(t);
      case 410:
        quickstop(t);
        return complete(t);
      case 999:
        marlin_stopped_ = false;
        if (gc.has('S') && gc.get('S', 0) != 0) return complete(t);
        // Marlin flushes and asks for the line after this one (the ok comes with the resend).
        head_ = HeadState::Fresh;
        ring_.pop_front();
        request_resend(last_n_ + 1, t);
        drain_rx(t);
        return true;
      default:
        return unknown(c, t);
    }
  }

  bool unknown(const Command& c, double t) {
    ++summary_.unknown_commands;
    emit(fmt::format("echo:Unknown command: \"{}\"", c.text), t);
    return complete(t);
  }

  void report_capabilities(double t) {
    const auto& pr = p_.printer;
    emit(fmt::format("FIRMWARE_NAME:{} SOURCE_CODE_URL:github.com/MarlinFirmware/Marlin PROTOCOL_VERSION:1.0 "
                     "MACHINE_TYPE:{} EXTRUDER_COUNT:1 UUID:cede2a2f-41a2-4748-9b12-{:012x}",
                     kFirmware, pr.name, p_.seed & 0xffffffffffffULL),
         t);
    const std::pair<const char*, bool> caps[] = {
        {"SERIAL_XON_XOFF", false},       {"BINARY_FILE_TRANSFER", false}, {"EEPROM", false},
        {"VOLUMETRIC", false},            {"AUTOREPORT_POS", false},       {"AUTOREPORT_TEMP", p_.dialect.autoreport_temp},
        {"PROGRESS", false},              {"PRINT_JOB", true},             {"AUTOLEVEL", false},
        {"RUNOUT", false},                {"Z_PROBE", false},              {"LEVELING_DATA", false},
        {"BUILD_PERCENT", true},          {"SOFTWARE_POWER", false},       {"TOGGLE_LIGHTS", false},
        {"CASE_LIGHT_BRIGHTNESS", false}, {"EMERGENCY_PARSER", p_.dialect.emergency_parser},
        {"HOST_ACTION_COMMANDS", true},   {"PROMPT_SUPPORT", true},        {"SDCARD", false},
        {"REPEAT", false},                {"SD_WRITE", false},             {"AUTOREPORT_SD_STATUS", false},
        {"LONG_FILENAME", false},         {"LFN_WRITE", false},            {"CUSTOM_FIRMWARE_UPLOAD", false},
        {"EXTENDED_M20", false},          {"THERMAL_PROTECTION", true},    {"MOTION_MODES", false},
        {"ARCS", true},                   {"BABYSTEPPING", false},         {"CHAMBER_TEMPERATURE", false},
        {"COOLER_TEMPERATURE", false},    {"MEATPACK", false},             {"CONFIG_EXPORT", false},
        {"ADVANCED_OK", p_.advanced_ok},
    };
    for (const auto& [name, on] : caps) emit(fmt::format("Cap:{}:{}", name, on ? 1 : 0), t);
    emit(fmt::format("area:{{full:{{min:{{x:0.00,y:0.00,z:0.00}},max:{{x:{:.2f},y:{:.2f},z:{:.2f}}}}},"
                     "work:{{min:{{x:0.00,y:0.00,z:0.00}},max:{{x:{:.2f},y:{:.2f},z:{:.2f}}}}}}}",
                     pr.bed_x_mm, pr.bed_y_mm, pr.max_z_mm, pr.bed_x_mm, pr.bed_y_mm, pr.max_z_mm),
         t);
  }

  std::string wait_suffix(double t) const {
    if (t < residency_start_) return " W:?";
    return fmt::format(" W:{}", std::max(0L, std::lround(std::ceil((head_wake_ - t) * scale_ - 1e-9))));
  }

  bool after_drain(const Command&, const std::optional<Gcode>& g, double t) {
    const Gcode& gc = *g;
    if (gc.letter == 'G' && gc.code == 4) {
      const double dwell = gc.has('S') ? gc.get('S', 0) : gc.get('P', 0) / 1000.0;
      summary_.dwell_time_s += std::max(0.0, dwell);
      last_done_s_ = t * scale_ + std::max(0.0, dwell);
      head_wake_ = t + std::max(0.0, dwell) / scale_;
      head_ = HeadState::Timed;
      return true;
    }
    if (gc.letter == 'G' && gc.code == 28) {
      const bool any = gc.has('X') || gc.has('Y') || gc.has('Z');
      double time = 0;
      for (int a = 0; a < 3; ++a) {
        if (any && !gc.has("XYZ"[a])) continue;
        time += std::abs(pos_[a]) / kHomeSpeed[a] + kHomeBump[a] / kHomeSpeed[a] +
                kHomeBump[a] / (kHomeSpeed[a] / kHomeBumpDivisor[a]);
        pos_[a] = 0;
      }
      summary_.homing_time_s += time;
      last_done_s_ = t * scale_ + time;
      head_wake_ = t + time / scale_;
      head_ = HeadState::Timed;
      return true;
    }
    return complete(t);  // M400, M18/M84
  }

  // ---------------------------------------------------------------- moves
  struct Segment {
    core::Vec3 target;
    double e_delta = 0;  ///< commanded E (before flow)
    double feed_mm_s = 0;
  };
  std::deque<Segment> pending_segments_;

  void plan_move(const Gcode& g) {
    if (g.has('F') && g.get('F', 0) > 0) feed_mm_s_ = g.get('F', 0) / 60.0;
    const double feed = feed_mm_s_ * feed_percent_ / 100.0;
    core::Vec3 target = pos_;
    for (int a = 0; a < 3; ++a) {
      const char l = "XYZ"[a];
      if (g.has(l)) target[a] = relative_ ? pos_[a] + g.get(l, 0) : g.get(l, 0);
    }
    double e_delta = 0;
    if (g.has('E')) e_delta = relative_e_ ? g.get('E', 0) : g.get('E', 0) - e_pos_;
    if (g.has('E')) e_pos_ = relative_e_ ? e_pos_ + g.get('E', 0) : g.get('E', 0);

    if (g.code == 2 || g.code == 3) {
      plan_arc(g, target, e_delta, feed);
      return;
    }
    pending_segments_.push_back({target, e_delta, feed});
  }

  void plan_arc(const Gcode& g, const core::Vec3& target, double e_delta, double feed) {
    // Marlin's plan_arc in the XY plane: I/J offsets to the centre (or R), Z and E linear.
    const core::Vec3 start = pos_;
    double cx, cy;
    if (g.has('R')) {
      const double r = g.get('R', 0);
      const double dx = target.x - start.x, dy = target.y - start.y, d = std::hypot(dx, dy);
      if (d < 1e-9 || std::abs(r) < d / 2) {
        pending_segments_.push_back({target, e_delta, feed});
        return;
      }
      const double h = std::sqrt(r * r - d * d / 4) * ((g.code == 3) == (r > 0) ? 1 : -1);
      cx = start.x + dx / 2 - h * dy / d;
      cy = start.y + dy / 2 + h * dx / d;
    } else {
      cx = start.x + g.get('I', 0);
      cy = start.y + g.get('J', 0);
    }
    const double radius = std::hypot(start.x - cx, start.y - cy);
    double a0 = std::atan2(start.y - cy, start.x - cx), a1 = std::atan2(target.y - cy, target.x - cx);
    double sweep = a1 - a0;
    const bool ccw = g.code == 3;
    if (ccw && sweep <= 1e-9) sweep += 2 * M_PI;
    if (!ccw && sweep >= -1e-9) sweep -= 2 * M_PI;
    const int n = std::max(1, static_cast<int>(std::ceil(std::abs(sweep) * radius / kArcSegmentMm)));
    for (int i = 1; i <= n; ++i) {
      const double f = static_cast<double>(i) / n;
      core::Vec3 p{cx + radius * std::cos(a0 + sweep * f), cy + radius * std::sin(a0 + sweep * f),
                   start.z + (target.z - start.z) * f};
      if (i == n) p = target;
      pending_segments_.push_back({p, e_delta / n, feed});
    }
  }

  void push_segment(const Segment& s, double t) {
    core::Vec3 target = s.target;
    // Software endstops: Marlin clamps the target to the machine's travel.
    const double limits[3] = {p_.printer.bed_x_mm, p_.printer.bed_y_mm, p_.printer.max_z_mm};
    bool clamped = false;
    for (int a = 0; a < 3; ++a) {
      const double v = std::clamp(target[a], 0.0, limits[a]);
      if (v != target[a]) clamped = true;
      target[a] = v;
    }
    if (clamped) ++summary_.clamped_moves;
    double e = s.e_delta;
    if (e != 0) {
      hotend_.advance(t * scale_);
      if (hotend_.temp_c < p_.printer.min_extrude_temp_c) {
        emit("echo: cold extrusion prevented", t);
        ++summary_.cold_extrusions_prevented;
        e = 0;
      } else if (std::abs(e) > kExtrudeMaxLength) {
        emit("echo: too long extrusion prevented", t);
        e = 0;
      }
    }
    e *= flow_percent_ / 100.0;
    const Axes delta{target.x - pos_.x, target.y - pos_.y, target.z - pos_.z, e};
    if (planner_.push(delta, s.feed_mm_s)) metas_.push_back({pos_, target, e});
    pos_ = target;
  }

  // ---------------------------------------------------------------- thermal protection
  void arm_runaway(double t) {
    if (!hotend_.broken || hotend_.target_c <= 0 || killed_) {
      runaway_at_ = kInf;
      return;
    }
    if (runaway_at_ < kInf) return;
    hotend_.advance(t * scale_);
    const double level = hotend_.target_c - kRunawayHysteresis;
    if (hotend_.temp_c < level) {
      // Heating that does not heat: Marlin's watch period expires.
      runaway_heating_ = true;
      runaway_at_ = t + kWatchPeriod / scale_;
    } else {
      runaway_heating_ = false;
      runaway_at_ = t + (hotend_.time_to_fall_to(level) + kRunawayPeriod) / scale_;
    }
  }

  // ---------------------------------------------------------------- summary
  void fill_summary(SimSummary& s) const {
    s.commands_executed = record_.commands.size();
    s.layer_count = static_cast<int>(layers_.size());
    s.print_time_s = s.motion_time_s + s.dwell_time_s + s.homing_time_s + s.wait_time_s;
    const double end = std::max(last_done_s_, executing_ ? exec_end_ * scale_ : 0.0);
    s.elapsed_s = first_command_s_ >= 0 ? std::max(0.0, end - first_command_s_) : 0.0;
  }
  void finish_summary() {
    record_.summary = summary_;
    fill_summary(record_.summary);
  }

 private:
  SimParams p_;
  double scale_;
  double byte_s_ = 0;
  int bufsize_ = 4;
  int planner_capacity_ = 15;
  std::size_t rx_capacity_ = 128;

  mutable std::mutex mu_;
  std::shared_ptr<Runner> runner_;
  std::atomic<bool> stopped_{false};
  int master_ = -1, spare_master_ = -1;
  std::string port_path_;
  double t0_wall_ = 0;
  bool host_connected_ = false;
  bool booted_once_ = false;
  bool powered_ = false;

  // link
  std::string wire_line_;
  std::deque<WireByte> wire_in_;
  std::deque<double> wire_ends_;  ///< due times of the line ends in wire_in_
  double wire_free_ = 0;
  std::deque<char> rx_;
  std::deque<TxChunk> tx_;
  std::string tx_pending_;
  std::size_t tx_backlog_ = 0;
  double tx_free_ = 0;
  double stall_end_ = 0;
  bool awol_ = false;
  double reappear_at_ = kInf;
  double boot_end_ = kInf, boot_window_end_ = 0;
  double last_rx_ = 0;
  double next_open_check_ = 0;

  // protocol
  std::string line_, ep_line_;
  bool in_comment_ = false;
  std::int64_t last_n_ = 0;
  bool rerequest_ = false;
  std::mt19937_64 rng_;
  std::vector<bool> fired_;

  // machine
  std::deque<Command> ring_;
  HeadState head_ = HeadState::Fresh;
  std::optional<Gcode> head_gcode_;  ///< the head command, parsed when it started
  double head_wake_ = kInf, busy_next_ = kInf, report_next_ = kInf, autoreport_next_ = kInf;
  double gather_deadline_ = kInf, wait_next_ = kInf, runaway_at_ = kInf, residency_start_ = 0;
  bool runaway_heating_ = false;
  double busy_interval_s_ = 2;
  double autoreport_s_ = 0;
  bool user_released_ = false, heat_break_ = false;
  bool killed_ = false, marlin_stopped_ = false;
  Planner planner_;
  std::deque<MoveMeta> metas_;
  bool executing_ = false;
  double exec_end_ = kInf;
  core::Vec3 pos_;
  double e_pos_ = 0;
  bool relative_ = false, relative_e_ = false;
  double feed_mm_s_ = 25, feed_percent_ = 100, flow_percent_ = 100, fan_ = 0, progress_percent_ = 0;
  std::string lcd_message_;
  Heater hotend_, bed_;
  double wait_start_s_ = 0;
  double first_command_s_ = -1, last_done_s_ = 0;

  PrintRecord record_;
  SimSummary summary_;
  std::set<std::int64_t> layers_;
};

// ------------------------------------------------------------------ Runner

std::shared_ptr<Runner> Runner::shared() {
  static std::mutex mu;
  static std::weak_ptr<Runner> instance;
  std::lock_guard lk(mu);
  auto r = instance.lock();
  if (!r) {
    r = std::shared_ptr<Runner>(new Runner());
    if (r->wake_fd_ < 0) return nullptr;
    instance = r;
  }
  return r;
}

Runner::Runner() {
  wake_fd_ = ::eventfd(0, EFD_CLOEXEC | EFD_NONBLOCK);
  if (wake_fd_ >= 0) thread_ = std::thread([this] { run(); });
}

Runner::~Runner() {
  quit_ = true;
  wake();
  if (thread_.joinable()) thread_.join();
  if (wake_fd_ >= 0) ::close(wake_fd_);
}

void Runner::wake() {
  const std::uint64_t one = 1;
  [[maybe_unused]] const ssize_t w = ::write(wake_fd_, &one, sizeof one);
}

void Runner::add(SimulatedPrinter::Impl* printer) {
  {
    std::lock_guard lk(mu_);
    printers_.push_back(printer);
  }
  wake();
}

void Runner::remove(SimulatedPrinter::Impl* printer) {
  {
    std::lock_guard lk(mu_);
    printers_.erase(std::remove(printers_.begin(), printers_.end(), printer), printers_.end());
  }
  wake();
}

void Runner::run() {
  // Wake-ups are rounded up by this much so that close deadlines share one (events are then
  // handled at most this late; byte times are computed exactly, so throughput is unaffected).
  constexpr double kSlackWall = 100e-6;
  struct Polled {
    SimulatedPrinter::Impl* printer;
    int fd;
    short events;
  };
  std::vector<Polled> polled;
  std::vector<pollfd> fds;
  std::vector<std::pair<SimulatedPrinter::Impl*, SimulatedPrinter::Impl::MasterPoll>> results;
  while (!quit_.load()) {
    double next = kInf;
    polled.clear();
    {
      std::lock_guard lk(mu_);
      const double wall = wall_clock();
      for (SimulatedPrinter::Impl* p : printers_) {
        SimulatedPrinter::Impl::MasterPoll mp;
        for (const auto& [q, r] : results)
          if (q == p) mp = r;
        int fd;
        short events;
        next = std::min(next, p->step(wall, mp, fd, events));
        if (fd >= 0) polled.push_back({p, fd, events});
      }
    }
    fds.assign(1, pollfd{wake_fd_, POLLIN, 0});
    for (const Polled& p : polled) fds.push_back({p.fd, p.events, 0});
    timespec ts{};
    timespec* tsp = nullptr;
    if (next < kInf) {
      const double wait = std::max(0.0, next - wall_clock()) + kSlackWall;
      ts.tv_sec = static_cast<time_t>(wait);
      ts.tv_nsec = static_cast<long>((wait - static_cast<double>(ts.tv_sec)) * 1e9);
      tsp = &ts;
    }
    ::ppoll(fds.data(), fds.size(), tsp, nullptr);
    if (fds[0].revents & POLLIN) {
      std::uint64_t v;
      [[maybe_unused]] const ssize_t r = ::read(wake_fd_, &v, sizeof v);
    }
    results.clear();
    for (std::size_t i = 0; i < polled.size(); ++i) {
      SimulatedPrinter::Impl::MasterPoll mp;
      mp.valid = true;
      mp.fd = polled[i].fd;
      mp.hup = (fds[i + 1].revents & (POLLHUP | POLLERR)) != 0;
      mp.readable = !(polled[i].events & POLLIN) || (fds[i + 1].revents & POLLIN);
      results.emplace_back(polled[i].printer, mp);
    }
  }
}

// ------------------------------------------------------------------ SimulatedPrinter

SimulatedPrinter::SimulatedPrinter(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}

SimulatedPrinter::~SimulatedPrinter() {
  if (impl_) impl_->stop();
}

core::Result<std::unique_ptr<SimulatedPrinter>> SimulatedPrinter::start(const SimParams& params) {
  if (!(params.time_scale >= 0.01 && params.time_scale <= 1e6))
    return core::fail(core::ErrorCode::Config, fmt::format("sim: time_scale {} is outside 0.01..1e6", params.time_scale));
  if (params.printer.baud <= 0)
    return core::fail(core::ErrorCode::Config, fmt::format("sim: baud {} must be positive", params.printer.baud));
  if (params.dialect.resend_format != "marlin" && params.dialect.resend_format != "teacup")
    return core::fail(core::ErrorCode::Config,
                      "sim: resend_format '" + params.dialect.resend_format + "' is not one of marlin, teacup");
  auto impl = std::make_unique<Impl>(params);
  if (auto r = impl->open_initial(); !r) return tl::unexpected(r.error());
  impl->start_running();
  return std::unique_ptr<SimulatedPrinter>(new SimulatedPrinter(std::move(impl)));
}

std::string SimulatedPrinter::port_path() const { return impl_->port_path(); }
void SimulatedPrinter::stop() { impl_->stop(); }
PrintRecord SimulatedPrinter::record() const { return impl_->record(); }
SimStatus SimulatedPrinter::status() const { return impl_->status(); }

}  // namespace moldcell::sim
