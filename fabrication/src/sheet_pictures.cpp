// The casting sheet's pictures (see sheet_pictures.hpp).

#include "sheet_pictures.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <tuple>
#include <utility>

#include <fmt/format.h>

namespace moldcell::fabrication::sheet {
namespace {

// Part colours of `moldcell render`'s palette: sand shells, blue silicone, red metamolds; the
// cast in the neutral grey-green of a resin.
constexpr core::Rgb kShellColour{238, 214, 140};
constexpr core::Rgb kSiliconeColour{70, 190, 220};
constexpr core::Rgb kMetamoldColour{232, 120, 110};
constexpr core::Rgb kCastColour{140, 200, 120};

double seconds_since(std::chrono::steady_clock::time_point t) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t).count();
}

core::Mesh translated(const core::Mesh& m, const core::Vec3& by) {
  core::Mesh out = m;
  for (auto& v : out.vertices) v += by;
  return out;
}

// The camera looks at the scene along `toward` made perpendicular to `up` (default: from the front
// right, as the renderer's default view) and from above (`down` = tangent of the angle below the
// horizon: 0.6 is the renderer's default, about 31°), with `up` as the image's up.
core::Vec3 view_for(const core::Vec3& up, double down = 0.6, const core::Vec3& toward = {-0.6, 1, 0}) {
  const core::Vec3 u = core::normalized(up);
  core::Vec3 h = toward - u * core::dot(toward, u);
  if (core::norm(h) < 1e-3) h = core::Vec3{1, 0, 0} - u * core::dot(core::Vec3{1, 0, 0}, u);
  return core::normalized(core::normalized(h) * 1.166 - u * (1.166 * down));
}

// An exploded view along `axis` (shown left to right): from the side, turned 35° about `up` so
// the faces that point towards −axis show, and from 24° above.
core::Vec3 exploded_view(const core::Vec3& axis, const core::Vec3& up) {
  const core::Vec3 side = core::normalized(core::cross(axis, up));
  return core::normalized(side * std::cos(35 * M_PI / 180) + axis * std::sin(35 * M_PI / 180) - up * 0.45);
}

// Least and greatest dot(v, d) over the mesh's vertices, mm.
std::pair<double, double> range_along(const core::Mesh& m, const core::Vec3& d) {
  double lo = std::numeric_limits<double>::infinity(), hi = -lo;
  for (const auto& v : m.vertices) {
    const double t = core::dot(v, d);
    lo = std::min(lo, t);
    hi = std::max(hi, t);
  }
  return {lo, hi};
}

// Whether two boxes agree to within `tol` mm at both corners.
bool same_box(const core::BBox& a, const core::BBox& b, double tol) {
  return !a.empty() && !b.empty() && core::norm(a.min - b.min) <= tol && core::norm(a.max - b.max) <= tol;
}

// The unit vector perpendicular to `axis` closest to `prefer` (or to +x when they are parallel).
core::Vec3 perpendicular(const core::Vec3& axis, const core::Vec3& prefer) {
  core::Vec3 p = prefer - axis * core::dot(prefer, axis);
  if (core::norm(p) < 1e-3) p = core::Vec3{1, 0, 0} - axis * core::dot(core::Vec3{1, 0, 0}, axis);
  return core::normalized(p);
}

// Extent of a box along a unit direction, mm.
double extent_along(const core::BBox& b, const core::Vec3& d) {
  const core::Vec3 s = b.size();
  return std::abs(s.x * d.x) + std::abs(s.y * d.y) + std::abs(s.z * d.z);
}

// A pair of arrows under the scene, along +lift and −lift, from `from` to `to` (each times
// `shift`) out of the centre: the halves coming apart (to > from) or closing (to < from).
std::vector<core::Arrow> lift_arrows(const core::BBox& all, const core::Vec3& up, const core::Vec3& lift,
                                     double shift, double from, double to, double width_px) {
  const core::Vec3 c = all.center();
  const core::Vec3 base = c - up * (0.6 * extent_along(all, up));
  std::vector<core::Arrow> arrows;
  for (const double s : {1.0, -1.0})
    arrows.push_back(
        {base + lift * (s * from * shift), base + lift * (s * to * shift), kMoveColour, width_px, 0});
  return arrows;
}

}  // namespace

PictureMaker::PictureMaker(const SheetData& data, int width) : data_(data), width_(width) {}

core::Result<const core::ColouredMesh*> PictureMaker::mesh(const std::filesystem::path& path) {
  const std::string key = path.string();
  if (auto it = cache_.find(key); it != cache_.end()) return &it->second;
  const auto start = std::chrono::steady_clock::now();
  auto m = core::read_coloured_mesh(path);
  read_s_ += seconds_since(start);
  if (!m) return tl::unexpected(m.error());
  return &cache_.emplace(key, std::move(*m)).first->second;
}

core::Result<const core::ColouredMesh*> PictureMaker::part_mesh(const std::string& part_name) {
  if (auto it = model_frame_.find(part_name); it != model_frame_.end()) return &it->second;
  const Part* part = data_.part(part_name);
  std::string file = part ? part->file : part_name + ".stl";
  for (const auto& s : data_.pieces)
    if (part_name == fmt::format("silicone_{}", s.piece)) file = s.file;
  auto m = mesh(data_.plan_dir / file);
  if (!m) return tl::unexpected(m.error());
  core::ColouredMesh placed = **m;
  // `moldcell plan` writes the printed parts as they sit on the bed (print frame, p' = R p + offset)
  // and the cast parts assembled: a part whose box is its print box is turned back, p = Rᵀ(p' − offset).
  if (part && part->printed) {
    const core::BBox box = core::bounding_box(placed.mesh);
    const double tol = 1 + 0.01 * part->bbox_mm.diagonal();
    if (same_box(box, part->print_bbox_mm, tol) && !same_box(box, part->bbox_mm, tol)) {
      const auto& r = part->rotation_rows;
      for (auto& v : placed.mesh.vertices) {
        const core::Vec3 q = v - part->offset_mm;
        v = r[0] * q.x + r[1] * q.y + r[2] * q.z;
      }
    }
  }
  return &model_frame_.emplace(part_name, std::move(placed)).first->second;
}

core::Result<Picture> PictureMaker::finish(std::string file, std::string alt,
                                           std::vector<core::RenderMesh> meshes,
                                           std::vector<core::Arrow> arrows, std::vector<core::Marker> markers,
                                           const core::Vec3& up, const core::Vec3& view) {
  const auto start = std::chrono::steady_clock::now();
  core::RenderParams rp;
  rp.width = width_;
  rp.height = width_ * 3 / 4;
  rp.up = up;
  rp.view_dir = view;
  auto image = core::render(meshes, arrows, markers, rp);
  if (!image) return tl::unexpected(image.error());
  auto png = core::encode_png(*image);
  if (!png) return tl::unexpected(png.error());
  Picture p;
  p.file = std::move(file);
  p.alt = std::move(alt);
  p.png = std::move(*png);
  p.width = image->width;
  p.height = image->height;
  p.render_s = seconds_since(start);
  return p;
}

core::Result<Picture> PictureMaker::print_parts() {
  std::vector<core::RenderMesh> scene;
  double x = 0;
  for (const auto& part : data_.parts) {
    if (!part.printed) continue;
    auto m = part_mesh(part.name);
    if (!m) return tl::unexpected(m.error());
    // Model frame → print frame (on the bed, z up), then side by side along x, a third of the
    // part's depth apart so that the oblique view does not hide one behind the next.
    core::Mesh placed = (*m)->mesh;
    core::BBox box;
    for (auto& v : placed.vertices) {
      const core::Vec3 p{core::dot(part.rotation_rows[0], v), core::dot(part.rotation_rows[1], v),
                         core::dot(part.rotation_rows[2], v)};
      v = p + part.offset_mm;
      box.extend(v);
    }
    const core::Vec3 shift{x - box.min.x, -box.center().y, 0};
    for (auto& v : placed.vertices) v += shift;
    x += box.size().x + 10 + box.size().y / 3;
    const bool shell = part.name.rfind("shell", 0) == 0;
    auto& kept = moved_[fmt::format("print:{}", part.name)] = std::move(placed);
    scene.push_back({&kept, shell ? kShellColour : kMetamoldColour, {}});
  }
  return finish("print_parts.png",
                "The printed parts as they sit on the bed, left to right as in the print list",
                std::move(scene), {}, {}, {0, 0, 1}, view_for({0, 0, 1}));
}

core::Result<Picture> PictureMaker::overview() {
  auto m = mesh(data_.plan_dir / "assembly.ply");
  if (!m) return tl::unexpected(m.error());
  std::vector<core::RenderMesh> scene{{&(*m)->mesh, {200, 200, 205}, (*m)->face_colours}};
  return finish("overview.png", "The mold as planned: shells, silicone pieces and metamolds",
                std::move(scene), {}, {}, {0, 0, 1}, view_for({0, 0, 1}));
}

core::Result<Picture> PictureMaker::stacked(int piece, bool demold) {
  auto shell = part_mesh(fmt::format("shell_{}", piece));
  if (!shell) return tl::unexpected(shell.error());
  auto meta = part_mesh(fmt::format("metamold_{}", piece));
  if (!meta) return tl::unexpected(meta.error());
  const core::ColouredMesh* silicone = nullptr;
  if (demold) {
    auto s = part_mesh(fmt::format("silicone_{}", piece));
    if (!s) return tl::unexpected(s.error());
    silicone = *s;
  }
  // Shell 1 lifts off the composite mold along +lift_axis, so it opens towards −lift_axis; the
  // picture stands the shell on its back with the opening up and the metamold above it.
  const core::Vec3 up = piece == 1 ? -data_.lift_axis : data_.lift_axis;
  const auto [shell_lo, shell_hi] = range_along((*shell)->mesh, up);
  const auto [meta_lo, meta_hi] = range_along((*meta)->mesh, up);
  const core::BBox sb = core::bounding_box((*shell)->mesh);
  const double gap = shell_hi - meta_lo + 0.1 * sb.diagonal();
  auto& lifted = moved_[fmt::format("stacked:{}", piece)] = translated((*meta)->mesh, up * gap);
  std::vector<core::RenderMesh> scene{{&(*shell)->mesh, kShellColour, {}}};
  if (silicone) scene.push_back({&silicone->mesh, kSiliconeColour, {}});
  scene.push_back({&lifted, kMetamoldColour, {}});
  // The arrow runs beside the parts, from above the shell's opening to the metamold's middle.
  const core::Vec3 view = view_for(up);
  const core::Vec3 side = core::normalized(core::cross(view, up)) * (0.45 * sb.diagonal());
  const core::Vec3 c = sb.center() - up * core::dot(sb.center(), up);
  const core::Vec3 low = c + up * (shell_hi + 0.05 * sb.diagonal()) + side;
  const core::Vec3 high = c + up * (gap + 0.5 * (meta_lo + meta_hi)) + side;
  const double arrow_w = 5.0 * width_ / 900;
  std::vector<core::Arrow> arrows{demold ? core::Arrow{low, high, kMoveColour, arrow_w, 0}
                                         : core::Arrow{high, low, kMoveColour, arrow_w, 0}};
  std::vector<core::Marker> markers;
  if (demold)
    for (const auto& s : data_.pieces)
      if (s.piece == piece)
        for (const auto& at : s.slits_mm) markers.push_back({at, kSlitColour, 6.0 * width_ / 900});
  if (demold)
    return finish(
        fmt::format("silicone_demold_{}.png", piece),
        fmt::format("Metamold {0} comes out of silicone piece {0}, which stays in shell {0}", piece),
        std::move(scene), std::move(arrows), std::move(markers), up, view);
  return finish(fmt::format("container_{}.png", piece),
                fmt::format("Metamold {0} goes into shell {0} along the green arrow", piece),
                std::move(scene), std::move(arrows), {}, up, view);
}

core::Result<Picture> PictureMaker::container(int piece) {
  return stacked(piece, false);
}

core::Result<Picture> PictureMaker::silicone_demold(int piece) {
  return stacked(piece, true);
}

void PictureMaker::pour_arrows(const Pour& pour, const core::Vec3& inlet, const core::BBox& scene_box,
                               const core::Vec3& view, std::vector<core::Arrow>& arrows) const {
  const double len = 0.3 * scene_box.diagonal();
  const double arrow_w = 5.0 * width_ / 900;
  arrows.push_back({inlet + pour.direction * len, inlet, kPourColour, arrow_w, 0});
  // Beside the inlet: upright (grey, thin) and leaning by the tilt (orange) from one point.
  const core::Vec3 side = core::normalized(core::cross(view, pour.direction)) * (0.3 * scene_box.diagonal());
  const core::Vec3 foot = inlet + side;
  arrows.push_back({foot, foot + pour.direction * len, kUprightColour, arrow_w * 0.5, 0});
  arrows.push_back({foot, foot + pour.tilted_up() * len, kTiltColour, arrow_w * 0.8, 0});
}

core::Result<Picture> PictureMaker::silicone_pour(int piece) {
  auto shell = part_mesh(fmt::format("shell_{}", piece));
  if (!shell) return tl::unexpected(shell.error());
  auto meta = part_mesh(fmt::format("metamold_{}", piece));
  if (!meta) return tl::unexpected(meta.error());
  const Pour& pour = data_.silicone_pours[static_cast<std::size_t>(piece - 1)];
  // Seen along the tilt axis, the tilt turns the orange arrow in the picture's plane.
  const core::Vec3 view = view_for(pour.direction, 0.8, pour.tilt_axis);
  core::BBox box = core::bounding_box((*shell)->mesh);
  const core::BBox mb = core::bounding_box((*meta)->mesh);
  box.extend(mb.min);
  box.extend(mb.max);
  const double dot_r = 7.0 * width_ / 900;
  std::vector<core::Arrow> arrows;
  std::vector<core::Marker> markers;
  for (const auto& c : data_.channels) {
    if (c.container != piece) continue;
    if (c.kind == "silicone_funnel")
      pour_arrows(pour, c.end_mm, box, view, arrows);
    else if (c.kind == "silicone_vent")
      markers.push_back({c.end_mm, kVentColour, dot_r});
  }
  for (const auto& t : pour.traps)
    if (t.vent < 0) markers.push_back({t.position_mm, kTrapColour, dot_r * 0.8});
  std::vector<core::RenderMesh> scene{{&(*shell)->mesh, kShellColour, {}},
                                      {&(*meta)->mesh, kMetamoldColour, {}}};
  return finish(fmt::format("silicone_pour_{}.png", piece),
                fmt::format("Container {} standing as poured: silicone goes in along the red arrow", piece),
                std::move(scene), std::move(arrows), std::move(markers), pour.direction, view);
}

core::Result<Picture> PictureMaker::composite_assembly() {
  std::vector<const core::ColouredMesh*> m;
  for (const char* name : {"shell_1", "silicone_1", "shell_2", "silicone_2"}) {
    auto r = part_mesh(name);
    if (!r) return tl::unexpected(r.error());
    m.push_back(*r);
  }
  // The lift axis runs across this picture; half 1 (shell 1 and silicone piece 1) is moved along
  // +lift_axis, half 2 along −lift_axis, leaving a gap between them.
  const core::Vec3 lift = data_.lift_axis;
  const core::Vec3 up = perpendicular(lift, data_.resin_pour.direction);
  core::BBox all;
  double lo1 = std::numeric_limits<double>::infinity(), hi2 = -lo1;
  for (std::size_t i = 0; i < m.size(); ++i) {
    const core::BBox b = core::bounding_box(m[i]->mesh);
    all.extend(b.min);
    all.extend(b.max);
    const auto [lo, hi] = range_along(m[i]->mesh, lift);
    if (i < 2) lo1 = std::min(lo1, lo);
    if (i >= 2) hi2 = std::max(hi2, hi);
  }
  const double shift = 0.5 * (hi2 - lo1 + 0.25 * all.diagonal());
  std::vector<core::RenderMesh> scene;
  const std::array<core::Rgb, 4> colours{kShellColour, kSiliconeColour, kShellColour, kSiliconeColour};
  for (std::size_t i = 0; i < m.size(); ++i) {
    auto& kept = moved_[fmt::format("composite:{}", i)] =
        translated(m[i]->mesh, lift * (i < 2 ? shift : -shift));
    scene.push_back({&kept, colours[i], {}});
  }
  auto arrows = lift_arrows(all, up, lift, shift, 1.2, 0.15, 5.0 * width_ / 900);
  return finish("composite_assembly.png",
                "The two halves, each a shell holding its silicone piece, close together", std::move(scene),
                std::move(arrows), {}, up, exploded_view(lift, up));
}

core::Result<Picture> PictureMaker::resin_pour() {
  std::vector<core::RenderMesh> scene;
  const std::array<std::pair<const char*, core::Rgb>, 4> parts{{{"shell_1", kShellColour},
                                                                {"silicone_1", kSiliconeColour},
                                                                {"shell_2", kShellColour},
                                                                {"silicone_2", kSiliconeColour}}};
  core::BBox all;
  for (const auto& [name, colour] : parts) {
    auto r = part_mesh(name);
    if (!r) return tl::unexpected(r.error());
    scene.push_back({&(*r)->mesh, colour, {}});
    const core::BBox b = core::bounding_box((*r)->mesh);
    all.extend(b.min);
    all.extend(b.max);
  }
  const Pour& pour = data_.resin_pour;
  // Seen along the tilt axis, the tilt turns the orange arrow in the picture's plane.
  const core::Vec3 view = view_for(pour.direction, 0.8, pour.tilt_axis);
  const double dot_r = 7.0 * width_ / 900;
  std::vector<core::Arrow> arrows;
  std::vector<core::Marker> markers;
  for (const auto& c : data_.channels) {
    if (c.kind == "resin_sprue")
      pour_arrows(pour, c.end_mm, all, view, arrows);
    else if (c.kind == "resin_vent")
      markers.push_back({c.end_mm, kVentColour, dot_r});
  }
  for (const auto& t : pour.traps)
    if (t.vent < 0) markers.push_back({t.position_mm, kTrapColour, dot_r * 0.8});
  return finish("resin_pour.png", "The closed mold standing as poured: resin goes in along the red arrow",
                std::move(scene), std::move(arrows), std::move(markers), pour.direction, view);
}

core::Result<Picture> PictureMaker::cast_demold() {
  const core::Vec3 lift = data_.lift_axis;
  const core::Vec3 up = perpendicular(lift, data_.resin_pour.direction);
  // From the cast outwards: silicone piece 1 then shell 1 along +lift_axis, piece 2 then shell 2
  // along −lift_axis, each clear of the one inside it.
  struct Item {
    const char* name;
    core::Rgb colour;
    int side;
  };
  const std::array<Item, 4> items{{{"silicone_1", kSiliconeColour, 1},
                                   {"shell_1", kShellColour, 1},
                                   {"silicone_2", kSiliconeColour, -1},
                                   {"shell_2", kShellColour, -1}}};
  const core::ColouredMesh* cast = nullptr;
  if (!data_.model_path.empty()) {
    auto model = mesh(data_.model_path);
    if (!model) return tl::unexpected(model.error());
    cast = *model;
  }
  core::BBox all;
  std::vector<const core::ColouredMesh*> loaded;
  for (const auto& it : items) {
    auto r = part_mesh(it.name);
    if (!r) return tl::unexpected(r.error());
    loaded.push_back(*r);
    const core::BBox b = core::bounding_box((*r)->mesh);
    all.extend(b.min);
    all.extend(b.max);
  }
  const double margin = 0.08 * all.diagonal();
  std::vector<core::RenderMesh> scene;
  if (cast) scene.push_back({&cast->mesh, kCastColour, {}});
  // How far the parts placed so far reach along ±lift_axis (the cast, or where it would be).
  double reach_pos = 0, reach_neg = 0;
  if (cast) {
    std::tie(reach_neg, reach_pos) = range_along(cast->mesh, lift);
  } else {
    reach_pos = reach_neg =
        0.5 * (range_along(loaded[0]->mesh, lift).first + range_along(loaded[2]->mesh, lift).second);
  }
  double outer_shift = 0;
  for (std::size_t i = 0; i < items.size(); ++i) {
    const auto [lo, hi] = range_along(loaded[i]->mesh, lift);
    double shift = 0;
    if (items[i].side > 0) {
      shift = reach_pos + margin - lo;
      reach_pos = hi + shift;
    } else {
      shift = reach_neg - margin - hi;
      reach_neg = lo + shift;
    }
    outer_shift = std::max(outer_shift, std::abs(shift));
    auto& kept = moved_[fmt::format("cast:{}", i)] = translated(loaded[i]->mesh, lift * shift);
    scene.push_back({&kept, items[i].colour, {}});
  }
  auto arrows = lift_arrows(all, up, lift, outer_shift, 0.1, 0.8, 5.0 * width_ / 900);
  return finish("cast_demold.png",
                "Shells off, silicone pieces peeled apart along the parting line, the cast free",
                std::move(scene), std::move(arrows), {}, up, exploded_view(lift, up));
}

}  // namespace moldcell::fabrication::sheet
