#pragma once
// Follows the machine state a G-code stream implies (position, modes, feed, heater targets), so
// that pause can park and resume can return without asking the printer (private to devices/src).

#include <string_view>

namespace moldcell::devices {

class MachineTracker {
 public:
  /// Updates the state with one command (as sent, in order).
  void apply(std::string_view command);

  double x() const { return x_; }
  double y() const { return y_; }
  double z() const { return z_; }
  double e() const { return e_; }
  double feed_mm_min() const { return feed_; }
  bool relative_positioning() const { return relative_xyz_; }
  bool relative_extrusion() const { return relative_e_; }
  double hotend_target_c() const { return hotend_c_; }
  double bed_target_c() const { return bed_c_; }

 private:
  double x_ = 0, y_ = 0, z_ = 0, e_ = 0, feed_ = 1500;
  bool relative_xyz_ = false, relative_e_ = false;
  double hotend_c_ = 0, bed_c_ = 0;
};

}  // namespace moldcell::devices
