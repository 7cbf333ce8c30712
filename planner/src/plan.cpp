#include <moldcell/planner/plan.hpp>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <future>
#include <numbers>

#include <fmt/format.h>

#include <moldcell/core/repair.hpp>
#include <moldcell/core/validate.hpp>
#include <moldcell/planner/boundary_partition.hpp>

#include "cut_topology_impl.hpp"
#include "edge_graph.hpp"
#include "escape_paths.hpp"
#include "membrane_edges.hpp"
#include "stopwatch.hpp"
#include "surface_index.hpp"
#include "topological_completion.hpp"

namespace moldcell::planner {

namespace detail {
// removability.cpp: M1 on what plan() has at hand (saves recomputing the distance field).
core::Result<Removability> removability(const CutLayout& layout, const PlanParams& params,
                                        const RemovabilityParams& options, const EdgeGraph& graph,
                                        const std::vector<std::array<std::uint32_t, 6>>& tet_edges,
                                        const DistanceField& distance, const SurfaceIndex& object_index,
                                        const core::Mesh& hull_mesh, const HullQuery& hull,
                                        core::Progress& progress);
}  // namespace detail

void describe(PlanParams& p, core::FieldVisitor& v) {
  v.object("analysis", [&](core::FieldVisitor& w) { describe(p.analysis, w); });
  v.object("directions", [&](core::FieldVisitor& w) { describe(p.directions, w); });
  v.object("volume", [&](core::FieldVisitor& w) { describe(p.volume, w); });
  v.object("escape", [&](core::FieldVisitor& w) { describe(p.escape, w); });
  v.object("membranes", [&](core::FieldVisitor& w) { describe(p.membranes, w); });
  v.object("completion", [&](core::FieldVisitor& w) { describe(p.completion, w); });
  v.object("meshing", [&](core::FieldVisitor& w) { describe(p.meshing, w); });
  v.object("smoothing", [&](core::FieldVisitor& w) { describe(p.smoothing, w); });
  v.object("removability", [&](core::FieldVisitor& w) { describe(p.removability, w); });
  v.object("solids", [&](core::FieldVisitor& w) { describe(p.solids, w); });
  v.object("pour", [&](core::FieldVisitor& w) { describe(p.pour, w); });
  v.object("checks", [&](core::FieldVisitor& w) { describe(p.checks, w); });
  v.field("compare_unweighted", p.compare_unweighted);
  v.field("check_self_intersections", p.check_self_intersections);
}

namespace {

// Forwards cancellation, and keeps the fraction for the parent's thread to report (for work on
// another thread: Progress::update need not be thread safe).
class CancelOnly final : public core::Progress {
 public:
  explicit CancelOnly(const core::Progress& parent) : parent_(parent) {}
  /// Keeps the latest fraction (any thread) for the thread that owns `parent` to report.
  void update(std::string_view, double fraction) override { fraction_.store(fraction); }
  bool cancelled() const override { return parent_.cancelled(); }
  double fraction() const { return fraction_.load(); }

 private:
  const core::Progress& parent_;
  std::atomic<double> fraction_{0};
};

double median(std::vector<double> values) {
  if (values.empty()) return 0;
  const auto mid = values.begin() + values.size() / 2;
  std::nth_element(values.begin(), mid, values.end());
  return *mid;
}

// Angles (degrees, 90 = perpendicular) between C and M along C's traces on M: for every face
// edge joining two Object points, the face's plane against M's plane at the edge midpoint.
std::vector<double> membrane_angles(const MembraneSurface& c, const core::Mesh& object,
                                    const SurfaceIndex& index) {
  std::vector<double> angles;
  for (std::size_t f = 0; f < c.faces.size(); ++f) {
    const auto& t = c.faces[f];
    const core::Vec3 n =
        core::normalized(core::cross(c.points[t[1]] - c.points[t[0]], c.points[t[2]] - c.points[t[0]]));
    if (core::norm(n) == 0) continue;
    for (int k = 0; k < 3; ++k) {
      const auto a = t[k], b = t[(k + 1) % 3];
      if (c.point_constraint[a] != static_cast<std::uint8_t>(MembranePoint::Object) ||
          c.point_constraint[b] != static_cast<std::uint8_t>(MembranePoint::Object))
        continue;
      const auto hit = index.closest((c.points[a] + c.points[b]) * 0.5);
      const core::Vec3 m = core::normalized(core::triangle_normal(object, object.triangles[hit.face]));
      const double cosine = std::min(1.0, std::abs(core::dot(n, m)));
      angles.push_back(std::acos(cosine) * 180.0 / std::numbers::pi);
    }
  }
  return angles;
}

double face_area(const MembraneSurface& c, std::size_t f) {
  const auto& t = c.faces[f];
  return 0.5 * core::norm(core::cross(c.points[t[1]] - c.points[t[0]], c.points[t[2]] - c.points[t[0]]));
}

// Membrane area by kind into `q`: parting, additional from the membrane test, added by the
// completion (an additional face's share of the completion is that of the Topological edges
// among the additional cut edges of its tet).
void membrane_areas(const MembraneSurface& c, const std::vector<std::array<std::uint32_t, 6>>& tet_edges,
                    const std::vector<EdgeCut>& cut, PlanQuality& q) {
  q.membrane_area_mm2 = q.parting_area_mm2 = q.additional_area_mm2 = q.completion_area_mm2 = 0;
  for (std::size_t f = 0; f < c.faces.size(); ++f) {
    const double a = face_area(c, f);
    q.membrane_area_mm2 += a;
    if (c.face_kind[f] == static_cast<std::uint8_t>(MembraneKind::Parting)) {
      q.parting_area_mm2 += a;
      continue;
    }
    int paper = 0, topological = 0;
    for (auto e : tet_edges[c.face_tet[f]]) {
      paper += cut[e] == EdgeCut::Additional;
      topological += cut[e] == EdgeCut::Topological;
    }
    const double share =
        paper + topological > 0 ? static_cast<double>(topological) / (paper + topological) : 0.0;
    q.completion_area_mm2 += share * a;
    q.additional_area_mm2 += (1 - share) * a;
  }
}

struct LayoutPass {
  EscapePaths paths;
  MembraneEdges edges;  ///< the cut flags as completed
  Completion completion;
  EdgeCuts cuts;
  MembraneSurface membranes;
};

struct Context {
  const MoldVolume& mold;
  const TetVolume& volume;
  const EdgeGraph& graph;
  const std::vector<std::array<std::uint32_t, 6>>& tet_edges;
  const DistanceField& distance;
  const core::Mesh& object;
  const SurfaceIndex& object_index;
  const HullQuery& hull;
  const core::Mesh& hull_mesh;
  double object_area_mm2;
};

// Escape paths → membrane edges → completion → membrane surface → smoothing, for one metric.
core::Result<LayoutPass> layout_pass(const Context& ctx, const PlanParams& params,
                                     const EscapePathParams& escape, core::Progress& progress,
                                     Stopwatch* watch) {
  LayoutPass pass;
  auto paths = escape_paths(ctx.volume, ctx.graph, ctx.distance, escape);
  if (!paths) return tl::unexpected(paths.error());
  pass.paths = std::move(*paths);
  if (watch) watch->lap("escape paths");
  auto edges = membrane_edges(ctx.volume, ctx.graph, ctx.distance, pass.paths, ctx.object, ctx.object_index,
                              ctx.hull, params.membranes, progress);
  if (!edges) return tl::unexpected(edges.error());
  pass.edges = std::move(*edges);
  if (watch) watch->lap("membrane edges");
  const CutVolume cv{ctx.volume,    ctx.mold.tet_neighbors,     ctx.graph,
                     ctx.tet_edges, ctx.mold.object_face_shell, ctx.mold.object_shells};
  pass.completion = complete_cut_layout(cv, pass.paths.forest.distance, ctx.object_area_mm2,
                                        params.completion, pass.edges.cut);
  pass.cuts = tet_edge_cuts(ctx.tet_edges, pass.edges.cut);
  if (watch) watch->lap("completion");
  auto surface = extract_membranes(ctx.volume, pass.cuts, params.meshing, &progress);
  if (!surface) return tl::unexpected(surface.error());
  pass.membranes = std::move(*surface);
  if (watch) watch->lap("membrane meshing");
  auto smoothed = smooth_membranes(pass.membranes, ctx.object, ctx.hull_mesh, params.smoothing, &progress);
  if (!smoothed) return tl::unexpected(smoothed.error());
  if (watch) watch->lap("smoothing");
  return pass;
}

// Everything the planner needs of its input but freedom from self-intersections (no_crossings).
core::Result<void> check_input(const core::Mesh& model, const std::string& name) {
  core::ValidateParams vp;
  vp.check_self_intersections = false;
  auto report = core::validate(model, vp);
  if (!report) return tl::unexpected(report.error());
  if (report->internal_voids > 0)
    return core::fail(
        core::ErrorCode::Unsupported,
        fmt::format("{} has {} sealed internal void(s): a sealed void cannot be cast (no silicone "
                    "can reach it and the cast could not be demolded around it); --repair fills it",
                    name, report->internal_voids));
  if (!report->closed || !report->manifold || !report->oriented)
    return core::fail(
        core::ErrorCode::InvalidMesh,
        fmt::format("{} is not a closed, manifold, consistently oriented surface ({}); {}", name,
                    report->problems, report->advice.empty() ? "run with --repair" : report->advice));
  if (!report->outward)
    return core::fail(core::ErrorCode::InvalidMesh, fmt::format("{} is inside out; run with --repair", name));
  // Debris shells (a voxel rebuild leaves zero-volume ones at thin tips) would be wrapped whole by
  // one silicone piece (b2 > 0). The threshold is the repair's default, so --repair mends what this
  // refuses.
  const double min_shell_mm3 = core::RepairParams{}.min_shell_volume_mm3;
  if (const auto tiny = core::tiny_shells(*report, min_shell_mm3); !tiny.empty()) {
    double total_mm3 = 0;
    for (auto s : tiny) total_mm3 += std::abs(report->shells[s].volume_mm3);
    return core::fail(
        core::ErrorCode::InvalidMesh,
        fmt::format("{} has {} closed shell{} under {:g} mm³ ({:.3g} mm³ in all): debris that a "
                    "silicone piece would enclose; run with --repair, which drops them",
                    name, tiny.size(), tiny.size() == 1 ? "" : "s", min_shell_mm3, total_mm3));
  }
  for (std::size_t s = 0; s < report->shells.size(); ++s)
    if (report->shells[s].enclosed_by >= 0)
      return core::fail(
          core::ErrorCode::Unsupported,
          fmt::format("{} has a shell inside another shell: nested parts cannot be cast in one mold", name));
  return {};
}

core::Result<void> no_crossings(const core::Mesh& model, const std::string& name) {
  auto pairs = core::count_self_intersections(model);
  if (!pairs) return tl::unexpected(pairs.error());
  if (*pairs > 0)
    return core::fail(
        core::ErrorCode::InvalidMesh,
        fmt::format("{} intersects itself ({} pairs of faces); the mold volume cannot be tetrahedralised; "
                    "run with --repair",
                    name, *pairs));
  return {};
}

}  // namespace

core::Result<CutLayout> plan(const core::Mesh& model, const std::string& name, const PlanParams& params,
                             core::Progress& progress) {
  CutLayout out;
  Stopwatch watch(out.times);
  if (auto ok = check_input(model, name); !ok) return tl::unexpected(ok.error());
  // The exact self-intersection test (TBB) runs beside the decimation (one thread), which needs
  // only a closed manifold; its verdict comes first.
  auto crossings = std::async(std::launch::async, [&]() -> core::Result<void> {
    return params.check_self_intersections ? no_crossings(model, name) : core::Result<void>{};
  });
  auto analysis = analysis_surface(model, params.analysis, progress);
  if (auto ok = crossings.get(); !ok) return tl::unexpected(ok.error());
  if (!analysis) return tl::unexpected(analysis.error());
  out.analysis_surface = std::move(analysis->mesh);
  out.target_edge_mm = analysis->target_edge_mm;
  out.analysis_decimated = analysis->decimated;
  const core::Mesh& object = out.analysis_surface;
  watch.lap("validation and analysis surface");

  // TetGen is single-threaded: it runs on its own thread while the direction search (TBB) uses
  // the other cores. Both only read the analysis surface.
  CancelOnly quiet(progress);
  auto volume_job = std::async(std::launch::async, [&] {
    const auto start = std::chrono::steady_clock::now();
    auto v = build_mold_volume(object, out.target_edge_mm, params.volume, quiet);
    out.tetrahedra_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    return v;
  });
  auto directions = parting_directions(object, params.directions, progress);
  watch.lap("parting directions");
  // The wait for TetGen is often the longest stage: its bar follows the builder's steps.
  while (volume_job.wait_for(std::chrono::milliseconds(200)) != std::future_status::ready)
    progress.update("tetrahedra", quiet.fraction());
  progress.update("tetrahedra", 1.0);
  auto volume = volume_job.get();
  if (!directions) return tl::unexpected(directions.error());
  out.directions = *directions;
  if (!volume) return tl::unexpected(volume.error());
  out.volume = std::move(*volume);
  TetVolume& vol = out.volume.volume;
  watch.lap("tetrahedra");

  vol.hull_side = partition_boundary(vol.points, vol.hull_faces, out.directions.d1, out.directions.d2);
  const EdgeGraph graph = build_edge_graph(vol.points.size(), vol.tets);
  const auto tet_edges = tet_edge_ids(graph, vol.tets);
  out.edges = graph.edges.size();
  const SurfaceIndex object_index(object);
  auto distance = distance_to_object(vol, graph, object_index, object, progress);
  if (!distance) return tl::unexpected(distance.error());
  const core::Mesh hull_mesh = hull_surface_mesh(vol);
  const SurfaceIndex hull_index(hull_mesh);
  core::Vec3 centre{};
  for (const auto& p : hull_mesh.vertices) centre += p;
  centre = centre / static_cast<double>(hull_mesh.vertices.size());
  // The clearance the hull resampling measured (offset_hull), not a fraction of the margin.
  const HullQuery hull{&hull_index, centre, out.volume.hull_edge_mm, out.volume.hull_clearance_mm};
  watch.lap("distances");

  const Context ctx{out.volume, vol,          graph, tet_edges, *distance,
                    object,     object_index, hull,  hull_mesh, core::surface_area(object)};
  auto pass = layout_pass(ctx, params, params.escape, progress, &watch);
  if (!pass) return tl::unexpected(pass.error());
  out.cuts = std::move(pass->cuts);
  out.membranes = std::move(pass->membranes);
  out.parting_edges = pass->edges.stats.parting;
  out.additional_edges = pass->edges.stats.additional;
  out.loops_tested = pass->edges.stats.loops_tested;
  out.loop_triangles = pass->edges.stats.triangles_built;
  out.loop_triangles_exact = pass->edges.stats.triangles_exact;
  out.completion = pass->completion.stats;

  const auto& complex = pass->completion.complex;
  out.quality.topology = complex.topology;
  out.labels.point_side = pass->paths.point_side;
  out.labels.piece_count = static_cast<int>(out.quality.topology.pieces.size());
  out.labels.tet_side.resize(vol.tets.size());
  out.labels.tet_piece.resize(vol.tets.size());
  for (std::size_t t = 0; t < vol.tets.size(); ++t) {
    int ones = 0;
    std::array<std::int32_t, 4> pieces{};
    for (int k = 0; k < 4; ++k) {
      ones += out.labels.point_side[vol.tets[t][k]] == 1;
      pieces[k] = complex.point_piece[vol.tets[t][k]];
    }
    out.labels.tet_side[t] = ones >= 2 ? 1 : 2;
    std::sort(pieces.begin(), pieces.end());
    std::int32_t best = pieces[0];
    int best_run = 0;
    for (int k = 0, run = 0; k < 4; ++k) {
      run = (k > 0 && pieces[k] == pieces[k - 1]) ? run + 1 : 1;
      if (run > best_run) best_run = run, best = pieces[k];
    }
    out.labels.tet_piece[t] = best;
  }
  watch.lap("topology");

  const auto angles = membrane_angles(out.membranes, object, object_index);
  out.quality.median_angle_deg = median(angles);
  out.quality.angle_samples = angles.size();
  membrane_areas(out.membranes, tet_edges, pass->edges.cut, out.quality);
  out.quality.object_area_mm2 = core::surface_area(model);
  out.quality.membrane_area_ratio = out.quality.membrane_area_mm2 / out.quality.object_area_mm2;
  out.quality.membrane_patches = out.membranes.patch_count;
  watch.lap("quality");

  if (params.removability.enabled) {
    auto m1 = detail::removability(out, params, params.removability, graph, tet_edges, *distance,
                                   object_index, hull_mesh, hull, progress);
    if (!m1) return tl::unexpected(m1.error());
    out.removability = *m1;
    watch.lap("removability");
  }

  if (params.compare_unweighted) {
    EscapePathParams plain = params.escape;
    plain.weighted = false;
    auto other = layout_pass(ctx, params, plain, progress, nullptr);
    if (!other) return tl::unexpected(other.error());
    out.quality.median_angle_unweighted_deg = median(membrane_angles(other->membranes, object, object_index));
    watch.lap("unweighted comparison");
  }
  progress.update("done", 1.0);
  return out;
}

nlohmann::json plan_report(const CutLayout& layout, const PlanParams& params) {
  using nlohmann::json;
  auto vec = [](const core::Vec3& v) { return json::array({v.x, v.y, v.z}); };
  json j;
  j["directions"] = {{"d1", vec(layout.directions.d1)},
                     {"d2", vec(layout.directions.d2)},
                     {"hidden_fraction_d1", layout.directions.hidden_fraction_d1},
                     {"hidden_fraction_d2", layout.directions.hidden_fraction_d2},
                     {"hidden_fraction_pair", layout.directions.hidden_fraction_pair},
                     {"directions_tested", layout.directions.directions_tested},
                     {"facing_fraction_pair", layout.directions.facing_fraction_pair},
                     {"refine_evaluations", layout.directions.refine_evaluations}};
  const auto& vol = layout.volume.volume;
  std::size_t cut_tets = 0;
  for (auto m : layout.cuts.tet_edge_mask) cut_tets += m != 0;
  j["counts"] = {{"analysis_vertices", layout.analysis_surface.vertices.size()},
                 {"analysis_triangles", layout.analysis_surface.triangles.size()},
                 {"analysis_decimated", layout.analysis_decimated},
                 {"target_edge_mm", layout.target_edge_mm},
                 {"object_shells", layout.volume.object_shells},
                 {"volume_points", vol.points.size()},
                 {"volume_layer_seeds", layout.volume.layer_seeds},
                 {"volume_lattice_seeds", layout.volume.lattice_seeds},
                 {"tets", vol.tets.size()},
                 {"edges", layout.edges},
                 {"hull_faces", vol.hull_faces.size()},
                 {"hull_clearance_mm", layout.volume.hull_clearance_mm},
                 {"hull_level", layout.volume.hull_level},
                 {"parting_edges", layout.parting_edges},
                 {"additional_edges", layout.additional_edges},
                 {"cut_tets", cut_tets},
                 {"loops_tested", layout.loops_tested},
                 {"loop_triangles", layout.loop_triangles},
                 {"loop_triangles_exact", layout.loop_triangles_exact},
                 {"membrane_points", layout.membranes.points.size()},
                 {"membrane_faces", layout.membranes.faces.size()}};
  json times = json::object();
  double total = 0;
  for (const auto& t : layout.times) {
    times[t.stage] = t.seconds;
    total += t.seconds;
  }
  times["total"] = total;
  j["times_s"] = times;
  j["mold_volume_wall_s"] = layout.tetrahedra_s;  // seeds and TetGen; overlaps "parting directions"
  const auto& q = layout.quality;
  json pieces = json::array();
  for (const auto& p : q.topology.pieces)
    pieces.push_back({{"vertices", p.vertices},
                      {"tets", p.tets},
                      {"touches_hull", p.touches_hull},
                      {"b1", p.b1},
                      {"b2", p.b2}});
  j["quality"] = {{"pieces", pieces},
                  {"piece_count", q.topology.pieces.size()},
                  {"pieces_with_handles", q.topology.pieces_with_handles},
                  {"pieces_with_voids", q.topology.pieces_with_voids},
                  {"pieces_off_shell", q.topology.pieces_off_shell},
                  {"crumbs", q.topology.crumbs},
                  {"all_pieces_balls", q.topology.all_balls()},
                  {"median_membrane_angle_deg", q.median_angle_deg},
                  {"median_membrane_angle_unweighted_deg",
                   q.median_angle_unweighted_deg < 0 ? json(nullptr) : json(q.median_angle_unweighted_deg)},
                  {"membrane_angle_samples", q.angle_samples},
                  {"membrane_area_mm2", q.membrane_area_mm2},
                  {"membrane_area_by_kind_mm2",
                   {{"parting", q.parting_area_mm2},
                    {"additional", q.additional_area_mm2},
                    {"completion", q.completion_area_mm2}}},
                  {"object_area_mm2", q.object_area_mm2},
                  {"membrane_area_ratio", q.membrane_area_ratio},
                  {"membrane_patches", q.membrane_patches}};
  const auto& c = layout.completion;
  // Edge counts and dual-area estimates (topological_completion.hpp) of each step.
  j["completion"] = {{"paper_additional_edges", c.paper_edges},
                     {"paper_additional_patches", c.paper_patches},
                     {"paper_additional_area_mm2_est", c.paper_area_mm2},
                     {"paper_patch_area_rel", c.patch_area_rel},
                     {"pruned_edges", c.pruned_edges},
                     {"pruned_patches", c.pruned_patches},
                     {"pruned_area_mm2_est", c.pruned_area_mm2},
                     {"floating_pieces", c.floating_pieces},
                     {"merged_pieces", c.merged_pieces},
                     {"merge_uncut_edges", c.merge_uncut_edges},
                     {"unmerged_floating_pieces", c.unmerged_floating_pieces},
                     {"pieces_with_handles_before", c.pieces_with_handles},
                     {"handles_before", c.handles},
                     {"completion_edges", c.completion_edges},
                     {"forced_vertices", c.forced_vertices},
                     {"completion_area_mm2_est", c.completion_area_mm2}};
  j["removability"] = to_json(layout.removability);
  j["config"] = core::to_json(params);
  return j;
}

}  // namespace moldcell::planner
