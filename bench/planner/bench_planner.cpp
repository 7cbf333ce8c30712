// Prints, per model at the default planner density: surface and volume sizes, the time of each
// stage (median of several runs, also per million tets), the peak resident memory of planning
// that model (VmHWM, reset before each model), the completion's work and the membrane angles.
// Not a timed test.
//
//   bench_planner [--runs N] [--repair] [--compare-unweighted] [--no-solids] [--voxel MM] MODEL...
// Without models it runs dragon (repaired) and igea from the shared models folder. After the cut
// layout it builds the mold solids (issue 9) at the default 0.25 mm voxels and prints each solids
// stage, the checks, and the peak memory of the whole.

#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <map>
#include <string>
#include <vector>

#include <fmt/format.h>

#include <moldcell/core/mesh_io.hpp>
#include <moldcell/core/repair.hpp>
#include <moldcell/planner/mold_design.hpp>
#include <moldcell/planner/plan.hpp>

#ifndef MOLDCELL_MODELS_DIR
#define MOLDCELL_MODELS_DIR "../shared/models"
#endif

using namespace moldcell;

namespace {

// Peak resident memory since the last reset_peak_rss(), MB (VmHWM of /proc/self/status).
double peak_rss_mb() {
  std::ifstream status("/proc/self/status");
  std::string line;
  while (std::getline(status, line))
    if (line.rfind("VmHWM:", 0) == 0) return std::atof(line.c_str() + 6) / 1024.0;  // kB
  return 0;
}

// Linux ≥ 4.0: writing 5 to clear_refs resets VmHWM to the current resident size.
void reset_peak_rss() {
  std::ofstream("/proc/self/clear_refs") << "5";
}

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v.empty() ? 0 : v[v.size() / 2];
}

}  // namespace

int main(int argc, char** argv) {
  int runs = 3;
  bool repair = false;
  bool solids = true;
  planner::PlanParams params;
  params.compare_unweighted = false;
  std::vector<std::pair<std::string, bool>> models;
  for (int i = 1; i < argc; ++i) {
    if (!std::strcmp(argv[i], "--runs") && i + 1 < argc)
      runs = std::max(1, std::atoi(argv[++i]));
    else if (!std::strcmp(argv[i], "--repair"))
      repair = true;
    else if (!std::strcmp(argv[i], "--compare-unweighted"))
      params.compare_unweighted = true;
    else if (!std::strcmp(argv[i], "--no-solids"))
      solids = false;
    else if (!std::strcmp(argv[i], "--voxel") && i + 1 < argc)
      params.solids.voxel_mm = std::atof(argv[++i]);
    else
      models.emplace_back(argv[i], repair);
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
    reset_peak_rss();
    std::map<std::string, std::vector<double>> times;
    std::vector<std::string> order, solid_order;
    bool checks_pass = false;
    std::vector<std::string> failures;
    double voxel = 0;
    std::size_t triangles = 0;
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
      times["(mold volume thread, overlapping)"].push_back(layout->tetrahedra_s);
      if (solids) {
        core::PrinterProfile big;
        big.bed_x_mm = big.bed_y_mm = big.max_z_mm = 1000;
        auto design = planner::plan_mold(mesh, *layout, params, core::CastingMaterialProfile{},
                                         core::CastingMaterialProfile{}, big, none);
        if (!design) {
          std::fprintf(stderr, "%s\n", design.error().message.c_str());
          return 1;
        }
        double solid_total = 0;
        for (const auto& t : design->solids.times) {
          const std::string key = "solids: " + t.stage;
          if (!times.count(key)) solid_order.push_back(key);
          times[key].push_back(t.seconds);
          solid_total += t.seconds;
        }
        times["solids total"].push_back(solid_total);
        for (const auto& t : design->times)
          if (t.stage == "checks") times["checks"].push_back(t.seconds);
        checks_pass = design->checks.pass;
        failures = design->checks.failures;
        voxel = design->solids.voxel_mm;
        triangles = 0;
        for (const auto* group : {&design->solids.shell, &design->solids.metamold, &design->solids.silicone})
          for (const auto& part : *group) triangles += part.mesh.triangles.size();
      }
      last = std::move(*layout);
    }
    if (solids) {
      solid_order.push_back("solids total");
      solid_order.push_back("checks");
    }
    order.push_back("total");
    order.push_back("(mold volume thread, overlapping)");
    const auto tets = last.volume.volume.tets.size();
    std::printf("%s\n", path.c_str());
    std::printf("  input triangles    %zu\n", mesh.triangles.size());
    std::printf("  analysis triangles %zu (target edge %.3f mm)\n", last.analysis_surface.triangles.size(),
                last.target_edge_mm);
    std::printf("  volume vertices    %zu\n", last.volume.volume.points.size());
    std::printf("  tets               %zu\n", tets);
    std::printf("  cut edges          %zu parting, %zu additional\n", last.parting_edges,
                last.additional_edges);
    std::printf("  pieces             %zu (%s)\n", last.quality.topology.pieces.size(),
                last.quality.topology.all_balls() ? "all balls" : "NOT all balls");
    const auto& c = last.completion;
    std::printf(
        "  completion         %zu of %zu additional edges pruned (%zu of %zu patches), %zu floating "
        "pieces merged (%zu left), %zu handles in %zu pieces cut with %zu edges (%zu forced)\n",
        c.pruned_edges, c.paper_edges, c.pruned_patches, c.paper_patches, c.merged_pieces,
        c.unmerged_floating_pieces, c.handles, c.pieces_with_handles, c.completion_edges, c.forced_vertices);
    const auto& q = last.quality;
    std::printf("  membrane area      %.3f x object (parting %.0f, additional %.0f, completion %.0f mm2)\n",
                q.membrane_area_ratio, q.parting_area_mm2, q.additional_area_mm2, q.completion_area_mm2);
    std::printf("  median angle at M  %.1f deg", q.median_angle_deg);
    if (q.median_angle_unweighted_deg >= 0)
      std::printf(" (unweighted paths %.1f deg)", q.median_angle_unweighted_deg);
    std::printf("\n  median of %d runs:        seconds   s per M tets\n", runs);
    for (const auto& stage : order) {
      const double t = median(times[stage]);
      std::printf("    %-22s %8.3f %8.3f\n", stage.c_str(), t, t / (tets * 1e-6));
    }
    if (solids) {
      std::printf("  mold solids at %.3f mm voxels: %zu triangles in six parts, checks %s\n", voxel,
                  triangles, checks_pass ? "pass" : "FAIL");
      for (const auto& f : failures) std::printf("    failed: %s\n", f.c_str());
      std::printf("  median of %d runs:        seconds\n", runs);
      for (const auto& stage : solid_order)
        std::printf("    %-34s %8.3f\n", stage.c_str(), median(times[stage]));
    }
    const double rss = peak_rss_mb();
    std::printf("  peak RSS            %.0f MB (%.2f GB per million tets)\n", rss,
                rss / 1024.0 / (tets * 1e-6));
    double load[3] = {0, 0, 0};
    if (getloadavg(load, 3) == 3)
      std::printf("  load average        %.2f %.2f %.2f\n", load[0], load[1], load[2]);
  }
  return 0;
}
