#include "test_host.hpp"

#include <chrono>
#include <cstdlib>
#include <sstream>

namespace moldcell::sim::test {

std::vector<std::string> program_commands(const std::string& program) {
  std::vector<std::string> out;
  std::istringstream in(program);
  std::string line;
  while (std::getline(in, line)) {
    const std::size_t semi = line.find(';');
    if (semi != std::string::npos) line.erase(semi);
    const std::size_t a = line.find_first_not_of(" \t\r");
    if (a == std::string::npos) continue;
    const std::size_t b = line.find_last_not_of(" \t\r");
    out.push_back(line.substr(a, b - a + 1));
  }
  return out;
}

namespace {
double now_s() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

/// The line number of a resend request (`Resend: 5`, `Resend:5`, `rs 5`, `rs N5`), or -1.
long resend_target(const std::string& line) {
  std::size_t pos;
  if (starts_with(line, "Resend:")) pos = 7;
  else if (starts_with(line, "rs ")) pos = 3;
  else return -1;
  while (pos < line.size() && (line[pos] == ' ' || line[pos] == 'N' || line[pos] == ':')) ++pos;
  return std::strtol(line.c_str() + pos, nullptr, 10);
}
}  // namespace

bool handshake(PtyClient& client, double timeout_s) {
  if (!client.wait_for([](const std::string& l) { return l == "start"; }, timeout_s)) return false;
  client.send(0, "M110 N0");
  return client.wait_for([](const std::string& l) { return starts_with(l, "ok"); }, timeout_s).has_value();
}

StreamResult stream(PtyClient& client, const std::vector<std::string>& commands, const StreamOptions& options) {
  StreamResult r;
  const long count = static_cast<long>(commands.size());
  long next = 1;           // the next line to send
  bool in_flight = false;  // one line sent and not acked
  long resend_to = -1;     // a Resend seen, applied on its ok
  double resend_at = 0;
  double last_rx = now_s();
  const double start = last_rx;
  while (next <= count || in_flight) {
    if (now_s() - start > options.limit_s) return r;
    if (!in_flight && next <= count) {
      client.send(next, commands[static_cast<std::size_t>(next - 1)]);
      ++next;
      in_flight = true;
    }
    auto line = client.read_line(0.05);
    const double t = now_s();
    if (!line) {
      if (client.hung_up()) return r;
      if (resend_to >= 0 && t - resend_at > options.resend_ok_s) {
        next = resend_to;  // the dialect sends no ok after a resend
        resend_to = -1;
        in_flight = false;
      } else if (t - last_rx > options.tickle_s) {
        client.write_raw("M105\n");
        ++r.tickles;
        last_rx = t;
      }
      continue;
    }
    last_rx = t;
    if (r.log.size() < 20000) r.log.push_back(*line);
    if (starts_with(*line, "Error:Printer halted") || starts_with(*line, "Error:Thermal Runaway") ||
        starts_with(*line, "Error:Heating failed")) {
      r.killed = true;
      return r;
    }
    if (*line == "start") {
      ++r.starts;
      return r;
    }
    if (const long target = resend_target(*line); target >= 0) {
      ++r.resends;
      resend_to = target;
      resend_at = t;
      continue;
    }
    // An ok, or one glued onto the end of an echo line (the simulator's glue fault).
    if (starts_with(*line, "ok") || line->find("0ok") != std::string::npos) {
      if (resend_to >= 0) {
        next = resend_to;
        resend_to = -1;
      }
      in_flight = false;
    }
  }
  r.completed = true;
  return r;
}

}  // namespace moldcell::sim::test
