#include "volume_seeds.hpp"

#include <algorithm>
#include <array>
#include <bit>
#include <cmath>
#include <cstdint>
#include <optional>
#include <unordered_map>

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <moldcell/core/error.hpp>

#include "surface_index.hpp"

namespace moldcell::planner {
namespace {

using core::Vec3;

constexpr double kSqrt3Half = 0.8660254037844386;
constexpr int kMaxLevel = 30;  // lattice levels: sides up to 2^30 × the finest

double face_mean_edge(const core::Mesh& m, std::uint32_t face) {
  const auto& t = m.triangles[face];
  double sum = 0;
  for (int k = 0; k < 3; ++k) sum += core::norm(m.vertices[t[k]] - m.vertices[t[(k + 1) % 3]]);
  return sum / 3.0;
}

// Signed distance to a closed outward surface from its closest point `c`: positive outside. The
// sign is the closest face's side, exact when the closest point is inside a face and a good guess
// on edges and corners (a wrong guess only drops a point or leaves one inside M, in no tet).
double side_distance(const core::Mesh& m, const Vec3& p, const SurfaceIndex::Closest& c) {
  const double d = core::norm(p - c.point);
  return core::dot(p - c.point, core::triangle_normal(m, m.triangles[c.face])) >= 0 ? d : -d;
}

// Points closer than `radius` to an accepted one are refused (a uniform grid of cell `radius`).
class SpacingFilter {
 public:
  explicit SpacingFilter(double max_radius) : radius_(max_radius) {}
  bool accept(const Vec3& p, double radius) {
    const auto cell = [&](double x) { return static_cast<std::int64_t>(std::floor(x / radius_)); };
    const std::int64_t cx = cell(p.x), cy = cell(p.y), cz = cell(p.z);
    for (std::int64_t dx = -1; dx <= 1; ++dx)
      for (std::int64_t dy = -1; dy <= 1; ++dy)
        for (std::int64_t dz = -1; dz <= 1; ++dz) {
          const auto it = cells_.find(key(cx + dx, cy + dy, cz + dz));
          if (it == cells_.end()) continue;
          for (const auto& q : it->second)
            if (core::norm(q - p) < radius) return false;
        }
    cells_[key(cx, cy, cz)].push_back(p);
    return true;
  }

 private:
  static std::uint64_t key(std::int64_t x, std::int64_t y, std::int64_t z) {
    return (static_cast<std::uint64_t>(x & 0x1FFFFF) << 42) |
           (static_cast<std::uint64_t>(y & 0x1FFFFF) << 21) | static_cast<std::uint64_t>(z & 0x1FFFFF);
  }
  double radius_;
  std::unordered_map<std::uint64_t, std::vector<Vec3>> cells_;
};

// The layers over a face with mean edge `edge`: spacings growing by kGrowth from the edge (at most
// the lattice's) up to the lattice spacing, each layer layer_height_rel × its spacing above the
// one below, so that the tets grade from the surface's size to the lattice's.
constexpr double kGrowth = 1.5;

struct Layer {
  double height, spacing;
};

std::vector<Layer> layer_stack(double edge, double lattice_spacing, double height_rel) {
  std::vector<Layer> stack;
  double spacing = std::min(edge, lattice_spacing);
  double height = height_rel * spacing;
  stack.push_back({height, spacing});
  while (spacing * kGrowth < lattice_spacing) {
    spacing *= kGrowth;
    height += height_rel * spacing;
    stack.push_back({height, spacing});
  }
  return stack;
}

// Distance from M a lattice site keeps, next to a face with mean edge `edge`.
double lattice_clearance(double edge, double lattice_spacing, double height_rel) {
  return layer_stack(edge, lattice_spacing, height_rel).back().height + 0.6 * lattice_spacing;
}

// Apices over the face centroids of `own`, one per layer of the face's stack, along `side` × its
// normal; candidates in parallel, then thinned layer by layer in face order (repeatable) so that
// apices of a layer stay about its spacing apart. A candidate is dropped when either surface lies
// just beyond it (thin gaps, concave corners). `clearance` (the least distance between M and ∂H)
// spares the far query to the other surface wherever it cannot be near.
void layer_points(const core::Mesh& own, const SurfaceIndex& own_index, const core::Mesh& other,
                  const SurfaceIndex& other_index, double side, double clearance, double lattice_spacing,
                  const VolumeSeedParams& params, std::vector<Vec3>& out) {
  const std::size_t n = own.triangles.size();
  struct Apex {
    Vec3 point;
    double spacing = 0;  ///< 0: dropped
  };
  std::vector<std::vector<Apex>> apices(n);
  tbb::parallel_for(
      tbb::blocked_range<std::size_t>(0, n, 256), [&](const tbb::blocked_range<std::size_t>& range) {
        std::optional<SurfaceIndex::Closest>
            near_other;  // the previous answer: faces in a chunk are mostly neighbours
        for (std::size_t f = range.begin(); f != range.end(); ++f) {
          const auto& t = own.triangles[f];
          const Vec3 normal = core::normalized(core::triangle_normal(own, t)) * side;
          if (core::norm(normal) == 0) continue;
          const auto stack = layer_stack(face_mean_edge(own, static_cast<std::uint32_t>(f)), lattice_spacing,
                                         params.layer_height_rel);
          const Vec3 foot = (own.vertices[t[0]] + own.vertices[t[1]] + own.vertices[t[2]]) / 3.0;
          const auto hit = own_index.first_hit(foot + normal * (1e-6 * stack[0].height), normal);
          auto& mine = apices[f];
          mine.resize(stack.size());
          for (std::size_t k = 0; k < stack.size(); ++k) {
            const auto [h, spacing] = stack[k];
            if (hit && *hit < h + 1.2 * spacing) break;  // the surface itself comes back above the face
            const Vec3 q = foot + normal * h;
            // The foot is at distance h: the search starts there.
            const auto near_own = own_index.closest(q, {foot, static_cast<std::uint32_t>(f)});
            if (std::abs(side_distance(own, q, near_own)) < 0.7 * h) break;
            // q is within h of `own`, so at least clearance - h from `other`.
            if (clearance - h < 0.7 * spacing) {
              near_other = near_other ? other_index.closest(q, *near_other) : other_index.closest(q);
              if (std::abs(side_distance(other, q, *near_other)) < 0.7 * spacing) break;
            }
            mine[k] = {q, spacing};
          }
        }
      });
  std::size_t layers = 0;
  double widest = 0;
  for (const auto& mine : apices) {
    layers = std::max(layers, mine.size());
    for (const auto& a : mine) widest = std::max(widest, a.spacing);
  }
  for (std::size_t k = 0; k < layers; ++k) {
    SpacingFilter filter(params.layer_spacing_rel * widest);
    for (const auto& mine : apices)
      if (k < mine.size() && mine[k].spacing > 0 &&
          filter.accept(mine[k].point, params.layer_spacing_rel * mine[k].spacing))
        out.push_back(mine[k].point);
  }
}

// The lattice's levels: `base` up to `start` from the surface, then one more each time the
// distance grows by `cubes` cubes of the level reached.
int graded_level(double start, double base_cube, double cubes, int base, double distance) {
  if (!(distance > start)) return base;
  const double x = 1.0 + (distance - start) / (cubes * base_cube);
  return std::min(kMaxLevel, base + static_cast<int>(std::floor(std::log2(x))));
}

// Sites in doubled coordinates q = 2 × (position − box.min) / cube, all even (corners) or all odd
// (centres). A site is a corner of level m when 2^(m+1) divides every q, a centre when every q is
// an odd multiple of 2^m; its level is the largest such m.
int site_level(const std::array<std::int64_t, 3>& q) {
  auto zeros = [](std::int64_t x) { return x == 0 ? 62 : std::countr_zero(static_cast<std::uint64_t>(x)); };
  const int a = zeros(q[0]), b = zeros(q[1]), c = zeros(q[2]);
  const int level = (a == b && b == c) ? a : std::min({a, b, c}) - 1;
  return std::min(level, kMaxLevel);
}

// The rules and the queries shared by the seeding and the estimate.
class Lattice {
 public:
  Lattice(const core::Mesh& object, const SurfaceIndex& object_index, const core::Mesh& hull,
          const SurfaceIndex& hull_index, const VolumeSeedParams& params)
      : object_(object), object_index_(object_index), hull_(hull), hull_index_(hull_index), params_(params) {
    MOLDCELL_ASSERT(params.lattice_edge_mm > 0 && params.grading_cubes >= 1 && params.hull_level >= 0);
    cube_ = params.lattice_edge_mm;
    spacing_ = cube_ * kSqrt3Half;
    hull_cube_ = std::ldexp(cube_, params.hull_level);
    keep_from_hull_ =
        lattice_clearance(hull_cube_ * kSqrt3Half, hull_cube_ * kSqrt3Half, params.layer_height_rel);
    hull_start_ = keep_from_hull_ + params.grading_cubes * hull_cube_;
    for (std::uint32_t f = 0; f < object.triangles.size(); ++f)
      keep_from_object_max_ = std::max(keep_from_object_max_, face_mean_edge(object, f));
    keep_from_object_max_ = lattice_clearance(keep_from_object_max_, spacing_, params.layer_height_rel);
    box_ = core::bounding_box(hull);
    for (int a = 0; a < 3; ++a) cells_[a] = static_cast<std::int64_t>(std::ceil(box_.size()[a] / cube_)) + 1;
  }

  double cube() const { return cube_; }
  double spacing() const { return spacing_; }
  double hull_spacing() const { return hull_cube_ * kSqrt3Half; }
  double keep_from_object_max() const { return keep_from_object_max_; }
  double keep_from_hull() const { return keep_from_hull_; }
  const core::BBox& box() const { return box_; }
  const std::array<std::int64_t, 3>& cells() const { return cells_; }
  Vec3 position(const std::array<std::int64_t, 3>& q) const {
    return box_.min + Vec3{static_cast<double>(q[0]), static_cast<double>(q[1]), static_cast<double>(q[2])} *
                          (0.5 * cube_);
  }

  int object_level(double distance) const { return lattice_level(params_, distance); }
  int hull_level(double depth) const {
    return graded_level(hull_start_, hull_cube_, params_.grading_cubes, params_.hull_level, depth);
  }
  // Distance from M a site keeps next to the closest face `c`.
  double object_clearance(const SurfaceIndex::Closest& c) const {
    return lattice_clearance(face_mean_edge(object_, c.face), spacing_, params_.layer_height_rel);
  }
  const core::Mesh& object() const { return object_; }
  const SurfaceIndex& object_index() const { return object_index_; }
  const core::Mesh& hull() const { return hull_; }
  const SurfaceIndex& hull_index() const { return hull_index_; }

 private:
  const core::Mesh& object_;
  const SurfaceIndex& object_index_;
  const core::Mesh& hull_;
  const SurfaceIndex& hull_index_;
  const VolumeSeedParams& params_;
  double cube_ = 0, spacing_ = 0, hull_cube_ = 0, keep_from_hull_ = 0, hull_start_ = 0,
         keep_from_object_max_ = 0;
  core::BBox box_;
  std::array<std::int64_t, 3> cells_{};
};

// Levels a surface allows over a block of cubes: every site there must be of level ≥ one in the
// range; a range of one level is decided.
struct Levels {
  int lo = 0, hi = kMaxLevel;
  bool decided() const { return lo == hi; }
  Levels operator&(Levels o) const { return {std::max(lo, o.lo), std::min(hi, o.hi)}; }
};

struct BlockState {
  bool test_object = true, test_hull = true;  ///< a site's clearance from the surface is to be tested
  Levels object, hull;                        ///< required levels from M and from ∂H
  Levels required() const { return {std::min(object.lo, hull.lo), std::min(object.hi, hull.hi)}; }
};

// The sites of level ≥ `level` in cubes [lo, lo + size)³ (clipped to the lattice), in doubled
// coordinates: per axis, the corners of that level (multiples of 2^(level+1)) with each other and
// its centres (odd multiples of 2^level) with each other.
template <class Visit>
void level_sites(const Lattice& lattice, const std::array<std::int64_t, 3>& lo, std::int64_t size, int level,
                 Visit&& visit) {
  const std::int64_t step = std::int64_t{2} << level;
  for (const std::int64_t offset : {std::int64_t{0}, step / 2}) {
    std::array<std::int64_t, 3> first{}, end{};
    for (int a = 0; a < 3; ++a) {
      const std::int64_t from = 2 * lo[a], to = 2 * std::min(lattice.cells()[a], lo[a] + size);
      first[a] = from + (((offset - from) % step) + step) % step;
      end[a] = to;
    }
    std::array<std::int64_t, 3> q{};
    for (q[0] = first[0]; q[0] < end[0]; q[0] += step)
      for (q[1] = first[1]; q[1] < end[1]; q[1] += step)
        for (q[2] = first[2]; q[2] < end[2]; q[2] += step) visit(q);
  }
}

struct Hints {
  std::optional<SurfaceIndex::Closest> object, hull;
};

// One site: kept when it keeps its distance from both surfaces and its level is at least the
// required one there. Queries start from the block's answers.
void test_site(const Lattice& lattice, const std::array<std::int64_t, 3>& q, const BlockState& b,
               const Hints& hint, std::vector<Vec3>& out) {
  const Vec3 p = lattice.position(q);
  const int level = site_level(q);
  const Levels required = b.required();
  if (level < required.lo) return;
  int object_level = b.object.lo;
  if (b.test_object || (!b.object.decided() && level < required.hi)) {
    const auto c =
        hint.object ? lattice.object_index().closest(p, *hint.object) : lattice.object_index().closest(p);
    const double d = side_distance(lattice.object(), p, c);
    if (b.test_object && d < lattice.object_clearance(c)) return;
    object_level = lattice.object_level(d);
  }
  if (level < std::min(object_level, b.hull.lo)) return;
  int hull_level = b.hull.lo;
  if (b.test_hull || (!b.hull.decided() && level < std::min(object_level, b.hull.hi))) {
    const auto c = hint.hull ? lattice.hull_index().closest(p, *hint.hull) : lattice.hull_index().closest(p);
    const double d = side_distance(lattice.hull(), p, c);
    if (b.test_hull && d > -lattice.keep_from_hull()) return;
    hull_level = lattice.hull_level(-d);
  }
  if (level >= std::min(object_level, hull_level)) out.push_back(p);
}

// An octree over the lattice's cubes. One query per surface at a block's centre decides what it
// can for the whole block (inside M, outside ∂H, too close to M, clear of a surface, the levels
// each surface requires); a block whose level and clearances are decided takes the sites of that
// level without a query, and a block no larger than a cube of its finest possible level tests
// its sites of that level one by one.
void visit_block(const Lattice& lattice, const std::array<std::int64_t, 3>& lo, std::int64_t size,
                 BlockState b, std::vector<Vec3>& out) {
  const double cube = lattice.cube();
  const Vec3 centre =
      lattice.box().min + Vec3{lo[0] + 0.5 * size, lo[1] + 0.5 * size, lo[2] + 0.5 * size} * cube;
  const double radius = (size + 1) * cube * kSqrt3Half;
  Hints hint;
  if (b.test_object || (!b.object.decided() && !b.required().decided())) {
    hint.object = lattice.object_index().closest(centre);
    const double d = side_distance(lattice.object(), centre, *hint.object);
    if (d < -radius || std::abs(d) + radius < 0.6 * lattice.spacing()) return;  // inside M or too close
    b.test_object = b.test_object && d <= radius + lattice.keep_from_object_max();
    b.object = b.object & Levels{lattice.object_level(d - radius), lattice.object_level(d + radius)};
  }
  if (b.test_hull || (!b.hull.decided() && !b.required().decided())) {
    hint.hull = lattice.hull_index().closest(centre);
    const double d = side_distance(lattice.hull(), centre, *hint.hull);
    if (d > radius) return;  // outside ∂H
    b.test_hull = b.test_hull && d >= -(radius + lattice.keep_from_hull());
    b.hull = b.hull & Levels{lattice.hull_level(-d - radius), lattice.hull_level(-d + radius)};
  }
  const Levels required = b.required();
  if (!b.test_object && !b.test_hull && required.decided()) {
    level_sites(lattice, lo, size, required.lo,
                [&](const std::array<std::int64_t, 3>& q) { out.push_back(lattice.position(q)); });
    return;
  }
  if (size == 1 || size <= (std::int64_t{1} << required.lo)) {
    level_sites(lattice, lo, size, required.lo,
                [&](const std::array<std::int64_t, 3>& q) { test_site(lattice, q, b, hint, out); });
    return;
  }
  const std::int64_t half = size / 2;
  const auto& cells = lattice.cells();
  for (int octant = 0; octant < 8; ++octant) {
    const std::array<std::int64_t, 3> child{lo[0] + (octant & 1) * half, lo[1] + ((octant >> 1) & 1) * half,
                                            lo[2] + ((octant >> 2) & 1) * half};
    if (child[0] < cells[0] && child[1] < cells[1] && child[2] < cells[2])
      visit_block(lattice, child, half, b, out);
  }
}

}  // namespace

int lattice_level(const VolumeSeedParams& params, double distance_mm) {
  return graded_level(params.fine_band_mm, params.lattice_edge_mm, params.grading_cubes, 0, distance_mm);
}

VolumeSeeds volume_seeds(const core::Mesh& object, const SurfaceIndex& object_index, const core::Mesh& hull,
                         const SurfaceIndex& hull_index, double clearance_mm,
                         const VolumeSeedParams& params) {
  const Lattice lattice(object, object_index, hull, hull_index, params);
  VolumeSeeds seeds;

  // Boundary layers over M (outward, up to the finest lattice) and under ∂H (inward, up to the
  // lattice of the hull's level).
  layer_points(object, object_index, hull, hull_index, 1.0, clearance_mm, lattice.spacing(), params,
               seeds.points);
  seeds.layer = seeds.points.size();
  layer_points(hull, hull_index, object, object_index, -1.0, clearance_mm, lattice.hull_spacing(), params,
               seeds.points);
  seeds.hull_layer = seeds.points.size() - seeds.layer;

  // The lattice over ∂H's box, in top blocks of a power-of-two number of cubes (at most about 32
  // blocks a side), each visited as an octree.
  const auto& cells = lattice.cells();
  const std::int64_t longest = std::max({cells[0], cells[1], cells[2]});
  const std::int64_t block =
      std::max<std::int64_t>(8, std::bit_ceil(static_cast<std::uint64_t>((longest + 31) / 32)));
  std::array<std::int64_t, 3> blocks{};
  for (int a = 0; a < 3; ++a) blocks[a] = (cells[a] + block - 1) / block;
  const std::size_t block_count = static_cast<std::size_t>(blocks[0] * blocks[1] * blocks[2]);
  std::vector<std::vector<Vec3>> kept(block_count);
  BlockState start;
  start.hull.lo = params.hull_level;
  tbb::parallel_for(std::size_t{0}, block_count, [&](std::size_t b) {
    const auto bi = static_cast<std::int64_t>(b) / (blocks[1] * blocks[2]);
    const auto bj = (static_cast<std::int64_t>(b) / blocks[2]) % blocks[1];
    const auto bk = static_cast<std::int64_t>(b) % blocks[2];
    visit_block(lattice, {bi * block, bj * block, bk * block}, block, start, kept[b]);
  });
  for (const auto& points : kept) seeds.points.insert(seeds.points.end(), points.begin(), points.end());
  seeds.lattice = seeds.points.size() - seeds.layer - seeds.hull_layer;
  return seeds;
}

double lattice_point_estimate(const core::Mesh& object, const SurfaceIndex& object_index,
                              const core::Mesh& hull, const SurfaceIndex& hull_index,
                              const VolumeSeedParams& params) {
  const Lattice lattice(object, object_index, hull, hull_index, params);
  // An additive recurrence on the golden ratios of dimension 3 (Roberts' R3 sequence): even
  // coverage of the box for any sample count, the same samples every run.
  constexpr std::size_t kSamples = 8192;
  constexpr double kPhi = 1.2207440846057596;
  constexpr double kAlpha[3] = {1 / kPhi, 1 / (kPhi * kPhi), 1 / (kPhi * kPhi * kPhi)};
  const auto& box = lattice.box();
  std::vector<double> density(kSamples, 0.0);
  tbb::parallel_for(
      tbb::blocked_range<std::size_t>(0, kSamples, 512), [&](const tbb::blocked_range<std::size_t>& r) {
        for (std::size_t i = r.begin(); i != r.end(); ++i) {
          Vec3 p;
          for (int a = 0; a < 3; ++a) {
            const double u = std::fmod(0.5 + kAlpha[a] * static_cast<double>(i + 1), 1.0);
            p[a] = box.min[a] + u * box.size()[a];
          }
          const auto c = object_index.closest(p);
          const double d = side_distance(object, p, c);
          if (d < lattice.object_clearance(c)) continue;
          const double dh = side_distance(hull, p, hull_index.closest(p));
          if (dh > -lattice.keep_from_hull()) continue;
          const int level = std::min(lattice.object_level(d), lattice.hull_level(-dh));
          density[i] = 2.0 / std::pow(std::ldexp(lattice.cube(), level), 3);  // two sites per cube
        }
      });
  double sum = 0;
  for (double x : density) sum += x;
  return sum / kSamples * box.size().x * box.size().y * box.size().z;
}

}  // namespace moldcell::planner
