#include <moldcell/sim/motion.hpp>

#include <algorithm>
#include <cmath>

#include <moldcell/core/error.hpp>

namespace moldcell::sim {

MotionLimits MotionLimits::from_profile(const core::PrinterProfile& p) {
  MotionLimits m;
  m.max_speed_mm_s = {p.max_speed_x_mm_s, p.max_speed_y_mm_s, p.max_speed_z_mm_s, p.max_speed_e_mm_s};
  m.max_accel_mm_s2 = {p.max_accel_x_mm_s2, p.max_accel_y_mm_s2, p.max_accel_z_mm_s2, p.max_accel_e_mm_s2};
  m.jerk_mm_s = {p.jerk_xy_mm_s, p.jerk_xy_mm_s, p.jerk_z_mm_s, p.jerk_e_mm_s};
  m.print_accel_mm_s2 = p.print_accel_mm_s2;
  m.travel_accel_mm_s2 = p.travel_accel_mm_s2;
  m.retract_accel_mm_s2 = p.max_accel_e_mm_s2;
  return m;
}

double trapezoid_time_s(double length_mm, double entry_mm_s, double nominal_mm_s, double exit_mm_s,
                        double accel_mm_s2) {
  if (length_mm <= 0) return 0;
  const double a = accel_mm_s2;
  const double v0 = std::min(entry_mm_s, nominal_mm_s), v1 = std::min(exit_mm_s, nominal_mm_s);
  const double accel_d = (nominal_mm_s * nominal_mm_s - v0 * v0) / (2 * a);
  const double decel_d = (nominal_mm_s * nominal_mm_s - v1 * v1) / (2 * a);
  if (accel_d + decel_d <= length_mm) {
    return (nominal_mm_s - v0) / a + (nominal_mm_s - v1) / a + (length_mm - accel_d - decel_d) / nominal_mm_s;
  }
  // No cruise: the ramps meet at the peak speed (never below max(v0, v1) for a feasible plan).
  const double peak =
      std::sqrt(std::max((2 * a * length_mm + v0 * v0 + v1 * v1) / 2, std::max(v0, v1) * std::max(v0, v1)));
  return (peak - v0) / a + (peak - v1) / a;
}

namespace {
double allowable_speed(double accel, double target_speed, double distance) {
  return std::sqrt(target_speed * target_speed + 2 * accel * distance);
}
}  // namespace

bool Planner::push(const Axes& delta, double feed_mm_s) {
  Block b;
  b.delta_mm = delta;
  const double xyz = std::sqrt(delta[0] * delta[0] + delta[1] * delta[1] + delta[2] * delta[2]);
  b.length_mm = xyz > 1e-9 ? xyz : std::abs(delta[3]);
  if (b.length_mm <= 1e-9 || !(feed_mm_s > 0)) return false;

  // Nominal speed limited per axis (Marlin's speed_factor).
  double speed = feed_mm_s;
  for (int i = 0; i < 4; ++i) {
    const double axis = std::abs(delta[i]) / b.length_mm * speed;
    if (axis > limits_.max_speed_mm_s[i]) speed *= limits_.max_speed_mm_s[i] / axis;
  }
  b.nominal_mm_s = speed;
  Axes current_speed{};
  for (int i = 0; i < 4; ++i) current_speed[i] = delta[i] / b.length_mm * speed;

  // Acceleration by move kind, then limited per axis.
  const bool has_e = std::abs(delta[3]) > 1e-12;
  double accel = !has_e ? limits_.travel_accel_mm_s2
                        : (xyz > 1e-9 ? limits_.print_accel_mm_s2 : limits_.retract_accel_mm_s2);
  for (int i = 0; i < 4; ++i) {
    const double axis = std::abs(delta[i]) / b.length_mm * accel;
    if (axis > limits_.max_accel_mm_s2[i])
      accel = limits_.max_accel_mm_s2[i] * b.length_mm / std::abs(delta[i]);
  }
  b.accel_mm_s2 = accel;

  // Classic jerk: the safe speed from (or to) standstill.
  double safe = speed;
  bool limited = false;
  for (int i = 0; i < 4; ++i) {
    const double jerk = std::abs(current_speed[i]), maxj = limits_.jerk_mm_s[i];
    if (jerk > maxj) {
      if (limited) {
        const double mjerk = speed * maxj;
        if (jerk * safe > mjerk) safe = mjerk / jerk;
      } else {
        safe *= maxj / jerk;
        limited = true;
      }
    }
  }

  double vmax_junction = safe;
  if (have_previous_ && previous_nominal_ > 1e-9) {
    double smaller_factor = 1;
    if (speed < previous_nominal_) {
      vmax_junction = speed;
      smaller_factor = speed / previous_nominal_;
    } else {
      vmax_junction = previous_nominal_;
    }
    double v_factor = 1;
    bool jlimited = false;
    for (int i = 0; i < 4; ++i) {
      double v_exit = previous_speed_[i] * smaller_factor, v_entry = current_speed[i];
      if (jlimited) {
        v_exit *= v_factor;
        v_entry *= v_factor;
      }
      const double jerk = v_exit > v_entry
                              ? ((v_entry > 0 || v_exit < 0) ? v_exit - v_entry : std::max(v_exit, -v_entry))
                              : ((v_entry < 0 || v_exit > 0) ? v_entry - v_exit : std::max(-v_exit, v_entry));
      if (jerk > limits_.jerk_mm_s[i]) {
        v_factor *= limits_.jerk_mm_s[i] / jerk;
        jlimited = true;
      }
    }
    if (jlimited) vmax_junction *= v_factor;
    const double threshold = vmax_junction * 0.99;
    if (previous_safe_ > threshold && safe > threshold) vmax_junction = safe;
  }
  b.max_entry_mm_s = vmax_junction;
  b.entry_mm_s = std::min(vmax_junction, allowable_speed(accel, kMinimumPlannerSpeed, b.length_mm));

  previous_speed_ = current_speed;
  previous_nominal_ = speed;
  previous_safe_ = safe;
  have_previous_ = true;
  blocks_.push_back(b);
  return true;
}

void Planner::replan() {
  const std::size_t n = blocks_.size();
  if (n == 0) return;
  const std::size_t first = head_entry_fixed_ ? 1 : 0;
  // Reverse pass: every block must be able to slow down to the next one's entry (the last one
  // to the minimum planner speed).
  double next_entry = kMinimumPlannerSpeed;
  for (std::size_t k = n; k-- > first;) {
    Block& b = blocks_[k];
    b.entry_mm_s = std::min(b.max_entry_mm_s, allowable_speed(b.accel_mm_s2, next_entry, b.length_mm));
    next_entry = b.entry_mm_s;
  }
  // Forward pass: no block may be entered faster than the previous one can accelerate to.
  for (std::size_t k = 1; k < n; ++k) {
    const Block& prev = blocks_[k - 1];
    Block& b = blocks_[k];
    if (prev.entry_mm_s < b.entry_mm_s)
      b.entry_mm_s =
          std::min(b.entry_mm_s, allowable_speed(prev.accel_mm_s2, prev.entry_mm_s, prev.length_mm));
  }
}

Block Planner::pop() {
  MOLDCELL_ASSERT(!blocks_.empty());
  replan();
  Block head = blocks_.front();
  blocks_.pop_front();
  head.exit_mm_s = blocks_.empty() ? kMinimumPlannerSpeed : blocks_.front().entry_mm_s;
  head.duration_s =
      trapezoid_time_s(head.length_mm, head.entry_mm_s, head.nominal_mm_s, head.exit_mm_s, head.accel_mm_s2);
  if (blocks_.empty()) {
    stopped();
  } else {
    head_entry_fixed_ = true;
  }
  return head;
}

void Planner::clear() {
  blocks_.clear();
  stopped();
}

void Planner::stopped() {
  head_entry_fixed_ = false;
  have_previous_ = false;
}

}  // namespace moldcell::sim
