#pragma once
// Slicing part files into a G-code file: what `moldcell slice` and `moldcell run` share (the
// printer, filament and slice-settings files checked and read, the parts read, sliced and the
// program written atomically).

#include <filesystem>
#include <string>
#include <vector>

#include <moldcell/core/error.hpp>
#include <moldcell/core/profiles.hpp>
#include <moldcell/core/progress.hpp>
#include <moldcell/fabrication/slicer.hpp>

namespace moldcell::app {

/// The printer profile at `path`, or the built-in generic Marlin printer when `path` is empty.
/// Errors: FileNotFound, InvalidArgument (not a regular file), Config.
core::Result<core::PrinterProfile> printer_profile_file(const std::string& path);
/// The filament profile at `path`, or PLA when `path` is empty. Errors: FileNotFound,
/// InvalidArgument, Config (a casting material, not a filament).
core::Result<core::FilamentProfile> filament_profile_file(const std::string& path);
/// The slice settings at `path` (defaults when empty), checked against `printer`; errors name
/// the file. Errors: FileNotFound, InvalidArgument, Config.
core::Result<fabrication::SliceParams> slice_params_file(const std::string& path,
                                                         const core::PrinterProfile& printer);

/// Reads the part files (each named by its file name), slices them onto one bed and writes the
/// program to `output` atomically. Errors: those of read_mesh and slice (a part that fits the bed
/// in no orientation: InvalidArgument with its size and the bed's), Io.
core::Result<fabrication::SliceResult> slice_files(const std::vector<std::string>& parts,
                                                   const core::PrinterProfile& printer,
                                                   const core::FilamentProfile& material,
                                                   const fabrication::SliceParams& params,
                                                   const std::filesystem::path& output,
                                                   core::Progress* progress);

}  // namespace moldcell::app
