// `moldcell run` end to end (issue 11's acceptance): a model in, the mold planned, its parts sliced
// and printed on simulated printers that run as processes of their own (`moldcell workcell sim`)
// with faults injected — line corruption, lost oks, a disconnect — and the results checked from
// the outside: each simulator's print record equals, command for command, the G-code of the parts
// it was given; the casting sheet's quantities equal the plan's volumes and the filament the
// G-code extrudes; a re-run reuses every stage; a run killed with SIGKILL mid-print resumes.
//
// Cost: the planner's coarse test layout at 0.5 mm voxels, and slice settings for speed (thick
// layers, one perimeter, sparse infill), so that each run streams a few tens of thousands of lines.

#include <catch2/catch.hpp>

#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <csignal>
#include <filesystem>
#include <fstream>
#include <map>
#include <regex>
#include <set>
#include <string>
#include <thread>
#include <vector>

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include <moldcell/devices/print_job.hpp>
#include <moldcell/devices/workcell.hpp>

#include "../devices/temp_dir.hpp"
#include "child_process.hpp"
#include "host_sim_rig.hpp"

namespace fs = std::filesystem;
using nlohmann::json;
using namespace moldcell;
using e2e::host_command;
using e2e::slurp;
using e2e::spawn;
using e2e::wait_exit;

namespace {

constexpr double kTimeScale = 2000;  // simulated s per wall s: motion never limits the stream

// The planner's coarse test layout (tests/planner/planner_fixtures.hpp) at 0.5 mm voxels, and
// slice settings that keep the programs short.
const char* kFastConfig = R"({
  "planner": {
    "analysis": {"target_edge_rel": 0.03},
    "volume": {"lattice_edge_factor": 4},
    "directions": {"direction_samples": 64, "visibility_samples": 3000},
    "compare_unweighted": false,
    "solids": {"voxel_mm": 0.5}
  },
  "slicer": {
    "layer_height_mm": 0.3, "first_layer_height_mm": 0.3, "perimeters": 1,
    "top_solid_layers": 1, "bottom_solid_layers": 1, "infill_density_percent": 4,
    "infill_pattern": "rectilinear", "support_material": false, "gap_fill": false,
    "thin_walls": false, "skirt_loops": 0, "progress_m73": false
  }
})";

fs::path model(const char* name) {
  return fs::path(MOLDCELL_MODELS_DIR) / "procedural" / name;
}

// Two simulated printers run apart from the controller, as in test_workcell_crash.cpp, so that
// they outlive a killed `moldcell run`; each writes its print record when stopped.
struct SimCell {
  fs::path dir, file;
  std::vector<std::string> names;
  e2e::WorkcellSims sims;

  SimCell(const fs::path& d, const std::vector<std::pair<std::string, std::string>>& printers)
      : dir(d), file(d / "cell.json") {
    json cell{{"name", "run test"}, {"printers", json::array()}, {"jobs", json::array()}};
    const char* profiles[] = {"creality_ender3.json", "ultimaker_s5.json"};
    for (std::size_t i = 0; i < printers.size(); ++i) {
      const auto& [name, faults] = printers[i];
      names.push_back(name);
      cell["printers"].push_back(
          {{"name", name},
           {"port", (d / (name + ".tty")).string()},
           {"profile", (fs::path(MOLDCELL_SOURCE_DIR) / "configs/printers" / profiles[i % 2]).string()},
           {"material", "PLA"},
           {"continuous", true},
           {"temperature_interval_s", 0},
           {"sim",
            {{"time_scale", kTimeScale},
             {"pace_baud", false},
             {"faults", faults},
             {"seed", 11 + i},
             // A self-powered board with native USB: it keeps its state through a disconnect.
             {"dialect", {{"reset_on_open", false}, {"usb_powered", false}}}}}});
    }
    std::ofstream(file) << cell.dump(2);
  }
  void start_sims() { REQUIRE(sims.start(file, dir, names)); }
  void stop_sims() { CHECK(sims.stop()); }
};

// The record's commands without the host's own (M110, M105, ...).
std::vector<std::string> record_commands(const fs::path& p) {
  std::vector<std::string> out;
  std::ifstream in(p);
  std::string line;
  while (std::getline(in, line)) {
    const auto j = json::parse(line);
    if (j.contains("cmd") && !host_command(j["cmd"].get<std::string>()))
      out.push_back(j["cmd"].get<std::string>());
  }
  return out;
}

// A program's commands without the host's own, as the printer must have run them.
std::vector<std::string> gcode_commands(const fs::path& p) {
  std::vector<std::string> out;
  for (auto& c : devices::parse_gcode_commands(slurp(p)).commands)
    if (!host_command(c)) out.push_back(std::move(c));
  return out;
}

// Net filament the program extrudes, mm, summed from its E words (relative extrusion, M83, as the
// slicer writes; G92 E resets nothing in relative mode).
double extruded_mm(const fs::path& p) {
  double e = 0;
  bool relative = false;
  for (const auto& c : devices::parse_gcode_commands(slurp(p)).commands) {
    if (c.rfind("M83", 0) == 0) relative = true;
    if (c.rfind("M82", 0) == 0) relative = false;
    if (!relative || (c.rfind("G1 ", 0) != 0 && c.rfind("G0 ", 0) != 0)) continue;
    const auto at = c.find(" E");
    if (at != std::string::npos) e += std::stod(c.substr(at + 2));
  }
  return e;
}

json read_json(const fs::path& p) {
  return json::parse(slurp(p));
}

// Each printer's record equals the G-code of the parts it was given, in queue order.
void check_records(const SimCell& cell, const fs::path& out) {
  const json run = read_json(out / "run.json");
  const json plan = read_json(out / "plan/plan.json");
  std::map<std::string, std::vector<std::string>> expected;
  std::size_t parts = 0;
  for (const auto& p : plan["mold"]["parts"]) {
    if (!p["printed"].get<bool>()) continue;
    const std::string name = p["name"].get<std::string>();
    const std::string printer = run["parts"][name]["printer"].get<std::string>();
    const auto commands = gcode_commands(out / "gcode" / (name + ".gcode"));
    REQUIRE(commands.size() > 1000);
    expected[printer].insert(expected[printer].end(), commands.begin(), commands.end());
    ++parts;
  }
  CHECK(parts == 4);
  CHECK(expected.size() == 2);  // the load is shared
  for (const auto& n : cell.names) {
    INFO("printer " << n);
    const auto recorded = record_commands(cell.dir / (n + ".jsonl"));
    CHECK(recorded.size() == expected[n].size());
    CHECK(recorded == expected[n]);
  }
}

// The sheet's quantities are the plan's volumes and the G-code's filament.
void check_sheet(const fs::path& out) {
  const json plan = read_json(out / "plan/plan.json");
  const json sheet = read_json(out / "sheet/casting_sheet.json");
  const auto& q = plan["mold"]["quantities"];
  CHECK(sheet["silicone"]["total_ml"].get<double>() == Approx(q["silicone_total_ml"].get<double>()));
  CHECK(sheet["resin"]["volume_ml"].get<double>() == Approx(q["resin"]["volume_ml"].get<double>()));
  std::size_t rows = 0;
  for (const auto& row : sheet["print_list"]) {
    const std::string part = row["part"].get<std::string>();
    INFO("part " << part);
    REQUIRE(row["gcode"].is_string());
    const double e = extruded_mm(out / "gcode" / (part + ".gcode"));
    CHECK(e > 100);
    CHECK(row["filament_m"].get<double>() * 1000 == Approx(e).epsilon(0.005));
    for (const auto& p : plan["mold"]["parts"])
      if (p["name"] == part) CHECK(row["volume_mm3"].get<double>() == Approx(p["volume_mm3"].get<double>()));
    ++rows;
  }
  CHECK(rows == 4);
}

// Every relative link of index.html names a file of the results folder.
void check_index(const fs::path& out) {
  const std::string html = slurp(out / "index.html");
  const std::regex ref(R"re((?:href|src)="([^"]+)")re");
  std::set<std::string> links;
  for (auto it = std::sregex_iterator(html.begin(), html.end(), ref); it != std::sregex_iterator(); ++it)
    links.insert((*it)[1].str());
  for (const char* must :
       {"sheet/casting_sheet.html", "plan/plan.json", "plan/shell_1.stl", "gcode/shell_1.gcode",
        "pictures/shell_1.png", "pictures/assembly.png", "workcell/status.json"})
    CHECK(links.count(must) == 1);
  for (const auto& l : links) {
    INFO("link " << l);
    CHECK(fs::is_regular_file(out / l));
  }
}

std::vector<std::string> run_args(const fs::path& m, const SimCell& cell, const fs::path& config,
                                  const fs::path& out) {
  return {"run",      m.string(),      "--workcell", cell.file.string(),
          "--config", config.string(), "-o",         out.string()};
}

}  // namespace

TEST_CASE("moldcell run: the torus planned, sliced and printed on two faulty simulators",
          "[e2e][run][slow]") {
  REQUIRE(fs::exists(model("torus.stl")));
  test::TempDir dir("moldcell-run");
  const fs::path config = dir.write("fast.json", kFastConfig);
  SimCell cell(dir.path,
               {{"a", "corrupt=0.00005,lost_ok=0.002"}, {"b", "lost_ok=0.002,disconnect@3000:600"}});
  cell.start_sims();
  const fs::path out = dir.path / "out";
  const auto t0 = std::chrono::steady_clock::now();
  const pid_t run = spawn(run_args(model("torus.stl"), cell, config, out), dir.path / "run.log");
  const int rc = wait_exit(run, 600);
  const double wall_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  INFO(slurp(dir.path / "run.log"));
  REQUIRE(rc == 0);
  WARN(fmt::format("torus: moldcell run took {:.1f} s", wall_s));
  const std::string log = slurp(dir.path / "run.log");
  CHECK(log.find("summary") != std::string::npos);
  cell.stop_sims();
  check_records(cell, out);
  check_sheet(out);
  check_index(out);
  // The faults happened: a disconnect, and protocol recoveries counted in the journal's report.
  const json status = read_json(out / "workcell/status.json");
  CHECK(status["done"].get<int>() == 4);
  bool disconnected = false;
  for (const auto& e : status["events"]) disconnected = disconnected || e["kind"] == "disconnected";
  CHECK(disconnected);
}

TEST_CASE(
    "moldcell run: the trefoil killed mid-print resumes, a re-run reuses every stage, a changed config "
    "plans again",
    "[e2e][run][slow]") {
  REQUIRE(fs::exists(model("trefoil_knot_tube.stl")));
  test::TempDir dir("moldcell-run");
  const fs::path config = dir.write("fast.json", kFastConfig);
  SimCell cell(dir.path,
               {{"a", "corrupt=0.00005,lost_ok=0.002"}, {"b", "lost_ok=0.002,disconnect@2000:600"}});
  cell.start_sims();
  const fs::path out = dir.path / "out";
  const auto args = run_args(model("trefoil_knot_tube.stl"), cell, config, out);

  // Run 1, killed with SIGKILL once a part is a quarter printed. A second run on the same folder
  // meanwhile is refused.
  const pid_t first = spawn(args, dir.path / "run1.log");
  for (int i = 0; i < 3000 && !fs::exists(out / ".moldcell-run.lock"); ++i)
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  const pid_t rival = spawn(args, dir.path / "rival.log");
  CHECK(wait_exit(rival, 60) == 2);
  CHECK(slurp(dir.path / "rival.log").find("another moldcell run") != std::string::npos);
  bool mid_job = false;
  for (int i = 0; i < 30000 && !mid_job; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
    if (!fs::exists(out / "workcell/journal.sqlite")) continue;
    auto status = devices::read_workcell_status(out / "workcell/journal.sqlite");
    if (!status) continue;
    for (const auto& j : status->jobs)
      mid_job =
          mid_job || (j.state == devices::JournalJobState::Printing && j.next_index > j.command_count / 4);
  }
  INFO(slurp(dir.path / "run1.log"));
  REQUIRE(mid_job);
  REQUIRE(kill(first, SIGKILL) == 0);
  REQUIRE(wait_exit(first, 10) == 128 + SIGKILL);
  const auto mtime = fs::last_write_time(out / "gcode/shell_1.gcode");

  // Run 2: plan, slice and sheet reused, the prints resumed from the journal and finished.
  const pid_t second = spawn(args, dir.path / "run2.log");
  const int rc2 = wait_exit(second, 600);
  INFO(slurp(dir.path / "run2.log"));
  REQUIRE(rc2 == 0);
  json run = read_json(out / "run.json");
  CHECK(run["reused"]["plan"].get<bool>());
  CHECK(run["reused"]["slice"].get<bool>());
  CHECK(run["reused"]["sheet"].get<bool>());
  CHECK(fs::last_write_time(out / "gcode/shell_1.gcode") == mtime);
  auto status = devices::read_workcell_status(out / "workcell/journal.sqlite", 100);
  REQUIRE(status);
  CHECK(status->done == 4);
  bool recovered = false;
  for (const auto& e : status->events) recovered = recovered || e.kind == "recovered";
  CHECK(recovered);
  cell.stop_sims();
  check_records(cell, out);
  check_sheet(out);
  check_index(out);

  // Run 3: nothing to do.
  cell.start_sims();
  const pid_t third = spawn(args, dir.path / "run3.log");
  REQUIRE(wait_exit(third, 120) == 0);
  const std::string log3 = slurp(dir.path / "run3.log");
  CHECK(log3.find("plan      reused") != std::string::npos);
  CHECK(log3.find("every part printed already") != std::string::npos);
  CHECK(fs::last_write_time(out / "gcode/shell_1.gcode") == mtime);

  // Run 4: a changed planner setting plans (and slices) again; --no-print stops before printing.
  json changed = json::parse(kFastConfig);
  changed["planner"]["directions"]["direction_samples"] = 48;
  const fs::path config2 = dir.write("changed.json", changed.dump());
  auto args4 = run_args(model("trefoil_knot_tube.stl"), cell, config2, out);
  args4.push_back("--no-print");
  const pid_t fourth = spawn(args4, dir.path / "run4.log");
  const int rc4 = wait_exit(fourth, 300);
  INFO(slurp(dir.path / "run4.log"));
  REQUIRE(rc4 == 0);
  run = read_json(out / "run.json");
  CHECK_FALSE(run["reused"]["plan"].get<bool>());
  CHECK_FALSE(run["reused"]["slice"].get<bool>());
  cell.stop_sims();
}

TEST_CASE("moldcell run refuses bad outputs and inputs before any work", "[e2e][run]") {
  test::TempDir dir("moldcell-run");
  const fs::path file = dir.write("not_a_folder", "x");
  const fs::path model_path = fs::path(MOLDCELL_SOURCE_DIR) / "examples/models/trefoil.stl";
  // -o naming a file.
  pid_t p = spawn({"run", model_path.string(), "-o", file.string()}, dir.path / "o.log");
  CHECK(wait_exit(p, 30) == 2);
  CHECK(slurp(dir.path / "o.log").find("not_a_folder") != std::string::npos);
  // A FIFO as the model: refused without opening it (which would block).
  const fs::path fifo = dir.path / "model.stl";
  REQUIRE(mkfifo(fifo.c_str(), 0644) == 0);
  p = spawn({"run", fifo.string(), "-o", (dir.path / "out").string()}, dir.path / "fifo.log");
  CHECK(wait_exit(p, 30) == 2);
  CHECK_FALSE(fs::exists(dir.path / "out"));
  // A config with an unknown section, naming it.
  const fs::path bad = dir.write("bad.json", R"({"planer": {}})");
  p = spawn({"run", model_path.string(), "--config", bad.string(), "-o", (dir.path / "out").string()},
            dir.path / "config.log");
  CHECK(wait_exit(p, 30) == 2);
  CHECK(slurp(dir.path / "config.log").find("\"planer\"") != std::string::npos);
  // A workcell file whose printer has a typo: refused before planning.
  const fs::path cell =
      dir.write("cell.json", R"({"printers": [{"name": "x", "prot": "/dev/ttyUSB0"}], "jobs": []})");
  p = spawn({"run", model_path.string(), "--workcell", cell.string(), "-o", (dir.path / "out2").string()},
            dir.path / "cell.log");
  CHECK(wait_exit(p, 30) == 2);
  CHECK(slurp(dir.path / "cell.log").find("prot") != std::string::npos);
  CHECK_FALSE(fs::exists(dir.path / "out2/plan/plan.json"));
}
