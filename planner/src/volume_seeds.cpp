#include "volume_seeds.hpp"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <functional>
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
    return (static_cast<std::uint64_t>(x & 0x1FFFFF) << 42) | (static_cast<std::uint64_t>(y & 0x1FFFFF) << 21) |
           static_cast<std::uint64_t>(z & 0x1FFFFF);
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
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 256), [&](const tbb::blocked_range<std::size_t>& range) {
    std::optional<SurfaceIndex::Closest> near_other;  // the previous answer: faces in a chunk are mostly neighbours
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
      if (k < mine.size() && mine[k].spacing > 0 && filter.accept(mine[k].point, params.layer_spacing_rel * mine[k].spacing))
        out.push_back(mine[k].point);
  }
}

}  // namespace

VolumeSeeds volume_seeds(const core::Mesh& object, const SurfaceIndex& object_index, const core::Mesh& hull,
                         const SurfaceIndex& hull_index, double clearance_mm, const VolumeSeedParams& params) {
  MOLDCELL_ASSERT(params.lattice_edge_mm > 0);
  const double cube = params.lattice_edge_mm;
  const double spacing = cube * kSqrt3Half;  // BCC nearest-neighbour distance
  VolumeSeeds seeds;

  // Boundary layers over M (outward) and under ∂H (inward).
  layer_points(object, object_index, hull, hull_index, 1.0, clearance_mm, spacing, params, seeds.points);
  seeds.layer = seeds.points.size();
  layer_points(hull, hull_index, object, object_index, -1.0, clearance_mm, spacing, params, seeds.points);
  seeds.hull_layer = seeds.points.size() - seeds.layer;

  // Lattice over ∂H's box, in blocks of kBlock³ cubes split in octants down to single cubes. One
  // query per surface at a block's centre decides it wholly where it can (inside M, outside ∂H,
  // too close to M, or clear of a surface); single cubes test their two sites, each query starting
  // from the answer at the centre.
  constexpr std::int64_t kBlock = 8;
  double keep_from_object_max = 0;
  for (std::uint32_t f = 0; f < object.triangles.size(); ++f)
    keep_from_object_max = std::max(keep_from_object_max, face_mean_edge(object, f));
  keep_from_object_max = lattice_clearance(keep_from_object_max, spacing, params.layer_height_rel);
  const double keep_from_hull = lattice_clearance(spacing, spacing, params.layer_height_rel);
  const auto box = core::bounding_box(hull);
  std::array<std::int64_t, 3> cells{}, blocks{};
  for (int a = 0; a < 3; ++a) {
    cells[a] = static_cast<std::int64_t>(std::ceil(box.size()[a] / cube)) + 1;
    blocks[a] = (cells[a] + kBlock - 1) / kBlock;
  }
  struct Hints {
    SurfaceIndex::Closest object, hull;
  };
  // Sites of cubes [lo, lo + size)³: corner sites (s = 0) and centre sites (s = 1).
  auto sites = [&](std::array<std::int64_t, 3> lo, std::int64_t size, bool test_object, bool test_hull,
                   const Hints& hint, std::vector<Vec3>& out) {
    for (std::int64_t i = lo[0]; i < std::min(cells[0], lo[0] + size); ++i)
      for (std::int64_t j = lo[1]; j < std::min(cells[1], lo[1] + size); ++j)
        for (std::int64_t k = lo[2]; k < std::min(cells[2], lo[2] + size); ++k)
          for (int s = 0; s < 2; ++s) {
            const Vec3 p = box.min + Vec3{i + 0.5 * s, j + 0.5 * s, k + 0.5 * s} * cube;
            if (test_object) {
              const auto c = object_index.closest(p, hint.object);
              if (side_distance(object, p, c) <
                  lattice_clearance(face_mean_edge(object, c.face), spacing, params.layer_height_rel))
                continue;
            }
            if (test_hull && side_distance(hull, p, hull_index.closest(p, hint.hull)) > -keep_from_hull) continue;
            out.push_back(p);
          }
  };
  std::function<void(std::array<std::int64_t, 3>, std::int64_t, bool, bool, std::vector<Vec3>&)> visit =
      [&](std::array<std::int64_t, 3> lo, std::int64_t size, bool test_object, bool test_hull,
          std::vector<Vec3>& out) {
        const Vec3 centre = box.min + Vec3{lo[0] + 0.5 * size, lo[1] + 0.5 * size, lo[2] + 0.5 * size} * cube;
        const double radius = (size + 1) * cube * kSqrt3Half;
        Hints hint;
        if (test_object) {
          hint.object = object_index.closest(centre);
          const double d = side_distance(object, centre, hint.object);
          if (d < -radius || std::abs(d) + radius < 0.6 * spacing) return;  // inside M or too close
          test_object = d <= radius + keep_from_object_max;
        }
        if (test_hull) {
          hint.hull = hull_index.closest(centre);
          const double d = side_distance(hull, centre, hint.hull);
          if (d > radius) return;  // outside ∂H
          test_hull = d >= -(radius + keep_from_hull);
        }
        if (size == 1 || (!test_object && !test_hull)) return sites(lo, size, test_object, test_hull, hint, out);
        const std::int64_t half = size / 2;
        for (int octant = 0; octant < 8; ++octant) {
          const std::array<std::int64_t, 3> child{lo[0] + (octant & 1) * half, lo[1] + ((octant >> 1) & 1) * half,
                                                  lo[2] + ((octant >> 2) & 1) * half};
          if (child[0] < cells[0] && child[1] < cells[1] && child[2] < cells[2])
            visit(child, half, test_object, test_hull, out);
        }
      };
  const std::size_t block_count = static_cast<std::size_t>(blocks[0] * blocks[1] * blocks[2]);
  std::vector<std::vector<Vec3>> kept(block_count);
  tbb::parallel_for(std::size_t{0}, block_count, [&](std::size_t b) {
    const auto bi = static_cast<std::int64_t>(b) / (blocks[1] * blocks[2]);
    const auto bj = (static_cast<std::int64_t>(b) / blocks[2]) % blocks[1];
    const auto bk = static_cast<std::int64_t>(b) % blocks[2];
    visit({bi * kBlock, bj * kBlock, bk * kBlock}, kBlock, true, true, kept[b]);
  });
  for (const auto& block : kept) seeds.points.insert(seeds.points.end(), block.begin(), block.end());
  seeds.lattice = seeds.points.size() - seeds.layer - seeds.hull_layer;
  return seeds;
}

}  // namespace moldcell::planner
