#pragma once
// Output files of `moldcell plan` for the cut layout and the labelled volume (issue 3, step 9),
// in formats MeshLab and ParaView open without plug-ins.
//
// cut_layout.ply — the membranes C (PLY 1.0, binary little endian or ASCII):
//   element vertex: double x, y, z (mm); uchar constraint (MembranePoint: 0 interior, 1 on M,
//     2 on ∂H, 3 on a polyline inside the volume)
//   element face: list uchar int vertex_indices; uchar red, green, blue (parting membranes blue
//     0 90 255, additional membranes red 230 40 40); uchar kind (MembraneKind: 0 parting,
//     1 additional); uint patch
// volume.vtu — the tets of O (VTK XML UnstructuredGrid 1.0, cell type 10 = VTK_TETRA, data
//   appended raw or inline ASCII):
//   PointData: point_kind (UInt8: 0 interior, 1 on M, 2 on ∂H), point_side (UInt8) if labelled
//   CellData: side (UInt8, 1 or 2), piece (Int32) if labelled; cut_mask and additional_mask
//     (UInt8, the 6 edge bits in kTetEdges order) if cuts are given
// Both are read back by read_cut_layout_ply / the tests, which check every count and label.
// plan.json's "materials" — the casting materials the mold was planned with, see materials_report.

#include <filesystem>

#include <nlohmann/json.hpp>

#include <moldcell/core/config.hpp>
#include <moldcell/core/error.hpp>
#include <moldcell/core/profiles.hpp>
#include <moldcell/planner/membrane_mesh.hpp>
#include <moldcell/planner/tet_volume.hpp>

namespace moldcell::planner {

struct PlanOutputParams {
  /// Write binary data (little-endian PLY, raw appended VTU arrays). false writes ASCII: about
  /// three times larger and slower, but readable in a text editor. Default true.
  bool binary = true;
};
void describe(PlanOutputParams& p, core::FieldVisitor& v);

/// RGB of a membrane kind in cut_layout.ply.
std::array<std::uint8_t, 3> membrane_colour(MembraneKind kind);

/// Writes cut_layout.ply. Errors: InvalidArgument (arrays not matching the faces/points),
/// Io (cannot create or write the file).
core::Result<void> write_cut_layout_ply(const std::filesystem::path& path, const MembraneSurface& surface,
                                        const PlanOutputParams& params = {});

/// Reads a cut_layout.ply written by write_cut_layout_ply (binary or ASCII) back into a
/// MembraneSurface (face_tet is not stored and comes back empty; patch_count is recomputed as
/// max patch + 1). Errors: FileNotFound, Parse (not such a file, truncated, bad index).
core::Result<MembraneSurface> read_cut_layout_ply(const std::filesystem::path& path);

/// plan.json's "materials": {"silicone": {...}, "resin": {...}}, each the whole profile the mold
/// was planned with under the keys of configs/materials/*.json (core::to_json), so that it reads
/// back with core::read_config<core::CastingMaterialProfile> and a casting sheet or a second plan
/// needs no profile file: pot life, cure time, degassing and exotherm travel with the masses
/// they belong to.
nlohmann::json materials_report(const core::CastingMaterialProfile& silicone,
                                const core::CastingMaterialProfile& resin);

/// Writes volume.vtu. Label arrays that are empty are left out; `cuts` may be null.
/// Errors: InvalidArgument (a label or cut array of the wrong size, an index out of range),
/// Io.
core::Result<void> write_volume_vtu(const std::filesystem::path& path, const TetVolume& volume,
                                    const VolumeLabels& labels, const EdgeCuts* cuts = nullptr,
                                    const PlanOutputParams& params = {});

}  // namespace moldcell::planner
