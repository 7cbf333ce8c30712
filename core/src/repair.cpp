// Mesh repair on CGAL's polygon-soup and Polygon_mesh_processing tools, with the OpenVDB voxel
// remesh (voxel_remesh.cpp) as the fallback. Every step says what it changed.

#include <moldcell/core/repair.hpp>

#include <cmath>
#include <unordered_map>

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

bool flawless(const MeshReport& r) { return r.verdict == Verdict::Ready; }

// STL stores float32: round so that the checks below judge the mesh that will be written.
void round_to_float(Mesh& m) {
  for (auto& v : m.vertices)
    for (int k = 0; k < 3; ++k) v[k] = static_cast<double>(static_cast<float>(v[k]));
}

// The CGAL part: soup repair, consistent orientation, stitching, degeneracies, holes.
Result<Mesh> repair_surface(const Mesh& input, const RepairParams& params, std::vector<std::string>& actions) {
  std::vector<Point> points;
  points.reserve(input.vertices.size());
  for (const auto& v : input.vertices) points.emplace_back(v.x, v.y, v.z);
  std::vector<Polygon> polygons;
  polygons.reserve(input.triangles.size());
  for (const auto& t : input.triangles) polygons.push_back({t[0], t[1], t[2]});

  const std::size_t faces_before = polygons.size();
  PMP::repair_polygon_soup(points, polygons, CGAL::parameters::erase_all_duplicates(false).require_same_orientation(false));
  if (polygons.size() != faces_before)
    actions.push_back(fmt::format("removed {} degenerate or duplicate faces", faces_before - polygons.size()));
  if (polygons.empty()) return fail(ErrorCode::Unrepairable, "nothing is left after removing degenerate faces");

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
  // whole surface, as validation judges it); larger ones mean a sheet, not a solid.
  std::vector<SurfaceMesh::Halfedge_index> cycles;
  PMP::extract_boundary_cycles(sm, std::back_inserter(cycles));
  const double total_area = PMP::area(sm);
  std::size_t filled = 0, added = 0, too_large = 0;
  double largest_fraction = 0;
  std::size_t longest_edges = 0;
  for (auto h : cycles) {
    std::vector<Vec3> loop;
    for (auto hh : CGAL::halfedges_around_face(h, sm)) {
      const auto& p = sm.point(sm.source(hh));
      loop.push_back({p.x(), p.y(), p.z()});
    }
    auto refuse = [&](double fraction) {
      ++too_large;
      largest_fraction = std::max(largest_fraction, fraction);
      longest_edges = std::max(longest_edges, loop.size());
    };
    if (loop.size() > static_cast<std::size_t>(params.max_hole_edges)) {
      refuse(0);
      continue;
    }
    const double fraction = detail::hole_patch_area(loop) / std::max(total_area, 1e-300);
    if (fraction > params.max_hole_area_rel) {
      refuse(fraction);
      continue;
    }
    std::vector<SurfaceMesh::Face_index> new_faces;
    std::vector<SurfaceMesh::Vertex_index> new_vertices;
    PMP::triangulate_and_refine_hole(sm, h, std::back_inserter(new_faces), std::back_inserter(new_vertices));
    // Refinement flips edges and so moves the patch a little: judge what was actually added.
    const double patch_fraction = PMP::area(new_faces, sm) / std::max(total_area, 1e-300);
    if (patch_fraction > params.max_hole_area_rel) {
      refuse(patch_fraction);
      continue;
    }
    ++filled;
    added += new_faces.size();
  }
  if (filled > 0) actions.push_back(fmt::format("filled {} holes with {} triangles", filled, added));
  if (too_large > 0)
    return fail(ErrorCode::Unrepairable,
                fmt::format("open surface, not a solid: {} hole{} too large to fill (the longest has {} edges, "
                            "limit {}; the largest patch would cover {:.0f}% of the surface, limit {:.0f}%); close "
                            "it in a modelling tool",
                            too_large, too_large == 1 ? " is" : "s are", longest_edges, params.max_hole_edges,
                            100 * largest_fraction, 100 * params.max_hole_area_rel));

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
  // The reason text is "problem, problem; run ..." for repairable meshes.
  const auto cut = r.reason.find("; run");
  return cut == std::string::npos ? r.reason : r.reason.substr(0, cut);
}

}  // namespace

namespace detail {

double hole_patch_area(const std::vector<Vec3>& loop) {
  auto area = [](const Vec3& p, const Vec3& q, const Vec3& r) { return norm(cross(q - p, r - p)) / 2; };
  std::vector<Point> polyline;
  polyline.reserve(loop.size());
  for (const auto& p : loop) polyline.emplace_back(p.x, p.y, p.z);
  std::vector<CGAL::Triple<int, int, int>> patch;
  PMP::triangulate_hole_polyline(polyline, std::back_inserter(patch));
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

Result<RepairResult> repair(const Mesh& input, const RepairParams& params, Progress* progress) {
  auto log = logger("core");
  RepairResult out;
  ValidateParams vp;
  vp.max_hole_edges = params.max_hole_edges;
  vp.max_hole_area_rel = params.max_hole_area_rel;
  auto before = validate(input, vp, progress);
  if (!before) return tl::unexpected(before.error());
  out.before = *before;
  if (input.triangles.empty()) return fail(ErrorCode::Unrepairable, "the mesh has no triangles");
  const double diagonal = out.before.bbox.diagonal();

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

  if (progress) progress->update("repair", 0.2);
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
  if (progress && progress->cancelled()) return fail(ErrorCode::Cancelled, "repair cancelled");

  auto report = validate(work, vp, progress);
  if (!report) return tl::unexpected(report.error());
  if (const auto n = drop_flat_shells(work, *report, diagonal); n > 0) {
    out.actions.push_back(fmt::format("removed {} dangling sheet{} that enclose no volume", n, n == 1 ? "" : "s"));
    report = validate(work, vp, progress);
    if (!report) return tl::unexpected(report.error());
  }
  if (const auto d = drop_tiny_shells(work, *report, params.min_shell_volume_mm3); d.count > 0) {
    out.actions.push_back(tiny_shells_action(d, params.min_shell_volume_mm3));
    report = validate(work, vp, progress);
    if (!report) return tl::unexpected(report.error());
  }
  if (params.fill_internal_voids && report->internal_voids > 0) {
    const auto n = drop_internal_voids(work, *report);
    out.actions.push_back(fmt::format("filled {} sealed internal void{} (removed the inner shell)", n, n == 1 ? "" : "s"));
    report = validate(work, vp, progress);
    if (!report) return tl::unexpected(report.error());
  }

  if (!flawless(*report)) {
    if (!params.voxel_fallback)
      return fail(ErrorCode::Unrepairable,
                  fmt::format("{} remain after repair; allow the voxel fallback to rebuild the surface",
                              remaining_problems(*report)));
    const std::string why = remaining_problems(*report);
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
    for (const auto& attempt : attempts) {
      if (progress) progress->update("voxel remesh", 0.0);
      // The hole-filled surface when it is closed (its inside is well defined), else the input.
      auto vr = voxel_remesh(report->boundary_edges == 0 ? work : welded_input, attempt.voxel_mm,
                             attempt.adaptivity, progress);
      if (!vr) return tl::unexpected(vr.error());
      round_to_float(vr->mesh);
      auto vrep = validate(vr->mesh, vp, progress);
      if (!vrep) return tl::unexpected(vrep.error());
      if (params.fill_internal_voids && vrep->internal_voids > 0) {
        drop_internal_voids(vr->mesh, *vrep);
        vrep = validate(vr->mesh, vp, progress);
        if (!vrep) return tl::unexpected(vrep.error());
      }
      // Thin tips can come out of the level set as zero-volume shells of their own.
      const auto debris = drop_tiny_shells(vr->mesh, *vrep, params.min_shell_volume_mm3);
      if (debris.count > 0) {
        vrep = validate(vr->mesh, vp, progress);
        if (!vrep) return tl::unexpected(vrep.error());
      }
      if (flawless(*vrep)) {
        out.actions.push_back(fmt::format("rebuilt the surface from a {:.3f} mm voxel level set because {} remained",
                                          attempt.voxel_mm, why));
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
  out.mesh = std::move(work);
  out.after = std::move(*report);
  if (progress) progress->update("repair", 1.0);
  return out;
}

}  // namespace moldcell::core
