// Topological and geometric checks of a triangle soup. Plain C++ on sorted edge lists; the exact
// self-intersection test lives in self_intersections.cpp (CGAL).

#include <moldcell/core/validate.hpp>

#include <algorithm>
#include <array>
#include <cmath>
#include <numeric>

#include <fmt/format.h>

#include "topology.hpp"

namespace moldcell::core {

void describe(ValidateParams& p, FieldVisitor& v) {
  v.field("check_self_intersections", p.check_self_intersections);
  v.field("max_hole_edges", p.max_hole_edges, {3, 100000});
  v.field("max_hole_area_rel", p.max_hole_area_rel, {0, 1});
}

std::string_view to_string(Verdict v) {
  switch (v) {
    case Verdict::Ready: return "ready to mold";
    case Verdict::Repairable: return "repairable";
    case Verdict::Rejected: return "rejected";
  }
  return "rejected";
}

namespace {

// Parity of crossings of a ray from p along a fixed, generic direction with the triangles of
// one shell: odd means inside. The direction is irrational-ish to avoid hitting edges.
bool point_inside_shell(const Mesh& mesh, const std::vector<std::uint32_t>& faces, const Vec3& p) {
  const Vec3 dir = normalized(Vec3{0.5773502691896258, 0.5773502691896258 + 1.234e-3, 0.5773502691896258 - 2.345e-3});
  int crossings = 0;
  for (auto f : faces) {
    const auto& t = mesh.triangles[f];
    const Vec3 a = mesh.vertices[t[0]], b = mesh.vertices[t[1]], c = mesh.vertices[t[2]];
    // Möller–Trumbore.
    const Vec3 e1 = b - a, e2 = c - a;
    const Vec3 h = cross(dir, e2);
    const double det = dot(e1, h);
    if (std::abs(det) < 1e-300) continue;
    const double inv = 1.0 / det;
    const Vec3 s = p - a;
    const double u = dot(s, h) * inv;
    if (u < 0 || u > 1) continue;
    const Vec3 q = cross(s, e1);
    const double v = dot(dir, q) * inv;
    if (v < 0 || u + v > 1) continue;
    if (dot(e2, q) * inv > 0) ++crossings;
  }
  return crossings % 2 == 1;
}

}  // namespace

Result<MeshReport> validate(const Mesh& mesh, const ValidateParams& params, Progress* progress) {
  MeshReport r;
  r.triangles = mesh.triangles.size();
  r.bbox = bounding_box(mesh);
  if (progress) progress->update("validating", 0.0);

  std::vector<bool> used(mesh.vertices.size());
  for (const auto& t : mesh.triangles)
    for (auto i : t) used[i] = true;
  r.vertices = static_cast<std::size_t>(std::count(used.begin(), used.end(), true));

  // Degenerate and duplicate faces.
  std::vector<bool> degenerate(mesh.triangles.size());
  for (std::size_t f = 0; f < mesh.triangles.size(); ++f) {
    const auto& t = mesh.triangles[f];
    if (t[0] == t[1] || t[1] == t[2] || t[0] == t[2]) {
      ++r.degenerate_repeated;
      degenerate[f] = true;
      continue;
    }
    const Vec3 a = mesh.vertices[t[0]], b = mesh.vertices[t[1]], c = mesh.vertices[t[2]];
    const double longest = std::max({dot(b - a, b - a), dot(c - b, c - b), dot(a - c, a - c)});
    if (norm(cross(b - a, c - a)) <= 1e-12 * longest) ++r.degenerate_zero_area;
  }
  r.duplicate_faces = detail::count_duplicate_faces(mesh);

  const detail::EdgeTable edges = detail::build_edge_table(mesh, degenerate);
  r.edges = edges.edges.size();
  for (const auto& e : edges.edges) {
    if (e.faces == 1) ++r.boundary_edges;
    if (e.faces > 2) ++r.nonmanifold_edges;
    if (e.faces == 2 && !e.opposite) ++r.inconsistent_edges;
  }
  r.nonmanifold_vertices = detail::count_nonmanifold_vertices(mesh, degenerate, edges);

  // Hole sizes are judged as repair sees them, after welding coincident vertices (OBJ and
  // STL exports often duplicate them along seams, which looks like long open loops).
  Mesh welded;
  const Mesh* hole_mesh = &mesh;
  detail::EdgeTable welded_edges;
  const detail::EdgeTable* hole_edges = &edges;
  if (r.boundary_edges > 0) {
    welded = mesh;
    if (weld_exact(welded) > 0) {
      welded_edges = detail::build_edge_table(welded, degenerate);
      hole_mesh = &welded;
      hole_edges = &welded_edges;
    }
  }
  const auto loops = detail::boundary_loops(*hole_edges);
  r.boundary_loops = loops.size();
  for (const auto& loop : loops) {
    double perimeter = 0;
    for (std::size_t i = 0; i < loop.size(); ++i)
      perimeter += norm(hole_mesh->vertices[loop[(i + 1) % loop.size()]] - hole_mesh->vertices[loop[i]]);
    r.largest_hole_edges = std::max(r.largest_hole_edges, loop.size());
    r.largest_hole_perimeter_mm = std::max(r.largest_hole_perimeter_mm, perimeter);
    // Loops repair would refuse for their length alone need no patch.
    if (loop.size() > static_cast<std::size_t>(params.max_hole_edges)) continue;
    std::vector<Vec3> points;
    for (auto v : loop) points.push_back(hole_mesh->vertices[v]);
    r.largest_hole_area_mm2 = std::max(r.largest_hole_area_mm2, detail::hole_patch_area(points));
  }

  r.closed = r.boundary_edges == 0 && r.nonmanifold_edges == 0 && r.degenerate_repeated == 0;
  r.manifold = r.nonmanifold_edges == 0 && r.nonmanifold_vertices == 0;
  r.oriented = r.inconsistent_edges == 0 && r.nonmanifold_edges == 0;
  r.area_mm2 = surface_area(mesh);
  r.volume_mm3 = signed_volume(mesh);
  r.outward = r.oriented && r.volume_mm3 > 0;
  if (progress && progress->cancelled()) return fail(ErrorCode::Cancelled, "validation cancelled");
  if (progress) progress->update("validating", 0.3);

  // Shells: faces connected across manifold edges.
  const auto component = detail::face_components(mesh.triangles.size(), edges);
  r.face_shell.assign(mesh.triangles.size(), MeshReport::no_shell);
  std::vector<std::vector<std::uint32_t>> shell_faces;
  {
    std::vector<std::uint32_t> shell_of_component(mesh.triangles.size(), MeshReport::no_shell);
    for (std::size_t f = 0; f < mesh.triangles.size(); ++f) {
      if (degenerate[f]) continue;
      auto& s = shell_of_component[component[f]];
      if (s == MeshReport::no_shell) {
        s = static_cast<std::uint32_t>(shell_faces.size());
        shell_faces.emplace_back();
      }
      r.face_shell[f] = s;
      shell_faces[s].push_back(static_cast<std::uint32_t>(f));
    }
  }
  for (const auto& faces : shell_faces) {
    ShellReport s;
    Mesh part;
    part.vertices = mesh.vertices;
    for (auto f : faces) part.triangles.push_back(mesh.triangles[f]);
    compact_vertices(part);
    s.triangles = faces.size();
    s.vertices = part.vertices.size();
    const detail::EdgeTable pe = detail::build_edge_table(part, std::vector<bool>(part.triangles.size()));
    bool closed = true, oriented = true;
    for (const auto& e : pe.edges) {
      closed = closed && e.faces == 2;
      oriented = oriented && (e.faces != 2 || e.opposite);
    }
    s.closed = closed;
    s.oriented = closed && oriented;
    const bool manifold_vertices =
        detail::count_nonmanifold_vertices(part, std::vector<bool>(part.triangles.size()), pe) == 0;
    if (s.oriented && manifold_vertices) {
      const long long chi = static_cast<long long>(s.vertices) - static_cast<long long>(pe.edges.size()) +
                            static_cast<long long>(s.triangles);
      s.genus = static_cast<int>((2 - chi) / 2);
    }
    s.volume_mm3 = signed_volume(part);
    s.area_mm2 = surface_area(part);
    r.shells.push_back(s);
  }

  // Nesting: which closed shells lie inside which (innermost container wins).
  constexpr std::size_t max_nesting_shells = 256;
  if (r.shells.size() > 1 && r.shells.size() <= max_nesting_shells) {
    for (std::size_t i = 0; i < r.shells.size(); ++i) {
      const Vec3 probe = mesh.vertices[mesh.triangles[shell_faces[i].front()][0]];
      double best_volume = std::numeric_limits<double>::infinity();
      for (std::size_t j = 0; j < r.shells.size(); ++j) {
        if (i == j || !r.shells[j].closed) continue;
        if (std::abs(r.shells[j].volume_mm3) <= std::abs(r.shells[i].volume_mm3)) continue;
        if (point_inside_shell(mesh, shell_faces[j], probe) && std::abs(r.shells[j].volume_mm3) < best_volume) {
          best_volume = std::abs(r.shells[j].volume_mm3);
          r.shells[i].enclosed_by = static_cast<int>(j);
        }
      }
    }
    for (auto& s : r.shells) {
      s.internal_void = s.closed && s.enclosed_by >= 0 && s.volume_mm3 < 0 &&
                        r.shells[static_cast<std::size_t>(s.enclosed_by)].volume_mm3 > 0;
      r.internal_voids += s.internal_void;
    }
  }
  // With voids, "outward" means every outer shell is positive (the voids are negative by design).
  if (r.oriented && r.internal_voids > 0) {
    r.outward = std::all_of(r.shells.begin(), r.shells.end(),
                            [](const ShellReport& s) { return s.internal_void || s.volume_mm3 > 0; });
  }
  if (progress) progress->update("validating", 0.5);

  if (params.check_self_intersections && !mesh.triangles.empty()) {
    auto si = count_self_intersections(mesh, progress);
    if (!si) return tl::unexpected(si.error());
    r.self_intersecting_pairs = *si;
  }
  if (progress) progress->update("validating", 1.0);

  // Verdict, most serious problem first.
  const bool holes_small = r.largest_hole_edges <= static_cast<std::size_t>(params.max_hole_edges) &&
                           r.largest_hole_area_mm2 <= params.max_hole_area_rel * r.area_mm2;
  const bool flawless = r.closed && r.manifold && r.outward && r.degenerate_repeated == 0 &&
                        r.degenerate_zero_area == 0 && r.duplicate_faces == 0 && r.self_intersecting_pairs <= 0 &&
                        r.internal_voids == 0;
  std::vector<std::string> problems;
  if (r.boundary_edges > 0)
    problems.push_back(fmt::format("{} hole{} ({} boundary edges)", r.boundary_loops, r.boundary_loops == 1 ? "" : "s",
                                   r.boundary_edges));
  if (r.nonmanifold_edges > 0) problems.push_back(fmt::format("{} non-manifold edges", r.nonmanifold_edges));
  if (r.nonmanifold_vertices > 0) problems.push_back(fmt::format("{} non-manifold vertices", r.nonmanifold_vertices));
  if (r.inconsistent_edges > 0)
    problems.push_back(fmt::format("{} inconsistently oriented edges", r.inconsistent_edges));
  else if (r.oriented && !r.outward)
    problems.push_back("faces point inward");
  if (r.degenerate_repeated + r.degenerate_zero_area > 0)
    problems.push_back(fmt::format("{} degenerate faces", r.degenerate_repeated + r.degenerate_zero_area));
  if (r.duplicate_faces > 0) problems.push_back(fmt::format("{} duplicate faces", r.duplicate_faces));
  if (r.self_intersecting_pairs > 0)
    problems.push_back(fmt::format("{} self-intersecting face pairs", r.self_intersecting_pairs));
  if (r.internal_voids > 0)
    problems.push_back(fmt::format("{} sealed internal void{} (cannot be cast)", r.internal_voids,
                                   r.internal_voids == 1 ? "" : "s"));

  if (r.triangles == 0) {
    r.verdict = Verdict::Rejected;
    r.reason = "the mesh has no triangles";
  } else if (flawless) {
    r.verdict = Verdict::Ready;
    r.reason = fmt::format("closed, manifold, outward-facing solid of {} shell{}", r.shells.size(),
                           r.shells.size() == 1 ? "" : "s");
  } else if (r.boundary_edges > 0 && !holes_small) {
    r.verdict = Verdict::Rejected;
    const auto too_big =
        r.largest_hole_edges > static_cast<std::size_t>(params.max_hole_edges)
            ? fmt::format("the longest has {} edges (limit {})", r.largest_hole_edges, params.max_hole_edges)
            : fmt::format("the largest would need a patch of {:.0f}% of the surface (limit {:.0f}%)",
                          100 * r.largest_hole_area_mm2 / std::max(r.area_mm2, 1e-300), 100 * params.max_hole_area_rel);
    r.reason = fmt::format("open surface, not a solid: {} boundary loop{}, {}; close it in a modelling tool",
                           r.boundary_loops, r.boundary_loops == 1 ? "" : "s", too_big);
  } else {
    r.verdict = Verdict::Repairable;
    r.reason = fmt::format("{}; run `moldcell repair` (or --repair)", fmt::join(problems, ", "));
  }
  return r;
}

std::vector<std::size_t> tiny_shells(const MeshReport& report, double min_volume_mm3) {
  std::vector<std::size_t> out;
  if (report.shells.size() < 2) return out;
  std::size_t largest = 0;
  for (std::size_t s = 1; s < report.shells.size(); ++s)
    if (std::abs(report.shells[s].volume_mm3) > std::abs(report.shells[largest].volume_mm3)) largest = s;
  for (std::size_t s = 0; s < report.shells.size(); ++s) {
    const auto& shell = report.shells[s];
    if (s != largest && shell.closed && !shell.internal_void && std::abs(shell.volume_mm3) < min_volume_mm3)
      out.push_back(s);
  }
  return out;
}

nlohmann::json to_json(const MeshReport& r) {
  nlohmann::json shells = nlohmann::json::array();
  for (const auto& s : r.shells)
    shells.push_back({{"triangles", s.triangles},
                      {"vertices", s.vertices},
                      {"closed", s.closed},
                      {"oriented", s.oriented},
                      {"genus", s.genus >= 0 ? nlohmann::json(s.genus) : nlohmann::json(nullptr)},
                      {"volume_mm3", s.volume_mm3},
                      {"area_mm2", s.area_mm2},
                      {"enclosed_by", s.enclosed_by},
                      {"internal_void", s.internal_void}});
  const auto box = [&](const Vec3& v) { return nlohmann::json::array({v.x, v.y, v.z}); };
  return {{"triangles", r.triangles},
          {"vertices", r.vertices},
          {"edges", r.edges},
          {"shells", shells},
          {"boundary_edges", r.boundary_edges},
          {"boundary_loops", r.boundary_loops},
          {"largest_hole_edges", r.largest_hole_edges},
          {"largest_hole_perimeter_mm", r.largest_hole_perimeter_mm},
          {"largest_hole_area_mm2", r.largest_hole_area_mm2},
          {"nonmanifold_edges", r.nonmanifold_edges},
          {"nonmanifold_vertices", r.nonmanifold_vertices},
          {"inconsistent_edges", r.inconsistent_edges},
          {"degenerate_repeated", r.degenerate_repeated},
          {"degenerate_zero_area", r.degenerate_zero_area},
          {"duplicate_faces", r.duplicate_faces},
          {"self_intersecting_pairs",
           r.self_intersecting_pairs >= 0 ? nlohmann::json(r.self_intersecting_pairs) : nlohmann::json(nullptr)},
          {"closed", r.closed},
          {"manifold", r.manifold},
          {"oriented", r.oriented},
          {"outward", r.outward},
          {"internal_voids", r.internal_voids},
          {"area_mm2", r.area_mm2},
          {"volume_mm3", r.volume_mm3},
          {"bbox_min", r.bbox.empty() ? nlohmann::json(nullptr) : box(r.bbox.min)},
          {"bbox_max", r.bbox.empty() ? nlohmann::json(nullptr) : box(r.bbox.max)},
          {"verdict", std::string(to_string(r.verdict))},
          {"reason", r.reason}};
}

std::string format_report(const MeshReport& r, const std::string& name) {
  std::string genus;
  for (std::size_t i = 0; i < r.shells.size(); ++i) {
    if (i > 0) genus += ", ";
    if (i == 8 && r.shells.size() > 9) {
      genus += fmt::format("... ({} shells)", r.shells.size());
      break;
    }
    genus += r.shells[i].genus >= 0 ? std::to_string(r.shells[i].genus) : "-";
  }
  const Vec3 size = r.bbox.size();
  std::string out;
  out += fmt::format("{}\n", name);
  out += fmt::format("  triangles            {}\n", r.triangles);
  out += fmt::format("  vertices             {}\n", r.vertices);
  out += fmt::format("  shells               {} (genus {})\n", r.shells.size(), genus);
  out += fmt::format("  closed               {}\n", r.closed ? "yes" : "no");
  out += fmt::format("  boundary edges       {} in {} loops\n", r.boundary_edges, r.boundary_loops);
  out += fmt::format("  non-manifold         {} edges, {} vertices\n", r.nonmanifold_edges, r.nonmanifold_vertices);
  out += fmt::format("  orientation          {}\n",
                     r.oriented ? (r.outward ? "consistent, outward" : "consistent, inward")
                                : fmt::format("inconsistent ({} edges)", r.inconsistent_edges));
  out += fmt::format("  degenerate faces     {} repeated-vertex, {} zero-area\n", r.degenerate_repeated,
                     r.degenerate_zero_area);
  out += fmt::format("  duplicate faces      {}\n", r.duplicate_faces);
  out += fmt::format("  self-intersections   {}\n",
                     r.self_intersecting_pairs < 0 ? std::string("not checked")
                                                   : fmt::format("{} face pairs", r.self_intersecting_pairs));
  out += fmt::format("  internal voids       {}\n", r.internal_voids);
  out += fmt::format("  area                 {:.2f} mm²\n", r.area_mm2);
  out += fmt::format("  volume               {:.2f} mm³\n", r.volume_mm3);
  out += fmt::format("  size                 {:.2f} × {:.2f} × {:.2f} mm\n", size.x, size.y, size.z);
  out += fmt::format("  verdict              {}: {}\n", to_string(r.verdict), r.reason);
  return out;
}

}  // namespace moldcell::core
