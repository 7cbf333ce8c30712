// Voxel remesh through an OpenVDB narrow-band level set: the robust fallback of repair for
// inputs that stay non-manifold or self-intersecting (overlapping shells become their union).

#include <moldcell/core/repair.hpp>

#include <cmath>
#include <mutex>

#include <openvdb/openvdb.h>
#include <openvdb/tools/LevelSetMeasure.h>
#include <openvdb/tools/MeshToVolume.h>
#include <openvdb/tools/VolumeToMesh.h>

namespace moldcell::core {
namespace {

// Adapts core::Progress to OpenVDB's interrupter protocol.
struct Interrupter {
  Progress* progress = nullptr;
  void start(const char* = nullptr) {}
  void end() {}
  bool wasInterrupted(int = -1) { return progress && progress->cancelled(); }
};

}  // namespace

Result<VoxelRemeshResult> voxel_remesh(const Mesh& mesh, double voxel_size_mm, double adaptivity,
                                       Progress* progress) {
  if (!(voxel_size_mm > 0) || !std::isfinite(voxel_size_mm))
    return fail(ErrorCode::InvalidArgument, "voxel size must be a positive number of millimetres");
  if (!(adaptivity >= 0 && adaptivity <= 1))
    return fail(ErrorCode::InvalidArgument, "voxel adaptivity must lie in [0, 1]");
  const BBox box = bounding_box(mesh);
  const double cells = box.diagonal() / voxel_size_mm;
  if (cells > 20000)
    return fail(ErrorCode::InvalidArgument,
                "voxel size " + std::to_string(voxel_size_mm) + " mm is too small for a part this large");
  static std::once_flag init;
  std::call_once(init, [] { openvdb::initialize(); });
  try {
    auto transform = openvdb::math::Transform::createLinearTransform(voxel_size_mm);
    std::vector<openvdb::Vec3s> points;
    points.reserve(mesh.vertices.size());
    for (const auto& v : mesh.vertices) {
      const auto p = transform->worldToIndex(openvdb::Vec3d(v.x, v.y, v.z));
      points.emplace_back(static_cast<float>(p.x()), static_cast<float>(p.y()), static_cast<float>(p.z()));
    }
    std::vector<openvdb::Vec3I> triangles;
    triangles.reserve(mesh.triangles.size());
    for (const auto& t : mesh.triangles) triangles.emplace_back(t[0], t[1], t[2]);
    std::vector<openvdb::Vec4I> no_quads;

    Interrupter interrupter{progress};
    if (progress) progress->update("voxel remesh", 0.1);
    openvdb::tools::QuadAndTriangleDataAdapter<openvdb::Vec3s, openvdb::Vec3I> adapter(points, triangles);
    auto grid =
        openvdb::tools::meshToVolume<openvdb::FloatGrid>(interrupter, adapter, *transform, 3.0f, 3.0f);
    if (progress && progress->cancelled()) return fail(ErrorCode::Cancelled, "voxel remesh cancelled");
    if (!grid || grid->activeVoxelCount() == 0)
      return fail(ErrorCode::Internal, "the voxel level set of the mesh is empty");
    grid->setGridClass(openvdb::GRID_LEVEL_SET);
    if (progress) progress->update("voxel remesh", 0.6);

    std::vector<openvdb::Vec3s> out_points;
    std::vector<openvdb::Vec3I> out_triangles;
    std::vector<openvdb::Vec4I> out_quads;
    openvdb::tools::volumeToMesh(*grid, out_points, out_triangles, out_quads, 0.0, adaptivity, true);

    VoxelRemeshResult r;
    r.voxel_size_mm = voxel_size_mm;
    r.level_set_volume_mm3 = openvdb::tools::levelSetVolume(*grid, true);
    r.mesh.vertices.reserve(out_points.size());
    for (const auto& p : out_points) r.mesh.vertices.push_back({p.x(), p.y(), p.z()});
    r.mesh.triangles.reserve(out_triangles.size() + 2 * out_quads.size());
    // OpenVDB winds its output clockwise seen from outside: reverse to counter-clockwise.
    for (const auto& t : out_triangles) r.mesh.triangles.push_back({t[2], t[1], t[0]});
    for (const auto& q : out_quads) append_clockwise_quad(r.mesh, {q[0], q[1], q[2], q[3]});
    if (signed_volume(r.mesh) < 0)
      for (auto& t : r.mesh.triangles) std::swap(t[1], t[2]);
    if (progress) progress->update("voxel remesh", 1.0);
    return r;
  } catch (const openvdb::Exception& e) {
    return fail(ErrorCode::Internal, std::string("OpenVDB failed: ") + e.what());
  } catch (const std::bad_alloc&) {
    return fail(ErrorCode::Internal, "out of memory in the voxel remesh; use a larger voxel size");
  }
}

}  // namespace moldcell::core
