// The workcell journal on SQLite (see journal.hpp for the bounds it keeps and why).

#include <moldcell/devices/journal.hpp>

#include <chrono>
#include <condition_variable>
#include <cstdlib>
#include <filesystem>
#include <functional>
#include <map>
#include <mutex>
#include <thread>

#include <fcntl.h>
#include <sqlite3.h>
#include <sys/file.h>
#include <unistd.h>

#include <fmt/format.h>

namespace moldcell::devices {
namespace {

using core::ErrorCode;
using core::fail;

constexpr int kSchemaVersion = 1;

constexpr const char* kSchema = R"sql(
CREATE TABLE IF NOT EXISTS meta(key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS jobs(
  name TEXT PRIMARY KEY,
  gcode TEXT NOT NULL,
  digest TEXT NOT NULL,
  command_count INTEGER NOT NULL,
  position INTEGER NOT NULL,
  state TEXT NOT NULL,
  printer TEXT NOT NULL DEFAULT '',
  next_index INTEGER NOT NULL DEFAULT 0,
  last_line_number INTEGER NOT NULL DEFAULT -1,
  sent_limit INTEGER NOT NULL DEFAULT 0,
  attempts INTEGER NOT NULL DEFAULT 0,
  message TEXT NOT NULL DEFAULT '',
  updated REAL NOT NULL);
CREATE TABLE IF NOT EXISTS host_lines(
  job TEXT NOT NULL,
  line INTEGER NOT NULL,
  PRIMARY KEY(job, line));
CREATE TABLE IF NOT EXISTS cancel_requests(
  job TEXT PRIMARY KEY,
  time REAL NOT NULL,
  reason TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS events(
  id INTEGER PRIMARY KEY,
  time REAL NOT NULL,
  job TEXT NOT NULL,
  printer TEXT NOT NULL,
  kind TEXT NOT NULL,
  detail TEXT NOT NULL);
)sql";

double unix_now() {
  using namespace std::chrono;
  return duration<double>(system_clock::now().time_since_epoch()).count();
}

double steady_now() {
  using namespace std::chrono;
  return duration<double>(steady_clock::now().time_since_epoch()).count();
}

// A prepared statement that resets itself after use.
class Statement {
 public:
  Statement() = default;
  Statement(sqlite3* db, const char* sql) {
    if (sqlite3_prepare_v2(db, sql, -1, &stmt_, nullptr) != SQLITE_OK) stmt_ = nullptr;
  }
  ~Statement() { sqlite3_finalize(stmt_); }
  Statement(Statement&& o) noexcept : stmt_(o.stmt_) { o.stmt_ = nullptr; }
  Statement& operator=(Statement&& o) noexcept {
    std::swap(stmt_, o.stmt_);
    return *this;
  }
  bool ok() const { return stmt_ != nullptr; }
  Statement& bind(int i, std::int64_t v) {
    sqlite3_bind_int64(stmt_, i, v);
    return *this;
  }
  Statement& bind(int i, double v) {
    sqlite3_bind_double(stmt_, i, v);
    return *this;
  }
  Statement& bind(int i, const std::string& v) {
    sqlite3_bind_text(stmt_, i, v.data(), static_cast<int>(v.size()), SQLITE_TRANSIENT);
    return *this;
  }
  /// SQLITE_ROW, SQLITE_DONE or an error code.
  int step() { return sqlite3_step(stmt_); }
  void reset() {
    sqlite3_reset(stmt_);
    sqlite3_clear_bindings(stmt_);
  }
  std::int64_t int_at(int i) const { return sqlite3_column_int64(stmt_, i); }
  double double_at(int i) const { return sqlite3_column_double(stmt_, i); }
  std::string text_at(int i) const {
    const auto* t = sqlite3_column_text(stmt_, i);
    return t ? std::string(reinterpret_cast<const char*>(t)) : std::string();
  }

 private:
  sqlite3_stmt* stmt_ = nullptr;
};

struct PendingAck {
  std::size_t next_index;
  std::uint64_t line_number;
};

}  // namespace

std::string_view to_string(JournalJobState s) {
  switch (s) {
    case JournalJobState::Queued:
      return "queued";
    case JournalJobState::Printing:
      return "printing";
    case JournalJobState::Done:
      return "done";
    case JournalJobState::Failed:
      return "failed";
    case JournalJobState::Cancelled:
      return "cancelled";
    case JournalJobState::Interrupted:
      return "interrupted";
  }
  return "queued";
}

std::optional<JournalJobState> journal_job_state_from_string(std::string_view s) {
  for (auto st : {JournalJobState::Queued, JournalJobState::Printing, JournalJobState::Done,
                  JournalJobState::Failed, JournalJobState::Cancelled, JournalJobState::Interrupted})
    if (to_string(st) == s) return st;
  return std::nullopt;
}

void describe(JournalParams& p, core::FieldVisitor& v) {
  v.field("flush_interval_s", p.flush_interval_s, {0.001, 10});
  v.choice("synchronous", p.synchronous, {"normal", "full"});
  v.field("exclusive", p.exclusive);
}

struct Journal::Impl {
  std::filesystem::path path;
  JournalParams params;
  sqlite3* db = nullptr;
  int lock_fd = -1;

  mutable std::mutex mutex;  // guards db, pending, stats
  std::map<std::string, PendingAck> pending;
  JournalStats stats;

  std::condition_variable wake;
  bool stopping = false;
  std::thread flusher;

  ~Impl() {
    {
      std::lock_guard lock(mutex);
      stopping = true;
    }
    wake.notify_all();
    if (flusher.joinable()) flusher.join();
    if (db) {
      std::lock_guard lock(mutex);
      (void)commit_pending_locked();
      sqlite3_close(db);
    }
    if (lock_fd >= 0) ::close(lock_fd);  // releases the flock
  }

  core::Error db_error(const std::string& what) const {
    return core::Error{ErrorCode::Io, fmt::format("{}: {}: {}", path.string(), what, sqlite3_errmsg(db))};
  }

  core::Result<void> exec(const char* sql) {
    char* err = nullptr;
    if (sqlite3_exec(db, sql, nullptr, nullptr, &err) != SQLITE_OK) {
      std::string text = err ? err : "unknown error";
      sqlite3_free(err);
      return fail(ErrorCode::Io, fmt::format("{}: {}", path.string(), text));
    }
    return {};
  }

  // JournalParams::fail_write: while alive, SQLite refuses every write (query_only) when the
  // hook says the write named `what` fails.
  class InjectedFault {
   public:
    InjectedFault(Impl& impl, std::string_view what)
        : impl_(impl), on_(impl.params.fail_write && impl.params.fail_write(what)) {
      if (on_) (void)impl_.exec("PRAGMA query_only=ON");
    }
    ~InjectedFault() {
      if (on_) (void)impl_.exec("PRAGMA query_only=OFF");
    }
    InjectedFault(const InjectedFault&) = delete;
    InjectedFault& operator=(const InjectedFault&) = delete;

   private:
    Impl& impl_;
    bool on_;
  };

  // Runs `body` in one transaction at the given synchronous level. Caller holds the mutex.
  template <class Body>
  core::Result<void> transaction(bool full_sync, Body&& body) {
    const double t0 = steady_now();
    const bool switch_sync = full_sync && params.synchronous != "full";
    if (switch_sync)
      if (auto r = exec("PRAGMA synchronous=FULL"); !r) return r;
    if (auto r = exec("BEGIN IMMEDIATE"); !r) return r;
    core::Result<void> r = body();
    if (r) r = exec("COMMIT");
    if (!r) (void)exec("ROLLBACK");
    if (switch_sync) (void)exec("PRAGMA synchronous=NORMAL");
    stats.commit_s += steady_now() - t0;
    return r;
  }

  // Writes the pending acknowledgements inside the caller's transaction.
  core::Result<void> write_pending_locked() {
    Statement st(db,
                 "UPDATE jobs SET next_index=MAX(next_index,?1), last_line_number=?2, updated=?3 "
                 "WHERE name=?4 AND state='printing'");
    if (!st.ok()) return tl::unexpected(db_error("cannot prepare the acknowledgement update"));
    const double now = unix_now();
    for (const auto& [name, ack] : pending) {
      st.bind(1, static_cast<std::int64_t>(ack.next_index))
          .bind(2, static_cast<std::int64_t>(ack.line_number))
          .bind(3, now)
          .bind(4, name);
      if (st.step() != SQLITE_DONE) return tl::unexpected(db_error("cannot record acknowledgements"));
      st.reset();
      ++stats.rows_written;
      // Host lines at or below the acknowledged line no longer matter for the mapping.
      Statement prune(db, "DELETE FROM host_lines WHERE job=?1 AND line<=?2");
      prune.bind(1, name).bind(2, static_cast<std::int64_t>(ack.line_number));
      if (!prune.ok() || prune.step() != SQLITE_DONE)
        return tl::unexpected(db_error("cannot prune host lines"));
    }
    return {};
  }

  core::Result<void> commit_pending_locked() {
    if (pending.empty()) return {};
    InjectedFault fault(*this, "flush");
    auto r = transaction(false, [&] { return write_pending_locked(); });
    if (r) {
      ++stats.batches;
      pending.clear();
    }
    return r;
  }

  void run_flusher() {
    std::unique_lock lock(mutex);
    while (!stopping) {
      wake.wait_for(lock, std::chrono::duration<double>(params.flush_interval_s));
      // A failed batch stays pending and is retried; flush() and finish_job() report the error.
      (void)commit_pending_locked();
    }
  }

  core::Result<JournalJob> read_row(Statement& st) const {
    JournalJob j;
    j.name = st.text_at(0);
    j.gcode = st.text_at(1);
    j.digest = st.text_at(2);
    j.command_count = static_cast<std::size_t>(st.int_at(3));
    j.position = static_cast<int>(st.int_at(4));
    const auto state = journal_job_state_from_string(st.text_at(5));
    if (!state)
      return fail(ErrorCode::Io, fmt::format("{}: job {} has an unknown state", path.string(), j.name));
    j.state = *state;
    j.printer = st.text_at(6);
    j.next_index = static_cast<std::size_t>(st.int_at(7));
    j.last_line_number = st.int_at(8);
    j.sent_limit = static_cast<std::size_t>(st.int_at(9));
    j.attempts = static_cast<int>(st.int_at(10));
    j.message = st.text_at(11);
    j.updated_unix_s = st.double_at(12);
    if (auto it = pending.find(j.name);
        it != pending.end() && j.state == JournalJobState::Printing && it->second.next_index > j.next_index) {
      j.next_index = it->second.next_index;
      j.last_line_number = static_cast<std::int64_t>(it->second.line_number);
    }
    return j;
  }

  core::Result<std::vector<JournalJob>> select(const char* where, const std::string* arg) const {
    const std::string sql = fmt::format(
        "SELECT name,gcode,digest,command_count,position,state,printer,next_index,last_line_number,"
        "sent_limit,attempts,message,updated FROM jobs {} ORDER BY position, name",
        where);
    Statement st(db, sql.c_str());
    if (!st.ok()) return tl::unexpected(db_error("cannot read jobs"));
    if (arg) st.bind(1, *arg);
    std::vector<JournalJob> out;
    int rc;
    while ((rc = st.step()) == SQLITE_ROW) {
      auto j = read_row(st);
      if (!j) return tl::unexpected(j.error());
      out.push_back(std::move(*j));
    }
    if (rc != SQLITE_DONE) return tl::unexpected(db_error("cannot read jobs"));
    return out;
  }

  core::Result<void> update_one(const char* sql, const std::function<void(Statement&)>& bind,
                                const std::string& name) {
    return transaction(true, [&]() -> core::Result<void> {
      Statement st(db, sql);
      if (!st.ok()) return tl::unexpected(db_error("cannot prepare an update"));
      bind(st);
      if (st.step() != SQLITE_DONE) return tl::unexpected(db_error("cannot update job " + name));
      if (sqlite3_changes(db) != 1)
        return fail(ErrorCode::InvalidArgument, fmt::format("{}: no job named {}", path.string(), name));
      return {};
    });
  }
};

core::Result<std::unique_ptr<Journal>> Journal::open(const std::filesystem::path& path,
                                                     JournalParams params) {
  auto impl = std::make_unique<Impl>();
  impl->path = path;
  impl->params = params;
  if (params.exclusive) {
    std::error_code ec;
    if (path.has_parent_path()) std::filesystem::create_directories(path.parent_path(), ec);
    const std::string lock_path = path.string() + ".lock";
    impl->lock_fd = ::open(lock_path.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644);
    if (impl->lock_fd < 0) return fail(ErrorCode::Io, lock_path + ": cannot create the journal lock file");
    if (::flock(impl->lock_fd, LOCK_EX | LOCK_NB) != 0) {
      const int pid = journal_holder(path);
      return fail(ErrorCode::Device,
                  fmt::format("{}: another workcell controller{} is running on this journal (its "
                              "lock is held)",
                              lock_path, pid > 0 ? fmt::format(" (pid {})", pid) : ""));
    }
    // The holder's pid, for `workcell status`.
    const std::string pid = std::to_string(::getpid()) + "\n";
    if (::ftruncate(impl->lock_fd, 0) != 0 || ::pwrite(impl->lock_fd, pid.data(), pid.size(), 0) < 0)
      return fail(ErrorCode::Io, lock_path + ": cannot write the journal lock file");
  }
  std::error_code size_ec;
  const bool existed = std::filesystem::exists(path, size_ec);
  if (existed && std::filesystem::file_size(path, size_ec) == 0 && !size_ec)
    return fail(ErrorCode::Io, path.string() +
                                   ": the journal is empty (0 bytes), not a journal; it will not be "
                                   "started afresh (that would reprint every finished job): move it "
                                   "away to start a new one");
  const int flags = params.exclusive ? (SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE) : SQLITE_OPEN_READWRITE;
  if (sqlite3_open_v2(path.c_str(), &impl->db, flags | SQLITE_OPEN_FULLMUTEX, nullptr) != SQLITE_OK) {
    auto e = impl->db ? impl->db_error("cannot open the journal") : core::Error{ErrorCode::Io, path.string()};
    if (!params.exclusive) e.code = ErrorCode::FileNotFound;
    return tl::unexpected(e);
  }
  sqlite3_busy_timeout(impl->db, 5000);
  // WAL: readers (workcell status) never block the controller, and a commit is one append.
  if (auto r = impl->exec("PRAGMA journal_mode=WAL"); !r) return tl::unexpected(r.error());
  if (auto r =
          impl->exec(params.synchronous == "full" ? "PRAGMA synchronous=FULL" : "PRAGMA synchronous=NORMAL");
      !r)
    return tl::unexpected(r.error());
  if (existed) {
    // An existing file must already be a journal: never create a fresh one inside it.
    Statement meta(impl->db, "SELECT value FROM meta WHERE key='schema_version'");
    if (!meta.ok() || meta.step() != SQLITE_ROW)
      return fail(ErrorCode::Io, path.string() +
                                     ": not a moldcell workcell journal (corrupt, or another file); it "
                                     "will not be started afresh: move it away to start a new one");
  }
  if (params.exclusive) {
    if (auto r = impl->exec(kSchema); !r) return tl::unexpected(r.error());
    Statement st(impl->db, "INSERT OR IGNORE INTO meta(key,value) VALUES('schema_version',?1)");
    st.bind(1, std::to_string(kSchemaVersion));
    if (!st.ok() || st.step() != SQLITE_DONE)
      return tl::unexpected(impl->db_error("cannot initialise the journal"));
  }
  Statement version(impl->db, "SELECT value FROM meta WHERE key='schema_version'");
  if (!version.ok() || version.step() != SQLITE_ROW)
    return fail(ErrorCode::Io, path.string() + ": not a moldcell workcell journal");
  if (version.text_at(0) != std::to_string(kSchemaVersion))
    return fail(ErrorCode::Io, fmt::format("{}: journal schema {} is not the supported {}", path.string(),
                                           version.text_at(0), kSchemaVersion));
  if (params.exclusive) {
    Impl* raw = impl.get();
    impl->flusher = std::thread([raw] { raw->run_flusher(); });
  }
  return std::unique_ptr<Journal>(new Journal(std::move(impl)));
}

int journal_holder(const std::filesystem::path& path) {
  const std::string lock_path = path.string() + ".lock";
  const int fd = ::open(lock_path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) return 0;
  int pid = 0;
  if (::flock(fd, LOCK_SH | LOCK_NB) != 0) {
    char buf[32] = {};
    if (::pread(fd, buf, sizeof buf - 1, 0) > 0) pid = std::atoi(buf);
    if (pid <= 0) pid = -1;  // held, by a process that did not say which
  } else {
    ::flock(fd, LOCK_UN);
  }
  ::close(fd);
  return pid;
}

Journal::Journal(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
Journal::~Journal() = default;

core::Result<void> Journal::add_job(const JournalJob& job) {
  std::lock_guard lock(impl_->mutex);
  Impl::InjectedFault fault(*impl_, "add_job");
  auto existing = impl_->select("WHERE name=?1", &job.name);
  if (!existing) return tl::unexpected(existing.error());
  if (!existing->empty()) {
    if ((*existing)[0].digest == job.digest) return {};
    return fail(ErrorCode::Config,
                fmt::format("{}: job {} was journalled for a different {} (the file changed); "
                            "use a new job name or a new journal",
                            impl_->path.string(), job.name, job.gcode));
  }
  return impl_->transaction(true, [&]() -> core::Result<void> {
    Statement st(impl_->db,
                 "INSERT INTO jobs(name,gcode,digest,command_count,position,state,updated) "
                 "VALUES(?1,?2,?3,?4,?5,'queued',?6)");
    st.bind(1, job.name).bind(2, job.gcode).bind(3, job.digest);
    st.bind(4, static_cast<std::int64_t>(job.command_count)).bind(5, static_cast<std::int64_t>(job.position));
    st.bind(6, unix_now());
    if (!st.ok() || st.step() != SQLITE_DONE)
      return tl::unexpected(impl_->db_error("cannot add job " + job.name));
    return {};
  });
}

core::Result<std::vector<JournalJob>> Journal::jobs() const {
  std::lock_guard lock(impl_->mutex);
  return impl_->select("", nullptr);
}

core::Result<std::optional<JournalJob>> Journal::job(const std::string& name) const {
  std::lock_guard lock(impl_->mutex);
  auto rows = impl_->select("WHERE name=?1", &name);
  if (!rows) return tl::unexpected(rows.error());
  if (rows->empty()) return std::optional<JournalJob>();
  return std::optional<JournalJob>((*rows)[0]);
}

core::Result<void> Journal::start_job(const std::string& name, const std::string& printer,
                                      std::size_t first_index, std::size_t reserve_to) {
  std::lock_guard lock(impl_->mutex);
  Impl::InjectedFault fault(*impl_, "start_job");
  impl_->pending.erase(name);
  Statement forget(impl_->db, "DELETE FROM host_lines WHERE job=?1");
  forget.bind(1, name);
  if (!forget.ok() || forget.step() != SQLITE_DONE)
    return tl::unexpected(impl_->db_error("cannot reset host lines"));
  return impl_->update_one(
      "UPDATE jobs SET state='printing', printer=?1, next_index=?2, sent_limit=MAX(sent_limit,?3), "
      "attempts=attempts+1, message='', updated=?4, last_line_number=-1 WHERE name=?5",
      [&](Statement& st) {
        st.bind(1, printer).bind(2, static_cast<std::int64_t>(first_index));
        st.bind(3, static_cast<std::int64_t>(std::max(reserve_to, first_index)))
            .bind(4, unix_now())
            .bind(5, name);
      },
      name);
}

core::Result<void> Journal::reserve(const std::string& name, std::size_t limit) {
  std::lock_guard lock(impl_->mutex);
  Impl::InjectedFault fault(*impl_, "reserve");
  ++impl_->stats.reservations;
  // Pending acknowledgements ride along in the same transaction: the fsync is paid anyway, and
  // both bounds move together.
  auto r = impl_->transaction(true, [&]() -> core::Result<void> {
    if (auto w = impl_->write_pending_locked(); !w) return w;
    Statement st(impl_->db, "UPDATE jobs SET sent_limit=MAX(sent_limit,?1), updated=?2 WHERE name=?3");
    st.bind(1, static_cast<std::int64_t>(limit)).bind(2, unix_now()).bind(3, name);
    if (!st.ok() || st.step() != SQLITE_DONE)
      return tl::unexpected(impl_->db_error("cannot reserve for " + name));
    if (sqlite3_changes(impl_->db) != 1)
      return fail(ErrorCode::InvalidArgument, fmt::format("{}: no job named {}", impl_->path.string(), name));
    return {};
  });
  if (r) impl_->pending.clear();
  return r;
}

void Journal::acknowledged(const std::string& name, std::size_t index, std::uint64_t line_number) {
  std::lock_guard lock(impl_->mutex);
  ++impl_->stats.acknowledgements;
  auto& p = impl_->pending[name];
  p.next_index = index + 1;
  p.line_number = line_number;
}

core::Result<void> Journal::flush() {
  std::lock_guard lock(impl_->mutex);
  return impl_->commit_pending_locked();
}

core::Result<void> Journal::finish_job(const std::string& name, JournalJobState state, std::size_t next_index,
                                       const std::string& message) {
  std::lock_guard lock(impl_->mutex);
  Impl::InjectedFault fault(*impl_, "finish_job");
  std::int64_t line = -1;
  if (auto it = impl_->pending.find(name); it != impl_->pending.end()) {
    if (it->second.next_index == next_index) line = static_cast<std::int64_t>(it->second.line_number);
    impl_->pending.erase(it);
  }
  return impl_->update_one(
      "UPDATE jobs SET state=?1, next_index=?2, message=?3, updated=?4, "
      "last_line_number=CASE WHEN ?5>=0 THEN ?5 WHEN ?2=next_index THEN last_line_number ELSE -1 END WHERE "
      "name=?6",
      [&](Statement& st) {
        st.bind(1, std::string(to_string(state))).bind(2, static_cast<std::int64_t>(next_index));
        st.bind(3, message).bind(4, unix_now()).bind(5, line).bind(6, name);
      },
      name);
}

core::Result<void> Journal::set_position(const std::string& name, std::size_t next_index,
                                         std::int64_t last_line_number) {
  std::lock_guard lock(impl_->mutex);
  Impl::InjectedFault fault(*impl_, "set_position");
  impl_->pending.erase(name);
  return impl_->update_one(
      "UPDATE jobs SET next_index=?1, last_line_number=?2, updated=?3 WHERE name=?4",
      [&](Statement& st) {
        st.bind(1, static_cast<std::int64_t>(next_index))
            .bind(2, last_line_number)
            .bind(3, unix_now())
            .bind(4, name);
      },
      name);
}

core::Result<void> Journal::host_line(const std::string& name, std::int64_t line_number) {
  std::lock_guard lock(impl_->mutex);
  Impl::InjectedFault fault(*impl_, "host_line");
  return impl_->transaction(true, [&]() -> core::Result<void> {
    Statement st(impl_->db, "INSERT OR IGNORE INTO host_lines(job,line) VALUES(?1,?2)");
    st.bind(1, name).bind(2, line_number);
    if (!st.ok() || st.step() != SQLITE_DONE)
      return tl::unexpected(impl_->db_error("cannot record a host line"));
    return {};
  });
}

core::Result<std::vector<std::int64_t>> Journal::host_lines(const std::string& name,
                                                            std::int64_t after) const {
  std::lock_guard lock(impl_->mutex);
  Statement st(impl_->db, "SELECT line FROM host_lines WHERE job=?1 AND line>?2 ORDER BY line");
  if (!st.ok()) return tl::unexpected(impl_->db_error("cannot read host lines"));
  st.bind(1, name).bind(2, after);
  std::vector<std::int64_t> out;
  int rc;
  while ((rc = st.step()) == SQLITE_ROW) out.push_back(st.int_at(0));
  if (rc != SQLITE_DONE) return tl::unexpected(impl_->db_error("cannot read host lines"));
  return out;
}

core::Result<void> Journal::request_cancel(const std::string& name, const std::string& reason) {
  std::lock_guard lock(impl_->mutex);
  Impl::InjectedFault fault(*impl_, "request_cancel");
  // A journal written before cancel requests existed gets the table here (readers open it too).
  if (auto r =
          impl_->exec("CREATE TABLE IF NOT EXISTS cancel_requests(job TEXT PRIMARY KEY, time REAL NOT NULL, "
                      "reason TEXT NOT NULL)");
      !r)
    return r;
  auto rows = impl_->select("WHERE name=?1", &name);
  if (!rows) return tl::unexpected(rows.error());
  if (rows->empty())
    return fail(ErrorCode::InvalidArgument, fmt::format("{}: no job named {}", impl_->path.string(), name));
  return impl_->transaction(true, [&]() -> core::Result<void> {
    Statement st(impl_->db, "INSERT OR REPLACE INTO cancel_requests(job,time,reason) VALUES(?1,?2,?3)");
    st.bind(1, name).bind(2, unix_now()).bind(3, reason);
    if (!st.ok() || st.step() != SQLITE_DONE)
      return tl::unexpected(impl_->db_error("cannot request a cancel"));
    return {};
  });
}

core::Result<std::map<std::string, std::string>> Journal::cancel_requests() const {
  std::lock_guard lock(impl_->mutex);
  std::map<std::string, std::string> out;
  Statement st(impl_->db,
               "SELECT c.job, c.reason FROM cancel_requests c JOIN jobs j ON j.name = c.job "
               "WHERE j.state IN ('queued','printing','interrupted')");
  if (!st.ok()) return tl::unexpected(impl_->db_error("cannot read cancel requests"));
  int rc;
  while ((rc = st.step()) == SQLITE_ROW) out[st.text_at(0)] = st.text_at(1);
  if (rc != SQLITE_DONE) return tl::unexpected(impl_->db_error("cannot read cancel requests"));
  return out;
}

core::Result<void> Journal::log_event(const JournalEvent& e) {
  std::lock_guard lock(impl_->mutex);
  Impl::InjectedFault fault(*impl_, "log_event");
  return impl_->transaction(false, [&]() -> core::Result<void> {
    Statement st(impl_->db, "INSERT INTO events(time,job,printer,kind,detail) VALUES(?1,?2,?3,?4,?5)");
    st.bind(1, e.time_unix_s > 0 ? e.time_unix_s : unix_now()).bind(2, e.job).bind(3, e.printer);
    st.bind(4, e.kind).bind(5, e.detail);
    if (!st.ok() || st.step() != SQLITE_DONE) return tl::unexpected(impl_->db_error("cannot log an event"));
    return {};
  });
}

core::Result<std::vector<JournalEvent>> Journal::events(std::size_t limit) const {
  std::lock_guard lock(impl_->mutex);
  Statement st(impl_->db,
               "SELECT time,job,printer,kind,detail FROM "
               "(SELECT * FROM events ORDER BY id DESC LIMIT ?1) ORDER BY id");
  if (!st.ok()) return tl::unexpected(impl_->db_error("cannot read events"));
  st.bind(1, static_cast<std::int64_t>(limit));
  std::vector<JournalEvent> out;
  int rc;
  while ((rc = st.step()) == SQLITE_ROW)
    out.push_back({st.double_at(0), st.text_at(1), st.text_at(2), st.text_at(3), st.text_at(4)});
  if (rc != SQLITE_DONE) return tl::unexpected(impl_->db_error("cannot read events"));
  return out;
}

JournalStats Journal::stats() const {
  std::lock_guard lock(impl_->mutex);
  return impl_->stats;
}

const std::filesystem::path& Journal::path() const {
  return impl_->path;
}

}  // namespace moldcell::devices
