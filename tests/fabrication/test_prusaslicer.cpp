#include <catch2/catch.hpp>

#include <array>
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>
#include <string>

#include <stdlib.h>

#include <moldcell/fabrication/prusaslicer.hpp>

#include "../devices/temp_dir.hpp"

using namespace moldcell;

namespace {

using test::TempDir;

// key → value of every `key = value` line.
std::map<std::string, std::string> parse_ini(const std::string& text) {
  std::map<std::string, std::string> out;
  std::istringstream in(text);
  std::string line;
  while (std::getline(in, line)) {
    const auto eq = line.find(" = ");
    if (line.empty() || line[0] == '#' || eq == std::string::npos) continue;
    out[line.substr(0, eq)] = line.substr(eq + 3);
  }
  return out;
}

std::size_t count(const std::string& text, const std::string& what) {
  std::size_t n = 0;
  for (auto at = text.find(what); at != std::string::npos; at = text.find(what, at + what.size())) ++n;
  return n;
}

// A binary STL of an axis-aligned cube [0, s]³, outward normals, 12 triangles.
void write_cube_stl(const std::filesystem::path& path, float s) {
  using V = std::array<float, 3>;
  const V c[8] = {{0, 0, 0}, {s, 0, 0}, {s, s, 0}, {0, s, 0}, {0, 0, s}, {s, 0, s}, {s, s, s}, {0, s, s}};
  // Counter-clockwise seen from outside.
  const int tri[12][3] = {{0, 2, 1}, {0, 3, 2}, {4, 5, 6}, {4, 6, 7}, {0, 1, 5}, {0, 5, 4},
                          {1, 2, 6}, {1, 6, 5}, {2, 3, 7}, {2, 7, 6}, {3, 0, 4}, {3, 4, 7}};
  std::ofstream out(path, std::ios::binary);
  char header[80] = {};
  std::strncpy(header, "moldcell test cube", sizeof header);
  out.write(header, 80);
  const std::uint32_t n = 12;
  out.write(reinterpret_cast<const char*>(&n), 4);
  for (const auto& t : tri) {
    const V &a = c[t[0]], &b = c[t[1]], &d = c[t[2]];
    const V u{b[0] - a[0], b[1] - a[1], b[2] - a[2]}, v{d[0] - a[0], d[1] - a[1], d[2] - a[2]};
    V normal{u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]};
    for (float& x : normal) x /= s * s;
    out.write(reinterpret_cast<const char*>(normal.data()), 12);
    for (int k = 0; k < 3; ++k) out.write(reinterpret_cast<const char*>(c[t[k]].data()), 12);
    const std::uint16_t attributes = 0;
    out.write(reinterpret_cast<const char*>(&attributes), 2);
  }
}

// The engine's temporary folders now in the temporary directory.
std::size_t engine_folders() {
  std::size_t n = 0;
  for (const auto& entry : std::filesystem::directory_iterator(std::filesystem::temp_directory_path()))
    if (entry.path().filename().string().rfind("moldcell-prusaslicer-", 0) == 0) ++n;
  return n;
}

core::PrinterProfile mk3s_like() {
  core::PrinterProfile printer;
  printer.name = "test MK3S";
  printer.bed_x_mm = 250;
  printer.bed_y_mm = 210;
  printer.max_z_mm = 210;
  printer.print_accel_mm_s2 = 1250;
  printer.travel_accel_mm_s2 = 1500;
  printer.jerk_xy_mm_s = 8;
  printer.start_gcode =
      "M862.3 P \"MK3S\"\nM104 S{first_layer_nozzle_temp_c}\nM140 S{first_layer_bed_temp_c}\n"
      "M190 S{first_layer_bed_temp_c}\nM109 S{first_layer_nozzle_temp_c}\nG28 W\nG1 X{bed_x_mm} "
      "Y{bed_y_mm}\n";
  printer.end_gcode = "M104 S{nozzle_temp_c} ; {bed_temp_c}\nG1 Z{max_z_mm}\nM84\n";
  return printer;
}

}  // namespace

TEST_CASE("prusaslicer config translates non-default settings", "[fabrication][prusaslicer]") {
  fabrication::SliceParams p;
  p.layer_height_mm = 0.3;
  p.first_layer_height_mm = 0.25;
  p.perimeters = 3;
  p.infill_pattern = "gyroid";
  p.infill_density_percent = 20;
  p.infill_angle_deg = 30;
  p.seam_position = "rear";
  p.thin_walls = false;
  p.support_angle_deg = 60;
  p.support_z_gap_layers = 2;
  p.support_density_percent = 20;
  p.perimeter_speed_mm_s = 55;
  p.first_layer_speed_mm_s = 18;
  core::FilamentProfile material;
  material.nozzle_temp_c = 235;
  material.first_layer_nozzle_temp_c = 240;
  material.bed_temp_c = 85;
  material.fan_percent = 40;
  material.retract_length_mm = 1.2;
  material.density_g_cm3 = 1.27;
  const auto printer = mk3s_like();

  const std::string text = fabrication::prusaslicer_config(p, printer, material);
  const auto ini = parse_ini(text);
  auto at = [&](const std::string& key) {
    INFO(key);
    REQUIRE(ini.count(key) == 1);
    return ini.at(key);
  };
  CHECK(at("layer_height") == "0.3");
  CHECK(at("first_layer_height") == "0.25");
  CHECK(at("perimeters") == "3");
  CHECK(at("fill_pattern") == "gyroid");
  CHECK(at("fill_density") == "20%");
  CHECK(at("fill_angle") == "30");
  CHECK(at("seam_position") == "rear");
  CHECK(at("thin_walls") == "0");
  CHECK(at("gap_fill_enabled") == "1");
  CHECK(at("perimeter_generator") == "classic");
  // Widths of 0 are written out: 1.125 × and 1.2 × the 0.4 mm nozzle.
  CHECK(at("extrusion_width") == "0.45");
  CHECK(at("top_infill_extrusion_width") == "0.45");
  CHECK(at("support_material_extrusion_width") == "0.45");
  CHECK(at("first_layer_extrusion_width") == "0.48");
  // 60° from the vertical is 30° from the horizontal; the gap is 2 layers of 0.3 mm.
  CHECK(at("support_material_threshold") == "30");
  CHECK(at("support_material_contact_distance") == "0.6");
  // Gap between support lines for 20 %: spacing (0.45 − 0.3·(1 − π/4)) × (1/0.2 − 1).
  CHECK(std::stod(at("support_material_spacing")) ==
        Approx((0.45 - 0.3 * (1 - 3.14159265358979 / 4)) * 4).epsilon(1e-5));
  CHECK(at("perimeter_speed") == "55");
  CHECK(at("small_perimeter_speed") == "55");
  CHECK(at("first_layer_speed") == "18");
  CHECK(at("temperature") == "235");
  CHECK(at("first_layer_temperature") == "240");
  CHECK(at("bed_temperature") == "85");
  CHECK(at("min_fan_speed") == "40");
  CHECK(at("retract_length") == "1.2");
  CHECK(at("filament_density") == "1.27");
  CHECK(at("bed_shape") == "0x0,250x0,250x210,0x210");
  CHECK(at("max_print_height") == "210");
  CHECK(at("machine_max_acceleration_extruding") == "1250,1250");
  CHECK(at("machine_max_acceleration_travel") == "1500,1500");
  CHECK(at("machine_max_jerk_x") == "8,8");
  CHECK(at("machine_limits_usage") == "emit_to_gcode");
  CHECK(at("gcode_flavor") == "marlin2");
  CHECK(at("use_relative_e_distances") == "1");
  // Every key once (PrusaSlicer's ini reader rejects repeats): as many lines as keys.
  CHECK(count(text, " = ") == ini.size());
}

TEST_CASE("prusaslicer config translates G-code placeholders", "[fabrication][prusaslicer]") {
  const auto printer = mk3s_like();
  const auto ini = parse_ini(fabrication::prusaslicer_config({}, printer, {}));
  const std::string start = ini.at("start_gcode");
  const std::string end = ini.at("end_gcode");
  // One line in the ini, newlines escaped the way PrusaSlicer writes them.
  CHECK(start.find('\n') == std::string::npos);
  CHECK(start ==
        "M862.3 P \"MK3S\"\\nM104 S[first_layer_temperature]\\nM140 S[first_layer_bed_temperature]\\n"
        "M190 S[first_layer_bed_temperature]\\nM109 S[first_layer_temperature]\\nG28 W\\nG1 X250 Y210\\n");
  CHECK(end == "M104 S[temperature] ; [bed_temperature]\\nG1 Z[max_print_height]\\nM84\\n");
}

TEST_CASE("prusaslicer engine reports a missing executable", "[fabrication][prusaslicer]") {
  TempDir dir;
  write_cube_stl(dir.path / "cube.stl", 20);
  auto r = fabrication::slice_with_prusaslicer({dir.path / "cube.stl"}, {}, mk3s_like(), {},
                                               "/nonexistent/prusa-slicer");
  REQUIRE_FALSE(r.has_value());
  CHECK(r.error().code == core::ErrorCode::Unsupported);
  CHECK(r.error().message.rfind(
            "prusa-slicer is not installed (Debian package prusa-slicer); use the default engine", 0) == 0);
  // A bare name is looked up on PATH.
  auto missing = fabrication::slice_with_prusaslicer({dir.path / "cube.stl"}, {}, mk3s_like(), {},
                                                     "moldcell-no-such-slicer");
  REQUIRE_FALSE(missing.has_value());
  CHECK(missing.error().code == core::ErrorCode::Unsupported);
}

TEST_CASE("prusaslicer engine slices a 20 mm cube", "[fabrication][prusaslicer]") {
  if (!std::filesystem::exists("/usr/bin/prusa-slicer")) {
    WARN("prusa-slicer is not installed: skipped");
    return;
  }
  TempDir dir;
  write_cube_stl(dir.path / "cube.stl", 20);
  const std::size_t folders_before = engine_folders();
  fabrication::SliceParams p;  // 0.2 mm layers, first layer 0.2 mm
  auto r = fabrication::slice_with_prusaslicer({dir.path / "cube.stl"}, p, mk3s_like(), {});
  INFO((r ? r->log : r.error().message));
  REQUIRE(r.has_value());
  CHECK(count(r->gcode, ";LAYER_CHANGE") == 100);
  CHECK(r->gcode.find("; filament used [mm] = ") != std::string::npos);
  CHECK(r->gcode.find("; estimated printing time (normal mode) = ") != std::string::npos);
  // Our settings reached it: classic perimeters, first layer at 215 °C, M73 progress.
  CHECK(r->gcode.find("; perimeter_generator = classic") != std::string::npos);
  CHECK(r->gcode.find("M109 S215") != std::string::npos);
  CHECK(r->gcode.find("M73 P") != std::string::npos);
  CHECK(r->wall_s > 0);
  CHECK(r->peak_rss_kb > 10 * 1024);  // PrusaSlicer itself, not a fork of this test
  // Its temporary folder is gone.
  CHECK(engine_folders() <= folders_before);
}

TEST_CASE("prusaslicer engine reports parts it cannot slice", "[fabrication][prusaslicer]") {
  if (!std::filesystem::exists("/usr/bin/prusa-slicer")) {
    WARN("prusa-slicer is not installed: skipped");
    return;
  }
  TempDir dir;
  std::ofstream(dir.path / "junk.stl") << "solid junk\nthis is not an STL\nendsolid junk\n";
  auto r = fabrication::slice_with_prusaslicer({dir.path / "junk.stl"}, {}, mk3s_like(), {});
  REQUIRE_FALSE(r.has_value());
  INFO(r.error().message);
  CHECK(r.error().code == core::ErrorCode::InvalidMesh);
  CHECK(r.error().message.rfind("prusa-slicer failed", 0) == 0);
  CHECK(r.error().message.find("Initializing") == std::string::npos);  // its trace lines are left out
  // A 300 mm cube on a 250 × 210 bed.
  write_cube_stl(dir.path / "big.stl", 300);
  auto big = fabrication::slice_with_prusaslicer({dir.path / "big.stl"}, {}, mk3s_like(), {});
  REQUIRE_FALSE(big.has_value());
  INFO(big.error().message);
  CHECK(big.error().code == core::ErrorCode::InvalidArgument);
  CHECK(big.error().message.find("could not fit on the bed") != std::string::npos);
  auto absent = fabrication::slice_with_prusaslicer({dir.path / "absent.stl"}, {}, mk3s_like(), {});
  REQUIRE_FALSE(absent.has_value());
  CHECK(absent.error().code == core::ErrorCode::FileNotFound);
}
