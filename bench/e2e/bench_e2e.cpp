// Prints the time of each stage of `moldcell run` — plan (inspect, repair, cut layout, mold
// solids, checks), slice (every printed part), casting sheet (and the results page's pictures) —
// and the total from reading the mesh to the start of printing, for the bundled example (the
// damaged trefoil, repaired) and the dragon from the shared models (repaired; skipped with a
// message when absent), at the default settings. Each run is `moldcell run MODEL --repair --force
// --no-print` in a fresh folder (nothing reused), and its figures are read from run.json; medians
// of --runs runs, with the load average before and after. Not a timed test.
//
//   bench_e2e [--runs N] [MODEL...]
// The target: a dragon-class model from mesh to the start of printing in at most 2 min on
// the shared 2-core machine.

#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <map>
#include <string>
#include <vector>

#include <fmt/format.h>
#include <nlohmann/json.hpp>

namespace fs = std::filesystem;

namespace {

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  const std::size_t n = v.size();
  return n == 0 ? 0 : n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

std::string load_average() {
  std::ifstream in("/proc/loadavg");
  std::string a, b, c;
  in >> a >> b >> c;
  return a + " " + b + " " + c;
}

// Runs `moldcell args...` with its output to `log`; returns its exit status.
int run_moldcell(const std::vector<std::string>& args, const fs::path& log) {
  std::fflush(stdout);  // the child must not write our buffered output again
  const pid_t pid = fork();
  if (pid == 0) {
    if (!std::freopen(log.c_str(), "w", stdout) || !std::freopen(log.c_str(), "a", stderr)) _exit(127);
    std::vector<char*> argv{const_cast<char*>(MOLDCELL_BINARY)};
    for (const auto& a : args) argv.push_back(const_cast<char*>(a.c_str()));
    argv.push_back(nullptr);
    execv(MOLDCELL_BINARY, argv.data());
    _exit(127);
  }
  int status = 0;
  waitpid(pid, &status, 0);
  return WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
}

}  // namespace

int main(int argc, char** argv) {
  int runs = 3;
  std::vector<std::string> models;
  for (int i = 1; i < argc; ++i) {
    if (std::strcmp(argv[i], "--runs") == 0 && i + 1 < argc)
      runs = std::max(1, std::atoi(argv[++i]));
    else
      models.push_back(argv[i]);
  }
  if (models.empty()) {
    models.push_back(fs::path(MOLDCELL_SOURCE_DIR) / "examples/models/trefoil_damaged.stl");
    models.push_back(fs::path(MOLDCELL_MODELS_DIR) / "real/stl/dragon.stl");
  }
  const fs::path scratch = fs::temp_directory_path() / fmt::format("bench_e2e-{}", getpid());
  fmt::print("moldcell run, default settings, --repair --force --no-print; medians of {} run(s)\n", runs);
  fmt::print("load average before: {}\n", load_average());
  fmt::print("{:<28} {:>8} {:>8} {:>8} {:>12} {:>6}\n", "model", "plan s", "slice s", "sheet s", "to print s",
             "runs");
  int failures = 0;
  for (const auto& m : models) {
    const std::string name = fs::path(m).filename().string();
    if (!fs::exists(m)) {
      fmt::print("{:<28} skipped: {} is not there\n", name, m);
      continue;
    }
    std::map<std::string, std::vector<double>> times;
    for (int r = 0; r < runs; ++r) {
      const fs::path out = scratch / fmt::format("{}-{}", fs::path(m).stem().string(), r);
      const fs::path log = scratch / fmt::format("{}-{}.log", fs::path(m).stem().string(), r);
      fs::create_directories(scratch);
      const int rc = run_moldcell({"run", m, "--repair", "--force", "--no-print", "-o", out.string()}, log);
      if (rc != 0) {
        std::ifstream in(log);
        fmt::print("{:<28} run {} failed (exit {}):\n{}\n", name, r + 1, rc,
                   std::string(std::istreambuf_iterator<char>(in), {}));
        ++failures;
        break;
      }
      std::ifstream in(out / "run.json");
      const auto j = nlohmann::json::parse(in);
      for (const char* k : {"plan", "slice", "sheet", "to_print"})
        times[k].push_back(j["times_s"][k].get<double>());
      fs::remove_all(out);
    }
    if (times.empty()) continue;
    fmt::print("{:<28} {:>8.1f} {:>8.1f} {:>8.1f} {:>12.1f} {:>6}\n", name, median(times["plan"]),
               median(times["slice"]), median(times["sheet"]), median(times["to_print"]),
               times["plan"].size());
  }
  fmt::print("load average after: {}\n", load_average());
  fmt::print("target: a dragon-class model from mesh to the start of printing in <= 120 s\n");
  fs::remove_all(scratch);
  return failures ? 1 : 0;
}
