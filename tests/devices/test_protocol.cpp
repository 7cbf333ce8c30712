// The ok/resend state machine against scripted transcripts (reference §3.3, §3.4 and the fault
// catalogue §5). Time is explicit, so every case is deterministic.

#include <algorithm>
#include <string>
#include <vector>

#include <fmt/format.h>
#include <catch2/catch.hpp>

#include <moldcell/devices/marlin_protocol.hpp>

using namespace moldcell::devices;

namespace {

constexpr std::int64_t kHello = -10;

/// Drives a HostProtocol like a session does and keeps what it wrote and reported.
struct Script {
  explicit Script(ProtocolParams params = {}) : p(params) {}

  /// Everything the window allows now.
  std::vector<std::string> flush() {
    std::vector<std::string> out;
    while (auto o = p.next_output(t)) {
      out.push_back(o->bytes);
      wire.push_back(*o);
    }
    return out;
  }
  void rx(const std::string& line) {
    p.on_line(line, t);
    collect();
  }
  void advance(double dt) {
    t += dt;
    p.on_tick(t);
    collect();
  }
  void collect() {
    for (auto& e : p.take_events()) {
      if (e.kind == ProtocolEvent::Kind::Acked) acked.push_back(e.line);
      if (e.kind == ProtocolEvent::Kind::Failed) failures.push_back(e.error.message);
      if (e.kind == ProtocolEvent::Kind::Reset) ++resets;
    }
  }
  /// Handshake: N0 M110 N0 and its ok (plain or ADVANCED_OK).
  void connect(bool advanced) {
    p.reset_numbering(kHello);
    REQUIRE(flush() == std::vector<std::string>{"N0 M110 N0*125\n"});
    rx(advanced ? "ok N0 P15 B3" : "ok");
    REQUIRE(acked == std::vector<std::uint64_t>{0});
  }
  void enqueue_moves(int n, int from = 0) {
    for (int i = from; i < from + n; ++i) p.enqueue(fmt::format("G1 X{}.5 Y2.25 E0.0125", i), i);
  }
  std::vector<std::uint64_t> acked_range(std::uint64_t a, std::uint64_t b) {
    std::vector<std::uint64_t> v;
    for (auto i = a; i <= b; ++i) v.push_back(i);
    return v;
  }

  HostProtocol p;
  double t = 0;
  std::vector<Outgoing> wire;
  std::vector<std::uint64_t> acked;
  std::vector<std::string> failures;
  int resets = 0;
};

ProtocolParams fast_timeouts() {
  ProtocolParams q;
  q.comm_timeout_s = 2;
  q.busy_timeout_s = 1;
  q.temperature_interval_s = 0;
  q.long_command_timeout_s = 100;
  return q;
}

/// One line in flight (send-ahead off): the transcripts written for ping-pong.
ProtocolParams ping_pong(ProtocolParams q = {}) {
  q.send_ahead = false;
  return q;
}

}  // namespace

TEST_CASE("plain ok: exactly one line in flight (ping-pong)", "[devices][protocol]") {
  ProtocolParams q;
  q.send_ahead = false;
  Script s(q);
  s.connect(false);
  s.enqueue_moves(3);
  s.p.set_printing(true);
  CHECK(s.flush() == std::vector<std::string>{"N1 G1 X0.5 Y2.25 E0.0125*101\n"});
  CHECK(s.flush().empty());
  s.rx("ok");
  CHECK(s.flush().size() == 1);
  s.rx("ok");
  s.flush();
  s.rx("ok");
  CHECK(s.acked == s.acked_range(0, 3));
  CHECK(s.p.idle());
  s.rx("ok");  // an extra ok changes nothing
  CHECK(s.acked == s.acked_range(0, 3));
  CHECK(s.p.stats().max_lines_in_flight == 1);
}

TEST_CASE("ADVANCED_OK: send-ahead bounded by B, BUFSIZE-1 and the RX bytes", "[devices][protocol][window]") {
  ProtocolParams q;
  q.rx_buffer_bytes = 128;
  q.command_buffer_lines = 4;
  Script s(q);
  s.connect(true);
  CHECK(s.p.send_ahead_active());
  s.enqueue_moves(40);
  s.p.set_printing(true);
  auto first = s.flush();
  CHECK(first.size() == 3);  // min(B=3, BUFSIZE-1=3); 3 x 30 bytes fit 127
  std::size_t bytes = 0;
  for (auto& l : first) bytes += l.size();
  CHECK(bytes <= 127);
  s.rx("ok N1 P14 B1");          // the queue filled up: one free slot
  CHECK(s.flush().size() == 0);  // lines 2, 3 are still out and B=1
  s.rx("ok N3 P14 B3");
  CHECK(s.acked == s.acked_range(0, 3));
  CHECK(s.flush().size() == 3);
  s.rx("ok N6 P14 B0");  // queue full: one line may wait in the RX buffer
  CHECK(s.flush().size() == 1);
  CHECK(s.flush().empty());
  CHECK(s.p.stats().max_lines_in_flight == 3);
  CHECK(s.p.stats().max_bytes_in_flight <= 127);

  SECTION("long lines: the byte bound wins over B") {
    Script l(q);
    l.connect(true);
    for (int i = 0; i < 5; ++i)
      l.p.enqueue("G1 X100.12345 Y100.12345 Z0.30000 E1234.12345 F1234.5678 ; padded", i);
    CHECK(l.flush().size() == 1);  // two 75-byte lines exceed 127 bytes
  }
}

TEST_CASE("without ADVANCED_OK characters are counted: the unacknowledged bytes stay below the RX buffer",
          "[devices][protocol][window]") {
  ProtocolParams q;
  q.rx_buffer_bytes = 128;
  q.command_buffer_lines = 4;
  Script s(q);
  s.connect(false);
  CHECK(s.p.char_counting());
  CHECK(s.p.send_ahead_active());
  s.enqueue_moves(40);
  s.p.set_printing(true);
  const auto first = s.flush();
  REQUIRE(first.size() == 4);  // 4 x 29 bytes; a fifth would pass 128 - 1 - 8 margin bytes
  std::size_t bytes = 0;
  for (auto& l : first) bytes += l.size();
  CHECK(bytes <= 119);
  CHECK(bytes + first[0].size() > 119);
  while (s.acked.size() < 41) {  // every plain ok acknowledges the oldest line
    const std::size_t before = s.acked.size();
    s.rx("ok");
    REQUIRE(s.acked.size() == before + 1);
    CHECK(s.acked.back() == before);
    s.flush();
  }
  CHECK(s.p.idle());
  CHECK(s.p.stats().max_lines_in_flight == 4);
  CHECK(s.p.stats().max_bytes_in_flight <= 119);

  SECTION("after a Resend one line is in flight until the resent line is acknowledged, then a ramp") {
    Script r(q);
    r.connect(false);
    r.enqueue_moves(20);
    r.p.set_printing(true);
    REQUIRE(r.flush().size() == 4);
    r.rx("Error:checksum mismatch, Last Line: 1");
    r.rx("Resend: 2");
    r.rx("ok");
    CHECK(r.acked == r.acked_range(0, 1));
    const auto resent = r.flush();
    REQUIRE(resent.size() == 1);
    CHECK(resent[0].rfind("N2 ", 0) == 0);
    CHECK(r.flush().empty());
    r.rx("ok");
    CHECK(r.acked == r.acked_range(0, 2));
    CHECK(r.flush().size() == 2);  // the ramp: two lines now, then three
    r.rx("ok");
    CHECK(r.flush().size() == 2);
  }
  SECTION("the ok of a fragment (a cut tail answered Unknown command) acknowledges nothing") {
    Script r(q);
    r.connect(false);
    r.enqueue_moves(20);
    r.p.set_printing(true);
    REQUIRE(r.flush().size() == 4);
    r.rx("Error:checksum mismatch, Last Line: 0");
    r.rx("Resend: 1");
    r.rx("ok");
    REQUIRE(r.flush().size() == 1);
    r.rx("echo:Unknown command: \"5 Y2.25 E0.0125\"");
    r.rx("ok");
    CHECK(r.acked == r.acked_range(0, 0));  // N1 is not in yet
    CHECK(r.p.stats().foreign_oks == 1);
    r.rx("ok");
    CHECK(r.acked == r.acked_range(0, 1));
  }
}

TEST_CASE("counting characters, the M105 of an ok timeout goes even when lost oks left the window full",
          "[devices][protocol][timeout]") {
  ProtocolParams q = fast_timeouts();
  q.rx_buffer_bytes = 128;
  Script s(q);
  s.connect(false);
  s.enqueue_moves(10);
  s.p.set_printing(true);
  REQUIRE(s.flush().size() == 4);  // the firmware runs all four, and their oks are lost
  CHECK(s.flush().empty());
  s.advance(2.1);
  const auto probe = s.flush();
  REQUIRE(probe.size() == 1);
  CHECK(probe[0].find(" M105*") != std::string::npos);
  s.rx("ok T:205.0 /205.0 B:60.0 /60.0");  // the probe's ok: the printer holds everything before it
  CHECK(s.acked == s.acked_range(0, 5));
  CHECK(s.flush().size() == 4);
}

TEST_CASE("a line whose N was damaged on the wire is re-sent, not counted as acknowledged by its ok",
          "[devices][protocol][resend]") {
  ProtocolParams q;
  q.send_ahead = GENERATE(false, true);
  Script s(q);
  s.connect(false);
  s.enqueue_moves(3);
  s.p.set_printing(true);
  REQUIRE(s.flush().front() == "N1 G1 X0.5 Y2.25 E0.0125*101\n");
  // Taken without its N (`n1 ...`), answered Unknown command and ok; the firmware still wants N1.
  s.rx("echo:Unknown command: \"n1 G1 X0.5 Y2.25 E0.0125\"");
  s.rx("ok");
  CHECK(s.acked == s.acked_range(0, 0));
  const auto again = s.flush();
  REQUIRE(!again.empty());
  CHECK(again[0] == "N1 G1 X0.5 Y2.25 E0.0125*101\n");
  s.rx("ok");
  CHECK(s.acked == s.acked_range(0, 1));
}

TEST_CASE("F3: resend cascade with lines in flight is collapsed", "[devices][protocol][resend]") {
  Script s;
  s.connect(true);
  s.enqueue_moves(10);
  s.p.set_printing(true);
  REQUIRE(s.flush().size() == 3);  // N1..N3
  // N2 was lost on the wire: N1 is queued, N3 errors, Marlin drains its RX buffer.
  s.rx("ok N1 P15 B3");
  s.rx("Error:Line Number is not Last Line Number+1, Last Line: 1");
  s.rx("Resend: 2");
  s.rx("ok N1 P15 B3");
  // Marlin flushed its RX buffer: the resent line goes out alone (a second line behind it could
  // be cut by the flush of an echo and run as a fragment).
  auto again = s.flush();
  REQUIRE(again.size() == 1);
  CHECK(again[0] == s.wire[2].bytes);  // the exact bytes of N2 from the history
  CHECK(s.wire.back().retransmission);
  // An echo of the cascade from a line that was still in transit: ignored, nothing more goes out.
  s.rx("Error:Line Number is not Last Line Number+1, Last Line: 1");
  s.rx("Resend: 2");
  s.rx("ok N1 P15 B3");
  CHECK(s.flush().empty());
  CHECK(s.p.stats().resends_requested == 1);
  CHECK(s.p.stats().resends_ignored == 1);
  s.rx("ok N2 P15 B3");  // the resent line is in: the window ramps up, one more line per ok
  CHECK(s.flush().size() == 2);
  s.rx("ok N4 P15 B3");
  CHECK(s.acked == s.acked_range(0, 4));
  CHECK(s.flush().size() == 3);
  // Lines 2 and 3 went out twice in total, 4 once, 1 once: nothing else.
  std::vector<std::uint64_t> numbers;
  for (auto& o : s.wire) numbers.push_back(o.line);
  CHECK(numbers == std::vector<std::uint64_t>{0, 1, 2, 3, 2, 3, 4, 5, 6, 7});
}

TEST_CASE(
    "after a Resend one line is in flight until the resent line is acknowledged, then the window ramps up",
    "[devices][protocol][resend]") {
  ProtocolParams q;
  q.command_buffer_lines = 8;
  q.rx_buffer_bytes = 1024;
  Script s(q);
  s.connect(true);
  s.enqueue_moves(60);
  s.p.set_printing(true);
  REQUIRE(s.flush().size() == 3);  // B3 from the handshake's ok
  s.rx("ok N1 P15 B7");
  REQUIRE(s.flush().size() == 5);  // N4..N8: 7 in flight
  s.rx("Error:checksum mismatch, Last Line: 1");
  s.rx("Resend: 2");
  s.rx("ok N1 P15 B7");
  std::vector<std::size_t> burst;
  for (std::uint64_t acked = 2; acked < 12; ++acked) {
    burst.push_back(s.flush().size());
    s.rx(fmt::format("ok N{} P15 B7", acked));
  }
  // 1 (the resent N2 alone), then one more per acknowledgement, up to the window (7).
  CHECK(burst[0] == 1);
  CHECK(s.p.stats().max_lines_in_flight == 7);
  CHECK(std::vector<std::size_t>(burst.begin(), burst.begin() + 3) == std::vector<std::size_t>{1, 2, 2});
}

TEST_CASE("a genuine Resend among the echoes of an earlier one is honoured at once, not after a timeout",
          "[devices][protocol][resend]") {
  ProtocolParams q = fast_timeouts();
  q.resend_settle_s = 0.1;
  Script s(q);
  s.connect(true);
  s.enqueue_moves(10);
  s.p.set_printing(true);
  REQUIRE(s.flush().size() == 3);  // N1..N3
  s.rx("Error:checksum mismatch, Last Line: 0");
  s.rx("Resend: 1");
  s.rx("ok N0 P15 B3");
  REQUIRE(s.flush().size() == 1);  // N1 again, alone
  // N3 was still on the wire: its echo. Then the flush it caused also cut the resent N1, whose
  // tail ran as an unnumbered fragment: no ok for N1 ever comes.
  s.rx("Error:Line Number is not Last Line Number+1, Last Line: 0");
  s.rx("Resend: 1");
  s.rx("ok N0 P15 B3");
  s.rx("echo:Unknown command: \"66 Y2.25 E0.0125\"");
  s.rx("ok N0 P15 B3");
  CHECK(s.flush().empty());
  s.advance(0.05);
  CHECK(s.flush().empty());  // not yet: its ok may still come
  s.advance(0.06);
  const auto again = s.flush();  // 0.11 s after the Resend, far below the 2 s ok timeout
  REQUIRE(again.size() == 1);
  CHECK(again[0] == s.wire[1].bytes);
  CHECK(s.p.stats().timeouts == 0);
  s.rx("ok N1 P15 B3");
  CHECK(s.acked == s.acked_range(0, 1));

  SECTION("an echo followed by the resent line's ok re-sends nothing") {
    Script e(q);
    e.connect(true);
    e.enqueue_moves(10);
    e.p.set_printing(true);
    REQUIRE(e.flush().size() == 3);
    e.rx("Error:checksum mismatch, Last Line: 0");
    e.rx("Resend: 1");
    e.rx("ok N0 P15 B3");
    REQUIRE(e.flush().size() == 1);
    e.rx("Error:Line Number is not Last Line Number+1, Last Line: 0");
    e.rx("Resend: 1");
    e.rx("ok N0 P15 B3");
    e.rx("ok N1 P15 B3");
    e.advance(0.2);
    const auto next = e.flush();
    REQUIRE(!next.empty());
    CHECK(next[0] == e.wire[2].bytes);  // N2: N1 was not sent a third time
    CHECK(e.p.stats().resends_requested == 1);
  }
}

TEST_CASE("after a Resend nothing is re-sent until the bytes still on the wire have arrived",
          "[devices][protocol][resend]") {
  ProtocolParams q;
  q.baud = 115200;  // 11.52 bytes per ms
  Script s(q);
  s.connect(true);
  s.enqueue_moves(10);
  s.p.set_printing(true);
  REQUIRE(s.flush().size() == 3);  // ~90 bytes in flight
  s.rx("Error:checksum mismatch, Last Line: 0");
  s.rx("Resend: 1");
  s.rx("ok N0 P15 B3");
  CHECK(s.flush().empty());
  CHECK(s.p.next_deadline_s() < 0.02);
  s.advance(0.02);
  CHECK(s.flush().size() == 1);
}

TEST_CASE("F1/F2: a checksum error rewinds to exactly that line", "[devices][protocol][resend]") {
  Script s(ping_pong());
  s.connect(false);
  s.enqueue_moves(3);
  s.p.set_printing(true);
  s.flush();
  s.rx("ok");
  const auto n2 = s.flush();
  s.rx("Error:checksum mismatch, Last Line: 1");
  s.rx("Resend: 2");
  s.rx("ok");
  CHECK(s.flush() == n2);
  s.rx("ok");
  CHECK(s.acked == s.acked_range(0, 2));
}

TEST_CASE("F4: Resend without ok gets a simulated ok", "[devices][protocol][dialect]") {
  ProtocolParams q;
  q.resend_ok_timeout_s = 0.5;
  Script s(q);
  s.connect(false);
  s.enqueue_moves(3);
  s.flush();
  s.rx("Error:checksum mismatch, Last Line: 0");
  s.rx("Resend: 1");
  CHECK(s.flush().empty());
  s.advance(0.3);
  CHECK(s.flush().empty());
  s.advance(0.25);
  CHECK(s.flush() == std::vector<std::string>{s.wire[1].bytes});

  SECTION("or at once when a non-ok line arrives") {
    Script u(q);
    u.connect(false);
    u.enqueue_moves(3);
    u.flush();
    u.rx("Error:checksum mismatch, Last Line: 0");
    u.rx("Resend: 1");
    u.rx("T:20.0 /0.0 B:20.0 /0.0");
    CHECK(u.flush().size() == 1);
  }
}

TEST_CASE("F5: two oks after a Resend never widen the window", "[devices][protocol][dialect]") {
  Script s;
  s.connect(false);
  s.enqueue_moves(5);
  s.p.set_printing(true);
  s.flush();
  s.rx("Error:checksum mismatch, Last Line: 0");
  s.rx("Resend: 1");
  s.rx("ok");
  s.rx("ok");
  CHECK(s.flush().size() == 1);
  CHECK(s.acked == s.acked_range(0, 0));
  CHECK(s.p.lines_in_flight() == 1);
}

TEST_CASE("F6: the same Resend repeated is one request", "[devices][protocol][dialect]") {
  Script s;
  s.connect(false);
  s.enqueue_moves(5);
  s.flush();
  s.rx("Error:checksum mismatch, Last Line: 0");
  s.rx("Resend: 1");
  s.rx("Resend: 1");
  s.rx("Resend: 1");
  s.rx("ok");
  CHECK(s.flush().size() == 1);
  CHECK(s.p.stats().resends_requested == 1);
  CHECK(s.p.stats().resends_ignored == 2);
}

TEST_CASE("F8: a resend older than the history aborts a print, is ignored idle",
          "[devices][protocol][resend]") {
  ProtocolParams q;
  q.history_lines = 16;
  for (bool printing : {true, false}) {
    Script s(ping_pong(q));
    s.connect(false);
    s.p.set_printing(printing);
    s.enqueue_moves(40);
    for (int i = 0; i < 40; ++i) {
      REQUIRE(s.flush().size() == 1);
      s.rx("ok");
    }
    s.rx("Error:checksum mismatch, Last Line: 1");
    s.rx("Resend: 2");
    s.advance(0.6);  // no `start` followed: not a reset
    CHECK(s.failures.size() == (printing ? 1u : 0u));
    if (printing) CHECK_THAT(s.failures[0], Catch::Contains("older than"));
  }
}

TEST_CASE("F21: a resend for line 1 just before `start` is a reset, not a lost history",
          "[devices][protocol][resend]") {
  ProtocolParams q;
  q.history_lines = 16;
  Script s(q);
  s.connect(false);
  s.p.set_printing(true);
  s.enqueue_moves(30);
  for (int i = 0; i < 30; ++i) {
    s.flush();
    s.rx("ok");
  }
  s.rx("Error:Line Number is not Last Line Number+1, Last Line: 0");
  s.rx("Resend: 1");
  s.rx("ok");
  CHECK(s.flush().empty());
  s.rx("start");
  s.advance(1);
  CHECK(s.failures.empty());
  CHECK(s.resets == 1);
}

TEST_CASE("F9: resend of the never-sent line, or of line 1 after a reset, is ignored",
          "[devices][protocol][resend]") {
  Script s;
  s.connect(false);
  s.rx("Resend: 1");  // current line is 1: never sent
  s.enqueue_moves(1);
  CHECK(s.flush().size() == 1);
  s.rx("ok");
  s.rx("Resend: 2");
  CHECK(s.flush().empty());
  CHECK(s.p.stats().resends_ignored == 2);
  CHECK(s.p.stats().resends_requested == 0);
}

TEST_CASE("F10: endless resend of one line is 'communication stuck'", "[devices][protocol][resend]") {
  Script s;
  s.connect(false);
  s.enqueue_moves(3);
  s.p.set_printing(true);
  for (int i = 0; i < 12 && s.failures.empty(); ++i) {
    s.flush();
    s.rx("Error:checksum mismatch, Last Line: 0");
    s.rx("Resend: 1");
    s.rx("ok");
  }
  REQUIRE(s.failures.size() == 1);
  CHECK_THAT(s.failures[0], Catch::Contains("communication stuck"));
  CHECK(s.flush().empty());
}

TEST_CASE("F11/F12: a lost ok is recovered with a numbered M105", "[devices][protocol][timeout]") {
  ProtocolParams q = fast_timeouts();
  q.temperature_interval_s = 2;  // autoreports keep the line busy: the ok timeout still fires
  Script s(ping_pong(q));
  s.connect(false);
  s.enqueue_moves(3);
  s.p.set_printing(true);
  s.flush();
  s.advance(2.0);
  s.rx("T:20.0 /0.0 B:20.0 /0.0");
  s.advance(0.9);
  CHECK(s.flush().empty());
  s.advance(0.2);  // 3.1 s without an ok (max(comm, interval + 1))
  auto probe = s.flush();
  REQUIRE(probe.size() == 1);
  CHECK(probe[0] == "N2 M105*37\n");
  CHECK(s.p.stats().timeouts == 1);
  s.rx("ok T:20.0 /0.0 B:20.0 /0.0");  // the M105's answer: the printer holds lines 1 and 2
  CHECK(s.acked == s.acked_range(0, 2));
  CHECK(s.flush().size() == 1);  // the job goes on with N3
  CHECK(s.wire.back().line == 3);
}

TEST_CASE("without temperature reports the ok timeout has no interval floor",
          "[devices][protocol][timeout]") {
  ProtocolParams q = fast_timeouts();
  q.comm_timeout_s = 0.3;  // reports off (interval 0): 0.3 s, not interval + 1 s
  Script s(ping_pong(q));
  s.connect(false);
  s.enqueue_moves(2);
  s.p.set_printing(true);
  s.flush();
  s.advance(0.25);
  CHECK(s.flush().empty());
  s.advance(0.1);
  auto probe = s.flush();
  REQUIRE(probe.size() == 1);
  CHECK(probe[0] == "N2 M105*37\n");
  CHECK(s.p.stats().timeouts == 1);
}

TEST_CASE("F13: a lost ok during a resend re-sends the same line", "[devices][protocol][timeout]") {
  Script s(fast_timeouts());
  s.connect(false);
  s.enqueue_moves(3);
  s.p.set_printing(true);
  s.flush();
  s.rx("Error:checksum mismatch, Last Line: 0");
  s.rx("Resend: 1");
  s.rx("ok");
  const auto resent = s.flush();
  REQUIRE(resent.size() == 1);
  s.advance(2.1);
  CHECK(s.flush() == resent);  // never a new number
  s.rx("ok");
  CHECK(s.acked == s.acked_range(0, 1));
}

TEST_CASE("F14: a silent printer fails after too many consecutive timeouts", "[devices][protocol][timeout]") {
  Script s(fast_timeouts());
  s.connect(false);
  s.enqueue_moves(3);
  s.p.set_printing(true);
  s.flush();
  for (int i = 0; i < 10 && s.failures.empty(); ++i) {
    s.advance(2.1);
    s.flush();
  }
  REQUIRE(s.failures.size() == 1);
  CHECK_THAT(s.failures[0], Catch::Contains("Too many consecutive timeouts"));
  CHECK(s.p.stats().timeouts == 6);
}

TEST_CASE("F15/F16: long commands and busy keepalives", "[devices][protocol][timeout]") {
  SECTION("a long G28 without busy does not time out early") {
    Script s(fast_timeouts());
    s.connect(false);
    s.p.enqueue("G28", 0);
    s.p.set_printing(true);
    s.flush();
    s.advance(60);
    CHECK(s.p.stats().timeouts == 0);
    s.advance(41);
    CHECK(s.p.stats().timeouts == 1);
  }
  SECTION("busy: keeps it alive; a stall after it is found within the busy timeout") {
    ProtocolParams q = fast_timeouts();
    q.busy_timeout_s = 3;
    Script s(q);
    s.connect(false);
    s.p.enqueue("M109 S210", 0);
    s.p.set_printing(true);
    s.flush();
    for (int i = 0; i < 30; ++i) {
      s.advance(2);
      s.rx("echo:busy: processing");
    }
    CHECK(s.p.stats().timeouts == 0);
    CHECK(s.p.stats().busy_lines == 30);
    s.advance(2.9);
    CHECK(s.p.stats().timeouts == 0);
    s.advance(0.2);
    CHECK(s.p.stats().timeouts == 1);
  }
}

TEST_CASE("F17: wait is a capped credit while printing", "[devices][protocol][dialect]") {
  Script s(ping_pong());
  s.connect(false);
  s.enqueue_moves(5);
  s.rx("wait");  // idle: nothing
  s.p.set_printing(true);
  CHECK(s.flush().size() == 1);
  s.rx("wait");
  CHECK(s.flush().size() == 1);
  s.rx("wait");
  s.rx("wait");
  CHECK(s.flush().empty());  // never more than one line beyond the window
  CHECK(s.p.lines_in_flight() == 2);
}

TEST_CASE("F18: lines dropped without ok heal through ADVANCED_OK's N", "[devices][protocol][window]") {
  Script s;
  s.connect(true);
  s.enqueue_moves(6);
  s.p.set_printing(true);
  CHECK(s.flush().size() == 3);
  s.rx("ok N3 P15 B3");  // the oks of 1 and 2 never came
  CHECK(s.acked == s.acked_range(0, 3));
  CHECK(s.flush().size() == 3);
}

TEST_CASE("F19: inconsistent ADVANCED_OK counters fall back to ping-pong", "[devices][protocol][window]") {
  Script s;
  s.connect(true);
  s.enqueue_moves(10);
  s.p.set_printing(true);
  CHECK(s.flush().size() == 3);
  s.rx("ok N99 P15 B3");  // a line never sent
  CHECK_FALSE(s.p.send_ahead_active());
  s.rx("ok");
  s.rx("ok");
  CHECK(s.flush().size() == 1);
  CHECK(s.flush().empty());
  CHECK(s.acked == s.acked_range(0, 3));
}

TEST_CASE("F21/F27/F28/F29: resets, fatal and harmless errors", "[devices][protocol][errors]") {
  Script s;
  s.connect(false);
  s.rx("echo:Unknown command: \"X\"");
  s.rx("Error:Unknown command: \"X\"");
  s.rx("Error:open failed, File: a.gco");
  CHECK(s.failures.empty());
  s.rx("start");
  CHECK(s.resets == 1);
  s.rx("Error:Thermal Runaway, system stopped! Heater_ID: E0");
  s.rx("Error:Printer halted. kill() called!");
  REQUIRE(s.failures.size() == 1);
  CHECK_THAT(s.failures[0], Catch::Contains("Thermal Runaway"));
  s.enqueue_moves(1);
  CHECK(s.flush().empty());  // nothing is sent after a fatal error

  Script t;
  t.connect(false);
  t.rx("Error:Printer stopped due to errors. Fix the error and use M999 to restart.");
  REQUIRE(t.failures.size() == 1);
  CHECK_THAT(t.failures[0], Catch::Contains("stopped"));
}

TEST_CASE("Teacup rs and glued oks drive the same state machine (F7, F26)", "[devices][protocol][dialect]") {
  Script s;
  s.connect(false);
  s.enqueue_moves(3);
  s.flush();
  s.rx("rs N1 Expected checksum 67");
  s.rx("ok");
  CHECK(s.flush().size() == 1);
  CHECK(s.wire.back().retransmission);
  s.rx("File deleted:x.gcook");
  CHECK(s.acked == s.acked_range(0, 1));
  s.flush();
  s.rx(std::string("\0ok\r", 4));
  CHECK(s.acked == s.acked_range(0, 2));
}
