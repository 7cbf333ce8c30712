#pragma once
// Small G-code helpers shared by the protocol and the session (private to devices/src).

#include <optional>
#include <string>
#include <string_view>

namespace moldcell::devices {

/// The command word, upper-cased, without leading zeros: "G1", "M104", "T0"; empty for none.
std::string command_word(std::string_view command);
/// The numeric value of parameter `letter` (upper case), e.g. S of "M104 S210".
std::optional<double> parameter(std::string_view command, char letter);

struct CommandTiming {
  bool long_running = false;   ///< G4 G28 G29 G30 G32 M400 M226 M600 M109 M190 M191 M116
  double extra_timeout_s = 0;  ///< a G4's dwell
};
CommandTiming command_timing(std::string_view command);

}  // namespace moldcell::devices
