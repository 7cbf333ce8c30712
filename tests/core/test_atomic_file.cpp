// Outputs are complete or absent: write_file_atomic and check_output_path.

#include <catch2/catch.hpp>

#include <csignal>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>

#include <sys/resource.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <moldcell/core/atomic_file.hpp>

#include "test_util.hpp"

using namespace moldcell;
namespace fs = std::filesystem;

namespace {

std::size_t entries(const fs::path& dir) {
  std::size_t n = 0;
  for ([[maybe_unused]] const auto& e : fs::directory_iterator(dir)) ++n;
  return n;
}

}  // namespace

TEST_CASE("write_file_atomic replaces the target whole and leaves no temporary", "[core][atomic_file]") {
  test::TempDir dir("moldcell_atomic_");
  const auto target = dir.path / "out.gcode";
  REQUIRE(core::write_file_atomic(target, "first\n"));
  CHECK(test::slurp(target) == "first\n");
  REQUIRE(core::write_file_atomic(target, std::string(100000, 'x')));
  CHECK(test::slurp(target).size() == 100000);
  CHECK(entries(dir.path) == 1);
}

TEST_CASE("a write that fails part way leaves the old target untouched", "[core][atomic_file]") {
  test::TempDir dir("moldcell_atomic_");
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
  CHECK(test::slurp(target) == "complete old version\n");
  CHECK(entries(dir.path) == 1);
}

TEST_CASE("check_output_path refuses folders, devices and missing folders", "[core][atomic_file]") {
  test::TempDir dir("moldcell_atomic_");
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
  test::TempDir dir("moldcell_atomic_");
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

TEST_CASE("check_output_folder takes a writable or creatable folder and names what is not",
          "[core][atomic_file]") {
  test::TempDir dir("moldcell_atomic_");
  CHECK(core::check_output_folder(dir.path));
  CHECK(core::check_output_folder(dir.path / "new" / "deeper"));
  const auto file = dir.path / "file";
  REQUIRE(core::write_file_atomic(file, "x"));
  auto on_file = core::check_output_folder(file);
  REQUIRE(!on_file);
  CHECK(on_file.error().code == core::ErrorCode::InvalidArgument);
  CHECK(on_file.error().message == file.string() + ": exists and is not a folder");
  auto under_file = core::check_output_folder(file / "sub");
  REQUIRE(!under_file);
  CHECK(under_file.error().message.find(file.string() + " is not a folder") != std::string::npos);
}

TEST_CASE("a full disk leaves the old target whole and names it", "[core][atomic_file]") {
  test::TempDir dir("moldcell_atomic_");
  const auto disk = dir.path / "disk";
  fs::create_directories(disk);
  // A real full file system where one can be mounted (root); the RLIMIT_FSIZE case above covers
  // the same path through write() elsewhere.
  if (std::system(("mount -t tmpfs -o size=64k tmpfs " + disk.string() + " 2>/dev/null").c_str()) != 0) {
    WARN("cannot mount a tmpfs here: the full-disk case is covered by the RLIMIT_FSIZE one");
    return;
  }
  const auto target = disk / "volume.vtu";
  const bool wrote_old = bool(core::write_file_atomic(target, "complete old version\n"));
  auto r = core::write_file_atomic(target, std::string(256 * 1024, 'v'));
  const bool full = !r && r.error().code == core::ErrorCode::Io &&
                    r.error().message == target.string() + ": cannot write the file: No space left on device";
  const std::string old = test::slurp(target);
  const std::size_t left = entries(disk);
  // The space the failed temporary took is free again: a small file still fits.
  auto small = core::write_file_atomic(disk / "plan.json", "{}\n");
  REQUIRE(std::system(("umount " + disk.string()).c_str()) == 0);
  REQUIRE(wrote_old);
  CHECK(full);
  CHECK(old == "complete old version\n");
  CHECK(left == 1);
  CHECK(small);
}
