// Outputs are complete or absent: write_file_atomic and check_output_path.

#include <catch2/catch.hpp>

#include <csignal>
#include <filesystem>
#include <fstream>
#include <sstream>

#include <sys/resource.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <moldcell/core/atomic_file.hpp>

using namespace moldcell;
namespace fs = std::filesystem;

namespace {

struct TempDir {
  fs::path path = fs::temp_directory_path() / ("moldcell_atomic_" + std::to_string(getpid()));
  TempDir() { fs::create_directories(path); }
  ~TempDir() {
    std::error_code ec;
    fs::remove_all(path, ec);
  }
};

std::string slurp(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

std::size_t entries(const fs::path& dir) {
  std::size_t n = 0;
  for ([[maybe_unused]] const auto& e : fs::directory_iterator(dir)) ++n;
  return n;
}

}  // namespace

TEST_CASE("write_file_atomic replaces the target whole and leaves no temporary", "[core][atomic_file]") {
  TempDir dir;
  const auto target = dir.path / "out.gcode";
  REQUIRE(core::write_file_atomic(target, "first\n"));
  CHECK(slurp(target) == "first\n");
  REQUIRE(core::write_file_atomic(target, std::string(100000, 'x')));
  CHECK(slurp(target).size() == 100000);
  CHECK(entries(dir.path) == 1);
}

TEST_CASE("a write that fails part way leaves the old target untouched", "[core][atomic_file]") {
  TempDir dir;
  const auto target = dir.path / "plan.json";
  REQUIRE(core::write_file_atomic(target, "complete old version\n"));
  // A child whose files may not grow past 4 KiB: the write fails with EFBIG, as on a full disk.
  const pid_t pid = fork();
  REQUIRE(pid >= 0);
  if (pid == 0) {
    std::signal(SIGXFSZ, SIG_IGN);
    rlimit lim{4096, 4096};
    setrlimit(RLIMIT_FSIZE, &lim);
    auto r = core::write_file_atomic(target, std::string(1 << 20, 'y'));
    const bool named = !r && r.error().code == core::ErrorCode::Io &&
                       r.error().message.find("plan.json") != std::string::npos;
    _exit(named ? 0 : 1);
  }
  int status = 0;
  waitpid(pid, &status, 0);
  CHECK(WIFEXITED(status));
  CHECK(WEXITSTATUS(status) == 0);
  CHECK(slurp(target) == "complete old version\n");
  CHECK(entries(dir.path) == 1);
}

TEST_CASE("check_output_path refuses folders, devices and missing folders", "[core][atomic_file]") {
  TempDir dir;
  CHECK(core::check_output_path(dir.path / "new.stl"));
  auto folder = core::check_output_path(dir.path);
  REQUIRE(!folder);
  CHECK(folder.error().message.find("is a folder") != std::string::npos);
  auto missing = core::check_output_path(dir.path / "nope" / "x.stl");
  REQUIRE(!missing);
  CHECK(missing.error().message.find("does not exist") != std::string::npos);
  const auto fifo = dir.path / "fifo";
  REQUIRE(::mkfifo(fifo.c_str(), 0644) == 0);
  auto f = core::check_output_path(fifo);
  REQUIRE(!f);
  CHECK(f.error().message.find("not a regular file") != std::string::npos);
  CHECK(!core::check_output_path("/dev/null"));
}

TEST_CASE("check_input_file names what is not a readable regular file", "[core][atomic_file]") {
  TempDir dir;
  const auto file = dir.path / "part.stl";
  REQUIRE(core::write_file_atomic(file, "solid x\nendsolid x\n"));
  CHECK(core::check_input_file(file));
  auto missing = core::check_input_file(dir.path / "nope.stl");
  REQUIRE(!missing);
  CHECK(missing.error().code == core::ErrorCode::FileNotFound);
  auto folder = core::check_input_file(dir.path);
  REQUIRE(!folder);
  CHECK(folder.error().message.find("is a folder") != std::string::npos);
  const auto fifo = dir.path / "fifo.stl";
  REQUIRE(::mkfifo(fifo.c_str(), 0644) == 0);
  auto f = core::check_input_file(fifo);
  REQUIRE(!f);
  CHECK(f.error().message.find("not a regular file") != std::string::npos);
  CHECK(!core::check_input_file("/dev/null"));
}
