#pragma once
// A minimal ping-pong host for the simulator tests (OctoPrint's model in a few lines): one line
// in flight, resend on `Resend:`/`rs`, an unnumbered M105 to provoke an ok after a silence, a
// simulated ok when a Resend comes without one. Just enough to stream programs through faults.

#include <cstdint>
#include <string>
#include <vector>

#include "pty_client.hpp"

namespace moldcell::sim::test {

/// The commands of a G-code program as a host sends them: comments stripped, trimmed, blank
/// lines skipped.
std::vector<std::string> program_commands(const std::string& program);

struct StreamOptions {
  /// Silence after which an unnumbered M105 is sent, wall s.
  double tickle_s = 0.3;
  /// A Resend without an ok is followed by a simulated ok after this, wall s.
  double resend_ok_s = 0.1;
  /// Give up after this much wall time.
  double limit_s = 60;
};

struct StreamResult {
  bool completed = false;  ///< every line acked
  bool killed = false;     ///< the printer halted
  int resends = 0, tickles = 0, starts = 0;
  std::vector<std::string> log;  ///< every line received (capped)
};

/// Handshake (M110 N0) then streams `commands` numbered from 1.
StreamResult stream(PtyClient& client, const std::vector<std::string>& commands, const StreamOptions& options = {});

/// Waits for the boot banner and does the M110 N0 handshake. False on timeout.
bool handshake(PtyClient& client, double timeout_s = 10);

}  // namespace moldcell::sim::test
