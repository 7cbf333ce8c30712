// moldcell render MESH... -o OUT.png: a shaded picture of one or more meshes (PLY face colours kept).

#include <charconv>
#include <chrono>
#include <cmath>
#include <iostream>
#include <optional>

#include <fmt/format.h>

#include <moldcell/core/atomic_file.hpp>
#include <moldcell/core/render.hpp>

#include "common.hpp"

namespace moldcell::app {
namespace {

struct RenderOptions {
  std::vector<std::string> meshes;
  std::string output;
  int width = core::RenderParams{}.width;
  int height = core::RenderParams{}.height;
  int supersample = core::RenderParams{}.supersample;
  std::string view;
  std::string up;
  std::string colour;
  bool no_outlines = false;
};

// Colours of meshes whose files carry none, in the order given: neutral grey first, then the
// planner's part colours (sand shells, blue silicone, red metamolds) and two more.
constexpr std::array<core::Rgb, 6> kPalette{
    {{200, 200, 205}, {238, 214, 140}, {70, 190, 220}, {232, 120, 110}, {140, 200, 120}, {190, 150, 220}}};

// "X,Y,Z" into three numbers; `count` values in all.
core::Result<std::vector<double>> parse_numbers(const std::string& option, const std::string& text,
                                                int count) {
  std::vector<double> out;
  std::size_t pos = 0;
  while (pos <= text.size()) {
    const std::size_t comma = std::min(text.find(',', pos), text.size());
    const char* b = text.data() + pos;
    const char* e = text.data() + comma;
    while (b < e && *b == ' ') ++b;
    if (b < e && *b == '+') ++b;
    double v = 0;
    const auto r = std::from_chars(b, e, v);
    if (r.ec != std::errc{} || r.ptr != e || !std::isfinite(v)) {
      out.clear();
      break;
    }
    out.push_back(v);
    pos = comma + 1;
  }
  if (int(out.size()) != count)
    return core::fail(
        core::ErrorCode::InvalidArgument,
        fmt::format("{}: expected {} comma-separated numbers, got \"{}\"", option, count, text));
  return out;
}

int run_render(const RenderOptions& opt) {
  // Everything that can be checked before any work.
  if (auto c = core::check_output_path(opt.output); !c) return report(c.error());
  for (const auto& m : opt.meshes)
    if (auto c = core::check_input_file(m); !c) return report(c.error());
  core::RenderParams params;
  params.width = opt.width;
  params.height = opt.height;
  params.supersample = opt.supersample;
  params.outlines = !opt.no_outlines;
  if (!opt.view.empty()) {
    auto v = parse_numbers("--view", opt.view, 3);
    if (!v) return report(v.error());
    params.view_dir = {(*v)[0], (*v)[1], (*v)[2]};
  }
  if (!opt.up.empty()) {
    auto v = parse_numbers("--up", opt.up, 3);
    if (!v) return report(v.error());
    params.up = {(*v)[0], (*v)[1], (*v)[2]};
  }
  std::optional<core::Rgb> colour;
  if (!opt.colour.empty()) {
    auto v = parse_numbers("--colour", opt.colour, 3);
    if (!v) return report(v.error());
    core::Rgb c{};
    for (int k = 0; k < 3; ++k) {
      if ((*v)[k] < 0 || (*v)[k] > 255 || (*v)[k] != std::floor((*v)[k]))
        return report(
            {core::ErrorCode::InvalidArgument,
             fmt::format("--colour: each of R,G,B must be a whole number 0-255, got \"{}\"", opt.colour)});
      c[k] = static_cast<std::uint8_t>((*v)[k]);
    }
    colour = c;
  }
  if (auto c = core::check_params(params); !c)
    return report({c.error().code, "render: " + c.error().message});

  const auto start = std::chrono::steady_clock::now();
  std::vector<core::ColouredMesh> loaded;
  loaded.reserve(opt.meshes.size());
  std::size_t triangles = 0;
  for (const auto& path : opt.meshes) {
    auto m = core::read_coloured_mesh(path);
    if (!m) return report(m.error());
    for (const auto& w : m->warnings) std::cerr << "moldcell: warning: " << path << ": " << w << '\n';
    triangles += m->mesh.triangles.size();
    loaded.push_back(std::move(*m));
  }
  std::vector<core::RenderMesh> scene;
  std::size_t uncoloured = 0;
  for (const auto& m : loaded) {
    const core::Rgb c = colour ? *colour : kPalette[uncoloured % kPalette.size()];
    if (m.face_colours.empty()) ++uncoloured;
    scene.push_back({&m.mesh, c, m.face_colours});
    if (verbose())
      std::cout << fmt::format("  {}: {} triangles, {}\n", opt.meshes[scene.size() - 1],
                               m.mesh.triangles.size(),
                               m.face_colours.empty() ? fmt::format("colour {},{},{}", c[0], c[1], c[2])
                                                      : std::string("its own face colours"));
  }
  const auto read = std::chrono::steady_clock::now();
  auto image = core::render(scene, {}, {}, params);
  if (!image) return report(image.error());
  const auto drawn = std::chrono::steady_clock::now();
  if (auto w = core::write_png(*image, opt.output); !w) return report(w.error());
  const auto written = std::chrono::steady_clock::now();

  auto s = [](auto a, auto b) { return std::chrono::duration<double>(b - a).count(); };
  std::cout << fmt::format(
      "{}: {} × {} px, {} triangles in {} mesh{} (read {:.2f} s, render {:.2f} s, png {:.2f} s)\n",
      opt.output, image->width, image->height, triangles, scene.size(), scene.size() == 1 ? "" : "es",
      s(start, read), s(read, drawn), s(drawn, written));
  return Ok;
}

void add_render_command(CLI::App& root, Runner& chosen) {
  auto opt = std::make_shared<RenderOptions>();
  auto* cmd = root.add_subcommand("render", "Render meshes to a shaded PNG picture (PLY face colours kept)");
  cmd->add_option("meshes", opt->meshes, "Mesh files (STL, OBJ, OFF, PLY, optionally .gz), drawn together")
      ->required();
  cmd->add_option("-o,--output", opt->output, "PNG file to write")->required();
  cmd->add_option("--width", opt->width, "Image width, pixels (16-16384)")->capture_default_str();
  cmd->add_option("--height", opt->height, "Image height, pixels (16-16384)")->capture_default_str();
  cmd->add_option("--supersample", opt->supersample, "Anti-aliasing samples per pixel along each axis (1-4)")
      ->capture_default_str();
  cmd->add_option("--view", opt->view,
                  "Viewing direction X,Y,Z from the camera towards the scene (default -0.6,1,-0.6: from the "
                  "front right, above); write --view=-1,0,0 when it starts with a minus");
  cmd->add_option("--up", opt->up, "Scene direction X,Y,Z shown pointing up (default 0,0,1)");
  cmd->add_option("--colour", opt->colour,
                  "Colour R,G,B (0-255) of meshes whose files have no face colours (default: a palette)");
  cmd->add_flag("--no-outlines", opt->no_outlines, "Do not darken silhouettes and creases");
  cmd->callback([&chosen, opt] { chosen = [opt] { return run_render(*opt); }; });
}

const CommandRegistration registration{"render", &add_render_command};

}  // namespace
}  // namespace moldcell::app
