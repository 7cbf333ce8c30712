#pragma once
// The simulator's G-code word parser (Marlin's GCodeParser in miniature): one command word
// (G, M or T with its number) and letter parameters.

#include <array>
#include <cstdint>
#include <optional>
#include <string>
#include <string_view>

namespace moldcell::sim {

struct Gcode {
  char letter = 0;         ///< 'G', 'M' or 'T'
  int code = -1;           ///< the command number
  std::uint32_t seen = 0;  ///< bit i: parameter 'A'+i present
  std::array<double, 26> value{};
  std::string_view args;  ///< the text after the command word (M117/M118 messages)

  bool has(char c) const { return (seen >> (c - 'A')) & 1u; }
  double get(char c, double fallback) const { return has(c) ? value[c - 'A'] : fallback; }
  bool is(char l, int n) const { return letter == l && code == n; }
};

/// Parses `text` (no line number, no checksum). A parameter letter without a number counts as
/// present with value 0 (`G28 X`). Returns nullopt when the text does not start with a command
/// word.
std::optional<Gcode> parse_gcode(std::string_view text);

}  // namespace moldcell::sim
