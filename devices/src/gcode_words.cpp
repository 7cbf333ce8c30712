#include "gcode_words.hpp"

#include <array>
#include <cctype>
#include <cstdlib>

namespace moldcell::devices {

std::string command_word(std::string_view command) {
  std::size_t i = 0;
  while (i < command.size() && command[i] == ' ') ++i;
  if (i >= command.size() || !std::isalpha(static_cast<unsigned char>(command[i]))) return {};
  std::string word(1, static_cast<char>(std::toupper(static_cast<unsigned char>(command[i++]))));
  while (i + 1 < command.size() && command[i] == '0' &&
         std::isdigit(static_cast<unsigned char>(command[i + 1])))
    ++i;
  while (i < command.size() && (std::isdigit(static_cast<unsigned char>(command[i])) || command[i] == '.'))
    word += command[i++];
  return word;
}

std::optional<double> parameter(std::string_view command, char letter) {
  // Skip the command word itself.
  std::size_t i = command.find_first_of(" \t");
  while (i != std::string_view::npos && i < command.size()) {
    while (i < command.size() && (command[i] == ' ' || command[i] == '\t')) ++i;
    if (i >= command.size()) break;
    if (std::toupper(static_cast<unsigned char>(command[i])) == letter) {
      const std::string rest(command.substr(i + 1, 32));
      char* end = nullptr;
      const double v = std::strtod(rest.c_str(), &end);
      if (end != rest.c_str()) return v;
      return 0.0;
    }
    i = command.find_first_of(" \t", i);
  }
  return std::nullopt;
}

CommandTiming command_timing(std::string_view command) {
  static const std::array<std::string_view, 12> long_running{"G4",   "G28",  "G29",  "G30",  "G32",  "M400",
                                                             "M226", "M600", "M109", "M190", "M191", "M116"};
  const std::string word = command_word(command);
  CommandTiming t;
  for (auto w : long_running) t.long_running = t.long_running || word == w;
  if (word == "G4") {
    if (auto p = parameter(command, 'P')) t.extra_timeout_s = *p / 1000.0;
    if (auto s = parameter(command, 'S')) t.extra_timeout_s = *s;
  }
  return t;
}

}  // namespace moldcell::devices
