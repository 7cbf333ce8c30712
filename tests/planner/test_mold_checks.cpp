// Mold checks (mold_checks.hpp) on synthetic molds built here with OpenVDB CSG: a sphere M in a
// box H, silicone pieces = the halves of H ∖ M, shells = the halves of an outer box ∖ H, metamolds
// = H ∖ silicone piece, a resin sprue and vent, silicone funnels and a vent, one fin. A correct
// mold passes every gate; each defect fails the check made for it.

#include <algorithm>
#include <array>
#include <cmath>
#include <map>
#include <string>
#include <vector>

#include <catch2/catch.hpp>

#include <openvdb/openvdb.h>
#include <openvdb/tools/Composite.h>
#include <openvdb/tools/MeshToVolume.h>
#include <openvdb/tools/VolumeToMesh.h>

#include <moldcell/core/mesh.hpp>
#include <moldcell/core/progress.hpp>
#include <moldcell/planner/mold_checks.hpp>

namespace {

using moldcell::core::Mesh;
using moldcell::core::Vec3;
using namespace moldcell::planner;
using Grid = openvdb::FloatGrid;

constexpr double kVoxel = 0.5;  // the builder's voxel the checks are given (tolerances)
// The voxel the test molds are built at. Each part is meshed on its own (volumeToMesh), which
// chamfers the silicone pieces' edges along the parting line by about two build voxels: at
// 0.2 mm the cavity stays within 0.41 mm of M, inside the 0.5 mm (one voxel) tolerance.
constexpr double kBuildVoxel = 0.2;

// ---- closed outward meshes of simple solids --------------------------------------------------

Mesh box_mesh(const Vec3& lo, const Vec3& hi) {
  Mesh m;
  for (int i = 0; i < 8; ++i)
    m.vertices.push_back({i & 1 ? hi.x : lo.x, i & 2 ? hi.y : lo.y, i & 4 ? hi.z : lo.z});
  m.triangles = {{0, 2, 1}, {1, 2, 3}, {4, 5, 6}, {5, 7, 6}, {0, 1, 4}, {1, 5, 4},
                 {2, 6, 3}, {3, 6, 7}, {0, 4, 2}, {2, 4, 6}, {1, 3, 5}, {3, 7, 5}};
  REQUIRE(moldcell::core::signed_volume(m) > 0);
  return m;
}

/// Frustum from a (radius r0) to b (radius r1).
Mesh frustum_mesh(const Vec3& a, const Vec3& b, double r0, double r1, int segments = 48) {
  const Vec3 w = moldcell::core::normalized(b - a);
  const Vec3 helper = std::abs(w.x) < 0.9 ? Vec3{1, 0, 0} : Vec3{0, 1, 0};
  const Vec3 u = moldcell::core::normalized(helper - w * moldcell::core::dot(helper, w));
  const Vec3 v = moldcell::core::cross(w, u);
  Mesh m;
  for (int i = 0; i < segments; ++i) {
    const double t = 2 * M_PI * i / segments;
    const Vec3 dir = u * std::cos(t) + v * std::sin(t);
    m.vertices.push_back(a + dir * r0);
    m.vertices.push_back(b + dir * r1);
  }
  const std::uint32_t ca = std::uint32_t(m.vertices.size()), cb = ca + 1;
  m.vertices.push_back(a);
  m.vertices.push_back(b);
  for (int i = 0; i < segments; ++i) {
    const std::uint32_t a0 = 2 * i, b0 = 2 * i + 1, a1 = 2 * ((i + 1) % segments), b1 = a1 + 1;
    m.triangles.push_back({a0, a1, b1});
    m.triangles.push_back({a0, b1, b0});
    m.triangles.push_back({ca, a1, a0});
    m.triangles.push_back({cb, b0, b1});
  }
  REQUIRE(moldcell::core::signed_volume(m) > 0);
  return m;
}

Mesh icosphere(const Vec3& c, double r, int level) {
  const double t = (1 + std::sqrt(5.0)) / 2;
  std::vector<Vec3> v = {{-1, t, 0},  {1, t, 0},  {-1, -t, 0}, {1, -t, 0}, {0, -1, t},  {0, 1, t},
                         {0, -1, -t}, {0, 1, -t}, {t, 0, -1},  {t, 0, 1},  {-t, 0, -1}, {-t, 0, 1}};
  std::vector<std::array<std::uint32_t, 3>> f = {{0, 11, 5}, {0, 5, 1},  {0, 1, 7},   {0, 7, 10}, {0, 10, 11},
                                                 {1, 5, 9},  {5, 11, 4}, {11, 10, 2}, {10, 7, 6}, {7, 1, 8},
                                                 {3, 9, 4},  {3, 4, 2},  {3, 2, 6},   {3, 6, 8},  {3, 8, 9},
                                                 {4, 9, 5},  {2, 4, 11}, {6, 2, 10},  {8, 6, 7},  {9, 8, 1}};
  for (auto& p : v) p = moldcell::core::normalized(p);
  for (int l = 0; l < level; ++l) {
    std::vector<std::array<std::uint32_t, 3>> g;
    std::map<std::pair<std::uint32_t, std::uint32_t>, std::uint32_t> mid;
    auto middle = [&](std::uint32_t a, std::uint32_t b) {
      const auto key = std::minmax(a, b);
      auto it = mid.find(key);
      if (it != mid.end()) return it->second;
      v.push_back(moldcell::core::normalized((v[a] + v[b]) * 0.5));
      return mid[key] = std::uint32_t(v.size() - 1);
    };
    for (const auto& x : f) {
      const auto a = middle(x[0], x[1]), b = middle(x[1], x[2]), d = middle(x[2], x[0]);
      g.push_back({x[0], a, d});
      g.push_back({x[1], b, a});
      g.push_back({x[2], d, b});
      g.push_back({a, b, d});
    }
    f = g;
  }
  Mesh m;
  for (const auto& p : v) m.vertices.push_back(c + p * r);
  for (const auto& x : f) m.triangles.push_back({x[0], x[1], x[2]});
  if (moldcell::core::signed_volume(m) < 0)
    for (auto& x : m.triangles) std::swap(x[1], x[2]);
  return m;
}

// ---- level sets and CSG ----------------------------------------------------------------------

Grid::Ptr level_set(const Mesh& m) {
  static const bool init = [] {
    openvdb::initialize();
    return true;
  }();
  (void)init;
  auto xf = openvdb::math::Transform::createLinearTransform(kBuildVoxel);
  // Off the lattice: faces on voxel centres make volumeToMesh fold triangles over each other.
  xf->postTranslate(openvdb::Vec3d(0.0173, 0.0311, 0.0419));
  std::vector<openvdb::Vec3s> pts;
  for (const auto& p : m.vertices) pts.emplace_back(float(p.x), float(p.y), float(p.z));
  std::vector<openvdb::Vec3I> tris;
  for (const auto& t : m.triangles) tris.emplace_back(t[0], t[1], t[2]);
  return openvdb::tools::meshToLevelSet<Grid>(*xf, pts, tris, 3.0f);
}

Grid::Ptr unite(const Grid::Ptr& a, const Grid::Ptr& b) {
  return openvdb::tools::csgUnionCopy(*a, *b);
}
Grid::Ptr intersect(const Grid::Ptr& a, const Grid::Ptr& b) {
  return openvdb::tools::csgIntersectionCopy(*a, *b);
}
Grid::Ptr subtract(const Grid::Ptr& a, const Grid::Ptr& b) {
  return openvdb::tools::csgDifferenceCopy(*a, *b);
}

Mesh to_mesh(const Grid::Ptr& g) {
  std::vector<openvdb::Vec3s> pts;
  std::vector<openvdb::Vec3I> tris;
  std::vector<openvdb::Vec4I> quads;
  openvdb::tools::volumeToMesh(*g, pts, tris, quads, 0.0, 0.0, true);
  Mesh m;
  for (const auto& p : pts) m.vertices.push_back({p.x(), p.y(), p.z()});
  auto add = [&](std::uint32_t a, std::uint32_t b, std::uint32_t c) {
    if (a != b && b != c && a != c) m.triangles.push_back({a, b, c});
  };
  for (const auto& t : tris) add(t[2], t[1], t[0]);
  for (const auto& q : quads) {
    add(q[2], q[1], q[0]);
    add(q[3], q[2], q[0]);
  }
  REQUIRE(moldcell::core::signed_volume(m) > 0);
  return m;
}

// ---- the synthetic mold ----------------------------------------------------------------------

struct Defects {
  bool shell_hole = false;     ///< an undeclared hole through shell_0's top wall
  bool silicone_hole = false;  ///< a hole from the cavity through silicone_1 under shell_1's funnel
  bool missing_vent = false;   ///< the resin vent is declared but not cut from silicone_1
  bool hook = false;           ///< shell_1 grips under silicone_1
  bool tunnel = false;         ///< an undeclared tunnel through silicone_1
  bool thin_plate = false;     ///< a 0.5 mm plate on shell_0
  bool cavity_offset = false;  ///< the cavity is a sphere 0.8 mm larger than M
};

struct TestMold {
  Mesh model;
  std::array<Mesh, 2> silicone, shell, metamold;
  std::vector<Channel> channels;
  std::vector<std::array<Vec3, 3>> fins;
  Vec3 lift{0, 0, 1};

  MoldCheckInput input() const {
    MoldCheckInput in;
    in.model = &model;
    for (int i = 0; i < 2; ++i) {
      in.silicone[i] = &silicone[i];
      in.shell[i] = &shell[i];
      in.metamold[i] = &metamold[i];
    }
    in.channels = &channels;
    in.lift_axis = lift;
    in.voxel_mm = kVoxel;
    in.fin_mm = 1.2;
    in.fins = &fins;
    return in;
  }
};

Channel channel(ChannelKind kind, int container, Vec3 start, Vec3 end, double d, std::array<int, 2> through,
                double funnel_d = 0, double funnel_len = 0) {
  Channel c;
  c.kind = kind;
  c.container = container;
  c.start = start;
  c.end = end;
  c.diameter_mm = d;
  c.through = through;
  c.funnel_diameter_mm = funnel_d;
  c.funnel_length_mm = funnel_len;
  return c;
}

/// Level sets of the primitives, built once.
struct Primitives {
  Grid::Ptr M, M_big, H, O, U, L, sprue, vent, funnel0, funnel1, svent0, fin, lip0, lip1;
  Grid::Ptr shell_hole, silicone_hole, hook, tunnel, plate;
};

constexpr double kSplit = 0.1;  // the shells and the pieces split at z = kSplit

const Primitives& primitives() {
  static const Primitives p = [] {
    Primitives q;
    const double zs = kSplit;
    q.M = level_set(icosphere({0, 0, 0}, 8, 4));
    q.M_big = level_set(icosphere({0, 0, 0}, 8.8, 4));
    q.H = level_set(box_mesh({-14, -14, -14}, {14, 14, 14}));
    q.O = level_set(box_mesh({-18, -18, -20}, {18, 18, 20}));
    q.U = level_set(box_mesh({-30, -30, zs}, {30, 30, 30}));
    q.L = level_set(box_mesh({-30, -30, -30}, {30, 30, zs}));
    q.sprue = level_set(frustum_mesh({0, 0, 6}, {0, 0, 22}, 1.5, 1.5));
    q.vent = level_set(frustum_mesh({-4.8, 0, 5}, {-4.8, 0, 22}, 1, 1));
    auto funnel = [&](double s) {
      return unite(unite(level_set(frustum_mesh({-4, -4, s * 13.5}, {-4, -4, s * 22}, 1.5, 1.5)),
                         level_set(frustum_mesh({-4, -4, s * 18}, {-4, -4, s * 21}, 1.5, 3))),
                   level_set(frustum_mesh({-4, -4, s * 21}, {-4, -4, s * 22}, 3, 3)));
    };
    q.funnel0 = funnel(1);
    q.funnel1 = funnel(-1);
    q.svent0 = level_set(frustum_mesh({6, 6, 13.5}, {6, 6, 22}, 1, 1));
    q.fin = level_set(box_mesh({3, -0.6, 3}, {7.5, 0.6, 11}));
    // A lip beyond H over the other half, under shell_i's split face: container i is then sealed
    // by a face contact, not only along the line where H meets the split.
    q.lip0 = subtract(level_set(box_mesh({-16.5, -16.5, zs - 2.5}, {16.5, 16.5, zs})), q.H);
    q.lip1 = subtract(level_set(box_mesh({-16.5, -16.5, zs}, {16.5, 16.5, zs + 2.5})), q.H);
    q.shell_hole = level_set(frustum_mesh({8, -8, 13}, {8, -8, 22}, 1, 1));
    q.silicone_hole = level_set(frustum_mesh({-4, -4, 0}, {-4, -4, 15}, 1, 1));
    q.hook = level_set(box_mesh({12, -2, 2}, {15, 2, 4}));
    q.tunnel = level_set(frustum_mesh({-15, 8, 11}, {15, 8, 11}, 1, 1));
    q.plate = level_set(box_mesh({-5, -0.25, 19.5}, {5, 0.25, 24}));
    return q;
  }();
  return p;
}

enum Part { Sil0, Sil1, Shell0, Shell1, Meta0, Meta1 };

/// The six parts' level sets. M: sphere of radius 8 at the origin; H = [−14, 14]³; shells to
/// [−18, 18]² × [−20, 20], split at z = kSplit; shell 0 (upper) lifts along +z.
std::array<Grid::Ptr, 6> solids(bool cavity_offset, bool missing_vent) {
  const Primitives& q = primitives();
  const auto& M = cavity_offset ? q.M_big : q.M;
  const auto resin_all = unite(q.sprue, q.vent);
  const auto resin0 = missing_vent ? q.sprue : resin_all;
  std::array<Grid::Ptr, 6> g;
  g[Sil0] = subtract(subtract(subtract(intersect(q.H, q.U), M), resin0), q.fin);
  g[Sil1] = subtract(subtract(intersect(q.H, q.L), M), resin_all);
  // The resin pins of metamold_0 run on through shell_0's holes (a face contact with the hole's
  // wall; a pin ending at H would meet the hole only along a circle).
  g[Meta0] = unite(unite(intersect(q.H, unite(unite(q.L, M), q.fin)), intersect(resin_all, q.U)), q.lip0);
  g[Meta1] = unite(intersect(q.H, unite(unite(q.U, M), resin_all)), q.lip1);
  g[Meta0] = subtract(subtract(g[Meta0], q.funnel0), q.svent0);
  g[Meta1] = subtract(g[Meta1], q.funnel1);
  const auto wall = subtract(q.O, q.H);
  g[Shell0] = subtract(subtract(subtract(intersect(wall, q.U), resin_all), q.funnel0), q.svent0);
  g[Shell1] = subtract(subtract(intersect(wall, q.L), resin_all), q.funnel1);
  return g;
}

TestMold base_mold() {
  TestMold t;
  t.model = icosphere({0, 0, 0}, 8, 4);
  t.channels = {
      channel(ChannelKind::ResinSprue, -1, {0, 0, 8}, {0, 0, 21}, 3, {1, 0}),
      channel(ChannelKind::ResinVent, -1, {-4.8, 0, 6.4}, {-4.8, 0, 21}, 2, {1, 0}),
      channel(ChannelKind::SiliconeFunnel, 0, {-4, -4, 14}, {-4, -4, 21}, 3, {0, 0}, 6, 3),
      channel(ChannelKind::SiliconeVent, 0, {6, 6, 14}, {6, 6, 21}, 2, {0, 0}),
      channel(ChannelKind::SiliconeFunnel, 1, {-4, -4, -14}, {-4, -4, -21}, 3, {0, 0}, 6, 3),
  };
  // The fin's membrane: the rectangle x ∈ [3, 7.5], z ∈ [3, 11] in the plane y = 0.
  t.fins = {{Vec3{3, 0, 3}, Vec3{7.5, 0, 3}, Vec3{7.5, 0, 11}},
            {Vec3{3, 0, 3}, Vec3{7.5, 0, 11}, Vec3{3, 0, 11}}};
  const auto g = solids(false, false);
  t.silicone = {to_mesh(g[Sil0]), to_mesh(g[Sil1])};
  t.shell = {to_mesh(g[Shell0]), to_mesh(g[Shell1])};
  t.metamold = {to_mesh(g[Meta0]), to_mesh(g[Meta1])};
  return t;
}

/// The mold with the given defects; parts a defect does not touch are the base mold's meshes.
TestMold build_mold(const Defects& d = {}) {
  static const TestMold base = base_mold();
  TestMold t = base;
  const Primitives& q = primitives();
  std::array<Grid::Ptr, 6> g = solids(d.cavity_offset, d.missing_vent);
  std::array<bool, 6> changed{};
  if (d.cavity_offset) changed[Sil0] = changed[Sil1] = changed[Meta0] = changed[Meta1] = true;
  if (d.missing_vent) changed[Sil0] = true;
  if (d.shell_hole) g[Shell0] = subtract(g[Shell0], q.shell_hole), changed[Shell0] = true;
  if (d.silicone_hole) {
    g[Sil0] = subtract(g[Sil0], q.silicone_hole);
    g[Meta0] = unite(g[Meta0], intersect(intersect(q.silicone_hole, q.H), q.U));
    changed[Sil0] = changed[Meta0] = true;
  }
  if (d.hook) {
    g[Shell0] = unite(g[Shell0], q.hook);
    g[Sil0] = subtract(g[Sil0], q.hook);
    changed[Shell0] = changed[Sil0] = true;
  }
  if (d.tunnel) {
    g[Sil0] = subtract(g[Sil0], q.tunnel);
    g[Meta0] = unite(g[Meta0], intersect(q.tunnel, q.H));
    changed[Sil0] = changed[Meta0] = true;
  }
  if (d.thin_plate) g[Shell0] = unite(g[Shell0], q.plate), changed[Shell0] = true;
  std::array<Mesh*, 6> parts{&t.silicone[0], &t.silicone[1], &t.shell[0],
                             &t.shell[1],    &t.metamold[0], &t.metamold[1]};
  for (int p = 0; p < 6; ++p)
    if (changed[std::size_t(p)]) *parts[std::size_t(p)] = to_mesh(g[std::size_t(p)]);
  return t;
}

/// The checks with 0.8 mm nozzles (walls of 1.6 mm resolve at 0.5 mm voxels; 0.4 mm would not,
/// and the 1.2 mm fin is then thinner than two nozzles: its exclusion is exercised).
MoldChecks run(const TestMold& t, bool self_intersections = false) {
  MoldCheckParams p;
  p.nozzle_mm = 0.8;
  p.self_intersections = self_intersections;  // slow; exercised on the correct mold
  moldcell::core::NullProgress progress;
  auto r = check_mold(t.input(), p, progress);
  REQUIRE(r.has_value());
  return *r;
}

std::string failures(const MoldChecks& c) {
  std::string s;
  for (const auto& f : c.failures) s += f + "\n";
  return s;
}

void rotate(TestMold& t, const std::array<Vec3, 3>& rows) {
  auto R = [&](const Vec3& p) {
    return Vec3{moldcell::core::dot(rows[0], p), moldcell::core::dot(rows[1], p),
                moldcell::core::dot(rows[2], p)};
  };
  auto apply = [&](Mesh& m) {
    for (auto& p : m.vertices) p = R(p);
  };
  apply(t.model);
  for (int i = 0; i < 2; ++i) apply(t.silicone[i]), apply(t.shell[i]), apply(t.metamold[i]);
  for (auto& c : t.channels) c.start = R(c.start), c.end = R(c.end);
  for (auto& f : t.fins)
    for (auto& p : f) p = R(p);
  t.lift = R(t.lift);
}

}  // namespace

TEST_CASE("a correct synthetic mold passes every mold check", "[planner][checks][slow]") {
  const TestMold t = build_mold();
  const MoldChecks c = run(t, true);
  INFO(failures(c));
  INFO(to_json(c).dump(2));
  CHECK(c.pass);
  CHECK(c.failures.empty());
  CHECK(c.warnings.empty());
  CHECK(c.grid_voxel_mm == kVoxel);
  REQUIRE(c.parts.size() == 6);
  for (const auto& p : c.parts) {
    CHECK(p.closed);
    CHECK(p.manifold);
    CHECK(p.outward);
    CHECK(p.self_intersections == 0);
    CHECK(p.shells == 1);
    // The rasterised volume agrees with the mesh volume (to ½ voxel × the area of flat faces).
    CHECK(p.grid_volume_mm3 == Approx(p.volume_mm3).epsilon(0.05));
  }
  // silicone_1: sprue and vent make two tunnels; silicone_2 none.
  CHECK(c.parts[0].genus == 2);
  CHECK(c.parts[1].genus == 0);
  // b: within 1 %, and close to the analytic volume of half of H ∖ M minus holes (order 10⁴ mm³).
  for (const auto& k : c.containers) {
    CHECK(k.pass);
    CHECK(k.volume_error_rel < 0.01);
    CHECK(k.cavity_mm3 > 9000);
  }
  const double half = 28.0 * 28 * 14 - 2.0 / 3 * M_PI * 512;
  CHECK(c.containers[1].silicone_mm3 == Approx(half - 28.0 * 28 * kSplit).epsilon(0.02));
  // c
  CHECK(c.leak.leak_voxels == 0);
  REQUIRE(c.leak.channels.size() == 2);
  CHECK(c.leak.channels[0].connected);
  CHECK(c.leak.channels[1].connected);
  // d: within one voxel, both ways, and the fin slit and channel mouths were excluded.
  CHECK(c.cavity.pass);
  CHECK(c.cavity.max_mm <= kVoxel);
  CHECK(c.cavity.rms_mm < 0.25 * kVoxel);
  CHECK(c.cavity.model_samples > 1000);
  CHECK(c.cavity.cavity_samples > 1000);
  CHECK(c.cavity.excluded_samples > 0);
  // e: the 1.2 mm fin is thinner than 2 × 0.8 mm but excluded; the rest is thick.
  REQUIRE(c.walls.size() == 4);
  for (const auto& w : c.walls) CHECK(w.thin_wall_mm3 == 0);
  // f
  for (const auto& l : c.lift) {
    CHECK(l.pass);
    CHECK(l.blocked_voxels == 0);
  }
  // g
  CHECK(c.silicone_topology[0].declared_through == 2);
  CHECK(c.silicone_topology[0].pass);
  CHECK(c.silicone_topology[1].pass);
  // h: silicone between the sphere and the box is 6 mm at its thinnest, except next to channels,
  // the fin slit and the edges where the pieces meet.
  for (const auto& s : c.silicone_thickness) {
    CHECK(s.min_thickness_mm > 0);
    CHECK(s.thin_fraction >= 0);
    CHECK(s.thin_fraction < 0.2);
  }
}

TEST_CASE("a shell with a hole fails the container check only", "[planner][checks][slow]") {
  Defects d;
  d.shell_hole = true;
  const MoldChecks c = run(build_mold(d));
  INFO(failures(c));
  CHECK_FALSE(c.pass);
  CHECK_FALSE(c.containers[0].pass);
  CHECK(c.containers[0].cavity_mm3 < 0.5 * c.containers[0].silicone_mm3);
  // Where the outside gets in: the hole's bottom on silicone_1 (axis x = 8, y = −8, radius 1).
  REQUIRE(c.containers[0].open);
  const auto& p = c.containers[0].open_point;
  CHECK(std::hypot(p.x - 8, p.y + 8) < 2.5);
  CHECK(p.z < 22);
  CHECK(c.containers[1].pass);
  CHECK_FALSE(c.containers[1].open);
  CHECK(c.leak.pass);  // the hole ends on silicone_1 in the assembled mold
  CHECK(c.cavity.pass);
}

TEST_CASE("a silicone hole from the cavity to a shell opening leaks", "[planner][checks][slow]") {
  Defects d;
  d.silicone_hole = true;
  const MoldChecks c = run(build_mold(d));
  INFO(failures(c));
  CHECK_FALSE(c.pass);
  CHECK_FALSE(c.leak.pass);
  CHECK(c.leak.leak_voxels > 0);
  // The leak voxel lies inside M.
  CHECK(moldcell::core::norm(c.leak.leak_point) < 8);
}

TEST_CASE("a declared resin vent missing from the silicone fails the channel check",
          "[planner][checks][slow]") {
  Defects d;
  d.missing_vent = true;
  const MoldChecks c = run(build_mold(d));
  INFO(failures(c));
  CHECK_FALSE(c.pass);
  CHECK(c.leak.leak_voxels == 0);
  REQUIRE(c.leak.channels.size() == 2);
  CHECK(c.leak.channels[0].connected);
  CHECK_FALSE(c.leak.channels[1].connected);
  CHECK_FALSE(c.silicone_topology[0].pass);  // one tunnel fewer than declared
}

TEST_CASE("a hooked shell cannot lift off", "[planner][checks][slow]") {
  Defects d;
  d.hook = true;
  const MoldChecks c = run(build_mold(d));
  INFO(failures(c));
  CHECK_FALSE(c.pass);
  CHECK_FALSE(c.lift[0].pass);
  // The hook is 2 × 4 mm seen along the lift axis, 2 mm of it under silicone.
  CHECK(c.lift[0].blocked_area_mm2 > 2);
  CHECK(c.lift[0].blocked_area_mm2 < 12);
  CHECK(c.lift[1].pass);
}

TEST_CASE("an undeclared silicone tunnel fails the genus check", "[planner][checks][slow]") {
  Defects d;
  d.tunnel = true;
  const MoldChecks c = run(build_mold(d));
  INFO(failures(c));
  CHECK_FALSE(c.pass);
  CHECK(c.parts[0].genus == 3);
  CHECK_FALSE(c.silicone_topology[0].pass);
  CHECK(c.silicone_topology[1].pass);
  CHECK(c.containers[0].pass);
  CHECK(c.leak.pass);
}

TEST_CASE("a printed plate thinner than two nozzle widths fails the wall check", "[planner][checks][slow]") {
  Defects d;
  d.thin_plate = true;
  const MoldChecks c = run(build_mold(d));
  INFO(failures(c));
  CHECK_FALSE(c.pass);
  REQUIRE(c.walls.size() == 4);
  CHECK_FALSE(c.walls[0].pass);
  // Most of the 10 × 4.5 × 0.5 mm plate is thin (its root is near the thick shell).
  CHECK(c.walls[0].thin_wall_mm3 > 5);
  CHECK(c.walls[0].thin_wall_mm3 < 40);
  CHECK(c.walls[1].pass);
  CHECK(c.walls[2].pass);  // metamold_0 holds the fin, which is excluded
}

TEST_CASE("a cavity larger than the model fails the fidelity check", "[planner][checks][slow]") {
  Defects d;
  d.cavity_offset = true;
  const MoldChecks c = run(build_mold(d));
  INFO(failures(c));
  CHECK_FALSE(c.cavity.pass);
  CHECK(c.cavity.max_mm > 0.6);
  CHECK(c.cavity.model_to_cavity_rms_mm > 0.6);
  CHECK(c.leak.pass);
}

TEST_CASE("an open part fails the mesh check", "[planner][checks][slow]") {
  TestMold t = build_mold();
  t.shell[1].triangles.pop_back();
  const MoldChecks c = run(t);
  CHECK_FALSE(c.pass);
  CHECK_FALSE(c.parts[3].closed);
  CHECK_FALSE(c.parts[3].pass);
  CHECK(c.parts[2].pass);
}

TEST_CASE("mold checks do not depend on the frame: a rotated mold with a tilted lift axis",
          "[planner][checks][slow]") {
  const double a = 0.5, b = 0.3;  // rotation about x by a, then about z by b
  const std::array<Vec3, 3> rx{Vec3{1, 0, 0}, Vec3{0, std::cos(a), -std::sin(a)},
                               Vec3{0, std::sin(a), std::cos(a)}};
  const std::array<Vec3, 3> rz{Vec3{std::cos(b), -std::sin(b), 0}, Vec3{std::sin(b), std::cos(b), 0},
                               Vec3{0, 0, 1}};
  auto both = [&](TestMold& t) {
    rotate(t, rx);
    rotate(t, rz);
  };
  TestMold good = build_mold();
  both(good);
  const MoldChecks c = run(good, true);
  INFO(failures(c));
  CHECK(c.pass);
  Defects d;
  d.hook = true;
  TestMold hooked = build_mold(d);
  both(hooked);
  const MoldChecks h = run(hooked);
  CHECK_FALSE(h.lift[0].pass);
  CHECK(h.lift[1].pass);
}

TEST_CASE("mold check parameters describe themselves and reject bad inputs", "[planner][checks]") {
  const auto j = moldcell::core::to_json(MoldCheckParams{});
  CHECK(j.at("volume_tolerance_rel") == 0.01);
  CHECK(j.at("nozzle_mm") == 0);  // the printer's
  CHECK(j.at("thin_silicone_mm") == 3.0);
  CHECK(j.at("max_grid_mvoxels") == 300);
  // Any closed meshes will do for the argument checks and cancellation.
  TestMold t;
  t.model = icosphere({0, 0, 0}, 2, 1);
  for (int i = 0; i < 2; ++i) {
    t.silicone[i] = icosphere({0, 0, 3.0 * (i + 1)}, 1, 1);
    t.shell[i] = icosphere({3, 0, 3.0 * (i + 1)}, 1, 1);
    t.metamold[i] = icosphere({-3, 0, 3.0 * (i + 1)}, 1, 1);
  }
  moldcell::core::NullProgress progress;
  auto ok = check_mold(t.input(), MoldCheckParams{}, progress);
  REQUIRE(ok.has_value());
  CHECK_FALSE(ok->pass);        // nothing encloses anything
  CHECK(ok->nozzle_mm == 0.4);  // the input's, as the parameters name none
  MoldCheckParams wide;
  wide.nozzle_mm = 0.6;
  CHECK(check_mold(t.input(), wide, progress).value().nozzle_mm == 0.6);
  MoldCheckInput in = t.input();
  in.nozzle_mm = 0;
  CHECK_FALSE(check_mold(in, MoldCheckParams{}, progress).has_value());  // no nozzle at all
  in = t.input();
  in.voxel_mm = 0;
  auto r = check_mold(in, MoldCheckParams{}, progress);
  REQUIRE_FALSE(r.has_value());
  CHECK(r.error().code == moldcell::core::ErrorCode::InvalidArgument);
  in = t.input();
  in.shell[1] = nullptr;
  CHECK_FALSE(check_mold(in, MoldCheckParams{}, progress).has_value());
  in = t.input();
  in.lift_axis = {0, 0, 0};
  CHECK_FALSE(check_mold(in, MoldCheckParams{}, progress).has_value());
  moldcell::core::CancelFlag cancel;
  cancel.cancel();
  auto rc = check_mold(t.input(), MoldCheckParams{}, cancel);
  REQUIRE_FALSE(rc.has_value());
  CHECK(rc.error().code == moldcell::core::ErrorCode::Cancelled);
}

TEST_CASE("a mold too large for the grid is checked on a coarser one", "[planner][checks]") {
  TestMold t;
  t.model = icosphere({0, 0, 0}, 20, 2);
  for (int i = 0; i < 2; ++i) {
    t.silicone[i] = icosphere({0, 0, 60.0 * i}, 20, 3);
    t.shell[i] = icosphere({60, 0, 60.0 * i}, 20, 3);
    t.metamold[i] = icosphere({-60, 0, 60.0 * i}, 20, 3);
  }
  MoldCheckParams p;
  p.max_grid_mvoxels = 1;
  p.self_intersections = false;
  moldcell::core::NullProgress progress;
  auto r = check_mold(t.input(), p, progress);
  REQUIRE(r.has_value());
  CHECK(r->grid_voxel_mm > kVoxel);
  CHECK_FALSE(r->warnings.empty());
  CHECK(double(r->grid_size[0]) * r->grid_size[1] * r->grid_size[2] <= 1e6);
  // The spheres' voxel volumes are still close to their mesh volumes.
  for (const auto& part : r->parts) CHECK(part.grid_volume_mm3 == Approx(part.volume_mm3).epsilon(0.03));
}
