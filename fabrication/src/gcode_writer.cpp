#include "gcode_writer.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <ctime>
#include <numbers>
#include <optional>

#include <fmt/format.h>

#include <moldcell/fabrication/gcode_estimate.hpp>

#include "clipper_util.hpp"

namespace moldcell::fabrication {
namespace {

// PrusaSlicer's number style: fixed decimals, trailing zeros and a leading "0" dropped
// (`G1 Z.2 E.91201`). Every reader we know accepts it, and it saves bytes on the wire.
void put_number(std::string& out, double v, int decimals) {
  char buf[48];
  auto r = fmt::format_to_n(buf, sizeof(buf) - 1, "{:.{}f}", v, decimals);
  char* end = r.out;
  char* dot = std::find(buf, end, '.');
  if (dot != end) {
    while (end > dot + 1 && end[-1] == '0') --end;
    if (end == dot + 1) end = dot;
  }
  char* begin = buf;
  bool negative = false;
  if (*begin == '-') {
    negative = true;
    ++begin;
  }
  if (end - begin >= 2 && begin[0] == '0' && begin[1] == '.') ++begin;
  if (end == begin || (end - begin == 1 && *begin == '0')) {
    out += '0';
    return;
  }
  if (negative) out += '-';
  out.append(begin, end);
}

std::string format_duration(double s) {
  const long total = std::lround(s);
  const long d = total / 86400, h = (total / 3600) % 24, m = (total / 60) % 60, sec = total % 60;
  if (d > 0) return fmt::format("{}d {}h {}m {}s", d, h, m, sec);
  if (h > 0) return fmt::format("{}h {}m {}s", h, m, sec);
  if (m > 0) return fmt::format("{}m {}s", m, sec);
  return fmt::format("{}s", sec);
}

bool has_command(std::string_view gcode, std::string_view cmd) {
  std::size_t pos = 0;
  while (pos < gcode.size()) {
    const std::size_t eol = std::min(gcode.find('\n', pos), gcode.size());
    std::string_view line = gcode.substr(pos, eol - pos);
    while (!line.empty() && (line.front() == ' ' || line.front() == '\t')) line.remove_prefix(1);
    if (line.substr(0, cmd.size()) == cmd &&
        (line.size() == cmd.size() || line[cmd.size()] == ' ' || line[cmd.size()] == '\t'))
      return true;
    pos = eol + 1;
  }
  return false;
}

class Emitter {
 public:
  Emitter(const core::PrinterProfile& printer, const core::FilamentProfile& material,
          const SliceParams& params)
      : printer_(printer), material_(material), params_(params) {
    filament_area_ = std::numbers::pi * printer.filament_diameter_mm * printer.filament_diameter_mm / 4;
  }

  std::string& out() { return out_; }
  std::size_t retractions() const { return retractions_; }

  void line(std::string_view s) {
    out_ += s;
    out_ += '\n';
  }

  void custom(std::string_view block) {
    line(";TYPE:Custom");
    std::size_t pos = 0;
    while (pos < block.size()) {
      const std::size_t eol = std::min(block.find('\n', pos), block.size());
      std::string_view l = block.substr(pos, eol - pos);
      if (!l.empty() && l.back() == '\r') l.remove_suffix(1);
      if (!l.empty()) line(l);
      pos = eol + 1;
    }
    role_valid_ = false;
    width_ = -1;
    feed_ = -1;
    // The custom block may have moved anywhere: the next move states every axis.
    position_known_ = false;
  }

  void set_fan(double percent) {
    const int s = static_cast<int>(std::lround(std::clamp(percent, 0.0, 100.0) * 2.55));
    if (s == fan_) return;
    fan_ = s;
    if (s == 0)
      line("M107");
    else
      line(fmt::format("M106 S{}", s));
  }

  void layer_change(int index, const core::ToolpathLayer& layer) {
    line(";LAYER_CHANGE");
    out_ += ";Z:";
    put_number(out_, layer.z_mm, 3);
    out_ += "\n;HEIGHT:";
    put_number(out_, layer.height_mm, 3);
    out_ += '\n';
    line(fmt::format(";LAYER:{}", index));
    z_ = layer.z_mm;
    move_z(z_);
  }

  void object_start(int id, const std::string& name) {
    if (id == object_) return;
    object_end();
    if (id < 0) return;
    object_ = id;
    line(fmt::format("; printing object {} id:{} copy 0", name.substr(0, 48), id));
    if (params_.label_objects) line(fmt::format("M486 S{}", id));
    object_name_ = name;
  }

  void object_end() {
    if (object_ < 0) return;
    if (params_.label_objects) line("M486 S-1");
    line(fmt::format("; stop printing object {} id:{} copy 0", object_name_.substr(0, 48), object_));
    object_ = -1;
  }

  void path(const core::ExtrusionPath& p) {
    const core::Vec2 start = p.points.front();
    const bool far = !position_known_ || norm(start - xy_) > params_.retract_before_travel_mm;
    const bool retract = position_known_ ? (p.retract_before && far) : true;
    travel(p.travel_via, start, retract);
    if (p.role != role_ || !role_valid_) {
      out_ += ";TYPE:";
      out_ += core::to_string(p.role);
      out_ += '\n';
      role_ = p.role;
      role_valid_ = true;
    }
    if (std::abs(p.width_mm - width_) > 1e-6) {
      out_ += ";WIDTH:";
      put_number(out_, p.width_mm, 3);
      out_ += '\n';
      width_ = p.width_mm;
    }
    unretract();
    const double e_per_mm = p.area_mm2 / filament_area_;
    const double feed = p.speed_mm_s * 60;
    // Emitted at the slice resolution (PrusaSlicer's gcode_resolution): points that deviate
    // less than that from the line through their neighbours are not worth a move.
    const Polyline pts = simplify_polyline(p.points, params_.resolution_mm, p.closed);
    const std::size_t n = pts.size();
    for (std::size_t i = 1; i < n + (p.closed ? 1 : 0); ++i) extrude_to(pts[i % n], e_per_mm, feed);
  }

  void finish() {
    object_end();
    retract();
  }

 private:
  void move_z(double z) {
    out_ += "G1 Z";
    put_number(out_, z, 3);
    feed(printer_.max_speed_z_mm_s * 60);
    out_ += '\n';
  }

  void feed(double f) {
    if (std::abs(f - feed_) < 0.5) return;
    feed_ = f;
    out_ += " F";
    put_number(out_, f, 0);
  }

  void retract() {
    if (retracted_ || material_.retract_length_mm <= 0) return;
    out_ += "G1 E-";
    put_number(out_, material_.retract_length_mm, 5);
    feed(material_.retract_speed_mm_s * 60);
    out_ += '\n';
    retracted_ = true;
    ++retractions_;
  }

  void unretract() {
    if (!retracted_) return;
    out_ += "G1 E";
    put_number(out_, material_.retract_length_mm, 5);
    feed(material_.retract_speed_mm_s * 60);
    out_ += '\n';
    retracted_ = false;
  }

  void travel(const std::vector<core::Vec2>& via, core::Vec2 to, bool retract_first) {
    if (position_known_ && norm(to - xy_) < 1e-4 && via.empty()) return;
    const bool lift = retract_first && params_.retract_lift_mm > 0 && position_known_;
    if (retract_first) retract();
    if (lift) {
      move_z(z_ + params_.retract_lift_mm);
    }
    const double travel_feed =
        std::min(params_.travel_speed_mm_s, std::min(printer_.max_speed_x_mm_s, printer_.max_speed_y_mm_s)) *
        60;
    for (const auto& v : via) travel_move(v, travel_feed);
    travel_move(to, travel_feed);
    if (lift) move_z(z_);
    position_known_ = true;
  }

  void travel_move(core::Vec2 p, double f) {
    out_ += "G1 X";
    put_number(out_, p.x, 3);
    out_ += " Y";
    put_number(out_, p.y, 3);
    feed(f);
    out_ += '\n';
    xy_ = p;
  }

  void extrude_to(core::Vec2 p, double e_per_mm, double f) {
    const double len = norm(p - xy_);
    if (len < 1e-5) return;
    out_ += "G1 X";
    put_number(out_, p.x, 3);
    out_ += " Y";
    put_number(out_, p.y, 3);
    out_ += " E";
    put_number(out_, len * e_per_mm, 5);
    feed(f);
    out_ += '\n';
    xy_ = p;
  }

  const core::PrinterProfile& printer_;
  const core::FilamentProfile& material_;
  const SliceParams& params_;
  std::string out_;
  double filament_area_ = 1;
  core::Vec2 xy_;
  double z_ = 0;
  double feed_ = -1;
  double width_ = -1;
  core::ExtrusionRole role_ = core::ExtrusionRole::Perimeter;
  bool role_valid_ = false;
  bool retracted_ = false;
  bool position_known_ = false;
  int fan_ = -1;
  int object_ = -1;
  std::string object_name_;
  std::size_t retractions_ = 0;
};

std::string utc_stamp() {
  const std::time_t now = std::chrono::system_clock::to_time_t(std::chrono::system_clock::now());
  std::tm tm{};
  gmtime_r(&now, &tm);
  char buf[64];
  std::strftime(buf, sizeof(buf), "on %Y-%m-%d at %H:%M:%S UTC", &tm);
  return buf;
}

// Splits text into lines (without '\n').
std::vector<std::string_view> split_lines(std::string_view text) {
  std::vector<std::string_view> lines;
  std::size_t pos = 0;
  while (pos < text.size()) {
    const std::size_t eol = std::min(text.find('\n', pos), text.size());
    lines.push_back(text.substr(pos, eol - pos));
    pos = eol + 1;
  }
  return lines;
}

}  // namespace

core::Result<std::string> substitute_placeholders(std::string_view text, std::string_view key,
                                                  const core::PrinterProfile& printer,
                                                  const core::FilamentProfile& material,
                                                  const SliceParams& params) {
  auto value = [&](std::string_view name) -> std::optional<double> {
    if (name == "bed_temp_c") return material.bed_temp_c;
    if (name == "nozzle_temp_c") return material.nozzle_temp_c;
    if (name == "first_layer_bed_temp_c") return material.first_layer_bed_temp_c;
    if (name == "first_layer_nozzle_temp_c") return material.first_layer_nozzle_temp_c;
    if (name == "bed_x_mm") return printer.bed_x_mm;
    if (name == "bed_y_mm") return printer.bed_y_mm;
    if (name == "max_z_mm") return printer.max_z_mm;
    if (name == "layer_height_mm") return params.layer_height_mm;
    if (name == "first_layer_height_mm") return params.first_layer_height_mm;
    if (name == "nozzle_diameter_mm") return printer.nozzle_diameter_mm;
    if (name == "filament_diameter_mm") return printer.filament_diameter_mm;
    return std::nullopt;
  };
  std::string out;
  out.reserve(text.size());
  std::size_t pos = 0;
  while (pos < text.size()) {
    const std::size_t open = text.find('{', pos);
    if (open == std::string_view::npos) {
      out.append(text.substr(pos));
      break;
    }
    out.append(text.substr(pos, open - pos));
    const std::size_t close = text.find('}', open);
    const std::size_t eol = text.find('\n', open);
    if (close == std::string_view::npos || (eol != std::string_view::npos && eol < close))
      return core::fail(core::ErrorCode::Config,
                        fmt::format("{}: {} has a '{{' without its '}}'", printer.name, key));
    const std::string_view name = text.substr(open + 1, close - open - 1);
    const auto v = value(name);
    if (!v)
      return core::fail(
          core::ErrorCode::Config,
          fmt::format("{}: {} uses the unknown placeholder {{{}}} (known: bed_temp_c, nozzle_temp_c, "
                      "first_layer_bed_temp_c, first_layer_nozzle_temp_c, bed_x_mm, bed_y_mm, "
                      "max_z_mm, layer_height_mm, first_layer_height_mm, nozzle_diameter_mm, "
                      "filament_diameter_mm)",
                      printer.name, key, name));
    put_number(out, *v, 3);
    pos = close + 1;
  }
  for (const auto line : split_lines(out))
    if (line.size() > kMaxLineBytes)
      return core::fail(core::ErrorCode::Config,
                        fmt::format("{}: a line of {} is {} bytes, over Marlin's {}-byte limit: {}",
                                    printer.name, key, line.size(), kMaxLineBytes, line.substr(0, 40)));
  return out;
}

core::Result<WrittenGcode> write_gcode(const core::Toolpath& toolpath, const core::PrinterProfile& printer,
                                       const core::FilamentProfile& material, const SliceParams& params) {
  auto start = substitute_placeholders(printer.start_gcode, "start_gcode", printer, material, params);
  if (!start) return tl::unexpected(start.error());
  auto end = substitute_placeholders(printer.end_gcode, "end_gcode", printer, material, params);
  if (!end) return tl::unexpected(end.error());

  Emitter em(printer, material, params);
  em.out().reserve(1 << 20);
  // Temperatures the start G-code does not set itself, PrusaSlicer's way: bed first (waited
  // for), hot end set before and waited for after the start G-code.
  const bool start_sets_bed = has_command(*start, "M190") || has_command(*start, "M140");
  const bool start_sets_nozzle = has_command(*start, "M109") || has_command(*start, "M104");
  const bool start_waits_nozzle = has_command(*start, "M109");
  if (!start_sets_bed)
    em.line(fmt::format("M190 S{:.0f} ; set bed temperature and wait", material.first_layer_bed_temp_c));
  if (!start_sets_nozzle)
    em.line(fmt::format("M104 S{:.0f} ; set nozzle temperature", material.first_layer_nozzle_temp_c));
  if (printer.firmware == "marlin") {
    em.line(fmt::format("M201 X{:.0f} Y{:.0f} Z{:.0f} E{:.0f} ; sets maximum accelerations, mm/sec^2",
                        printer.max_accel_x_mm_s2, printer.max_accel_y_mm_s2, printer.max_accel_z_mm_s2,
                        printer.max_accel_e_mm_s2));
    em.line(fmt::format("M203 X{:g} Y{:g} Z{:g} E{:g} ; sets maximum feedrates, mm/sec",
                        printer.max_speed_x_mm_s, printer.max_speed_y_mm_s, printer.max_speed_z_mm_s,
                        printer.max_speed_e_mm_s));
    em.line(
        fmt::format("M204 P{:.0f} R{:.0f} T{:.0f} ; sets acceleration (P, T) and retract acceleration (R)",
                    printer.print_accel_mm_s2, printer.max_accel_e_mm_s2, printer.travel_accel_mm_s2));
    em.line(fmt::format("M205 X{:g} Y{:g} Z{:g} E{:g} ; sets the jerk limits, mm/sec", printer.jerk_xy_mm_s,
                        printer.jerk_xy_mm_s, printer.jerk_z_mm_s, printer.jerk_e_mm_s));
  }
  em.custom(*start);
  if (!start_waits_nozzle)
    em.line(
        fmt::format("M109 S{:.0f} ; set nozzle temperature and wait", material.first_layer_nozzle_temp_c));
  em.line("G21 ; set units to millimeters");
  em.line("G90 ; use absolute coordinates");
  em.line("M83 ; use relative distances for extrusion");
  if (params.label_objects && !toolpath.objects.empty())
    em.line(fmt::format("M486 T{} ; objects on the bed (Marlin CANCEL_OBJECTS)", toolpath.objects.size()));

  for (std::size_t i = 0; i < toolpath.layers.size(); ++i) {
    const auto& layer = toolpath.layers[i];
    em.layer_change(static_cast<int>(i), layer);
    if (i == 1) {
      if (material.nozzle_temp_c != material.first_layer_nozzle_temp_c)
        em.line(fmt::format("M104 S{:.0f} ; set nozzle temperature", material.nozzle_temp_c));
      if (material.bed_temp_c != material.first_layer_bed_temp_c)
        em.line(fmt::format("M140 S{:.0f} ; set bed temperature", material.bed_temp_c));
    }
    em.set_fan(layer.fan_percent);
    for (const auto& p : layer.paths) {
      if (p.points.size() < 2) continue;
      if (p.object >= 0 && static_cast<std::size_t>(p.object) < toolpath.objects.size())
        em.object_start(p.object, toolpath.objects[static_cast<std::size_t>(p.object)]);
      else
        em.object_end();
      em.path(p);
    }
  }
  em.finish();
  em.set_fan(0);
  em.custom(*end);
  std::string body = std::move(em.out());

  EstimateParams ep;
  ep.per_line = true;
  auto est = estimate_gcode(body, printer, ep);
  if (!est) return tl::unexpected(est.error());

  // Bounds of the extrusions, for the header.
  core::BBox box;
  for (const auto& layer : toolpath.layers)
    for (const auto& p : layer.paths)
      for (const auto& q : p.points) box.extend({q.x, q.y, layer.z_mm});

  const double total_s = est->time_s;
  const double filament_mm = est->filament_mm;
  const FilamentUse use = filament_use(filament_mm, printer, material);
  const double filament_cm3 = use.cm3, filament_g = use.g, cost = use.cost;
  const double w =
      params.extrusion_width_mm > 0 ? params.extrusion_width_mm : 1.125 * printer.nozzle_diameter_mm;
  const double w0 = params.first_layer_extrusion_width_mm > 0 ? params.first_layer_extrusion_width_mm
                                                              : 1.2 * printer.nozzle_diameter_mm;

  std::string text;
  text.reserve(body.size() + body.size() / 20 + 8192);
  auto put = [&](std::string_view s) {
    text += s;
    text += '\n';
  };
  put(fmt::format("; generated by moldcell 0.1.0 {}", utc_stamp()));
  put(";FLAVOR:Marlin");
  put(fmt::format(";TIME:{}", static_cast<long>(std::lround(total_s))));
  put(fmt::format(";Filament used: {:.5f}m", filament_mm / 1000));
  put(fmt::format(";Layer height: {:g}", params.layer_height_mm));
  put(fmt::format(";LAYER_COUNT:{}", toolpath.layers.size()));
  if (!box.empty()) {
    put(fmt::format(";MINX:{:.3f}", box.min.x));
    put(fmt::format(";MINY:{:.3f}", box.min.y));
    put(fmt::format(";MINZ:{:.3f}", box.min.z));
    put(fmt::format(";MAXX:{:.3f}", box.max.x));
    put(fmt::format(";MAXY:{:.3f}", box.max.y));
    put(fmt::format(";MAXZ:{:.3f}", box.max.z));
  }
  put(fmt::format("; external perimeters extrusion width = {:.2f}mm", w));
  put(fmt::format("; perimeters extrusion width = {:.2f}mm", w));
  put(fmt::format("; infill extrusion width = {:.2f}mm", w));
  put(fmt::format("; first layer extrusion width = {:.2f}mm", w0));
  put("");
  if (params.progress_m73) put(fmt::format("M73 P0 R{}", static_cast<long>(std::ceil(total_s / 60))));

  // The body, with M73 P<percent> R<minutes left> after every layer change's Z move.
  const auto lines = split_lines(body);
  const auto& t_end = est->line_end_s;
  bool pending_m73 = false;
  int last_p = 0;
  for (std::size_t i = 0; i < lines.size(); ++i) {
    put(lines[i]);
    if (lines[i] == ";LAYER_CHANGE") pending_m73 = true;
    if (pending_m73 && params.progress_m73 && lines[i].substr(0, 4) == "G1 Z") {
      pending_m73 = false;
      const double t = i < t_end.size() ? t_end[i] : total_s;
      const int pct = total_s > 0 ? static_cast<int>(std::floor(100 * t / total_s)) : 100;
      if (pct >= last_p) {
        last_p = pct;
        put(fmt::format("M73 P{} R{}", std::min(pct, 99), static_cast<long>(std::ceil((total_s - t) / 60))));
      }
    }
  }
  if (params.progress_m73) put("M73 P100 R0");
  put(fmt::format("; filament used [mm] = {:.2f}", filament_mm));
  put(fmt::format("; filament used [cm3] = {:.2f}", filament_cm3));
  put(fmt::format("; filament used [g] = {:.2f}", filament_g));
  put(fmt::format("; filament cost = {:.2f}", cost));
  put(fmt::format("; total filament used [g] = {:.2f}", filament_g));
  put(fmt::format("; total filament cost = {:.2f}", cost));
  put(fmt::format("; estimated printing time (normal mode) = {}", format_duration(total_s)));
  put("; moldcell_config = begin");
  put(fmt::format("; printer = {}", printer.name.substr(0, 80)));
  put(fmt::format("; filament = {}", material.name.substr(0, 80)));
  const nlohmann::json resolved = core::to_json(params);
  for (const auto& [k, v] : resolved.items()) {
    const std::string l = fmt::format("; {} = {}", k, v.is_string() ? v.get<std::string>() : v.dump());
    if (l.size() <= kMaxLineBytes) put(l);
  }
  put("; moldcell_config = end");

  WrittenGcode out;
  out.lines = static_cast<std::size_t>(std::count(text.begin(), text.end(), '\n'));
  out.text = std::move(text);
  out.time_s = total_s;
  out.filament_mm = filament_mm;
  out.retractions = em.retractions();
  return out;
}

}  // namespace moldcell::fabrication
