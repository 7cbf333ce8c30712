#pragma once
// The simulator's motion model: Marlin 2's planner with classic jerk, in millimetres and seconds,
// so that a print-time estimator can be checked against the same numbers.
//
// Per block (one G0/G1 segment), as Marlin's Planner::_buffer_steps does it:
//  * length: the XYZ distance, or |ΔE| for an E-only move;
//  * nominal speed: the requested feed rate, scaled down until every axis speed |Δaxis|/length·v
//    is within max_speed_<axis>_mm_s;
//  * acceleration: travel_accel for moves without E, print_accel for XYZ+E, retract acceleration
//    (= max_accel_e_mm_s2) for E-only moves, then scaled down until every axis component
//    |Δaxis|/length·a is within max_accel_<axis>_mm_s2;
//  * classic jerk junction: safe speed = the nominal speed limited so that no axis (X, Y: jerk_xy,
//    Z: jerk_z, E: jerk_e) jumps by more than its jerk from rest; the junction with the previous
//    block starts at the smaller of the two nominal speeds and is scaled down until every axis's
//    speed change (coasting: |v_exit - v_entry|, reversal: max(|v_exit|, |v_entry|)) is within its
//    jerk; if both safe speeds exceed 99 % of that junction speed, the block's safe speed is used
//    instead (Marlin's coasting shortcut). After a full stop (the planner drained: G4, G28, M400,
//    M109, ...) the block starts at its safe speed.
//  * look-ahead: Marlin's reverse pass (entry ≤ sqrt(next_entry² + 2·a·length)) and forward pass
//    (entry ≤ sqrt(prev_entry² + 2·a_prev·length_prev)) over the blocks known, the last one ending
//    at kMinimumPlannerSpeed;
//  * each block is a trapezoid: accelerate at a from entry to nominal (or to the peak speed where
//    the acceleration and deceleration ramps meet), cruise, decelerate to exit.
// Not modelled: step quantisation, MIN_STEPS_PER_SEGMENT merging, SLOWDOWN and minimum segment
// time, junction deviation, S-curve acceleration, linear advance.

#include <array>
#include <cstddef>
#include <deque>

#include <moldcell/core/profiles.hpp>

namespace moldcell::sim {

/// Marlin's MINIMUM_PLANNER_SPEED: the exit speed of the last block in the planner, mm/s.
inline constexpr double kMinimumPlannerSpeed = 0.05;

/// Axis order of every 4-vector here: X, Y, Z, E.
using Axes = std::array<double, 4>;

/// The firmware motion settings (M201/M203/M204/M205 change them at run time).
struct MotionLimits {
  Axes max_speed_mm_s{200, 200, 12, 120};
  Axes max_accel_mm_s2{1000, 1000, 200, 5000};
  Axes jerk_mm_s{10, 10, 0.4, 5};
  double print_accel_mm_s2 = 1000;
  double travel_accel_mm_s2 = 1000;
  double retract_accel_mm_s2 = 5000;
  static MotionLimits from_profile(const core::PrinterProfile& p);
};

/// Duration of a trapezoidal move, s: from `entry` up to `nominal` (or the peak where the ramps
/// meet) at `accel`, cruise, down to `exit`. Speeds in mm/s, length mm, accel mm/s².
double trapezoid_time_s(double length_mm, double entry_mm_s, double nominal_mm_s, double exit_mm_s,
                        double accel_mm_s2);

/// One planned segment.
struct Block {
  Axes delta_mm{};            ///< X, Y, Z, E displacement (E after flow), mm
  double length_mm = 0;       ///< XYZ length, or |ΔE| for E-only moves
  double nominal_mm_s = 0;    ///< cruise speed after the axis limits
  double accel_mm_s2 = 0;     ///< after the axis limits
  double max_entry_mm_s = 0;  ///< the classic-jerk junction limit
  double entry_mm_s = 0;      ///< planned entry speed
  double exit_mm_s = 0;       ///< planned exit speed (valid once popped)
  double duration_s = 0;      ///< trapezoid duration (valid once popped)
};

/// Marlin's block buffer without the stepper: push segments, pop the head when the machine needs
/// the next one; the head is then planned with the blocks known at that moment.
class Planner {
 public:
  explicit Planner(const MotionLimits& limits) : limits_(limits) {}
  void set_limits(const MotionLimits& limits) { limits_ = limits; }
  const MotionLimits& limits() const { return limits_; }

  /// Appends a segment of `delta` at the requested feed rate. Returns false (and adds nothing)
  /// for a zero-length segment.
  bool push(const Axes& delta_mm, double feed_mm_s);
  /// Plans with the blocks known now and removes the head, whose speeds and duration are final.
  /// Precondition: !empty().
  Block pop();
  /// Drops every block (M410 quickstop, kill); the next block starts from standstill.
  void clear();

  std::size_t size() const { return blocks_.size(); }
  bool empty() const { return blocks_.empty(); }

 private:
  void replan();
  void stopped();

  MotionLimits limits_;
  std::deque<Block> blocks_;
  /// The head's entry speed is fixed once the block before it was popped.
  bool head_entry_fixed_ = false;
  bool have_previous_ = false;  ///< a block was pushed since the last stop
  Axes previous_speed_{};       ///< per-axis speed of the previous block at its nominal speed
  double previous_nominal_ = 0;
  double previous_safe_ = 0;
};

}  // namespace moldcell::sim
