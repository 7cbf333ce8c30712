#include <moldcell/core/profiles.hpp>

#include <fmt/format.h>
#include <nlohmann/json.hpp>

namespace moldcell::core {

void describe(PrinterProfile& p, FieldVisitor& v) {
  v.field("name", p.name);
  v.choice("firmware", p.firmware, {"marlin", "repetier", "reprapfirmware"});
  v.field("bed_x_mm", p.bed_x_mm, {10, 2000});
  v.field("bed_y_mm", p.bed_y_mm, {10, 2000});
  v.field("max_z_mm", p.max_z_mm, {10, 2000});
  v.field("nozzle_diameter_mm", p.nozzle_diameter_mm, {0.1, 1.5});
  v.field("filament_diameter_mm", p.filament_diameter_mm, {1.0, 3.5});
  v.field("max_speed_x_mm_s", p.max_speed_x_mm_s, {1, 2000});
  v.field("max_speed_y_mm_s", p.max_speed_y_mm_s, {1, 2000});
  v.field("max_speed_z_mm_s", p.max_speed_z_mm_s, {0.1, 500});
  v.field("max_speed_e_mm_s", p.max_speed_e_mm_s, {0.1, 500});
  v.field("max_accel_x_mm_s2", p.max_accel_x_mm_s2, {1, 100000});
  v.field("max_accel_y_mm_s2", p.max_accel_y_mm_s2, {1, 100000});
  v.field("max_accel_z_mm_s2", p.max_accel_z_mm_s2, {1, 100000});
  v.field("max_accel_e_mm_s2", p.max_accel_e_mm_s2, {1, 100000});
  v.field("print_accel_mm_s2", p.print_accel_mm_s2, {1, 100000});
  v.field("travel_accel_mm_s2", p.travel_accel_mm_s2, {1, 100000});
  v.field("jerk_xy_mm_s", p.jerk_xy_mm_s, {0, 100});
  v.field("jerk_z_mm_s", p.jerk_z_mm_s, {0, 100});
  v.field("jerk_e_mm_s", p.jerk_e_mm_s, {0, 100});
  v.field("max_hotend_temp_c", p.max_hotend_temp_c, {100, 500});
  v.field("max_bed_temp_c", p.max_bed_temp_c, {0, 200});
  v.field("hotend_time_constant_s", p.hotend_time_constant_s, {1, 1000});
  v.field("bed_time_constant_s", p.bed_time_constant_s, {1, 3000});
  v.field("min_extrude_temp_c", p.min_extrude_temp_c, {0, 400});
  v.field("baud", p.baud, {1200, 4000000});
  v.field("rx_buffer_bytes", p.rx_buffer_bytes, {32, 65536});
  v.field("command_buffer_lines", p.command_buffer_lines, {1, 256});
  v.field("planner_buffer_moves", p.planner_buffer_moves, {1, 256});
  v.field("max_command_bytes", p.max_command_bytes, {16, 4096});
  v.field("m73_progress", p.m73_progress);
  v.field("travel_margin_mm", p.travel_margin_mm, {0, 100});
  v.field("start_gcode", p.start_gcode);
  v.field("end_gcode", p.end_gcode);
  v.check(p.min_extrude_temp_c < p.max_hotend_temp_c, "min_extrude_temp_c",
          fmt::format("must be below \"max_hotend_temp_c\" ({}), or the hotend could never extrude",
                      p.max_hotend_temp_c));
}

void describe(FilamentProfile& p, FieldVisitor& v) {
  v.field("name", p.name);
  v.choice("kind", p.kind, {"filament"});
  v.field("density_g_cm3", p.density_g_cm3, {0.5, 3});
  v.field("nozzle_temp_c", p.nozzle_temp_c, {150, 450});
  v.field("first_layer_nozzle_temp_c", p.first_layer_nozzle_temp_c, {150, 450});
  v.field("bed_temp_c", p.bed_temp_c, {0, 150});
  v.field("first_layer_bed_temp_c", p.first_layer_bed_temp_c, {0, 150});
  v.field("fan_percent", p.fan_percent, {0, 100});
  v.field("fan_disable_first_layers", p.fan_disable_first_layers, {0, 100});
  v.field("retract_length_mm", p.retract_length_mm, {0, 20});
  v.field("retract_speed_mm_s", p.retract_speed_mm_s, {1, 200});
  v.field("heat_deflection_c", p.heat_deflection_c, {20, 400});
  v.field("cost_per_kg", p.cost_per_kg, {0, 10000});
}

void describe(CastingMaterialProfile& p, FieldVisitor& v) {
  v.field("name", p.name);
  v.choice("kind", p.kind, {"silicone", "resin"});
  v.field("density_g_cm3", p.density_g_cm3, {0.5, 3});
  v.field("mix_ratio_a_per_b", p.mix_ratio_a_per_b, {0.01, 100});
  v.field("pot_life_min", p.pot_life_min, {0.5, 10000});
  v.field("cure_time_min", p.cure_time_min, {1, 100000});
  v.field("viscosity_mpas", p.viscosity_mpas, {1, 1000000});
  v.field("shrinkage_percent", p.shrinkage_percent, {0, 20});
  v.field("degas", p.degas);
  v.field("peak_exotherm_c", p.peak_exotherm_c, {0, 400});
  v.field("waste_percent", p.waste_percent, {0, 200});
}

CastingMaterialProfile default_silicone() {
  return {};
}

CastingMaterialProfile default_resin() {
  CastingMaterialProfile r;
  r.name = "Epoxy casting resin, slow cure (100A:45B by weight)";
  r.kind = "resin";
  r.density_g_cm3 = 1.12;
  r.mix_ratio_a_per_b = 2.22;
  r.pot_life_min = 45;
  r.cure_time_min = 1440;
  r.viscosity_mpas = 600;
  r.shrinkage_percent = 0.5;
  r.degas = true;
  r.peak_exotherm_c = 50;
  r.waste_percent = 10;
  return r;
}

Result<PrinterProfile> load_printer_profile(const std::filesystem::path& path) {
  return load_config<PrinterProfile>(path);
}

Result<MaterialProfile> load_material_profile(const std::filesystem::path& path) {
  auto j = read_json_file(path);
  if (!j) return tl::unexpected(j.error());
  const auto kind = j->is_object() && j->contains("kind") && (*j)["kind"].is_string()
                        ? (*j)["kind"].get<std::string>()
                        : std::string{};
  if (kind == "filament") {
    auto r = read_config<FilamentProfile>(*j, path.string());
    if (!r) return tl::unexpected(r.error());
    return MaterialProfile{*r};
  }
  if (kind == "silicone" || kind == "resin") {
    auto r = read_config<CastingMaterialProfile>(*j, path.string());
    if (!r) return tl::unexpected(r.error());
    return MaterialProfile{*r};
  }
  const std::string given = !j->is_object()             ? std::string("the profile must be a JSON object")
                            : !j->contains("kind")      ? std::string("\"kind\" is missing")
                            : !(*j)["kind"].is_string() ? std::string("\"kind\" must be a string")
                                                        : "\"kind\" = " + (*j)["kind"].dump() + " is unknown";
  return fail(ErrorCode::Config,
              path.string() + ": " + given + ": expected \"kind\": \"filament\", \"silicone\" or \"resin\"");
}

}  // namespace moldcell::core
