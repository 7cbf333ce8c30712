// Mesh repair on CGAL's polygon-soup and Polygon_mesh_processing tools, with the OpenVDB voxel
// remesh (voxel_remesh.cpp) as the fallback. Every step says what it changed.

#include <moldcell/core/repair.hpp>

#include <algorithm>
#include <cmath>
#include <optional>
#include <random>
#include <unordered_map>

#include <CGAL/AABB_traits.h>
#include <CGAL/AABB_tree.h>
#include <CGAL/AABB_triangle_primitive.h>
#include <CGAL/Exact_predicates_inexact_constructions_kernel.h>
#include <CGAL/Polygon_mesh_processing/border.h>
#include <CGAL/Polygon_mesh_processing/measure.h>
#include <CGAL/Polygon_mesh_processing/orient_polygon_soup.h>
#include <CGAL/Polygon_mesh_processing/orientation.h>
#include <CGAL/Polygon_mesh_processing/polygon_soup_to_polygon_mesh.h>
#include <CGAL/Polygon_mesh_processing/repair_degeneracies.h>
#include <CGAL/Polygon_mesh_processing/repair_polygon_soup.h>
#include <CGAL/Polygon_mesh_processing/stitch_borders.h>
#include <CGAL/Polygon_mesh_processing/triangulate_hole.h>
#include <CGAL/Surface_mesh.h>
#include <fmt/format.h>

#include <moldcell/core/log.hpp>

#include "topology.hpp"

namespace moldcell::core {

void describe(RepairParams& p, FieldVisitor& v) {
  v.field("weld_tolerance_rel", p.weld_tolerance_rel, {0, 0.01});
  v.field("max_hole_edges", p.max_hole_edges, {3, 100000});
  v.field("max_hole_area_rel", p.max_hole_area_rel, {0, 1});
  v.field("fill_internal_voids", p.fill_internal_voids);
  v.field("min_shell_volume_mm3", p.min_shell_volume_mm3, {0, 1000});
  v.field("voxel_fallback", p.voxel_fallback);
  v.field("voxel_size_rel", p.voxel_size_rel, {1e-4, 0.05});
  v.field("voxel_adaptivity", p.voxel_adaptivity, {0, 1});
}

namespace {

namespace PMP = CGAL::Polygon_mesh_processing;
using K = CGAL::Exact_predicates_inexact_constructions_kernel;
using Point = K::Point_3;
using SurfaceMesh = CGAL::Surface_mesh<Point>;
using Polygon = std::vector<std::size_t>;

// Merges vertices closer than `tol` (grid hashing, 27-cell neighbourhood). Returns the count merged.
std::size_t weld_with_tolerance(Mesh& mesh, double tol) {
  struct CellHash {
    std::size_t operator()(const std::array<long long, 3>& c) const {
      return static_cast<std::size_t>(c[0] * 73856093LL ^ c[1] * 19349663LL ^ c[2] * 83492791LL);
    }
  };
  std::unordered_map<std::array<long long, 3>, std::vector<std::uint32_t>, CellHash> grid;
  auto cell = [&](const Vec3& p) {
    return std::array<long long, 3>{static_cast<long long>(std::floor(p.x / tol)),
                                    static_cast<long long>(std::floor(p.y / tol)),
                                    static_cast<long long>(std::floor(p.z / tol))};
  };
  std::vector<std::uint32_t> remap(mesh.vertices.size());
  std::vector<Vec3> kept;
  for (std::uint32_t i = 0; i < mesh.vertices.size(); ++i) {
    const Vec3 p = mesh.vertices[i];
    const auto c = cell(p);
    std::uint32_t found = 0xFFFFFFFFu;
    for (long long dx = -1; dx <= 1 && found == 0xFFFFFFFFu; ++dx)
      for (long long dy = -1; dy <= 1 && found == 0xFFFFFFFFu; ++dy)
        for (long long dz = -1; dz <= 1 && found == 0xFFFFFFFFu; ++dz) {
          auto it = grid.find({c[0] + dx, c[1] + dy, c[2] + dz});
          if (it == grid.end()) continue;
          for (auto k : it->second)
            if (norm(kept[k] - p) <= tol) {
              found = k;
              break;
            }
        }
    if (found == 0xFFFFFFFFu) {
      found = static_cast<std::uint32_t>(kept.size());
      kept.push_back(p);
      grid[c].push_back(found);
    }
    remap[i] = found;
  }
  const std::size_t merged = mesh.vertices.size() - kept.size();
  for (auto& t : mesh.triangles)
    for (auto& i : t) i = remap[i];
  mesh.vertices = std::move(kept);
  return merged;
}

Mesh to_core(const SurfaceMesh& sm) {
  Mesh m;
  std::vector<std::uint32_t> index(sm.number_of_vertices() + sm.number_of_removed_vertices());
  for (auto v : sm.vertices()) {
    index[v.idx()] = static_cast<std::uint32_t>(m.vertices.size());
    const auto& p = sm.point(v);
    m.vertices.push_back({p.x(), p.y(), p.z()});
  }
  for (auto f : sm.faces()) {
    Triangle t{};
    int k = 0;
    for (auto v : CGAL::vertices_around_face(sm.halfedge(f), sm))
      if (k < 3) t[static_cast<std::size_t>(k++)] = index[v.idx()];
    if (k == 3) m.triangles.push_back(t);
  }
  return m;
}

bool flawless(const MeshReport& r) {
  return r.verdict == Verdict::Ready;
}

// STL stores float32: round so that the checks below judge the mesh that will be written.
void round_to_float(Mesh& m) {
  for (auto& v : m.vertices)
    for (int k = 0; k < 3; ++k) v[k] = static_cast<double>(static_cast<float>(v[k]));
}

// The CGAL part: soup repair, consistent orientation, stitching, degeneracies, holes.
Result<Mesh> repair_surface(const Mesh& input, const RepairParams& params,
                            std::vector<std::string>& actions) {
  std::vector<Point> points;
  points.reserve(input.vertices.size());
  for (const auto& v : input.vertices) points.emplace_back(v.x, v.y, v.z);
  std::vector<Polygon> polygons;
  polygons.reserve(input.triangles.size());
  for (const auto& t : input.triangles) polygons.push_back({t[0], t[1], t[2]});

  const std::size_t faces_before = polygons.size();
  PMP::repair_polygon_soup(points, polygons,
                           CGAL::parameters::erase_all_duplicates(false).require_same_orientation(false));
  if (polygons.size() != faces_before)
    actions.push_back(
        fmt::format("removed {} degenerate or duplicate faces", faces_before - polygons.size()));
  if (polygons.empty())
    return fail(ErrorCode::Unrepairable, "nothing is left after removing degenerate faces");

  const std::size_t points_before = points.size();
  const bool manifold_soup = PMP::orient_polygon_soup(points, polygons);
  if (!manifold_soup)
    actions.push_back(fmt::format("split {} non-manifold vertices so that every edge has at most two faces",
                                  points.size() - points_before));
  SurfaceMesh sm;
  PMP::polygon_soup_to_polygon_mesh(points, polygons, sm);

  const auto stitched = PMP::stitch_borders(sm);
  if (stitched > 0) actions.push_back(fmt::format("stitched {} pairs of coincident border edges", stitched));

  const auto faces_pre = sm.number_of_faces();
  PMP::remove_degenerate_faces(sm);
  sm.collect_garbage();
  if (sm.number_of_faces() != faces_pre)
    actions.push_back(fmt::format("collapsed {} zero-area faces", faces_pre - sm.number_of_faces()));

  // Holes: filled when small in edges and in area (the minimal patch across the loop against the
  // whole surface), judged and worded as validation judges them (HoleReport, hole_problem); larger
  // ones mean a sheet, not a solid.
  std::vector<SurfaceMesh::Halfedge_index> cycles;
  PMP::extract_boundary_cycles(sm, std::back_inserter(cycles));
  const double total_area = PMP::area(sm);
  std::vector<HoleReport> holes;
  for (auto h : cycles) {
    std::vector<Vec3> loop;
    for (auto hh : CGAL::halfedges_around_face(h, sm)) {
      const auto& p = sm.point(sm.source(hh));
      loop.push_back({p.x(), p.y(), p.z()});
    }
    HoleReport hole;
    hole.edges = loop.size();
    for (std::size_t i = 0; i < loop.size(); ++i)
      hole.perimeter_mm += norm(loop[(i + 1) % loop.size()] - loop[i]);
    hole.patch_area_mm2 = detail::hole_patch_area(loop);
    hole.patch_area_rel = hole.patch_area_mm2 / std::max(total_area, 1e-300);
    hole.fillable = hole.edges <= static_cast<std::size_t>(params.max_hole_edges) &&
                    hole.patch_area_rel <= params.max_hole_area_rel;
    holes.push_back(hole);
  }
  if (std::any_of(holes.begin(), holes.end(), [](const HoleReport& h) { return !h.fillable; })) {
    std::stable_sort(holes.begin(), holes.end(), [](const HoleReport& a, const HoleReport& b) {
      return a.fillable != b.fillable ? !a.fillable : a.patch_area_mm2 > b.patch_area_mm2;
    });
    return fail(ErrorCode::Unrepairable,
                detail::hole_problem(holes, holes.size(), params.max_hole_edges, params.max_hole_area_rel) +
                    "; close it in a modelling tool");
  }
  std::size_t filled = 0, added = 0;
  for (auto h : cycles) {
    std::vector<SurfaceMesh::Face_index> new_faces;
    std::vector<SurfaceMesh::Vertex_index> new_vertices;
    PMP::triangulate_and_refine_hole(sm, h, std::back_inserter(new_faces), std::back_inserter(new_vertices));
    ++filled;
    added += new_faces.size();
  }
  if (filled > 0)
    actions.push_back(
        fmt::format("filled {} hole{} with {} triangles", filled, filled == 1 ? "" : "s", added));

  if (CGAL::is_closed(sm)) {
    const bool was_outward = PMP::is_outward_oriented(sm);
    PMP::orient_to_bound_a_volume(sm);
    if (!was_outward) actions.push_back("oriented every shell to bound its volume (outward)");
  }
  return to_core(sm);
}

// Removes the listed shells (ascending indices into report.shells) unless that would leave none;
// returns how many.
std::size_t drop_shell_list(Mesh& mesh, const MeshReport& report, const std::vector<std::size_t>& shells) {
  std::vector<bool> drop_shell(report.shells.size());
  for (auto s : shells) drop_shell[s] = true;
  const std::size_t dropped = shells.size();
  if (dropped == 0 || dropped == report.shells.size()) return 0;
  std::vector<Triangle> kept;
  for (std::size_t f = 0; f < mesh.triangles.size(); ++f) {
    const auto s = report.face_shell[f];
    if (s == MeshReport::no_shell || !drop_shell[s]) kept.push_back(mesh.triangles[f]);
  }
  mesh.triangles = std::move(kept);
  compact_vertices(mesh);
  return dropped;
}

// Removes the shells for which `drop(shell)` holds; returns how many.
template <class Pred>
std::size_t drop_shells(Mesh& mesh, const MeshReport& report, Pred drop) {
  std::vector<std::size_t> shells;
  for (std::size_t s = 0; s < report.shells.size(); ++s)
    if (drop(report.shells[s])) shells.push_back(s);
  return drop_shell_list(mesh, report, shells);
}

struct DroppedShells {
  std::size_t count = 0;
  double volume_mm3 = 0;  ///< Σ |V|
};

// Drops the closed shells under min_volume_mm3 (tiny_shells).
DroppedShells drop_tiny_shells(Mesh& mesh, const MeshReport& report, double min_volume_mm3) {
  const auto tiny = tiny_shells(report, min_volume_mm3);
  DroppedShells out;
  out.count = drop_shell_list(mesh, report, tiny);
  if (out.count > 0)
    for (auto s : tiny) out.volume_mm3 += std::abs(report.shells[s].volume_mm3);
  return out;
}

std::string tiny_shells_action(const DroppedShells& d, double min_volume_mm3) {
  return fmt::format("dropped {} closed shell{} under {:g} mm³ ({:.3g} mm³ total)", d.count,
                     d.count == 1 ? "" : "s", min_volume_mm3, d.volume_mm3);
}

std::size_t drop_internal_voids(Mesh& mesh, const MeshReport& report) {
  return drop_shells(mesh, report, [](const ShellReport& s) { return s.internal_void; });
}

// Dangling faces (a fin on an edge) come out of the soup repair as closed, two-sided sheets.
std::size_t drop_flat_shells(Mesh& mesh, const MeshReport& report, double diagonal) {
  const double min_volume = 1e-9 * diagonal * diagonal * diagonal;
  return drop_shells(mesh, report, [&](const ShellReport& s) { return std::abs(s.volume_mm3) < min_volume; });
}

std::string remaining_problems(const MeshReport& r) {
  return r.problems.empty() ? r.reason : r.problems;
}

// What the voxel rebuild is for, in inspect's numbers: splitting non-manifold vertices and filling
// holes can add self-intersecting pairs (faces that now touch at a split vertex, patches across
// another part), and repair never reports more of them than inspect counted in its input.
std::string fallback_reason(const MeshReport& now, const MeshReport& input) {
  MeshReport r = now;
  const long long made = now.self_intersecting_pairs - std::max(input.self_intersecting_pairs, 0LL);
  if (made > 0) r.self_intersecting_pairs = input.self_intersecting_pairs;
  auto problems = detail::problem_list(r);
  if (made > 0 && input.self_intersecting_pairs <= 0)
    problems.push_back("self-intersections made by the repair itself (split vertices, hole patches)");
  return problems.empty() ? remaining_problems(now) : fmt::format("{}", fmt::join(problems, ", "));
}

// Maps the sub-steps of repair (validation runs several times, the voxel rebuild up to four times)
// onto repair's own stages: each stage is reported once, in order, its fraction never decreasing.
class StageProgress final : public Progress {
 public:
  explicit StageProgress(Progress* outer) : outer_(outer) {}
  /// Starts `name`; inner updates fill [0, 1] of it until range() narrows them.
  void stage(std::string_view name) {
    if (outer_ && !name_.empty()) outer_->update(name_, 1.0);
    name_ = std::string(name);
    last_ = 0;
    range(0, 1);
    if (outer_) outer_->update(name_, 0.0);
  }
  /// Inner work now fills [lo, hi] of the current stage (clamped so that it never goes back).
  void range(double lo, double hi) {
    lo_ = std::max(lo, last_);
    hi_ = std::max(hi, lo_);
  }
  void update(std::string_view, double fraction) override {
    if (!outer_ || name_.empty()) return;
    last_ = std::max(last_, lo_ + (hi_ - lo_) * std::clamp(fraction, 0.0, 1.0));
    outer_->update(name_, last_);
  }
  /// Completes the current stage.
  void finish() {
    if (outer_ && !name_.empty()) outer_->update(name_, 1.0);
    name_.clear();
  }
  bool cancelled() const override { return outer_ && outer_->cancelled(); }

 private:
  Progress* outer_;
  std::string name_;
  double last_ = 0, lo_ = 0, hi_ = 1;
};

// Faces to cut out around the intersecting pairs: the pairs' faces, `rings` rings of faces sharing a
// vertex with them, and then every face at a vertex where the cut would leave a pinch (more than
// one gap around it), so that what is left is a manifold surface with disk-like holes.
std::vector<bool> faces_to_cut(const Mesh& mesh,
                               const std::vector<std::pair<std::uint32_t, std::uint32_t>>& pairs, int rings) {
  const std::size_t nv = mesh.vertices.size(), nf = mesh.triangles.size();
  std::vector<std::uint32_t> offset(nv + 1, 0);
  for (const auto& t : mesh.triangles)
    for (auto v : t) ++offset[v + 1];
  for (std::size_t i = 0; i < nv; ++i) offset[i + 1] += offset[i];
  std::vector<std::uint32_t> incident(offset[nv]);
  {
    std::vector<std::uint32_t> fill(offset.begin(), offset.end() - 1);
    for (std::uint32_t f = 0; f < nf; ++f)
      for (auto v : mesh.triangles[f]) incident[fill[v]++] = f;
  }
  std::vector<bool> cut(nf);
  std::vector<std::uint32_t> front;
  for (const auto& [f, g] : pairs)
    for (auto x : {f, g})
      if (!cut[x]) {
        cut[x] = true;
        front.push_back(x);
      }
  for (int r = 0; r < rings; ++r) {
    std::vector<std::uint32_t> next;
    for (auto f : front)
      for (auto v : mesh.triangles[f])
        for (auto k = offset[v]; k < offset[v + 1]; ++k)
          if (!cut[incident[k]]) {
            cut[incident[k]] = true;
            next.push_back(incident[k]);
          }
    front = std::move(next);
  }
  // Islands: kept faces that the cut separates from the rest of their shell would come back as
  // shells of their own; they go too (each shell keeps its largest kept part).
  const std::vector<std::uint32_t> shell =
      detail::face_components(nf, detail::build_edge_table(mesh, std::vector<bool>(nf)));
  for (bool changed = true; changed;) {
    changed = false;
    const detail::EdgeTable edges = detail::build_edge_table(mesh, cut);
    std::vector<std::uint32_t> border(nv, 0);
    for (const auto& e : edges.edges)
      if (e.faces == 1) {
        ++border[e.a];
        ++border[e.b];
      }
    for (std::uint32_t v = 0; v < nv; ++v)
      if (border[v] > 2)
        for (auto k = offset[v]; k < offset[v + 1]; ++k)
          if (!cut[incident[k]]) {
            cut[incident[k]] = true;
            changed = true;
          }
    if (changed) continue;
    const auto part = detail::face_components(nf, edges);
    std::unordered_map<std::uint32_t, std::size_t> part_size;
    std::unordered_map<std::uint32_t, std::uint32_t> largest_part;  // shell -> part
    for (std::size_t f = 0; f < nf; ++f)
      if (!cut[f]) ++part_size[part[f]];
    for (std::size_t f = 0; f < nf; ++f) {
      if (cut[f]) continue;
      auto [it, inserted] = largest_part.try_emplace(shell[f], part[f]);
      if (!inserted && part_size[part[f]] > part_size[it->second]) it->second = part[f];
    }
    for (std::size_t f = 0; f < nf; ++f)
      if (!cut[f] && largest_part[shell[f]] != part[f]) {
        cut[f] = true;
        changed = true;
      }
  }
  return cut;
}

struct Refilled {
  Mesh mesh;
  std::size_t holes = 0;
};

// Cuts out `cut` and refills every hole it leaves with a refined patch (CGAL). Nothing when what
// is left is no polygon mesh or a hole cannot be filled.
std::optional<Refilled> refill(const Mesh& mesh, const std::vector<bool>& cut) {
  std::vector<Point> points;
  points.reserve(mesh.vertices.size());
  for (const auto& v : mesh.vertices) points.emplace_back(v.x, v.y, v.z);
  std::vector<Polygon> polygons;
  for (std::size_t f = 0; f < mesh.triangles.size(); ++f)
    if (!cut[f]) polygons.push_back({mesh.triangles[f][0], mesh.triangles[f][1], mesh.triangles[f][2]});
  if (polygons.empty() || !PMP::is_polygon_soup_a_polygon_mesh(polygons)) return std::nullopt;
  SurfaceMesh sm;
  PMP::polygon_soup_to_polygon_mesh(points, polygons, sm);
  std::vector<SurfaceMesh::Halfedge_index> cycles;
  PMP::extract_boundary_cycles(sm, std::back_inserter(cycles));
  for (auto h : cycles) {
    std::vector<SurfaceMesh::Face_index> new_faces;
    PMP::triangulate_and_refine_hole(sm, h, std::back_inserter(new_faces), CGAL::Emptyset_iterator());
    if (new_faces.empty()) return std::nullopt;
  }
  if (!CGAL::is_closed(sm)) return std::nullopt;
  Refilled out{to_core(sm), cycles.size()};
  compact_vertices(out.mesh);
  return out;
}

// A local mend is kept only when it changed the shape little: volume within 1%, every point within
// 1% of the diagonal (the patches are flat, so a cut through large faces can move the surface far;
// then the voxel rebuild keeps the shape better).
bool close_to(const Mesh& a, const MeshReport& ra, const Mesh& b, const MeshReport& rb, double diagonal) {
  if (std::abs(rb.volume_mm3 - ra.volume_mm3) > 0.01 * std::abs(ra.volume_mm3)) return false;
  auto d = hausdorff_distance(a, b, 50'000);
  return d && d->max_mm <= 0.01 * diagonal;
}

std::vector<int> sorted_genera(const MeshReport& r) {
  std::vector<int> g;
  for (const auto& s : r.shells) g.push_back(s.genus);
  std::sort(g.begin(), g.end());
  return g;
}

using TrianglePrimitive = CGAL::AABB_triangle_primitive<K, std::vector<K::Triangle_3>::const_iterator>;
using TriangleTree = CGAL::AABB_tree<CGAL::AABB_traits<K, TrianglePrimitive>>;

// Points on `m`: every vertex used by a face and `count` more, area-weighted, from a fixed seed.
std::vector<Point> sample_surface(const Mesh& m, std::size_t count) {
  std::vector<Point> out;
  std::vector<bool> used(m.vertices.size());
  std::vector<double> cumulative;
  cumulative.reserve(m.triangles.size());
  double total = 0;
  for (const auto& t : m.triangles) {
    const bool finite =
        is_finite(m.vertices[t[0]]) && is_finite(m.vertices[t[1]]) && is_finite(m.vertices[t[2]]);
    for (auto v : t) used[v] = used[v] || finite;
    total += finite ? norm(triangle_normal(m, t)) / 2 : 0;
    cumulative.push_back(total);
  }
  for (std::size_t v = 0; v < m.vertices.size(); ++v)
    if (used[v]) out.emplace_back(m.vertices[v].x, m.vertices[v].y, m.vertices[v].z);
  if (!(total > 0)) return out;
  std::mt19937_64 rng(20261224);
  std::uniform_real_distribution<double> unit(0, 1);
  for (std::size_t i = 0; i < count; ++i) {
    const auto f = static_cast<std::size_t>(
        std::lower_bound(cumulative.begin(), cumulative.end(), unit(rng) * total) - cumulative.begin());
    const auto& t = m.triangles[std::min(f, m.triangles.size() - 1)];
    double u = unit(rng), v = unit(rng);
    if (u + v > 1) {
      u = 1 - u;
      v = 1 - v;
    }
    const Vec3 p = m.vertices[t[0]] + (m.vertices[t[1]] - m.vertices[t[0]]) * u +
                   (m.vertices[t[2]] - m.vertices[t[0]]) * v;
    out.emplace_back(p.x, p.y, p.z);
  }
  return out;
}

std::vector<K::Triangle_3> tree_triangles(const Mesh& m) {
  std::vector<K::Triangle_3> out;
  out.reserve(m.triangles.size());
  for (const auto& t : m.triangles) {
    const auto& a = m.vertices[t[0]];
    const auto& b = m.vertices[t[1]];
    const auto& c = m.vertices[t[2]];
    if (!is_finite(a) || !is_finite(b) || !is_finite(c)) continue;
    K::Triangle_3 tri(Point(a.x, a.y, a.z), Point(b.x, b.y, b.z), Point(c.x, c.y, c.z));
    if (!tri.is_degenerate()) out.push_back(tri);
  }
  return out;
}

}  // namespace

namespace detail {

double hole_patch_area(const std::vector<Vec3>& loop) {
  auto area = [](const Vec3& p, const Vec3& q, const Vec3& r) { return norm(cross(q - p, r - p)) / 2; };
  std::vector<Point> polyline;
  polyline.reserve(loop.size());
  for (const auto& p : loop) polyline.emplace_back(p.x, p.y, p.z);
  std::vector<CGAL::Triple<int, int, int>> patch;
  // The cubic search over all triangles is exact but takes seconds from a few hundred edges on.
  constexpr std::size_t max_cubic_edges = 500;
  PMP::triangulate_hole_polyline(
      polyline, std::back_inserter(patch),
      CGAL::parameters::use_delaunay_triangulation(true).do_not_use_cubic_algorithm(loop.size() >
                                                                                    max_cubic_edges));
  double total = 0;
  for (const auto& t : patch)
    total += area(loop[static_cast<std::size_t>(t.first)], loop[static_cast<std::size_t>(t.second)],
                  loop[static_cast<std::size_t>(t.third)]);
  if (!patch.empty()) return total;
  // No triangulation (a degenerate loop): a fan from the centroid bounds the patch from above.
  Vec3 centre{};
  for (const auto& p : loop) centre += p;
  centre = centre * (1.0 / static_cast<double>(loop.size()));
  for (std::size_t i = 0; i < loop.size(); ++i) total += area(centre, loop[i], loop[(i + 1) % loop.size()]);
  return total;
}

}  // namespace detail

Result<SurfaceDistance> hausdorff_distance(const Mesh& a, const Mesh& b, std::size_t samples) {
  try {
    const auto ta = tree_triangles(a);
    const auto tb = tree_triangles(b);
    if (ta.empty() || tb.empty())
      return fail(ErrorCode::InvalidArgument,
                  "a surface distance needs two meshes with faces of nonzero area");
    TriangleTree tree_a(ta.cbegin(), ta.cend());
    TriangleTree tree_b(tb.cbegin(), tb.cend());
    tree_a.accelerate_distance_queries();
    tree_b.accelerate_distance_queries();
    SurfaceDistance d;
    double sum_sq = 0;
    for (const auto& [from, to] : {std::pair{&a, &tree_b}, std::pair{&b, &tree_a}}) {
      const auto points = sample_surface(*from, samples);
      for (const auto& p : points) {
        const double sq = to->squared_distance(p);
        sum_sq += sq;
        d.max_mm = std::max(d.max_mm, std::sqrt(sq));
      }
      d.samples += points.size();
    }
    d.rms_mm = d.samples > 0 ? std::sqrt(sum_sq / static_cast<double>(d.samples)) : 0;
    return d;
  } catch (const std::exception& e) {
    return fail(ErrorCode::Internal, std::string("surface distance failed: ") + e.what());
  }
}

namespace {

struct LocalMend {
  long long pairs = 0;  ///< self-intersecting pairs of the surface it started from
  std::size_t faces_cut = 0, holes = 0, rounds = 0;  ///< rounds = 0: not mended, nothing changed
  std::size_t triangles_before = 0, triangles_after = 0;
};

// Cuts out the intersecting faces with a ring around them and refills the holes, again on what is
// left, with a wider ring when a round does not reduce the count. Replaces `mesh` and `report`
// only when the result is a valid solid with the same shells and genera (cutting a band around
// where two shells overlap would split each into two) and close to the start (close_to).
Result<LocalMend> mend_locally(Mesh& mesh, MeshReport& report, const ValidateParams& vp, double diagonal,
                               StageProgress& stages) {
  auto log = logger("core");
  LocalMend out;
  out.pairs = report.self_intersecting_pairs;
  out.triangles_before = mesh.triangles.size();
  const auto genera = sorted_genera(report);
  Mesh current = mesh;
  MeshReport current_report = report;
  constexpr int max_rounds = 8, max_ring = 4;
  int ring = 1;
  std::size_t rounds = 0;
  for (int round = 0; round < max_rounds && current_report.self_intersecting_pairs > 0 && ring <= max_ring;
       ++round) {
    stages.range(static_cast<double>(round) / max_rounds, static_cast<double>(round + 1) / max_rounds);
    auto pairs = self_intersecting_pairs(current, &stages);
    if (!pairs) return tl::unexpected(pairs.error());
    const auto cut = faces_to_cut(current, *pairs, ring);
    std::optional<Refilled> mended;
    try {
      mended = refill(current, cut);
    } catch (const std::exception& e) {
      log->info("refilling around the self-intersections failed: {}", e.what());
    }
    if (!mended) {
      ring *= 2;
      continue;
    }
    round_to_float(mended->mesh);
    auto mrep = validate(mended->mesh, vp, &stages);
    if (!mrep) return tl::unexpected(mrep.error());
    const bool valid_but_crossings =
        mrep->closed && mrep->manifold && mrep->outward && mrep->duplicate_faces == 0 &&
        mrep->degenerate_repeated + mrep->degenerate_zero_area == 0 && mrep->internal_voids == 0;
    if (!valid_but_crossings || mrep->shells.size() != current_report.shells.size() ||
        sorted_genera(*mrep) != genera ||
        mrep->self_intersecting_pairs >= current_report.self_intersecting_pairs) {
      log->info("local self-intersection repair, round {} with {} ring(s), left: {} ({} shells, {} before)",
                round + 1, ring, remaining_problems(*mrep), mrep->shells.size(),
                current_report.shells.size());
      ring *= 2;
      continue;
    }
    out.faces_cut += static_cast<std::size_t>(std::count(cut.begin(), cut.end(), true));
    out.holes += mended->holes;
    ++rounds;
    current = std::move(mended->mesh);
    current_report = std::move(*mrep);
  }
  if (!(flawless(current_report) && close_to(mesh, report, current, current_report, diagonal))) {
    const auto d = hausdorff_distance(mesh, current, 50'000);
    log->info(
        "local self-intersection repair ({} rounds, {} faces cut) left: {}; volume {:.1f} mm³ of {:.1f}, "
        "within {:.3f} mm",
        rounds, out.faces_cut, remaining_problems(current_report), current_report.volume_mm3,
        report.volume_mm3, d ? d->max_mm : -1.0);
    return LocalMend{out.pairs, 0, 0, 0, out.triangles_before, out.triangles_before};
  }
  out.rounds = rounds;
  out.triangles_after = current.triangles.size();
  mesh = std::move(current);
  report = std::move(current_report);
  return out;
}

std::string mend_action(const LocalMend& m, long long pairs) {
  return fmt::format(
      "removed the {} self-intersecting face pair{} locally: cut out {} faces around them and refilled the "
      "{} "
      "hole{} ({} round{}; {} triangles before, {} after)",
      pairs, pairs == 1 ? "" : "s", m.faces_cut, m.holes, m.holes == 1 ? "" : "s", m.rounds,
      m.rounds == 1 ? "" : "s", m.triangles_before, m.triangles_after);
}

}  // namespace

Result<RepairResult> repair(const Mesh& input, const RepairParams& params, Progress* progress) {
  auto log = logger("core");
  StageProgress stages(progress);
  RepairResult out;
  ValidateParams vp;
  vp.max_hole_edges = params.max_hole_edges;
  vp.max_hole_area_rel = params.max_hole_area_rel;
  stages.stage("checking the input");
  auto before = validate(input, vp, &stages);
  if (!before) return tl::unexpected(before.error());
  out.before = *before;
  if (input.triangles.empty()) return fail(ErrorCode::Unrepairable, "the mesh has no triangles");
  // Holes too large to fill: refused in validation's words (one computation, one sentence). A weld
  // with a tolerance can close some, so then repair_surface judges them (in the same words).
  if (out.before.unfillable_holes > 0 && params.weld_tolerance_rel == 0)
    return fail(ErrorCode::Unrepairable, out.before.reason);
  const double diagonal = out.before.bbox.diagonal();

  stages.stage("repairing the surface");
  stages.range(0, 0.3);
  Mesh work = input;
  const std::size_t welded = weld_exact(work);
  if (welded > 0) out.actions.push_back(fmt::format("welded {} duplicate vertices", welded));
  if (params.weld_tolerance_rel > 0) {
    const std::size_t merged = weld_with_tolerance(work, params.weld_tolerance_rel * diagonal);
    if (merged > 0)
      out.actions.push_back(fmt::format("merged {} vertices closer than {:.4g} mm", merged,
                                        params.weld_tolerance_rel * diagonal));
  }
  const Mesh welded_input = work;

  Result<Mesh> surface = [&]() -> Result<Mesh> {
    try {
      return repair_surface(work, params, out.actions);
    } catch (const std::exception& e) {
      return fail(ErrorCode::Internal, std::string("CGAL repair failed: ") + e.what());
    }
  }();
  if (!surface && surface.error().code != ErrorCode::Internal) return tl::unexpected(surface.error());
  if (surface) work = std::move(*surface);
  round_to_float(work);
  if (surface && out.before.inconsistent_edges > 0)
    out.actions.push_back(fmt::format("re-wound faces so that the {} inconsistently oriented edges agree",
                                      out.before.inconsistent_edges));
  if (stages.cancelled()) return fail(ErrorCode::Cancelled, "repair cancelled");

  stages.range(0.3, 0.6);
  auto report = validate(work, vp, &stages);
  if (!report) return tl::unexpected(report.error());
  stages.range(0.6, 1);
  if (const auto n = drop_flat_shells(work, *report, diagonal); n > 0) {
    out.actions.push_back(
        fmt::format("removed {} dangling sheet{} that enclose no volume", n, n == 1 ? "" : "s"));
    report = validate(work, vp, &stages);
    if (!report) return tl::unexpected(report.error());
  }
  if (const auto d = drop_tiny_shells(work, *report, params.min_shell_volume_mm3); d.count > 0) {
    out.actions.push_back(tiny_shells_action(d, params.min_shell_volume_mm3));
    report = validate(work, vp, &stages);
    if (!report) return tl::unexpected(report.error());
  }
  if (params.fill_internal_voids && report->internal_voids > 0) {
    const auto n = drop_internal_voids(work, *report);
    out.actions.push_back(
        fmt::format("filled {} sealed internal void{} (removed the inner shell)", n, n == 1 ? "" : "s"));
    report = validate(work, vp, &stages);
    if (!report) return tl::unexpected(report.error());
  }

  // Self-intersections of an otherwise valid surface are mended where they are (mend_locally);
  // the voxel rebuild below only when that fails.
  if (!flawless(*report) && report->self_intersecting_pairs > 0 && report->closed && report->manifold &&
      report->oriented) {
    stages.stage("removing self-intersections");
    auto mend = mend_locally(work, *report, vp, diagonal, stages);
    if (!mend) return tl::unexpected(mend.error());
    if (mend->rounds > 0) {
      // In inspect's count (splitting non-manifold vertices above can add touching pairs).
      const auto pairs = out.before.self_intersecting_pairs > 0
                             ? std::min(mend->pairs, out.before.self_intersecting_pairs)
                             : mend->pairs;
      out.actions.push_back(mend_action(*mend, pairs));
      out.local_faces_cut = mend->faces_cut;
    }
  }
  if (!flawless(*report)) {
    if (!params.voxel_fallback)
      return fail(ErrorCode::Unrepairable,
                  fmt::format("{} remain after repair; allow the voxel fallback to rebuild the surface",
                              remaining_problems(*report)));
    const std::string why = fallback_reason(*report, out.before);
    stages.stage("voxel rebuild");
    // First the adaptive surface (far fewer triangles). Adaptive merging can fold a thin feature
    // onto itself, and a voxel surface can (rarely) pinch where two sheets pass within a voxel:
    // then retry without adaptivity, and finer.
    struct Attempt {
      double voxel_mm, adaptivity;
    };
    const double voxel = params.voxel_size_rel * diagonal;
    std::vector<Attempt> attempts;
    if (params.voxel_adaptivity > 0) attempts.push_back({voxel, params.voxel_adaptivity});
    double uniform = voxel;
    for (int i = 0; i < 3; ++i, uniform *= 0.85) attempts.push_back({uniform, 0.0});
    for (std::size_t k = 0; k < attempts.size(); ++k) {
      const auto& attempt = attempts[k];
      stages.range(static_cast<double>(k) / static_cast<double>(attempts.size()),
                   static_cast<double>(k + 1) / static_cast<double>(attempts.size()));
      // The hole-filled surface when it is closed (its inside is well defined), else the input.
      auto vr = voxel_remesh(report->boundary_edges == 0 ? work : welded_input, attempt.voxel_mm,
                             attempt.adaptivity, &stages);
      if (!vr) return tl::unexpected(vr.error());
      round_to_float(vr->mesh);
      auto vrep = validate(vr->mesh, vp, &stages);
      if (!vrep) return tl::unexpected(vrep.error());
      if (params.fill_internal_voids && vrep->internal_voids > 0) {
        drop_internal_voids(vr->mesh, *vrep);
        vrep = validate(vr->mesh, vp, &stages);
        if (!vrep) return tl::unexpected(vrep.error());
      }
      // Thin tips can come out of the level set as zero-volume shells of their own.
      const auto debris = drop_tiny_shells(vr->mesh, *vrep, params.min_shell_volume_mm3);
      if (debris.count > 0) {
        vrep = validate(vr->mesh, vp, &stages);
        if (!vrep) return tl::unexpected(vrep.error());
      }
      // An adaptive surface can fold a thin feature onto itself in a few places: mend those
      // locally rather than rebuild finer and without adaptivity (many times the triangles).
      std::optional<LocalMend> voxel_mend;
      if (!flawless(*vrep) && vrep->self_intersecting_pairs > 0 && vrep->closed && vrep->manifold &&
          vrep->oriented) {
        auto mend = mend_locally(vr->mesh, *vrep, vp, diagonal, stages);
        if (!mend) return tl::unexpected(mend.error());
        if (mend->rounds > 0) voxel_mend = *mend;
      }
      if (flawless(*vrep)) {
        out.actions.push_back(
            fmt::format("rebuilt the surface from a {:.3f} mm voxel level set because {} remained",
                        attempt.voxel_mm, why));
        if (voxel_mend) {
          out.actions.push_back(
              fmt::format("mended the voxel surface where it folded onto itself: cut out {} faces and "
                          "refilled the {} hole{}",
                          voxel_mend->faces_cut, voxel_mend->holes, voxel_mend->holes == 1 ? "" : "s"));
          out.local_faces_cut += voxel_mend->faces_cut;
        }
        if (debris.count > 0) out.actions.push_back(tiny_shells_action(debris, params.min_shell_volume_mm3));
        out.voxel_remeshed = true;
        out.voxel_size_mm = vr->voxel_size_mm;
        out.voxel_volume_mm3 = vr->level_set_volume_mm3;
        work = std::move(vr->mesh);
        report = std::move(vrep);
        break;
      }
      log->info("voxel remesh at {:.3f} mm, adaptivity {} left: {}", attempt.voxel_mm, attempt.adaptivity,
                remaining_problems(*vrep));
    }
    if (!flawless(*report))
      return fail(ErrorCode::Unrepairable, fmt::format("{} remain even after a voxel remesh", why));
  }
  if (out.actions.empty()) out.actions.push_back("nothing to repair: the mesh was already a valid solid");

  stages.stage("measuring the change");
  auto distance = hausdorff_distance(input, work);
  if (distance) {
    out.hausdorff_max_mm = distance->max_mm;
    out.hausdorff_rms_mm = distance->rms_mm;
  }
  out.mesh = std::move(work);
  out.after = std::move(*report);
  stages.finish();
  return out;
}

}  // namespace moldcell::core
