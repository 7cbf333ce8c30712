// bench_sim_printers [printers=32] [lines=5000] [baud=250000] [window=4] [advanced_ok=1] [idle_s=3]
//
// Starts N simulated printers in this process, connects a plain termios client to each, and
// prints: the CPU the simulators use while idle (connected, nothing sent), then while every
// client streams `lines` G1 lines with up to `window` lines in flight (counted by oks), the
// throughput per printer against the wire limit at the baud rate (8N1), and the simulators'
// CPU (process CPU minus the clients' own thread CPU). The clients are not the devices host.

#include <fcntl.h>
#include <poll.h>
#include <sys/resource.h>
#include <termios.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <ctime>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include <fmt/format.h>

#include <moldcell/sim/simulator.hpp>

namespace {

double now_s() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

double process_cpu_s() {
  rusage u{};
  getrusage(RUSAGE_SELF, &u);
  return u.ru_utime.tv_sec + u.ru_stime.tv_sec + 1e-6 * (u.ru_utime.tv_usec + u.ru_stime.tv_usec);
}

double thread_cpu_s() {
  timespec t{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t);
  return t.tv_sec + 1e-9 * t.tv_nsec;
}

std::string frame(long n, const std::string& cmd) {
  const std::string line = fmt::format("N{} {}", n, cmd);
  int cs = 0;
  for (unsigned char c : line) cs ^= c;
  return fmt::format("{}*{}\n", line, cs);
}

struct Client {
  int fd = -1;
  std::string in;
  double cpu_s = 0, start_s = 0, end_s = 0;
  long bytes = 0;
  bool ok = false;

  bool open_port(const std::string& path) {
    fd = ::open(path.c_str(), O_RDWR | O_NOCTTY | O_NONBLOCK);
    if (fd < 0) return false;
    termios t{};
    tcgetattr(fd, &t);
    cfmakeraw(&t);
    tcsetattr(fd, TCSANOW, &t);
    return true;
  }
  // Returns the next complete line, waiting up to timeout_s.
  bool next_line(std::string& line, double timeout_s) {
    const double deadline = now_s() + timeout_s;
    for (;;) {
      const auto nl = in.find('\n');
      if (nl != std::string::npos) {
        line = in.substr(0, nl);
        in.erase(0, nl + 1);
        return true;
      }
      const double left = deadline - now_s();
      if (left <= 0) return false;
      pollfd p{fd, POLLIN, 0};
      if (::poll(&p, 1, static_cast<int>(left * 1000) + 1) <= 0) continue;
      char buf[4096];
      const ssize_t r = ::read(fd, buf, sizeof buf);
      if (r <= 0) return false;
      in.append(buf, static_cast<std::size_t>(r));
    }
  }
  void write_all(const std::string& s) {
    std::size_t off = 0;
    while (off < s.size()) {
      const ssize_t w = ::write(fd, s.data() + off, s.size() - off);
      if (w > 0)
        off += static_cast<std::size_t>(w);
      else {
        pollfd p{fd, POLLOUT, 0};
        ::poll(&p, 1, 100);
      }
    }
    bytes += static_cast<long>(s.size());
  }
  bool handshake() {
    std::string l;
    while (next_line(l, 10))
      if (l == "start") break;
    write_all(frame(0, "M110 N0"));
    while (next_line(l, 10))
      if (l.rfind("ok", 0) == 0) return true;
    return false;
  }
  void stream(long lines, int window) {
    const double cpu0 = thread_cpu_s();
    start_s = now_s();
    bytes = 0;
    long sent = 0, acked = 0;
    std::string l;
    while (acked < lines) {
      while (sent < lines && sent - acked < window) {
        ++sent;
        write_all(frame(sent, fmt::format("G1 X{:.3f} Y{:.3f} E0.01234", 50 + (sent % 100) * 0.5,
                                          60.0 + static_cast<double>(sent % 37))));
      }
      if (!next_line(l, 10)) return;
      if (l.rfind("ok", 0) == 0) ++acked;
    }
    end_s = now_s();
    cpu_s = thread_cpu_s() - cpu0;
    ok = true;
  }
};

}  // namespace

int main(int argc, char** argv) {
  const int printers = argc > 1 ? std::atoi(argv[1]) : 32;
  const long lines = argc > 2 ? std::atol(argv[2]) : 5000;
  const int baud = argc > 3 ? std::atoi(argv[3]) : 250000;
  const int window = argc > 4 ? std::atoi(argv[4]) : 4;
  const bool advanced_ok = argc > 5 ? std::atoi(argv[5]) != 0 : true;
  const double idle_s = argc > 6 ? std::atof(argv[6]) : 3;

  moldcell::sim::SimParams p;
  p.printer.baud = baud;
  p.printer.min_extrude_temp_c = 0;
  p.printer.rx_buffer_bytes = 256;
  p.printer.command_buffer_lines = 8;
  p.time_scale = 10000;  // motion never limits: the wire does
  p.advanced_ok = advanced_ok;
  std::vector<std::unique_ptr<moldcell::sim::SimulatedPrinter>> sims;
  std::vector<Client> clients(static_cast<std::size_t>(printers));
  for (int i = 0; i < printers; ++i) {
    p.seed = static_cast<std::uint64_t>(i + 1);
    auto s = moldcell::sim::SimulatedPrinter::start(p);
    if (!s) {
      std::fprintf(stderr, "%s\n", s.error().message.c_str());
      return 1;
    }
    if (!clients[static_cast<std::size_t>(i)].open_port((*s)->port_path()) ||
        !clients[static_cast<std::size_t>(i)].handshake()) {
      std::fprintf(stderr, "printer %d: no handshake\n", i);
      return 1;
    }
    sims.push_back(std::move(*s));
  }
  // Idle: connected, nothing sent.
  double cpu0 = process_cpu_s(), t0 = now_s();
  std::this_thread::sleep_for(std::chrono::duration<double>(idle_s));
  const double idle_cpu = (process_cpu_s() - cpu0) / (now_s() - t0);

  // Streaming.
  cpu0 = process_cpu_s();
  t0 = now_s();
  std::vector<std::thread> threads;
  for (auto& c : clients) threads.emplace_back([&c, lines, window] { c.stream(lines, window); });
  for (auto& t : threads) t.join();
  const double wall = now_s() - t0;
  double client_cpu = 0, rate_sum = 0, rate_min = 1e300;
  long line_bytes = 0;
  int done = 0;
  for (const auto& c : clients) {
    if (!c.ok) continue;
    ++done;
    client_cpu += c.cpu_s;
    const double rate = lines / (c.end_s - c.start_s);
    rate_sum += rate;
    rate_min = std::min(rate_min, rate);
    line_bytes += c.bytes;
  }
  const double sim_cpu = (process_cpu_s() - cpu0 - client_cpu) / wall;
  const double bytes_per_line =
      done ? static_cast<double>(line_bytes) / (static_cast<double>(lines) * done) : 0;
  const double wire_limit = baud / 10.0 / bytes_per_line;
  std::printf("printers %d, %ld lines each, %d baud, window %d, ADVANCED_OK %s\n", printers, lines, baud,
              window, advanced_ok ? "on" : "off");
  std::printf("idle: simulators use %.3f of a core in total (%.4f per printer)\n", idle_cpu,
              idle_cpu / printers);
  std::printf(
      "streaming: %d/%d finished in %.2f s; %.0f lines/s per printer (min %.0f), wire limit %.0f lines/s "
      "(%.1f bytes per line) = %.1f %%\n",
      done, printers, wall, done ? rate_sum / done : 0.0, done ? rate_min : 0.0, wire_limit, bytes_per_line,
      done ? 100 * rate_sum / done / wire_limit : 0.0);
  std::printf(
      "streaming: simulators use %.3f of a core in total (%.4f per printer), %.0f lines/s in total; "
      "clients %.3f of a core\n",
      sim_cpu, sim_cpu / printers, done ? rate_sum : 0.0, client_cpu / wall);
  for (auto& s : sims) s->stop();
  return done == printers ? 0 : 1;
}
