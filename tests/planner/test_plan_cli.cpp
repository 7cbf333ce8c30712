// `moldcell plan` on the command line: the output folder is checked before any work.

#include <algorithm>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>

#include <sys/wait.h>
#include <unistd.h>

#include <catch2/catch.hpp>

namespace {

struct Run {
  int exit_code = -1;
  std::string err;
};

Run run_plan(const std::string& args) {
  const auto err = std::filesystem::temp_directory_path() / ("moldcell_plan_err_" + std::to_string(getpid()));
  const std::string cmd =
      "timeout 300 " + std::string(MOLDCELL_BINARY) + " plan " + args + " >/dev/null 2>" + err.string();
  const int status = std::system(cmd.c_str());
  Run r;
  if (WIFEXITED(status)) r.exit_code = WEXITSTATUS(status);
  std::ifstream in(err);
  std::stringstream s;
  s << in.rdbuf();
  r.err = s.str();
  std::filesystem::remove(err);
  return r;
}

std::size_t lines(const std::string& s) {
  return static_cast<std::size_t>(std::count(s.begin(), s.end(), '\n'));
}

}  // namespace

TEST_CASE("plan refuses an output folder that cannot be one before planning", "[planner][cli]") {
  const auto dir = std::filesystem::temp_directory_path() / ("moldcell_plan_out_" + std::to_string(getpid()));
  std::filesystem::create_directories(dir);
  const auto file = dir / "not_a_folder";
  std::ofstream(file) << "x";
  const std::string model = std::string(MOLDCELL_MODELS_DIR) + "/procedural/torus.stl";
  const auto on_file = run_plan(model + " -o " + file.string());
  CHECK(on_file.exit_code == 2);
  CHECK_THAT(on_file.err, Catch::Contains(file.string()) && Catch::Contains("not a folder"));
  CHECK(lines(on_file.err) == 1);
  const auto under_file = run_plan(model + " -o " + (file / "sub").string());
  CHECK(under_file.exit_code == 2);
  CHECK(lines(under_file.err) == 1);
  // Refused before the model is read: not even a missing model gets further than the folder.
  const auto missing_model = run_plan("/nonexistent.stl -o " + file.string());
  CHECK_THAT(missing_model.err, Catch::Contains("not a folder"));
  std::ifstream in(file);
  std::string content;
  in >> content;
  CHECK(content == "x");
  std::filesystem::remove_all(dir);
}
