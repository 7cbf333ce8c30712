#include "level_set.hpp"

#include <algorithm>
#include <cmath>
#include <mutex>
#include <numeric>

#include <openvdb/tools/Interpolation.h>
#include <openvdb/tools/MeshToVolume.h>
#include <openvdb/tools/VolumeToMesh.h>
#include <tbb/parallel_for.h>

#include <moldcell/core/error.hpp>
#include <moldcell/core/validate.hpp>

namespace moldcell::planner::vdb {

void initialize() {
  static std::once_flag once;
  std::call_once(once, [] { openvdb::initialize(); });
}

namespace {

void mesh_arrays(const core::Mesh& mesh, std::vector<openvdb::Vec3s>& points,
                 std::vector<openvdb::Vec3I>& triangles) {
  points.reserve(mesh.vertices.size());
  for (const auto& v : mesh.vertices)
    points.emplace_back(static_cast<float>(v.x), static_cast<float>(v.y), static_cast<float>(v.z));
  triangles.reserve(mesh.triangles.size());
  for (const auto& t : mesh.triangles) triangles.emplace_back(t[0], t[1], t[2]);
}

}  // namespace

Grid::Ptr mesh_level_set(const core::Mesh& mesh, const openvdb::math::Transform::Ptr& xform,
                         float exterior_band) {
  std::vector<openvdb::Vec3s> points;
  std::vector<openvdb::Vec3I> triangles;
  mesh_arrays(mesh, points, triangles);
  std::vector<openvdb::Vec3s> index_points;
  index_points.reserve(points.size());
  for (const auto& p : points) index_points.push_back(xform->worldToIndex(p));
  openvdb::tools::QuadAndTriangleDataAdapter<openvdb::Vec3s, openvdb::Vec3I> adapter(index_points, triangles);
  auto grid = openvdb::tools::meshToVolume<Grid>(adapter, *xform, exterior_band, kHalfBand);

  grid->setGridClass(openvdb::GRID_LEVEL_SET);
  return grid;
}

Grid::Ptr thickened_surface(const std::vector<std::array<core::Vec3, 3>>& triangles, double radius_mm,
                            const openvdb::math::Transform::Ptr& xform) {
  const double h = xform->voxelSize()[0];
  const float background = static_cast<float>(kHalfBand * h);
  if (triangles.empty()) {
    auto empty = Grid::create(background);
    empty->setTransform(xform);
    empty->setGridClass(openvdb::GRID_LEVEL_SET);
    return empty;
  }
  std::vector<openvdb::Vec3s> points;
  std::vector<openvdb::Vec3I> faces;
  points.reserve(3 * triangles.size());
  for (const auto& t : triangles) {
    const auto base = static_cast<openvdb::Index32>(points.size());
    for (const auto& p : t)
      points.emplace_back(static_cast<float>(p.x), static_cast<float>(p.y), static_cast<float>(p.z));
    faces.emplace_back(base, base + 1, base + 2);
  }
  const float band = static_cast<float>(radius_mm / h) + kHalfBand + 1.0f;
  auto grid = openvdb::tools::meshToUnsignedDistanceField<Grid>(*xform, points, faces, {}, band);
  const float r = static_cast<float>(radius_mm);
  for (auto it = grid->beginValueOn(); it; ++it) it.setValue(std::min(*it - r, background));
  grid->tree().root().setBackground(background, true);
  grid->setGridClass(openvdb::GRID_LEVEL_SET);
  return grid;
}

Grid::Ptr sample(const Field& f, const openvdb::CoordBBox& box, const openvdb::math::Transform::Ptr& xform,
                 double lipschitz) {
  return sample(f, box, xform, [lipschitz](const openvdb::Vec3d&) { return lipschitz; });
}

Grid::Ptr sample(const Field& f, const openvdb::CoordBBox& box, const openvdb::math::Transform::Ptr& xform,
                 const LipschitzBound& lipschitz) {
  using Leaf = Grid::TreeType::LeafNodeType;
  const double h = xform->voxelSize()[0];
  const float background = static_cast<float>(kHalfBand * h);
  auto grid = Grid::create(background);
  grid->setTransform(xform);
  grid->setGridClass(openvdb::GRID_LEVEL_SET);
  std::vector<openvdb::Coord> origins;
  const auto lo = box.min() & ~static_cast<openvdb::Int32>(Leaf::DIM - 1);
  for (int x = lo.x(); x <= box.max().x(); x += Leaf::DIM)
    for (int y = lo.y(); y <= box.max().y(); y += Leaf::DIM)
      for (int z = lo.z(); z <= box.max().z(); z += Leaf::DIM) origins.emplace_back(x, y, z);
  // Per block: nullptr and 0 = outside, nullptr and 1 = inside tile, else the leaf.
  std::vector<Leaf*> leaves(origins.size(), nullptr);
  std::vector<std::uint8_t> inside(origins.size(), 0);
  // Octree descent in each block of 8³ (the block itself first): a cube whose centre value is further from
  // zero than the field can change over it (lipschitz × half diagonal + band) is filled without evaluating
  // its voxels.
  struct Walker {
    const Field& f;
    const openvdb::math::Transform& xform;
    const openvdb::CoordBBox& box;
    const LipschitzBound& lipschitz;
    double h;
    float background;
    Leaf* leaf;
    bool any_active = false, any_inside = false, any_outside = false;
    void fill_inside(const openvdb::Coord& o, int size) {
      for (int i = 0; i < size; ++i)
        for (int j = 0; j < size; ++j)
          for (int k = 0; k < size; ++k) {
            const openvdb::Coord ijk = o.offsetBy(i, j, k);
            if (box.isInside(ijk)) {
              leaf->setValueOff(ijk, -background);
              any_inside = true;
            } else {
              any_outside = true;
            }
          }
    }
    void visit(const openvdb::Coord& o, int size) {
      const double half = 0.5 * (size - 1);
      const openvdb::Vec3d centre =
          xform.indexToWorld(openvdb::Vec3d(o.x() + half, o.y() + half, o.z() + half));
      const double bound = size > 1 ? lipschitz(centre) : 0;
      if (bound > 0) {
        const double c = f(centre);
        // One voxel beyond the cube: a voxel next to a skipped one is on the same side of the
        // surface, so every sign change lies between evaluated voxels.
        const double reach = bound * h * (half * std::sqrt(3.0) + 1) + background;
        if (c > reach) {
          any_outside = true;
          return;
        }
        if (c < -reach) {
          fill_inside(o, size);
          return;
        }
      }
      if (size > 1) {
        const int s = size / 2;
        for (int c = 0; c < 8; ++c) visit(o.offsetBy(c & 1 ? s : 0, c & 2 ? s : 0, c & 4 ? s : 0), s);
        return;
      }
      if (!box.isInside(o)) {
        any_outside = true;
        return;
      }
      const float v = f(xform.indexToWorld(o));
      if (std::abs(v) < background) {
        leaf->setValueOn(o, v);
        any_active = true;
      } else if (v < 0) {
        leaf->setValueOff(o, -background);
        any_inside = true;
      } else {
        any_outside = true;
      }
    }
  };
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, origins.size(), 16), [&](const auto& range) {
    for (std::size_t b = range.begin(); b != range.end(); ++b) {
      const auto& o = origins[b];
      auto leaf = std::make_unique<Leaf>(o, background, false);
      Walker w{f, *xform, box, lipschitz, h, background, leaf.get()};
      w.visit(o, Leaf::DIM);
      if (w.any_active || (w.any_inside && w.any_outside))
        leaves[b] = leaf.release();
      else if (w.any_inside)
        inside[b] = 1;
    }
  });
  auto& tree = grid->tree();
  for (std::size_t b = 0; b < origins.size(); ++b) {
    if (leaves[b])
      tree.addLeaf(leaves[b]);
    else if (inside[b])
      tree.addTile(1, origins[b], -background, false);
  }
  return grid;
}

core::Mesh to_mesh(const Grid& grid, double adaptivity, double min_volume_mm3, std::size_t* dropped) {
  std::vector<openvdb::Vec3s> points;
  std::vector<openvdb::Vec3I> triangles;
  std::vector<openvdb::Vec4I> quads;
  // volumeToMesh polygonises the sign changes next to active voxels: an inactive voxel of the
  // other sign next to an active one (a steep field whose narrow band skips a voxel) is made
  // active, or the mesh would have a hole there.
  Grid::Ptr activated;
  {
    std::vector<openvdb::Coord> wake;
    auto acc = grid.getConstAccessor();
    for (auto it = grid.cbeginValueOn(); it; ++it) {
      if (!it.isVoxelValue()) continue;
      const auto c = it.getCoord();
      const bool inside = *it < 0;
      for (int a = 0; a < 3; ++a)
        for (int s = -1; s <= 1; s += 2) {
          openvdb::Coord n = c;
          n[a] += s;
          if (!acc.isValueOn(n) && (acc.getValue(n) < 0) != inside) wake.push_back(n);
        }
    }
    if (!wake.empty()) {
      activated = grid.deepCopy();
      auto w = activated->getAccessor();
      for (const auto& c : wake) w.setValueOn(c, w.getValue(c));
    }
  }
  openvdb::tools::volumeToMesh(activated ? *activated : grid, points, triangles, quads, 0.0, adaptivity,
                               true);
  core::Mesh mesh;
  mesh.vertices.reserve(points.size());
  // Coordinates on a grid of 2⁻¹³ mm, exact in a float32 STL up to 2 m: vertices closer than
  // that merge now (collapsing their needle triangles) instead of when an STL is written.
  auto snap = [](float c) { return std::round(static_cast<double>(c) * 8192.0) / 8192.0; };
  for (const auto& p : points) mesh.vertices.push_back({snap(p.x()), snap(p.y()), snap(p.z())});
  mesh.triangles.reserve(triangles.size() + 2 * quads.size());
  // OpenVDB winds its polygons clockwise seen from outside.
  for (const auto& t : triangles) mesh.triangles.push_back({t[2], t[1], t[0]});
  for (const auto& q : quads) core::append_clockwise_quad(mesh, {q[0], q[1], q[2], q[3]});
  core::weld_exact(mesh);
  std::erase_if(mesh.triangles,
                [](const core::Triangle& t) { return t[0] == t[1] || t[1] == t[2] || t[0] == t[2]; });
  core::compact_vertices(mesh);
  // Connected components over shared vertices; drop closed crumbs.
  const auto nv = mesh.vertices.size();
  std::vector<std::uint32_t> parent(nv);
  std::iota(parent.begin(), parent.end(), 0u);
  auto find = [&](std::uint32_t a) {
    while (parent[a] != a) a = parent[a] = parent[parent[a]];
    return a;
  };
  for (const auto& t : mesh.triangles)
    for (int k = 1; k < 3; ++k) {
      const auto a = find(t[0]), b = find(t[k]);
      if (a != b) parent[std::max(a, b)] = std::min(a, b);
    }
  std::vector<double> volume(nv, 0.0);
  for (const auto& t : mesh.triangles) {
    const auto& a = mesh.vertices[t[0]];
    const auto& b = mesh.vertices[t[1]];
    const auto& c = mesh.vertices[t[2]];
    volume[find(t[0])] += core::dot(a, core::cross(b, c)) / 6.0;
  }
  std::size_t drop = 0;
  std::vector<char> keep_root(nv, 1);
  for (std::uint32_t v = 0; v < nv; ++v)
    if (find(v) == v && std::abs(volume[v]) < min_volume_mm3) {
      keep_root[v] = 0;
      ++drop;
    }
  if (drop > 0) {
    std::erase_if(mesh.triangles, [&](const core::Triangle& t) { return !keep_root[find(t[0])]; });
    core::compact_vertices(mesh);
  }
  if (dropped) *dropped = drop;
  return mesh;
}

core::Result<std::size_t> untangle(core::Mesh& mesh, int rounds) {
  std::vector<std::vector<std::uint32_t>> ring, faces_of;
  // After the first round only the faces round the moved vertices can have changed: their pairs
  // are all there is (every pair found before had a face among them).
  std::vector<std::uint32_t> moved_faces;
  for (int round = 0;; ++round) {
    auto pairs = round == 0 ? core::self_intersecting_pairs(mesh)
                            : core::self_intersecting_pairs_of(mesh, moved_faces);
    if (!pairs) return tl::unexpected(pairs.error());
    if (pairs->empty() || round == rounds) return pairs->size();
    if (ring.empty()) {
      ring.resize(mesh.vertices.size());
      faces_of.resize(mesh.vertices.size());
      for (std::uint32_t f = 0; f < mesh.triangles.size(); ++f) {
        const auto& t = mesh.triangles[f];
        for (int k = 0; k < 3; ++k) {
          ring[t[k]].push_back(t[(k + 1) % 3]);
          ring[t[k]].push_back(t[(k + 2) % 3]);
          faces_of[t[k]].push_back(f);
        }
      }
      for (auto& r : ring) {
        std::sort(r.begin(), r.end());
        r.erase(std::unique(r.begin(), r.end()), r.end());
      }
    }
    // The faces' vertices and, from the second round on, a wider neighbourhood.
    std::vector<char> moving(mesh.vertices.size(), 0);
    for (const auto& [f, g] : *pairs)
      for (auto face : {f, g})
        for (auto v : mesh.triangles[face]) moving[v] = 1;
    for (int grow = 0; grow < std::min(round, 2); ++grow) {
      std::vector<char> next = moving;
      for (std::size_t v = 0; v < moving.size(); ++v)
        if (moving[v])
          for (auto w : ring[v]) next[w] = 1;
      moving.swap(next);
    }
    for (int step = 0; step < 3; ++step) {
      std::vector<core::Vec3> moved = mesh.vertices;
      for (std::size_t v = 0; v < moving.size(); ++v) {
        if (!moving[v] || ring[v].empty()) continue;
        core::Vec3 mean{};
        for (auto w : ring[v]) mean += mesh.vertices[w];
        mean = mean * (1.0 / static_cast<double>(ring[v].size()));
        const core::Vec3 q = mesh.vertices[v] + (mean - mesh.vertices[v]) * 0.5;
        moved[v] = {std::round(q.x * 8192.0) / 8192.0, std::round(q.y * 8192.0) / 8192.0,
                    std::round(q.z * 8192.0) / 8192.0};
      }
      mesh.vertices.swap(moved);
    }
    moved_faces.clear();
    for (std::size_t v = 0; v < moving.size(); ++v)
      if (moving[v]) moved_faces.insert(moved_faces.end(), faces_of[v].begin(), faces_of[v].end());
  }
}

openvdb::CoordBBox index_box(const core::BBox& box, const openvdb::math::Transform& xform, int pad) {
  const auto lo = xform.worldToIndexCellCentered(to_vdb(box.min));
  const auto hi = xform.worldToIndexCellCentered(to_vdb(box.max));
  return {lo - openvdb::Coord(pad), hi + openvdb::Coord(pad)};
}

Probe::Probe(const Grid& grid) : grid_(grid) {}

float Probe::operator()(const openvdb::Vec3d& world) const {
  auto acc = grid_.getConstUnsafeAccessor();
  return openvdb::tools::BoxSampler::sample(acc, grid_.transform().worldToIndex(world));
}

openvdb::Vec3d Probe::normal(const openvdb::Vec3d& world) const {
  const double h = grid_.voxelSize()[0];
  auto acc = grid_.getConstUnsafeAccessor();
  auto at = [&](const openvdb::Vec3d& p) {
    return openvdb::tools::BoxSampler::sample(acc, grid_.transform().worldToIndex(p));
  };
  openvdb::Vec3d g(at(world + openvdb::Vec3d(h, 0, 0)) - at(world - openvdb::Vec3d(h, 0, 0)),
                   at(world + openvdb::Vec3d(0, h, 0)) - at(world - openvdb::Vec3d(0, h, 0)),
                   at(world + openvdb::Vec3d(0, 0, h)) - at(world - openvdb::Vec3d(0, 0, h)));
  const double n = g.length();
  return n > 1e-12 ? g / n : openvdb::Vec3d(0, 0, 0);
}

}  // namespace moldcell::planner::vdb
