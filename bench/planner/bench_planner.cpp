// Prints, per model at the default planner density: surface and volume sizes, the time of each
// stage (median of several runs) and the peak resident memory. Not a timed test.
//
//   bench_planner [--runs N] [--repair] [--compare-unweighted] MODEL...
// Without models it runs dragon (repaired) and igea from the shared models folder.

#include <sys/resource.h>

#include <algorithm>
#include <cstdio>
#include <cstring>
#include <map>
#include <string>
#include <vector>

#include <fmt/format.h>

#include <moldcell/core/mesh_io.hpp>
#include <moldcell/core/repair.hpp>
#include <moldcell/planner/plan.hpp>

#ifndef MOLDCELL_MODELS_DIR
#define MOLDCELL_MODELS_DIR "../shared/models"
#endif

using namespace moldcell;

namespace {

double peak_rss_mb() {
  rusage usage{};
  getrusage(RUSAGE_SELF, &usage);
  return static_cast<double>(usage.ru_maxrss) / 1024.0;  // Linux: KiB
}

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v.empty() ? 0 : v[v.size() / 2];
}

}  // namespace

int main(int argc, char** argv) {
  int runs = 3;
  bool repair = false;
  planner::PlanParams params;
  params.compare_unweighted = false;
  std::vector<std::pair<std::string, bool>> models;
  for (int i = 1; i < argc; ++i) {
    if (!std::strcmp(argv[i], "--runs") && i + 1 < argc) runs = std::max(1, std::atoi(argv[++i]));
    else if (!std::strcmp(argv[i], "--repair")) repair = true;
    else if (!std::strcmp(argv[i], "--compare-unweighted")) params.compare_unweighted = true;
    else models.emplace_back(argv[i], repair);
  }
  if (models.empty()) {
    models.emplace_back(std::string(MOLDCELL_MODELS_DIR) + "/real/stl/dragon.stl", true);
    models.emplace_back(std::string(MOLDCELL_MODELS_DIR) + "/real/stl/igea.stl", false);
  }
  for (const auto& [path, fix] : models) {
    auto read = core::read_mesh(path);
    if (!read) {
      std::fprintf(stderr, "%s\n", read.error().message.c_str());
      return 2;
    }
    core::Mesh mesh = std::move(read->mesh);
    if (fix) {
      auto repaired = core::repair(mesh);
      if (!repaired) {
        std::fprintf(stderr, "%s\n", repaired.error().message.c_str());
        return 2;
      }
      mesh = std::move(repaired->mesh);
    }
    std::map<std::string, std::vector<double>> times;
    std::vector<std::string> order;
    planner::CutLayout last;
    for (int r = 0; r < runs; ++r) {
      core::NullProgress none;
      auto layout = planner::plan(mesh, path, params, none);
      if (!layout) {
        std::fprintf(stderr, "%s\n", layout.error().message.c_str());
        return 1;
      }
      double total = 0;
      for (const auto& t : layout->times) {
        if (!times.count(t.stage)) order.push_back(t.stage);
        times[t.stage].push_back(t.seconds);
        total += t.seconds;
      }
      times["total"].push_back(total);
      last = std::move(*layout);
    }
    order.push_back("total");
    const auto tets = last.volume.volume.tets.size();
    std::printf("%s\n", path.c_str());
    std::printf("  input triangles    %zu\n", mesh.triangles.size());
    std::printf("  analysis triangles %zu (target edge %.3f mm)\n", last.analysis_surface.triangles.size(),
                last.target_edge_mm);
    std::printf("  volume vertices    %zu\n", last.volume.volume.points.size());
    std::printf("  tets               %zu\n", tets);
    std::printf("  cut edges          %zu parting, %zu additional\n", last.parting_edges, last.additional_edges);
    std::printf("  pieces             %zu (%s)\n", last.quality.topology.pieces.size(),
                last.quality.topology.all_balls() ? "all balls" : "NOT all balls");
    std::printf("  median of %d runs, seconds:\n", runs);
    for (const auto& stage : order) std::printf("    %-22s %8.3f\n", stage.c_str(), median(times[stage]));
    const double membrane_s = median(times["membrane edges"]);
    std::printf("  membrane stage      %.2f s per million tets\n", membrane_s / (tets * 1e-6));
    const double rss = peak_rss_mb();
    std::printf("  peak RSS            %.0f MB (%.2f GB per million tets)\n", rss, rss / 1024.0 / (tets * 1e-6));
  }
  return 0;
}
