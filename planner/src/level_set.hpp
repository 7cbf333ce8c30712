#pragma once
// OpenVDB narrow-band level sets for the mold solids (private to the planner: OpenVDB stays in
// the .cpp files that include this header). Signed distances in mm, negative inside; every grid
// of one mold shares one transform (voxel size) and one background (the half band width).

#include <functional>
#include <vector>

#include <openvdb/openvdb.h>

#include <moldcell/core/error.hpp>
#include <moldcell/core/math.hpp>
#include <moldcell/core/mesh.hpp>

namespace moldcell::planner::vdb {

using Grid = openvdb::FloatGrid;
using Field = std::function<float(const openvdb::Vec3d&)>;

/// Half width of every narrow band, voxels.
inline constexpr float kHalfBand = 3.0f;

void initialize();

/// A level set of a closed mesh (world coordinates, mm). A wider exterior band changes the
/// background: such a grid is for probing distances, not for CSG with the others.
Grid::Ptr mesh_level_set(const core::Mesh& mesh, const openvdb::math::Transform::Ptr& xform,
                         float exterior_band = kHalfBand);

/// The solid within `radius_mm` of a set of triangles (an open, possibly non-manifold surface
/// thickened on both sides), as a level set.
Grid::Ptr thickened_surface(const std::vector<std::array<core::Vec3, 3>>& triangles, double radius_mm,
                            const openvdb::math::Transform::Ptr& xform);

/// A bound of |∇f| that holds within 8 voxels of the given world point (one block of voxels and
/// one voxel beyond).
using LipschitzBound = std::function<double(const openvdb::Vec3d&)>;

/// Samples a field into a level set over the index box `box`. `lipschitz` bounds |∇f| near each
/// point: a cube of voxels (a block of 8³ and its octants) whose centre value is further from zero
/// than the field can change over the cube and one voxel beyond is filled without evaluating its
/// voxels, so that every sign change lies between evaluated voxels. A bound ≤ 0 evaluates every
/// voxel.
Grid::Ptr sample(const Field& f, const openvdb::CoordBBox& box, const openvdb::math::Transform::Ptr& xform,
                 const LipschitzBound& lipschitz);
/// The same with one bound everywhere.
Grid::Ptr sample(const Field& f, const openvdb::CoordBBox& box, const openvdb::math::Transform::Ptr& xform,
                 double lipschitz);

/// The triangle surface of the zero level set, counter-clockwise seen from outside, with closed
/// components of less than `min_volume_mm3` dropped (their count in `dropped`).
core::Mesh to_mesh(const Grid& grid, double adaptivity, double min_volume_mm3,
                   std::size_t* dropped = nullptr);

/// Moves the vertices of self-intersecting faces (and their neighbours) towards the mean of their
/// neighbours until no face pair intersects or `rounds` rounds are spent; returns the pairs left.
/// The meshing's folds are a voxel across, so a round or two of this local smoothing undoes them
/// without touching the rest of the surface. Errors: those of core::self_intersecting_pairs.
core::Result<std::size_t> untangle(core::Mesh& mesh, int rounds);

/// Index box of a world box, grown by `pad` voxels.
openvdb::CoordBBox index_box(const core::BBox& box, const openvdb::math::Transform& xform, int pad);

/// Trilinear value of a level set at a world point (±background outside the band).
class Probe {
 public:
  explicit Probe(const Grid& grid);
  float operator()(const openvdb::Vec3d& world) const;
  /// Unit gradient (zero where flat or outside the band).
  openvdb::Vec3d normal(const openvdb::Vec3d& world) const;

 private:
  const Grid& grid_;
};

inline openvdb::Vec3d to_vdb(const core::Vec3& p) {
  return {p.x, p.y, p.z};
}
inline core::Vec3 from_vdb(const openvdb::Vec3d& p) {
  return {p.x(), p.y(), p.z()};
}

}  // namespace moldcell::planner::vdb
