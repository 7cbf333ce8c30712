// The one config reader: defaults, bounds, unknown keys (all named), and every shipped config loads.

#include <catch2/catch.hpp>
#include <fstream>

#include <sys/stat.h>

#include <moldcell/core/profiles.hpp>
#include <moldcell/core/repair.hpp>

using namespace moldcell;

TEST_CASE("defaults apply and values overlay them", "[config]") {
  auto p = core::read_config<core::PrinterProfile>(nlohmann::json{{"bed_x_mm", 300}, {"name", "Big"}},
                                                   "test.json");
  REQUIRE(p);
  CHECK(p->bed_x_mm == 300);
  CHECK(p->name == "Big");
  CHECK(p->bed_y_mm == core::PrinterProfile{}.bed_y_mm);
}

TEST_CASE("every unknown key is named, with bound and type errors, in one message", "[config]") {
  auto p = core::read_config<core::PrinterProfile>(
      nlohmann::json{
          {"bed_x_mmm", 1}, {"nozle", 0.4}, {"bed_y_mm", -5}, {"baud", "fast"}, {"firmware", "klipper"}},
      "printer.json");
  REQUIRE_FALSE(p);
  CHECK(p.error().code == core::ErrorCode::Config);
  const auto& m = p.error().message;
  CHECK_THAT(m, Catch::StartsWith("printer.json: "));
  CHECK_THAT(m, Catch::Contains("bed_x_mmm") && Catch::Contains("nozle"));
  CHECK_THAT(m, Catch::Contains("\"bed_y_mm\" = -5 is out of range: expected a number in [10, 2000]"));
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
    if (std::holds_alternative<core::FilamentProfile>(*m))
      ++filaments;
    else
      ++casting;
  }
  CHECK(printers >= 3);
  CHECK(filaments >= 2);
  CHECK(casting >= 2);
  CHECK(core::load_config<core::RepairParams>(configs / "repair.json"));
  // The shipped repair.json spells out exactly the defaults.
  CHECK(core::read_json_file(configs / "repair.json").value() == core::to_json(core::RepairParams{}));
}

namespace {

struct ConfigFile {
  std::filesystem::path path;
  explicit ConfigFile(const std::string& text, const char* name = "moldcell_test_config.json")
      : path(std::filesystem::temp_directory_path() / name) {
    std::ofstream(path) << text;
  }
  ~ConfigFile() { std::filesystem::remove(path); }
};

}  // namespace

TEST_CASE("a config path that is a folder or a FIFO is named, never opened", "[config]") {
  const auto folder = std::filesystem::temp_directory_path();
  auto r = core::load_printer_profile(folder);
  REQUIRE_FALSE(r);
  CHECK_THAT(r.error().message, Catch::Contains(folder.string() + ": is a folder"));
  CHECK_THAT(r.error().message, !Catch::Contains("basic_filebuf"));
  const auto fifo = std::filesystem::temp_directory_path() / "moldcell_config_fifo.json";
  std::filesystem::remove(fifo);
  REQUIRE(::mkfifo(fifo.c_str(), 0644) == 0);
  auto f = core::load_printer_profile(fifo);  // would block forever if it opened the FIFO
  std::filesystem::remove(fifo);
  REQUIRE_FALSE(f);
  CHECK_THAT(f.error().message, Catch::Contains("FIFO"));
}

TEST_CASE("a key repeated in one object is an error, at any depth", "[config]") {
  ConfigFile top(R"({"bed_x_mm": 200, "bed_x_mm": 250})");
  auto r = core::load_printer_profile(top.path);
  REQUIRE_FALSE(r);
  CHECK(r.error().code == core::ErrorCode::Config);
  CHECK_THAT(r.error().message,
             Catch::Contains(top.path.string()) && Catch::Contains("\"bed_x_mm\" appears twice"));
  ConfigFile nested(R"({"directions": {"refine": true, "refine": false}, "volume": {"refine": 1}})");
  auto n = core::read_json_file(nested.path);
  REQUIRE_FALSE(n);
  CHECK_THAT(n.error().message, Catch::Contains("\"refine\" appears twice"));
  // The same key in two different objects is no repeat.
  ConfigFile apart(R"({"a": {"k": 1}, "b": {"k": 2}, "c": [{"k": 1}, {"k": 2}]})");
  CHECK(core::read_json_file(apart.path));
}

TEST_CASE("syntax errors give the line and column, not the library's tag", "[config]") {
  ConfigFile bad("{\n  \"bed_x_mm\": 200,\n  oops\n}");
  auto r = core::read_json_file(bad.path);
  REQUIRE_FALSE(r);
  CHECK_THAT(r.error().message, Catch::StartsWith(bad.path.string() + ": not valid JSON: line 3, column"));
  CHECK_THAT(r.error().message, !Catch::Contains("json.exception"));
}

TEST_CASE("whole numbers may be written 5.0, and a huge one is out of range", "[config]") {
  auto ok = core::read_config<core::PrinterProfile>(nlohmann::json::parse(R"({"baud": 250000.0})"), "p.json");
  REQUIRE(ok);
  CHECK(ok->baud == 250000);
  auto huge = core::read_config<core::PrinterProfile>(nlohmann::json::parse(R"({"baud": 1e300})"), "p.json");
  REQUIRE_FALSE(huge);
  CHECK_THAT(huge.error().message,
             Catch::Contains("\"baud\" = 1e+300 is out of range: expected a whole number in "
                             "[1200, 4000000]"));
  auto frac = core::read_config<core::PrinterProfile>(nlohmann::json::parse(R"({"baud": 2400.5})"), "p.json");
  REQUIRE_FALSE(frac);
  CHECK_THAT(frac.error().message, Catch::Contains("\"baud\" = 2400.5 must be a whole number"));
  // A number far beyond int is out of range, never wrapped into one.
  auto big = core::read_config<core::FilamentProfile>(
      nlohmann::json::parse(R"({"fan_disable_first_layers": 3e9})"), "f.json");
  REQUIRE_FALSE(big);
  CHECK_THAT(big.error().message, Catch::Contains("out of range"));
}

TEST_CASE("a wrong type names the key, what was expected and what was given", "[config]") {
  auto r = core::read_config<core::PrinterProfile>(
      nlohmann::json::parse(R"({"name": 5, "bed_x_mm": "wide", "m73_progress": 1, "firmware": null})"),
      "p.json");
  REQUIRE_FALSE(r);
  const auto& m = r.error().message;
  CHECK_THAT(m, Catch::Contains("\"name\" must be a string, not a number"));
  CHECK_THAT(m, Catch::Contains("\"bed_x_mm\" must be a number in [10, 2000], not a string"));
  CHECK_THAT(m, Catch::Contains("\"m73_progress\" must be true or false, not a number"));
  CHECK_THAT(m, Catch::Contains(
                    "\"firmware\" must be one of \"marlin\", \"repetier\", \"reprapfirmware\", not null"));
  CHECK(m.find('\n') == std::string::npos);
}

TEST_CASE("values that contradict each other are refused where the config is read", "[config]") {
  auto r = core::read_config<core::PrinterProfile>(
      nlohmann::json::parse(R"({"max_hotend_temp_c": 180, "min_extrude_temp_c": 190})"), "p.json");
  REQUIRE_FALSE(r);
  CHECK_THAT(r.error().message,
             Catch::Contains("\"min_extrude_temp_c\" must be below \"max_hotend_temp_c\" (180)"));
  // A bad value is reported once, by its own bound, not again by the check that uses it.
  auto once = core::read_config<core::PrinterProfile>(nlohmann::json::parse(R"({"min_extrude_temp_c": 900})"),
                                                      "p.json");
  REQUIRE_FALSE(once);
  CHECK(once.error().message.find("min_extrude_temp_c") == once.error().message.rfind("min_extrude_temp_c"));
}
