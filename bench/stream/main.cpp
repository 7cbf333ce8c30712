// bench_stream: lines/s the host streams to the simulator (bytes paced at the baud rate) with
// ADVANCED_OK send-ahead, with send-ahead by character counting (plain ok) and one line at a time,
// next to the wire limit for the same bytes; then N printers
// streaming at once from this one process, with the host's CPU time (getrusage per I/O thread)
// and the whole process's (which includes the simulators).
//
// The printer is the acceptance configuration of shared/reference/host-protocol.md §10: a UART
// bridge at 250000 (and 115200) baud with a 256-byte RX buffer and BUFSIZE 8; --rx-bytes 128
// --bufsize 4 is AVR Marlin's default, where at most 3 lines of 38 bytes fit in flight and the
// wire stays full only while the host answers an ok within two line times (reference §9: W = 3).
//
// Then the marlin-1.1 dialect (stock 1.1.9 on an 8-bit board: 128-byte RX, BUFSIZE 4, no
// ADVANCED_OK, the CPU time an AVR spends per command) at 250000 baud with 0.1-0.2 mm moves: the
// host's lines/s (character counting, and one line at a time) next to a bare one-line ping-pong
// client's on the same simulated board, and their ratio (real 1.1.9: ~118 lines/s one at a time,
// ~150 with send-ahead, ratio ~1.27; a simulator that gives much more is kinder than the board).
//
//   bench_stream [--lines 3000] [--runs 3] [--printers 32] [--printer-lines 3000]
//                [--rx-bytes 256] [--bufsize 8] [--avr-lines 1000]

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <thread>
#include <vector>

#include <fcntl.h>
#include <fmt/format.h>
#include <poll.h>
#include <sys/resource.h>
#include <termios.h>
#include <unistd.h>
#include <CLI/CLI.hpp>

#include "host_sim_rig.hpp"

using namespace moldcell;

namespace {

double cpu_s(int who) {
  rusage u{};
  getrusage(who, &u);
  return static_cast<double>(u.ru_utime.tv_sec + u.ru_stime.tv_sec) +
         static_cast<double>(u.ru_utime.tv_usec + u.ru_stime.tv_usec) * 1e-6;
}

double wall_s() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

struct Run {
  bool ok = false;
  double lines_per_s = 0;
  double wire_lines_per_s = 0;  ///< baud/10 divided by the mean bytes of a numbered line
  double host_cpu_s = 0;        ///< CPU of the streaming thread (the host's I/O loop)
  double elapsed_s = 0;
  std::size_t lines = 0;
  std::size_t max_in_flight = 0;
  std::string error;
};

struct Firmware {
  int rx_buffer_bytes = 256;
  int command_buffer_lines = 8;
};

/// How the host keeps lines in flight.
enum class Mode { AdvancedOk, CharCounting, PingPong };

const char* mode_name(Mode m) {
  return m == Mode::AdvancedOk ? "send-ahead" : m == Mode::CharCounting ? "char-count" : "ping-pong";
}

Run stream_once(int baud, Mode mode, std::size_t lines, std::uint64_t seed, const Firmware& fw) {
  e2e::RigOptions o;
  o.baud = baud;
  o.rx_buffer_bytes = fw.rx_buffer_bytes;
  o.command_buffer_lines = fw.command_buffer_lines;
  o.pace_baud = true;
  o.advanced_ok = mode == Mode::AdvancedOk;
  o.send_ahead = mode != Mode::PingPong;
  o.time_scale = 1e5;  // motion is not the bottleneck: the wire is
  o.comm_timeout_s = 5;
  o.busy_timeout_s = 3;
  o.temperature_interval_s = 0;  // autoreports in simulated seconds would flood the paced wire at 1000x
  o.seed = seed;
  Run run;
  auto rig = e2e::start_rig(o);
  if (!rig) {
    run.error = rig.error().message;
    return run;
  }
  const devices::GcodeCommands program = e2e::make_program(lines, false);
  devices::JobParams job;
  job.program = program;
  job.send_m73 = false;
  devices::JobObserver quiet;
  const double cpu0 = cpu_s(RUSAGE_THREAD);
  const devices::JobResult r = (*rig)->host->stream(job, quiet);
  run.host_cpu_s = cpu_s(RUSAGE_THREAD) - cpu0;
  run.ok = r.state == devices::JobState::Completed;
  if (!run.ok) run.error = r.error ? r.error->message : "failed";
  run.elapsed_s = r.elapsed_s;
  run.lines = r.acknowledged();
  run.lines_per_s = static_cast<double>(r.acknowledged()) / r.elapsed_s;
  const double bytes_per_line =
      static_cast<double>(r.stats.bytes_sent) / static_cast<double>(r.stats.lines_sent);
  run.wire_lines_per_s = baud / 10.0 / bytes_per_line;
  run.max_in_flight = r.stats.max_lines_in_flight;
  return run;
}

/// 0.1-0.2 mm moves, as in the measurements on the real 1.1.9 firmware (travel moves of the same
/// length: the board is cold, and a host stops a job on `cold extrusion prevented`).
devices::GcodeCommands short_moves(std::size_t n) {
  devices::GcodeCommands program;
  double x = 50, y = 50;
  for (std::size_t i = 0; i < n; ++i) {
    x += (i % 2) ? 0.1 : 0.2;
    y += (i % 3) ? 0.1 : -0.1;
    program.commands.push_back(fmt::format("G1 X{:.3f} Y{:.3f} F1800", x, y));
  }
  program.source_lines.assign(program.commands.size(), 1);
  return program;
}

e2e::RigOptions avr_options(std::uint64_t seed) {
  e2e::RigOptions o;
  auto d = sim::dialect_preset("marlin-1.1");
  o.dialect = *d;
  o.advanced_ok = false;
  o.baud = 250000;
  o.rx_buffer_bytes = 128;
  o.command_buffer_lines = 4;
  o.pace_baud = true;
  o.time_scale = 1e5;  // the board's CPU and the wire limit, not the motion
  o.comm_timeout_s = 5;
  o.busy_timeout_s = 3;
  o.temperature_interval_s = 0;
  o.seed = seed;
  return o;
}

/// The host streaming 0.1-0.2 mm moves to the marlin-1.1 board (character counting, or one line
/// at a time when `send_ahead` is false).
Run stream_avr(std::size_t lines, std::uint64_t seed, bool send_ahead) {
  Run run;
  e2e::RigOptions o = avr_options(seed);
  o.send_ahead = send_ahead;
  auto rig = e2e::start_rig(o);
  if (!rig) {
    run.error = rig.error().message;
    return run;
  }
  devices::JobParams job;
  job.program = short_moves(lines);
  job.send_m73 = false;
  devices::JobObserver quiet;
  const devices::JobResult r = (*rig)->host->stream(job, quiet);
  run.ok = r.state == devices::JobState::Completed;
  if (!run.ok) run.error = r.error ? r.error->message : "failed";
  run.lines = r.acknowledged();
  run.elapsed_s = r.elapsed_s;
  run.lines_per_s = static_cast<double>(r.acknowledged()) / r.elapsed_s;
  run.max_in_flight = r.stats.max_lines_in_flight;
  return run;
}

std::string framed(std::size_t n, const std::string& cmd) {
  std::string line = fmt::format("N{} {}", n, cmd);
  int cs = 0;
  for (unsigned char c : line) cs ^= c;
  return fmt::format("{}*{}\n", line, cs);
}

/// A bare client, one line in flight: write a line, read until its `ok`, repeat (the best any
/// ping-pong host can do on this board). Lines/s, 0 on failure.
double ping_pong_avr(std::size_t lines, std::uint64_t seed) {
  sim::SimParams p;
  if (!sim::apply_firmware(p, "marlin-1.1")) return 0;
  p.time_scale = 1e5;
  p.seed = seed;
  auto printer = sim::SimulatedPrinter::start(p);
  if (!printer) return 0;
  const int fd = ::open((*printer)->port_path().c_str(), O_RDWR | O_NOCTTY | O_CLOEXEC);
  if (fd < 0) return 0;
  termios t{};
  ::tcgetattr(fd, &t);
  ::cfmakeraw(&t);
  ::tcsetattr(fd, TCSANOW, &t);
  std::string buffer;
  auto wait_for = [&](auto pred) {
    for (;;) {
      const std::size_t nl = buffer.find('\n');
      if (nl != std::string::npos) {
        const std::string line = buffer.substr(0, nl);
        buffer.erase(0, nl + 1);
        if (pred(line)) return true;
        continue;
      }
      pollfd pf{fd, POLLIN, 0};
      if (::poll(&pf, 1, 5000) <= 0) return false;
      char chunk[512];
      const ssize_t r = ::read(fd, chunk, sizeof chunk);
      if (r <= 0) return false;
      buffer.append(chunk, static_cast<std::size_t>(r));
    }
  };
  auto is_ok = [](const std::string& l) { return l.rfind("ok", 0) == 0; };
  double rate = 0;
  if (wait_for([](const std::string& l) { return l == "start"; })) {
    const std::string hello = framed(0, "M110 N0");
    [[maybe_unused]] ssize_t w = ::write(fd, hello.data(), hello.size());
    if (wait_for(is_ok)) {
      const devices::GcodeCommands program = short_moves(lines);
      const double t0 = wall_s();
      std::size_t n = 1;
      for (; n <= lines; ++n) {
        const std::string line = framed(n, program.commands[n - 1]);
        w = ::write(fd, line.data(), line.size());
        if (!wait_for(is_ok)) break;
      }
      if (n > lines) rate = static_cast<double>(lines) / (wall_s() - t0);
    }
  }
  ::close(fd);
  (*printer)->stop();
  return rate;
}

template <class T, class F>
double median(const std::vector<T>& v, F f) {
  std::vector<double> x;
  for (const auto& e : v) x.push_back(f(e));
  std::sort(x.begin(), x.end());
  return x.empty() ? 0 : x[x.size() / 2];
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"bench_stream: host streaming throughput against the simulator"};
  std::size_t lines = 3000, printer_lines = 3000, avr_lines = 1000;
  int runs = 3, printers = 32;
  Firmware fw;
  app.add_option("--lines", lines, "Commands per single-printer run");
  app.add_option("--runs", runs, "Runs per configuration (the median is printed)");
  app.add_option("--printers", printers, "Printers streaming at once in the scale test (0: skip)");
  app.add_option("--printer-lines", printer_lines, "Commands per printer in the scale test");
  app.add_option("--avr-lines", avr_lines, "Commands per run on the marlin-1.1 board (0: skip)");
  app.add_option("--rx-bytes", fw.rx_buffer_bytes, "Firmware RX buffer, bytes")->check(CLI::Range(16, 65536));
  app.add_option("--bufsize", fw.command_buffer_lines, "Firmware command queue (BUFSIZE), lines")
      ->check(CLI::Range(1, 64));
  CLI11_PARSE(app, argc, argv);

  std::printf("firmware: RX buffer %d bytes, BUFSIZE %d\n", fw.rx_buffer_bytes, fw.command_buffer_lines);
  std::printf("%-8s %-12s %10s %10s %7s %9s %12s\n", "baud", "mode", "lines/s", "wire l/s", "% wire",
              "in-flight", "host CPU/s");
  for (int baud : {115200, 250000}) {
    for (Mode mode : {Mode::AdvancedOk, Mode::CharCounting, Mode::PingPong}) {
      std::vector<Run> rs;
      for (int i = 0; i < runs; ++i) {
        Run r = stream_once(baud, mode, lines, 100 + static_cast<std::uint64_t>(i), fw);
        if (!r.ok) {
          std::fprintf(stderr, "run failed: %s\n", r.error.c_str());
          return 1;
        }
        rs.push_back(r);
      }
      const double lps = median(rs, [](const Run& r) { return r.lines_per_s; });
      const double wire = median(rs, [](const Run& r) { return r.wire_lines_per_s; });
      const double cpu = median(rs, [](const Run& r) { return r.host_cpu_s / r.elapsed_s; });
      std::printf("%-8d %-12s %10.0f %10.0f %6.1f%% %9zu %11.3f\n", baud, mode_name(mode), lps, wire,
                  100.0 * lps / wire, rs.front().max_in_flight, cpu);
    }
  }

  if (avr_lines > 0) {
    std::vector<Run> rs, one;
    std::vector<double> ping;
    for (int i = 0; i < runs; ++i) {
      Run r = stream_avr(avr_lines, 200 + static_cast<std::uint64_t>(i), true);
      Run p = stream_avr(avr_lines, 200 + static_cast<std::uint64_t>(i), false);
      if (!r.ok || !p.ok) {
        std::fprintf(stderr, "marlin-1.1 run failed: %s\n", (r.ok ? p : r).error.c_str());
        return 1;
      }
      rs.push_back(r);
      one.push_back(p);
      ping.push_back(ping_pong_avr(avr_lines, 300 + static_cast<std::uint64_t>(i)));
      if (ping.back() <= 0) {
        std::fprintf(stderr, "marlin-1.1 one-line ping-pong failed\n");
        return 1;
      }
    }
    const double host = median(rs, [](const Run& r) { return r.lines_per_s; });
    const double host_one = median(one, [](const Run& r) { return r.lines_per_s; });
    const double pp = median(ping, [](double v) { return v; });
    std::printf(
        "\nmarlin-1.1 (128-byte RX, BUFSIZE 4, no ADVANCED_OK, AVR command times), 250000 baud, "
        "0.1-0.2 mm moves, medians of %d runs:\n",
        runs);
    std::printf("  host, character counting: %.0f lines/s (max %zu in flight)\n", host,
                rs.front().max_in_flight);
    std::printf("  host, one line at a time: %.0f lines/s\n", host_one);
    std::printf("  bare one-line ping-pong client: %.0f lines/s\n", pp);
    std::printf("  ratio to one-line ping-pong: %.2f (real 1.1.9: ~150 / ~118 = 1.27)\n", host / pp);
  }

  if (printers > 0) {
    std::vector<Run> results(static_cast<std::size_t>(printers));
    std::vector<std::thread> threads;
    const double cpu0 = cpu_s(RUSAGE_SELF);
    const double t0 = wall_s();
    for (int i = 0; i < printers; ++i)
      threads.emplace_back([&, i] {
        results[static_cast<std::size_t>(i)] =
            stream_once(250000, Mode::AdvancedOk, printer_lines, 1000 + i, fw);
      });
    for (auto& t : threads) t.join();
    const double wall = wall_s() - t0;
    const double process_cpu = cpu_s(RUSAGE_SELF) - cpu0;
    double host_cpu = 0, total_lines = 0;
    int failed = 0;
    for (const Run& r : results) {
      host_cpu += r.host_cpu_s;
      total_lines += static_cast<double>(r.lines);
      if (!r.ok) ++failed;
    }
    const double per = median(results, [](const Run& r) { return r.lines_per_s; });
    const double wire = median(results, [](const Run& r) { return r.wire_lines_per_s; });
    std::printf("\n%d printers at 250000 baud, send-ahead, %zu lines each: %d failed\n", printers,
                printer_lines, failed);
    std::printf("  per printer: median %.0f lines/s (%.1f%% of the wire), total %.0f lines/s\n", per,
                100.0 * per / wire, total_lines / wall);
    std::printf("  host CPU: %.2f s in %.2f s wall = %.2f cores (I/O threads of the %d sessions)\n", host_cpu,
                wall, host_cpu / wall, printers);
    std::printf("  process CPU (host + %d simulators): %.2f s = %.2f cores\n", printers, process_cpu,
                process_cpu / wall);
    if (failed) return 1;
  }
  return 0;
}
