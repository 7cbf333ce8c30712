// M1 (see the header for the method). The one CGAL use here is the AABB tree of the membrane
// triangles for the edge–membrane crossings.
#include <moldcell/planner/removability.hpp>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <limits>
#include <string_view>

#include <CGAL/AABB_traits.h>
#include <CGAL/AABB_tree.h>
#include <CGAL/AABB_triangle_primitive.h>
#include <CGAL/Exact_predicates_inexact_constructions_kernel.h>
#include <fmt/format.h>
#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <moldcell/planner/plan.hpp>

#include "cut_topology_impl.hpp"
#include "edge_graph.hpp"
#include "escape_paths.hpp"
#include "membrane_edges.hpp"
#include "surface_index.hpp"

namespace moldcell::planner {

void describe(RemovabilityParams& p, core::FieldVisitor& v) {
  v.field("enabled", p.enabled);
  v.field("trace_skirt_rel", p.trace_skirt_rel, {.min = 0, .max = 4});
}

nlohmann::json to_json(const Removability& r) {
  return {{"blocked_fraction", r.blocked_fraction},
          {"blocked_volume_mm3", r.blocked_volume_mm3},
          {"unreachable_volume_mm3", r.unreachable_volume_mm3},
          {"flagged_volume_mm3", r.flagged_volume_mm3},
          {"silicone_volume_mm3", r.silicone_volume_mm3},
          {"components", r.components},
          {"floating_components", r.floating_components},
          {"components_with_genus", r.components_with_genus},
          {"components_with_voids", r.components_with_voids},
          {"crumbs", r.crumbs},
          {"edges_cut_by_membranes", r.edges_cut_by_membranes},
          {"cut_edges_not_crossed", r.cut_edges_not_crossed},
          {"crossed_edges_not_cut", r.crossed_edges_not_cut},
          {"still_flagged_edges", r.still_flagged_edges},
          {"loops_tested", r.loops_tested},
          {"seconds", r.seconds}};
}

namespace {
using core::Vec3;
using K = CGAL::Exact_predicates_inexact_constructions_kernel;
using Point = K::Point_3;
using Triangle = K::Triangle_3;
using Primitive = CGAL::AABB_triangle_primitive<K, std::vector<Triangle>::const_iterator>;
using Tree = CGAL::AABB_tree<CGAL::AABB_traits<K, Primitive>>;

Point to_point(const Vec3& v) {
  return {v.x, v.y, v.z};
}

// Reports every stage of the work as "removability", mapped into [from, to] of it.
class StageProgress final : public core::Progress {
 public:
  StageProgress(core::Progress& parent, double from, double to) : parent_(parent), from_(from), to_(to) {}
  void update(std::string_view, double fraction) override {
    parent_.update("removability", from_ + (to_ - from_) * std::clamp(fraction, 0.0, 1.0));
  }
  bool cancelled() const override { return parent_.cancelled(); }

 private:
  core::Progress& parent_;
  double from_, to_;
};

// Per vertex of `mesh`, the area-weighted sum of the normals of its faces.
std::vector<Vec3> vertex_normals(const core::Mesh& mesh) {
  std::vector<Vec3> n(mesh.vertices.size(), Vec3{});
  for (const auto& t : mesh.triangles) {
    const Vec3 a = mesh.vertices[t[0]], b = mesh.vertices[t[1]], c = mesh.vertices[t[2]];
    const Vec3 w = core::cross(b - a, c - a);  // twice the area times the unit normal
    for (auto v : t) n[v] += w;
  }
  return n;
}

// The membrane triangles and the skirts under their traces on M and ∂H (non-degenerate only).
// A skirt hangs from each trace vertex v along the mean normal of M (or ∂H) around v's closest
// face, pointing away from O (over a crease of M: about its bisector), to the depth
// skirt_rel × v's longest trace edge; on M at most half the object's thickness along that ray.
// The edges of the skirts at a vertex lie on one ray, so the skirts and the membrane close up
// around it: an edge of the tet mesh on M that the trace crosses passes through one of them.
std::vector<Triangle> membrane_triangles(const MembraneSurface& c, const core::Mesh& object,
                                         const SurfaceIndex& object_index, const core::Mesh& hull,
                                         const SurfaceIndex& hull_index, double skirt_rel) {
  std::vector<Triangle> out;
  out.reserve(c.faces.size() + c.faces.size() / 4);
  auto add = [&](const Vec3& a, const Vec3& b, const Vec3& d) {
    Triangle t(to_point(a), to_point(b), to_point(d));
    if (!t.is_degenerate()) out.push_back(t);
  };
  for (const auto& f : c.faces) add(c.points[f[0]], c.points[f[1]], c.points[f[2]]);
  if (skirt_rel <= 0) return out;
  constexpr auto kObject = static_cast<std::uint8_t>(MembranePoint::Object);
  constexpr auto kHull = static_cast<std::uint8_t>(MembranePoint::Hull);
  // Trace edges: face edges whose ends lie on the same surface, each once.
  std::vector<std::array<std::uint32_t, 2>> traces;
  for (const auto& f : c.faces)
    for (int k = 0; k < 3; ++k) {
      const auto a = f[k], b = f[(k + 1) % 3];
      const auto kind = c.point_constraint[a];
      if (kind == c.point_constraint[b] && (kind == kObject || kind == kHull))
        traces.push_back({std::min(a, b), std::max(a, b)});
    }
  std::sort(traces.begin(), traces.end());
  traces.erase(std::unique(traces.begin(), traces.end()), traces.end());
  if (traces.empty()) return out;
  std::vector<double> longest(c.points.size(), 0.0);
  for (const auto& [a, b] : traces) {
    const double l = core::norm(c.points[b] - c.points[a]);
    longest[a] = std::max(longest[a], l);
    longest[b] = std::max(longest[b], l);
  }
  const auto object_normals = vertex_normals(object);
  const auto hull_normals = vertex_normals(hull);
  std::vector<Vec3> skirt(c.points.size(), Vec3{});  // direction × depth
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, c.points.size(), 256), [&](const auto& r) {
    for (auto i = r.begin(); i != r.end(); ++i) {
      if (longest[i] == 0) continue;
      const bool on_object = c.point_constraint[i] == kObject;
      const core::Mesh& surface = on_object ? object : hull;
      const auto& normals = on_object ? object_normals : hull_normals;
      const auto hit = (on_object ? object_index : hull_index).closest(c.points[i]);
      Vec3 n{};
      for (auto v : surface.triangles[hit.face]) n += normals[v];
      if (core::norm(n) == 0) n = core::triangle_normal(surface, surface.triangles[hit.face]);
      if (core::norm(n) == 0) continue;
      // M's normals point into O, ∂H's out of it: the skirt goes into the object, out of the hull.
      const Vec3 dir = core::normalized(n) * (on_object ? -1.0 : 1.0);
      double depth = skirt_rel * longest[i];
      if (on_object) {
        const Vec3 inside = c.points[i] + dir * (1e-6 * longest[i]);
        if (const auto t = object_index.first_hit(inside, dir)) depth = std::min(depth, 0.5 * *t);
      }
      skirt[i] = dir * depth;
    }
  });
  for (const auto& [a, b] : traces) {
    const Vec3 pa = c.points[a], pb = c.points[b];
    add(pa, pb, pb + skirt[b]);
    add(pa, pb + skirt[b], pa + skirt[a]);
  }
  return out;
}

double tet_volume(const TetVolume& v, const std::array<std::uint32_t, 4>& t) {
  const Vec3& p0 = v.points[t[0]];
  return std::abs(core::dot(v.points[t[1]] - p0, core::cross(v.points[t[2]] - p0, v.points[t[3]] - p0))) /
         6.0;
}

core::Result<void> check_layout(const CutLayout& layout, const RemovabilityParams& options) {
  const auto& vol = layout.volume.volume;
  const auto& c = layout.membranes;
  const auto fail = [](const char* what) {
    return core::fail(core::ErrorCode::InvalidArgument, fmt::format("removability: {}", what));
  };
  if (!(options.trace_skirt_rel >= 0 && options.trace_skirt_rel <= 4))
    return fail("trace_skirt_rel is outside [0, 4]");
  if (vol.point_kind.size() != vol.points.size()) return fail("point_kind does not have one entry per point");
  if (vol.hull_side.size() != vol.hull_faces.size())
    return fail("the hull is not partitioned into ∂H1 and ∂H2");
  if (layout.volume.tet_neighbors.size() != vol.tets.size())
    return fail("tet_neighbors does not match the tets");
  if (layout.volume.object_face_shell.size() != vol.object_faces.size())
    return fail("object_face_shell does not match the object faces");
  if (layout.analysis_surface.vertices.size() > vol.points.size())
    return fail("the analysis surface has more vertices than the volume has points");
  if (c.point_constraint.size() != c.points.size())
    return fail("the membrane constraints do not match its points");
  for (const auto& t : vol.tets)
    for (auto i : t)
      if (i >= vol.points.size()) return fail("a tet has an out-of-range corner");
  for (const auto& f : c.faces)
    for (auto i : f)
      if (i >= c.points.size()) return fail("a membrane face has an out-of-range index");
  return {};
}

}  // namespace

namespace detail {

// The work of removability() on what plan() has at hand: the edge graph and tet edge ids of the
// layout's volume, the distance field on them, M's index (over layout.analysis_surface), ∂H as a
// mesh and the membrane test's hull query (hull.surface indexes hull_mesh). plan() calls this one
// and so saves recomputing the distance field (about a third of the time). Not in the public
// header because its arguments are internal types.
core::Result<Removability> removability(const CutLayout& layout, const PlanParams& params,
                                        const RemovabilityParams& options, const EdgeGraph& graph,
                                        const std::vector<std::array<std::uint32_t, 6>>& tet_edges,
                                        const DistanceField& distance, const SurfaceIndex& object_index,
                                        const core::Mesh& hull_mesh, const HullQuery& hull,
                                        core::Progress& progress) {
  const auto start = std::chrono::steady_clock::now();
  if (auto ok = check_layout(layout, options); !ok) return tl::unexpected(ok.error());
  const auto cancelled = [] { return core::fail(core::ErrorCode::Cancelled, "planning cancelled"); };
  Removability out;
  const TetVolume& vol = layout.volume.volume;
  const core::Mesh& object = layout.analysis_surface;
  const auto nv = vol.points.size();
  const auto ne = graph.edges.size();
  MOLDCELL_ASSERT(graph.vertex_count() == nv && tet_edges.size() == vol.tets.size() &&
                  distance.point.size() == nv && distance.edge_midpoint.size() == ne &&
                  hull.surface != nullptr);
  const SurfaceIndex& hull_index = *hull.surface;
  progress.update("removability", 0.0);

  // 1. Edges crossing the final membranes.
  std::vector<std::uint8_t> cut(ne, 0);
  {
    const auto triangles = membrane_triangles(layout.membranes, object, object_index, hull_mesh, hull_index,
                                              options.trace_skirt_rel);
    if (!triangles.empty()) {
      Tree tree(triangles.cbegin(), triangles.cend());
      tree.build();
      std::atomic<bool> stop{false};
      tbb::parallel_for(tbb::blocked_range<std::size_t>(0, ne, 4096), [&](const auto& r) {
        if (stop || progress.cancelled()) {
          stop = true;
          return;
        }
        for (auto e = r.begin(); e != r.end(); ++e) {
          const auto [a, b] = graph.edges[e];
          cut[e] = tree.do_intersect(K::Segment_3(to_point(vol.points[a]), to_point(vol.points[b]))) ? 1 : 0;
        }
      });
      if (stop) return cancelled();
    }
  }
  std::vector<std::uint8_t> planned(ne, 0);
  if (layout.cuts.tet_edge_mask.size() == vol.tets.size())
    for (std::size_t t = 0; t < vol.tets.size(); ++t)
      for (int e = 0; e < 6; ++e)
        if (layout.cuts.tet_edge_mask[t] >> e & 1) planned[tet_edges[t][e]] = 1;
  for (std::size_t e = 0; e < ne; ++e) {
    out.edges_cut_by_membranes += cut[e];
    out.cut_edges_not_crossed += planned[e] && !cut[e];
    out.crossed_edges_not_cut += cut[e] && !planned[e];
  }
  progress.update("removability", 0.1);

  // 2. Components and their topology.
  const CutComplex complex = cut_complex(vol, layout.volume.tet_neighbors, graph, tet_edges, cut,
                                         layout.volume.object_face_shell, layout.volume.object_shells);
  const auto& pieces = complex.topology.pieces;
  out.crumbs = complex.topology.crumbs;
  out.components = static_cast<int>(pieces.size()) - complex.topology.crumbs;
  out.floating_components = complex.topology.pieces_off_shell;
  out.components_with_genus = complex.topology.pieces_with_handles;
  for (const auto& piece : pieces) out.components_with_voids += piece.tets > 0 && piece.b2 > 0;

  // 3. Escape paths inside each component, from its own shell interface.
  std::vector<std::array<std::uint32_t, 2>> kept;
  std::vector<double> weight;
  kept.reserve(ne - out.edges_cut_by_membranes);
  weight.reserve(ne - out.edges_cut_by_membranes);
  const auto& escape = params.escape;
  for (std::size_t e = 0; e < ne; ++e) {
    if (cut[e]) continue;
    const auto [a, b] = graph.edges[e];
    kept.push_back({a, b});
    const double length = core::norm(vol.points[a] - vol.points[b]);
    const double d = distance.edge_midpoint[e];
    weight.push_back(escape.weighted ? length / (d * d + escape.weight_epsilon_mm2) : length);
  }
  const EdgeGraph inside = build_edge_graph(nv, kept);
  MOLDCELL_ASSERT(inside.edges.size() == kept.size());  // same (u < v) order as `graph`

  EscapePaths paths;
  paths.hull_point_side = hull_point_sides(vol);
  // Sources as escape_paths() picks them, per component: the hull points clear of the ∂H1/∂H2
  // interface, or all of the component's hull points when none is clear.
  std::vector<std::uint32_t> hull_points, interface_points;
  core::BBox hull_box;
  double radius = 0;
  for (std::uint32_t i = 0; i < nv; ++i) {
    if (paths.hull_point_side[i] == 0) continue;
    hull_points.push_back(i);
    hull_box.extend(vol.points[i]);
    radius = std::max(radius, distance.point[i]);
    if (paths.hull_point_side[i] == 3) interface_points.push_back(i);
  }
  const double exclusion = escape.interface_exclusion_rel * hull_box.diagonal();
  std::vector<std::uint8_t> has_clear(pieces.size(), 0);
  std::vector<std::uint8_t> clear(nv, 0);
  for (auto i : hull_points) {
    if (paths.hull_point_side[i] == 3) continue;
    double nearest = std::numeric_limits<double>::infinity();
    for (auto j : interface_points) nearest = std::min(nearest, core::norm(vol.points[i] - vol.points[j]));
    if (nearest >= exclusion) clear[i] = 1, has_clear[complex.point_piece[i]] = 1;
  }
  std::vector<std::uint32_t> sources;
  std::vector<double> offset;
  const double se = std::sqrt(escape.weight_epsilon_mm2);
  for (auto i : hull_points) {
    if (!clear[i] && has_clear[complex.point_piece[i]]) continue;
    sources.push_back(i);
    double lambda = 0;
    if (escape.offset_bias) {
      const double dw = distance.point[i];
      lambda = escape.weighted ? (std::atan(radius / se) - std::atan(dw / se)) / se : radius - dw;
    }
    offset.push_back(std::max(0.0, lambda));
  }
  paths.source_count = sources.size();
  paths.offset_radius_mm = radius;
  paths.forest = multi_source_dijkstra(inside, weight, sources, offset);
  // One side everywhere: membrane_edges() then runs only the loop test.
  paths.point_side.assign(nv, 1);
  if (progress.cancelled()) return cancelled();
  progress.update("removability", 0.3);

  // 4. The loop test on every remaining edge of a component on ∂H.
  std::vector<std::array<std::uint32_t, 2>> tested;
  tested.reserve(kept.size());
  for (const auto& [a, b] : kept)
    if (paths.forest.destination[a] != kNone) tested.push_back({a, b});
  const EdgeGraph tested_graph = build_edge_graph(nv, tested);
  MembraneEdgeParams test = params.membranes;
  test.additional_membranes = true;
  StageProgress loop_progress(progress, 0.3, 1.0);
  auto flags =
      membrane_edges(vol, tested_graph, distance, paths, object, object_index, hull, test, loop_progress);
  if (!flags) return tl::unexpected(flags.error());
  out.still_flagged_edges = flags->stats.additional;
  out.loops_tested = flags->stats.loops_tested;
  std::vector<std::uint8_t> flagged(ne, 0);
  for (std::size_t k = 0; k < tested_graph.edges.size(); ++k)
    if (flags->cut[k] != EdgeCut::None)
      flagged[graph.find(tested_graph.edges[k][0], tested_graph.edges[k][1])] = 1;

  // Blocked volume: tets with a corner off ∂H (crumbs aside) or a still-flagged edge.
  std::vector<std::uint8_t> unreachable(nv, 0);
  for (std::size_t v = 0; v < nv; ++v) {
    const auto& piece = pieces[complex.point_piece[v]];
    unreachable[v] = !piece.touches_hull && piece.tets > 0;
  }
  for (std::size_t t = 0; t < vol.tets.size(); ++t) {
    const double volume = tet_volume(vol, vol.tets[t]);
    out.silicone_volume_mm3 += volume;
    bool off = false, locked = false;
    for (auto v : vol.tets[t]) off = off || unreachable[v];
    for (auto e : tet_edges[t]) locked = locked || flagged[e];
    if (off) out.unreachable_volume_mm3 += volume;
    if (locked) out.flagged_volume_mm3 += volume;
    if (off || locked) out.blocked_volume_mm3 += volume;
  }
  out.blocked_fraction = out.silicone_volume_mm3 > 0 ? out.blocked_volume_mm3 / out.silicone_volume_mm3 : 0.0;
  out.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  progress.update("removability", 1.0);
  return out;
}

}  // namespace detail

core::Result<Removability> removability(const CutLayout& layout, const PlanParams& params,
                                        core::Progress& progress, const RemovabilityParams& options) {
  const auto start = std::chrono::steady_clock::now();
  if (auto ok = check_layout(layout, options); !ok) return tl::unexpected(ok.error());
  const TetVolume& vol = layout.volume.volume;
  const EdgeGraph graph = build_edge_graph(vol.points.size(), vol.tets);
  const auto tet_edges = tet_edge_ids(graph, vol.tets);
  const SurfaceIndex object_index(layout.analysis_surface);
  StageProgress distance_progress(progress, 0.0, 0.3);
  auto distance = distance_to_object(vol, graph, object_index, layout.analysis_surface, distance_progress);
  if (!distance) return tl::unexpected(distance.error());
  const core::Mesh hull_mesh = hull_surface_mesh(vol);
  const SurfaceIndex hull_index(hull_mesh);
  // The hull query plan() gives the membrane test (the same hull edge and measured clearance).
  core::Vec3 centre{};
  for (const auto& p : hull_mesh.vertices) centre += p;
  centre = centre / static_cast<double>(std::max<std::size_t>(1, hull_mesh.vertices.size()));
  const HullQuery hull{&hull_index, centre, layout.volume.hull_edge_mm, layout.volume.hull_clearance_mm};
  StageProgress rest(progress, 0.3, 1.0);
  auto out = detail::removability(layout, params, options, graph, tet_edges, *distance, object_index,
                                  hull_mesh, hull, rest);
  if (out) out->seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return out;
}

}  // namespace moldcell::planner
