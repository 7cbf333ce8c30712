// The casting sheet (issue 11) on a real plan: the torus planned once with the tests' coarse
// layout and its four printed parts sliced once (kept in the build tree and reused while the
// moldcell binary is unchanged), then the sheet's figures against plan.json and the G-code read
// independently here, its pictures decoded with libpng, its HTML's data URIs decoded, and the
// HTML rendered by headless Chromium (the acceptance test: no console errors, every image loads,
// the screenshot shows the pictures).

#include <catch2/catch.hpp>

#include <png.h>

#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <functional>
#include <set>
#include <sstream>
#include <string>
#include <vector>

#include <fcntl.h>
#include <sys/file.h>
#include <sys/stat.h>
#include <unistd.h>

#include <nlohmann/json.hpp>

#include <moldcell/core/config.hpp>
#include <moldcell/core/profiles.hpp>
#include <moldcell/fabrication/casting_sheet.hpp>

#include "../devices/temp_dir.hpp"

using namespace moldcell;
namespace fs = std::filesystem;
using nlohmann::json;

namespace {

using test::slurp;
using test::TempDir;

int run(const std::string& cmd) {
  const int status = std::system(cmd.c_str());
  return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}

// The torus planned with the coarse layout of tests/planner (planner_fixtures.hpp coarse_params,
// solids at 0.5 mm voxels) and its printed parts sliced with the default printer, made once: an
// flock keeps parallel test processes from making it twice, and it is remade when the moldcell
// binary is newer than it.
struct Fixture {
  fs::path plan, gcode;
};

const Fixture& torus() {
  static const Fixture f = [] {
    const fs::path dir = MOLDCELL_SHEET_FIXTURE_DIR;
    fs::create_directories(dir);
    const int lock = ::open((dir / "lock").c_str(), O_CREAT | O_RDWR, 0644);
    REQUIRE(lock >= 0);
    REQUIRE(::flock(lock, LOCK_EX) == 0);
    Fixture fx{dir / "torus_plan", dir / "torus_gcode"};
    const fs::path done = dir / "done";
    std::error_code ec;
    const bool fresh =
        fs::exists(done, ec) && fs::last_write_time(done, ec) > fs::last_write_time(MOLDCELL_BINARY, ec);
    if (!fresh) {
      fs::remove(done, ec);
      fs::remove_all(fx.plan, ec);
      fs::remove_all(fx.gcode, ec);
      fs::create_directories(fx.gcode);
      std::ofstream(dir / "coarse.json") << R"({
  "analysis": {"target_edge_rel": 0.03},
  "volume": {"lattice_edge_factor": 4},
  "directions": {"direction_samples": 64, "visibility_samples": 3000},
  "compare_unweighted": false,
  "solids": {"voxel_mm": 0.5}
})";
      const std::string bin = MOLDCELL_BINARY;
      const std::string log = " >" + (dir / "log.txt").string() + " 2>&1 </dev/null";
      REQUIRE(run("timeout 900 " + bin + " plan " + std::string(MOLDCELL_MODELS_DIR) +
                  "/procedural/torus.stl --config " + (dir / "coarse.json").string() + " -o " +
                  fx.plan.string() + log) == 0);
      for (const char* part : {"shell_1", "shell_2", "metamold_1", "metamold_2"})
        REQUIRE(run("timeout 900 " + bin + " slice " + (fx.plan / (std::string(part) + ".stl")).string() +
                    " -o " + (fx.gcode / (std::string(part) + ".gcode")).string() + log) == 0);
      std::ofstream(done) << "ok\n";
    }
    ::flock(lock, LOCK_UN);
    ::close(lock);
    return fx;
  }();
  return f;
}

// A PNG decoded with libpng (independently of the encoder in core/render), as 8-bit RGB.
struct Decoded {
  bool ok = false;
  int width = 0, height = 0;
  std::vector<std::uint8_t> rgb;
};

Decoded decode_png(const std::string& bytes) {
  Decoded d;
  png_image image{};
  image.version = PNG_IMAGE_VERSION;
  if (!png_image_begin_read_from_memory(&image, bytes.data(), bytes.size())) return d;
  image.format = PNG_FORMAT_RGB;
  d.rgb.resize(PNG_IMAGE_SIZE(image));
  if (!png_image_finish_read(&image, nullptr, d.rgb.data(), 0, nullptr)) {
    png_image_free(&image);
    return d;
  }
  d.ok = true;
  d.width = static_cast<int>(image.width);
  d.height = static_cast<int>(image.height);
  return d;
}

struct PixelStats {
  double non_background = 0;  // fraction of pixels differing from the top-left one
  std::size_t colours = 0;    // distinct colours
};

PixelStats pixel_stats(const Decoded& d) {
  PixelStats s;
  std::set<std::uint32_t> colours;
  std::size_t differ = 0;
  const std::size_t n = static_cast<std::size_t>(d.width) * d.height;
  for (std::size_t i = 0; i < n; ++i) {
    const std::uint8_t* p = &d.rgb[i * 3];
    colours.insert((std::uint32_t(p[0]) << 16) | (std::uint32_t(p[1]) << 8) | p[2]);
    differ += p[0] != d.rgb[0] || p[1] != d.rgb[1] || p[2] != d.rgb[2];
  }
  s.non_background = n ? double(differ) / n : 0;
  s.colours = colours.size();
  return s;
}

std::string base64_decode(const std::string& in, bool& ok) {
  auto value = [](char c) -> int {
    if (c >= 'A' && c <= 'Z') return c - 'A';
    if (c >= 'a' && c <= 'z') return c - 'a' + 26;
    if (c >= '0' && c <= '9') return c - '0' + 52;
    if (c == '+') return 62;
    if (c == '/') return 63;
    return -1;
  };
  ok = in.size() % 4 == 0;
  std::string out;
  for (std::size_t i = 0; ok && i < in.size(); i += 4) {
    int v[4];
    for (int k = 0; k < 4; ++k) {
      v[k] = in[i + k] == '=' && i + 4 == in.size() && k >= 2 ? 0 : value(in[i + k]);
      if (v[k] < 0) ok = false;
    }
    if (!ok) break;
    const std::uint32_t n = (v[0] << 18) | (v[1] << 12) | (v[2] << 6) | v[3];
    out += char(n >> 16);
    if (in[i + 2] != '=') out += char((n >> 8) & 255);
    if (in[i + 3] != '=') out += char(n & 255);
  }
  return out;
}

// The ;TIME: and ;Filament used: of a G-code file, read here without the sheet's reader.
std::pair<double, double> gcode_header(const fs::path& file) {
  std::ifstream in(file);
  std::string line;
  double time_s = -1, filament_m = -1;
  for (int i = 0; i < 50 && std::getline(in, line); ++i) {
    if (line.rfind(";TIME:", 0) == 0) time_s = std::stod(line.substr(6));
    if (line.rfind(";Filament used:", 0) == 0) filament_m = std::stod(line.substr(15));
  }
  return {time_s, filament_m};
}

const json* step(const json& sheet, const std::string& id) {
  for (const auto& s : sheet["steps"])
    if (s["id"] == id) return &s;
  return nullptr;
}

double quantity(const json& sheet, const std::string& key) {
  for (const auto& s : sheet["steps"])
    for (const auto& q : s["quantities"])
      if (q["key"] == key) return q["value"].get<double>();
  FAIL("no quantity " << key << " on the sheet");
  return 0;
}

std::string chromium() {
  for (const char* p : {"/usr/bin/chromium", "/usr/bin/chromium-browser", "/usr/bin/google-chrome"})
    if (fs::exists(p)) return p;
  return {};
}

}  // namespace

TEST_CASE("casting sheet rejects a missing plan, a plan without the mold stage and a bad width",
          "[casting_sheet]") {
  TempDir t;
  auto r = fabrication::write_casting_sheet(t.path / "nowhere", {}, t.path / "out");
  REQUIRE_FALSE(r);
  CHECK(r.error().code == core::ErrorCode::FileNotFound);

  std::ofstream(t.path / "plan.json") << R"({"model": "m.stl", "counts": {}})";
  r = fabrication::write_casting_sheet(t.path, {}, t.path / "out");
  REQUIRE_FALSE(r);
  CHECK(r.error().code == core::ErrorCode::Parse);
  CHECK(r.error().message.find("no mold stage") != std::string::npos);

  fabrication::CastingSheetParams p;
  p.picture_width = 100;
  r = fabrication::write_casting_sheet(t.path, {}, t.path / "out", p);
  REQUIRE_FALSE(r);
  CHECK(r.error().code == core::ErrorCode::InvalidArgument);
  CHECK_FALSE(fs::exists(t.path / "out"));
}

TEST_CASE("casting sheet quantities equal the plan volumes and the G-code filament",
          "[casting_sheet][slow]") {
  const Fixture& fx = torus();
  TempDir t;
  auto files = fabrication::write_casting_sheet(fx.plan, fx.gcode, t.path / "sheet");
  if (!files) FAIL(files.error().message);
  const json plan = json::parse(slurp(fx.plan / "plan.json"));
  const json sheet = json::parse(slurp(files->json));
  const json& mold = plan["mold"];

  // Silicone: each piece's volume, mass, A and B as plan.json gives them.
  REQUIRE(sheet["silicone"]["pieces"].size() == 2);
  for (int i = 0; i < 2; ++i) {
    const json& p = mold["silicone_pieces"][i];
    const json& s = sheet["silicone"]["pieces"][i];
    const std::string k = "silicone_" + std::to_string(i + 1);
    CHECK(s["volume_ml"].get<double>() == p["volume_ml"].get<double>());
    CHECK(quantity(sheet, k + "_volume_ml") == p["volume_ml"].get<double>());
    CHECK(quantity(sheet, k + "_mass_g") == p["mass_g"].get<double>());
    CHECK(quantity(sheet, k + "_part_a_g") == p["part_a_g"].get<double>());
    CHECK(quantity(sheet, k + "_part_b_g") == p["part_b_g"].get<double>());
    CHECK(quantity(sheet, k + "_mix_a_g") + quantity(sheet, k + "_mix_b_g") ==
          Approx(p["mix_g"].get<double>()).epsilon(1e-12));
    CHECK(quantity(sheet, k + "_tilt_deg") == mold["pour"]["silicone"][i]["tilt_deg"].get<double>());
  }
  CHECK(quantity(sheet, "silicone_total_ml") == mold["quantities"]["silicone_total_ml"].get<double>());
  // Resin.
  const json& resin = mold["quantities"]["resin"];
  CHECK(quantity(sheet, "resin_volume_ml") == resin["volume_ml"].get<double>());
  CHECK(quantity(sheet, "resin_mass_g") == resin["mass_g"].get<double>());
  CHECK(quantity(sheet, "resin_part_a_g") == resin["part_a_g"].get<double>());
  CHECK(quantity(sheet, "resin_part_b_g") == resin["part_b_g"].get<double>());
  CHECK(quantity(sheet, "resin_tilt_deg") == mold["pour"]["resin"]["tilt_deg"].get<double>());
  CHECK(quantity(sheet, "cast_volume_ml") == mold["quantities"]["model_volume_ml"].get<double>());
  // Materials: `moldcell plan` without --silicone/--resin recorded the built-in profiles whole,
  // and the sheet's pot life and cure times are plan.json's, with no "see the data sheet".
  REQUIRE(plan.contains("materials"));
  CHECK(plan["materials"]["silicone"] == core::to_json(core::default_silicone()));
  CHECK(plan["materials"]["resin"] == core::to_json(core::default_resin()));
  const json& silicone_profile = plan["materials"]["silicone"];
  const json& resin_profile = plan["materials"]["resin"];
  CHECK(sheet["silicone"]["pot_life_min"].get<double>() == silicone_profile["pot_life_min"].get<double>());
  CHECK(quantity(sheet, "silicone_pot_life_min") == silicone_profile["pot_life_min"].get<double>());
  CHECK(quantity(sheet, "silicone_cure_time_min") == silicone_profile["cure_time_min"].get<double>());
  CHECK(sheet["resin"]["pot_life_min"].get<double>() == resin_profile["pot_life_min"].get<double>());
  CHECK(quantity(sheet, "resin_pot_life_min") == resin_profile["pot_life_min"].get<double>());
  CHECK(quantity(sheet, "resin_cure_time_min") == resin_profile["cure_time_min"].get<double>());
  CHECK(sheet["silicone"]["material_profile"] == silicone_profile);
  CHECK(sheet["resin"]["material_profile"] == resin_profile);
  CHECK(sheet["silicone"]["profile"] == "plan.json");
  CHECK(sheet["resin"]["profile"] == "plan.json");
  for (const auto& w : sheet["warnings"]) CHECK(w.get<std::string>().find("data sheet") == std::string::npos);
  for (const auto& w : files->warnings) CHECK(w.find("data sheet") == std::string::npos);
  for (const auto& s : sheet["steps"])
    for (const auto& w : s["warnings"]) CHECK(w.get<std::string>().find("not known") == std::string::npos);

  // Print list: every printed part of the plan, with the time and filament of its G-code header.
  std::vector<std::string> printed;
  for (const auto& p : mold["parts"])
    if (p["printed"].get<bool>()) printed.push_back(p["name"]);
  const json& list = sheet["print_list"];
  REQUIRE(list.size() == printed.size());
  double total_s = 0, total_m = 0;
  for (std::size_t i = 0; i < list.size(); ++i) {
    CHECK(list[i]["part"] == printed[i]);
    const auto [time_s, filament_m] = gcode_header(fx.gcode / (printed[i] + ".gcode"));
    REQUIRE(time_s > 0);
    REQUIRE(filament_m > 0);
    CHECK(list[i]["print_time_s"].get<double>() == time_s);
    CHECK(list[i]["filament_m"].get<double>() == filament_m);
    CHECK(list[i]["printer"] == "Generic Marlin printer");
    total_s += time_s;
    total_m += filament_m;
    for (const auto& p : mold["parts"])
      if (p["name"] == printed[i])
        CHECK(list[i]["volume_mm3"].get<double>() == p["volume_mm3"].get<double>());
  }
  CHECK(quantity(sheet, "print_time_s") == Approx(total_s));
  CHECK(quantity(sheet, "filament_m") == Approx(total_m));

  // Every step the issue names, numbered in order.
  std::vector<std::string> ids;
  for (const auto& s : sheet["steps"]) ids.push_back(s["id"]);
  const std::vector<std::string> expected{
      "print",           "container_1",   "container_2",       "silicone_mix",      "silicone_pour_1",
      "silicone_pour_2", "silicone_cure", "silicone_demold_1", "silicone_demold_2", "composite",
      "resin_mix",       "resin_pour",    "resin_cure",        "cast_demold"};
  CHECK(ids == expected);
  for (std::size_t i = 0; i < sheet["steps"].size(); ++i) CHECK(sheet["steps"][i]["number"] == i + 1);
  CHECK(files->steps == expected.size());
}

TEST_CASE("casting sheet pictures are valid non-blank PNGs and the HTML embeds each as a data URI",
          "[casting_sheet][slow]") {
  const Fixture& fx = torus();
  TempDir t;
  fabrication::CastingSheetParams params;
  params.picture_width = 400;
  auto files = fabrication::write_casting_sheet(fx.plan, fx.gcode, t.path / "sheet", params);
  if (!files) FAIL(files.error().message);
  REQUIRE(files->pictures.size() >= 10);
  std::set<std::string> png_files;
  for (const auto& p : files->pictures) {
    INFO(p.string());
    REQUIRE(p.parent_path() == t.path / "sheet");
    const std::string bytes = slurp(p);
    const Decoded d = decode_png(bytes);
    REQUIRE(d.ok);
    CHECK(d.width == 400);
    CHECK(d.height == 300);
    const PixelStats s = pixel_stats(d);
    CHECK(s.non_background > 0.05);
    CHECK(s.colours > 100);
    png_files.insert(bytes);
  }
  // Every picture differs from every other one.
  CHECK(png_files.size() == files->pictures.size());

  // HTML: every <img> is a PNG data URI that decodes to one of the pictures; nothing external.
  const std::string html = slurp(files->html);
  // (libstdc++'s std::regex recurses per character: it overflows the stack on a 100 kB data URI.)
  std::set<std::string> embedded;
  std::size_t images = 0;
  for (std::size_t at = html.find("<img"); at != std::string::npos; at = html.find("<img", at + 1)) {
    ++images;
    const std::size_t end = html.find('>', at);
    REQUIRE(end != std::string::npos);
    const std::string tag = html.substr(at, end - at);
    const std::size_t src = tag.find(" src=\"");
    REQUIRE(src != std::string::npos);
    const std::size_t close = tag.find('"', src + 6);
    REQUIRE(close != std::string::npos);
    const std::string uri = tag.substr(src + 6, close - src - 6);
    const std::string prefix = "data:image/png;base64,";
    REQUIRE(uri.rfind(prefix, 0) == 0);
    bool ok = false;
    const std::string bytes = base64_decode(uri.substr(prefix.size()), ok);
    REQUIRE(ok);
    REQUIRE(decode_png(bytes).ok);
    CHECK(png_files.count(bytes) == 1);
    embedded.insert(bytes);
  }
  CHECK(images == files->pictures.size());
  CHECK(embedded == png_files);
  CHECK(html.find("http://") == std::string::npos);
  CHECK(html.find("https://") == std::string::npos);
  CHECK(html.find("<link") == std::string::npos);
  CHECK(html.find("<script") == std::string::npos);
  CHECK(html.find("@media print") != std::string::npos);

  // Markdown: every picture linked, by the file name beside it.
  const std::string md = slurp(files->markdown);
  for (const auto& p : files->pictures)
    CHECK(md.find("](" + p.filename().string() + ")") != std::string::npos);
}

TEST_CASE("casting sheet without G-code lists the parts and says times come after slicing",
          "[casting_sheet][slow]") {
  const Fixture& fx = torus();
  TempDir t;
  fabrication::CastingSheetParams params;
  params.picture_width = 200;
  auto files = fabrication::write_casting_sheet(fx.plan, {}, t.path / "sheet", params);
  if (!files) FAIL(files.error().message);
  const json plan = json::parse(slurp(fx.plan / "plan.json"));
  const json sheet = json::parse(slurp(files->json));
  std::size_t printed = 0;
  for (const auto& p : plan["mold"]["parts"]) printed += p["printed"].get<bool>();
  REQUIRE(sheet["print_list"].size() == printed);
  for (const auto& p : sheet["print_list"]) {
    CHECK(p["gcode"].is_null());
    CHECK(p["volume_mm3"].get<double>() > 0);
    CHECK(p["print_size_mm"].size() == 3);
  }
  const json* print = step(sheet, "print");
  REQUIRE(print);
  bool says = false;
  for (const auto& s : (*print)["text"])
    says = says || s.get<std::string>().find("after slicing") != std::string::npos;
  CHECK(says);
  for (const auto& q : (*print)["quantities"]) CHECK(q["key"] != "print_time_s");
}

TEST_CASE("casting sheet takes pot life from a matching resin profile and refuses another material's",
          "[casting_sheet][slow]") {
  const Fixture& fx = torus();
  TempDir t;
  const json plan = json::parse(slurp(fx.plan / "plan.json"));
  const std::string resin_name = plan["mold"]["quantities"]["resin_material"];
  std::ofstream(t.path / "resin.json")
      << json{{"name", resin_name}, {"kind", "resin"},     {"density_g_cm3", 1.1},
              {"pot_life_min", 12}, {"cure_time_min", 75}, {"peak_exotherm_c", 60}}
             .dump();
  fabrication::CastingSheetParams params;
  params.picture_width = 200;
  params.resin_profile = t.path / "resin.json";
  auto files = fabrication::write_casting_sheet(fx.plan, {}, t.path / "sheet", params);
  if (!files) FAIL(files.error().message);
  const json sheet = json::parse(slurp(files->json));
  CHECK(quantity(sheet, "resin_pot_life_min") == 12);
  CHECK(quantity(sheet, "resin_cure_time_min") == 75);
  CHECK(sheet["resin"]["profile"] == (t.path / "resin.json").string());
  const json* mix = step(sheet, "resin_mix");
  REQUIRE(mix);
  CHECK((*mix)["warnings"].size() == 1);  // the exotherm
  // Its density and mix ratio (the reader's defaults, 1) are not the ones the masses were
  // computed with: the sheet says so.
  REQUIRE(plan["materials"]["resin"]["density_g_cm3"] != 1.1);
  std::size_t differ = 0;
  for (const auto& w : sheet["warnings"]) {
    const std::string text = w;
    if (text.find("differ from the resin profile") == std::string::npos) continue;
    ++differ;
    CHECK(text.find("density_g_cm3") != std::string::npos);
    CHECK(text.find("mix_ratio_a_per_b") != std::string::npos);
    CHECK(text.find("waste_percent") == std::string::npos);
  }
  CHECK(differ == 1);

  // The shipped silicone profile is the plan's built-in silicone: taken, with nothing to warn.
  params.resin_profile.clear();
  params.silicone_profile =
      std::string(MOLDCELL_SOURCE_DIR) + "/configs/materials/silicone_platinum_25a.json";
  auto same = fabrication::write_casting_sheet(fx.plan, {}, t.path / "sheet_same", params);
  if (!same) FAIL(same.error().message);
  const json same_sheet = json::parse(slurp(same->json));
  CHECK(same_sheet["silicone"]["profile"] == params.silicone_profile.string());
  CHECK(same_sheet["resin"]["profile"] == "plan.json");
  for (const auto& w : same->warnings) CHECK(w.find("differ from") == std::string::npos);

  // The shipped polyurethane is another material than the plan's resin: refused, nothing written.
  params.silicone_profile.clear();
  params.resin_profile = std::string(MOLDCELL_SOURCE_DIR) + "/configs/materials/polyurethane_resin.json";
  auto refused = fabrication::write_casting_sheet(fx.plan, {}, t.path / "sheet2", params);
  REQUIRE_FALSE(refused);
  CHECK(refused.error().code == core::ErrorCode::Config);
  CHECK(refused.error().message.find(resin_name) != std::string::npos);
  CHECK_FALSE(fs::exists(t.path / "sheet2"));
}

namespace {

// A copy of the fixture's plan folder whose plan.json is `plan` (the meshes linked, not copied).
fs::path plan_copy(const fs::path& from, const fs::path& to, const json& plan) {
  fs::create_directories(to);
  for (const auto& e : fs::directory_iterator(from))
    if (e.path().filename() != "plan.json") fs::create_symlink(e.path(), to / e.path().filename());
  std::ofstream(to / "plan.json") << plan.dump(2);
  return to;
}

}  // namespace

TEST_CASE("casting sheet takes every material figure from plan.json and refuses bad materials there",
          "[casting_sheet][slow]") {
  const Fixture& fx = torus();
  TempDir t;
  const json plan = json::parse(slurp(fx.plan / "plan.json"));
  REQUIRE(plan.contains("materials"));
  fabrication::CastingSheetParams params;
  params.picture_width = 200;

  // Figures no built-in profile has: the sheet can only have them from plan.json.
  json edited = plan;
  edited["materials"]["silicone"]["pot_life_min"] = 11;
  edited["materials"]["silicone"]["cure_time_min"] = 123;
  edited["materials"]["silicone"]["degas"] = false;
  edited["materials"]["resin"]["pot_life_min"] = 17;
  edited["materials"]["resin"]["cure_time_min"] = 95;
  edited["materials"]["resin"]["peak_exotherm_c"] = 0;
  auto files = fabrication::write_casting_sheet(plan_copy(fx.plan, t.path / "edited", edited), {},
                                                t.path / "sheet", params);
  if (!files) FAIL(files.error().message);
  json sheet = json::parse(slurp(files->json));
  CHECK(quantity(sheet, "silicone_pot_life_min") == 11);
  CHECK(quantity(sheet, "silicone_cure_time_min") == 123);
  CHECK(quantity(sheet, "resin_pot_life_min") == 17);
  CHECK(quantity(sheet, "resin_cure_time_min") == 95);
  CHECK(sheet["silicone"]["material_profile"] == edited["materials"]["silicone"]);
  CHECK(sheet["resin"]["material_profile"] == edited["materials"]["resin"]);
  const json* mix = step(sheet, "resin_mix");
  REQUIRE(mix);
  CHECK((*mix)["warnings"].empty());  // no exotherm given
  bool degas = false;
  for (const auto& s : (*step(sheet, "silicone_mix"))["text"])
    degas = degas || s.get<std::string>().find("Degas") != std::string::npos;
  CHECK_FALSE(degas);
  for (const auto& w : files->warnings) CHECK(w.find("data sheet") == std::string::npos);

  // A plan.json from before it carried its materials: the built-in ones are known by name, any
  // other material is said to be unknown.
  json older = plan;
  older.erase("materials");
  files = fabrication::write_casting_sheet(plan_copy(fx.plan, t.path / "older", older), {},
                                           t.path / "sheet_older", params);
  if (!files) FAIL(files.error().message);
  sheet = json::parse(slurp(files->json));
  CHECK(sheet["resin"]["profile"] == "built-in default");
  CHECK(quantity(sheet, "resin_pot_life_min") == core::default_resin().pot_life_min);
  older["mold"]["quantities"]["resin_material"] = "Some other resin";
  files = fabrication::write_casting_sheet(plan_copy(fx.plan, t.path / "other", older), {},
                                           t.path / "sheet_other", params);
  if (!files) FAIL(files.error().message);
  sheet = json::parse(slurp(files->json));
  CHECK(sheet["resin"]["pot_life_min"].is_null());
  CHECK(sheet["silicone"]["profile"] == "built-in default");
  std::size_t unknown = 0;
  for (const auto& w : files->warnings) unknown += w.find("Some other resin") != std::string::npos;
  CHECK(unknown == 1);

  // Bad materials in plan.json: one Parse error naming the key; nothing written.
  struct Bad {
    std::function<void(json&)> edit;
    std::string says;
  };
  const std::vector<Bad> bad{
      {[](json& p) { p["materials"] = 5; }, "materials must be an object"},
      {[](json& p) { p["materials"].erase("resin"); }, "materials.resin must be present"},
      {[](json& p) { p["materials"]["silicone"]["name"] = 5; }, "materials.silicone"},
      {[](json& p) { p["materials"]["silicone"]["pot_life_min"] = "long"; }, "pot_life_min"},
      {[](json& p) { p["materials"]["resin"]["colour"] = "red"; }, "colour"},
      {[](json& p) { p["materials"]["resin"]["kind"] = "silicone"; }, "materials.resin.kind"},
      {[](json& p) { p["materials"]["resin"]["name"] = "Another resin"; }, "mold.quantities.resin_material"},
  };
  for (std::size_t i = 0; i < bad.size(); ++i) {
    INFO(bad[i].says);
    json broken = plan;
    bad[i].edit(broken);
    const fs::path dir = t.path / ("bad" + std::to_string(i));
    auto r = fabrication::write_casting_sheet(plan_copy(fx.plan, dir, broken), {}, dir / "sheet", params);
    REQUIRE_FALSE(r);
    CHECK(r.error().code == core::ErrorCode::Parse);
    CHECK(r.error().message.find(bad[i].says) != std::string::npos);
    CHECK(r.error().message.find("plan.json") != std::string::npos);
    CHECK_FALSE(fs::exists(dir / "sheet"));
  }
}

TEST_CASE("casting sheet of the torus plan renders in headless Chromium", "[casting_sheet][slow]") {
  const std::string browser = chromium();
  if (browser.empty()) FAIL("chromium is not installed (scripts/install-deps installs it)");
  const Fixture& fx = torus();
  TempDir t;
  auto files = fabrication::write_casting_sheet(fx.plan, fx.gcode, t.path / "sheet");
  if (!files) FAIL(files.error().message);
  const std::string flags = " --headless --disable-gpu --no-sandbox --hide-scrollbars --user-data-dir=" +
                            (t.path / "profile").string() + " --enable-logging=stderr --v=0 ";

  // 1. A copy of the page with a probe first in <head>: it records script errors, console.error
  // calls and failed loads (error events of resources, captured), and after the load event writes
  // each image's natural size into the DOM that --dump-dom prints.
  std::string html = slurp(files->html);
  const std::string probe = R"(<script>
window.__errors = [];
window.addEventListener('error', function (e) {
  window.__errors.push(String(e.message || (e.target && (e.target.src || e.target.href)) || 'error'));
}, true);
var __ce = console.error;
console.error = function () {
  window.__errors.push(Array.prototype.join.call(arguments, ' '));
  __ce.apply(console, arguments);
};
window.addEventListener('load', function () {
  var r = {errors: window.__errors, images: [], height: document.documentElement.scrollHeight};
  for (var i = 0; i < document.images.length; ++i) {
    var im = document.images[i];
    r.images.push({w: im.naturalWidth, h: im.naturalHeight, complete: im.complete});
  }
  var p = document.createElement('pre');
  p.id = 'sheet-probe';
  p.textContent = JSON.stringify(r);
  document.body.appendChild(p);
});
</script>)";
  const auto head = html.find("<head>");
  REQUIRE(head != std::string::npos);
  html.insert(head + 6, probe);
  const fs::path probed = t.path / "sheet" / "probe.html";
  std::ofstream(probed) << html;
  const fs::path dom = t.path / "dom.html", dom_err = t.path / "dom.err";
  REQUIRE(run("timeout 180 " + browser + flags + "--virtual-time-budget=10000 --dump-dom file://" +
              probed.string() + " >" + dom.string() + " 2>" + dom_err.string() + " </dev/null") == 0);
  const std::string dumped = slurp(dom);
  const std::string open_tag = "<pre id=\"sheet-probe\">";
  const std::size_t from = dumped.find(open_tag);
  REQUIRE(from != std::string::npos);
  const std::size_t to = dumped.find("</pre>", from);
  REQUIRE(to != std::string::npos);
  std::string probe_json = dumped.substr(from + open_tag.size(), to - from - open_tag.size());
  for (auto [from, to] :
       {std::pair<std::string, std::string>{"&quot;", "\""}, {"&lt;", "<"}, {"&gt;", ">"}, {"&amp;", "&"}})
    for (std::size_t at; (at = probe_json.find(from)) != std::string::npos;)
      probe_json.replace(at, from.size(), to);
  const json result = json::parse(probe_json);
  CHECK(result["errors"].empty());
  INFO(result.dump());
  REQUIRE(result["images"].size() == files->pictures.size());
  for (const auto& im : result["images"]) {
    CHECK(im["complete"].get<bool>());
    CHECK(im["w"].get<int>() == 900);
    CHECK(im["h"].get<int>() == 675);
  }

  // 2. The page itself (no probe), screenshotted whole (at the height the probe measured): no
  // console message at all (the sheet has no scripts), and the screenshot is not blank and shows
  // the pictures' part colours.
  const int height = std::min(result["height"].get<int>(), 16000);
  REQUIRE(height > 3000);
  const fs::path shot = t.path / "shot.png", shot_err = t.path / "shot.err";
  REQUIRE(run("timeout 180 " + browser + flags + "--window-size=1000," + std::to_string(height) +
              " --screenshot=" + shot.string() + " file://" + files->html.string() + " >/dev/null 2>" +
              shot_err.string() + " </dev/null") == 0);
  const std::string log = slurp(shot_err);
  CHECK(log.find(":CONSOLE") == std::string::npos);
  const Decoded d = decode_png(slurp(shot));
  REQUIRE(d.ok);
  CHECK(d.width == 1000);
  CHECK(d.height == height);
  const PixelStats s = pixel_stats(d);
  CHECK(s.non_background > 0.05);
  CHECK(s.colours > 1000);
  // Shaded sand (shells), salmon (metamolds) and cyan (silicone) pixels come only from the
  // pictures: text is grey and black, links blue, warnings red on pink.
  std::size_t sand = 0, salmon = 0, cyan = 0;
  for (std::size_t i = 0; i < d.rgb.size(); i += 3) {
    const int r = d.rgb[i], g = d.rgb[i + 1], b = d.rgb[i + 2];
    sand += r > 120 && g > 100 && r - b > 50 && g - b > 35 && r >= g;
    salmon += r > g + 60 && r > b + 60 && g > 60;
    cyan += b > r + 60 && g > r + 50;
  }
  const double n = double(d.width) * d.height;
  CHECK(sand / n > 0.01);
  CHECK(salmon / n > 0.01);
  CHECK(cyan / n > 0.005);

  // 3. Printed to PDF: A4 pages (595.3 × 841.9 pt), the title page and at least one page a step
  // (each step starts a page).
  const fs::path pdf = t.path / "sheet.pdf";
  REQUIRE(run("timeout 180 " + browser + flags + "--no-pdf-header-footer --print-to-pdf=" + pdf.string() +
              " file://" + files->html.string() + " >/dev/null 2>&1 </dev/null") == 0);
  const std::string pdf_text = slurp(pdf);
  std::size_t pages = 0;
  const std::string box = "/MediaBox [0 0 ";
  for (std::size_t at = pdf_text.find(box); at != std::string::npos; at = pdf_text.find(box, at + 1)) {
    std::istringstream in(pdf_text.substr(at + box.size(), 40));
    double w = 0, h = 0;
    in >> w >> h;
    CHECK(w == Approx(595.3).margin(1));
    CHECK(h == Approx(841.9).margin(1));
    ++pages;
  }
  CHECK(pages >= files->steps + 1);
}

TEST_CASE("moldcell sheet writes the sheet and refuses a missing plan folder in one line",
          "[casting_sheet][slow]") {
  const Fixture& fx = torus();
  TempDir t;
  const std::string bin = MOLDCELL_BINARY;
  const fs::path out = t.path / "out", err = t.path / "err";
  REQUIRE(run(bin + " sheet " + fx.plan.string() + " --gcode " + fx.gcode.string() +
              " --width 300 --json -o " + (t.path / "sheet").string() + " >" + out.string() + " 2>" +
              err.string() + " </dev/null") == 0);
  const json summary = json::parse(slurp(out));
  CHECK(summary["steps"] == 14);
  CHECK(summary["pictures"].size() == 11);
  for (const char* f : {"casting_sheet.html", "casting_sheet.md", "casting_sheet.json"})
    CHECK(fs::is_regular_file(t.path / "sheet" / f));
  CHECK(slurp(err).empty());

  CHECK(run(bin + " sheet " + (t.path / "nowhere").string() + " -o " + (t.path / "x").string() + " >" +
            out.string() + " 2>" + err.string() + " </dev/null") == 2);
  const std::string e = slurp(err);
  CHECK(std::count(e.begin(), e.end(), '\n') == 1);
  CHECK(e.find("nowhere") != std::string::npos);
  CHECK_FALSE(fs::exists(t.path / "x"));
}
