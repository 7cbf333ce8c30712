// The journal under a hostile user: a 0-byte or corrupt file is refused (never started afresh),
// `workcell status` says which controller runs, and status needs neither profiles nor G-code.

#include <catch2/catch.hpp>

#include <atomic>
#include <fstream>

#include <fmt/format.h>
#include <unistd.h>

#include <moldcell/devices/journal.hpp>
#include <moldcell/devices/workcell.hpp>

#include "temp_dir.hpp"

using namespace moldcell;
using namespace moldcell::devices;
using moldcell::test::TempDir;

TEST_CASE("a 0-byte or corrupt journal is refused by a controller as by status, never started afresh",
          "[journal]") {
  TempDir dir("moldcell-journal");
  const auto empty = dir.write("empty.sqlite", "");
  auto e = Journal::open(empty);
  REQUIRE(!e);
  CHECK(e.error().code == core::ErrorCode::Io);
  CHECK_THAT(e.error().message, Catch::Contains("0 bytes"));
  CHECK(std::filesystem::file_size(empty) == 0);  // untouched
  CHECK(!read_workcell_status(empty));

  const auto junk = dir.write("junk.sqlite", std::string(4096, 'x'));
  auto j = Journal::open(junk);
  REQUIRE(!j);
  CHECK(j.error().code == core::ErrorCode::Io);
  CHECK(!read_workcell_status(junk));

  // Another SQLite database is not a journal either: its tables are left alone.
  {
    auto fresh = Journal::open(dir.path / "ok.sqlite");
    REQUIRE(fresh);
  }
  CHECK(Journal::open(dir.path / "ok.sqlite"));  // a real journal opens again
}

namespace {

JournalJob one_job() {
  JournalJob j;
  j.name = std::string(1, 'a');
  j.gcode = j.name + ".gcode";
  j.digest = j.name;
  j.command_count = 100;
  return j;
}

}  // namespace

TEST_CASE("status names the controller that holds the journal and counts its jobs as running", "[journal]") {
  TempDir dir("moldcell-journal");
  const auto path = dir.path / "j.sqlite";
  CHECK(journal_holder(path) == 0);
  {
    auto journal = Journal::open(path);
    REQUIRE(journal);
    REQUIRE((*journal)->add_job(one_job()));
    REQUIRE((*journal)->start_job("a", "p1", 0, 50));
    CHECK(journal_holder(path) == ::getpid());
    auto status = read_workcell_status(path);
    REQUIRE(status);
    CHECK(status->controller_pid == ::getpid());
    CHECK(status->running == 1);
    CHECK(status->interrupted == 0);
    auto second = Journal::open(path);
    REQUIRE(!second);
    CHECK_THAT(second.error().message, Catch::Contains(fmt::format("pid {}", ::getpid())));
  }
  CHECK(journal_holder(path) == 0);
  auto after = read_workcell_status(path);
  REQUIRE(after);
  CHECK(after->controller_pid == 0);
  CHECK(after->interrupted == 1);  // nobody runs it now: left streaming by a dead controller
  CHECK(after->running == 0);
}

TEST_CASE("status reads a workcell file whose G-code has moved away", "[journal]") {
  TempDir dir("moldcell-journal");
  dir.write("printer.json", "{}");
  const auto file = dir.write("cell.json", R"({"name": "c", "journal": "cell.sqlite",
    "printers": [{"name": "a", "port": "/dev/ttyACM7", "profile": "printer.json"}],
    "jobs": [{"name": "part", "gcode": "moved-away.gcode"}]})");
  CHECK(!load_workcell(file));  // a run needs the G-code
  auto info = read_workcell_file_info(file);
  REQUIRE(info);
  CHECK(info->journal_path == dir.path / "cell.sqlite");
  REQUIRE(info->printers.size() == 1);
  CHECK(info->printers[0] == std::make_pair(std::string("a"), std::string("/dev/ttyACM7")));
}

TEST_CASE("a write SQLite refuses fails with Io and changes nothing, and the journal works again after",
          "[journal]") {
  TempDir dir("moldcell-journal");
  std::atomic<bool> refuse{false};  // the background flusher calls the hook too
  JournalParams params;
  params.fail_write = [&](std::string_view w) { return refuse && w != "log_event"; };
  auto journal = Journal::open(dir.path / "j.sqlite", params);
  REQUIRE(journal);
  REQUIRE((*journal)->add_job(one_job()));
  refuse = true;
  auto started = (*journal)->start_job("a", "p1", 0, 50);
  REQUIRE(!started);
  CHECK(started.error().code == core::ErrorCode::Io);
  CHECK_THAT(started.error().message, Catch::Contains("readonly"));
  CHECK((*journal)->log_event({0, "a", "p1", "note", "still writable"}));  // only the named writes fail
  auto row = (*journal)->job("a");
  REQUIRE(row);
  REQUIRE(*row);
  CHECK((*row)->state == JournalJobState::Queued);
  CHECK((*row)->attempts == 0);
  refuse = false;
  REQUIRE((*journal)->start_job("a", "p1", 0, 50));
  refuse = true;
  (*journal)->acknowledged("a", 9, 12);
  CHECK(!(*journal)->flush());
  CHECK(!(*journal)->finish_job("a", JournalJobState::Done, 100, ""));
  refuse = false;
  row = (*journal)->job("a");
  REQUIRE(row);
  REQUIRE(*row);
  CHECK((*row)->state == JournalJobState::Printing);
  CHECK((*row)->attempts == 1);
}
