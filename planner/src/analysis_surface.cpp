// CGAL surface-mesh simplification (one translation unit).
#include <moldcell/planner/analysis_surface.hpp>

#include <CGAL/Exact_predicates_inexact_constructions_kernel.h>
#include <CGAL/Surface_mesh.h>
#include <CGAL/Surface_mesh_simplification/Policies/Edge_collapse/Bounded_normal_change_placement.h>
#include <CGAL/Surface_mesh_simplification/Policies/Edge_collapse/Edge_length_cost.h>
#include <CGAL/Surface_mesh_simplification/Policies/Edge_collapse/Edge_length_stop_predicate.h>
#include <CGAL/Surface_mesh_simplification/Policies/Edge_collapse/Midpoint_placement.h>
#include <CGAL/Surface_mesh_simplification/edge_collapse.h>

#include <moldcell/core/validate.hpp>

namespace moldcell::planner {

void describe(AnalysisSurfaceParams& p, core::FieldVisitor& v) {
  v.field("target_edge_rel", p.target_edge_rel, {.min = 0.001, .max = 0.1});
  v.field("collapse_below_factor", p.collapse_below_factor, {.min = 0.05, .max = 1});
}

namespace {
using K = CGAL::Exact_predicates_inexact_constructions_kernel;
using SurfaceMesh = CGAL::Surface_mesh<K::Point_3>;
namespace SMS = CGAL::Surface_mesh_simplification;

double mean_edge(const core::Mesh& m) {
  double sum = 0;
  for (const auto& t : m.triangles)
    for (int k = 0; k < 3; ++k) sum += core::norm(m.vertices[t[k]] - m.vertices[t[(k + 1) % 3]]);
  return m.triangles.empty() ? 0 : sum / (3.0 * m.triangles.size());
}

// The length stop predicate, also stopping when the caller cancels (polled every 4096 steps).
struct StopOrCancel {
  SMS::Edge_length_stop_predicate<double> length;
  core::Progress* progress;
  bool* cancelled;
  std::size_t* steps;
  template <class F, class P>
  bool operator()(const F& cost, const P& profile, std::size_t initial, std::size_t current) const {
    if (++*steps % 4096 == 0 && progress->cancelled()) *cancelled = true;
    return *cancelled || length(cost, profile, initial, current);
  }
};

}  // namespace

core::Result<AnalysisSurface> analysis_surface(const core::Mesh& mesh, const AnalysisSurfaceParams& params,
                                               core::Progress& progress) {
  AnalysisSurface out;
  out.target_edge_mm = params.target_edge_rel * core::bounding_box(mesh).diagonal();
  const double threshold = params.collapse_below_factor * out.target_edge_mm;
  out.mean_edge_mm = mean_edge(mesh);
  // Nothing to collapse when even the mean edge is long; a few short edges do no harm to TetGen.
  if (out.mean_edge_mm >= out.target_edge_mm * 0.75) {
    out.mesh = mesh;
    return out;
  }
  progress.update("analysis surface", 0.0);
  SurfaceMesh sm;
  for (const auto& v : mesh.vertices) sm.add_vertex(K::Point_3(v.x, v.y, v.z));
  for (const auto& t : mesh.triangles)
    if (sm.add_face(SurfaceMesh::Vertex_index(t[0]), SurfaceMesh::Vertex_index(t[1]),
                    SurfaceMesh::Vertex_index(t[2])) == SurfaceMesh::null_face())
      return core::fail(core::ErrorCode::InvalidMesh,
                        "the surface is not manifold (a face could not be added)");
  bool cancelled = false;
  std::size_t steps = 0;
  const StopOrCancel stop{SMS::Edge_length_stop_predicate<double>(threshold), &progress, &cancelled, &steps};
  SMS::edge_collapse(
      sm, stop,
      CGAL::parameters::get_cost(SMS::Edge_length_cost<SurfaceMesh>())
          .get_placement(SMS::Bounded_normal_change_placement<SMS::Midpoint_placement<SurfaceMesh>>()));
  if (cancelled) return core::fail(core::ErrorCode::Cancelled, "planning cancelled");
  progress.update("analysis surface", 0.8);
  sm.collect_garbage();
  core::Mesh result;
  result.vertices.reserve(sm.number_of_vertices());
  for (auto v : sm.vertices()) {
    const auto& p = sm.point(v);
    result.vertices.push_back({p.x(), p.y(), p.z()});
  }
  for (auto f : sm.faces()) {
    core::Triangle t{};
    int k = 0;
    for (auto v : CGAL::vertices_around_face(sm.halfedge(f), sm))
      t[k++] = static_cast<std::uint32_t>(v.idx());
    result.triangles.push_back(t);
  }
  // Collapses can fold the surface onto itself where two parts are close; TetGen needs it clean.
  auto crossings = core::count_self_intersections(result, &progress);
  if (!crossings) return tl::unexpected(crossings.error());
  if (*crossings > 0) {
    out.mesh = mesh;
    out.decimation_rejected = true;
    return out;
  }
  out.mesh = std::move(result);
  out.decimated = true;
  out.mean_edge_mm = mean_edge(out.mesh);
  progress.update("analysis surface", 1.0);
  return out;
}

}  // namespace moldcell::planner
