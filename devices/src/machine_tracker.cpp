#include "machine_tracker.hpp"

#include "gcode_words.hpp"

namespace moldcell::devices {

void MachineTracker::apply(std::string_view command) {
  const std::string word = command_word(command);
  if (word == "G0" || word == "G1" || word == "G2" || word == "G3") {
    auto axis = [&](char letter, double& value, bool relative) {
      if (auto v = parameter(command, letter)) value = relative ? value + *v : *v;
    };
    axis('X', x_, relative_xyz_);
    axis('Y', y_, relative_xyz_);
    axis('Z', z_, relative_xyz_);
    axis('E', e_, relative_xyz_ || relative_e_);
    if (auto f = parameter(command, 'F'); f && *f > 0) feed_ = *f;
  } else if (word == "G90") {
    relative_xyz_ = false;
    relative_e_ = false;
  } else if (word == "G91") {
    relative_xyz_ = true;
    relative_e_ = true;
  } else if (word == "M82") {
    relative_e_ = false;
  } else if (word == "M83") {
    relative_e_ = true;
  } else if (word == "G92") {
    const bool any = parameter(command, 'X') || parameter(command, 'Y') || parameter(command, 'Z') ||
                     parameter(command, 'E');
    if (auto v = parameter(command, 'X')) x_ = *v;
    if (auto v = parameter(command, 'Y')) y_ = *v;
    if (auto v = parameter(command, 'Z')) z_ = *v;
    if (auto v = parameter(command, 'E')) e_ = *v;
    if (!any) x_ = y_ = z_ = e_ = 0;
  } else if (word == "G28") {
    const bool any = parameter(command, 'X') || parameter(command, 'Y') || parameter(command, 'Z');
    if (!any || parameter(command, 'X')) x_ = 0;
    if (!any || parameter(command, 'Y')) y_ = 0;
    if (!any || parameter(command, 'Z')) z_ = 0;
  } else if (word == "M104" || word == "M109") {
    if (auto s = parameter(command, 'S')) hotend_c_ = *s;
    else if (auto r = parameter(command, 'R')) hotend_c_ = *r;
  } else if (word == "M140" || word == "M190") {
    if (auto s = parameter(command, 'S')) bed_c_ = *s;
    else if (auto r = parameter(command, 'R')) bed_c_ = *r;
  }
}

}  // namespace moldcell::devices
