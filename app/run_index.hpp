#pragma once
// The results folder's front page (`DIR/index.html` of `moldcell run`): the casting sheet, the
// mold parts with their pictures, the G-code, the plan report, and the printer records and
// journal, each a link relative to the folder, so the page works when the folder is moved.

#include <filesystem>
#include <string>
#include <vector>

#include <moldcell/core/error.hpp>

namespace moldcell::app {

/// One mold part as the page shows it. Paths are relative to the results folder; empty ones are
/// left out.
struct IndexPart {
  std::string name;
  std::string mesh;     ///< the STL
  std::string picture;  ///< its PNG
  std::string gcode;    ///< its program, for printed parts
  std::string printer;  ///< the printer it is assigned to
  double print_time_s = 0;
  double filament_g = 0;
  double volume_ml = 0;
  std::string state;  ///< its print job's state (done, printing, ...), or empty
};

/// A link with a label.
struct IndexLink {
  std::string label;
  std::string path;
};

/// The content of the page.
struct ResultsIndex {
  std::string model;
  std::string status;  ///< one sentence: what the run reached
  std::string assembly_picture;
  std::vector<IndexLink> sheet;         ///< casting sheet files
  std::vector<IndexPart> parts;         ///< printed parts first, then the silicone pieces
  std::vector<IndexLink> plan;          ///< plan.json, assembly.ply, cut_layout.ply, ...
  std::vector<IndexLink> printing;      ///< workcell file, journal status, print records
  std::vector<std::string> quantities;  ///< "silicone: 123.4 mL ...", one line each
};

/// Writes `dir`/index.html atomically. Errors: Io.
[[nodiscard]] core::Result<void> write_results_index(const std::filesystem::path& dir,
                                                     const ResultsIndex& index);

/// Renders each mesh file of `parts` (paths) to `out_dir/<stem>.png` (width × 3/4 width) and
/// `assembly` (a coloured PLY, when not empty) to `out_dir/assembly.png`. Errors: those of
/// reading the meshes and of render, Io.
[[nodiscard]] core::Result<void> render_pictures(const std::vector<std::filesystem::path>& parts,
                                                 const std::filesystem::path& assembly,
                                                 const std::filesystem::path& out_dir, int width);

}  // namespace moldcell::app
