// The slicer end to end: parts in, G-code out, read back by the tests' own checker.

#include <catch2/catch.hpp>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>

#include <moldcell/core/config.hpp>
#include <moldcell/core/profiles.hpp>
#include <moldcell/fabrication/gcode_estimate.hpp>
#include <moldcell/fabrication/slicer.hpp>

#include "coverage.hpp"
#include "gcode_check.hpp"
#include "test_meshes.hpp"

using namespace moldcell;
using fabrication::SliceParams;

namespace {

core::PrinterProfile printer(const std::string& name = "prusa_mk3s") {
  auto p =
      core::load_printer_profile(std::string(MOLDCELL_SOURCE_DIR) + "/configs/printers/" + name + ".json");
  REQUIRE(p);
  return *p;
}

core::FilamentProfile pla() {
  auto m = core::load_material_profile(std::string(MOLDCELL_SOURCE_DIR) + "/configs/materials/pla.json");
  REQUIRE(m);
  return std::get<core::FilamentProfile>(*m);
}

test::GcodeCheckParams check_params(const core::PrinterProfile& pr, const SliceParams& sp) {
  test::GcodeCheckParams c;
  c.bed_x_mm = pr.bed_x_mm;
  c.bed_y_mm = pr.bed_y_mm;
  c.max_z_mm = pr.max_z_mm;
  c.layer_height_mm = sp.layer_height_mm;
  c.first_layer_height_mm = sp.first_layer_height_mm;
  c.min_extrude_temp_c = pr.min_extrude_temp_c;
  return c;
}

struct Sliced {
  fabrication::SliceResult result;
  test::ParsedGcode parsed;
};

Sliced slice_checked(const std::vector<fabrication::SlicePart>& parts, const SliceParams& sp,
                     const core::PrinterProfile& pr) {
  auto r = fabrication::slice(parts, pr, pla(), sp);
  INFO((r ? std::string() : r.error().message));
  REQUIRE(r);
  Sliced s{std::move(*r), {}};
  s.parsed = test::parse_gcode(s.result.gcode);
  const auto problems = test::check_gcode(s.parsed, check_params(pr, sp));
  for (const auto& p : problems) UNSCOPED_INFO(p);
  CHECK(problems.empty());
  return s;
}

std::size_t count_role(const test::ParsedGcode& g, std::string_view role) {
  std::size_t n = 0;
  for (const auto& l : g.layers)
    for (const auto& s : l.segments) n += g.role_name(s) == role;
  return n;
}

}  // namespace

TEST_CASE("a 20 mm cube prints 20.0 mm tall in exactly 100 layers and passes every parse-back rule",
          "[fabrication][slicer]") {
  const auto pr = printer();
  SliceParams sp;
  const auto s = slice_checked({{"cube", test::box({0, 0, 0}, {20, 20, 20})}}, sp, pr);
  CHECK(test::layer_count(s.parsed) == 100);
  CHECK(s.result.stats.layer_count == 100);
  REQUIRE(s.parsed.layers.back().z_tag_mm);
  CHECK(*s.parsed.layers.back().z_tag_mm == Approx(20.0).margin(1e-9));
  CHECK(s.parsed.max_z_mm >= 20.0);
  // The header's filament is what the body extrudes (the checker holds it to 0.5 %), and the
  // estimate is the one the library computes from the text.
  auto est = fabrication::estimate_gcode(s.result.gcode, pr);
  REQUIRE(est);
  CHECK(est->time_s == Approx(s.result.stats.print_time_s).epsilon(1e-9));
  CHECK(test::net_filament_mm(s.parsed) == Approx(s.result.stats.filament_mm).epsilon(0.005));
  // Roughly the cube's volume in plastic: 20 mm cube at 15 % infill, 2 perimeters, 5+4 skins.
  const double plastic_mm3 = s.result.stats.filament_mm * M_PI * 1.75 * 1.75 / 4;
  CHECK(plastic_mm3 > 0.25 * 8000);
  CHECK(plastic_mm3 < 0.75 * 8000);
  // Roles a viewer colours.
  CHECK(count_role(s.parsed, "External perimeter") > 0);
  CHECK(count_role(s.parsed, "Perimeter") > 0);
  CHECK(count_role(s.parsed, "Internal infill") > 0);
  CHECK(count_role(s.parsed, "Solid infill") > 0);
  CHECK(count_role(s.parsed, "Top solid infill") > 0);
  CHECK(count_role(s.parsed, "Skirt/Brim") > 0);
  // Object labels around the part, progress from 0 to 100.
  REQUIRE(!s.parsed.progress.empty());
  CHECK(s.parsed.progress.front().percent == Approx(0));
  CHECK(s.parsed.progress.back().percent == Approx(100));
  bool labelled = false;
  for (const auto& l : s.parsed.object_labels) labelled |= l.letter == 'S' && l.number == 0;
  CHECK(labelled);
}

TEST_CASE("solid layers of a cube cover its cross-section within a line width",
          "[fabrication][slicer][coverage]") {
  const auto pr = printer();
  SliceParams sp;
  const core::Mesh cube = test::box({0, 0, 0}, {20, 20, 20});
  const auto s = slice_checked({{"cube", cube}}, sp, pr);
  // The placed cube is centred on the bed: cut the placed mesh, not the input.
  const auto& placed = s.result.parts.at(0);
  const core::Mesh at_bed = test::box(placed.bbox.min, placed.bbox.max);
  for (std::size_t l : {std::size_t{0}, std::size_t{2}, std::size_t{97}, std::size_t{99}}) {
    const auto& layer = s.parsed.layers.at(l);
    const double z = *layer.z_tag_mm - 0.1;
    // Skirt lines lie outside the section; only the object's own lines count.
    std::vector<test::Segment> own;
    for (const auto& seg : layer.segments)
      if (seg.object == 0) own.push_back(seg);
    const auto cov = test::layer_coverage(at_bed, z, own, 0.45, 0.05, 0.45);
    INFO("layer " << l << ": uncovered " << cov.uncovered_area_mm2 << " mm², max gap "
                  << cov.max_uncovered_distance_mm);
    CHECK(cov.section_area_mm2 == Approx(400).epsilon(0.01));
    CHECK(cov.uncovered_area_mm2 < 0.5);
    CHECK(cov.overflow_area_mm2 < 0.5);
  }
}

TEST_CASE("at 100 % infill every layer of a part with holes is covered", "[fabrication][slicer][coverage]") {
  const auto pr = printer();
  SliceParams sp;
  sp.infill_density_percent = 100;
  sp.support_material = false;
  // An arch: legs and a span, so layers have two islands, then one, with a bridge between.
  const core::Mesh arch =
      test::extrude_xz({{0, 0}, {6, 0}, {6, 6}, {24, 6}, {24, 0}, {30, 0}, {30, 10}, {0, 10}}, 12);
  REQUIRE(core::signed_volume(arch) > 0);
  sp.auto_orient = false;
  const auto s = slice_checked({{"arch", arch}}, sp, pr);
  const auto& placed = s.result.parts.at(0);
  core::Mesh at_bed = arch;
  const core::BBox b = core::bounding_box(arch);
  for (auto& v : at_bed.vertices) v = v - b.min + placed.bbox.min;
  for (std::size_t l = 0; l < s.parsed.layers.size(); l += 3) {
    const auto& layer = s.parsed.layers[l];
    std::vector<test::Segment> own;
    for (const auto& seg : layer.segments)
      if (seg.object == 0) own.push_back(seg);
    const auto cov = test::layer_coverage(at_bed, *layer.z_tag_mm - 0.1, own, 0.45, 0.05, 0.45);
    INFO("layer " << l << ": section " << cov.section_area_mm2 << ", uncovered " << cov.uncovered_area_mm2);
    CHECK(cov.uncovered_area_mm2 < 0.01 * cov.section_area_mm2 + 0.2);
  }
  // The span over the opening is printed as a bridge.
  CHECK(count_role(s.parsed, "Bridge infill") > 0);
}

TEST_CASE("a 1.2 mm fin is extruded on every layer it exists, and a 0.6 mm wall gets one line",
          "[fabrication][slicer][thin]") {
  const auto pr = printer();
  SliceParams sp;
  sp.auto_orient = false;
  for (double t : {1.2, 0.6}) {
    const core::Mesh fin = test::box({0, 0, 0}, {40, t, 8});
    const auto s = slice_checked({{"fin", fin}}, sp, pr);
    const auto& placed = s.result.parts.at(0);
    const core::Mesh at_bed = test::box(placed.bbox.min, placed.bbox.max);
    REQUIRE(s.parsed.layers.size() == 40);
    for (std::size_t l = 0; l < s.parsed.layers.size(); ++l) {
      const auto& layer = s.parsed.layers[l];
      std::vector<test::Segment> own;
      double length = 0;
      for (const auto& seg : layer.segments)
        if (seg.object == 0) {
          own.push_back(seg);
          length += std::hypot(seg.x1 - seg.x0, seg.y1 - seg.y0);
        }
      INFO("wall " << t << " mm, layer " << l);
      REQUIRE(!own.empty());
      const auto cov = test::layer_coverage(at_bed, *layer.z_tag_mm - 0.1, own, 0.45, 0.02, 0.2);
      CHECK(cov.uncovered_area_mm2 < 0.02 * cov.section_area_mm2);
      if (t < 0.9 && l > 0) {
        // One centre line along the wall (not a loop around it): about 40 mm of line.
        CHECK(length == Approx(40).margin(2));
      }
    }
  }
}

TEST_CASE("an overhanging ledge gets support that stays clear of the part",
          "[fabrication][slicer][support]") {
  const auto pr = printer();
  SliceParams sp;
  sp.auto_orient = false;
  // A T: a 10 mm stem with a 30 mm wide top from z = 10 to 14.
  const core::Mesh t =
      test::extrude_xz({{10, 0}, {20, 0}, {20, 10}, {30, 10}, {30, 14}, {0, 14}, {0, 10}, {10, 10}}, 10);
  REQUIRE(core::signed_volume(t) > 0);
  const auto s = slice_checked({{"tee", t}}, sp, pr);
  CHECK(count_role(s.parsed, "Support material") > 0);
  CHECK(count_role(s.parsed, "Support material interface") > 0);
  // No support line on the layer right under the overhang (the z gap).
  const auto& gap_layer = s.parsed.layers.at(49);  // top at 10.0 mm: the last layer of the stem
  for (const auto& seg : gap_layer.segments) CHECK(s.parsed.role_name(seg) != "Support material interface");
  // Without support, none.
  sp.support_material = false;
  const auto n = slice_checked({{"tee", t}}, sp, pr);
  CHECK(count_role(n.parsed, "Support material") == 0);
}

TEST_CASE("an upside-down shell half is turned onto its flat base", "[fabrication][slicer][placement]") {
  const auto pr = printer();
  SliceParams sp;
  // A cup opening downward: its large flat face is on top as given, and would need support
  // under the whole cavity ceiling.
  const core::Mesh cup =
      test::extrude_xz({{0, 0}, {4, 0}, {4, 16}, {26, 16}, {26, 0}, {30, 0}, {30, 20}, {0, 20}}, 30);
  const auto s = slice_checked({{"shell", cup}}, sp, pr);
  const auto& placed = s.result.parts.at(0);
  CHECK(placed.overhang_area_mm2 < 0.05 * placed.overhang_area_before_mm2);
  CHECK(count_role(s.parsed, "Support material") == 0);
}

TEST_CASE("several parts get one label each and do not overlap on the bed",
          "[fabrication][slicer][placement]") {
  const auto pr = printer();
  SliceParams sp;
  const auto s = slice_checked({{"a", test::box({0, 0, 0}, {30, 20, 10})},
                                {"b", test::box({0, 0, 0}, {15, 15, 15})},
                                {"c", test::box({0, 0, 0}, {40, 10, 5})}},
                               sp, pr);
  REQUIRE(s.result.parts.size() == 3);
  for (std::size_t i = 0; i < 3; ++i)
    for (std::size_t j = i + 1; j < 3; ++j) {
      const auto& a = s.result.parts[i].bbox;
      const auto& b = s.result.parts[j].bbox;
      const bool apart = a.max.x <= b.min.x || b.max.x <= a.min.x || a.max.y <= b.min.y || b.max.y <= a.min.y;
      CHECK(apart);
    }
  std::map<int, std::size_t> per_object;
  for (const auto& l : s.parsed.layers)
    for (const auto& seg : l.segments) ++per_object[seg.object];
  CHECK(per_object[0] > 0);
  CHECK(per_object[1] > 0);
  CHECK(per_object[2] > 0);
  CHECK(test::layer_count(s.parsed) == 75);  // the tallest part, 15 mm
}

TEST_CASE("bad parts and settings are refused with the reason", "[fabrication][slicer][errors]") {
  const auto pr = printer();
  SliceParams sp;
  SECTION("an open mesh points at moldcell repair") {
    core::Mesh open = test::box({0, 0, 0}, {10, 10, 10});
    open.triangles.pop_back();
    auto r = fabrication::slice({{"open.stl", open}}, pr, pla(), sp);
    REQUIRE(!r);
    CHECK(r.error().code == core::ErrorCode::InvalidMesh);
    CHECK(r.error().message.find("open.stl") != std::string::npos);
    CHECK(r.error().message.find("moldcell repair") != std::string::npos);
  }
  SECTION("a part taller than the printer names its size and the bed") {
    auto r = fabrication::slice({{"tower.stl", test::box({0, 0, 0}, {300, 300, 300})}}, pr, pla(), sp);
    REQUIRE(!r);
    CHECK(r.error().code == core::ErrorCode::InvalidArgument);
    CHECK(r.error().message.find("tower.stl") != std::string::npos);
    CHECK(r.error().message.find("250") != std::string::npos);
  }
  SECTION("a part that vanishes at the layer height") {
    auto r = fabrication::slice({{"foil.stl", test::box({0, 0, 0}, {10, 10, 0.05})}}, pr, pla(), sp);
    REQUIRE(!r);
    CHECK(r.error().code == core::ErrorCode::InvalidMesh);
    CHECK(r.error().message.find("foil.stl") != std::string::npos);
  }
  SECTION("a layer height the nozzle cannot print") {
    sp.layer_height_mm = 0.5;
    auto r = fabrication::slice({{"cube", test::box({0, 0, 0}, {10, 10, 10})}}, pr, pla(), sp);
    REQUIRE(!r);
    CHECK(r.error().code == core::ErrorCode::Config);
    CHECK(r.error().message.find("layer_height_mm") != std::string::npos);
  }
  SECTION("an unknown placeholder in the start G-code") {
    auto bad = pr;
    bad.start_gcode = "G28\nM104 S{hotend_temp}\n";
    auto r = fabrication::slice({{"cube", test::box({0, 0, 0}, {10, 10, 10})}}, bad, pla(), sp);
    REQUIRE(!r);
    CHECK(r.error().code == core::ErrorCode::Config);
    CHECK(r.error().message.find("{hotend_temp}") != std::string::npos);
  }
}

TEST_CASE("every placeholder of the shipped printer profiles is substituted", "[fabrication][slicer]") {
  for (const char* name : {"prusa_mk3s", "creality_ender3", "ultimaker_s5"}) {
    const auto pr = printer(name);
    SliceParams sp;
    auto r = fabrication::slice({{"cube", test::box({0, 0, 0}, {10, 10, 4})}}, pr, pla(), sp);
    INFO(name);
    REQUIRE(r);
    CHECK(r->gcode.find('{') == std::string::npos);
    CHECK(r->gcode.find(";FLAVOR:Marlin") != std::string::npos);
  }
}

TEST_CASE("configs/slicer.json holds exactly the built-in defaults", "[fabrication][config]") {
  auto j = core::read_json_file(std::string(MOLDCELL_SOURCE_DIR) + "/configs/slicer.json");
  REQUIRE(j);
  auto params = core::read_config<SliceParams>(*j, "slicer.json");
  REQUIRE(params);
  CHECK(core::to_json(*params) == core::to_json(SliceParams{}));
  CHECK(j->size() == core::to_json(SliceParams{}).size());
  auto bad = *j;
  bad["infill_paterns"] = "grid";
  CHECK(!core::read_config<SliceParams>(bad, "slicer.json"));
}

TEST_CASE("settings change the G-code the way they say", "[fabrication][slicer][settings]") {
  const auto pr = printer();
  const core::Mesh part = test::box({0, 0, 0}, {20, 20, 6});
  SliceParams base;
  const auto plain = slice_checked({{"p", part}}, base, pr);
  auto first_layer_length = [](const test::ParsedGcode& g, std::string_view role) {
    double len = 0;
    for (const auto& s : g.layers.at(0).segments)
      if (g.role_name(s) == role) len += std::hypot(s.x1 - s.x0, s.y1 - s.y0);
    return len;
  };
  SECTION("a brim adds loops around the part on the first layer only") {
    SliceParams sp = base;
    sp.brim_width_mm = 5;
    const auto b = slice_checked({{"p", part}}, sp, pr);
    // About 11 loops of ~80 mm more than the single skirt loop.
    CHECK(first_layer_length(b.parsed, "Skirt/Brim") > first_layer_length(plain.parsed, "Skirt/Brim") + 600);
    for (std::size_t l = 1; l < b.parsed.layers.size(); ++l)
      for (const auto& s : b.parsed.layers[l].segments) CHECK(b.parsed.role_name(s) != "Skirt/Brim");
  }
  SECTION("z-hop lifts the nozzle on retracted travel") {
    SliceParams sp = base;
    sp.retract_lift_mm = 0.35;
    const auto z = slice_checked({{"p", part}}, sp, pr);
    CHECK(z.result.gcode.find("G1 Z.55") != std::string::npos);  // first layer 0.2 + 0.35
    CHECK(plain.result.gcode.find("G1 Z.55") == std::string::npos);
  }
  SECTION("external perimeters first prints the outer loop before the inner one") {
    SliceParams sp = base;
    sp.external_perimeters_first = true;
    const auto e = slice_checked({{"p", part}}, sp, pr);
    auto first_perimeter_role = [](const test::ParsedGcode& g, std::size_t layer) {
      for (const auto& s : g.layers.at(layer).segments) {
        const auto r = g.role_name(s);
        if (r == "External perimeter" || r == "Perimeter") return std::string(r);
      }
      return std::string();
    };
    CHECK(first_perimeter_role(e.parsed, 5) == "External perimeter");
    CHECK(first_perimeter_role(plain.parsed, 5) == "Perimeter");
  }
  SECTION("every infill pattern fills the sparse layers with about the same plastic") {
    double grid_e = 0;
    for (const char* pattern : {"grid", "rectilinear", "gyroid"}) {
      SliceParams sp = base;
      sp.infill_pattern = pattern;
      const auto g = slice_checked({{"p", part}}, sp, pr);
      double e = 0;
      for (const auto& l : g.parsed.layers)
        for (const auto& s : l.segments) e += g.parsed.role_name(s) == "Internal infill" ? s.e_mm : 0;
      INFO(pattern << ": " << e << " mm of filament in sparse infill");
      CHECK(e > 0);
      if (grid_e == 0) grid_e = e;
      CHECK(e == Approx(grid_e).epsilon(0.35));
    }
  }
  SECTION("seam rear starts the external loops at the back") {
    SliceParams sp = base;
    sp.seam_position = "rear";
    const auto r = slice_checked({{"p", part}}, sp, pr);
    const double back = r.result.parts.at(0).bbox.max.y;
    for (std::size_t l = 1; l < r.parsed.layers.size(); ++l)
      for (const auto& s : r.parsed.layers[l].segments)
        if (r.parsed.role_name(s) == "External perimeter") {
          CHECK(s.y0 > back - 1.0);  // the loop's first segment starts at the rear edge
          break;
        }
  }
}
