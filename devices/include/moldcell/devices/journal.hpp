#pragma once
// The workcell journal: one SQLite file that says, for every job, where it stands — so that a
// controller killed at any instant (SIGKILL, power cut of the host) can be restarted and report
// exactly which line each printer reached.
//
// Two numbers per job bracket what the printer can hold:
//   next_index  every command below it was acknowledged by the firmware (a lower bound: it is
//               written in batches, so it may lag the true acknowledgements by one flush interval);
//   sent_limit  no command at or above it was ever written to the wire (an upper bound: it is
//               raised, durably, before the host may send past it).
// After a crash the printer holds exactly the commands [0, k) for some next_index <= k <=
// sent_limit; the workcell asks the printer for k (see workcell.hpp) and never guesses.
//
// Durability: WAL mode. Acknowledgements commit with the configured `synchronous` level (NORMAL
// by default: a commit survives the death of the process because it is in the OS page cache; a
// power cut of the host may roll back the last few batches, which only makes next_index an older,
// still valid lower bound). Reservations (sent_limit) and state changes always commit with
// synchronous=FULL, because a rolled-back upper bound would be a wrong one; they happen once per
// `reserve_ahead` commands, so the fsync is rare.
//
// Thread-safe: printer threads call acknowledged() concurrently; a flusher thread commits all
// pending acknowledgements of all jobs in one transaction every `flush_interval_s`.

#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <functional>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include <moldcell/core/config.hpp>
#include <moldcell/core/error.hpp>

namespace moldcell::devices {

struct JournalParams {
  /// Longest time an acknowledgement waits in memory before it is committed, s. Range 0.001..10;
  /// default 0.1 (at 600 lines/s per printer that is one row update per printer per batch).
  double flush_interval_s = 0.1;
  /// SQLite synchronous level for acknowledgement batches: "normal" (default; durable against a
  /// process crash) or "full" (also against a host power cut, one fsync per batch).
  std::string synchronous = "normal";
  /// Take an exclusive advisory lock (flock on `<journal>.lock`) so that two controllers never
  /// drive the same workcell; readers (`workcell status`) pass false. Default true.
  bool exclusive = true;
  /// Fault injection (tests): called with the name of each write before it runs ("add_job",
  /// "start_job", "reserve", "flush", "finish_job", "set_position", "host_line",
  /// "request_cancel", "log_event"; "flush" also for the background batches). When it returns
  /// true the write runs with SQLite's `PRAGMA query_only` on, so SQLite itself refuses it
  /// (SQLITE_READONLY) as it refuses a journal on a read-only or failing disk, and the write
  /// returns Io. Called with the journal's lock held: it must not call the journal. Not a config
  /// key. Default empty (no faults).
  std::function<bool(std::string_view write)> fail_write;
};
void describe(JournalParams& p, core::FieldVisitor& v);

enum class JournalJobState {
  Queued,     ///< waiting for a printer
  Printing,   ///< being streamed — or interrupted, if no controller holds the journal
  Done,       ///< every command acknowledged and the stream ended cleanly
  Failed,     ///< the printer or link failed; `message` says why; next_index says how far it got
  Cancelled,  ///< cancelled by the user or by recovery policy
  /// Stopped cleanly by a controller that was told to stop (SIGINT, SIGTERM, SIGHUP): heaters
  /// off, parked; next_index is the command known to have run, and the next `workcell run`
  /// resumes it there (reheat, home X Y, return).
  Interrupted,
};
std::string_view to_string(JournalJobState s);
std::optional<JournalJobState> journal_job_state_from_string(std::string_view s);

struct JournalJob {
  /// Unique job name (the workcell file's job name, "#<copy>" appended for copies).
  std::string name;
  /// G-code file path as given in the workcell file.
  std::string gcode;
  /// Digest of the command list (workcell.hpp: command_digest); a job whose file changed since it
  /// was journalled is never resumed.
  std::string digest;
  std::size_t command_count = 0;
  /// Queue order (lower first).
  int position = 0;
  JournalJobState state = JournalJobState::Queued;
  /// Printer it is (or was last) assigned to; empty when never assigned.
  std::string printer;
  /// Commands [0, next_index) acknowledged (a lower bound, see the top of the file).
  std::size_t next_index = 0;
  /// Wire line number of command next_index - 1; -1 when unknown or next_index is 0.
  std::int64_t last_line_number = -1;
  /// No command with index >= sent_limit was ever sent (an upper bound).
  std::size_t sent_limit = 0;
  /// How many times streaming started (1 for a job printed in one go; resumes add one each).
  int attempts = 0;
  /// Why it failed, was cancelled or how it was resumed.
  std::string message;
  /// Unix time of the last change, s.
  double updated_unix_s = 0;
};

struct JournalEvent {
  double time_unix_s = 0;
  std::string job;
  std::string printer;
  /// "queued", "started", "resumed", "done", "failed", "cancelled", "recovered", "note".
  std::string kind;
  std::string detail;
};

/// Cost counters (for the benchmark and `workcell status -v`).
struct JournalStats {
  std::uint64_t acknowledgements = 0;  ///< acknowledged() calls
  std::uint64_t batches = 0;           ///< acknowledgement transactions committed
  std::uint64_t rows_written = 0;      ///< job rows updated by those transactions
  std::uint64_t reservations = 0;      ///< reserve() commits
  double commit_s = 0;                 ///< wall time spent in all commits, s
};

/// The process id of the controller holding the journal at `path` (its lock); 0 when none
/// does, -1 when one does without having written its pid.
int journal_holder(const std::filesystem::path& path);

class Journal {
 public:
  /// Opens or creates the journal. Errors: Io (cannot create/open; an existing file that is not a
  /// journal — 0 bytes, corrupt, another database — is refused, never started afresh), Device
  /// when `exclusive` and another controller holds the lock (the message names it and its pid).
  static core::Result<std::unique_ptr<Journal>> open(const std::filesystem::path& path,
                                                     JournalParams params = {});
  /// Flushes pending acknowledgements and closes.
  ~Journal();
  Journal(const Journal&) = delete;
  Journal& operator=(const Journal&) = delete;

  /// Adds a job in state Queued. A job of the same name that already exists is left as it is
  /// when its digest matches; otherwise Errors: Config (the file changed under a journalled job).
  core::Result<void> add_job(const JournalJob& job);
  /// All jobs in queue order, with pending acknowledgements applied. Errors: Io.
  core::Result<std::vector<JournalJob>> jobs() const;
  core::Result<std::optional<JournalJob>> job(const std::string& name) const;

  /// The job starts streaming on `printer` from command `first_index` (0 or a resume point):
  /// state Printing, attempts + 1, next_index = first_index, last_line_number = -1 (a new stream
  /// numbers its lines afresh), sent_limit = max(sent_limit, reserve_to). Durable on return.
  /// Errors: Io, InvalidArgument (unknown job).
  core::Result<void> start_job(const std::string& name, const std::string& printer, std::size_t first_index,
                               std::size_t reserve_to);
  /// Raises sent_limit to `limit` (never lowers it). Durable on return. Errors: Io.
  core::Result<void> reserve(const std::string& name, std::size_t limit);
  /// Command `index` was acknowledged as wire line `line_number`. Cheap (memory only); committed
  /// by the next batch. Indices must increase per job.
  void acknowledged(const std::string& name, std::size_t index, std::uint64_t line_number);
  /// Commits pending acknowledgements now. Errors: Io.
  core::Result<void> flush();
  /// Ends the job (Done, Failed, Cancelled, or Queued to give it back to the queue) with
  /// `next_index` acknowledged. Durable on return. Errors: Io.
  core::Result<void> finish_job(const std::string& name, JournalJobState state, std::size_t next_index,
                                const std::string& message);
  /// Sets next_index and last_line_number exactly (recovery, after the printer said where it is).
  /// Durable on return. Errors: Io.
  core::Result<void> set_position(const std::string& name, std::size_t next_index,
                                  std::int64_t last_line_number);

  /// The session numbered wire line `line_number` for itself while streaming job `name` (a
  /// poll, a recovery M105): it is not a command of the job, so recovery must not count it.
  /// Durable on return (the line is written after). start_job forgets a job's host lines.
  /// Errors: Io.
  core::Result<void> host_line(const std::string& name, std::int64_t line_number);
  /// The host lines of job `name` numbered above `after`, ascending. Errors: Io.
  core::Result<std::vector<std::int64_t>> host_lines(const std::string& name, std::int64_t after) const;

  /// The user asks for job `name` to be cancelled (`workcell cancel`). Durable on return; works
  /// on a journal opened with exclusive = false, while a controller runs. The controller that
  /// streams the job stops it cleanly; a job with a request is never started or resumed
  /// (workcell.hpp). Errors: InvalidArgument (no such job), Io.
  core::Result<void> request_cancel(const std::string& name, const std::string& reason);
  /// Cancel requests of jobs still queued or printing: job name -> reason. Errors: Io.
  core::Result<std::map<std::string, std::string>> cancel_requests() const;

  core::Result<void> log_event(const JournalEvent& e);
  /// The last `limit` events, oldest first. Errors: Io.
  core::Result<std::vector<JournalEvent>> events(std::size_t limit = 1000) const;

  JournalStats stats() const;
  const std::filesystem::path& path() const;

  struct Impl;

 private:
  explicit Journal(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

}  // namespace moldcell::devices
