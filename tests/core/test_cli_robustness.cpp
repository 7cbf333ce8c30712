// The command line against hostile input (issue 13): outputs complete or absent, inputs checked
// before any work, one-line messages, one exit-code rule (README "Exit codes").

#include <catch2/catch.hpp>

#include <algorithm>
#include <chrono>
#include <csignal>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <regex>
#include <sstream>
#include <string>
#include <thread>

#include <fcntl.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <moldcell/core/mesh_io.hpp>

#include "test_util.hpp"

using namespace moldcell;
namespace fs = std::filesystem;

namespace {

std::size_t lines(const std::string& s) {
  return static_cast<std::size_t>(std::count(s.begin(), s.end(), '\n'));
}

struct Run {
  int exit_code = -1;  ///< -1 when killed by a signal
  std::string out, err;
  double seconds = 0;
};

/// Runs `moldcell ARGS` through the shell (`prefix` goes before it: ulimit, script), stdin from
/// /dev/null, killed after `timeout_s`.
Run run_cli(const std::string& args, const std::string& prefix = "", int timeout_s = 60) {
  const auto base = fs::temp_directory_path() / ("moldcell_cli_robust_run_" + std::to_string(getpid()));
  const std::string cmd = prefix + " timeout " + std::to_string(timeout_s) + " " + MOLDCELL_BINARY + " " +
                          args + " >" + base.string() + ".out 2>" + base.string() + ".err </dev/null";
  const auto start = std::chrono::steady_clock::now();
  const int status = std::system(cmd.c_str());
  Run r;
  r.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  if (WIFEXITED(status)) r.exit_code = WEXITSTATUS(status);
  r.out = test::slurp(base.string() + ".out");
  r.err = test::slurp(base.string() + ".err");
  fs::remove(base.string() + ".out");
  fs::remove(base.string() + ".err");
  return r;
}

/// Whether this build has the subcommand: a narrower MOLDCELL_MODULES (the sanitizer stage builds
/// core alone) leaves out those of the missing modules, and their cases are skipped.
bool built(const std::string& command) {
  return run_cli(command + " --help").exit_code == 0;
}

/// Starts `moldcell ARGS...` with stdout on a pipe; returns its pid and the read end.
std::pair<pid_t, int> spawn(std::vector<std::string> args) {
  int out[2];
  REQUIRE(::pipe(out) == 0);
  const pid_t pid = fork();
  REQUIRE(pid >= 0);
  if (pid == 0) {
    ::dup2(out[1], STDOUT_FILENO);
    const int null = ::open("/dev/null", O_RDWR);
    ::dup2(null, STDIN_FILENO);
    ::dup2(null, STDERR_FILENO);
    ::close(out[0]);
    ::close(out[1]);
    std::vector<char*> argv{const_cast<char*>(MOLDCELL_BINARY)};
    for (auto& a : args) argv.push_back(a.data());
    argv.push_back(nullptr);
    ::execv(MOLDCELL_BINARY, argv.data());
    _exit(127);
  }
  ::close(out[1]);
  return {pid, out[0]};
}

/// Waits up to `timeout_s` for `pid`; its exit code, or -1 (killed).
int wait_exit(pid_t pid, double timeout_s) {
  const auto end = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
  int status = 0;
  while (::waitpid(pid, &status, WNOHANG) == 0) {
    if (std::chrono::steady_clock::now() > end) {
      ::kill(pid, SIGKILL);
      ::waitpid(pid, &status, 0);
      return -1;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}

const std::string kTorus = std::string(MOLDCELL_MODELS_DIR) + "/procedural/torus.stl";

}  // namespace

TEST_CASE("repair can write over its own input", "[core][cli]") {
  test::TempDir dir("moldcell_cli_robust_");
  const auto file = dir.path / "model.stl";
  fs::copy_file(kTorus, file);
  const auto before = test::slurp(file);
  const auto r = run_cli("repair " + file.string() + " " + file.string());
  INFO(r.err);
  CHECK(r.exit_code == 0);
  auto read = core::read_mesh(file);
  REQUIRE(read);
  CHECK(read->mesh.triangles.size() > 100);
  // Only the model is left: the temporary was renamed over it.
  CHECK(std::distance(fs::directory_iterator(dir.path), fs::directory_iterator()) == 1);
}

TEST_CASE("a write that fails leaves the old output whole and names it, exit 2", "[core][cli]") {
  test::TempDir dir("moldcell_cli_robust_");
  const auto out = dir.path / "out.stl";
  { std::ofstream(out) << "the previous output\n"; }
  // Files may not grow past 4 KiB: the repaired torus (binary STL, ~100 KiB) cannot be written.
  const auto r = run_cli("repair " + kTorus + " " + out.string(), "trap \"\" XFSZ; ulimit -f 4;");
  CHECK(r.exit_code == 2);
  CHECK(lines(r.err) == 1);
  CHECK_THAT(r.err, Catch::Contains(out.string()));
  CHECK(test::slurp(out) == "the previous output\n");
  CHECK(std::distance(fs::directory_iterator(dir.path), fs::directory_iterator()) == 1);
}

TEST_CASE("inputs that are not regular files are refused at once, naming what they are", "[core][cli]") {
  test::TempDir dir("moldcell_cli_robust_");
  const auto fifo = dir.path / "model.stl";
  REQUIRE(::mkfifo(fifo.c_str(), 0644) == 0);
  // Opening a FIFO with no writer blocks forever: the command must not even open it.
  for (const std::string& cmd :
       std::vector<std::string>{"inspect", "render -o " + (dir.path / "x.png").string(),
                                "slice -o " + (dir.path / "x.gcode").string()}) {
    INFO(cmd);
    if (!built(cmd.substr(0, cmd.find(' ')))) continue;
    const auto r = run_cli(cmd + " " + fifo.string(), "", 10);
    CHECK(r.exit_code == 2);
    CHECK(r.seconds < 5);
    CHECK(lines(r.err) == 1);
    CHECK_THAT(r.err, Catch::Contains(fifo.string()) && Catch::Contains("FIFO"));
  }
  const auto folder = run_cli("inspect " + dir.path.string());
  CHECK(folder.exit_code == 2);
  CHECK_THAT(folder.err, Catch::Contains("is a folder"));
  const auto null = run_cli("inspect /dev/null");
  CHECK(null.exit_code == 2);
  CHECK_THAT(null.err, Catch::Contains("/dev/null: is a character device"));
  const auto config =
      run_cli("repair " + kTorus + " " + (dir.path / "x.stl").string() + " --config " + dir.path.string());
  CHECK(config.exit_code == 2);
  CHECK(lines(config.err) == 1);
  CHECK_THAT(config.err, Catch::Contains(dir.path.string() + ": is a folder"));
  CHECK_THAT(config.err, !Catch::Contains("basic_filebuf"));
}

TEST_CASE("outputs that cannot be written are refused before any work", "[core][cli]") {
  test::TempDir dir("moldcell_cli_robust_");
  const auto file = dir.path / "file";
  { std::ofstream(file) << "x"; }
  struct Case {
    std::string args, path;
  };
  const std::vector<Case> cases{
      {"repair " + kTorus + " " + dir.path.string(), dir.path.string()},
      {"repair " + kTorus + " " + (dir.path / "missing" / "out.stl").string(),
       (dir.path / "missing").string()},
      {"render " + kTorus + " -o " + dir.path.string(), dir.path.string()},
      {"slice " + kTorus + " -o " + (file / "x.gcode").string(), file.string()},
      {"plan " + kTorus + " -o " + file.string(), file.string()},
      {"plan " + kTorus + " -o " + (file / "sub").string(), file.string()},
      {"print " + std::string(MOLDCELL_SOURCE_DIR) + "/examples/gcode/ring.gcode --sim --transcript " +
           dir.path.string(),
       dir.path.string()},
  };
  for (const auto& c : cases) {
    INFO(c.args);
    if (!built(c.args.substr(0, c.args.find(' ')))) continue;
    const auto r = run_cli(c.args);
    CHECK(r.exit_code == 2);
    CHECK(lines(r.err) == 1);
    CHECK_THAT(r.err, Catch::Contains(c.path));
    CHECK(r.seconds < 5);
  }
  CHECK(test::slurp(file) == "x");
}

TEST_CASE("a planner value that would fail during planning is refused when the config is read",
          "[core][cli]") {
  if (!built("plan")) return;
  test::TempDir dir("moldcell_cli_robust_");
  const auto config = dir.path / "planner.json";
  { std::ofstream(config) << R"({"directions": {"min_pair_angle_deg": 180}})"; }
  const auto r =
      run_cli("plan " + kTorus + " -o " + (dir.path / "out").string() + " --config " + config.string());
  CHECK(r.exit_code == 2);
  CHECK(lines(r.err) == 1);
  CHECK_THAT(r.err, Catch::Contains(config.string()) && Catch::Contains("directions.min_pair_angle_deg") &&
                        Catch::Contains("out of range"));
  CHECK(r.seconds < 5);
  // The widest pair of the default 128 directions is 179.56°: 179.5 passes the config, and the
  // command goes on to the model (missing here).
  { std::ofstream(config) << R"({"directions": {"min_pair_angle_deg": 179.5}})"; }
  const auto model = dir.path / "missing.stl";
  const auto ok = run_cli("plan " + model.string() + " -o " + (dir.path / "out").string() + " --config " +
                          config.string());
  CHECK(ok.exit_code == 2);
  CHECK_THAT(ok.err, Catch::Contains(model.string()) && !Catch::Contains("min_pair_angle_deg"));
}

TEST_CASE("print options out of range are usage errors", "[core][cli]") {
  if (!built("print")) return;
  const std::string job = std::string(MOLDCELL_SOURCE_DIR) + "/examples/gcode/ring.gcode";
  for (const std::string opt :
       {"--baud 0", "--baud -5", "--comm-timeout -1", "--comm-timeout nan", "--first-line -1", "--port /tmp",
        "--port tcp://localhost:notaport", "--port tcp://localhost:70000"}) {
    INFO(opt);
    const auto r = run_cli("print " + job + (opt.rfind("--port", 0) == 0 ? " " : " --sim ") + opt);
    CHECK(r.exit_code == 2);
    CHECK(lines(r.err) == 1);
    CHECK_THAT(r.err, Catch::Contains(opt.substr(0, opt.find(' '))));
    CHECK(r.seconds < 5);
  }
}

TEST_CASE("an unknown command is named", "[core][cli]") {
  const auto r = run_cli("bogus file.stl");
  CHECK(r.exit_code == 2);
  CHECK(r.err.rfind("moldcell: unknown command 'bogus'", 0) == 0);
  CHECK_THAT(r.err, Catch::Contains("inspect") && Catch::Contains("repair"));
  CHECK(lines(r.err) == 1);
  const auto none = run_cli("");
  CHECK(none.exit_code == 2);
  CHECK(lines(none.err) == 1);
  const auto flag = run_cli("inspect --bogus " + kTorus);
  CHECK(flag.exit_code == 2);
  CHECK(lines(flag.err) == 1);
  CHECK_THAT(flag.err, Catch::StartsWith("moldcell inspect: ") && Catch::Contains("--bogus"));
}

TEST_CASE("Ctrl-C ends the long-running commands with exit 130", "[core][cli]") {
  if (!built("sim") || !built("discover")) return;
  auto [pid, out] = spawn({"sim"});
  // The simulator prints its pty path once it is up.
  char c = 0;
  std::string line;
  while (::read(out, &c, 1) == 1 && c != '\n') line += c;
  CHECK_THAT(line, Catch::StartsWith("/dev/pts/"));
  ::kill(pid, SIGINT);
  CHECK(wait_exit(pid, 10) == 130);
  ::close(out);

  // Its stdout stays open (a closed pipe would end it with SIGPIPE); the listing fits the pipe.
  auto [watch, watch_out] = spawn({"discover", "--watch"});
  std::this_thread::sleep_for(std::chrono::milliseconds(1500));
  int status = 0;
  if (::waitpid(watch, &status, WNOHANG) == watch) {
    // No USB hot-plug on this machine: the watcher cannot start (unsupported, or a device failure).
    CHECK(WIFEXITED(status));
    const int code = WEXITSTATUS(status);
    CHECK((code == 2 || code == 3));
  } else {
    ::kill(watch, SIGINT);
    CHECK(wait_exit(watch, 10) == 130);
  }
  ::close(watch_out);
}

TEST_CASE("a plan that cannot write its files leaves no index beside them", "[core][cli][slow]") {
  if (!built("plan")) return;
  test::TempDir dir("moldcell_cli_robust_");
  const auto out = dir.path / "plan";
  fs::create_directories(out);
  { std::ofstream(out / "plan.json") << "{\"previous\": true}\n"; }
  { std::ofstream(out / "cut_layout.ply") << "previous cut layout\n"; }
  { std::ofstream(out / "volume.vtu") << "previous volume\n"; }
  // 64 KiB per file, as on a disk that fills up: the tet volume (about 1 MB) cannot be written.
  const auto r = run_cli("plan " + kTorus + " -o " + out.string() + " --stage cut",
                         "trap \"\" XFSZ; ulimit -f 64;", 300);
  CHECK(r.exit_code == 2);
  CHECK(lines(r.err) == 1);
  // The error names the file that could not be written; that file keeps its previous version.
  const bool layout_failed = r.err.find((out / "cut_layout.ply").string()) != std::string::npos;
  const bool volume_failed = r.err.find((out / "volume.vtu").string()) != std::string::npos;
  CHECK((layout_failed || volume_failed));
  if (layout_failed) CHECK(test::slurp(out / "cut_layout.ply") == "previous cut layout\n");
  CHECK(test::slurp(out / "volume.vtu") == "previous volume\n");
  // No index beside files it does not describe, and no temporary left behind.
  CHECK_FALSE(fs::exists(out / "plan.json"));
  for (const auto& e : fs::directory_iterator(out)) {
    INFO(e.path());
    CHECK(e.path().filename().string()[0] != '.');
  }
}

TEST_CASE("plan speaks the user's language, with the paper's terms under -v", "[core][cli][slow]") {
  if (!built("plan")) return;
  test::TempDir dir("moldcell_cli_robust_");
  const auto plain = run_cli("plan " + kTorus + " -o " + (dir.path / "a").string() + " --stage cut", "", 300);
  INFO(plain.err);
  REQUIRE(plain.exit_code == 0);
  CHECK_THAT(plain.out, Catch::Contains("silicone piece") && Catch::Contains("membrane area"));
  CHECK_THAT(plain.out, Catch::Contains(" cut"));
  for (const char* paper : {"crumb", "off the shell", "additional edges", " M "})
    CHECK_THAT(plain.out, !Catch::Contains(paper));
  CHECK_FALSE(std::regex_search(plain.out, std::regex(R"(\b1 (pieces|cuts|vents|holes|batches)\b)")));
  const auto verbose =
      run_cli("-v plan " + kTorus + " -o " + (dir.path / "b").string() + " --stage cut", "", 300);
  REQUIRE(verbose.exit_code == 0);
  CHECK_THAT(verbose.out, Catch::Contains("additional edges") && Catch::Contains("off the shell"));
  // -v also times each stage on stderr, the tetrahedra among them.
  CHECK_THAT(verbose.err, Catch::Contains("moldcell: tetrahedra: "));
}

TEST_CASE("plan draws each stage's bar once, never backwards, the tetrahedra included", "[core][cli][slow]") {
  if (!built("plan")) return;
  test::TempDir dir("moldcell_cli_robust_");
  const auto log = dir.path / "typescript";
  // `script` gives the command a terminal, which the bars need.
  const std::string cmd = "script -qec \"" + std::string(MOLDCELL_BINARY) + " plan " + kTorus + " -o " +
                          (dir.path / "a").string() + " --stage cut\" " + log.string() + " >/dev/null 2>&1";
  REQUIRE(std::system(cmd.c_str()) == 0);
  const std::string text = test::slurp(log);
  // Bars are "\r<stage> [###   ]  12.3%"; collect (stage, percent) in order.
  std::vector<std::pair<std::string, double>> bars;
  const std::regex bar(R"(\r([^\r\n\[]+?) +\[[# ]*\] +([0-9.]+)%)");
  for (auto it = std::sregex_iterator(text.begin(), text.end(), bar); it != std::sregex_iterator(); ++it)
    bars.emplace_back((*it)[1].str(), std::stod((*it)[2].str()));
  REQUIRE_FALSE(bars.empty());
  std::vector<std::string> finished;
  for (std::size_t i = 0; i < bars.size(); ++i) {
    INFO(bars[i].first << " " << bars[i].second);
    if (i > 0 && bars[i].first == bars[i - 1].first) {
      CHECK(bars[i].second >= bars[i - 1].second);
      continue;
    }
    if (i > 0) finished.push_back(bars[i - 1].first);
    CHECK(std::find(finished.begin(), finished.end(), bars[i].first) == finished.end());
  }
}
