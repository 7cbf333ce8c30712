#include <moldcell/fabrication/gcode_estimate.hpp>

#include <algorithm>
#include <array>
#include <charconv>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <deque>
#include <limits>
#include <numbers>
#include <string>
#include <unordered_set>
#include <utility>

// The planner below is PrusaSlicer's GCodeProcessor time machine (itself a port of the Prusa
// firmware's / Marlin's classic-jerk planner): per-block nominal speed and acceleration limited per
// axis, the jerk-limited junction speed, a reverse pass (each block can still brake to the next
// one's entry) and a forward pass (each entry is reachable from the previous one), then
// accelerate-cruise-decelerate times. The program is planned in windows of kPlanWindow blocks, the
// last kKeepBlocks of which stay for the next window, as GCodeProcessor does; a window is also
// closed at every command after which the printer's queue runs empty (G4, G28, M400, M109, M190).
//
// Where this departs from GCodeProcessor, it follows the firmware: the previous block's nominal
// speed at a junction is its limited cruise speed (GCodeProcessor takes the requested feed rate);
// moves with E < 0 and XY motion use the print acceleration (GCodeProcessor: travel); M204 S sets
// print and travel acceleration (Marlin 2; GCodeProcessor also reads T as retract then); F and the
// limits scale with G20; M220 applies to every later move; G28 costs EstimateParams::homing_s
// instead of a move to 0; M109/M190/M400 empty the queue. On PrusaSlicer 2.5's own G-code for
// a Prusa MK3S these choices leave the total within 1 % of its "normal mode" estimate.
//
// Deliberately ignored (each changes a print's total by far less than 1 %):
// - Marlin's minimum segment time (MIN_SEGMENT_TIME_US / M205 B), which slows very short moves
//   only when the planner queue is nearly empty, and MINIMUM_PLANNER_SPEED (0.05 mm/s), the exit
//   speed Marlin plans for the newest block: like GCodeProcessor, a window ends at the block's
//   safe (jerk) speed and the next one starts from its safe speed.
// - Junction deviation (M205 J), S-curve acceleration and linear advance.
// - The firmware's own, shorter look-ahead (BLOCK_BUFFER_SIZE, 16 moves on a MK3S). Here a timed
//   block sees at least kKeepBlocks blocks ahead, which only matters for runs of thousands of
//   sub-0.1 mm segments (the printer is slower there still).
// - G2/G3 outside the XY plane (G17 is assumed) and firmware retraction (G10/G11).

namespace moldcell::fabrication {
namespace {

constexpr int X = 0, Y = 1, Z = 2, E = 3;
constexpr double kInchMm = 25.4;
/// Marlin's MM_PER_ARC_SEGMENT: an arc is run as chords of about this length.
constexpr double kArcSegmentMm = 1.0;
/// Marlin's feed rate before the first F word: 1500 mm/min.
constexpr double kDefaultFeedMmS = 25.0;
/// GCodeProcessor's planner: plan when this many blocks are queued, keep the newest kKeepBlocks.
constexpr std::size_t kPlanWindow = 256;
constexpr std::size_t kKeepBlocks = 64;
/// A speed jump this much over an axis' jerk (mm/s) is rounding, not a jerk: with a zero E jerk the
/// E speeds of two chords of one arc differ in their last bits.
constexpr double kJerkTolerance = 1e-9;
/// Below this previous nominal speed (mm/s) a junction is treated as a start from rest.
constexpr double kPreviousFeedThreshold = 1e-4;

using Axes = std::array<double, 4>;

/// Firmware limits in force (profile values, then M201/M203/M204/M205).
struct Limits {
  Axes max_feed_mm_s{};
  Axes max_accel_mm_s2{};
  Axes jerk_mm_s{};
  double print_accel_mm_s2 = 0;
  double travel_accel_mm_s2 = 0;
  double retract_accel_mm_s2 = 0;
  double min_extrude_feed_mm_s = 0;
  double min_travel_feed_mm_s = 0;
};

struct Block {
  double distance = 0;          ///< mm (XYZ length, or |E| for an extruder-only move)
  double acceleration = 0;      ///< mm/s², after per-axis limiting
  double cruise = 0;            ///< nominal speed, mm/s, after per-axis limiting
  double entry = 0;             ///< planned entry speed, mm/s
  double max_entry = 0;         ///< jerk-limited junction speed, mm/s
  double safe = 0;              ///< speed that may be started or stopped from without braking, mm/s
  bool nominal_length = false;  ///< the block can brake from cruise to its safe speed by itself
};

double sqr(double v) {
  return v * v;
}

/// sqrt(v0² + 2·a·d), never NaN.
double speed_after(double v0, double a, double d) {
  return std::sqrt(std::max(0.0, sqr(v0) + 2 * a * d));
}

/// Time of a block entered at b.entry and left at `exit`: the trapezoid, or a triangle when the
/// block is too short to reach its cruise speed. Phase times are speed differences over the
/// acceleration wherever the end speed is known exactly (a square root of a near-zero difference
/// would cost half the digits).
double block_time(const Block& b, double exit) {
  const double a = b.acceleration, d = b.distance, v0 = b.entry, vc = b.cruise;
  if (!(a > 0)) return d / vc;
  const double accel_d = std::max(0.0, (sqr(vc) - sqr(v0)) / (2 * a));
  const double decel_d = std::max(0.0, (sqr(vc) - sqr(exit)) / (2 * a));
  const double cruise_d = d - accel_d - decel_d;
  if (cruise_d >= 0) return std::max(0.0, vc - v0) / a + cruise_d / vc + std::max(0.0, vc - exit) / a;
  // No cruise: accelerate until the point from which braking ends exactly at `exit`.
  const double meet_d = (2 * a * d - sqr(v0) + sqr(exit)) / (4 * a);
  if (meet_d <= 0) return (v0 - speed_after(v0, -a, d)) / a;  // braking all along, cannot reach exit
  if (meet_d >= d) return (speed_after(v0, a, d) - v0) / a;   // accelerating all along
  const double top = speed_after(v0, a, meet_d);
  return (top - v0) / a + std::max(0.0, top - exit) / a;
}

/// Blocks waiting for look-ahead, their times once planned, and (with per_line) the time at which
/// each line's last block ends.
class Planner {
 public:
  explicit Planner(std::vector<double>* line_end_s) : line_end_s_(line_end_s) {}

  /// One straight move by `delta` (mm) at `feed_mm_s` requested; flow scales the E-axis speed.
  void add_move(const Axes& delta, double feed_mm_s, double flow, const Limits& lim) {
    const double xyz2 = sqr(delta[X]) + sqr(delta[Y]) + sqr(delta[Z]);
    const bool extruder_only = xyz2 == 0;
    const double distance = extruder_only ? std::abs(delta[E]) : std::sqrt(xyz2);
    if (!(distance > 0)) return;
    const double inv_distance = 1 / distance;

    const double feed =
        std::max(feed_mm_s, delta[E] == 0 ? lim.min_travel_feed_mm_s : lim.min_extrude_feed_mm_s);
    Axes v{};
    double factor = 1;
    for (int a = 0; a < 4; ++a) {
      v[a] = feed * delta[a] * inv_distance;
      if (a == E) v[a] *= flow;
      const double abs_v = std::abs(v[a]);
      if (abs_v > 0 && lim.max_feed_mm_s[a] > 0) factor = std::min(factor, lim.max_feed_mm_s[a] / abs_v);
    }
    Block b;
    b.distance = distance;
    b.cruise = factor * feed;
    for (double& va : v) va *= factor;

    // Marlin: moves with E steps use the print acceleration, without them the travel one,
    // extruder-only moves the retract one; then no axis may exceed its own limit.
    double accel = extruder_only ? lim.retract_accel_mm_s2
                                 : (delta[E] != 0 ? lim.print_accel_mm_s2 : lim.travel_accel_mm_s2);
    for (int a = 0; a < 4; ++a) {
      const double share = std::abs(delta[a]) * inv_distance;
      if (lim.max_accel_mm_s2[a] > 0 && accel * share > lim.max_accel_mm_s2[a])
        accel = lim.max_accel_mm_s2[a] / share;
    }
    b.acceleration = accel;

    // Safe speed, the speed this block may start or stop at without ramping: GCodeProcessor takes
    // the smallest jerk among the axes that would exceed theirs (Marlin scales the speed vector
    // until none does, a little faster on diagonals: 0.4 % less time on the MK3S test prints).
    double safe = b.cruise;
    for (int a = 0; a < 4; ++a)
      if (std::abs(v[a]) > lim.jerk_mm_s[a]) safe = std::min(safe, lim.jerk_mm_s[a]);
    b.safe = safe;

    // Classic-jerk junction with the previous block.
    double vmax_junction = safe;
    if (!blocks_.empty() && prev_nominal_ > kPreviousFeedThreshold) {
      const bool prev_larger = prev_nominal_ > b.cruise;
      const double smaller_factor = prev_larger ? b.cruise / prev_nominal_ : prev_nominal_ / b.cruise;
      vmax_junction = prev_larger ? b.cruise : prev_nominal_;
      double v_factor = 1;
      bool limited = false;
      for (int a = 0; a < 4; ++a) {
        double v_exit = prev_v_[a];
        double v_entry = v[a];
        if (prev_larger) v_exit *= smaller_factor;
        if (limited) {
          v_exit *= v_factor;
          v_entry *= v_factor;
        }
        // Coasting on in the same direction costs the difference; a reversal (or a start/stop of
        // the axis) costs the larger of the two magnitudes.
        const double jerk =
            v_exit > v_entry ? ((v_entry > 0 || v_exit < 0) ? v_exit - v_entry : std::max(v_exit, -v_entry))
                             : ((v_entry < 0 || v_exit > 0) ? v_entry - v_exit : std::max(-v_exit, v_entry));
        if (jerk > lim.jerk_mm_s[a] + kJerkTolerance) {
          v_factor *= lim.jerk_mm_s[a] / jerk;
          limited = true;
        }
      }
      if (limited) vmax_junction *= v_factor;
      // Not coasting: the machine stops and starts anyway, so start this block at its safe speed.
      const double threshold = vmax_junction * 0.99;
      if (prev_safe_ > threshold && safe > threshold) vmax_junction = safe;
    }
    const double v_allowable = speed_after(safe, accel, distance);
    b.entry = std::min(vmax_junction, v_allowable);
    b.max_entry = vmax_junction;
    b.nominal_length = b.cruise <= v_allowable;

    prev_nominal_ = b.cruise;
    prev_v_ = v;
    prev_safe_ = safe;
    blocks_.push_back(b);
    ++queued_;
    if (blocks_.size() > kPlanWindow) plan(kKeepBlocks);
  }

  /// Plans and times every queued block; the next move starts from its safe speed.
  void flush() {
    plan(0);
    blocks_.clear();
  }

  /// Adds a fixed time (dwell, homing); call after flush().
  void add_time(double s) { time_s_ += s; }

  /// Line `line` (0-based) has been read: its end time is known once its blocks are timed.
  void end_line(std::size_t line) {
    if (line_end_s_ == nullptr) return;
    line_end_s_->push_back(time_s_);
    if (queued_ > finalized_) pending_.emplace_back(line, queued_);
  }

  double time_s() const { return time_s_; }

 private:
  /// Reverse and forward passes over the queue, then times all but the newest `keep` blocks.
  void plan(std::size_t keep) {
    const std::size_t n = blocks_.size();
    if (n == 0) return;
    for (std::size_t i = n - 1; i > 0; --i) {
      Block& cur = blocks_[i - 1];
      const Block& next = blocks_[i];
      cur.entry = cur.nominal_length
                      ? cur.max_entry
                      : std::min(cur.max_entry, speed_after(next.entry, cur.acceleration, cur.distance));
    }
    for (std::size_t i = 0; i + 1 < n; ++i) {
      const Block& prev = blocks_[i];
      Block& cur = blocks_[i + 1];
      if (!prev.nominal_length && prev.entry < cur.entry)
        cur.entry = std::min(cur.entry, speed_after(prev.entry, prev.acceleration, prev.distance));
    }
    const std::size_t done = n > keep ? n - keep : 0;
    for (std::size_t i = 0; i < done; ++i) {
      const double exit = i + 1 < n ? blocks_[i + 1].entry : blocks_[i].safe;
      time_s_ += block_time(blocks_[i], exit);
      ++finalized_;
      while (!pending_.empty() && pending_.front().second <= finalized_) {
        (*line_end_s_)[pending_.front().first] = time_s_;
        pending_.pop_front();
      }
    }
    blocks_.erase(blocks_.begin(), blocks_.begin() + static_cast<std::ptrdiff_t>(done));
    // The first kept block follows blocks already timed: its entry may no longer rise.
    if (!blocks_.empty()) blocks_.front().max_entry = blocks_.front().entry;
  }

  std::vector<Block> blocks_;
  double prev_nominal_ = 0;
  Axes prev_v_{};
  double prev_safe_ = 0;
  double time_s_ = 0;
  std::uint64_t queued_ = 0;
  std::uint64_t finalized_ = 0;
  std::vector<double>* line_end_s_;
  /// (line, number of blocks that must be timed before the line has finished).
  std::deque<std::pair<std::size_t, std::uint64_t>> pending_;
};

bool is_digit(char c) {
  return static_cast<unsigned char>(c - '0') < 10;
}
bool is_letter(char c) {
  return static_cast<unsigned char>((c | 0x20) - 'a') < 26;
}
bool is_blank(char c) {
  return c == ' ' || c == '\t' || c == '\r';
}

constexpr std::array<double, 16> kPow10 = {1e0, 1e1, 1e2,  1e3,  1e4,  1e5,  1e6,  1e7,
                                           1e8, 1e9, 1e10, 1e11, 1e12, 1e13, 1e14, 1e15};

/// Reads [+-]digits[.digits] at q (at least one digit). Up to 15 significant digits the result is
/// the correctly rounded mantissa / 10^k; longer numbers go through std::from_chars.
bool read_number(const char*& q, const char* end, double& out) {
  bool negative = false;
  if (q < end && (*q == '+' || *q == '-')) {
    negative = *q == '-';
    ++q;
  }
  const char* digits_start = q;
  std::uint64_t mantissa = 0;
  int significant = 0, fraction = 0;
  bool any = false, long_number = false;
  for (; q < end && is_digit(*q); ++q) {
    any = true;
    if (mantissa == 0 && *q == '0') continue;
    if (significant < 15) {
      mantissa = mantissa * 10 + static_cast<unsigned>(*q - '0');
      ++significant;
    } else {
      long_number = true;
    }
  }
  if (q < end && *q == '.') {
    ++q;
    for (; q < end && is_digit(*q); ++q) {
      any = true;
      if (significant < 15 && fraction < 15) {
        mantissa = mantissa * 10 + static_cast<unsigned>(*q - '0');
        if (mantissa != 0) ++significant;
        ++fraction;
      } else {
        long_number = true;
      }
    }
  }
  if (!any) return false;
  // A number runs into the next word (a letter), a blank, a comment or the checksum; anything
  // else ("1.2.3", "1,5", "1-2", an exponent "1e-3", which Marlin would misread) is an error.
  if (q < end) {
    const char c = *q;
    const bool ok = is_blank(c) || c == ';' || c == '(' || c == '*' || (is_letter(c) && c != 'e');
    if (!ok) return false;
  }
  if (long_number) {
    const auto r = std::from_chars(digits_start, q, out, std::chars_format::fixed);
    if (r.ec != std::errc{} || r.ptr != q) return false;
    if (negative) out = -out;
  } else {
    out = static_cast<double>(mantissa) / kPow10[static_cast<std::size_t>(fraction)];
    if (negative) out = -out;
  }
  return true;
}

/// The parameter words of one command: letters seen, and the values of those that carried one.
struct Words {
  std::uint32_t present = 0;
  std::uint32_t valued = 0;
  std::array<double, 26> value{};

  bool has(char letter) const { return (present >> (letter - 'A')) & 1u; }
  bool get(char letter, double& out) const {
    if (!((valued >> (letter - 'A')) & 1u)) return false;
    out = value[static_cast<std::size_t>(letter - 'A')];
    return true;
  }
};

/// Text of the word starting at `word` for an error message.
std::string word_text(const char* word, const char* end) {
  const char* q = word;
  while (q < end && !is_blank(*q) && *q != ';' && q - word < 40) ++q;
  return std::string(word, q);
}

class Estimator {
 public:
  Estimator(const core::PrinterProfile& printer, const EstimateParams& params, GcodeEstimate& out)
      : params_(params), out_(out), planner_(params.per_line ? &out.line_end_s : nullptr) {
    lim_.max_feed_mm_s = {printer.max_speed_x_mm_s, printer.max_speed_y_mm_s, printer.max_speed_z_mm_s,
                          printer.max_speed_e_mm_s};
    lim_.max_accel_mm_s2 = {printer.max_accel_x_mm_s2, printer.max_accel_y_mm_s2, printer.max_accel_z_mm_s2,
                            printer.max_accel_e_mm_s2};
    lim_.jerk_mm_s = {printer.jerk_xy_mm_s, printer.jerk_xy_mm_s, printer.jerk_z_mm_s, printer.jerk_e_mm_s};
    lim_.print_accel_mm_s2 = printer.print_accel_mm_s2;
    lim_.travel_accel_mm_s2 = printer.travel_accel_mm_s2;
    // The profile has no retract acceleration: start from the print one (a Prusa MK3S uses the
    // same 1250 mm/s² for both); M204 R sets it.
    lim_.retract_accel_mm_s2 = printer.print_accel_mm_s2;
  }

  /// Processes one line (without its '\n'); false with error_ set on a malformed number.
  bool line(const char* p, const char* end, std::size_t index) {
    const bool ok = process(p, end);
    planner_.end_line(index);
    return ok;
  }

  void finish(std::size_t lines) {
    planner_.flush();
    out_.time_s = planner_.time_s();
    out_.filament_mm = filament_mm_;
    out_.layer_count = layer_tags_ > 0 ? layer_tags_ : static_cast<int>(extrusion_z_.size());
    out_.lines = lines;
  }

  const std::string& error() const { return error_; }

 private:
  bool process(const char* p, const char* end) {
    while (p < end && is_blank(*p)) ++p;
    if (p == end) return true;
    if (*p == ';') {
      const char* e = end;
      while (e > p && is_blank(e[-1])) --e;
      constexpr std::string_view kLayerChange = ";LAYER_CHANGE";
      if (std::string_view(p, static_cast<std::size_t>(e - p)) == kLayerChange) ++layer_tags_;
      return true;
    }
    // Line number: N123 (the checksum after '*' stops the word scan).
    if ((*p | 0x20) == 'n' && p + 1 < end && is_digit(p[1])) {
      ++p;
      while (p < end && is_digit(*p)) ++p;
      while (p < end && is_blank(*p)) ++p;
      if (p == end) return true;
    }
    const char kind = static_cast<char>(*p & ~0x20);
    if (kind != 'G' && kind != 'M') return true;
    ++p;
    if (p == end || !is_digit(*p)) return true;
    int code = 0;
    while (p < end && is_digit(*p)) {
      code = code * 10 + (*p - '0');
      if (code > 100000) return true;
      ++p;
    }
    if (p < end && *p == '.') return true;  // subcodes (G29.1, M862.3) are not ours
    if (p < end && !(is_blank(*p) || is_letter(*p) || *p == ';' || *p == '(' || *p == '*')) return true;

    if (kind == 'G') {
      switch (code) {
        case 0:
        case 1:
          return words(p, end) && linear_move();
        case 2:
        case 3:
          return words(p, end) && arc_move(code == 2);
        case 4:
          return words(p, end) && dwell();
        case 20:
          unit_mm_ = kInchMm;
          return true;
        case 21:
          unit_mm_ = 1;
          return true;
        case 28:
          return words(p, end) && home();
        case 90:
          relative_xyz_ = false;
          return true;
        case 91:
          relative_xyz_ = true;
          return true;
        case 92:
          return words(p, end) && set_position();
        default:
          return true;
      }
    }
    switch (code) {
      case 82:
        relative_e_ = false;
        return true;
      case 83:
        relative_e_ = true;
        return true;
      case 109:
      case 190:
      case 400:
        // The command queue stops here (heating wait, M400): the planner runs empty.
        planner_.flush();
        return true;
      case 201:
      case 203:
      case 204:
      case 205:
      case 220:
      case 221:
        return words(p, end) && settings(code);
      default:
        return true;
    }
  }

  /// Reads the parameter words after the command into w_.
  bool words(const char* p, const char* end) {
    w_.present = 0;
    w_.valued = 0;
    while (p < end) {
      const char c = *p;
      if (is_blank(c)) {
        ++p;
        continue;
      }
      if (c == ';' || c == '*') break;
      if (c == '(') {
        while (p < end && *p != ')') ++p;
        if (p < end) ++p;
        continue;
      }
      if (is_digit(c) || c == '.' || c == '-' || c == '+') {
        error_ = "cannot read '" + word_text(p, end) + "' (a number without its letter)";
        return false;
      }
      if (!is_letter(c)) {
        ++p;  // any other stray character (a quote, a colon) carries no value: skipped
        continue;
      }
      const char* word = p;
      const int letter = (c & ~0x20) - 'A';
      ++p;
      w_.present |= 1u << letter;
      if (p < end && (is_digit(*p) || *p == '.' || *p == '-' || *p == '+')) {
        double v = 0;
        if (!read_number(p, end, v)) {
          error_ = "cannot read '" + word_text(word, end) + "'";
          return false;
        }
        w_.valued |= 1u << letter;
        w_.value[static_cast<std::size_t>(letter)] = v;
      }
    }
    return true;
  }

  bool relative(int axis) const { return relative_xyz_ || (axis == E && relative_e_); }

  /// The target of a G0–G3 from the X Y Z E words; F updates the feed rate.
  Axes target() {
    static constexpr std::array<char, 4> kLetters = {'X', 'Y', 'Z', 'E'};
    Axes t = pos_;
    for (int a = 0; a < 4; ++a) {
      double v = 0;
      if (w_.get(kLetters[static_cast<std::size_t>(a)], v))
        t[a] = relative(a) ? pos_[a] + v * unit_mm_ : v * unit_mm_;
    }
    double f = 0;
    if (w_.get('F', f) && f > 0) feed_mm_s_ = f * unit_mm_ / 60;  // Marlin ignores F <= 0
    return t;
  }

  /// One straight segment from pos_ to t.
  void segment(const Axes& t) {
    Axes d;
    for (int a = 0; a < 4; ++a) d[a] = t[a] - pos_[a];
    pos_ = t;
    filament_mm_ += d[E];
    if (d[E] > 0 && (d[X] != 0 || d[Y] != 0)) note_extrusion_z();
    planner_.add_move(d, feed_mm_s_ * feed_factor_, flow_factor_, lim_);
  }

  void note_extrusion_z() {
    if (pos_[Z] == last_z_mm_) return;
    last_z_mm_ = pos_[Z];
    extrusion_z_.insert(static_cast<long long>(std::llround(pos_[Z] * 1000)));
  }

  bool linear_move() {
    segment(target());
    return true;
  }

  /// G2 (clockwise) / G3 in the XY plane, as chords of about kArcSegmentMm (Marlin's plan_arc).
  bool arc_move(bool clockwise) {
    const Axes end = target();
    double cx = 0, cy = 0;  // centre relative to the start
    double i = 0, j = 0, r = 0;
    const bool has_i = w_.get('I', i), has_j = w_.get('J', j);
    if (w_.get('R', r)) {
      r *= unit_mm_;
      const double dx = end[X] - pos_[X], dy = end[Y] - pos_[Y];
      const double d = std::hypot(dx, dy);
      if (r == 0 || d == 0) return true;  // Marlin refuses such an arc; nothing moves
      // Centre on the perpendicular bisector; R < 0 asks for the arc longer than a half circle.
      const double h = std::sqrt(std::max(0.0, sqr(r) - sqr(d / 2)));
      const double sign = (clockwise != (r < 0)) ? -1.0 : 1.0;
      cx = dx / 2 + sign * h * (-dy / d);
      cy = dy / 2 + sign * h * (dx / d);
    } else if (has_i || has_j) {
      cx = i * unit_mm_;
      cy = j * unit_mm_;
    } else {
      return true;
    }
    const double radius = std::hypot(cx, cy);
    if (radius == 0) return true;
    const double centre_x = pos_[X] + cx, centre_y = pos_[Y] + cy;
    const double sx = -cx, sy = -cy;                                  // start relative to centre
    const double ex = end[X] - centre_x, ey = end[Y] - centre_y;      // end relative to centre
    double angle = std::atan2(sx * ey - sy * ex, sx * ex + sy * ey);  // CCW from start to end
    if (angle < 0) angle += 2 * std::numbers::pi;
    if (clockwise) angle -= 2 * std::numbers::pi;
    if (angle == 0 && end[X] == pos_[X] && end[Y] == pos_[Y]) angle = 2 * std::numbers::pi;
    const double length = std::hypot(angle * radius, end[Z] - pos_[Z]);
    if (length < 0.001) return true;
    const auto segments = std::max<long>(1, static_cast<long>(std::floor(length / kArcSegmentMm)));
    const Axes start = pos_;
    const double start_angle = std::atan2(sy, sx);
    for (long k = 1; k < segments; ++k) {
      const double f = static_cast<double>(k) / static_cast<double>(segments);
      const double phi = start_angle + angle * f;
      Axes t;
      t[X] = centre_x + radius * std::cos(phi);
      t[Y] = centre_y + radius * std::sin(phi);
      t[Z] = start[Z] + (end[Z] - start[Z]) * f;
      t[E] = start[E] + (end[E] - start[E]) * f;
      segment(t);
    }
    segment(end);
    return true;
  }

  bool dwell() {
    double v = 0, s = 0;
    if (w_.get('P', v)) s = v / 1000;
    if (w_.get('S', v)) s = v;  // Marlin: S wins over P
    planner_.flush();
    planner_.add_time(std::max(0.0, s));
    return true;
  }

  bool home() {
    planner_.flush();
    planner_.add_time(params_.homing_s);
    const bool any = w_.has('X') || w_.has('Y') || w_.has('Z');
    if (!any || w_.has('X')) pos_[X] = 0;
    if (!any || w_.has('Y')) pos_[Y] = 0;
    if (!any || w_.has('Z')) pos_[Z] = 0;
    return true;
  }

  /// G92: the logical position of the named axes (Marlin: G92 without words changes nothing).
  bool set_position() {
    static constexpr std::array<char, 4> kLetters = {'X', 'Y', 'Z', 'E'};
    for (int a = 0; a < 4; ++a) {
      double v = 0;
      if (w_.get(kLetters[static_cast<std::size_t>(a)], v)) pos_[a] = v * unit_mm_;
    }
    return true;
  }

  /// M201/M203/M204/M205/M220/M221. Limits in mm/s, mm/s² (or inches with G20), as Marlin 2 reads
  /// them; a non-positive limit is ignored rather than stalling the estimate.
  bool settings(int code) {
    static constexpr std::array<char, 4> kLetters = {'X', 'Y', 'Z', 'E'};
    double v = 0;
    switch (code) {
      case 201:
        for (int a = 0; a < 4; ++a)
          if (w_.get(kLetters[static_cast<std::size_t>(a)], v) && v > 0)
            lim_.max_accel_mm_s2[a] = v * unit_mm_;
        break;
      case 203:
        for (int a = 0; a < 4; ++a)
          if (w_.get(kLetters[static_cast<std::size_t>(a)], v) && v > 0) lim_.max_feed_mm_s[a] = v * unit_mm_;
        break;
      case 204:
        if (w_.get('S', v) && v > 0) lim_.print_accel_mm_s2 = lim_.travel_accel_mm_s2 = v * unit_mm_;
        if (w_.get('P', v) && v > 0) lim_.print_accel_mm_s2 = v * unit_mm_;
        if (w_.get('R', v) && v > 0) lim_.retract_accel_mm_s2 = v * unit_mm_;
        if (w_.get('T', v) && v > 0) lim_.travel_accel_mm_s2 = v * unit_mm_;
        break;
      case 205:
        if (w_.get('X', v) && v >= 0) lim_.jerk_mm_s[X] = lim_.jerk_mm_s[Y] = v * unit_mm_;
        if (w_.get('Y', v) && v >= 0) lim_.jerk_mm_s[Y] = v * unit_mm_;
        if (w_.get('Z', v) && v >= 0) lim_.jerk_mm_s[Z] = v * unit_mm_;
        if (w_.get('E', v) && v >= 0) lim_.jerk_mm_s[E] = v * unit_mm_;
        if (w_.get('S', v) && v >= 0) lim_.min_extrude_feed_mm_s = v * unit_mm_;
        if (w_.get('T', v) && v >= 0) lim_.min_travel_feed_mm_s = v * unit_mm_;
        break;
      case 220:
        if (w_.has('B')) saved_feed_factor_ = feed_factor_;
        if (w_.get('S', v)) feed_factor_ = std::clamp(v, 10.0, 999.0) / 100;  // Marlin's range
        if (w_.has('R')) feed_factor_ = saved_feed_factor_;
        break;
      case 221:
        if (w_.get('S', v)) flow_factor_ = std::clamp(v, 1.0, 999.0) / 100;
        break;
      default:
        break;
    }
    return true;
  }

  const EstimateParams& params_;
  GcodeEstimate& out_;
  Planner planner_;
  Limits lim_;
  Words w_;
  Axes pos_{};
  double feed_mm_s_ = kDefaultFeedMmS;
  double feed_factor_ = 1;
  double saved_feed_factor_ = 1;
  double flow_factor_ = 1;
  double unit_mm_ = 1;
  bool relative_xyz_ = false;
  bool relative_e_ = false;
  double filament_mm_ = 0;
  int layer_tags_ = 0;
  double last_z_mm_ = std::numeric_limits<double>::quiet_NaN();
  std::unordered_set<long long> extrusion_z_;
  std::string error_;
};

}  // namespace

core::Result<GcodeEstimate> estimate_gcode(std::string_view text, const core::PrinterProfile& printer,
                                           const EstimateParams& params) {
  GcodeEstimate out;
  if (params.per_line)
    out.line_end_s.reserve(static_cast<std::size_t>(std::count(text.begin(), text.end(), '\n') + 1));
  Estimator est(printer, params, out);
  const char* p = text.data();
  const char* const end = p + text.size();
  std::size_t index = 0;
  while (p < end) {
    const char* nl = static_cast<const char*>(std::memchr(p, '\n', static_cast<std::size_t>(end - p)));
    const char* line_end = nl != nullptr ? nl : end;
    if (!est.line(p, line_end, index))
      return core::fail(core::ErrorCode::Parse, "line " + std::to_string(index + 1) + ": " + est.error());
    ++index;
    p = nl != nullptr ? nl + 1 : end;
  }
  est.finish(index);
  return out;
}

FilamentUse filament_use(double filament_mm, const core::PrinterProfile& printer,
                         const core::FilamentProfile& material) {
  FilamentUse u;
  u.mm = filament_mm;
  const double r = printer.filament_diameter_mm / 2;
  u.cm3 = filament_mm * std::numbers::pi * r * r / 1000;
  u.g = u.cm3 * material.density_g_cm3;
  u.cost = u.g / 1000 * material.cost_per_kg;
  return u;
}

}  // namespace moldcell::fabrication
