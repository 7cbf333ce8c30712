#include <moldcell/fabrication/prusaslicer.hpp>

#include <algorithm>
#include <cctype>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <initializer_list>
#include <numbers>
#include <optional>
#include <set>
#include <sstream>
#include <string_view>
#include <system_error>
#include <utility>

#include <fcntl.h>
#include <sys/resource.h>
#include <sys/stat.h>
#include <sys/types.h>
#include <sys/wait.h>
#include <unistd.h>

#include <fmt/format.h>

extern char** environ;

namespace moldcell::fabrication {

namespace {

constexpr const char* kNotInstalled =
    "prusa-slicer is not installed (Debian package prusa-slicer); use the default engine";

// A number as PrusaSlicer's ini writes it: no exponent, no trailing zeros (0.45, 215, 2.3071).
std::string num(double v) {
  std::string s = fmt::format("{:.6f}", v);
  while (!s.empty() && s.back() == '0') s.pop_back();
  if (!s.empty() && s.back() == '.') s.pop_back();
  if (s == "-0") s = "0";
  return s;
}

std::string percent(double v) {
  return num(v) + "%";
}
std::string flag(bool b) {
  return b ? "1" : "0";
}
// Machine limits are vectors of (normal, silent) values; silent mode is off, both are the same.
std::string pair(double v) {
  return num(v) + "," + num(v);
}

// PrusaSlicer's escape_string_cstyle: its ini keeps a value on one line.
std::string escape_ini(std::string_view s) {
  std::string out;
  out.reserve(s.size());
  for (char c : s) {
    if (c == '\n')
      out += "\\n";
    else if (c == '\r')
      out += "\\r";
    else if (c == '\\')
      out += "\\\\";
    else
      out += c;
  }
  return out;
}

// Our `{name}` placeholders (profiles.hpp) in PrusaSlicer's `[name]` syntax; the bed size, which
// 2.5 has no scalar variable for, is written as a number. Unknown `{...}` is left for
// PrusaSlicer's macro processor (which will name it in its error).
std::string translate_placeholders(std::string_view gcode, const core::PrinterProfile& printer) {
  const std::pair<std::string_view, std::string> table[] = {
      {"{bed_temp_c}", "[bed_temperature]"},
      {"{nozzle_temp_c}", "[temperature]"},
      {"{first_layer_bed_temp_c}", "[first_layer_bed_temperature]"},
      {"{first_layer_nozzle_temp_c}", "[first_layer_temperature]"},
      {"{max_z_mm}", "[max_print_height]"},
      {"{bed_x_mm}", num(printer.bed_x_mm)},
      {"{bed_y_mm}", num(printer.bed_y_mm)},
  };
  std::string out;
  out.reserve(gcode.size());
  std::size_t i = 0;
  while (i < gcode.size()) {
    bool replaced = false;
    if (gcode[i] == '{') {
      for (const auto& [from, to] : table) {
        if (gcode.substr(i, from.size()) == from) {
          out += to;
          i += from.size();
          replaced = true;
          break;
        }
      }
    }
    if (!replaced) out += gcode[i++];
  }
  return out;
}

class IniWriter {
 public:
  void set(const std::string& key, const std::string& value) {
    // boost's ini reader (which PrusaSlicer uses) rejects a repeated key.
    MOLDCELL_ASSERT(keys_.insert(key).second);
    text_ += key;
    text_ += " = ";
    text_ += value;
    text_ += '\n';
  }
  std::string take() { return std::move(text_); }

 private:
  std::set<std::string> keys_;
  std::string text_ = "# moldcell settings translated for PrusaSlicer 2.5\n";
};

// The executable to run: a name with a '/' as given, else the first match on PATH.
std::optional<std::filesystem::path> find_executable(const std::string& executable) {
  auto runnable = [](const std::filesystem::path& p) {
    struct stat st {};
    return ::stat(p.c_str(), &st) == 0 && S_ISREG(st.st_mode) && ::access(p.c_str(), X_OK) == 0;
  };
  if (executable.empty()) return std::nullopt;
  if (executable.find('/') != std::string::npos) {
    if (runnable(executable)) return std::filesystem::path(executable);
    return std::nullopt;
  }
  const char* path_env = std::getenv("PATH");
  std::string_view dirs = path_env ? path_env : "/usr/local/bin:/usr/bin:/bin";
  while (true) {
    const auto colon = dirs.find(':');
    const std::string_view dir = dirs.substr(0, colon);  // an empty entry means the current folder
    const std::filesystem::path candidate =
        (dir.empty() ? std::filesystem::path(".") : std::filesystem::path(dir)) / executable;
    if (runnable(candidate)) return candidate;
    if (colon == std::string_view::npos) break;
    dirs.remove_prefix(colon + 1);
  }
  return std::nullopt;
}

// Removes the folder however the function is left.
struct TempFolder {
  std::filesystem::path path;
  ~TempFolder() {
    std::error_code ec;
    if (!path.empty()) std::filesystem::remove_all(path, ec);
  }
};

std::optional<std::string> read_file(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return std::nullopt;
  std::ostringstream ss;
  ss << in.rdbuf();
  return std::move(ss).str();
}

// The last `count` lines of PrusaSlicer's output that say something: without its progress
// lines ("20 => Generating perimeters"), its trace/debug/info log lines, and the boost.log prefix
// "[2026-01-01 10:00:00.000000] [0x00007f...] [error]   " of the others.
std::string last_lines(const std::string& log, std::size_t count) {
  std::vector<std::string> lines;
  std::istringstream in(log);
  std::string line;
  while (std::getline(in, line)) {
    std::string_view v(line);
    bool chatter = false;
    for (int group = 0; group < 3 && !v.empty() && v.front() == '['; ++group) {
      const auto close = v.find(']');
      if (close == std::string_view::npos) break;
      const std::string_view tag = v.substr(0, close + 1);
      chatter = chatter || tag == "[trace]" || tag == "[debug]" || tag == "[info]";
      v.remove_prefix(close + 1);
      while (!v.empty() && v.front() == ' ') v.remove_prefix(1);
    }
    while (!v.empty() && (v.back() == ' ' || v.back() == '\r')) v.remove_suffix(1);
    const auto arrow = v.find(" => ");
    const bool progress =
        arrow != std::string_view::npos && arrow > 0 && arrow <= 3 &&
        std::all_of(v.begin(), v.begin() + arrow, [](char c) { return c >= '0' && c <= '9'; });
    if (!v.empty() && !chatter && !progress) lines.emplace_back(v);
  }
  const std::size_t first = lines.size() > count ? lines.size() - count : 0;
  std::string out;
  for (std::size_t i = first; i < lines.size(); ++i) {
    if (!out.empty()) out += " | ";
    out += lines[i];
  }
  return out.empty() ? std::string("(no output)") : out;
}

// What PrusaSlicer's last words say went wrong: the parts do not fit, the geometry is unusable,
// or something else.
core::ErrorCode classify(const std::string& last_words) {
  std::string lower(last_words);
  std::transform(lower.begin(), lower.end(), lower.begin(), [](unsigned char c) { return std::tolower(c); });
  auto any = [&](std::initializer_list<const char*> words) {
    return std::any_of(words.begin(), words.end(),
                       [&](const char* w) { return lower.find(w) != std::string::npos; });
  };
  if (any({"fit on the bed", "outside of the print", "print volume", "too tall"}))
    return core::ErrorCode::InvalidArgument;
  if (any({"mesh", "manifold", "facet", "empty", "no layers", "no extrusions", "loading of a model", "stl"}))
    return core::ErrorCode::InvalidMesh;
  return core::ErrorCode::Internal;
}

}  // namespace

std::string prusaslicer_config(const SliceParams& p, const core::PrinterProfile& printer,
                               const core::FilamentProfile& material) {
  const double nozzle = printer.nozzle_diameter_mm;
  // PrusaSlicer derives 0 widths differently per role (top infill and support get 1 × nozzle,
  // the first layer 200 % of its height); ours prints every line at one width.
  const double width = p.extrusion_width_mm > 0 ? p.extrusion_width_mm : 1.125 * nozzle;
  const double first_width =
      p.first_layer_extrusion_width_mm > 0 ? p.first_layer_extrusion_width_mm : 1.2 * nozzle;
  // PrusaSlicer's support_material_spacing is the gap added to the flow spacing of a line
  // (width − height·(1 − π/4)), its density spacing / (gap + spacing).
  const double support_line_spacing = width - p.layer_height_mm * (1 - std::numbers::pi / 4);
  const double density = std::clamp(p.support_density_percent, 1.0, 100.0) / 100;
  const double support_gap = std::max(0.0, support_line_spacing * (1 / density - 1));

  IniWriter ini;
  // Layers and widths.
  ini.set("layer_height", num(p.layer_height_mm));
  ini.set("first_layer_height", num(p.first_layer_height_mm));
  ini.set("variable_layer_height", "0");
  ini.set("extrusion_width", num(width));
  ini.set("first_layer_extrusion_width", num(first_width));
  for (const char* role :
       {"perimeter", "external_perimeter", "infill", "solid_infill", "top_infill", "support_material"})
    ini.set(fmt::format("{}_extrusion_width", role), num(width));

  // Perimeters: the classic generator is ours in kind (constant-width loops, medial-axis thin
  // walls, gap fill); Arachne would ignore thin_walls and gap_fill_enabled.
  ini.set("perimeter_generator", "classic");
  ini.set("perimeters", std::to_string(p.perimeters));
  ini.set("extra_perimeters", "0");
  ini.set("external_perimeters_first", flag(p.external_perimeters_first));
  ini.set("seam_position", p.seam_position);
  ini.set("thin_walls", flag(p.thin_walls));
  ini.set("gap_fill_enabled", flag(p.gap_fill));
  ini.set("overhangs", "0");

  // Skins and infill.
  ini.set("top_solid_layers", std::to_string(p.top_solid_layers));
  ini.set("bottom_solid_layers", std::to_string(p.bottom_solid_layers));
  ini.set("top_solid_min_thickness", "0");
  ini.set("bottom_solid_min_thickness", "0");
  ini.set("ensure_vertical_shell_thickness", "0");
  ini.set("top_fill_pattern", "rectilinear");
  ini.set("bottom_fill_pattern", "rectilinear");
  ini.set("fill_density", percent(p.infill_density_percent));
  ini.set("fill_pattern", p.infill_pattern);
  ini.set("fill_angle", num(p.infill_angle_deg));
  ini.set("infill_overlap", percent(p.infill_overlap_percent));
  ini.set("solid_infill_below_area", "0");
  ini.set("infill_every_layers", "1");
  ini.set("thick_bridges", "1");
  ini.set("bridge_flow_ratio", num(p.bridge_flow_ratio));

  // Supports. PrusaSlicer's threshold is the steepest slope that gets support, measured from
  // the horizontal; 0 would mean its automatic detection, so at least 1°.
  ini.set("support_material", flag(p.support_material));
  ini.set("support_material_auto", "1");
  ini.set("support_material_threshold", num(std::clamp(90 - p.support_angle_deg, 1.0, 90.0)));
  ini.set("support_material_contact_distance", num(p.support_z_gap_layers * p.layer_height_mm));
  ini.set("support_material_xy_spacing", num(p.support_xy_gap_mm));
  ini.set("support_material_interface_spacing", "0.2");  // our interface lines lie 0.2 mm apart
  ini.set("support_material_interface_layers", std::to_string(p.support_interface_layers));
  ini.set("support_material_bottom_interface_layers", "0");
  ini.set("support_material_spacing", num(support_gap));
  ini.set("dont_support_bridges", "0");
  ini.set("raft_layers", "0");

  // Skirt and brim.
  ini.set("skirts", std::to_string(p.skirt_loops));
  ini.set("skirt_distance", num(p.skirt_distance_mm));
  ini.set("skirt_height", std::to_string(p.skirt_height_layers));
  ini.set("min_skirt_length", "0");
  ini.set("brim_width", num(p.brim_width_mm));

  // Speeds, mm/s. Ours has no slower small perimeters.
  ini.set("perimeter_speed", num(p.perimeter_speed_mm_s));
  ini.set("small_perimeter_speed", num(p.perimeter_speed_mm_s));
  ini.set("external_perimeter_speed", num(p.external_perimeter_speed_mm_s));
  ini.set("infill_speed", num(p.infill_speed_mm_s));
  ini.set("solid_infill_speed", num(p.solid_infill_speed_mm_s));
  ini.set("top_solid_infill_speed", num(p.top_solid_infill_speed_mm_s));
  ini.set("gap_fill_speed", num(p.gap_fill_speed_mm_s));
  ini.set("bridge_speed", num(p.bridge_speed_mm_s));
  ini.set("support_material_speed", num(p.support_speed_mm_s));
  ini.set("support_material_interface_speed", "100%");
  ini.set("travel_speed", num(p.travel_speed_mm_s));
  ini.set("first_layer_speed", num(p.first_layer_speed_mm_s));

  // Retraction and travel: like ours, no retraction for travels inside the infilled area.
  ini.set("retract_length", num(material.retract_length_mm));
  ini.set("retract_speed", num(material.retract_speed_mm_s));
  ini.set("retract_lift", num(p.retract_lift_mm));
  ini.set("retract_before_travel", num(p.retract_before_travel_mm));
  ini.set("retract_layer_change", "0");
  ini.set("only_retract_when_crossing_perimeters", "1");
  ini.set("wipe", "0");
  ini.set("avoid_crossing_perimeters", flag(p.avoid_crossing_perimeters));
  ini.set("avoid_crossing_perimeters_max_detour", percent(p.avoid_crossing_max_detour_percent));

  // Cooling: ours runs the fan at the material's speed from the first cooled layer and ramps
  // it to 100 % as layer time drops below fan_below_layer_time.
  ini.set("cooling", "1");
  ini.set("fan_always_on", "1");
  ini.set("min_fan_speed", num(material.fan_percent));
  ini.set("max_fan_speed", "100");
  ini.set("bridge_fan_speed", "100");
  ini.set("full_fan_speed_layer", "0");
  ini.set("disable_fan_first_layers", std::to_string(material.fan_disable_first_layers));
  ini.set("fan_below_layer_time", num(p.fan_below_layer_time_s));
  ini.set("slowdown_below_layer_time", num(p.slowdown_below_layer_time_s));
  ini.set("min_print_speed", num(p.min_print_speed_mm_s));

  // Material.
  ini.set("temperature", num(material.nozzle_temp_c));
  ini.set("first_layer_temperature", num(material.first_layer_nozzle_temp_c));
  ini.set("bed_temperature", num(material.bed_temp_c));
  ini.set("first_layer_bed_temperature", num(material.first_layer_bed_temp_c));
  ini.set("filament_diameter", num(printer.filament_diameter_mm));
  ini.set("filament_density", num(material.density_g_cm3));
  ini.set("filament_cost", num(material.cost_per_kg));

  // Printer.
  ini.set("nozzle_diameter", num(nozzle));
  const std::string x = num(printer.bed_x_mm), y = num(printer.bed_y_mm);
  ini.set("bed_shape", fmt::format("0x0,{}x0,{}x{},0x{}", x, x, y, y));
  ini.set("max_print_height", num(printer.max_z_mm));
  ini.set("machine_limits_usage", "emit_to_gcode");
  ini.set("silent_mode", "0");
  ini.set("machine_max_feedrate_x", pair(printer.max_speed_x_mm_s));
  ini.set("machine_max_feedrate_y", pair(printer.max_speed_y_mm_s));
  ini.set("machine_max_feedrate_z", pair(printer.max_speed_z_mm_s));
  ini.set("machine_max_feedrate_e", pair(printer.max_speed_e_mm_s));
  ini.set("machine_max_acceleration_x", pair(printer.max_accel_x_mm_s2));
  ini.set("machine_max_acceleration_y", pair(printer.max_accel_y_mm_s2));
  ini.set("machine_max_acceleration_z", pair(printer.max_accel_z_mm_s2));
  ini.set("machine_max_acceleration_e", pair(printer.max_accel_e_mm_s2));
  ini.set("machine_max_acceleration_extruding", pair(printer.print_accel_mm_s2));
  ini.set("machine_max_acceleration_retracting", pair(printer.max_accel_e_mm_s2));
  ini.set("machine_max_acceleration_travel", pair(printer.travel_accel_mm_s2));
  ini.set("machine_max_jerk_x", pair(printer.jerk_xy_mm_s));
  ini.set("machine_max_jerk_y", pair(printer.jerk_xy_mm_s));
  ini.set("machine_max_jerk_z", pair(printer.jerk_z_mm_s));
  ini.set("machine_max_jerk_e", pair(printer.jerk_e_mm_s));
  ini.set("machine_min_extruding_rate", "0,0");
  ini.set("machine_min_travel_rate", "0,0");

  // G-code. Relative E needs an E reset at every layer (PrusaSlicer refuses it otherwise).
  ini.set("gcode_flavor", "marlin2");
  ini.set("use_relative_e_distances", "1");
  ini.set("before_layer_gcode", "G92 E0");
  ini.set("start_filament_gcode", "\"\"");
  ini.set("end_filament_gcode", "\"\"");
  ini.set("start_gcode", escape_ini(translate_placeholders(printer.start_gcode, printer)));
  ini.set("end_gcode", escape_ini(translate_placeholders(printer.end_gcode, printer)));
  ini.set("gcode_label_objects", flag(p.label_objects));
  ini.set("remaining_times", flag(p.progress_m73));
  ini.set("gcode_comments", "0");
  ini.set("gcode_resolution", num(p.resolution_mm));
  ini.set("slice_closing_radius", num(p.slice_closing_radius_mm));
  ini.set("complete_objects", "0");
  ini.set("duplicate_distance", num(p.part_spacing_mm));
  return ini.take();
}

core::Result<ExternalSliceResult> slice_with_prusaslicer(const std::vector<std::filesystem::path>& part_files,
                                                         const SliceParams& p,
                                                         const core::PrinterProfile& printer,
                                                         const core::FilamentProfile& material,
                                                         const std::string& executable) {
  const auto exe = find_executable(executable);
  if (!exe) {
    return core::fail(core::ErrorCode::Unsupported,
                      executable == "prusa-slicer" || executable.empty()
                          ? fmt::format("{} (not found on PATH)", kNotInstalled)
                          : fmt::format("{} (no executable '{}')", kNotInstalled, executable));
  }
  if (part_files.empty()) return core::fail(core::ErrorCode::InvalidArgument, "no part files to slice");
  std::vector<std::string> parts;
  for (const auto& file : part_files) {
    std::error_code ec;
    if (!std::filesystem::is_regular_file(file, ec))
      return core::fail(core::ErrorCode::FileNotFound,
                        fmt::format("part file '{}' does not exist", file.string()));
    parts.push_back(std::filesystem::absolute(file, ec).string());
  }

  TempFolder folder;
  {
    std::error_code ec;
    std::string tmpl = (std::filesystem::temp_directory_path(ec) / "moldcell-prusaslicer-XXXXXX").string();
    if (ec || ::mkdtemp(tmpl.data()) == nullptr)
      return core::fail(core::ErrorCode::Io,
                        fmt::format("cannot create a temporary folder '{}': {}", tmpl, std::strerror(errno)));
    folder.path = tmpl;
  }
  const auto config_path = folder.path / "config.ini";
  const auto output_path = folder.path / "out.gcode";
  const auto log_path = folder.path / "prusa-slicer.log";
  const auto datadir = folder.path / "datadir";
  {
    std::error_code ec;
    std::filesystem::create_directory(datadir, ec);
    std::ofstream out(config_path, std::ios::binary);
    out << prusaslicer_config(p, printer, material);
    if (ec || !out.flush())
      return core::fail(core::ErrorCode::Io,
                        fmt::format("cannot write the PrusaSlicer config '{}'", config_path.string()));
  }

  // PrusaSlicer 2.5 arranges the parts on the bed by itself (there is no --arrange switch:
  // only --dont-arrange); --merge puts several files on one plate, one program.
  std::vector<std::string> args = {
      exe->string(), "--export-gcode",     "--loglevel", "1",  "--datadir",         datadir.string(),
      "--load",      config_path.string(), "--merge",    "-o", output_path.string()};
  args.insert(args.end(), parts.begin(), parts.end());
  std::vector<char*> argv;
  for (auto& a : args) argv.push_back(a.data());
  argv.push_back(nullptr);

  const int log_fd = ::open(log_path.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (log_fd < 0)
    return core::fail(core::ErrorCode::Io,
                      fmt::format("cannot create '{}': {}", log_path.string(), std::strerror(errno)));
  const int null_fd = ::open("/dev/null", O_RDONLY | O_CLOEXEC);
  const std::string workdir = folder.path.string();

  const auto start = std::chrono::steady_clock::now();
  // fork, not posix_spawn: glibc's vfork-style spawn would charge the caller's peak memory to
  // the child's ru_maxrss; after fork only what is resident at this moment is (see the header).
  const pid_t pid = ::fork();
  if (pid == 0) {
    // Only async-signal-safe calls between fork and exec (the caller may be multi-threaded).
    if (null_fd >= 0) ::dup2(null_fd, STDIN_FILENO);
    ::dup2(log_fd, STDOUT_FILENO);
    ::dup2(log_fd, STDERR_FILENO);
    if (::chdir(workdir.c_str()) != 0) ::_exit(126);
    ::execve(argv[0], argv.data(), environ);
    ::_exit(127);
  }
  const int fork_errno = errno;
  ::close(log_fd);
  if (null_fd >= 0) ::close(null_fd);
  if (pid < 0)
    return core::fail(core::ErrorCode::Internal,
                      fmt::format("cannot start prusa-slicer: {}", std::strerror(fork_errno)));

  int status = 0;
  struct rusage usage {};
  pid_t waited;
  do {
    waited = ::wait4(pid, &status, 0, &usage);
  } while (waited < 0 && errno == EINTR);
  const double wall_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  if (waited < 0)
    return core::fail(core::ErrorCode::Internal,
                      fmt::format("waiting for prusa-slicer failed: {}", std::strerror(errno)));

  ExternalSliceResult result;
  result.wall_s = wall_s;
  result.peak_rss_kb = usage.ru_maxrss;
  result.cpu_s = static_cast<double>(usage.ru_utime.tv_sec + usage.ru_stime.tv_sec) +
                 static_cast<double>(usage.ru_utime.tv_usec + usage.ru_stime.tv_usec) * 1e-6;
  result.log = read_file(log_path).value_or(std::string{});

  const std::string last_words = last_lines(result.log, 4);
  if (WIFSIGNALED(status)) {
    return core::fail(classify(last_words),
                      fmt::format("prusa-slicer was killed by signal {}: {}", WTERMSIG(status), last_words));
  }
  const int code = WEXITSTATUS(status);
  if (code == 127 && result.log.empty())
    return core::fail(core::ErrorCode::Unsupported,
                      fmt::format("{} (cannot run '{}')", kNotInstalled, exe->string()));
  auto gcode = read_file(output_path);
  if (code != 0 || !gcode || gcode->empty()) {
    const std::string why =
        code != 0 ? fmt::format("exit status {}", code) : std::string("no G-code written");
    return core::fail(classify(last_words), fmt::format("prusa-slicer failed ({}): {}", why, last_words));
  }
  result.gcode = std::move(*gcode);
  return result;
}

}  // namespace moldcell::fabrication
