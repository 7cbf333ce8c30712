// The topological completion (topological_completion.hpp): ball growing, floating-piece merge,
// patch pruning, each judged by the independent Betti-number metric of the cut complex.

#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>
#include <limits>
#include <set>
#include <utility>

#include <moldcell/planner/membrane_mesh.hpp>

#include "coarse_volume.hpp"
#include "topological_completion.hpp"

using namespace moldcell;
using namespace moldcell::planner;
using moldcell::planner::testing::coarse_volume;
using moldcell::planner::testing::Volume;

namespace {

CutVolume cut_volume(const Volume& v) {
  return {v.mold.volume, v.mold.tet_neighbors,     v.graph,
          v.tet_edges,   v.mold.object_face_shell, v.mold.object_shells};
}

// Euclidean distance from ∂H over the edges: the growth order (the planner uses the escape paths).
std::vector<double> hull_distance(const Volume& v) {
  const auto& vol = v.mold.volume;
  std::vector<double> length(v.graph.edges.size());
  for (std::size_t e = 0; e < length.size(); ++e)
    length[e] = core::norm(vol.points[v.graph.edges[e][0]] - vol.points[v.graph.edges[e][1]]);
  std::vector<std::uint32_t> sources;
  for (std::uint32_t i = 0; i < vol.points.size(); ++i)
    if (vol.point_kind[i] == static_cast<std::uint8_t>(PointKind::Hull)) sources.push_back(i);
  const std::vector<double> offset(sources.size(), 0.0);
  return multi_source_dijkstra(v.graph, length, sources, offset).distance;
}

std::vector<EdgeCut> as_cuts(const std::vector<std::uint8_t>& flags, EdgeCut kind) {
  std::vector<EdgeCut> cut(flags.size());
  for (std::size_t e = 0; e < flags.size(); ++e) cut[e] = flags[e] ? kind : EdgeCut::None;
  return cut;
}

std::size_t count(const std::vector<EdgeCut>& cut, EdgeCut kind) {
  return static_cast<std::size_t>(std::count(cut.begin(), cut.end(), kind));
}

// Euler characteristic V − E + F of the faces of a triangle surface.
long long euler_characteristic(const MembraneSurface& s) {
  std::set<std::uint32_t> vertices;
  std::set<std::pair<std::uint32_t, std::uint32_t>> edges;
  for (const auto& f : s.faces)
    for (int k = 0; k < 3; ++k) {
      vertices.insert(f[k]);
      edges.insert(std::minmax(f[k], f[(k + 1) % 3]));
    }
  return static_cast<long long>(vertices.size()) - static_cast<long long>(edges.size()) +
         static_cast<long long>(s.faces.size());
}

// Cuts every edge leaving the 1-ring of point `centre` (the ring becomes a floating piece).
std::vector<EdgeCut> ring_cut(const Volume& v, std::uint32_t centre, EdgeCut kind) {
  std::vector<std::uint8_t> in(v.mold.volume.points.size(), 0);
  in[centre] = 1;
  for (auto k = v.graph.adj_offset[centre]; k < v.graph.adj_offset[centre + 1]; ++k)
    in[v.graph.adj_target[k]] = 1;
  std::vector<EdgeCut> cut(v.graph.edges.size(), EdgeCut::None);
  for (std::size_t e = 0; e < cut.size(); ++e)
    if (in[v.graph.edges[e][0]] != in[v.graph.edges[e][1]]) cut[e] = kind;
  return cut;
}

// The interior point farthest from ∂H (deep inside the silicone, next to M).
std::uint32_t deepest_interior_point(const Volume& v, const std::vector<double>& distance) {
  std::uint32_t best = 0;
  for (std::uint32_t i = 0; i < distance.size(); ++i)
    if (v.mold.volume.point_kind[i] == static_cast<std::uint8_t>(PointKind::Interior) &&
        (v.mold.volume.point_kind[best] != static_cast<std::uint8_t>(PointKind::Interior) ||
         distance[i] > distance[best]))
      best = i;
  return best;
}

}  // namespace

TEST_CASE("ball growing cuts the solid-torus mold volume across its hole with one disc",
          "[planner][completion]") {
  const auto& v = coarse_volume("procedural/torus.stl");
  const auto cv = cut_volume(v);
  std::vector<EdgeCut> cut(v.graph.edges.size(), EdgeCut::None);
  const auto before = cut_complex(cv, cut);
  REQUIRE(before.topology.pieces.size() == 1);
  REQUIRE(before.topology.pieces[0].b1 == 1);

  const auto grown =
      grow_balls(v.mold.volume, v.graph, v.tet_edges, hull_distance(v), before.point_piece, {1}, cut);
  CHECK(grown.cut_edges > 0);
  CHECK(grown.forced_vertices > 0);
  CHECK(count(cut, EdgeCut::Topological) == grown.cut_edges);
  CHECK(count(cut, EdgeCut::Topological) + count(cut, EdgeCut::None) == cut.size());

  // The metric, not the growth, judges: one piece (the growth never disconnects), now acyclic.
  const auto after = cut_complex(cv, cut);
  REQUIRE(after.topology.pieces.size() == 1);
  CHECK(after.topology.pieces[0].b1 == 0);
  CHECK(after.topology.pieces_with_handles == 0);
  CHECK(after.topology.pieces[0].b2 ==
        1);  // one piece still wraps the whole torus: only the parting surface opens it

  // The cut is one disc spanning the hole (R = 35 mm, r = 15 mm: inside the core circle).
  const auto& p = v.mold.volume.points;
  for (std::size_t e = 0; e < cut.size(); ++e) {
    if (cut[e] == EdgeCut::None) continue;
    const auto mid = (p[v.graph.edges[e][0]] + p[v.graph.edges[e][1]]) * 0.5;
    CHECK(std::hypot(mid.x, mid.y) < 35.0);
  }
  auto surface = extract_membranes(v.mold.volume, tet_edge_cuts(v.tet_edges, cut));
  REQUIRE(surface.has_value());
  CHECK(surface->patch_count == 1);
  CHECK(euler_characteristic(*surface) == 1);
  CHECK(std::all_of(surface->face_kind.begin(), surface->face_kind.end(),
                    [](auto k) { return k == static_cast<std::uint8_t>(MembraneKind::Additional); }));
}

TEST_CASE("ball pieces get no added edges", "[planner][completion]") {
  const auto& v = coarse_volume("procedural/torus.stl");
  const auto cv = cut_volume(v);
  const auto mesh = testing::load_model("procedural/torus.stl");
  const auto parting = as_cuts(testing::plane_cut(v, core::bounding_box(mesh).center().z), EdgeCut::Parting);

  // The planner's completion leaves ball pieces alone...
  auto cut = parting;
  const auto done = complete_cut_layout(cv, hull_distance(v), core::surface_area(mesh), {}, cut);
  CHECK(done.stats.pieces_with_handles == 0);
  CHECK(done.stats.completion_edges == 0);
  CHECK(cut == parting);
  CHECK(done.complex.topology.all_balls());
  CHECK(done.complex.topology.pieces.size() == 2);

  // ...and growing them anyway finds nothing to cut: a ball fills without forcing.
  const auto before = cut_complex(cv, cut);
  const std::vector<std::uint8_t> both(before.topology.pieces.size(), 1);
  const auto grown =
      grow_balls(v.mold.volume, v.graph, v.tet_edges, hull_distance(v), before.point_piece, both, cut);
  CHECK(grown.cut_edges == 0);
  CHECK(cut == parting);
}

TEST_CASE("the trefoil without additional membranes ends all balls after the completion",
          "[planner][completion]") {
  auto params = testing::coarse_params();
  params.membranes.additional_membranes = false;
  core::NullProgress none;
  auto layout = plan(testing::load_model("procedural/trefoil_knot_tube.stl"), "trefoil", params, none);
  REQUIRE(layout.has_value());
  const auto& c = layout->completion;
  CHECK(c.paper_edges == 0);
  CHECK(c.pieces_with_handles > 0);
  CHECK(c.handles >= c.pieces_with_handles);
  CHECK(c.completion_edges > 0);
  CHECK(c.completion_area_mm2 > 0);
  CHECK(layout->quality.topology.pieces_with_handles == 0);
  CHECK(layout->quality.topology.pieces_off_shell == 0);
  CHECK(layout->quality.topology.all_balls());
  // The added membranes are meshed as additional ones and accounted as the completion's.
  CHECK(layout->quality.completion_area_mm2 > 0);
  CHECK(layout->quality.additional_area_mm2 == Approx(0).margin(1e-9));
  CHECK(layout->quality.parting_area_mm2 + layout->quality.completion_area_mm2 ==
        Approx(layout->quality.membrane_area_mm2));
  const auto json = plan_report(*layout, params);
  CHECK(json["completion"]["completion_edges"].get<std::size_t>() == c.completion_edges);
  CHECK(json["quality"]["all_pieces_balls"].get<bool>());
}

TEST_CASE("a floating piece is merged through additional membranes, not through the parting surface",
          "[planner][completion]") {
  const auto& v = coarse_volume("procedural/torus.stl");
  const auto cv = cut_volume(v);
  const auto centre = deepest_interior_point(v, hull_distance(v));

  auto cut = ring_cut(v, centre, EdgeCut::Additional);
  const auto enclosed = count(cut, EdgeCut::Additional);
  REQUIRE(enclosed > 0);
  REQUIRE(cut_complex(cv, cut).topology.pieces_off_shell == 1);
  const auto merged = merge_floating_pieces(v.mold.volume, v.graph, cut);
  CHECK(merged.floating == 1);
  CHECK(merged.merged == 1);
  CHECK(merged.unmerged == 0);
  CHECK(merged.uncut_edges == enclosed);
  CHECK(count(cut, EdgeCut::None) == cut.size());

  auto parting = ring_cut(v, centre, EdgeCut::Parting);
  const auto unchanged = parting;
  const auto kept = merge_floating_pieces(v.mold.volume, v.graph, parting);
  CHECK(kept.floating == 1);
  CHECK(kept.merged == 0);
  CHECK(kept.unmerged == 1);
  CHECK(parting == unchanged);
  CHECK(cut_complex(cv, parting).topology.pieces_off_shell == 1);
}

TEST_CASE("tiny additional patches are pruned by their dual-area estimate", "[planner][completion]") {
  const auto& v = coarse_volume("procedural/torus.stl");
  const auto mesh = testing::load_model("procedural/torus.stl");
  auto cut = as_cuts(testing::plane_cut(v, core::bounding_box(mesh).center().z), EdgeCut::Additional);
  const auto plane_edges = count(cut, EdgeCut::Additional);
  const auto area = edge_dual_area(v.mold.volume, v.graph, v.tet_edges);

  // The estimate against the meshed area of the plane membrane.
  auto surface = extract_membranes(v.mold.volume, tet_edge_cuts(v.tet_edges, cut));
  REQUIRE(surface.has_value());
  double meshed = 0, estimated = 0;
  for (const auto& f : surface->faces)
    meshed += 0.5 * core::norm(core::cross(surface->points[f[1]] - surface->points[f[0]],
                                           surface->points[f[2]] - surface->points[f[0]]));
  for (std::size_t e = 0; e < cut.size(); ++e)
    if (cut[e] != EdgeCut::None) estimated += area[e];
  CHECK(estimated == Approx(meshed).epsilon(0.25));
  // The plane crosses the volume twice: in the torus' hole and around the torus.
  auto plane_only = cut;
  CHECK(prune_small_patches(v.tet_edges, area, 0.0, plane_only).patches == 2);

  // A second, tiny patch: the star of the interior point with the smallest star among those whose
  // neighbours are all above the plane (no tet holds edges of both patches).
  const auto& p = v.mold.volume.points;
  const double z0 = core::bounding_box(mesh).center().z;
  std::uint32_t centre = kNone;
  double star_area = std::numeric_limits<double>::infinity();
  for (std::uint32_t i = 0; i < p.size(); ++i) {
    if (v.mold.volume.point_kind[i] != static_cast<std::uint8_t>(PointKind::Interior)) continue;
    bool above = true;
    double a = 0;
    for (auto k = v.graph.adj_offset[i]; k < v.graph.adj_offset[i + 1]; ++k) {
      above = above && p[v.graph.adj_target[k]].z > z0 && p[i].z > z0;
      a += area[v.graph.adj_edge[k]];
    }
    if (above && a < star_area) centre = i, star_area = a;
  }
  REQUIRE(centre != kNone);
  REQUIRE(2 * star_area < estimated);
  std::size_t star = 0;
  for (auto k = v.graph.adj_offset[centre]; k < v.graph.adj_offset[centre + 1]; ++k)
    cut[v.graph.adj_edge[k]] = EdgeCut::Additional, ++star;
  auto kept = cut;
  const auto none = prune_small_patches(v.tet_edges, area, 0.0, kept);
  CHECK(none.patches == 3);
  CHECK(none.pruned_patches == 0);
  CHECK(kept == cut);
  const auto pruned = prune_small_patches(v.tet_edges, area, 2 * star_area, cut);
  CHECK(pruned.patches == 3);
  CHECK(pruned.pruned_patches == 1);
  CHECK(pruned.pruned_edges == star);
  CHECK(count(cut, EdgeCut::Additional) == plane_edges);
  for (auto k = v.graph.adj_offset[centre]; k < v.graph.adj_offset[centre + 1]; ++k)
    CHECK(cut[v.graph.adj_edge[k]] == EdgeCut::None);
}
