#include "gcode_check.hpp"

#include <algorithm>
#include <array>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <limits>
#include <map>
#include <numbers>

namespace moldcell::test {
namespace {

constexpr double kNan = std::numeric_limits<double>::quiet_NaN();
constexpr double kZEps = 1e-6;
constexpr double kBoundsEps = 1e-6;

bool is_space(char c) {
  return c == ' ' || c == '\t';
}

std::string_view trim(std::string_view s) {
  while (!s.empty() && is_space(s.front())) s.remove_prefix(1);
  while (!s.empty() && (is_space(s.back()) || s.back() == '\r')) s.remove_suffix(1);
  return s;
}

bool starts_with(std::string_view s, std::string_view prefix) {
  return s.substr(0, prefix.size()) == prefix;
}

char upper(char c) {
  return (c >= 'a' && c <= 'z') ? static_cast<char>(c - 'a' + 'A') : c;
}
bool is_letter(char c) {
  return (c >= 'A' && c <= 'Z') || (c >= 'a' && c <= 'z');
}

/// Parses a decimal number at the start of s without an exponent (Marlin never reads `E` as an
/// exponent: "X1E5" is X=1, E=5). Returns the characters consumed, 0 when there is no number.
std::size_t parse_number(std::string_view s, double& out) {
  std::size_t i = 0;
  if (i < s.size() && s[i] == '+') ++i;
  if (i >= s.size()) return 0;
  const char c = s[i];
  if (!((c >= '0' && c <= '9') || c == '.' || c == '-')) return 0;  // no "inf"/"nan"
  const auto r = std::from_chars(s.data() + i, s.data() + s.size(), out, std::chars_format::fixed);
  if (r.ec != std::errc()) return 0;
  return static_cast<std::size_t>(r.ptr - s.data());
}

/// A number tag: value and one unit of its last printed digit.
std::optional<TagValue> parse_tag_number(std::string_view s, std::size_t line) {
  s = trim(s);
  double v = 0;
  const std::size_t n = parse_number(s, v);
  if (n == 0) return std::nullopt;
  const std::string_view lit = s.substr(0, n);
  const std::size_t dot = lit.find('.');
  const double ulp = dot == std::string_view::npos ? 1.0 : std::pow(10.0, -static_cast<double>(n - dot - 1));
  return TagValue{v, ulp, line};
}

/// `1.234m, 0.5m` (one value per extruder): the sum, in metres.
std::optional<TagValue> parse_metres_list(std::string_view s, std::size_t line) {
  TagValue total{0, 0, line};
  bool any = false;
  while (!s.empty()) {
    const std::size_t comma = s.find(',');
    std::string_view item = trim(s.substr(0, comma));
    s = comma == std::string_view::npos ? std::string_view() : s.substr(comma + 1);
    if (item.empty()) continue;
    if (item.back() == 'm') item.remove_suffix(1);
    const auto v = parse_tag_number(item, line);
    if (!v) return std::nullopt;
    total.value += v->value;
    total.ulp = std::max(total.ulp, v->ulp);
    any = true;
  }
  if (!any) return std::nullopt;
  return total;
}

/// `1d 2h 3m 4s` (any subset, in this order or not): seconds; ulp = the smallest unit given.
std::optional<TagValue> parse_duration(std::string_view s, std::size_t line) {
  s = trim(s);
  TagValue t{0, 0, line};
  bool any = false;
  while (!s.empty()) {
    while (!s.empty() && is_space(s.front())) s.remove_prefix(1);
    if (s.empty()) break;
    double v = 0;
    const std::size_t n = parse_number(s, v);
    if (n == 0 || n >= s.size()) return std::nullopt;
    double unit = 0;
    switch (s[n]) {
      case 'd':
        unit = 86400;
        break;
      case 'h':
        unit = 3600;
        break;
      case 'm':
        unit = 60;
        break;
      case 's':
        unit = 1;
        break;
      default:
        return std::nullopt;
    }
    t.value += v * unit;
    t.ulp = any ? std::min(t.ulp, unit) : unit;
    any = true;
    s.remove_prefix(n + 1);
  }
  if (!any) return std::nullopt;
  return t;
}

std::string num(double v) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.6g", v);
  return buf;
}

/// Parameter words of one command line, A..Z.
struct Words {
  std::array<double, 26> value{};
  std::uint32_t present = 0;

  bool has(char c) const { return (present >> (c - 'A')) & 1u; }
  double get(char c) const { return value[static_cast<std::size_t>(c - 'A')]; }
  std::optional<double> opt(char c) const { return has(c) ? std::optional<double>(get(c)) : std::nullopt; }
};

Words parse_words(std::string_view s) {
  Words w;
  std::size_t i = 0;
  while (i < s.size()) {
    const char c = s[i];
    if (is_letter(c)) {
      double v = 0;
      const std::size_t n = parse_number(s.substr(i + 1), v);
      if (n > 0) {
        const int k = upper(c) - 'A';
        w.value[static_cast<std::size_t>(k)] = v;
        w.present |= 1u << k;
        i += 1 + n;
        continue;
      }
    } else if (c == '"') {  // a quoted string (M862.3 P "MK3S"): skip it
      const std::size_t q = s.find('"', i + 1);
      i = q == std::string_view::npos ? s.size() : q + 1;
      continue;
    }
    ++i;
  }
  return w;
}

class Parser {
 public:
  ParsedGcode run(std::string_view text) {
    std::size_t pos = 0;
    std::size_t line = 0;
    while (pos < text.size()) {
      std::size_t end = text.find('\n', pos);
      if (end == std::string_view::npos) end = text.size();
      std::string_view raw = text.substr(pos, end - pos);
      pos = end + 1;
      ++line;
      if (!raw.empty() && raw.back() == '\r') raw.remove_suffix(1);
      g_.line_bytes.push_back(static_cast<std::uint32_t>(raw.size()));
      line_ = line;
      process_line(raw);
    }
    g_.line_count = line;
    return std::move(g_);
  }

 private:
  void process_line(std::string_view raw) {
    std::string_view s = trim(raw);
    if (s.empty()) return;
    if (s.front() == ';') {
      process_tag(s);
      return;
    }
    if (const std::size_t c = s.find(';'); c != std::string_view::npos) s = trim(s.substr(0, c));
    if (const std::size_t c = s.find('*'); c != std::string_view::npos) s = trim(s.substr(0, c));
    if (!s.empty() && upper(s.front()) == 'N') {  // line number prefix
      std::size_t i = 1;
      while (i < s.size() && s[i] >= '0' && s[i] <= '9') ++i;
      s = trim(s.substr(i));
    }
    if (s.size() < 2) return;
    const char kind = upper(s.front());
    if (kind != 'G' && kind != 'M') return;
    std::size_t i = 1;
    int code = 0;
    bool digits = false;
    while (i < s.size() && s[i] >= '0' && s[i] <= '9') {
      code = code * 10 + (s[i] - '0');
      ++i;
      digits = true;
    }
    if (!digits) return;
    if (i < s.size() && s[i] == '.') {  // subcode (M862.3): not a command we read
      return;
    }
    const std::string_view rest = s.substr(i);
    if (kind == 'G') {
      process_g(code, parse_words(rest));
    } else {
      process_m(code, rest);
    }
  }

  void process_tag(std::string_view s) {
    if (s == ";LAYER_CHANGE") {
      open_layer(false, 0);
    } else if (starts_with(s, ";LAYER:")) {
      double v = 0;
      if (parse_number(trim(s.substr(7)), v) > 0) open_layer(true, static_cast<long>(std::lround(v)));
    } else if (starts_with(s, ";Z:")) {
      if (!g_.layers.empty() && !g_.layers.back().z_tag_mm)
        if (const auto v = parse_tag_number(s.substr(3), line_)) g_.layers.back().z_tag_mm = v->value;
    } else if (starts_with(s, ";HEIGHT:")) {
      if (!g_.layers.empty() && !g_.layers.back().height_tag_mm)
        if (const auto v = parse_tag_number(s.substr(8), line_)) g_.layers.back().height_tag_mm = v->value;
    } else if (starts_with(s, ";TYPE:")) {
      const std::string_view name = trim(s.substr(6));
      const auto it = std::find(g_.roles.begin(), g_.roles.end(), name);
      role_ = static_cast<int>(it - g_.roles.begin());
      if (it == g_.roles.end()) g_.roles.emplace_back(name);
    } else if (starts_with(s, ";WIDTH:")) {
      if (const auto v = parse_tag_number(s.substr(7), line_)) width_ = v->value;
    } else if (starts_with(s, ";TIME:")) {
      if (!g_.time_s) g_.time_s = parse_tag_number(s.substr(6), line_);
    } else if (starts_with(s, ";Filament used:")) {
      if (!g_.filament_used_m) g_.filament_used_m = parse_metres_list(s.substr(15), line_);
    } else if (starts_with(s, ";LAYER_COUNT:")) {
      if (!g_.layer_count_tag) g_.layer_count_tag = parse_tag_number(s.substr(13), line_);
    } else if (starts_with(s, "; filament used [mm] =")) {
      g_.filament_used_mm = parse_tag_number(s.substr(22), line_);
    } else if (starts_with(s, "; filament used [cm3] =")) {
      g_.filament_used_cm3 = parse_tag_number(s.substr(23), line_);
    } else if (starts_with(s, "; filament used [g] =")) {
      g_.filament_used_g = parse_tag_number(s.substr(21), line_);
    } else if (starts_with(s, "; estimated printing time (normal mode) =")) {
      g_.estimated_time_s = parse_duration(s.substr(41), line_);
    }
  }

  /// Opens a layer, or tags the current one when it was opened by the other kind of tag and
  /// nothing moved since (PrusaSlicer's and Cura's tags for the same layer).
  void open_layer(bool by_index, long index) {
    const bool merge =
        !g_.layers.empty() && !moved_since_open_ && (by_index ? !cur_has_index_ : !cur_has_change_);
    if (!merge) {
      g_.layers.emplace_back();
      g_.layers.back().line = line_;
      cur_has_index_ = false;
      cur_has_change_ = false;
      moved_since_open_ = false;
    }
    if (by_index) {
      cur_has_index_ = true;
      g_.layers.back().index_tag = index;
    } else {
      cur_has_change_ = true;
    }
    in_body_ = true;
  }

  void process_g(int code, const Words& w) {
    switch (code) {
      case 0:
      case 1:
        move(w);
        break;
      case 2:
      case 3:
        arc(w, code == 2);
        break;
      case 20:
        unit_ = 25.4;
        break;
      case 21:
        unit_ = 1.0;
        break;
      case 28: {
        const bool all = !(w.has('X') || w.has('Y') || w.has('Z'));
        if (all || w.has('X')) x_ = 0, kx_ = true;
        if (all || w.has('Y')) y_ = 0, ky_ = true;
        if (all || w.has('Z')) z_ = 0, kz_ = true;
        break;
      }
      case 90:
        abs_xyz_ = true, rel_e_ = false;
        break;
      case 91:
        abs_xyz_ = false, rel_e_ = true;
        break;
      case 92: {
        const bool all = !(w.has('X') || w.has('Y') || w.has('Z') || w.has('E'));
        if (all || w.has('X')) x_ = all ? 0 : w.get('X') * unit_, kx_ = true;
        if (all || w.has('Y')) y_ = all ? 0 : w.get('Y') * unit_, ky_ = true;
        if (all || w.has('Z')) z_ = all ? 0 : w.get('Z') * unit_, kz_ = true;
        if (all || w.has('E')) e_ = all ? 0 : w.get('E') * unit_;
        break;
      }
      default:
        break;
    }
  }

  void process_m(int code, std::string_view rest) {
    switch (code) {
      case 82:
        rel_e_ = false;
        break;
      case 83:
        rel_e_ = true;
        break;
      case 104:
      case 109:
      case 140:
      case 190: {
        const Words w = parse_words(rest);
        TemperatureCommand t;
        t.line = line_;
        t.code = code;
        t.target_c = w.has('S') ? w.opt('S') : w.opt('R');
        g_.temperatures.push_back(t);
        if (code == 104 || code == 109) last_hotend_ = static_cast<long>(g_.temperatures.size()) - 1;
        break;
      }
      case 73: {
        const Words w = parse_words(rest);
        if (w.has('P') || w.has('R')) g_.progress.push_back({line_, w.opt('P'), w.opt('R')});
        break;
      }
      case 486: {
        std::string_view r = trim(rest);
        if (r.empty() || !is_letter(r.front())) break;
        ObjectLabelCommand c;
        c.line = line_;
        c.letter = upper(r.front());
        c.text = std::string(trim(r.substr(1)));
        if (c.letter != 'A') parse_number(c.text, c.number);
        if (c.letter == 'S') object_ = c.number < 0 ? -1 : static_cast<int>(std::lround(c.number));
        g_.object_labels.push_back(std::move(c));
        break;
      }
      default:
        break;
    }
  }

  /// Target of one axis word: absolute or relative to a known position; unknown stays unknown.
  void axis_target(const Words& w, char c, double cur, bool known, double& out, bool& out_known) const {
    out = cur;
    out_known = known;
    if (!w.has(c)) return;
    const double v = w.get(c) * unit_;
    if (abs_xyz_) {
      out = v;
      out_known = true;
    } else if (known) {
      out = cur + v;
    }
  }

  double e_delta(const Words& w) {
    if (!w.has('E')) return 0;
    const double v = w.get('E') * unit_;
    const double de = rel_e_ ? v : v - e_;
    e_ = rel_e_ ? e_ + v : v;
    return de;
  }

  void move(const Words& w) {
    double tx, ty, tz;
    bool kx, ky, kz;
    axis_target(w, 'X', x_, kx_, tx, kx);
    axis_target(w, 'Y', y_, ky_, ty, ky);
    axis_target(w, 'Z', z_, kz_, tz, kz);
    const double de = e_delta(w);
    step(tx, ty, tz, kx, ky, kz, de);
  }

  void arc(const Words& w, bool clockwise) {
    double tx, ty, tz;
    bool kx, ky, kz;
    axis_target(w, 'X', x_, kx_, tx, kx);
    axis_target(w, 'Y', y_, ky_, ty, ky);
    axis_target(w, 'Z', z_, kz_, tz, kz);
    const double de = e_delta(w);
    if (!(kx_ && ky_ && kx && ky)) {
      step(tx, ty, tz, kx, ky, kz, de);
      return;
    }
    double cx = 0, cy = 0;
    if (w.has('R')) {  // Marlin: R > 0 the short arc, R < 0 the long one
      const double r = w.get('R') * unit_;
      const double dx = tx - x_, dy = ty - y_;
      const double d = std::hypot(dx, dy);
      if (d == 0 || std::abs(r) < d / 2) {
        step(tx, ty, tz, kx, ky, kz, de);
        return;
      }
      const double h = std::sqrt(std::max(0.0, r * r - d * d / 4));
      const double sign = (clockwise ? -1.0 : 1.0) * (r > 0 ? 1.0 : -1.0);
      cx = x_ + dx / 2 - sign * h * dy / d;
      cy = y_ + dy / 2 + sign * h * dx / d;
    } else {
      cx = x_ + (w.has('I') ? w.get('I') * unit_ : 0);
      cy = y_ + (w.has('J') ? w.get('J') * unit_ : 0);
    }
    const double radius = std::hypot(x_ - cx, y_ - cy);
    const double a0 = std::atan2(y_ - cy, x_ - cx);
    const double a1 = std::atan2(ty - cy, tx - cx);
    double sweep = a1 - a0;
    constexpr double two_pi = 2 * std::numbers::pi;
    if (clockwise) {
      if (sweep >= -1e-12) sweep -= two_pi;
    } else {
      if (sweep <= 1e-12) sweep += two_pi;
    }
    const double chord_max = 0.2, angle_max = 5.0 * std::numbers::pi / 180.0;
    const int n = std::max(1, static_cast<int>(std::ceil(std::max(std::abs(sweep) * radius / chord_max,
                                                                  std::abs(sweep) / angle_max))));
    const double z0 = z_;
    for (int i = 1; i <= n; ++i) {
      const double t = static_cast<double>(i) / n;
      const double a = a0 + sweep * t;
      const double px = i == n ? tx : cx + radius * std::cos(a);
      const double py = i == n ? ty : cy + radius * std::sin(a);
      const double pz = kz_ && kz ? z0 + (tz - z0) * t : tz;
      step(px, py, pz, true, true, kz, de / n);
    }
  }

  void update_extreme(std::optional<AxisExtreme>& e, double v, bool is_max) {
    if (!e || (is_max ? v > e->value : v < e->value)) e = AxisExtreme{v, line_};
  }

  /// One straight move to (tx, ty, tz) advancing E by de.
  void step(double tx, double ty, double tz, bool kx, bool ky, bool kz, double de) {
    const double xy = (kx_ && ky_ && kx && ky) ? std::hypot(tx - x_, ty - y_) : 0.0;
    const bool moves_xy = (kx && (!kx_ || tx != x_)) || (ky && (!ky_ || ty != y_));
    const bool moves_z = kz && (!kz_ || tz != z_);
    moved_since_open_ = true;
    g_.net_e_mm += de;
    if (in_body_) g_.body_net_e_mm += de;
    if (de > 0) {
      if (g_.first_extrusion_line == 0) g_.first_extrusion_line = line_;
      if (last_hotend_ >= 0) {
        TemperatureCommand& t = g_.temperatures[static_cast<std::size_t>(last_hotend_)];
        if (t.extrusions_until_next++ == 0) t.first_extrusion_line = line_;
      }
    }
    bool extruding = false;
    if (de < 0) {
      if (xy > 0) {
        g_.negative_e_moves.push_back({line_, xy, de, in_run_, rel_e_});
      } else {
        ++g_.retractions;
      }
    } else if (de > 0 && xy > 0) {
      extruding = true;
      Segment s;
      s.x0 = x_, s.y0 = y_, s.x1 = tx, s.y1 = ty;
      s.z = kz ? tz : kNan;
      s.e_mm = de;
      s.width_mm = width_;
      s.role = role_;
      s.object = object_;
      s.line = line_;
      (g_.layers.empty() ? g_.preamble_segments : g_.layers.back().segments).push_back(s);
    }
    if (extruding) {
      in_run_ = true;
    } else if (xy > 0 || de < 0) {
      in_run_ = false;
    }
    x_ = tx, y_ = ty, z_ = tz;
    kx_ = kx, ky_ = ky, kz_ = kz;
    if (kz_) g_.max_z_mm = std::max(g_.max_z_mm, z_);
    if (in_body_) {  // an XY move must end inside in X and Y, a Z move in Z
      if (moves_xy && kx_) update_extreme(g_.body_min_x, x_, false), update_extreme(g_.body_max_x, x_, true);
      if (moves_xy && ky_) update_extreme(g_.body_min_y, y_, false), update_extreme(g_.body_max_y, y_, true);
      if (moves_z) update_extreme(g_.body_min_z, z_, false), update_extreme(g_.body_max_z, z_, true);
    }
  }

  ParsedGcode g_;
  std::size_t line_ = 0;
  double x_ = 0, y_ = 0, z_ = 0, e_ = 0;
  bool kx_ = false, ky_ = false, kz_ = false;
  bool abs_xyz_ = true, rel_e_ = false;  // Marlin's power-on state: G90, M82
  double unit_ = 1.0;
  int role_ = -1;
  int object_ = -1;
  double width_ = 0;
  bool in_body_ = false;
  bool in_run_ = false;
  bool moved_since_open_ = false;
  bool cur_has_index_ = false, cur_has_change_ = false;
  long last_hotend_ = -1;
};

/// Collects sentences, at most kMaxPerRule per rule.
class Report {
 public:
  void add(const std::string& rule, std::string sentence) {
    if (++counts_[rule] <= kMaxPerRule) out_.push_back(std::move(sentence));
  }
  std::vector<std::string> finish() {
    for (const auto& [rule, n] : counts_)
      if (n > kMaxPerRule)
        out_.push_back(rule + ": " + std::to_string(n - kMaxPerRule) + " more violations not listed.");
    return std::move(out_);
  }

 private:
  static constexpr std::size_t kMaxPerRule = 10;
  std::vector<std::string> out_;
  std::map<std::string, std::size_t> counts_;
};

void check_e(const ParsedGcode& g, const GcodeCheckParams& p, Report& r) {
  for (const NegativeEMove& m : g.negative_e_moves) {
    if (m.xy_mm <= p.max_wipe_xy_mm) continue;
    r.add("E", "line " + std::to_string(m.line) + ": E goes back by " + num(-m.e_mm) + " mm (" +
                   (m.relative_e ? "relative" : "absolute") + " E) on an XY move of " + num(m.xy_mm) + " mm" +
                   (m.in_run ? ", inside an extrusion run" : "") +
                   "; only E-only retractions and wipes up to " + num(p.max_wipe_xy_mm) + " mm may retract.");
  }
}

void check_bounds(const ParsedGcode& g, const GcodeCheckParams& p, Report& r) {
  struct Side {
    const std::optional<AxisExtreme>& e;
    const char* axis;
    double limit;
    bool is_max;
    double range;
  };
  const Side sides[] = {
      {g.body_min_x, "X", 0, false, p.bed_x_mm}, {g.body_max_x, "X", p.bed_x_mm, true, p.bed_x_mm},
      {g.body_min_y, "Y", 0, false, p.bed_y_mm}, {g.body_max_y, "Y", p.bed_y_mm, true, p.bed_y_mm},
      {g.body_min_z, "Z", 0, false, p.max_z_mm}, {g.body_max_z, "Z", p.max_z_mm, true, p.max_z_mm}};
  for (const Side& s : sides) {
    if (!s.e) continue;
    const bool out = s.is_max ? s.e->value > s.limit + kBoundsEps : s.e->value < s.limit - kBoundsEps;
    if (out)
      r.add("bounds", "line " + std::to_string(s.e->line) + ": " + s.axis + " reaches " + num(s.e->value) +
                          " mm, outside the build volume 0.." + num(s.range) + " mm.");
  }
}

void check_layers(const ParsedGcode& g, const GcodeCheckParams& p, Report& r) {
  if (g.layers.empty()) {
    r.add("layers", "the program has no layer tags (;LAYER_CHANGE or ;LAYER:n).");
    return;
  }
  double prev_z = kNan;
  for (std::size_t k = 0; k < g.layers.size(); ++k) {
    const ParsedLayer& L = g.layers[k];
    const std::string where = "layer " + std::to_string(k) + " (line " + std::to_string(L.line) + ")";
    std::optional<double> z = L.z_tag_mm;
    if (!z && !L.segments.empty() && !std::isnan(L.segments.front().z)) z = L.segments.front().z;
    if (!z) {
      r.add("layers", where + " has neither a ;Z: tag nor an extrusion at a known Z.");
      prev_z = kNan;
      continue;
    }
    const double nominal = k == 0 ? p.first_layer_height_mm : p.layer_height_mm;
    if (k == 0) {
      if (std::abs(*z - p.first_layer_height_mm) > kZEps)
        r.add("layers", where + " is at Z " + num(*z) + " mm, not at the first layer height " +
                            num(p.first_layer_height_mm) + " mm.");
    } else if (!std::isnan(prev_z)) {
      if (*z <= prev_z + kZEps)
        r.add("layers",
              where + " is at Z " + num(*z) + " mm, not above the previous layer (" + num(prev_z) + " mm).");
      else if (std::abs(*z - prev_z - p.layer_height_mm) > kZEps)
        r.add("layers", where + " is at Z " + num(*z) + " mm, " + num(*z - prev_z) +
                            " mm above the previous layer instead of the layer height " +
                            num(p.layer_height_mm) + " mm.");
    }
    if (L.height_tag_mm && std::abs(*L.height_tag_mm - nominal) > kZEps)
      r.add("layers", where + " has ;HEIGHT:" + num(*L.height_tag_mm) + ", expected " + num(nominal) + ".");
    if (L.index_tag && k > 0 && g.layers[k - 1].index_tag && *L.index_tag != *g.layers[k - 1].index_tag + 1)
      r.add("layers", where + " has ;LAYER:" + std::to_string(*L.index_tag) +
                          " after ;LAYER:" + std::to_string(*g.layers[k - 1].index_tag) + ".");
    std::size_t off = 0, first_off = 0;
    double off_z = 0;
    for (const Segment& s : L.segments) {
      if (std::isnan(s.z) || std::abs(s.z - *z) > kZEps) {
        if (off++ == 0) first_off = s.line, off_z = s.z;
      }
    }
    if (off > 0)
      r.add("layer Z", where + " at Z " + num(*z) + " mm extrudes " + std::to_string(off) +
                           " segment(s) at another Z, first at line " + std::to_string(first_off) + " (Z " +
                           num(off_z) + " mm).");
    prev_z = *z;
  }
}

void check_heating(const ParsedGcode& g, const GcodeCheckParams& p, Report& r) {
  const std::size_t fe = g.first_extrusion_line;
  if (fe == 0) {
    r.add("heating", "no move advances E: the program prints nothing.");
    return;
  }
  bool hot_set = false, hot_wait = false, bed_set = false;
  for (const TemperatureCommand& t : g.temperatures) {
    if (t.line >= fe) break;
    const bool hot_enough = t.target_c && *t.target_c >= p.min_extrude_temp_c;
    if ((t.code == 104 || t.code == 109) && hot_enough) hot_set = true;
    if (t.code == 109 && hot_enough) hot_wait = true;
    if (t.code == 140 || t.code == 190) bed_set = true;
  }
  const std::string at = "the first extrusion (line " + std::to_string(fe) + ")";
  if (!hot_set)
    r.add("heating", at + " comes before any hot-end target of at least " + num(p.min_extrude_temp_c) +
                         " °C (M104/M109 S).");
  else if (!hot_wait)
    r.add("heating", at + " comes before an M109 waits for the hot end to reach " +
                         num(p.min_extrude_temp_c) + " °C or more.");
  if (!bed_set) r.add("heating", at + " comes before any bed temperature command (M140/M190).");
  for (const TemperatureCommand& t : g.temperatures) {
    if (t.code != 104 && t.code != 109) continue;
    if (t.extrusions_until_next == 0) continue;
    if (t.target_c && *t.target_c >= p.min_extrude_temp_c) continue;
    r.add("heating", "line " + std::to_string(t.first_extrusion_line) + ": extrusion after M" +
                         std::to_string(t.code) + " on line " + std::to_string(t.line) +
                         " set the hot end to " +
                         (t.target_c ? num(*t.target_c) + " °C" : std::string("no target")) + ", below " +
                         num(p.min_extrude_temp_c) + " °C (" + std::to_string(t.extrusions_until_next) +
                         " extruding moves).");
  }
}

void check_metadata(const ParsedGcode& g, const GcodeCheckParams& p, Report& r) {
  const double net = p.filament_includes_preamble ? g.net_e_mm : g.body_net_e_mm;
  auto missing = [&](const char* what) {
    if (p.require_metadata) r.add("metadata", std::string("the program has no ") + what + ".");
  };
  auto filament = [&](const std::optional<TagValue>& v, double to_mm, const char* what) {
    if (!v) return missing(what);
    const double mm = v->value * to_mm;
    const double tol = p.filament_tolerance_rel * std::abs(net) + 0.5 * v->ulp * to_mm + 1e-9;
    if (std::abs(mm - net) > tol)
      r.add("metadata", "line " + std::to_string(v->line) + ": " + what + " says " + num(mm) +
                            " mm of filament but the moves advance E by " + num(net) + " mm (" +
                            num(net != 0 ? 100 * (mm - net) / net : 0) + " %).");
  };
  filament(g.filament_used_m, 1000.0, "header ;Filament used:");
  filament(g.filament_used_mm, 1.0, "footer ; filament used [mm] =");
  if (!g.layer_count_tag) {
    missing("header ;LAYER_COUNT:");
  } else if (g.layer_count_tag->value != static_cast<double>(g.layers.size())) {
    r.add("metadata", "line " + std::to_string(g.layer_count_tag->line) +
                          ": ;LAYER_COUNT:" + num(g.layer_count_tag->value) + " but the program has " +
                          std::to_string(g.layers.size()) + " layers.");
  }
  if (!g.filament_used_g) {
    missing("footer ; filament used [g] =");
  } else if (net > 0 && !(g.filament_used_g->value > 0)) {
    r.add("metadata", "line " + std::to_string(g.filament_used_g->line) + ": filament mass " +
                          num(g.filament_used_g->value) + " g for " + num(net) + " mm of filament.");
  }
  if (!g.time_s) missing("header ;TIME:");
  if (!g.estimated_time_s) missing("footer ; estimated printing time (normal mode) =");
  if (g.time_s && g.estimated_time_s) {
    const double tol = std::max(1.0, 0.5 * (g.time_s->ulp + g.estimated_time_s->ulp));
    if (std::abs(g.time_s->value - g.estimated_time_s->value) > tol + 1e-9)
      r.add("metadata", "header ;TIME:" + num(g.time_s->value) + " (line " + std::to_string(g.time_s->line) +
                            ") disagrees with the footer estimate of " + num(g.estimated_time_s->value) +
                            " s (line " + std::to_string(g.estimated_time_s->line) + ").");
  }
}

void check_lines(const ParsedGcode& g, const GcodeCheckParams& p, Report& r) {
  for (std::size_t i = 0; i < g.line_bytes.size(); ++i)
    if (g.line_bytes[i] > p.max_line_bytes)
      r.add("line length", "line " + std::to_string(i + 1) + " is " + std::to_string(g.line_bytes[i]) +
                               " bytes long, more than " + std::to_string(p.max_line_bytes) + ".");
}

void check_progress(const ParsedGcode& g, Report& r) {
  std::optional<double> prev_p, prev_r;
  for (const ProgressCommand& m : g.progress) {
    const std::string at = "line " + std::to_string(m.line) + ": M73 ";
    if (m.percent) {
      if (*m.percent < 0 || *m.percent > 100)
        r.add("progress", at + "P" + num(*m.percent) + " is outside 0..100.");
      else if (prev_p && *m.percent < *prev_p)
        r.add("progress", at + "P" + num(*m.percent) + " after P" + num(*prev_p) + ": progress goes back.");
      prev_p = m.percent;
    }
    if (m.remaining_min) {
      if (*m.remaining_min < 0)
        r.add("progress", at + "R" + num(*m.remaining_min) + " is negative.");
      else if (prev_r && *m.remaining_min > *prev_r)
        r.add("progress",
              at + "R" + num(*m.remaining_min) + " after R" + num(*prev_r) + ": remaining time grows.");
      prev_r = m.remaining_min;
    }
  }
}

}  // namespace

ParsedGcode parse_gcode(std::string_view text) {
  return Parser().run(text);
}

std::vector<std::string> check_gcode(const ParsedGcode& gcode, const GcodeCheckParams& params) {
  Report r;
  check_e(gcode, params, r);
  check_bounds(gcode, params, r);
  check_layers(gcode, params, r);
  check_heating(gcode, params, r);
  check_metadata(gcode, params, r);
  check_lines(gcode, params, r);
  check_progress(gcode, r);
  return r.finish();
}

}  // namespace moldcell::test
