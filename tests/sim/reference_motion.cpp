#include "reference_motion.hpp"

#include <algorithm>
#include <cmath>
#include <cstdlib>

namespace moldcell::sim::test {

namespace {

struct Move {
  double d[4];     // x y z e
  double len;      // path length
  double v;        // cruise speed
  double a;        // acceleration
  double v_start;  // the most it may be entered at (junction limit)
};

bool word(const std::string& cmd, char letter, double& value) {
  for (std::size_t i = 1; i < cmd.size(); ++i) {
    if (cmd[i] == letter && cmd[i - 1] == ' ') {
      value = std::strtod(cmd.c_str() + i + 1, nullptr);
      return true;
    }
  }
  return false;
}

double ramp_time(double v0, double v1, double a) {
  return std::abs(v1 - v0) / a;
}

/// Time of one move entered at u, left at w.
double move_time(const Move& m, double u, double w) {
  const double up = (m.v * m.v - u * u) / (2 * m.a), down = (m.v * m.v - w * w) / (2 * m.a);
  if (up + down <= m.len) return ramp_time(u, m.v, m.a) + ramp_time(m.v, w, m.a) + (m.len - up - down) / m.v;
  const double peak = std::sqrt((2 * m.a * m.len + u * u + w * w) / 2);
  return ramp_time(u, peak, m.a) + ramp_time(peak, w, m.a);
}

/// Plans a run of moves that starts and ends at rest, and returns its duration.
double run_time(const std::vector<Move>& run) {
  const std::size_t n = run.size();
  if (n == 0) return 0;
  const double v_end = 0.05;  // Marlin's minimum planner speed
  // Speed at each boundary k (before move k; boundary n is the end).
  std::vector<double> s(n + 1);
  for (std::size_t k = 0; k < n; ++k) s[k] = run[k].v_start;
  s[n] = v_end;
  // A boundary can be no faster than what braking over the following moves allows...
  for (std::size_t k = n; k-- > 0;)
    s[k] = std::min(s[k], std::sqrt(s[k + 1] * s[k + 1] + 2 * run[k].a * run[k].len));
  // ...nor than what accelerating over the preceding move allows.
  for (std::size_t k = 1; k < n; ++k)
    s[k] = std::min(s[k], std::sqrt(s[k - 1] * s[k - 1] + 2 * run[k - 1].a * run[k - 1].len));
  double total = 0;
  for (std::size_t k = 0; k < n; ++k) total += move_time(run[k], s[k], s[k + 1]);
  return total;
}

}  // namespace

double reference_motion_time_s(const std::vector<std::string>& commands, const core::PrinterProfile& pr) {
  const double vmax[4] = {pr.max_speed_x_mm_s, pr.max_speed_y_mm_s, pr.max_speed_z_mm_s, pr.max_speed_e_mm_s};
  const double amax[4] = {pr.max_accel_x_mm_s2, pr.max_accel_y_mm_s2, pr.max_accel_z_mm_s2,
                          pr.max_accel_e_mm_s2};
  const double jerk[4] = {pr.jerk_xy_mm_s, pr.jerk_xy_mm_s, pr.jerk_z_mm_s, pr.jerk_e_mm_s};
  double print_a = pr.print_accel_mm_s2, travel_a = pr.travel_accel_mm_s2;
  const double retract_a = pr.max_accel_e_mm_s2;
  double pos[4] = {0, 0, 0, 0};
  bool rel = false, rel_e = false;
  double feed = 25;
  std::vector<Move> run;
  double total = 0;
  // Per-axis velocity of the previous move at its cruise speed, and its cruise and safe speeds.
  double prev_vel[4] = {0, 0, 0, 0};
  double prev_v = 0, prev_safe = 0;
  auto rest = [&] {
    total += run_time(run);
    run.clear();
  };
  for (const std::string& c : commands) {
    if (c.rfind("G0", 0) == 0 || c.rfind("G1", 0) == 0) {
      if (c.size() > 2 && c[2] != ' ') continue;  // G10, G11, ...
      double v;
      if (word(c, 'F', v) && v > 0) feed = v / 60;
      double d[4] = {0, 0, 0, 0};
      for (int i = 0; i < 4; ++i) {
        if (!word(c, "XYZE"[i], v)) continue;
        const bool r = i == 3 ? rel_e : rel;
        d[i] = r ? v : v - pos[i];
        pos[i] += d[i];
      }
      const double xyz = std::sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
      const double len = xyz > 1e-9 ? xyz : std::abs(d[3]);
      if (len <= 1e-9) continue;
      Move m{{d[0], d[1], d[2], d[3]}, len, feed, 0, 0};
      // Cruise: the fastest speed no axis exceeds its limit at.
      for (int i = 0; i < 4; ++i)
        if (d[i] != 0) m.v = std::min(m.v, vmax[i] * len / std::abs(d[i]));
      m.a = d[3] == 0 ? travel_a : (xyz > 1e-9 ? print_a : retract_a);
      for (int i = 0; i < 4; ++i)
        if (d[i] != 0) m.a = std::min(m.a, amax[i] * len / std::abs(d[i]));
      double vel[4];
      for (int i = 0; i < 4; ++i) vel[i] = d[i] / len * m.v;
      // From rest: scale the cruise speed by the tightest axis jerk (Marlin keeps the first
      // limiting axis's factor and then bounds it by each further axis).
      double safe = m.v;
      bool first = true;
      for (int i = 0; i < 4; ++i) {
        const double s = std::abs(vel[i]);
        if (s <= jerk[i]) continue;
        if (first) {
          safe = m.v * jerk[i] / s;
          first = false;
        } else {
          safe = std::min(safe, m.v * jerk[i] / s);
        }
      }
      double junction = safe;
      if (!run.empty()) {
        // Junction: start at the smaller cruise speed with both moves scaled to it, then scale
        // down by the worst axis speed change over its jerk.
        const double j0 = std::min(m.v, prev_v);
        double f = 1;
        for (int i = 0; i < 4; ++i) {
          const double out = prev_vel[i] * (j0 / prev_v) * f, in = vel[i] * (j0 / m.v) * f;
          const double change = (out * in >= 0) ? std::abs(out - in) : std::max(std::abs(out), std::abs(in));
          if (change > jerk[i]) f *= jerk[i] / change;
        }
        junction = j0 * f;
        if (prev_safe > 0.99 * junction && safe > 0.99 * junction) junction = safe;
      }
      m.v_start = std::min(junction, m.v);
      for (int i = 0; i < 4; ++i) prev_vel[i] = vel[i];
      prev_v = m.v;
      prev_safe = safe;
      run.push_back(m);
    } else if (c.rfind("G90", 0) == 0) {
      rel = rel_e = false;
    } else if (c.rfind("G91", 0) == 0) {
      rel = rel_e = true;
    } else if (c.rfind("M82", 0) == 0) {
      rel_e = false;
    } else if (c.rfind("M83", 0) == 0) {
      rel_e = true;
    } else if (c.rfind("G92", 0) == 0) {
      double v;
      for (int i = 0; i < 4; ++i)
        if (word(c, "XYZE"[i], v)) pos[i] = v;
    } else if (c.rfind("M204", 0) == 0) {
      double v;
      if (word(c, 'S', v)) print_a = travel_a = v;
      if (word(c, 'P', v)) print_a = v;
      if (word(c, 'T', v)) travel_a = v;
    } else if (c.rfind("G28", 0) == 0) {
      rest();
      const bool any = c.find('X') != std::string::npos || c.find('Y') != std::string::npos ||
                       c.find('Z') != std::string::npos;
      for (int i = 0; i < 3; ++i)
        if (!any || c.find("XYZ"[i]) != std::string::npos) pos[i] = 0;
    } else if (c.rfind("G4", 0) == 0 || c.rfind("M400", 0) == 0 || c.rfind("M109", 0) == 0 ||
               c.rfind("M190", 0) == 0 || c.rfind("M84", 0) == 0) {
      rest();
    }
  }
  rest();
  return total;
}

}  // namespace moldcell::sim::test
