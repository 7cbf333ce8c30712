// Every broken file, through the real command line: a one-line message, the right exit code,
// never a crash or a hang. Repairable files come out as valid solids.

#include <catch2/catch.hpp>
#include <cstdio>
#include <fstream>
#include <regex>
#include <set>
#include <sstream>

#include <fmt/format.h>

#include <sys/wait.h>
#include <unistd.h>

#include <moldcell/core/mesh_io.hpp>
#include <moldcell/core/validate.hpp>

#include "test_util.hpp"

using namespace moldcell;

namespace {

struct Run {
  int exit_code = -1;  ///< -1 when killed by a signal
  std::string out, err;
};

std::string slurp(const std::filesystem::path& p) {
  std::ifstream in(p);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

Run run_cli(const std::string& args) {
  const auto dir = std::filesystem::temp_directory_path();
  const auto out = dir / ("moldcell_cli_out_" + std::to_string(getpid()));
  const auto err = dir / ("moldcell_cli_err_" + std::to_string(getpid()));
  // `timeout` turns a hang into exit 124, which the checks below reject.
  const std::string cmd =
      "timeout 300 " + std::string(MOLDCELL_BINARY) + " " + args + " >" + out.string() + " 2>" + err.string();
  const int status = std::system(cmd.c_str());
  Run r;
  if (WIFEXITED(status)) r.exit_code = WEXITSTATUS(status);
  r.out = slurp(out);
  r.err = slurp(err);
  std::filesystem::remove(out);
  std::filesystem::remove(err);
  return r;
}

std::size_t lines(const std::string& s) {
  return static_cast<std::size_t>(std::count(s.begin(), s.end(), '\n'));
}

struct Expectation {
  const char* file;
  int inspect_exit;     ///< 0: ready or repairable, 2: unreadable or rejected
  const char* verdict;  ///< what inspect concludes ("" when unreadable)
  int repair_exit;      ///< 0: repaired into a valid solid, 2: refused
};

const Expectation corpus[] = {
    {"bad/ascii_nan.stl", 0, "repairable", 0},
    {"bad/binary_header_starts_with_solid.stl", 0, "ready to mold", 0},
    {"bad/binary_nan_inf.stl", 2, "rejected", 2},
    {"bad/degenerate_triangles.stl", 0, "repairable", 0},
    {"bad/empty.stl", 2, "", 2},
    {"bad/flipped_normals_all.stl", 0, "repairable", 0},
    {"bad/flipped_normals_some.stl", 0, "repairable", 0},
    {"bad/header_count_4billion.stl", 0, "ready to mold", 0},
    {"bad/header_count_too_large.stl", 0, "ready to mold", 0},
    {"bad/header_count_too_small.stl", 0, "repairable", 0},
    {"bad/nonmanifold_edge.stl", 0, "repairable", 0},
    {"bad/nonmanifold_fin.stl", 0, "repairable", 0},
    {"bad/nonmanifold_vertex.stl", 0, "repairable", 0},
    {"bad/obj_index_out_of_range.obj", 2, "", 2},
    {"bad/open_hole.stl", 0, "repairable", 0},
    {"bad/self_intersecting_shells.stl", 0, "repairable", 0},
    {"bad/self_intersecting_single_shell.stl", 0, "repairable", 0},
    {"bad/stored_normals_wrong.stl", 0, "ready to mold", 0},
    {"bad/truncated_binary.stl", 2, "", 2},
    {"bad/real/teapot.obj", 0, "repairable", 0},
    {"bad/real/thingi10k_138201.stl", 0, "repairable", 0},
    {"bad/real/thingi10k_138207.stl", 0, "repairable", 0},
    {"bad/real/thingi10k_37863.stl", 0, "repairable", 0},
    {"bad/real/thingi10k_40921.stl", 0, "repairable", 0},
    {"bad/real/thingi10k_52863.stl", 0, "repairable", 0},
    {"bad/real/thingi10k_73342.stl", 0, "repairable", 0},
};

}  // namespace

TEST_CASE("the expectation table covers the whole broken-file corpus", "[cli][corpus]") {
  std::set<std::string> listed;
  for (const auto& e : corpus) listed.insert(e.file);
  for (const char* dir : {"bad", "bad/real"})
    for (const auto& f : std::filesystem::directory_iterator(test::model(dir)))
      if (f.is_regular_file())
        CHECK(listed.count(std::string(dir) + "/" + f.path().filename().string()) == 1);
}

TEST_CASE("inspect's verdict predicts what repair does", "[cli][corpus]") {
  // The table is the contract: a file called repairable is repaired, a rejected one refused.
  for (const auto& e : corpus) {
    INFO(e.file);
    const std::string verdict = e.verdict;
    if (verdict == "ready to mold" || verdict == "repairable")
      CHECK((e.inspect_exit == 0 && e.repair_exit == 0));
    if (verdict == "rejected" || verdict.empty()) CHECK((e.inspect_exit == 2 && e.repair_exit == 2));
  }
}

TEST_CASE("inspect on every broken file: a report or one line on stderr, the right exit code",
          "[cli][corpus]") {
  for (const auto& e : corpus) {
    INFO(e.file);
    const auto r = run_cli("inspect " + test::model(e.file).string());
    INFO(r.err);
    CHECK(r.exit_code == e.inspect_exit);
    if (*e.verdict) {
      CHECK_THAT(r.out, Catch::Contains(std::string("verdict              ") + e.verdict + ":"));
      CHECK(r.err.empty());
    } else {
      CHECK(r.out.empty());
      CHECK(lines(r.err) == 1);
      CHECK_THAT(r.err, Catch::StartsWith("moldcell: ") && Catch::Contains(e.file));
    }
  }
}

TEST_CASE("repair on every broken file: a valid solid, or one line saying why not", "[cli][corpus]") {
  const auto out =
      std::filesystem::temp_directory_path() / ("moldcell_repaired_" + std::to_string(getpid()) + ".stl");
  for (const auto& e : corpus) {
    INFO(e.file);
    std::filesystem::remove(out);
    const auto r = run_cli("repair " + test::model(e.file).string() + " " + out.string());
    INFO(r.err);
    CHECK(r.exit_code == e.repair_exit);
    if (e.repair_exit == 0) {
      auto back = core::read_mesh(out);
      REQUIRE(back);
      auto v = core::validate(back->mesh);
      REQUIRE(v);
      CHECK(v->verdict == core::Verdict::Ready);
    } else {
      CHECK(lines(r.err) == 1);
      CHECK_THAT(r.err, Catch::StartsWith("moldcell: ") && Catch::Contains(e.file));
      CHECK_FALSE(std::filesystem::exists(out));  // nothing half-written
    }
  }
  std::filesystem::remove(out);
}

TEST_CASE("usage errors and missing files exit 2 with one line", "[cli]") {
  const auto missing = run_cli("inspect /nonexistent.stl");
  CHECK(missing.exit_code == 2);
  CHECK(lines(missing.err) == 1);
  const auto unknown = run_cli("inspekt x.stl");
  CHECK(unknown.exit_code == 2);
  const auto bad_config =
      run_cli("repair " + test::model("bad/open_hole.stl").string() + " /tmp/x.stl --config " +
              std::string(MOLDCELL_SOURCE_DIR) + "/configs/printers/prusa_mk3s.json");
  CHECK(bad_config.exit_code == 2);
  CHECK_THAT(bad_config.err, Catch::Contains("unknown keys"));
  CHECK(lines(bad_config.err) == 1);
}

namespace {

// The text after `label` up to the end of its line ("" when absent).
std::string line_after(const std::string& text, const std::string& label) {
  const auto at = text.find(label);
  if (at == std::string::npos) return {};
  const auto begin = at + label.size();
  return text.substr(begin, text.find('\n', begin) - begin);
}

// Every "N self-intersecting face pairs" (or inspect's "N face pairs") figure in `text`.
std::vector<long long> intersection_figures(const std::string& text) {
  std::vector<long long> out;
  const std::regex figure("([0-9]+) (self-intersecting )?face pairs");
  for (auto it = std::sregex_iterator(text.begin(), text.end(), figure); it != std::sregex_iterator(); ++it)
    out.push_back(std::stoll((*it)[1]));
  return out;
}

}  // namespace

TEST_CASE("inspect and repair give an open shell the same holes, numbers and advice", "[cli][holes]") {
  // The sphere of open_hole.stl with its upper half gone too and one triangle punched out below:
  // an opening over about half of what is left, and a small hole.
  auto read = core::read_mesh(test::model("bad/open_hole.stl"));
  REQUIRE(read);
  core::Mesh m = read->mesh;
  std::vector<core::Triangle> kept;
  bool punched = false;
  for (const auto& t : m.triangles) {
    const double z = (m.vertices[t[0]].z + m.vertices[t[1]].z + m.vertices[t[2]].z) / 3;
    if (z > 0) continue;
    if (z < -20 && !punched) {
      punched = true;
      continue;
    }
    kept.push_back(t);
  }
  m.triangles = kept;
  const auto file =
      std::filesystem::temp_directory_path() / ("moldcell_open_shell_" + std::to_string(getpid()) + ".stl");
  REQUIRE(core::write_mesh(m, file.string()));
  auto report = core::validate(m);
  REQUIRE(report);
  REQUIRE(report->holes.size() == 2);
  REQUIRE(report->verdict == core::Verdict::Rejected);

  const auto inspected = run_cli("inspect " + file.string());
  CHECK(inspected.exit_code == 2);
  const std::string reason = line_after(inspected.out, "verdict              rejected: ");
  CHECK(reason == report->reason);
  CHECK_THAT(reason, Catch::Contains(fmt::format("the largest has {} edges", report->holes[0].edges)));
  CHECK_THAT(
      line_after(inspected.out, "largest hole         "),
      Catch::StartsWith(fmt::format("{} edges", report->holes[0].edges)) &&
          Catch::Contains(fmt::format("({:.1f}% of the surface)", 100 * report->holes[0].patch_area_rel)));
  const auto out = std::filesystem::temp_directory_path() /
                   ("moldcell_open_shell_out_" + std::to_string(getpid()) + ".stl");
  const auto repaired = run_cli("repair " + file.string() + " " + out.string());
  CHECK(repaired.exit_code == 2);
  CHECK(lines(repaired.err) == 1);
  CHECK_THAT(repaired.err, Catch::Contains("cannot repair: " + reason));
  for (const auto& text : {inspected.out, repaired.err}) {
    CHECK_THAT(text, !Catch::Contains(" 0.0%") && !Catch::Contains("--repair") &&
                         !Catch::Contains("moldcell repair"));
    CHECK_THAT(text, Catch::Contains("close it in a modelling tool"));
  }
  CHECK_FALSE(std::filesystem::exists(out));
  std::filesystem::remove(file);
}

TEST_CASE("repair never reports more self-intersecting pairs than inspect counted", "[cli][corpus]") {
  const auto out =
      std::filesystem::temp_directory_path() / ("moldcell_si_" + std::to_string(getpid()) + ".stl");
  std::size_t checked = 0;
  for (const auto& e : corpus) {
    if (e.repair_exit != 0) continue;
    INFO(e.file);
    const auto inspected = run_cli("inspect " + test::model(e.file).string());
    const auto counted = intersection_figures(line_after(inspected.out, "self-intersections   "));
    const long long before = counted.empty() ? 0 : counted.front();
    const auto repaired = run_cli("repair " + test::model(e.file).string() + " " + out.string());
    REQUIRE(repaired.exit_code == 0);
    for (auto n : intersection_figures(repaired.out)) CHECK(n <= before);
    checked += before > 0;
  }
  CHECK(checked >= 5);  // the two sphere files, the teapot and two Thingi10K files intersect
  std::filesystem::remove(out);
}
