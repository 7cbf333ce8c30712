#include "gcode.hpp"

#include <cctype>
#include <charconv>

namespace moldcell::sim {

namespace {
// Reads a number at `pos` (optional sign, digits, one dot); returns the characters used.
std::size_t read_number(std::string_view s, std::size_t pos, double& out) {
  std::size_t end = pos;
  if (end < s.size() && (s[end] == '-' || s[end] == '+')) ++end;
  bool digits = false, dot = false;
  while (end < s.size() && (std::isdigit(static_cast<unsigned char>(s[end])) || (s[end] == '.' && !dot))) {
    if (s[end] == '.')
      dot = true;
    else
      digits = true;
    ++end;
  }
  if (!digits) return 0;
  const char* first = s.data() + pos + (s[pos] == '+' ? 1 : 0);
  const auto r = std::from_chars(first, s.data() + end, out);
  if (r.ec != std::errc()) return 0;
  return end - pos;
}
}  // namespace

std::optional<Gcode> parse_gcode(std::string_view text) {
  Gcode g;
  std::size_t i = 0;
  while (i < text.size() && text[i] == ' ') ++i;
  if (i >= text.size()) return std::nullopt;
  const char letter = static_cast<char>(std::toupper(static_cast<unsigned char>(text[i])));
  if (letter != 'G' && letter != 'M' && letter != 'T') return std::nullopt;
  double number = 0;
  const std::size_t used = read_number(text, i + 1, number);
  if (used == 0 || number < 0) return std::nullopt;
  g.letter = letter;
  g.code = static_cast<int>(number);
  i += 1 + used;
  g.args = text.substr(i);
  while (!g.args.empty() && g.args.front() == ' ') g.args.remove_prefix(1);
  while (i < text.size()) {
    const char c = static_cast<char>(std::toupper(static_cast<unsigned char>(text[i])));
    if (c >= 'A' && c <= 'Z') {
      double v = 0;
      const std::size_t n = i + 1 < text.size() ? read_number(text, i + 1, v) : 0;
      g.seen |= 1u << (c - 'A');
      g.value[c - 'A'] = v;
      i += 1 + n;
    } else {
      ++i;
    }
  }
  return g;
}

}  // namespace moldcell::sim
