// The Marlin host protocol state machine (reference host-protocol.md §3.1-§3.4, §3.6).

#include <moldcell/devices/marlin_protocol.hpp>

#include <algorithm>
#include <cctype>
#include <charconv>
#include <cmath>
#include <cstdlib>
#include <limits>

#include <fmt/format.h>

#include <moldcell/core/log.hpp>

#include "gcode_words.hpp"

namespace moldcell::devices {

int checksum(std::string_view text) {
  unsigned cs = 0;
  for (char c : text) cs ^= static_cast<unsigned char>(c);
  return static_cast<int>(cs);
}

std::string frame_line(std::uint64_t line_number, std::string_view command) {
  std::string out = fmt::format("N{} {}", line_number, command);
  const int cs = checksum(out);
  out += '*';
  out += std::to_string(cs);
  out += '\n';
  return out;
}

std::string clean_line(std::string_view raw, bool* had_nul) {
  std::string out;
  out.reserve(raw.size());
  bool nul = false;
  for (char c : raw) {
    const auto u = static_cast<unsigned char>(c);
    if (u == 0) {
      nul = true;
      continue;
    }
    if (c == '\r' || c == '\n') continue;
    out += u >= 0x80 ? '?' : c;
  }
  const auto first = out.find_first_not_of(" \t");
  if (first == std::string::npos) {
    out.clear();
  } else {
    out.erase(0, first);
    out.erase(out.find_last_not_of(" \t") + 1);
  }
  if (had_nul) *had_nul = nul;
  return out;
}

namespace {

bool starts_with(std::string_view s, std::string_view prefix) {
  return s.substr(0, prefix.size()) == prefix;
}

std::string lower(std::string_view s) {
  std::string out(s);
  for (char& c : out) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return out;
}

bool contains(std::string_view haystack, std::string_view needle) {
  return haystack.find(needle) != std::string_view::npos;
}

std::optional<std::uint64_t> parse_uint(std::string_view s) {
  std::uint64_t v = 0;
  auto [p, ec] = std::from_chars(s.data(), s.data() + s.size(), v);
  if (ec != std::errc() || p == s.data()) return std::nullopt;
  return v;
}

/// `T:21.5 /200.0` style value after `key` (e.g. "T:", "B:"), with its optional "/target".
void parse_temperature(std::string_view line, std::string_view key, std::optional<double>& value,
                       std::optional<double>& target) {
  std::size_t pos = 0;
  while ((pos = line.find(key, pos)) != std::string_view::npos) {
    if (pos == 0 || line[pos - 1] == ' ') break;
    pos += key.size();
  }
  if (pos == std::string_view::npos) return;
  std::string rest(line.substr(pos + key.size()));
  char* end = nullptr;
  const double v = std::strtod(rest.c_str(), &end);
  if (end == rest.c_str()) return;
  value = v;
  const char* p = end;
  while (*p == ' ') ++p;
  if (*p == '/') {
    ++p;
    char* end2 = nullptr;
    const double t = std::strtod(p, &end2);
    if (end2 != p) target = t;
  }
}

Temperatures parse_temperatures(std::string_view line) {
  Temperatures t;
  parse_temperature(line, "T:", t.hotend_c, t.hotend_target_c);
  if (!t.hotend_c) parse_temperature(line, "T0:", t.hotend_c, t.hotend_target_c);
  parse_temperature(line, "B:", t.bed_c, t.bed_target_c);
  return t;
}

}  // namespace

std::vector<std::string> split_glued(std::string_view line) {
  // `ok` glued in front of the next line: "okecho:..." / "okT:..."
  if (line.size() > 2 && starts_with(line, "ok") && std::isalpha(static_cast<unsigned char>(line[2])) &&
      line[2] != 'N') {
    std::vector<std::string> out{"ok"};
    for (auto& part : split_glued(line.substr(2))) out.push_back(std::move(part));
    return out;
  }
  // An ok (plain or ADVANCED_OK) glued to the end of the previous output line:
  // "File deleted:x.gcook", " T:205.0 /205.0 B:60.0 /60.0 @:64 B@:64ok N12 P0 B3". A word that
  // merely ends in "ok" ("SD card ok", "look") is left alone: the character before the ok must
  // not be a blank or a letter, except in the file messages where Marlin is known to glue.
  if (!starts_with(line, "ok")) {
    std::size_t ok_at = std::string_view::npos;
    if (line.size() > 2 && line.substr(line.size() - 2) == "ok") {
      ok_at = line.size() - 2;
    } else if (auto pos = line.rfind("ok N"); pos != std::string_view::npos && pos > 0) {
      const Response tail = parse_response(line.substr(pos));
      if (tail.ok_line && tail.buffer_free) ok_at = pos;
    }
    if (ok_at != std::string_view::npos && ok_at > 0) {
      const char before = line[ok_at - 1];
      const bool file_message = starts_with(line, "File ") || starts_with(line, "Done ");
      if (before != ' ' && (file_message || !std::isalpha(static_cast<unsigned char>(before))))
        return {std::string(line.substr(0, ok_at)), std::string(line.substr(ok_at))};
    }
  }
  return {std::string(line)};
}

ErrorClass classify_error(std::string_view text) {
  const std::string t = lower(text);
  if (starts_with(t, "fatal:")) return ErrorClass::Fatal;
  if (contains(t, "no line number with checksum") || contains(t, "missing linenumber"))
    return ErrorClass::CommNoResend;
  if (contains(t, "line number is not last line number") || contains(t, "expected line") ||
      contains(t, "checksum mismatch") || contains(t, "wrong checksum") ||
      contains(t, "no checksum with line number") || contains(t, "missing checksum") ||
      contains(t, "format error"))
    return ErrorClass::CommResend;
  if (contains(t, "volume.init failed") || contains(t, "openroot failed") ||
      contains(t, "workdir open failed") || contains(t, "cannot enter subdir") ||
      contains(t, "file.open failed") || contains(t, "error writing to file") || contains(t, "open failed") ||
      contains(t, "cannot open"))
    return ErrorClass::Sd;
  if (contains(t, "unknown command")) return ErrorClass::UnknownCommand;
  if (contains(t, "printer stopped due to errors") || contains(t, "m999")) return ErrorClass::Stopped;
  if (contains(t, "kill() called") || contains(t, "printer halted") || contains(t, "thermal runaway") ||
      contains(t, "mintemp") || contains(t, "maxtemp") || contains(t, "heating failed") ||
      contains(t, "watchdog barked") || contains(t, "emergency") || contains(t, "lost communication"))
    return ErrorClass::Fatal;
  return ErrorClass::Unknown;
}

Response parse_response(std::string_view line) {
  Response r;
  r.text = std::string(line);
  if (line == "ok" || starts_with(line, "ok ") || starts_with(line, "ok:")) {
    r.kind = ResponseKind::Ok;
    std::string_view rest = line.substr(2);
    std::size_t i = 0;
    while (i < rest.size()) {
      while (i < rest.size() && rest[i] == ' ') ++i;
      std::size_t j = rest.find(' ', i);
      if (j == std::string_view::npos) j = rest.size();
      std::string_view tok = rest.substr(i, j - i);
      i = j;
      if (tok.empty()) continue;
      if (std::isdigit(static_cast<unsigned char>(tok[0]))) {
        if (auto v = parse_uint(tok); v && !r.ok_line && r.text.find(':') == std::string::npos)
          r.ok_line = *v;  // old Marlin / Sprinter: "ok 12"
      } else if (tok.size() > 1 && tok.find(':') == std::string_view::npos) {
        if (tok[0] == 'N') {
          if (auto v = parse_uint(tok.substr(1))) r.ok_line = *v;
        } else if (tok[0] == 'P') {
          if (auto v = parse_uint(tok.substr(1)))
            r.planner_free = static_cast<int>(std::min<std::uint64_t>(*v, 1 << 20));
        } else if (tok[0] == 'B') {
          if (auto v = parse_uint(tok.substr(1)))
            r.buffer_free = static_cast<int>(std::min<std::uint64_t>(*v, 1 << 20));
        }
      }
    }
    r.temperatures = parse_temperatures(line);
    return r;
  }
  if (starts_with(line, "Resend:") || starts_with(line, "rs ") || starts_with(line, "rs:")) {
    std::string_view rest = line.substr(starts_with(line, "Resend:") ? 7 : 3);
    std::size_t i = 0;
    while (i < rest.size() && (rest[i] == ' ' || rest[i] == 'N' || rest[i] == ':')) ++i;
    if (auto v = parse_uint(rest.substr(i))) {
      r.kind = ResponseKind::Resend;
      r.resend_line = *v;
      return r;
    }
    r.kind = ResponseKind::Other;
    return r;
  }
  if (starts_with(line, "Error:") || starts_with(line, "!!") || starts_with(line, "fatal:") ||
      starts_with(line, "Error ")) {
    r.kind = ResponseKind::Error;
    r.error_class = classify_error(line);
    return r;
  }
  if (starts_with(line, "echo:busy:") || starts_with(line, "busy:") || starts_with(line, "echo: busy:")) {
    r.kind = ResponseKind::Busy;
    return r;
  }
  if (line == "wait") {
    r.kind = ResponseKind::Wait;
    return r;
  }
  if (line == "start") {
    r.kind = ResponseKind::Start;
    return r;
  }
  if (starts_with(line, "FIRMWARE_NAME:") || starts_with(line, "NAME.")) {
    r.kind = ResponseKind::FirmwareInfo;
    return r;
  }
  if (starts_with(line, "Cap:")) {
    std::string_view rest = line.substr(4);
    const auto colon = rest.rfind(':');
    r.kind = ResponseKind::Capability;
    r.name = std::string(rest.substr(0, colon));
    r.flag = colon != std::string_view::npos && rest.substr(colon + 1) == "1";
    return r;
  }
  if (starts_with(line, "//action:")) {
    std::string_view rest = line.substr(9);
    r.kind = ResponseKind::Action;
    r.name = std::string(rest.substr(0, rest.find(' ')));
    return r;
  }
  if (starts_with(line, "T:") || starts_with(line, "T0:") || starts_with(line, "B:")) {
    r.kind = ResponseKind::Temperature;
    r.temperatures = parse_temperatures(line);
    return r;
  }
  return r;
}

void describe(ProtocolParams& p, core::FieldVisitor& v) {
  v.field("rx_buffer_bytes", p.rx_buffer_bytes, {0, 65536});
  v.field("command_buffer_lines", p.command_buffer_lines, {0, 64});
  v.field("send_ahead", p.send_ahead);
  v.field("char_count_margin_bytes", p.char_count_margin_bytes, {0, 1024});
  v.field("resend_ok_timeout_s", p.resend_ok_timeout_s, {0.05, 5});
  v.field("comm_timeout_s", p.comm_timeout_s, {0.2, 600});
  v.field("busy_timeout_s", p.busy_timeout_s, {0.2, 60});
  v.field("long_command_timeout_s", p.long_command_timeout_s, {1, 86400});
  v.field("temperature_interval_s", p.temperature_interval_s, {0, 60});
  v.field("max_timeouts_printing", p.max_timeouts_printing, {1, 100});
  v.field("max_timeouts_idle", p.max_timeouts_idle, {1, 100});
  v.field("max_consecutive_resends", p.max_consecutive_resends, {2, 1000});
  v.field("history_lines", p.history_lines, {16, 100000});
  v.field("baud", p.baud, {0, 4000000});
  v.field("resend_settle_s", p.resend_settle_s, {0.01, 5});
}

// ---------------------------------------------------------------------------------------------

HostProtocol::HostProtocol(ProtocolParams params) : params_(params) {
  MOLDCELL_ASSERT(params_.rx_buffer_bytes >= 16 && params_.command_buffer_lines >= 1 &&
                  params_.history_lines >= 16);
}

void HostProtocol::enqueue(std::string command, std::int64_t tag) {
  queue_.push_back({std::move(command), tag});
}

void HostProtocol::enqueue_front(std::string command, std::int64_t tag) {
  queue_.push_front({std::move(command), tag});
}

std::size_t HostProtocol::clear_queue() {
  const std::size_t n = queue_.size();
  queue_.clear();
  return n;
}

void HostProtocol::reset_numbering(std::int64_t tag) {
  queue_.clear();
  history_.clear();
  in_flight_.clear();
  bytes_in_flight_ = 0;
  history_base_ = next_line_ = resend_from_ = acked_through_ = 0;
  awaiting_resend_ok_ = false;
  have_stale_resend_ = false;
  have_last_resend_ = false;
  same_resend_count_ = 0;
  echoes_left_ = 0;
  extra_credit_ = 0;
  buffer_free_ = -1;
  consecutive_timeouts_ = 0;
  ramp_limit_ = 0;
  echo_check_ = false;
  resend_quiet_until_ = 0;
  foreign_oks_ = 0;
  failed_ = false;
  queue_.push_front({"M110 N0", tag});
}

std::optional<std::int64_t> HostProtocol::oldest_in_flight_tag() const {
  const std::uint64_t line = in_flight_.empty() ? acked_through_ : in_flight_.front().line;
  if (line >= next_line_) return std::nullopt;
  const HistoryEntry* h = history_at(line);
  if (!h) return std::nullopt;
  return h->tag;
}

const HostProtocol::HistoryEntry* HostProtocol::history_at(std::uint64_t line) const {
  if (line < history_base_ || line >= history_base_ + history_.size()) return nullptr;
  return &history_[static_cast<std::size_t>(line - history_base_)];
}

bool HostProtocol::window_allows(std::size_t bytes, bool probe) const {
  if (in_flight_.empty()) return true;
  // The byte bound holds: what the firmware has not read yet must fit its RX buffer. Except for
  // the M105 of an ok timeout while counting characters: a lost ok leaves a line counted in
  // flight that the firmware finished long ago (the silence says so), and only that probe's ok
  // tells the host.
  const bool lost_ok_probe = probe && char_counting() && consecutive_timeouts_ > 0;
  if (bytes_in_flight_ + bytes > byte_limit() && !lost_ok_probe) return false;
  // A granted credit (timeout, wait, simulated ok) allows one line beyond the window, never more;
  // not while a resent line is the one line in flight (unless a timeout asks for a probe).
  const bool credit = extra_credit_ > 0 && (ramp_limit_ != 1 || consecutive_timeouts_ > 0);
  return in_flight_.size() < line_limit() + (credit ? 1 : 0);
}

std::size_t HostProtocol::byte_limit() const {
  // Marlin's RX ring holds one byte less than its size; character counting keeps a margin more.
  const int margin = char_counting() ? std::max(0, params_.char_count_margin_bytes) : 0;
  return static_cast<std::size_t>(std::max(1, params_.rx_buffer_bytes - 1 - margin));
}

std::size_t HostProtocol::line_limit() const {
  if (!send_ahead_active()) return 1;
  // Character counting: the bytes alone bound the window (a line the command queue cannot take
  // yet waits in the RX buffer, which the byte bound keeps from overflowing). Not size_t's
  // maximum: window_allows adds a credit to it.
  std::size_t limit = std::size_t{1} << 20;
  if (advanced_window()) {
    const int cap = std::max(1, params_.command_buffer_lines - 1);
    limit = static_cast<std::size_t>(std::max(1, buffer_free_ < 0 ? cap : std::min(buffer_free_, cap)));
  }
  return ramp_limit_ > 0 ? std::min(limit, ramp_limit_) : limit;
}

void HostProtocol::push_in_flight(std::uint64_t line, std::size_t bytes, bool retransmission, double now_s) {
  if (in_flight_.empty()) last_ok_s_ = now_s;  // the ok watchdog starts with the first line out
  in_flight_.push_back({line, bytes, retransmission});
  bytes_in_flight_ += bytes;
  ++stats_.lines_sent;
  stats_.bytes_sent += bytes;
  stats_.max_lines_in_flight = std::max(stats_.max_lines_in_flight, in_flight_.size());
  stats_.max_bytes_in_flight = std::max(stats_.max_bytes_in_flight, bytes_in_flight_);
}

std::optional<Outgoing> HostProtocol::next_output(double now_s) {
  if (resend_quiet_until_ > 0 && now_s >= resend_quiet_until_) resend_quiet_until_ = 0;
  if (failed_ || awaiting_resend_ok_ || have_stale_resend_ || resend_quiet_until_ > 0) return std::nullopt;
  if (resend_from_ < next_line_) {
    const HistoryEntry* h = history_at(resend_from_);
    if (!h) {
      fail(core::ErrorCode::Device,
           fmt::format("line {} must be re-sent but has left the history", resend_from_));
      return std::nullopt;
    }
    if (!window_allows(h->bytes.size())) return std::nullopt;
    Outgoing out{h->bytes, resend_from_, h->tag, true};
    push_in_flight(resend_from_, h->bytes.size(), true, now_s);
    ++stats_.lines_retransmitted;
    ++resend_from_;
    return out;
  }
  if (queue_.empty()) return std::nullopt;
  std::string bytes = frame_line(next_line_, queue_.front().command);
  if (!window_allows(bytes.size(), queue_.front().tag == kProbeTag)) return std::nullopt;
  const Queued q = std::move(queue_.front());
  queue_.pop_front();
  const CommandTiming timing = command_timing(q.command);
  history_.push_back(
      {bytes, q.tag, timing.long_running, timing.extra_timeout_s, command_word(q.command) == "M105"});
  while (history_.size() > static_cast<std::size_t>(params_.history_lines)) {
    history_.pop_front();
    ++history_base_;
  }
  Outgoing out{std::move(bytes), next_line_, q.tag, false};
  push_in_flight(next_line_, out.bytes.size(), false, now_s);
  // M110 N<k> sets the firmware's last line to k (its argument), which is this line's number.
  ++next_line_;
  resend_from_ = next_line_;
  return out;
}

void HostProtocol::ack_through(std::uint64_t line) {
  const std::uint64_t last = std::min<std::uint64_t>(line, next_line_ == 0 ? 0 : next_line_ - 1);
  if (next_line_ == 0) return;
  for (std::uint64_t n = acked_through_; n <= last; ++n) {
    ProtocolEvent e;
    e.kind = ProtocolEvent::Kind::Acked;
    e.line = n;
    const HistoryEntry* h = history_at(n);
    e.tag = h ? h->tag : std::numeric_limits<std::int64_t>::min();
    events_.push_back(std::move(e));
  }
  if (last + 1 > acked_through_) acked_through_ = last + 1;
  while (!in_flight_.empty() && in_flight_.front().line <= last) {
    bytes_in_flight_ -= in_flight_.front().bytes;
    in_flight_.pop_front();
  }
  if (resend_from_ <= last && resend_from_ < next_line_) resend_from_ = last + 1;
  if (have_last_resend_ && acked_through_ > last_resend_) same_resend_count_ = 0;
  if (echo_check_ && acked_through_ > last_resend_) echo_check_ = false;  // it was an echo
  if (ramp_limit_ > 0 && acked_through_ > ramp_line_) {
    // The resent line is in: one more line in flight per acknowledgement, up to the window.
    ramp_line_ = acked_through_;
    if (++ramp_limit_ > static_cast<std::size_t>(std::max(1, params_.command_buffer_lines))) ramp_limit_ = 0;
  }
}

void HostProtocol::ack_oldest() {
  if (in_flight_.empty()) return;  // an extra ok (after wait, or a dialect's second ok): dropped
  ack_through(in_flight_.front().line);
}

void HostProtocol::fail(core::ErrorCode code, std::string message) {
  if (failed_) return;
  failed_ = true;
  ProtocolEvent e;
  e.kind = ProtocolEvent::Kind::Failed;
  e.error = core::Error{code, std::move(message)};
  events_.push_back(std::move(e));
}

void HostProtocol::on_line(std::string_view raw, double now_s) {
  bool nul = false;
  const std::string cleaned = clean_line(raw, &nul);
  if (nul) core::logger("devices")->info("NUL bytes in a received line (line noise): '{}'", cleaned);
  if (cleaned.empty()) return;
  last_rx_s_ = now_s;
  for (const std::string& part : split_glued(cleaned)) handle(parse_response(part), now_s);
}

void HostProtocol::handle_ok(const Response& r, double now_s) {
  last_ok_s_ = now_s;
  consecutive_timeouts_ = 0;
  retransmitted_on_timeout_ = false;
  extra_credit_ = 0;
  const bool advanced_format = r.ok_line && r.buffer_free;
  if (advanced_format && !advanced_ok_ && !advanced_ok_broken_) advanced_ok_ = true;
  if (awaiting_resend_ok_) {
    // The ok that follows a Resend belongs to the rejected line, not to anything in flight.
    awaiting_resend_ok_ = false;
    return;
  }
  if (foreign_oks_ > 0) {
    // The ok of a line that was not ours (a fragment answered `Unknown command`).
    --foreign_oks_;
    ++stats_.foreign_oks;
    return;
  }
  if (r.ok_line) {
    const std::uint64_t n = *r.ok_line;
    const bool sane =
        n < next_line_ && (!r.buffer_free || *r.buffer_free <= 4 * params_.command_buffer_lines + 4);
    if (!sane) {
      if (advanced_ok_) {
        core::logger("devices")->warn(
            "ADVANCED_OK counters look wrong ('{}'); falling back to one line in flight", r.text);
        advanced_ok_ = false;
        advanced_ok_broken_ = true;
      }
      ack_oldest();
      return;
    }
    if (r.buffer_free) buffer_free_ = *r.buffer_free;
    if (n + 1 > acked_through_) ack_through(n);
    return;
  }
  if (r.temperatures.hotend_c) {
    // "ok T:..." answers an M105: the printer holds everything up to the oldest M105 in flight.
    for (const Sent& s : in_flight_) {
      if (const HistoryEntry* h = history_at(s.line); h && h->is_m105) {
        ack_through(s.line);
        return;
      }
    }
  }
  if (advanced_window()) {
    extra_credit_ = 1;  // an ok without N cannot be attributed while several lines are out
    return;
  }
  ack_oldest();
}

void HostProtocol::check_foreign_line(const Response& r, double now_s) {
  // With ADVANCED_OK an ok without N is never attributed to a line: nothing to correct.
  if (advanced_ok_) return;
  const auto q1 = r.text.find('"');
  const auto q2 = r.text.rfind('"');
  if (q1 == std::string::npos || q2 <= q1 || !contains(lower(r.text), "unknown command")) return;
  std::string_view text = std::string_view(r.text).substr(q1 + 1, q2 - q1 - 1);
  text = text.substr(0, text.rfind('*'));  // a firmware that echoes the line's checksum too
  // The firmware answers in order: an unknown command of ours is the oldest line in flight.
  const HistoryEntry* h = in_flight_.empty() ? nullptr : history_at(in_flight_.front().line);
  if (h) {
    const std::string_view framed = std::string_view(h->bytes).substr(0, h->bytes.rfind('*'));
    const std::string_view command = framed.substr(std::min(framed.find(' ') + 1, framed.size()));
    // Ours, unknown to the firmware (its ok acknowledges it); a firmware may echo it in its own
    // case or spacing.
    if (lower(clean_line(text)) == lower(clean_line(command))) return;
    if (text.size() == framed.size() && text.size() > 1 && text.substr(1) == framed.substr(1)) {
      // Our line with its `N` damaged on the wire (`n462 G1 ...`): taken unnumbered, it ran
      // nothing and the firmware still waits for it. Re-send it as if asked; the ok that
      // follows is the unknown command's.
      core::logger("devices")->debug("line {} reached the printer without its N ('{}'); re-sending it",
                                     in_flight_.front().line, text);
      accept_resend(in_flight_.front().line, now_s);
      return;
    }
  }
  // Not a line of ours: the tail of one cut by an RX flush (Marlin 1.1). Its ok follows and must
  // not acknowledge a line of ours.
  ++foreign_oks_;
}

void HostProtocol::handle_resend(std::uint64_t r, double now_s) {
  if (r >= next_line_) {
    // Never sent (the printer saw N-1 twice, or a leftover right after a reset): nothing to do.
    ++stats_.resends_ignored;
    return;
  }
  if (advanced_ok_ && r < acked_through_ && r >= history_base_ &&
      r + 2 * static_cast<std::uint64_t>(params_.command_buffer_lines) >= acked_through_) {
    // ADVANCED_OK said the printer holds line r, a few lines back: a late echo of an earlier
    // cascade (a request further back is handled below: re-sent, or fatal beyond the history).
    ++stats_.resends_ignored;
    return;
  }
  if (have_last_resend_ && r == last_resend_) {
    const bool repeat = !error_since_resend_;                       // Repetier repeats
    const bool echo = last_error_line_number_ && echoes_left_ > 0;  // Marlin's cascade
    if (repeat || echo) {
      if (echo && !repeat) --echoes_left_;
      ++stats_.resends_ignored;
      // Marlin answers every Resend with an ok: a plain one must not acknowledge a line of ours.
      if (!advanced_ok_ && echo) {
        awaiting_resend_ok_ = true;
        resend_ok_deadline_ = now_s + params_.resend_ok_timeout_s;
      }
      // Bytes still arriving: wait a little longer before the line is re-sent.
      if (params_.baud > 0)
        resend_quiet_until_ = std::max(resend_quiet_until_, now_s + 1000.0 / params_.baud);
      // The resent line is already out again: this is either an echo (its ok follows) or a new
      // loss of it (nothing follows). Decide after resend_settle_s, not after a timeout.
      if (!in_flight_.empty() && in_flight_.front().line == r && in_flight_.front().retransmission &&
          !echo_check_) {
        echo_check_ = true;
        echo_check_deadline_ = now_s + params_.resend_settle_s;
      }
      error_since_resend_ = false;
      last_error_line_number_ = false;
      return;
    }
  }
  accept_resend(r, now_s);
}

void HostProtocol::accept_resend(std::uint64_t r, double now_s) {
  // Only requests acted upon count towards "stuck": collapsed echoes and repeats do not.
  if (have_last_resend_ && r == last_resend_) {
    if (++same_resend_count_ >= params_.max_consecutive_resends) {
      fail(core::ErrorCode::Device,
           fmt::format("communication stuck: the printer asked for line {} {} times in a row", r,
                       same_resend_count_));
      return;
    }
  } else {
    same_resend_count_ = 1;
  }
  if (r < history_base_) {
    if (printing_) {
      // Fatal unless a `start` follows at once: a rebooted printer asks for line 1 before (or
      // after) its banner, and a reset is reported as such.
      stale_resend_ = r;
      stale_resend_deadline_ = now_s + params_.resend_ok_timeout_s;
      have_stale_resend_ = true;
    } else {
      ++stats_.resends_ignored;
    }
    return;
  }
  if (r < acked_through_) {
    core::logger("devices")->info(
        "the printer asked for line {} after it was counted as acknowledged "
        "(a dialect's extra ok); re-sending from there",
        r);
  } else if (r > 0) {
    ack_through(r - 1);
  }
  // Marlin flushed its RX buffer: every line in flight is gone, and the bytes of them still on
  // the wire arrive after the flush (as echoes of the error, or as fragments without N). The
  // resent line goes out alone once they are in, and the window ramps up after its ok.
  if (params_.baud > 0)
    resend_quiet_until_ = now_s + (static_cast<double>(bytes_in_flight_) + 8.0) * 10.0 / params_.baud;
  in_flight_.clear();
  bytes_in_flight_ = 0;
  echoes_left_ = next_line_ - 1 - r;
  resend_from_ = r;
  awaiting_resend_ok_ = true;
  resend_ok_deadline_ = now_s + params_.resend_ok_timeout_s;
  last_resend_ = r;
  have_last_resend_ = true;
  error_since_resend_ = false;
  last_error_line_number_ = false;
  echo_check_ = false;
  ramp_limit_ = 1;
  ramp_line_ = r;
  extra_credit_ = 0;
  ++stats_.resends_requested;
}

void HostProtocol::handle(const Response& r, double now_s) {
  if (awaiting_resend_ok_ && r.kind != ResponseKind::Ok && r.kind != ResponseKind::Error &&
      r.kind != ResponseKind::Resend && r.kind != ResponseKind::Busy)
    awaiting_resend_ok_ = false;  // a firmware that sends no ok after Resend: simulate it now
  switch (r.kind) {
    case ResponseKind::Ok:
      handle_ok(r, now_s);
      break;
    case ResponseKind::Resend:
      handle_resend(r.resend_line, now_s);
      break;
    case ResponseKind::Error: {
      ++stats_.errors_reported;
      switch (r.error_class) {
        case ErrorClass::CommResend: {
          error_since_resend_ = true;
          const std::string t = lower(r.text);
          last_error_line_number_ = contains(t, "line number") || contains(t, "expected line");
          break;
        }
        case ErrorClass::CommNoResend:
          extra_credit_ = 1;
          break;
        case ErrorClass::Fatal:
          fail(core::ErrorCode::Device, "the printer halted: " + r.text + " (it needs a reset)");
          break;
        case ErrorClass::Stopped:
          fail(core::ErrorCode::Device, "the printer stopped: " + r.text);
          break;
        case ErrorClass::Unknown:
          fail(core::ErrorCode::Device, "the printer reported an error: " + r.text);
          break;
        case ErrorClass::Sd:
        case ErrorClass::UnknownCommand:
        case ErrorClass::None:
          break;
      }
      ProtocolEvent e;
      e.kind = ProtocolEvent::Kind::Response;
      e.response = r;
      e.oldest_tag = oldest_in_flight_tag();
      events_.push_back(std::move(e));
      break;
    }
    case ResponseKind::Busy:
      busy_seen_ = true;
      ++stats_.busy_lines;
      last_ok_s_ = now_s;
      break;
    case ResponseKind::Wait:
      if (printing_) extra_credit_ = 1;
      break;
    case ResponseKind::Start: {
      have_stale_resend_ = false;
      ProtocolEvent e;
      e.kind = ProtocolEvent::Kind::Reset;
      e.response = r;
      events_.push_back(std::move(e));
      break;
    }
    default: {
      ProtocolEvent e;
      e.kind = ProtocolEvent::Kind::Response;
      e.response = r;
      e.oldest_tag = oldest_in_flight_tag();
      events_.push_back(std::move(e));
      if (r.kind == ResponseKind::Other) check_foreign_line(r, now_s);
      break;
    }
  }
  // Ok lines can carry temperatures (M105) too.
  if (r.kind == ResponseKind::Ok && (r.temperatures.hotend_c || r.temperatures.bed_c)) {
    ProtocolEvent e;
    e.kind = ProtocolEvent::Kind::Response;
    e.response = r;
    events_.push_back(std::move(e));
  }
}

double HostProtocol::ok_timeout_s() const {
  double t = busy_seen_ ? params_.busy_timeout_s : params_.comm_timeout_s;
  // Reports (or polls) every interval: the timeout is at least one interval plus a margin. With
  // reports off (0) there is nothing to wait for, so no floor.
  if (params_.temperature_interval_s > 0) t = std::max(t, params_.temperature_interval_s + 1.0);
  if (!busy_seen_) {
    double extra = 0;
    bool long_running = false;
    for (const Sent& s : in_flight_) {
      if (const HistoryEntry* h = history_at(s.line); h && h->long_running) {
        long_running = true;
        extra = std::max(extra, h->extra_timeout_s);
      }
    }
    if (long_running) t = std::max(t, params_.long_command_timeout_s + extra);
  }
  return t;
}

double HostProtocol::next_deadline_s() const {
  double d = std::numeric_limits<double>::infinity();
  if (failed_) return d;
  if (awaiting_resend_ok_) d = std::min(d, resend_ok_deadline_);
  if (echo_check_) d = std::min(d, echo_check_deadline_);
  if (resend_quiet_until_ > 0) d = std::min(d, resend_quiet_until_);
  if (have_stale_resend_) d = std::min(d, stale_resend_deadline_);
  if (!in_flight_.empty() || awaiting_resend_ok_) d = std::min(d, last_ok_s_ + ok_timeout_s());
  return d;
}

void HostProtocol::on_tick(double now_s) {
  if (failed_) return;
  if (awaiting_resend_ok_ && now_s >= resend_ok_deadline_) awaiting_resend_ok_ = false;
  if (resend_quiet_until_ > 0 && now_s >= resend_quiet_until_) resend_quiet_until_ = 0;
  if (echo_check_ && now_s >= echo_check_deadline_) {
    echo_check_ = false;
    // No ok for the resent line after that Resend: it was lost again, not an echo.
    if (acked_through_ <= last_resend_) {
      accept_resend(last_resend_, now_s);
      awaiting_resend_ok_ = false;  // its ok came before the deadline, or never comes
      if (failed_) return;
    }
  }
  if (have_stale_resend_ && now_s >= stale_resend_deadline_) {
    fail(core::ErrorCode::Device,
         fmt::format("the printer asked for line {}, which is older than the {} lines "
                     "kept for resends; the job cannot continue without guessing",
                     stale_resend_, history_.size()));
    return;
  }
  if (in_flight_.empty() || now_s < last_ok_s_ + ok_timeout_s()) return;
  ++stats_.timeouts;
  ++consecutive_timeouts_;
  foreign_oks_ = 0;  // whatever ok was owed to a fragment did not come
  const int limit = printing_ ? params_.max_timeouts_printing : params_.max_timeouts_idle;
  if (consecutive_timeouts_ > limit) {
    fail(core::ErrorCode::Timeout,
         fmt::format("Too many consecutive timeouts ({}): the printer stopped answering",
                     consecutive_timeouts_));
    return;
  }
  last_ok_s_ = now_s;
  if (in_flight_.front().retransmission && !retransmitted_on_timeout_) {
    // During a resend: send the same line again, never a new number (OctoPrint #1271).
    retransmitted_on_timeout_ = true;
    resend_from_ = in_flight_.front().line;
    in_flight_.clear();
    bytes_in_flight_ = 0;
    return;
  }
  // Provoke an ok with a numbered M105: if the lost thing was our line, the printer asks for it
  // again; if it was the ok, the M105's ok acknowledges what is in flight.
  const bool probe_queued =
      std::any_of(queue_.begin(), queue_.end(), [](const Queued& q) { return q.tag == kProbeTag; });
  if (!probe_queued) enqueue_front("M105", kProbeTag);
  extra_credit_ = 1;
}

std::vector<ProtocolEvent> HostProtocol::take_events() {
  std::vector<ProtocolEvent> out;
  out.swap(events_);
  return out;
}

}  // namespace moldcell::devices
