// The one config reader: defaults, bounds, unknown keys (all named), and every shipped config loads.

#include <catch2/catch.hpp>
#include <fstream>

#include <moldcell/core/profiles.hpp>
#include <moldcell/core/repair.hpp>

using namespace moldcell;

TEST_CASE("defaults apply and values overlay them", "[config]") {
  auto p = core::read_config<core::PrinterProfile>(nlohmann::json{{"bed_x_mm", 300}, {"name", "Big"}}, "test.json");
  REQUIRE(p);
  CHECK(p->bed_x_mm == 300);
  CHECK(p->name == "Big");
  CHECK(p->bed_y_mm == core::PrinterProfile{}.bed_y_mm);
}

TEST_CASE("every unknown key is named, with bound and type errors, in one message", "[config]") {
  auto p = core::read_config<core::PrinterProfile>(
      nlohmann::json{{"bed_x_mmm", 1}, {"nozle", 0.4}, {"bed_y_mm", -5}, {"baud", "fast"}, {"firmware", "klipper"}},
      "printer.json");
  REQUIRE_FALSE(p);
  CHECK(p.error().code == core::ErrorCode::Config);
  const auto& m = p.error().message;
  CHECK_THAT(m, Catch::StartsWith("printer.json: "));
  CHECK_THAT(m, Catch::Contains("bed_x_mmm") && Catch::Contains("nozle"));
  CHECK_THAT(m, Catch::Contains("\"bed_y_mm\" = -5 is outside"));
  CHECK_THAT(m, Catch::Contains("\"baud\" must be a whole number"));
  CHECK_THAT(m, Catch::Contains("\"firmware\" = \"klipper\" is not one of marlin, repetier, reprapfirmware"));
}

TEST_CASE("a config that is not an object, or not JSON, is refused", "[config]") {
  CHECK_FALSE(core::read_config<core::RepairParams>(nlohmann::json::array(), "x"));
  const auto path = std::filesystem::temp_directory_path() / "moldcell_bad_config.json";
  { std::ofstream(path) << "{ \"voxel_size_rel\": 0.01, }"; }
  auto r = core::load_config<core::RepairParams>(path);
  std::filesystem::remove(path);
  REQUIRE_FALSE(r);
  CHECK(r.error().code == core::ErrorCode::Config);
  CHECK_THAT(r.error().message, Catch::Contains("not valid JSON"));
}

TEST_CASE("the resolved config round-trips through JSON", "[config]") {
  core::RepairParams p;
  p.voxel_size_rel = 0.004;
  p.fill_internal_voids = false;
  const auto j = core::to_json(p);
  auto back = core::read_config<core::RepairParams>(j, "resolved");
  REQUIRE(back);
  CHECK(back->voxel_size_rel == 0.004);
  CHECK_FALSE(back->fill_internal_voids);
  CHECK(j.size() == 8);
}

TEST_CASE("every shipped printer, material and repair config loads", "[config]") {
  const std::filesystem::path configs = std::filesystem::path(MOLDCELL_SOURCE_DIR) / "configs";
  int printers = 0, filaments = 0, casting = 0;
  for (const auto& e : std::filesystem::directory_iterator(configs / "printers")) {
    INFO(e.path());
    auto p = core::load_printer_profile(e.path());
    REQUIRE(p);
    CHECK(p->bed_x_mm > 100);
    ++printers;
  }
  for (const auto& e : std::filesystem::directory_iterator(configs / "materials")) {
    INFO(e.path());
    auto m = core::load_material_profile(e.path());
    REQUIRE(m);
    if (std::holds_alternative<core::FilamentProfile>(*m)) ++filaments;
    else ++casting;
  }
  CHECK(printers >= 3);
  CHECK(filaments >= 2);
  CHECK(casting >= 2);
  CHECK(core::load_config<core::RepairParams>(configs / "repair.json"));
  // The shipped repair.json spells out exactly the defaults.
  CHECK(core::read_json_file(configs / "repair.json").value() == core::to_json(core::RepairParams{}));
}
