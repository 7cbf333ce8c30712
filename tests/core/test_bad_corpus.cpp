// Every broken file, through the real command line: a one-line message, the right exit code,
// never a crash or a hang. Repairable files come out as valid solids.

#include <catch2/catch.hpp>
#include <cstdio>
#include <set>
#include <fstream>
#include <sstream>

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
  const std::string cmd = "timeout 300 " + std::string(MOLDCELL_BINARY) + " " + args + " >" + out.string() + " 2>" +
                          err.string();
  const int status = std::system(cmd.c_str());
  Run r;
  if (WIFEXITED(status)) r.exit_code = WEXITSTATUS(status);
  r.out = slurp(out);
  r.err = slurp(err);
  std::filesystem::remove(out);
  std::filesystem::remove(err);
  return r;
}

std::size_t lines(const std::string& s) { return static_cast<std::size_t>(std::count(s.begin(), s.end(), '\n')); }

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
      if (f.is_regular_file()) CHECK(listed.count(std::string(dir) + "/" + f.path().filename().string()) == 1);
}

TEST_CASE("inspect's verdict predicts what repair does", "[cli][corpus]") {
  // The table is the contract: a file called repairable is repaired, a rejected one refused.
  for (const auto& e : corpus) {
    INFO(e.file);
    const std::string verdict = e.verdict;
    if (verdict == "ready to mold" || verdict == "repairable") CHECK((e.inspect_exit == 0 && e.repair_exit == 0));
    if (verdict == "rejected" || verdict.empty()) CHECK((e.inspect_exit == 2 && e.repair_exit == 2));
  }
}

TEST_CASE("inspect on every broken file: a report or one line on stderr, the right exit code", "[cli][corpus]") {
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
  const auto out = std::filesystem::temp_directory_path() / ("moldcell_repaired_" + std::to_string(getpid()) + ".stl");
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
  const auto bad_config = run_cli("repair " + test::model("bad/open_hole.stl").string() + " /tmp/x.stl --config " +
                                  std::string(MOLDCELL_SOURCE_DIR) + "/configs/printers/prusa_mk3s.json");
  CHECK(bad_config.exit_code == 2);
  CHECK_THAT(bad_config.err, Catch::Contains("unknown keys"));
  CHECK(lines(bad_config.err) == 1);
}
