// `moldcell slice` through the real command line: real models, the exit codes, and a program
// streamed through `moldcell print --sim` whose print record must match the G-code.

#include <catch2/catch.hpp>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <set>
#include <sstream>

#include <sys/stat.h>
#include <unistd.h>

#include <nlohmann/json.hpp>

#include <moldcell/core/mesh_io.hpp>

#include "gcode_check.hpp"
#include "test_meshes.hpp"

#include "../devices/temp_dir.hpp"

using namespace moldcell;
namespace fs = std::filesystem;

namespace {

using test::slurp;
using test::TempDir;

struct Run {
  int exit_code = -1;
  std::string out, err;
};

Run run_cli(const TempDir& dir, const std::string& args, const std::string& env = "") {
  const auto out = dir.path / "stdout", err = dir.path / "stderr";
  const std::string cmd = "timeout 600 " + (env.empty() ? std::string() : "env " + env + " ") +
                          std::string(MOLDCELL_BINARY) + " " + args + " >" + out.string() + " 2>" +
                          err.string() + " </dev/null";
  const int status = std::system(cmd.c_str());
  Run r;
  r.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  r.out = slurp(out);
  r.err = slurp(err);
  return r;
}

std::string src(const std::string& rel) {
  return std::string(MOLDCELL_SOURCE_DIR) + "/" + rel;
}
std::string model(const std::string& rel) {
  return std::string(MOLDCELL_MODELS_DIR) + "/" + rel;
}

test::GcodeCheckParams mk3s_check() {
  test::GcodeCheckParams c;
  c.bed_x_mm = 250;
  c.bed_y_mm = 210;
  c.max_z_mm = 210;
  c.min_extrude_temp_c = 175;
  return c;
}

}  // namespace

TEST_CASE("moldcell slice writes G-code for real models that passes the parse-back rules",
          "[fabrication][cli][slow]") {
  TempDir dir;
  for (const char* m : {"real/stl/bunny.stl", "procedural/bowl_thin_wall.stl", "procedural/torus.stl"}) {
    const auto out = dir.path / "part.gcode";
    const auto r =
        run_cli(dir, "slice " + model(m) + " --printer " + src("configs/printers/prusa_mk3s.json") +
                         " --material " + src("configs/materials/pla.json") + " -o " + out.string());
    INFO(m << ": " << r.err);
    REQUIRE(r.exit_code == 0);
    const auto g = test::parse_gcode(slurp(out));
    const auto problems = test::check_gcode(g, mk3s_check());
    for (const auto& p : problems) UNSCOPED_INFO(p);
    CHECK(problems.empty());
    CHECK(test::layer_count(g) > 10);
    // No temporary is left beside the output.
    std::size_t files = 0;
    for (const auto& e : fs::directory_iterator(dir.path)) files += e.path().extension() == ".gcode" ? 1 : 0;
    CHECK(files == 1);
  }
}

TEST_CASE("a small part streams through the simulated printer and extrudes what the header claims",
          "[fabrication][cli][sim]") {
  TempDir dir;
  const auto stl = dir.path / "cube.stl";
  REQUIRE(core::write_mesh(test::box({0, 0, 0}, {12, 12, 3}), stl));
  const auto gcode = dir.path / "cube.gcode";
  const std::string ender = src("configs/printers/creality_ender3.json");
  auto r = run_cli(dir, "slice " + stl.string() + " --printer " + ender + " --material " +
                            src("configs/materials/pla.json") + " -o " + gcode.string());
  INFO(r.err);
  REQUIRE(r.exit_code == 0);
  const auto g = test::parse_gcode(slurp(gcode));
  REQUIRE(g.filament_used_mm);
  const auto record = dir.path / "record.jsonl";
  r = run_cli(dir, "print " + gcode.string() + " --sim --profile " + ender +
                       " --sim-time-scale 2000 --sim-unpaced --sim-record " + record.string());
  INFO(r.out << r.err);
  REQUIRE(r.exit_code == 0);
  // The record's last line is the summary.
  std::ifstream in(record);
  std::string line, last;
  std::size_t commands = 0;
  while (std::getline(in, line)) {
    if (line.rfind("{\"cmd\"", 0) == 0) ++commands;
    if (!line.empty()) last = line;
  }
  const auto summary = nlohmann::json::parse(last).at("summary");
  CHECK(summary.at("clamped_moves").get<std::uint64_t>() == 0);
  // Stock Marlin builds leave CANCEL_OBJECTS out, and so does the simulator: the M486 object
  // labels are the only commands of ours it may not know (it ignores them).
  std::size_t labels = 0;
  for (const auto& l : g.object_labels) labels += l.letter == 'S' || l.letter == 'T' ? 1 : 0;
  CHECK(labels >= 3);
  CHECK(summary.at("unknown_commands").get<std::uint64_t>() == labels);
  CHECK(summary.at("cold_extrusions_prevented").get<std::uint64_t>() == 0);
  CHECK(summary.at("filament_mm").get<double>() == Approx(g.filament_used_mm->value).epsilon(0.005));
  // The simulator counts every height filament went down at: the layers, and the start
  // G-code's purge line where it lies at a height of its own.
  std::set<long> heights;
  for (const auto& l : g.layers) heights.insert(std::lround(*l.z_tag_mm * 1000));
  for (const auto& s : g.preamble_segments) heights.insert(std::lround(s.z * 1000));
  CHECK(summary.at("layer_count").get<int>() == static_cast<int>(heights.size()));
  CHECK(commands > 100);
}

TEST_CASE("moldcell slice refuses bad input at once with exit 2", "[fabrication][cli][errors]") {
  TempDir dir;
  const auto stl = dir.path / "cube.stl";
  REQUIRE(core::write_mesh(test::box({0, 0, 0}, {10, 10, 10}), stl));
  const auto out = (dir.path / "out.gcode").string();
  SECTION("an open mesh and a self-intersecting one point at moldcell repair") {
    for (const char* bad : {"bad/open_hole.stl", "bad/self_intersecting_single_shell.stl"}) {
      const auto r = run_cli(dir, "slice " + model(bad) + " -o " + out);
      INFO(bad << ": " << r.err);
      CHECK(r.exit_code == 2);
      CHECK(r.err.find("moldcell repair") != std::string::npos);
    }
  }
  SECTION("the output is a folder") {
    const auto r = run_cli(dir, "slice " + stl.string() + " -o " + dir.path.string());
    CHECK(r.exit_code == 2);
    CHECK(r.err.find("folder") != std::string::npos);
  }
  SECTION("the output's folder is missing") {
    const auto r = run_cli(dir, "slice " + stl.string() + " -o " + (dir.path / "nope" / "x.gcode").string());
    CHECK(r.exit_code == 2);
    CHECK(r.err.find("does not exist") != std::string::npos);
  }
  SECTION("a FIFO as the part") {
    const auto fifo = dir.path / "fifo.stl";
    REQUIRE(::mkfifo(fifo.c_str(), 0644) == 0);
    const auto r = run_cli(dir, "slice " + fifo.string() + " -o " + out);
    CHECK(r.exit_code == 2);
    CHECK(r.err.find("not a regular file") != std::string::npos);
  }
  SECTION("an unknown config key") {
    const auto cfg = dir.path / "bad.json";
    std::ofstream(cfg) << R"({"layer_height_mm": 0.2, "perimiters": 3})";
    const auto r = run_cli(dir, "slice " + stl.string() + " --config " + cfg.string() + " -o " + out);
    CHECK(r.exit_code == 2);
    CHECK(r.err.find("perimiters") != std::string::npos);
  }
  SECTION("an out-of-range setting") {
    const auto cfg = dir.path / "bad.json";
    std::ofstream(cfg) << R"({"infill_density_percent": 150})";
    const auto r = run_cli(dir, "slice " + stl.string() + " --config " + cfg.string() + " -o " + out);
    CHECK(r.exit_code == 2);
    CHECK(r.err.find("infill_density_percent") != std::string::npos);
  }
  SECTION("a casting material instead of a filament") {
    const auto r = run_cli(dir, "slice " + stl.string() + " --material " +
                                    src("configs/materials/silicone_platinum_25a.json") + " -o " + out);
    CHECK(r.exit_code == 2);
  }
  SECTION("a part too large for the bed") {
    const auto big = dir.path / "big.stl";
    REQUIRE(core::write_mesh(test::box({0, 0, 0}, {400, 400, 400}), big));
    const auto r = run_cli(dir, "slice " + big.string() + " --printer " +
                                    src("configs/printers/prusa_mk3s.json") + " -o " + out);
    CHECK(r.exit_code == 2);
    CHECK(r.err.find("big") != std::string::npos);
  }
  SECTION("a missing prusa-slicer is named") {
    const auto r =
        run_cli(dir, "slice " + stl.string() + " --engine prusaslicer -o " + out, "PATH=/nonexistent");
    CHECK(r.exit_code == 2);
    CHECK(r.err.find("prusa-slicer is not installed") != std::string::npos);
  }
  CHECK(!fs::exists(out));
}
