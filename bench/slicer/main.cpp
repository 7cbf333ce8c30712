// Our slicer against PrusaSlicer on the same settings. For each model it slices with our engine
// (the moldcell binary run as a child: `moldcell slice MODEL --printer P --material M
// [--config C] -o OUT.gcode`) and with PrusaSlicer (slice_with_prusaslicer, the settings
// translated by prusaslicer_config), --runs times each, interleaved so that a change in the
// machine's load hits both alike, and prints per engine: median wall time, median peak resident
// memory (ru_maxrss of the child from wait4), median CPU time (steadier than wall time on a
// shared machine), G-code lines, the engine's own print-time estimate
// (ours from `;TIME:`, PrusaSlicer's from `estimated printing time (normal mode)`), the estimate
// of our gcode_estimate on both programs (so that a difference of estimators is told apart from
// a difference of paths), filament used (mm, from each footer), and the ratios. Not a timed test.
//
//   bench_slicer [--runs N] [--printer FILE] [--material FILE] [--config FILE] MODEL...
//
// Both children are forked from this small process, so their ru_maxrss is their own.

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <optional>
#include <sstream>
#include <string>
#include <string_view>
#include <variant>
#include <vector>

#include <fcntl.h>
#include <malloc.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <fmt/format.h>

#include <moldcell/core/config.hpp>
#include <moldcell/core/profiles.hpp>
#include <moldcell/fabrication/gcode_estimate.hpp>
#include <moldcell/fabrication/prusaslicer.hpp>
#include <moldcell/fabrication/slicer.hpp>

#ifndef MOLDCELL_BINARY
#define MOLDCELL_BINARY "moldcell"
#endif
#ifndef MOLDCELL_SOURCE_DIR
#define MOLDCELL_SOURCE_DIR "."
#endif

extern char** environ;

using namespace moldcell;
namespace fs = std::filesystem;

namespace {

struct ChildRun {
  bool ok = false;
  double wall_s = 0;
  double cpu_s = 0;
  long peak_rss_kb = 0;
  std::string message;  ///< why it failed
};

// What one program says about itself, and what our estimator says about it.
struct GcodeFigures {
  std::size_t lines = 0;
  std::optional<double> own_estimate_s;
  std::optional<double> our_estimate_s;
  std::optional<double> filament_mm;
};

struct EngineFigures {
  std::vector<double> wall_s;
  std::vector<double> cpu_s;
  std::vector<double> rss_mb;
  GcodeFigures gcode;  ///< of the last successful run (the program does not change between runs)
  std::string failure;
};

double median(std::vector<double> v) {
  if (v.empty()) return 0;
  std::sort(v.begin(), v.end());
  return v.size() % 2 ? v[v.size() / 2] : (v[v.size() / 2 - 1] + v[v.size() / 2]) / 2;
}

std::string read_text(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  std::ostringstream ss;
  ss << in.rdbuf();
  return std::move(ss).str();
}

std::string tail(const std::string& text, std::size_t lines) {
  std::size_t at = text.size();
  while (at > 0 && (text[at - 1] == '\n' || text[at - 1] == ' ')) --at;
  std::size_t start = at;
  for (std::size_t n = 0; start > 0 && n < lines; --start)
    if (text[start - 1] == '\n' && ++n == lines) break;
  return text.substr(start, at - start);
}

double cpu_seconds(const struct rusage& u) {
  return static_cast<double>(u.ru_utime.tv_sec + u.ru_stime.tv_sec) +
         static_cast<double>(u.ru_utime.tv_usec + u.ru_stime.tv_usec) * 1e-6;
}

// Runs argv (argv[0] a path) with stdout and stderr to `log`, waits, measures.
ChildRun run_child(const std::vector<std::string>& args, const fs::path& log) {
  ChildRun run;
  std::vector<std::string> owned = args;
  std::vector<char*> argv;
  for (auto& a : owned) argv.push_back(a.data());
  argv.push_back(nullptr);
  const int fd = ::open(log.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd < 0) {
    run.message = fmt::format("cannot create {}: {}", log.string(), std::strerror(errno));
    return run;
  }
  // The child's ru_maxrss starts at what this process has resident when it forks: give the
  // freed heap (the last program read) back first.
  ::malloc_trim(0);
  const auto start = std::chrono::steady_clock::now();
  const pid_t pid = ::fork();
  if (pid == 0) {
    ::dup2(fd, STDOUT_FILENO);
    ::dup2(fd, STDERR_FILENO);
    ::execve(argv[0], argv.data(), environ);
    ::_exit(127);
  }
  ::close(fd);
  if (pid < 0) {
    run.message = fmt::format("fork failed: {}", std::strerror(errno));
    return run;
  }
  int status = 0;
  struct rusage usage {};
  while (::wait4(pid, &status, 0, &usage) < 0 && errno == EINTR) {
  }
  run.wall_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  run.peak_rss_kb = usage.ru_maxrss;
  run.cpu_s = cpu_seconds(usage);
  if (WIFEXITED(status) && WEXITSTATUS(status) == 0) {
    run.ok = true;
  } else {
    const std::string how = WIFSIGNALED(status) ? fmt::format("killed by signal {}", WTERMSIG(status))
                                                : fmt::format("exit status {}", WEXITSTATUS(status));
    run.message = fmt::format("{} {}: {}", args[0], how, tail(read_text(log), 3));
  }
  return run;
}

// The number that follows `key` (after blanks, '=' or ':'), on the first line holding `key`.
std::optional<double> number_after(std::string_view text, std::string_view key) {
  const auto at = text.find(key);
  if (at == std::string_view::npos) return std::nullopt;
  const auto eol = text.find('\n', at);
  std::string rest(text.substr(at + key.size(), eol == std::string_view::npos ? eol : eol - at - key.size()));
  const char* p = rest.c_str();
  while (*p == ' ' || *p == '=' || *p == ':') ++p;
  char* end = nullptr;
  const double v = std::strtod(p, &end);
  if (end == p) return std::nullopt;
  return v;
}

// "1d 2h 3m 4s" (PrusaSlicer's footer), s.
std::optional<double> parse_duration(std::string_view text) {
  double total = 0;
  bool any = false;
  std::string s(text);
  const char* p = s.c_str();
  while (*p) {
    char* end = nullptr;
    const double v = std::strtod(p, &end);
    if (end == p) {
      ++p;
      continue;
    }
    const char unit = *end;
    const double scale = unit == 'd' ? 86400 : unit == 'h' ? 3600 : unit == 'm' ? 60 : unit == 's' ? 1 : 0;
    if (scale == 0) break;
    total += v * scale;
    any = true;
    p = end + 1;
  }
  return any ? std::optional<double>(total) : std::nullopt;
}

GcodeFigures figures_of(std::string_view gcode, const core::PrinterProfile& printer) {
  GcodeFigures f;
  f.lines = static_cast<std::size_t>(std::count(gcode.begin(), gcode.end(), '\n'));
  if (!gcode.empty() && gcode.back() != '\n') ++f.lines;
  // Our header: ";TIME:<s>"; PrusaSlicer's footer: "; estimated printing time (normal mode) = 1h 2m 3s".
  f.own_estimate_s = number_after(gcode, ";TIME:");
  const std::string_view prusa_key = "; estimated printing time (normal mode) =";
  if (auto at = gcode.find(prusa_key); !f.own_estimate_s && at != std::string_view::npos) {
    const auto eol = gcode.find('\n', at);
    f.own_estimate_s = parse_duration(gcode.substr(at + prusa_key.size(), eol - at - prusa_key.size()));
  }
  if (auto mm = number_after(gcode, "filament used [mm]"))
    f.filament_mm = mm;
  else if (auto m = number_after(gcode, ";Filament used:"))
    f.filament_mm = *m * 1000;  // Cura style, m
  if (auto e = fabrication::estimate_gcode(gcode, printer)) f.our_estimate_s = e->time_s;
  return f;
}

std::string hms(std::optional<double> s) {
  if (!s) return "n/a";
  const long t = std::lround(*s);
  return fmt::format("{}h{:02}m{:02}s", t / 3600, t / 60 % 60, t % 60);
}

std::string opt_num(std::optional<double> v, const char* fmt_spec = "{:.0f}") {
  return v ? fmt::format(fmt::runtime(fmt_spec), *v) : std::string("n/a");
}

std::string ratio(std::optional<double> a, std::optional<double> b) {
  return a && b && *b > 0 ? fmt::format("{:.2f}", *a / *b) : std::string("n/a");
}

// The medians and the figures of the program, all absent when the engine never succeeded.
struct Summary {
  std::optional<double> wall_s, cpu_s, rss_mb, lines, own_estimate_s, our_estimate_s, filament_mm;
};

Summary summarize(const EngineFigures& e) {
  Summary s;
  if (e.wall_s.empty()) return s;
  s.wall_s = median(e.wall_s);
  s.cpu_s = median(e.cpu_s);
  s.rss_mb = median(e.rss_mb);
  s.lines = static_cast<double>(e.gcode.lines);
  s.own_estimate_s = e.gcode.own_estimate_s;
  s.our_estimate_s = e.gcode.our_estimate_s;
  s.filament_mm = e.gcode.filament_mm;
  return s;
}

int usage() {
  std::fprintf(
      stderr, "usage: bench_slicer [--runs N] [--printer FILE] [--material FILE] [--config FILE] MODEL...\n");
  return 2;
}

}  // namespace

int main(int argc, char** argv) {
  int runs = 3;
  fs::path printer_path = fs::path(MOLDCELL_SOURCE_DIR) / "configs/printers/prusa_mk3s.json";
  fs::path material_path = fs::path(MOLDCELL_SOURCE_DIR) / "configs/materials/pla.json";
  std::optional<fs::path> config_path;
  std::vector<fs::path> models;
  for (int i = 1; i < argc; ++i) {
    const std::string_view a = argv[i];
    const bool has_value = i + 1 < argc;
    if (a == "--runs" && has_value)
      runs = std::max(1, std::atoi(argv[++i]));
    else if (a == "--printer" && has_value)
      printer_path = argv[++i];
    else if (a == "--material" && has_value)
      material_path = argv[++i];
    else if (a == "--config" && has_value)
      config_path = argv[++i];
    else if (a.size() > 1 && a[0] == '-')
      return usage();
    else
      models.emplace_back(a);
  }
  if (models.empty()) return usage();

  auto printer = core::load_printer_profile(printer_path);
  if (!printer) {
    std::fprintf(stderr, "%s\n", printer.error().message.c_str());
    return 2;
  }
  auto material_any = core::load_material_profile(material_path);
  if (!material_any) {
    std::fprintf(stderr, "%s\n", material_any.error().message.c_str());
    return 2;
  }
  const auto* material = std::get_if<core::FilamentProfile>(&*material_any);
  if (!material) {
    std::fprintf(stderr, "%s is not a filament\n", material_path.string().c_str());
    return 2;
  }
  fabrication::SliceParams params;
  if (config_path) {
    auto loaded = core::load_config<fabrication::SliceParams>(*config_path);
    if (!loaded) {
      std::fprintf(stderr, "%s\n", loaded.error().message.c_str());
      return 2;
    }
    params = *loaded;
  }

  std::string tmpl = (fs::temp_directory_path() / "bench_slicer-XXXXXX").string();
  if (!::mkdtemp(tmpl.data())) {
    std::fprintf(stderr, "cannot create a temporary folder: %s\n", std::strerror(errno));
    return 2;
  }
  const fs::path scratch = tmpl;

  fmt::print("printer {} | material {} | config {} | {} runs each, interleaved\n", printer_path.string(),
             material_path.string(), config_path ? config_path->string() : std::string("defaults"), runs);
  fmt::print("ours: {}\n", MOLDCELL_BINARY);
  bool prusa_available = true;
  std::string prusa_missing;
  int exit_code = 0;

  for (const auto& model : models) {
    fmt::print("\n{}\n", model.string());
    std::fflush(stdout);
    EngineFigures ours, prusa;
    for (int run = 0; run < runs; ++run) {
      // Ours.
      const fs::path out = scratch / "ours.gcode";
      std::vector<std::string> args = {
          MOLDCELL_BINARY,       "slice",      model.string(),        "--printer",
          printer_path.string(), "--material", material_path.string()};
      if (config_path) args.insert(args.end(), {"--config", config_path->string()});
      args.insert(args.end(), {"-o", out.string()});
      const ChildRun r = run_child(args, scratch / "ours.log");
      if (r.ok) {
        ours.wall_s.push_back(r.wall_s);
        ours.cpu_s.push_back(r.cpu_s);
        ours.rss_mb.push_back(r.peak_rss_kb / 1024.0);
        ours.gcode = figures_of(read_text(out), *printer);
        fmt::print("  run {}: ours        {:8.2f} s wall {:8.2f} s CPU {:8.1f} MB\n", run + 1, r.wall_s,
                   r.cpu_s, r.peak_rss_kb / 1024.0);
      } else {
        ours.failure = r.message;
        fmt::print("  run {}: ours failed: {}\n", run + 1, r.message);
      }
      std::error_code ec;
      fs::remove(out, ec);
      std::fflush(stdout);

      // PrusaSlicer.
      if (!prusa_available) continue;
      ::malloc_trim(0);  // see run_child
      auto p = fabrication::slice_with_prusaslicer({model}, params, *printer, *material);
      if (p) {
        prusa.wall_s.push_back(p->wall_s);
        prusa.cpu_s.push_back(p->cpu_s);
        prusa.rss_mb.push_back(p->peak_rss_kb / 1024.0);
        prusa.gcode = figures_of(p->gcode, *printer);
        fmt::print("  run {}: PrusaSlicer {:8.2f} s wall {:8.2f} s CPU {:8.1f} MB\n", run + 1, p->wall_s,
                   p->cpu_s, p->peak_rss_kb / 1024.0);
      } else if (p.error().code == core::ErrorCode::Unsupported) {
        prusa_available = false;
        prusa_missing = p.error().message;
      } else {
        prusa.failure = p.error().message;
        fmt::print("  run {}: PrusaSlicer failed: {}\n", run + 1, p.error().message);
      }
      std::fflush(stdout);
    }
    if (!ours.failure.empty() || !prusa.failure.empty()) exit_code = 1;

    const Summary o = summarize(ours), q = summarize(prusa);
    fmt::print("  {:<34} {:>14} {:>14}   {}\n", "", "moldcell", "PrusaSlicer", "ratio");
    fmt::print("  {:<34} {:>14} {:>14}   {} (PrusaSlicer/ours)\n", "wall time, median [s]",
               opt_num(o.wall_s, "{:.2f}"), opt_num(q.wall_s, "{:.2f}"), ratio(q.wall_s, o.wall_s));
    fmt::print("  {:<34} {:>14} {:>14}   {} (PrusaSlicer/ours)\n", "CPU time (user+sys), median [s]",
               opt_num(o.cpu_s, "{:.2f}"), opt_num(q.cpu_s, "{:.2f}"), ratio(q.cpu_s, o.cpu_s));
    fmt::print("  {:<34} {:>14} {:>14}   {} (ours/PrusaSlicer)\n", "peak RSS, median [MB]",
               opt_num(o.rss_mb, "{:.1f}"), opt_num(q.rss_mb, "{:.1f}"), ratio(o.rss_mb, q.rss_mb));
    fmt::print("  {:<34} {:>14} {:>14}   {} (ours/PrusaSlicer)\n", "G-code lines", opt_num(o.lines),
               opt_num(q.lines), ratio(o.lines, q.lines));
    fmt::print("  {:<34} {:>14} {:>14}   {} (ours/PrusaSlicer)\n", "print time, own estimate",
               hms(o.own_estimate_s), hms(q.own_estimate_s), ratio(o.own_estimate_s, q.own_estimate_s));
    fmt::print("  {:<34} {:>14} {:>14}   {} (ours/PrusaSlicer)\n", "print time, our gcode_estimate",
               hms(o.our_estimate_s), hms(q.our_estimate_s), ratio(o.our_estimate_s, q.our_estimate_s));
    fmt::print("  {:<34} {:>14} {:>14}   {} (ours/PrusaSlicer)\n", "filament used [mm]",
               opt_num(o.filament_mm), opt_num(q.filament_mm), ratio(o.filament_mm, q.filament_mm));
    if (!ours.failure.empty()) fmt::print("  ours failed: {}\n", ours.failure);
    if (!prusa.failure.empty()) fmt::print("  PrusaSlicer failed: {}\n", prusa.failure);
    if (!prusa_available) fmt::print("  PrusaSlicer was not found: {}\n", prusa_missing);
    std::fflush(stdout);
  }
  std::error_code ec;
  fs::remove_all(scratch, ec);
  return exit_code;
}
