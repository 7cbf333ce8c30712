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
    case Verdict::Ready:
      return "ready to mold";
    case Verdict::Repairable:
      return "repairable";
    case Verdict::Rejected:
      return "rejected";
  }
  return "rejected";
}

namespace {

// Reports a sub-step as the part [lo, hi] of the one "validating" bar, so that it is drawn once.
class SubProgress final : public Progress {
 public:
  SubProgress(Progress* outer, double lo, double hi) : outer_(outer), lo_(lo), hi_(hi) {}
  void update(std::string_view, double fraction) override {
    if (outer_) outer_->update("validating", lo_ + (hi_ - lo_) * std::clamp(fraction, 0.0, 1.0));
  }
  bool cancelled() const override { return outer_ && outer_->cancelled(); }

 private:
  Progress* outer_;
  double lo_, hi_;
};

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
  const double area = surface_area(mesh);
  for (const auto& loop : loops) {
    HoleReport h;
    h.edges = loop.size();
    std::vector<Vec3> points;
    points.reserve(loop.size());
    for (std::size_t i = 0; i < loop.size(); ++i) {
      points.push_back(hole_mesh->vertices[loop[i]]);
      h.perimeter_mm += norm(hole_mesh->vertices[loop[(i + 1) % loop.size()]] - hole_mesh->vertices[loop[i]]);
    }
    h.patch_area_mm2 = detail::hole_patch_area(points);
    h.patch_area_rel = h.patch_area_mm2 / std::max(area, 1e-300);
    h.fillable = h.edges <= static_cast<std::size_t>(params.max_hole_edges) &&
                 h.patch_area_rel <= params.max_hole_area_rel;
    r.unfillable_holes += !h.fillable;
    r.holes.push_back(h);
  }
  std::stable_sort(r.holes.begin(), r.holes.end(), [](const HoleReport& a, const HoleReport& b) {
    return a.fillable != b.fillable ? !a.fillable : a.patch_area_mm2 > b.patch_area_mm2;
  });
  if (!r.holes.empty()) {
    r.largest_hole_edges = r.holes.front().edges;
    r.largest_hole_perimeter_mm = r.holes.front().perimeter_mm;
    r.largest_hole_area_mm2 = r.holes.front().patch_area_mm2;
  }

  r.closed = r.boundary_edges == 0 && r.nonmanifold_edges == 0 && r.degenerate_repeated == 0;
  r.manifold = r.nonmanifold_edges == 0 && r.nonmanifold_vertices == 0;
  r.oriented = r.inconsistent_edges == 0 && r.nonmanifold_edges == 0;
  r.area_mm2 = area;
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
  // Each shell on its own vertices (a scratch map, so that 10,000 shells do not copy the vertex
  // array 10,000 times).
  std::vector<std::uint32_t> local(mesh.vertices.size(), MeshReport::no_shell);
  for (const auto& faces : shell_faces) {
    ShellReport s;
    Mesh part;
    part.triangles.reserve(faces.size());
    for (auto f : faces) {
      Triangle t = mesh.triangles[f];
      for (auto& v : t) {
        if (local[v] == MeshReport::no_shell) {
          local[v] = static_cast<std::uint32_t>(part.vertices.size());
          part.vertices.push_back(mesh.vertices[v]);
        }
        v = local[v];
      }
      part.triangles.push_back(t);
    }
    for (auto f : faces)
      for (auto v : mesh.triangles[f]) local[v] = MeshReport::no_shell;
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

  // Nesting: which closed shells lie inside which (innermost container wins), for every shell.
  if (r.shells.size() > 1) {
    std::vector<double> abs_volume;
    std::vector<bool> shell_closed;
    for (const auto& s : r.shells) {
      abs_volume.push_back(std::abs(s.volume_mm3));
      shell_closed.push_back(s.closed);
    }
    auto nesting = detail::shell_nesting(mesh, shell_faces, abs_volume, shell_closed, progress);
    if (!nesting) return tl::unexpected(nesting.error());
    for (std::size_t i = 0; i < r.shells.size(); ++i) {
      r.shells[i].enclosed_by = nesting->enclosed_by[i];
      r.shells[i].nesting_checked = nesting->checked[i];
      r.nesting_unchecked += !nesting->checked[i];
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
    SubProgress sub(progress, 0.5, 1.0);
    auto si = count_self_intersections(mesh, progress ? &sub : nullptr);
    if (!si) return tl::unexpected(si.error());
    r.self_intersecting_pairs = *si;
  }
  if (progress) progress->update("validating", 1.0);

  // Verdict, most serious problem first.
  const bool flawless = r.closed && r.manifold && r.outward && r.degenerate_repeated == 0 &&
                        r.degenerate_zero_area == 0 && r.duplicate_faces == 0 &&
                        r.self_intersecting_pairs <= 0 && r.internal_voids == 0 && r.nesting_unchecked == 0;
  const std::vector<std::string> problems = detail::problem_list(r);

  if (r.triangles == 0) {
    r.verdict = Verdict::Rejected;
    r.problems = "the mesh has no triangles";
  } else if (flawless) {
    r.verdict = Verdict::Ready;
    r.reason = fmt::format("closed, manifold, outward-facing solid of {} shell{}", r.shells.size(),
                           r.shells.size() == 1 ? "" : "s");
    return r;
  } else if (r.unfillable_holes > 0) {
    r.verdict = Verdict::Rejected;
    r.problems =
        detail::hole_problem(r.holes, r.boundary_loops, params.max_hole_edges, params.max_hole_area_rel);
    r.advice = "close it in a modelling tool";
  } else {
    r.verdict = Verdict::Repairable;
    r.problems = fmt::format("{}", fmt::join(problems, ", "));
    r.advice = "run `moldcell repair` (or --repair)";
  }
  r.reason = r.advice.empty() ? r.problems : r.problems + "; " + r.advice;
  return r;
}

namespace detail {

std::vector<std::string> problem_list(const MeshReport& r) {
  std::vector<std::string> problems;
  // "1 duplicate face", "2 duplicate faces".
  auto count = [](long long n, std::string_view one, std::string_view many) {
    return fmt::format("{} {}", n, n == 1 ? one : many);
  };
  if (r.boundary_edges > 0)
    problems.push_back(fmt::format("{} ({})", count(r.boundary_loops, "hole", "holes"),
                                   count(r.boundary_edges, "boundary edge", "boundary edges")));
  if (r.nonmanifold_edges > 0)
    problems.push_back(count(r.nonmanifold_edges, "non-manifold edge", "non-manifold edges"));
  if (r.nonmanifold_vertices > 0)
    problems.push_back(count(r.nonmanifold_vertices, "non-manifold vertex", "non-manifold vertices"));
  if (r.inconsistent_edges > 0)
    problems.push_back(
        count(r.inconsistent_edges, "inconsistently oriented edge", "inconsistently oriented edges"));
  else if (r.oriented && !r.outward)
    problems.push_back("faces point inward");
  if (r.degenerate_repeated + r.degenerate_zero_area > 0)
    problems.push_back(
        count(r.degenerate_repeated + r.degenerate_zero_area, "degenerate face", "degenerate faces"));
  if (r.duplicate_faces > 0)
    problems.push_back(count(r.duplicate_faces, "duplicate face", "duplicate faces"));
  if (r.self_intersecting_pairs > 0)
    problems.push_back(
        count(r.self_intersecting_pairs, "self-intersecting face pair", "self-intersecting face pairs"));
  if (r.internal_voids > 0)
    problems.push_back(fmt::format("{} sealed internal void{} (cannot be cast)", r.internal_voids,
                                   r.internal_voids == 1 ? "" : "s"));
  if (r.nesting_unchecked > 0)
    problems.push_back(fmt::format("{} shell{} not checked for nesting (every ray grazed an edge)",
                                   r.nesting_unchecked, r.nesting_unchecked == 1 ? "" : "s"));
  return problems;
}

std::string hole_problem(const std::vector<HoleReport>& holes, std::size_t loops, int max_hole_edges,
                         double max_hole_area_rel) {
  const auto unfillable = static_cast<std::size_t>(
      std::count_if(holes.begin(), holes.end(), [](const HoleReport& h) { return !h.fillable; }));
  if (holes.empty() || unfillable == 0) return {};
  // The worst hole is the first (see MeshReport::holes): its numbers, all of one hole.
  const HoleReport& h = holes.front();
  const std::string count = loops == 1
                                ? std::string("1 hole")
                                : fmt::format("{} holes, {} of them too large to fill", loops, unfillable);
  return fmt::format(
      "open surface, not a solid: {}; {} has {} edges (limit {}) and would need a patch "
      "covering {:.1f}% of the surface (limit {:.0f}%)",
      count, loops == 1 ? "it" : "the largest", h.edges, max_hole_edges, 100 * h.patch_area_rel,
      100 * max_hole_area_rel);
}

}  // namespace detail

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
                      {"internal_void", s.internal_void},
                      {"nesting_checked", s.nesting_checked}});
  nlohmann::json holes = nlohmann::json::array();
  for (const auto& h : r.holes)
    holes.push_back({{"edges", h.edges},
                     {"perimeter_mm", h.perimeter_mm},
                     {"patch_area_mm2", h.patch_area_mm2},
                     {"patch_area_rel", h.patch_area_rel},
                     {"fillable", h.fillable}});
  const auto box = [&](const Vec3& v) { return nlohmann::json::array({v.x, v.y, v.z}); };
  return {
      {"triangles", r.triangles},
      {"vertices", r.vertices},
      {"edges", r.edges},
      {"shells", shells},
      {"boundary_edges", r.boundary_edges},
      {"boundary_loops", r.boundary_loops},
      {"largest_hole_edges", r.largest_hole_edges},
      {"largest_hole_perimeter_mm", r.largest_hole_perimeter_mm},
      {"largest_hole_area_mm2", r.largest_hole_area_mm2},
      {"unfillable_holes", r.unfillable_holes},
      {"holes", holes},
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
      {"nesting_unchecked", r.nesting_unchecked},
      {"area_mm2", r.area_mm2},
      {"volume_mm3", r.volume_mm3},
      {"bbox_min", r.bbox.empty() ? nlohmann::json(nullptr) : box(r.bbox.min)},
      {"bbox_max", r.bbox.empty() ? nlohmann::json(nullptr) : box(r.bbox.max)},
      {"verdict", std::string(to_string(r.verdict))},
      {"reason", r.reason},
      {"problems", r.problems},
      {"advice", r.advice}};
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
  out += fmt::format("  boundary edges       {} in {} loop{}\n", r.boundary_edges, r.boundary_loops,
                     r.boundary_loops == 1 ? "" : "s");
  if (!r.holes.empty())
    out += fmt::format(
        "  largest hole         {} edges, {:.1f} mm around, patch {:.1f} mm² ({:.1f}% of the surface){}\n",
        r.largest_hole_edges, r.largest_hole_perimeter_mm, r.largest_hole_area_mm2,
        100 * r.holes.front().patch_area_rel, r.holes.front().fillable ? "" : ", too large to fill");
  out += fmt::format("  non-manifold         {} edges, {} vertices\n", r.nonmanifold_edges,
                     r.nonmanifold_vertices);
  out += fmt::format("  orientation          {}\n",
                     r.oriented ? (r.outward ? "consistent, outward" : "consistent, inward")
                                : fmt::format("inconsistent ({} edges)", r.inconsistent_edges));
  out += fmt::format("  degenerate faces     {} repeated-vertex, {} zero-area\n", r.degenerate_repeated,
                     r.degenerate_zero_area);
  out += fmt::format("  duplicate faces      {}\n", r.duplicate_faces);
  out += fmt::format("  self-intersections   {}\n",
                     r.self_intersecting_pairs < 0 ? std::string("not checked")
                                                   : fmt::format("{} face pairs", r.self_intersecting_pairs));
  out += fmt::format(
      "  internal voids       {}{}\n", r.internal_voids,
      r.nesting_unchecked > 0 ? fmt::format(" ({} shells not checked)", r.nesting_unchecked) : "");
  out += fmt::format("  area                 {:.2f} mm²\n", r.area_mm2);
  out += fmt::format("  volume               {:.2f} mm³\n", r.volume_mm3);
  out += fmt::format("  size                 {:.2f} × {:.2f} × {:.2f} mm\n", size.x, size.y, size.z);
  out += fmt::format("  verdict              {}: {}\n", to_string(r.verdict), r.reason);
  return out;
}

}  // namespace moldcell::core
