// ∂H and the TetGen call (the only TetGen translation unit).
#include <moldcell/planner/mold_volume.hpp>

#include <algorithm>
#include <cmath>
#include <limits>
#include <map>
#include <numbers>

#include <fmt/format.h>
#include <tetgen.h>

#include "surface_index.hpp"
#include "union_find.hpp"
#include "volume_seeds.hpp"

namespace moldcell::planner {

void describe(MoldVolumeParams& p, core::FieldVisitor& v) {
  v.field("mold_margin_mm", p.mold_margin_mm, {.min = 1, .max = 200});
  v.field("hull_edge_factor", p.hull_edge_factor, {.min = 1, .max = 20});
  v.field("lattice_edge_factor", p.lattice_edge_factor, {.min = 1, .max = 20});
  v.field("fine_band_factor", p.fine_band_factor, {.min = 4, .max = 1000});
  v.field("grading_cubes", p.grading_cubes, {.min = 1, .max = 16});
}

namespace {

using core::Vec3;

std::vector<Vec3> fibonacci_sphere(int n) {
  std::vector<Vec3> dirs;
  dirs.reserve(n);
  const double golden = std::numbers::pi * (3.0 - std::sqrt(5.0));
  for (int i = 0; i < n; ++i) {
    const double z = 1.0 - (2.0 * i + 1.0) / n;
    const double r = std::sqrt(std::max(0.0, 1.0 - z * z));
    dirs.push_back({r * std::cos(golden * i), r * std::sin(golden * i), z});
  }
  return dirs;
}

constexpr int kMaxHullGrid = 400;          // quads along a side of the cube-sphere grid
constexpr double kMaxLatticePoints = 3e6;  // about 18 million tets, 14 GB

struct Plane {
  Vec3 n;
  double h;
};

// A cube-sphere grid (tangent-warped for near-uniform spacing) stretched to the hull's box and
// projected radially from the hull centroid onto the hull polytope: a closed, outward oriented,
// near-uniform triangulation whose vertices lie on the hull.
core::Mesh resample_convex(const core::Mesh& hull, double edge_mm) {
  std::vector<Plane> planes;
  planes.reserve(hull.triangles.size());
  Vec3 c{};
  for (const auto& v : hull.vertices) c += v;
  c = c / static_cast<double>(hull.vertices.size());
  for (const auto& t : hull.triangles) {
    const Vec3 n = core::normalized(core::triangle_normal(hull, t));
    if (core::norm(n) == 0) continue;
    planes.push_back({n, core::dot(n, hull.vertices[t[0]])});
  }
  const auto box = core::bounding_box(hull);
  const Vec3 half = box.size() * 0.5;
  const double longest = std::max({box.size().x, box.size().y, box.size().z});
  const int n = std::clamp(static_cast<int>(std::ceil(longest * 1.2 / edge_mm)), 4, kMaxHullGrid);

  core::Mesh out;
  std::map<std::array<int, 3>, std::uint32_t> index;
  auto vertex = [&](std::array<int, 3> g) {
    auto [it, fresh] = index.try_emplace(g, static_cast<std::uint32_t>(out.vertices.size()));
    if (fresh) {
      Vec3 q;
      for (int a = 0; a < 3; ++a) q[a] = std::tan((2.0 * g[a] / n - 1.0) * std::numbers::pi / 4) * half[a];
      const Vec3 u = core::normalized(q);
      double t = std::numeric_limits<double>::infinity();
      for (const auto& p : planes) {
        const double nu = core::dot(p.n, u);
        if (nu > 1e-12) t = std::min(t, (p.h - core::dot(p.n, c)) / nu);
      }
      out.vertices.push_back(c + u * t);
    }
    return it->second;
  };
  for (int axis = 0; axis < 3; ++axis) {
    const int b = (axis + 1) % 3, d = (axis + 2) % 3;  // e_b × e_d = e_axis
    for (int side = 0; side < 2; ++side) {
      for (int i = 0; i < n; ++i)
        for (int j = 0; j < n; ++j) {
          std::array<std::uint32_t, 4> q{};
          const int corner[4][2] = {{i, j}, {i + 1, j}, {i + 1, j + 1}, {i, j + 1}};
          for (int k = 0; k < 4; ++k) {
            std::array<int, 3> g{};
            g[axis] = side ? n : 0;
            g[b] = corner[k][0];
            g[d] = corner[k][1];
            q[k] = vertex(g);
          }
          if (side)
            out.triangles.push_back({q[0], q[1], q[2]}), out.triangles.push_back({q[0], q[2], q[3]});
          else
            out.triangles.push_back({q[0], q[2], q[1]}), out.triangles.push_back({q[0], q[3], q[2]});
        }
    }
  }
  return out;
}

std::string tetgen_failure(int code) {
  switch (code) {
    case 1:
      return "TetGen ran out of memory (try a larger analysis edge length)";
    case 2:
      return "TetGen failed internally";
    case 3:
      return "TetGen found self-intersecting facets in the surface; run with --repair";
    case 4:
      return "TetGen found a feature smaller than its tolerance (very small angles or gaps); run with "
             "--repair";
    case 5:
      return "TetGen found two facets very close to each other (nearly touching shells or walls); run with "
             "--repair";
    case 10:
      return "TetGen rejected the input surface (duplicate or degenerate facets); run with --repair";
    default:
      return fmt::format("TetGen failed with code {}", code);
  }
}

}  // namespace

namespace {

struct OffsetPolytope {
  core::Mesh inner;     ///< conv(M)
  core::Mesh polytope;  ///< outside conv(M) ⊕ ball(margin)
};

OffsetPolytope offset_polytope(const core::Mesh& object, double margin_mm) {
  OffsetPolytope out{convex_hull(object.vertices), {}};
  std::vector<Vec3> points;
  const auto dirs = fibonacci_sphere(96);
  // The directions sample the ball from inside; dividing by the worst-case cosine keeps the
  // resulting polytope outside the true offset.
  const double scale = margin_mm / std::cos(std::numbers::pi * 0.13);
  points.reserve(out.inner.vertices.size() * dirs.size());
  for (const auto& v : out.inner.vertices)
    for (const auto& d : dirs) points.push_back(v + d * scale);
  out.polytope = convex_hull(points);
  return out;
}

// The resampled triangles are chords of the polytope: where they are long against the margin
// they cut into it, down to M itself. The edge is halved until every corner of conv(M) keeps half
// the margin, or the grid is at its finest. The least distance from M to ∂H is that from conv(M),
// taken at one of its corners (the distance to the boundary of a convex body is concave inside it).
OffsetHull resample_hull(const OffsetPolytope& offset, double margin_mm, double edge_mm) {
  const auto box = core::bounding_box(offset.polytope);
  const double longest = std::max({box.size().x, box.size().y, box.size().z});
  for (double edge = edge_mm;; edge *= 0.5) {
    OffsetHull hull{resample_convex(offset.polytope, edge), std::numeric_limits<double>::infinity(), edge};
    const SurfaceIndex index(hull.mesh);
    for (const auto& v : offset.inner.vertices) {
      const auto c = index.closest(v);
      const bool inside =
          core::dot(c.point - v, core::triangle_normal(hull.mesh, hull.mesh.triangles[c.face])) > 0;
      hull.clearance_mm = std::min(hull.clearance_mm, inside ? core::norm(c.point - v) : 0.0);
    }
    if (hull.clearance_mm >= 0.5 * margin_mm || longest * 1.2 / edge >= kMaxHullGrid) return hull;
  }
}

}  // namespace

OffsetHull offset_hull(const core::Mesh& object, double margin_mm, double edge_mm) {
  return resample_hull(offset_polytope(object, margin_mm), margin_mm, edge_mm);
}

core::Result<MoldVolume> build_mold_volume(const core::Mesh& object, double edge_mm,
                                           const MoldVolumeParams& params, core::Progress& progress) {
  MOLDCELL_ASSERT(edge_mm > 0);
  progress.update("tetrahedra", 0.0);
  VolumeSeedParams seed_params;
  seed_params.lattice_edge_mm = edge_mm * params.lattice_edge_factor;
  seed_params.fine_band_mm = edge_mm * params.fine_band_factor;
  seed_params.grading_cubes = params.grading_cubes;
  // ∂H lies about the margin from M: its triangulation and layer are sized for the lattice there.
  seed_params.hull_level = lattice_level(seed_params, params.mold_margin_mm);
  const OffsetPolytope offset = offset_polytope(object, params.mold_margin_mm);
  progress.update("tetrahedra", 0.05);
  const SurfaceIndex index(object);
  {
    // About six tets per lattice point: refuse before the work. The polytope lies just outside ∂H.
    const SurfaceIndex polytope_index(offset.polytope);
    const double lattice_points =
        lattice_point_estimate(object, index, offset.polytope, polytope_index, seed_params);
    if (lattice_points > kMaxLatticePoints)
      return core::fail(
          core::ErrorCode::Unsupported,
          fmt::format("the mold volume would need about {:.0f} million tets (at most {:.0f} million are "
                      "planned, at about 0.8 GB per million): raise volume.lattice_edge_factor or "
                      "analysis.target_edge_rel, lower volume.fine_band_factor ({}) or "
                      "volume.mold_margin_mm ({} mm)",
                      6 * lattice_points / 1e6, 6 * kMaxLatticePoints / 1e6, params.fine_band_factor,
                      params.mold_margin_mm));
  }
  if (progress.cancelled()) return core::fail(core::ErrorCode::Cancelled, "planning cancelled");
  const OffsetHull offset_hull = resample_hull(
      offset, params.mold_margin_mm, std::ldexp(edge_mm * params.hull_edge_factor, seed_params.hull_level));
  const core::Mesh& hull = offset_hull.mesh;
  progress.update("tetrahedra", 0.1);

  // Shells of M and one point inside each (the TetGen holes).
  UnionFind shells_uf(object.vertices.size());
  for (const auto& t : object.triangles) shells_uf.unite(t[0], t[1]), shells_uf.unite(t[0], t[2]);
  std::vector<std::int32_t> vertex_shell;
  const int shell_count = shells_uf.labels(vertex_shell);
  // labels() numbers every vertex set, including unused vertices; renumber the used ones.
  std::vector<std::int32_t> dense(shell_count, -1);
  int shells = 0;
  std::vector<std::int32_t> best_face;
  std::vector<double> best_area;
  for (std::size_t f = 0; f < object.triangles.size(); ++f) {
    auto& s = dense[vertex_shell[object.triangles[f][0]]];
    if (s < 0) {
      s = shells++;
      best_face.push_back(-1);
      best_area.push_back(0);
    }
    const double a = core::norm(core::triangle_normal(object, object.triangles[f]));
    if (a > best_area[s]) best_area[s] = a, best_face[s] = static_cast<std::int32_t>(f);
  }
  std::vector<Vec3> holes;
  {
    const double tiny = 1e-7 * core::bounding_box(object).diagonal();
    for (int s = 0; s < shells; ++s) {
      if (best_face[s] < 0)
        return core::fail(core::ErrorCode::InvalidMesh, "a shell of the surface has no area");
      const auto& t = object.triangles[best_face[s]];
      const Vec3 centre = (object.vertices[t[0]] + object.vertices[t[1]] + object.vertices[t[2]]) / 3.0;
      const Vec3 inward = -core::normalized(core::triangle_normal(object, t));
      const auto hit = index.first_hit(centre + inward * tiny, inward);
      if (!hit)
        return core::fail(
            core::ErrorCode::InvalidMesh,
            "a shell of the surface is open or inside out (no inside found); run with --repair");
      holes.push_back(centre + inward * (tiny + *hit * 0.5));
    }
  }
  if (progress.cancelled()) return core::fail(core::ErrorCode::Cancelled, "planning cancelled");

  const VolumeSeeds seeds =
      volume_seeds(object, index, hull, SurfaceIndex(hull), offset_hull.clearance_mm, seed_params);
  if (progress.cancelled()) return core::fail(core::ErrorCode::Cancelled, "planning cancelled");
  progress.update("tetrahedra", 0.25);

  // Points: M's vertices, then ∂H's, then the seeds (those inside M end up in no tet).
  tetgenio in;
  const auto n_object = static_cast<int>(object.vertices.size());
  const auto n_hull = static_cast<int>(hull.vertices.size());
  in.firstnumber = 0;
  in.numberofpoints = n_object + n_hull + static_cast<int>(seeds.points.size());
  in.pointlist = new REAL[3 * in.numberofpoints];
  for (int i = 0; i < n_object; ++i)
    for (int a = 0; a < 3; ++a) in.pointlist[3 * i + a] = object.vertices[i][a];
  for (int i = 0; i < n_hull; ++i)
    for (int a = 0; a < 3; ++a) in.pointlist[3 * (n_object + i) + a] = hull.vertices[i][a];
  for (std::size_t i = 0; i < seeds.points.size(); ++i)
    for (int a = 0; a < 3; ++a) in.pointlist[3 * (n_object + n_hull + i) + a] = seeds.points[i][a];
  const auto n_faces = object.triangles.size() + hull.triangles.size();
  in.numberoffacets = static_cast<int>(n_faces);
  in.facetlist = new tetgenio::facet[n_faces];
  in.facetmarkerlist = new int[n_faces];
  for (std::size_t f = 0; f < n_faces; ++f) {
    const bool on_object = f < object.triangles.size();
    const auto& t = on_object ? object.triangles[f] : hull.triangles[f - object.triangles.size()];
    auto& facet = in.facetlist[f];
    tetgenio::init(&facet);
    facet.numberofpolygons = 1;
    facet.polygonlist = new tetgenio::polygon[1];
    tetgenio::init(&facet.polygonlist[0]);
    facet.polygonlist[0].numberofvertices = 3;
    facet.polygonlist[0].vertexlist = new int[3];
    for (int k = 0; k < 3; ++k)
      facet.polygonlist[0].vertexlist[k] = static_cast<int>(t[k]) + (on_object ? 0 : n_object);
    in.facetmarkerlist[f] = on_object ? 1 : 2;
  }
  in.numberofholes = static_cast<int>(holes.size());
  in.holelist = new REAL[3 * holes.size()];
  for (std::size_t h = 0; h < holes.size(); ++h)
    for (int a = 0; a < 3; ++a) in.holelist[3 * h + a] = holes[h][a];

  // The constrained Delaunay tetrahedralisation of the seeded PLC: no quality refinement (the seeds
  // do its work), no Steiner points on M or ∂H (-Y), neighbours (-n), zero-based (-z).
  const std::string switches = "pYnzQ";
  tetgenbehavior behaviour;
  std::vector<char> sw(switches.begin(), switches.end());
  sw.push_back('\0');
  if (!behaviour.parse_commandline(sw.data()))
    return core::fail(core::ErrorCode::Internal, "TetGen rejected the switches " + switches);
  tetgenio out;
  try {
    tetrahedralize(&behaviour, &in, &out);
  } catch (int code) {
    const auto kind = (code == 1 || code == 2) ? core::ErrorCode::Internal : core::ErrorCode::InvalidMesh;
    return core::fail(kind, tetgen_failure(code));
  } catch (const std::bad_alloc&) {
    return core::fail(core::ErrorCode::Internal, tetgen_failure(1));
  }
  if (progress.cancelled()) return core::fail(core::ErrorCode::Cancelled, "planning cancelled");
  progress.update("tetrahedra", 0.9);
  if (out.numberoftetrahedra == 0 || out.numberofcorners != 4)
    return core::fail(core::ErrorCode::Internal, "TetGen produced no tetrahedra");

  // Seeds that no tet uses (a wrong inside guess put them inside M, which TetGen carved away) are
  // dropped and the points renumbered; M's and ∂H's points keep their indices.
  const auto n_points = static_cast<std::size_t>(out.numberofpoints);
  const auto n_tets = static_cast<std::size_t>(out.numberoftetrahedra);
  std::vector<std::int32_t> renumber(n_points, -1);
  for (std::size_t c = 0; c < 4 * n_tets; ++c) renumber[out.tetrahedronlist[c]] = 0;
  std::size_t used = 0;
  for (std::size_t i = 0; i < n_points; ++i) {
    if (renumber[i] < 0 && i < static_cast<std::size_t>(n_object + n_hull))
      return core::fail(core::ErrorCode::Internal,
                        "TetGen left a vertex of M or of the hull outside every tet");
    if (renumber[i] >= 0) renumber[i] = static_cast<std::int32_t>(used++);
  }
  MoldVolume result;
  auto& vol = result.volume;
  vol.points.resize(used);
  vol.point_kind.assign(used, static_cast<std::uint8_t>(PointKind::Interior));
  for (std::size_t i = 0; i < n_points; ++i) {
    if (renumber[i] < 0) continue;
    const auto j = static_cast<std::size_t>(renumber[i]);
    vol.points[j] = {out.pointlist[3 * i], out.pointlist[3 * i + 1], out.pointlist[3 * i + 2]};
    if (i < static_cast<std::size_t>(n_object))
      vol.point_kind[j] = static_cast<std::uint8_t>(PointKind::Object);
    else if (i < static_cast<std::size_t>(n_object + n_hull))
      vol.point_kind[j] = static_cast<std::uint8_t>(PointKind::Hull);
  }
  vol.tets.resize(n_tets);
  result.tet_neighbors.resize(n_tets);
  for (std::size_t t = 0; t < n_tets; ++t) {
    auto& tet = vol.tets[t];
    auto& nb = result.tet_neighbors[t];
    for (int k = 0; k < 4; ++k) {
      tet[k] = static_cast<std::uint32_t>(renumber[out.tetrahedronlist[4 * t + k]]);
      nb[k] = out.neighborlist[4 * t + k];
    }
    const auto& p = vol.points;
    if (core::dot(p[tet[1]] - p[tet[0]], core::cross(p[tet[2]] - p[tet[0]], p[tet[3]] - p[tet[0]])) < 0) {
      std::swap(tet[2], tet[3]);
      std::swap(nb[2], nb[3]);
    }
  }
  // Boundary faces, outward from their tet: opposite corner 0: (1,2,3), 1: (0,3,2), 2: (0,1,3),
  // 3: (0,2,1).
  constexpr int kFace[4][3] = {{1, 2, 3}, {0, 3, 2}, {0, 1, 3}, {0, 2, 1}};
  for (std::size_t t = 0; t < n_tets; ++t)
    for (int k = 0; k < 4; ++k) {
      if (result.tet_neighbors[t][k] >= 0) continue;
      const auto& tet = vol.tets[t];
      const std::array<std::uint32_t, 3> f{tet[kFace[k][0]], tet[kFace[k][1]], tet[kFace[k][2]]};
      const auto kind = vol.point_kind[f[0]];
      if (vol.point_kind[f[1]] != kind || vol.point_kind[f[2]] != kind || kind == 0)
        return core::fail(
            core::ErrorCode::Internal,
            "TetGen split a surface facet (a boundary face joins object, hull or inner points)");
      if (kind == static_cast<std::uint8_t>(PointKind::Object)) {
        vol.object_faces.push_back({f[0], f[2], f[1]});
        result.object_face_shell.push_back(dense[vertex_shell[f[0]]]);
      } else {
        vol.hull_faces.push_back(f);
      }
    }
  if (vol.object_faces.size() != object.triangles.size() || vol.hull_faces.size() != hull.triangles.size())
    return core::fail(
        core::ErrorCode::InvalidMesh,
        fmt::format("the tet mesh boundary has {} object and {} hull faces instead of {} and {}; "
                    "the surface is probably not closed or self-intersects; run with --repair",
                    vol.object_faces.size(), vol.hull_faces.size(), object.triangles.size(),
                    hull.triangles.size()));
  result.object_shells = shells;
  result.layer_seeds = seeds.layer + seeds.hull_layer;
  result.lattice_seeds = seeds.lattice;
  result.hull_diagonal_mm = core::bounding_box(hull).diagonal();
  result.hull_clearance_mm = offset_hull.clearance_mm;
  result.hull_edge_mm = offset_hull.edge_mm;
  result.hull_level = seed_params.hull_level;
  progress.update("tetrahedra", 1.0);
  return result;
}

}  // namespace moldcell::planner
