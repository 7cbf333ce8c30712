#include "run_index.hpp"

#include <fmt/format.h>

#include <moldcell/core/atomic_file.hpp>
#include <moldcell/core/mesh_io.hpp>
#include <moldcell/core/render.hpp>
#include <moldcell/fabrication/casting_sheet.hpp>

namespace moldcell::app {

using fabrication::html_escape;

namespace {

std::string link(const IndexLink& l) {
  return fmt::format("<a href=\"{}\">{}</a>", html_escape(l.path), html_escape(l.label));
}

std::string link_list(const std::vector<IndexLink>& links) {
  std::string out = "<ul>\n";
  for (const auto& l : links) out += "<li>" + link(l) + "</li>\n";
  return out + "</ul>\n";
}

std::string minutes(double s) {
  const long t = std::lround(s);
  return t >= 3600 ? fmt::format("{} h {:02} min", t / 3600, (t / 60) % 60)
                   : fmt::format("{} min", (t + 30) / 60);
}

}  // namespace

core::Result<void> write_results_index(const std::filesystem::path& dir, const ResultsIndex& index) {
  std::string h = fmt::format(R"(<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>moldcell: {0}</title>
<style>
body {{ font-family: sans-serif; max-width: 60em; margin: 2em auto; padding: 0 1em; color: #222; }}
h1 {{ font-size: 1.6em; }} h2 {{ font-size: 1.2em; margin-top: 2em; border-bottom: 1px solid #ccc; }}
table {{ border-collapse: collapse; width: 100%; }} td, th {{ padding: 0.3em 0.6em; text-align: left;
  border-bottom: 1px solid #eee; vertical-align: middle; }}
img.part {{ width: 160px; height: 120px; object-fit: contain; }} img.assembly {{ max-width: 100%; }}
.status {{ background: #f4f4f4; padding: 0.6em 1em; }}
</style></head><body>
<h1>Mold for {0}</h1>
<p class="status">{1}</p>
)",
                              html_escape(index.model), html_escape(index.status));
  if (!index.sheet.empty()) {
    h += "<h2>Casting sheet</h2>\n<p>The steps from the printed parts to the cast, with quantities: ";
    for (std::size_t i = 0; i < index.sheet.size(); ++i) h += (i ? ", " : "") + link(index.sheet[i]);
    h += ".</p>\n";
  }
  if (!index.assembly_picture.empty())
    h += fmt::format("<p><img class=\"assembly\" src=\"{}\" alt=\"the mold assembled\"></p>\n",
                     html_escape(index.assembly_picture));
  h += "<h2>Parts</h2>\n<table>\n<tr><th></th><th>part</th><th>printer</th><th>print</th><th>files</th></"
       "tr>\n";
  for (const auto& p : index.parts) {
    h += "<tr><td>";
    if (!p.picture.empty())
      h += fmt::format("<img class=\"part\" src=\"{}\" alt=\"{}\">", html_escape(p.picture),
                       html_escape(p.name));
    h += "</td><td>" + html_escape(p.name) + "</td><td>" +
         html_escape(p.printer.empty() ? "cast" : p.printer) + "</td><td>";
    if (!p.gcode.empty())
      h += fmt::format("{}, {:.0f} g{}", minutes(p.print_time_s), p.filament_g,
                       p.state.empty() ? "" : ", " + html_escape(p.state));
    else if (p.volume_ml > 0)
      h += fmt::format("{:.1f} mL of silicone", p.volume_ml);
    h += "</td><td>";
    std::vector<IndexLink> files;
    if (!p.mesh.empty()) files.push_back({"STL", p.mesh});
    if (!p.gcode.empty()) files.push_back({"G-code", p.gcode});
    for (std::size_t i = 0; i < files.size(); ++i) h += (i ? " · " : "") + link(files[i]);
    h += "</td></tr>\n";
  }
  h += "</table>\n";
  if (!index.quantities.empty()) {
    h += "<h2>Casting materials</h2>\n<ul>\n";
    for (const auto& q : index.quantities) h += "<li>" + html_escape(q) + "</li>\n";
    h += "</ul>\n";
  }
  if (!index.plan.empty()) h += "<h2>Plan</h2>\n" + link_list(index.plan);
  if (!index.printing.empty()) h += "<h2>Printing</h2>\n" + link_list(index.printing);
  h += "</body></html>\n";
  return core::write_file_atomic(dir / "index.html", h);
}

core::Result<void> render_pictures(const std::vector<std::filesystem::path>& parts,
                                   const std::filesystem::path& assembly,
                                   const std::filesystem::path& out_dir, int width) {
  core::RenderParams params;
  params.width = width;
  params.height = width * 3 / 4;
  for (const auto& path : parts) {
    auto read = core::read_mesh(path);
    if (!read) return tl::unexpected(read.error());
    const core::RenderMesh mesh{&read->mesh, {200, 200, 205}, {}};
    auto image = core::render({&mesh, 1}, {}, {}, params);
    if (!image) return tl::unexpected(image.error());
    if (auto w = core::write_png(*image, out_dir / (path.stem().string() + ".png")); !w) return w;
  }
  if (!assembly.empty()) {
    auto read = core::read_coloured_mesh(assembly);
    if (!read) return tl::unexpected(read.error());
    const core::RenderMesh mesh{&read->mesh, {200, 200, 205}, read->face_colours};
    auto image = core::render({&mesh, 1}, {}, {}, params);
    if (!image) return tl::unexpected(image.error());
    if (auto w = core::write_png(*image, out_dir / "assembly.png"); !w) return w;
  }
  return {};
}

}  // namespace moldcell::app
