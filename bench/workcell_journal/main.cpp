// What the workcell journal costs: N printer threads each acknowledge `rate` lines per second
// (a paced run, like real printers) with a reservation every reserve_ahead/2 lines, as the
// workcell runner does. Prints CPU time per wall second, commits and their time, for both
// synchronous levels; then the unpaced ceiling (acknowledgements per second on one thread).
//
//   bench_workcell_journal [printers=32] [lines_per_s=600] [seconds=5] [dir=/tmp]

#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <string>
#include <thread>
#include <vector>

#include <sys/resource.h>
#include <unistd.h>

#include <fmt/format.h>

#include <moldcell/devices/journal.hpp>

using namespace moldcell::devices;

namespace {

double cpu_s() {
  rusage u{};
  getrusage(RUSAGE_SELF, &u);
  return u.ru_utime.tv_sec + u.ru_stime.tv_sec + 1e-6 * (u.ru_utime.tv_usec + u.ru_stime.tv_usec);
}

double wall_s() {
  using namespace std::chrono;
  return duration<double>(steady_clock::now().time_since_epoch()).count();
}

JournalJob job(int p, std::size_t count) {
  JournalJob j;
  j.name = fmt::format("job{}", p);
  j.gcode = j.name + ".gcode";
  j.digest = "bench";
  j.command_count = count;
  j.position = p;
  return j;
}

// The pacing alone (sleeps and wake-ups of the printer threads), to subtract from the runs below.
double pacing_cpu(int printers, double rate, double seconds) {
  const std::size_t lines = static_cast<std::size_t>(rate * seconds) + 1;
  const double c0 = cpu_s(), w0 = wall_s();
  std::vector<std::thread> threads;
  for (int p = 0; p < printers; ++p)
    threads.emplace_back([&] {
      const double start = wall_s();
      for (std::size_t i = 0; i < lines; ++i) {
        const double due = start + static_cast<double>(i) / rate;
        const double now = wall_s();
        if (due > now) std::this_thread::sleep_for(std::chrono::duration<double>(due - now));
      }
    });
  for (auto& t : threads) t.join();
  const double per_s = (cpu_s() - c0) / (wall_s() - w0);
  fmt::print("pacing alone: {:.3f} CPU s per wall s\n", per_s);
  return per_s;
}

int paced(int printers, double rate, double seconds, const std::filesystem::path& path,
          const std::string& sync, double baseline) {
  std::filesystem::remove(path);
  JournalParams params;
  params.synchronous = sync;
  auto journal = Journal::open(path, params);
  if (!journal) {
    fmt::print(stderr, "{}\n", journal.error().message);
    return 1;
  }
  auto& jr = **journal;
  const std::size_t lines = static_cast<std::size_t>(rate * seconds) + 1;
  constexpr std::size_t reserve_ahead = 512;
  for (int p = 0; p < printers; ++p) {
    if (!jr.add_job(job(p, lines)) ||
        !jr.start_job(job(p, lines).name, fmt::format("p{}", p), 0, reserve_ahead))
      return 1;
  }
  const double c0 = cpu_s(), w0 = wall_s();
  std::vector<std::thread> threads;
  for (int p = 0; p < printers; ++p)
    threads.emplace_back([&, p] {
      const std::string name = job(p, lines).name;
      std::size_t limit = reserve_ahead;
      const double start = wall_s();
      for (std::size_t i = 0; i < lines; ++i) {
        // Lines arrive in small bursts, as oks do on a 1 ms USB frame.
        const double due = start + static_cast<double>(i) / rate;
        const double now = wall_s();
        if (due > now) std::this_thread::sleep_for(std::chrono::duration<double>(due - now));
        jr.acknowledged(name, i, i + 5);
        if (i + 1 + reserve_ahead / 2 > limit) {
          limit = i + 1 + reserve_ahead;
          if (!jr.reserve(name, limit)) std::abort();
        }
      }
    });
  for (auto& t : threads) t.join();
  if (!jr.flush()) return 1;
  const double cpu = cpu_s() - c0, wall = wall_s() - w0;
  const auto s = jr.stats();
  fmt::print(
      "synchronous={:<6} {} printers x {:.0f} lines/s for {:.1f} s: {:.3f} CPU s per wall s, "
      "journal share {:.1f}% of one core; {} acks, {} batches ({:.1f}/s), {} rows, "
      "{} reservations, {:.3f} s in commits ({:.0f} us per commit, wall)\n",
      sync, printers, rate, wall, cpu / wall, 100 * (cpu / wall - baseline), s.acknowledgements, s.batches,
      s.batches / wall, s.rows_written, s.reservations, s.commit_s,
      1e6 * s.commit_s / std::max<double>(1, static_cast<double>(s.batches + s.reservations)));
  return 0;
}

int unpaced(const std::filesystem::path& path) {
  std::filesystem::remove(path);
  auto journal = Journal::open(path);
  if (!journal) return 1;
  auto& jr = **journal;
  constexpr std::size_t lines = 2'000'000;
  if (!jr.add_job(job(0, lines)) || !jr.start_job("job0", "p0", 0, lines)) return 1;
  const double c0 = cpu_s(), w0 = wall_s();
  for (std::size_t i = 0; i < lines; ++i) jr.acknowledged("job0", i, i);
  if (!jr.flush()) return 1;
  const double wall = wall_s() - w0;
  fmt::print("unpaced: {} acknowledgements in {:.3f} s = {:.2f} M/s on one thread ({:.3f} CPU s)\n", lines,
             wall, lines / wall / 1e6, cpu_s() - c0);
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  const int printers = argc > 1 ? std::atoi(argv[1]) : 32;
  const double rate = argc > 2 ? std::atof(argv[2]) : 600;
  const double seconds = argc > 3 ? std::atof(argv[3]) : 5;
  const std::filesystem::path dir = argc > 4 ? argv[4] : "/tmp";
  const auto path = dir / fmt::format("bench-journal-{}.sqlite", getpid());
  int rc = 0;
  const double baseline = pacing_cpu(printers, rate, seconds);
  for (const char* sync : {"normal", "full"}) rc |= paced(printers, rate, seconds, path, sync, baseline);
  rc |= unpaced(path);
  for (const char* suffix : {"", "-wal", "-shm", ".lock"}) std::filesystem::remove(path.string() + suffix);
  return rc;
}
