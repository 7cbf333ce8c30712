// The workcell journal: schema, bounds (next_index lower, sent_limit upper), durability across a
// SIGKILL of the writing process, the controller lock, concurrent writers.

#include <catch2/catch.hpp>

#include <csignal>
#include <filesystem>
#include <map>
#include <thread>

#include <sys/wait.h>
#include <unistd.h>

#include <moldcell/devices/journal.hpp>

#include "temp_dir.hpp"

using namespace moldcell;
using namespace moldcell::devices;
using moldcell::test::TempDir;

namespace {

JournalJob job(const std::string& name, int position, std::size_t count = 1000,
               const std::string& digest = "d1") {
  JournalJob j;
  j.name = name;
  j.gcode = name + ".gcode";
  j.digest = digest;
  j.command_count = count;
  j.position = position;
  return j;
}

}  // namespace

TEST_CASE("jobs are added once, in queue order, and a changed file is refused", "[journal]") {
  TempDir dir("moldcell-journal");
  auto journal = Journal::open(dir.path / "j.sqlite");
  REQUIRE(journal);
  auto& jr = **journal;
  REQUIRE(jr.add_job(job("b", 1)));
  REQUIRE(jr.add_job(job("a", 0)));
  REQUIRE(jr.add_job(job("a", 0)));  // same digest: nothing changes
  auto changed = jr.add_job(job("a", 0, 1000, "other"));
  REQUIRE(!changed);
  CHECK(changed.error().code == core::ErrorCode::Config);
  auto rows = jr.jobs();
  REQUIRE(rows);
  REQUIRE(rows->size() == 2);
  CHECK((*rows)[0].name == "a");
  CHECK((*rows)[1].name == "b");
  CHECK((*rows)[0].state == JournalJobState::Queued);
  CHECK(!jr.start_job("nope", "p", 0, 10));
}

TEST_CASE("host lines are kept above the last acknowledgement, and a new stream forgets them", "[journal]") {
  TempDir dir("moldcell-journal");
  auto journal = Journal::open(dir.path / "j.sqlite");
  REQUIRE(journal);
  auto& jr = **journal;
  REQUIRE(jr.add_job(job("part", 0)));
  REQUIRE(jr.start_job("part", "p", 0, 512));
  for (std::size_t i = 0; i < 10; ++i) jr.acknowledged("part", i, 3 + i);  // lines 3..12
  REQUIRE(jr.host_line("part", 13));  // a poll after command 9, then commands on 14, 15
  REQUIRE(jr.host_line("part", 16));
  auto own = jr.host_lines("part", 12);
  REQUIRE(own);
  CHECK(*own == std::vector<std::int64_t>{13, 16});
  jr.acknowledged("part", 10, 14);
  REQUIRE(jr.flush());  // line 14 acknowledged: 13 no longer matters
  own = jr.host_lines("part", -1);
  REQUIRE(own);
  CHECK(*own == std::vector<std::int64_t>{16});
  REQUIRE(jr.start_job("part", "p", 11, 512));  // a new stream numbers afresh
  own = jr.host_lines("part", -1);
  REQUIRE(own);
  CHECK(own->empty());
}

TEST_CASE(
    "cancel requests are durable, readable while a controller holds the journal, and only for live jobs",
    "[journal]") {
  TempDir dir("moldcell-journal");
  const auto path = dir.path / "j.sqlite";
  auto journal = Journal::open(path);
  REQUIRE(journal);
  REQUIRE((*journal)->add_job(job("a", 0)));
  REQUIRE((*journal)->add_job(job("b", 1)));
  {
    auto other = Journal::open(path, JournalParams{.exclusive = false});  // `workcell cancel`
    REQUIRE(other);
    REQUIRE((*other)->request_cancel("a", "clogged"));
    CHECK_FALSE((*other)->request_cancel("nope", "x"));
  }
  auto requests = (*journal)->cancel_requests();
  REQUIRE(requests);
  CHECK(*requests == std::map<std::string, std::string>{{"a", "clogged"}});
  REQUIRE((*journal)->finish_job("a", JournalJobState::Cancelled, 0, "clogged"));
  requests = (*journal)->cancel_requests();
  REQUIRE(requests);
  CHECK(requests->empty());
}

TEST_CASE("acknowledgements, reservations and the end of a job are recorded exactly", "[journal]") {
  TempDir dir("moldcell-journal");
  const auto path = dir.path / "j.sqlite";
  {
    auto journal = Journal::open(path);
    REQUIRE(journal);
    auto& jr = **journal;
    REQUIRE(jr.add_job(job("part", 0)));
    REQUIRE(jr.start_job("part", "sim-a", 0, 512));
    for (std::size_t i = 0; i < 300; ++i) jr.acknowledged("part", i, 5 + i);
    // Pending acknowledgements are visible before they are committed.
    auto pending = jr.job("part");
    REQUIRE(pending);
    CHECK((*pending)->next_index == 300);
    REQUIRE(jr.flush());
    REQUIRE(jr.reserve("part", 900));
    REQUIRE(jr.reserve("part", 700));  // never lowers the bound
    auto row = jr.job("part");
    REQUIRE(row);
    REQUIRE(*row);
    CHECK((*row)->state == JournalJobState::Printing);
    CHECK((*row)->printer == "sim-a");
    CHECK((*row)->next_index == 300);
    CHECK((*row)->last_line_number == 304);
    CHECK((*row)->sent_limit == 900);
    CHECK((*row)->attempts == 1);
    for (std::size_t i = 300; i < 1000; ++i) jr.acknowledged("part", i, 5 + i);
    REQUIRE(jr.finish_job("part", JournalJobState::Done, 1000, ""));
    REQUIRE(jr.log_event({0, "part", "sim-a", "done", "1000 commands"}));
    const auto stats = jr.stats();
    CHECK(stats.acknowledgements == 1000);
    CHECK(stats.reservations == 2);
  }
  // A reader sees what the writer committed.
  auto reader = Journal::open(path, JournalParams{.exclusive = false});
  REQUIRE(reader);
  auto row = (*reader)->job("part");
  REQUIRE(row);
  REQUIRE(*row);
  CHECK((*row)->state == JournalJobState::Done);
  CHECK((*row)->next_index == 1000);
  CHECK((*row)->last_line_number == 1004);
  auto events = (*reader)->events();
  REQUIRE(events);
  REQUIRE(events->size() == 1);
  CHECK(events->front().kind == "done");
}

TEST_CASE("a writer killed with SIGKILL leaves valid bounds behind", "[journal]") {
  TempDir dir("moldcell-journal");
  const auto path = dir.path / "j.sqlite";
  int ready[2];
  REQUIRE(pipe(ready) == 0);
  const pid_t child = fork();
  REQUIRE(child >= 0);
  if (child == 0) {
    // The child is a controller in the middle of a job: reservations and batched acks.
    auto journal = Journal::open(path, JournalParams{.flush_interval_s = 0.01});
    if (!journal) _exit(2);
    auto& jr = **journal;
    if (!jr.add_job(job("part", 0, 100000)) || !jr.start_job("part", "sim-a", 0, 512)) _exit(3);
    std::size_t limit = 512;
    for (std::size_t i = 0;; ++i) {
      jr.acknowledged("part", i, i + 3);
      if (i + 1 + 256 > limit) {
        limit = i + 1 + 512;
        if (!jr.reserve("part", limit)) _exit(4);
      }
      if (i == 5000) {
        const char c = 'x';
        if (write(ready[1], &c, 1) != 1) _exit(5);
      }
      if (i % 64 == 0) std::this_thread::yield();
    }
  }
  close(ready[1]);
  char c = 0;
  REQUIRE(read(ready[0], &c, 1) == 1);
  std::this_thread::sleep_for(std::chrono::milliseconds(50));
  kill(child, SIGKILL);
  int status = 0;
  waitpid(child, &status, 0);
  REQUIRE(WIFSIGNALED(status));
  close(ready[0]);

  auto journal = Journal::open(path);  // the lock died with the child
  REQUIRE(journal);
  auto row = (*journal)->job("part");
  REQUIRE(row);
  REQUIRE(*row);
  const auto& r = **row;
  CHECK(r.state == JournalJobState::Printing);
  CHECK(r.next_index >= 5000);
  // The line number belongs to the same acknowledgement as next_index.
  CHECK(r.last_line_number == static_cast<std::int64_t>(r.next_index - 1 + 3));
  // Upper bound: reserved ahead of every acknowledgement, never more than one reservation ahead.
  CHECK(r.sent_limit >= r.next_index + 256);
  CHECK(r.sent_limit <= r.next_index + 512 + 2000);
}

TEST_CASE("only one controller holds a journal, readers may look at any time", "[journal]") {
  TempDir dir("moldcell-journal");
  const auto path = dir.path / "j.sqlite";
  auto first = Journal::open(path);
  REQUIRE(first);
  REQUIRE((*first)->add_job(job("a", 0)));
  auto second = Journal::open(path);
  REQUIRE(!second);
  CHECK(second.error().code == core::ErrorCode::Device);
  CHECK(second.error().message.find(".lock") != std::string::npos);
  auto reader = Journal::open(path, JournalParams{.exclusive = false});
  REQUIRE(reader);
  auto rows = (*reader)->jobs();
  REQUIRE(rows);
  CHECK(rows->size() == 1);
  auto missing = Journal::open(dir.path / "none.sqlite", JournalParams{.exclusive = false});
  CHECK(!missing);
}

TEST_CASE("many printers acknowledge concurrently without losing any", "[journal]") {
  TempDir dir("moldcell-journal");
  auto journal = Journal::open(dir.path / "j.sqlite", JournalParams{.flush_interval_s = 0.005});
  REQUIRE(journal);
  auto& jr = **journal;
  constexpr int printers = 8;
  constexpr std::size_t lines = 5000;
  for (int p = 0; p < printers; ++p) {
    const std::string name = std::string("job").append(std::to_string(p));
    REQUIRE(jr.add_job(job(name, p, lines)));
    REQUIRE(jr.start_job(name, std::string("p").append(std::to_string(p)), 0, lines));
  }
  std::vector<std::thread> threads;
  for (int p = 0; p < printers; ++p)
    threads.emplace_back([&jr, p] {
      const std::string name = std::string("job").append(std::to_string(p));
      for (std::size_t i = 0; i < lines; ++i) jr.acknowledged(name, i, i);
    });
  for (auto& t : threads) t.join();
  REQUIRE(jr.flush());
  auto rows = jr.jobs();
  REQUIRE(rows);
  for (const auto& r : *rows) {
    CHECK(r.next_index == lines);
    CHECK(r.last_line_number == static_cast<std::int64_t>(lines - 1));
  }
  CHECK(jr.stats().acknowledgements == printers * lines);
  CHECK(jr.stats().batches >= 1);
}
