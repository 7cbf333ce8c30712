#include "run_slice.hpp"

#include <variant>

#include <moldcell/core/atomic_file.hpp>
#include <moldcell/core/config.hpp>
#include <moldcell/core/mesh_io.hpp>
#include <moldcell/fabrication/slicer.hpp>

namespace moldcell::app {

core::Result<core::PrinterProfile> printer_profile_file(const std::string& path) {
  if (path.empty()) return core::PrinterProfile{};
  if (auto c = core::check_input_file(path); !c) return tl::unexpected(c.error());
  return core::load_printer_profile(path);
}

core::Result<core::FilamentProfile> filament_profile_file(const std::string& path) {
  if (path.empty()) return core::FilamentProfile{};
  if (auto c = core::check_input_file(path); !c) return tl::unexpected(c.error());
  auto m = core::load_material_profile(path);
  if (!m) return tl::unexpected(m.error());
  if (!std::holds_alternative<core::FilamentProfile>(*m))
    return core::fail(core::ErrorCode::Config,
                      path + ": is a casting material, not a filament to print with");
  return std::get<core::FilamentProfile>(*m);
}

core::Result<fabrication::SliceParams> slice_params_file(const std::string& path,
                                                         const core::PrinterProfile& printer) {
  fabrication::SliceParams params;
  if (!path.empty()) {
    if (auto c = core::check_input_file(path); !c) return tl::unexpected(c.error());
    auto p = core::load_config<fabrication::SliceParams>(path);
    if (!p) return tl::unexpected(p.error());
    params = *p;
  }
  if (auto c = fabrication::check_params(params, printer); !c)
    return core::fail(c.error().code,
                      (path.empty() ? std::string("slice settings") : path) + ": " + c.error().message);
  return params;
}

core::Result<fabrication::SliceResult> slice_files(const std::vector<std::string>& parts,
                                                   const core::PrinterProfile& printer,
                                                   const core::FilamentProfile& material,
                                                   const fabrication::SliceParams& params,
                                                   const std::filesystem::path& output,
                                                   core::Progress* progress) {
  std::vector<fabrication::SlicePart> meshes;
  for (const auto& p : parts) {
    auto read = core::read_mesh(p);
    if (!read) return tl::unexpected(read.error());
    meshes.push_back({std::filesystem::path(p).filename().string(), std::move(read->mesh)});
  }
  auto r = fabrication::slice(meshes, printer, material, params, progress);
  if (!r) return tl::unexpected(r.error());
  if (auto w = core::write_file_atomic(output, r->gcode); !w) return tl::unexpected(w.error());
  return r;
}

}  // namespace moldcell::app
