#pragma once
// Printer and material profiles (configs/printers/*.json, configs/materials/*.json).
// Every field is a JSON key of the same name; units are in the names.

#include <filesystem>
#include <string>
#include <variant>

#include <moldcell/core/config.hpp>
#include <moldcell/core/error.hpp>

namespace moldcell::core {

struct PrinterProfile {
  /// Display name, e.g. "Prusa MK3S".
  std::string name = "Generic Marlin printer";
  /// Firmware dialect the host talks to: "marlin" (also Prusa-Firmware), "repetier", "reprapfirmware".
  std::string firmware = "marlin";
  /// Printable area, mm (bed origin at the front-left corner, 0..bed).
  double bed_x_mm = 200;
  double bed_y_mm = 200;
  double max_z_mm = 200;
  /// Nozzle bore, mm; range 0.1..1.5; default 0.4.
  double nozzle_diameter_mm = 0.4;
  /// Filament diameter, mm: 1.75 or 2.85.
  double filament_diameter_mm = 1.75;
  /// Firmware feed-rate limits per axis, mm/s (Marlin M203).
  double max_speed_x_mm_s = 200;
  double max_speed_y_mm_s = 200;
  double max_speed_z_mm_s = 12;
  double max_speed_e_mm_s = 120;
  /// Firmware acceleration limits per axis, mm/s² (Marlin M201).
  double max_accel_x_mm_s2 = 1000;
  double max_accel_y_mm_s2 = 1000;
  double max_accel_z_mm_s2 = 200;
  double max_accel_e_mm_s2 = 5000;
  /// Default printing and travel acceleration, mm/s² (Marlin M204 P/T).
  double print_accel_mm_s2 = 1000;
  double travel_accel_mm_s2 = 1000;
  /// Classic jerk: the speed change taken without deceleration at a corner, mm/s (M205 X/Z/E).
  double jerk_xy_mm_s = 10;
  double jerk_z_mm_s = 0.4;
  double jerk_e_mm_s = 5;
  /// Heater limits and heating rates (for the simulator's thermal model and time estimates).
  double max_hotend_temp_c = 285;
  double max_bed_temp_c = 120;
  /// First-order thermal model: time constant of the hot end / bed approaching its target, s.
  double hotend_time_constant_s = 40;
  double bed_time_constant_s = 150;
  /// Below this hot-end temperature the firmware refuses to extrude (Marlin EXTRUDE_MINTEMP), °C.
  double min_extrude_temp_c = 170;
  /// Serial link: baud rate; firmware RX buffer (bytes) and command queue depth (Marlin BUFSIZE).
  int baud = 115200;
  int rx_buffer_bytes = 128;
  int command_buffer_lines = 4;
  /// Motion planner depth (Marlin BLOCK_BUFFER_SIZE).
  int planner_buffer_moves = 16;
  /// Longest line the firmware reads, bytes (Marlin MAX_CMD_SIZE 96): a numbered line
  /// `N<n> <command>*<cs>` must be shorter; longer job lines are refused before printing.
  /// Range 16..4096; default 96.
  int max_command_bytes = 96;
  /// How far beyond the bed's edges the firmware lets the head travel (Marlin X/Y_MIN_POS below 0,
  /// MAX_POS past the bed: Prusa's purge line at Y-3), mm; moves further out are refused before
  /// printing, because the firmware would clamp them silently. Range 0..100; default 0.
  double travel_margin_mm = 0;
  /// The firmware takes `M73 P<percent>` even when its M115 reply does not say `Cap:PROGRESS:1`.
  /// Default false (M73 only when the capability is reported).
  bool m73_progress = false;
  /// G-code run before and after every print. Placeholders: {bed_temp_c}, {nozzle_temp_c},
  /// {first_layer_bed_temp_c}, {first_layer_nozzle_temp_c}, {bed_x_mm}, {bed_y_mm}, {max_z_mm}.
  std::string start_gcode = "G28\n";
  std::string end_gcode = "M104 S0\nM140 S0\nM84\n";
};
void describe(PrinterProfile& p, FieldVisitor& v);

/// A thermoplastic filament for the printed shell and metamold parts.
struct FilamentProfile {
  std::string name = "PLA";
  std::string kind = "filament";
  /// Density, g/cm³ (PLA 1.24, PETG 1.27).
  double density_g_cm3 = 1.24;
  double nozzle_temp_c = 210;
  double first_layer_nozzle_temp_c = 215;
  double bed_temp_c = 60;
  double first_layer_bed_temp_c = 60;
  /// Part cooling fan, percent of full, after the first `fan_disable_first_layers` layers.
  double fan_percent = 100;
  int fan_disable_first_layers = 1;
  /// Retraction length (mm of filament) and speed (mm/s).
  double retract_length_mm = 0.8;
  double retract_speed_mm_s = 35;
  /// Heat-deflection temperature, °C: the casting sheet warns when resin exotherm may exceed it.
  double heat_deflection_c = 55;
  double cost_per_kg = 25;
};
void describe(FilamentProfile& p, FieldVisitor& v);

/// A two-part casting material: the silicone of the glove or the resin of the cast. The defaults
/// are the silicone `moldcell plan` assumes without --silicone, exactly
/// configs/materials/silicone_platinum_25a.json (tests/core/test_profiles.cpp compares them field
/// by field, so that the file and the built-in default cannot drift apart).
struct CastingMaterialProfile {
  std::string name = "Platinum-cure silicone rubber, Shore 25A (tin-free, 1A:1B)";
  /// "silicone" or "resin".
  std::string kind = "silicone";
  /// Mixed density, g/cm³.
  double density_g_cm3 = 1.08;
  /// Mix ratio part A : part B by weight, as parts of A per 1 part of B (1 = 1A:1B, 10 = 10A:1B).
  double mix_ratio_a_per_b = 1;
  /// Working time after mixing, min.
  double pot_life_min = 20;
  /// Time until it can be demolded, min.
  double cure_time_min = 240;
  /// Mixed viscosity, mPa·s (cP).
  double viscosity_mpas = 3500;
  /// Linear shrinkage, percent.
  double shrinkage_percent = 0.1;
  /// Vacuum degassing recommended before pouring.
  bool degas = true;
  /// Peak exotherm temperature for a 100 g mass, °C (resins); 0 when unknown or negligible.
  double peak_exotherm_c = 0;
  /// Extra material mixed beyond the cavity volume for cups and waste, percent.
  double waste_percent = 10;
};
void describe(CastingMaterialProfile& p, FieldVisitor& v);

/// The silicone `moldcell plan` assumes without --silicone: CastingMaterialProfile's defaults,
/// equal to configs/materials/silicone_platinum_25a.json.
CastingMaterialProfile default_silicone();
/// The resin `moldcell plan` assumes without --resin: the slow-cure epoxy of
/// configs/materials/epoxy_resin.json (45 min pot life, leaving time to degas and pour a tilted
/// mold; peak exotherm 50 °C, below PLA's heat deflection), equal to that file field by field.
CastingMaterialProfile default_resin();

using MaterialProfile = std::variant<FilamentProfile, CastingMaterialProfile>;

/// Loads a printer profile. Errors: FileNotFound, Config.
Result<PrinterProfile> load_printer_profile(const std::filesystem::path& path);
/// Loads a material profile, choosing the struct by its "kind" key. Errors: FileNotFound, Config.
Result<MaterialProfile> load_material_profile(const std::filesystem::path& path);

}  // namespace moldcell::core
