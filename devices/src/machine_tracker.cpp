#include "machine_tracker.hpp"

#include "gcode_words.hpp"

namespace moldcell::devices {

bool MachineTracker::apply(std::string_view command) {
  const std::string word = command_word(command);
  static constexpr char kLetters[4] = {'X', 'Y', 'Z', 'E'};
  const double unit = inches_ ? 25.4 : 1.0;
  if (word == "G0" || word == "G1" || word == "G2" || word == "G3") {
    for (int a = 0; a < 4; ++a) {
      const auto v = parameter(command, kLetters[a]);
      if (!v) continue;
      const bool relative = relative_xyz_ || (a == E && relative_e_);
      pos_[a] = relative ? pos_[a] + *v * unit : *v * unit + offset_[a];
    }
    if (auto f = parameter(command, 'F'); f && *f > 0) feed_ = *f * unit;
    return true;
  }
  if (word == "G90") {
    relative_xyz_ = false;
  } else if (word == "G91") {
    relative_xyz_ = true;
  } else if (word == "M82") {
    relative_e_ = false;
  } else if (word == "M83") {
    relative_e_ = true;
  } else if (word == "G20") {
    inches_ = true;
  } else if (word == "G21") {
    inches_ = false;
  } else if (word == "G92") {
    bool any = false;
    for (int a = 0; a < 4; ++a) any = any || parameter(command, kLetters[a]).has_value();
    for (int a = 0; a < 4; ++a) {
      if (const auto v = parameter(command, kLetters[a]))
        offset_[a] = pos_[a] - *v * unit;
      else if (!any)
        offset_[a] = pos_[a];
    }
  } else if (word == "G28") {
    const bool any = parameter(command, 'X') || parameter(command, 'Y') || parameter(command, 'Z');
    for (int a = 0; a < 3; ++a)
      if (!any || parameter(command, kLetters[a])) pos_[a] = offset_[a] = 0;
    homed_ = true;
  } else if (word == "M104" || word == "M109") {
    if (auto s = parameter(command, 'S'))
      hotend_c_ = *s;
    else if (auto r = parameter(command, 'R'))
      hotend_c_ = *r;
  } else if (word == "M140" || word == "M190") {
    if (auto s = parameter(command, 'S'))
      bed_c_ = *s;
    else if (auto r = parameter(command, 'R'))
      bed_c_ = *r;
  }
  return false;
}

}  // namespace moldcell::devices
