#include <moldcell/planner/mold_design.hpp>

#include <cstring>

#include <fmt/format.h>

#include <moldcell/core/atomic_file.hpp>
#include <moldcell/core/mesh_io.hpp>

#include "stopwatch.hpp"

namespace moldcell::planner {

CastQuantity cast_quantity(double volume_mm3, const core::CastingMaterialProfile& material) {
  CastQuantity q;
  q.volume_ml = volume_mm3 / 1000.0;
  q.mass_g = q.volume_ml * material.density_g_cm3;
  const double ratio = material.mix_ratio_a_per_b;
  q.part_a_g = q.mass_g * ratio / (ratio + 1);
  q.part_b_g = q.mass_g / (ratio + 1);
  q.mix_g = q.mass_g * (1 + material.waste_percent / 100.0);
  return q;
}

namespace {

// Volume of a channel's cylinder and funnel cone, start to end, mm³.
double channel_volume(const Channel& c) {
  const double len = core::norm(c.end - c.start);
  const double r = 0.5 * c.diameter_mm;
  double v = std::numbers::pi * r * r * len;
  if (c.funnel_length_mm > 0 && c.funnel_diameter_mm > c.diameter_mm) {
    const double R = 0.5 * c.funnel_diameter_mm, L = std::min(c.funnel_length_mm, len);
    v += std::numbers::pi * L / 3 * (R * R + R * r + r * r) - std::numbers::pi * r * r * L;
  }
  return v;
}

}  // namespace

core::Result<MoldDesign> plan_mold(const core::Mesh& model, const CutLayout& layout, const PlanParams& params,
                                   const core::CastingMaterialProfile& silicone,
                                   const core::CastingMaterialProfile& resin,
                                   const core::PrinterProfile& printer, core::Progress& progress) {
  MoldDesign d;
  d.silicone_material = silicone;
  d.resin_material = resin;
  Stopwatch watch(d.times);
  auto solids = build_mold_solids(model, layout, params.solids, params.pour, printer, progress);
  if (!solids) return tl::unexpected(solids.error());
  d.solids = std::move(*solids);
  watch.lap("mold solids");

  d.removability = layout.removability;

  MoldCheckInput in;
  in.model = &model;
  for (int k = 0; k < 2; ++k) {
    in.silicone[k] = &d.solids.silicone[k].mesh;
    in.shell[k] = &d.solids.shell[k].mesh;
    in.metamold[k] = &d.solids.metamold[k].mesh;
  }
  in.channels = &d.solids.channels;
  in.lift_axis = d.solids.lift_axis;
  in.voxel_mm = d.solids.voxel_mm;
  in.fin_mm = params.solids.fin_mm;
  in.nozzle_mm = printer.nozzle_diameter_mm;
  in.fins = &d.solids.fins;
  in.slit_balls = &d.solids.slit_balls;
  MoldCheckParams check_params = params.checks;
  auto checks = check_mold(in, check_params, progress);
  if (!checks) return tl::unexpected(checks.error());
  d.checks = std::move(*checks);
  watch.lap("checks");

  for (int k = 0; k < 2; ++k) d.silicone[k] = cast_quantity(d.solids.silicone[k].volume_mm3, silicone);
  double resin_mm3 = core::signed_volume(model);
  d.model_volume_ml = resin_mm3 / 1000.0;
  for (const auto& c : d.solids.channels)
    if (c.container < 0) resin_mm3 += channel_volume(c);
  d.resin = cast_quantity(resin_mm3, resin);
  return d;
}

std::vector<std::string> mold_file_names() {
  return {"shell_1.stl",    "shell_2.stl",    "metamold_1.stl", "metamold_2.stl",
          "silicone_1.stl", "silicone_2.stl", "assembly.ply"};
}

namespace {

// Per-part colours of assembly.ply.
constexpr std::array<std::uint8_t, 3> kShellColour{238, 214, 140}, kMetamoldColour{232, 120, 110},
    kSiliconeColour[2]{{70, 190, 220}, {40, 150, 190}};

template <class T>
void put(std::string& out, T v) {
  char bytes[sizeof(T)];
  std::memcpy(bytes, &v, sizeof(T));
  out.append(bytes, sizeof(T));
}

}  // namespace

core::Result<void> write_mold_files(const std::filesystem::path& dir, const MoldDesign& design) {
  const auto& s = design.solids;
  const std::array<const MoldPart*, 6> parts{&s.shell[0],    &s.shell[1],    &s.metamold[0],
                                             &s.metamold[1], &s.silicone[0], &s.silicone[1]};
  const auto names = mold_file_names();
  for (std::size_t i = 0; i < parts.size(); ++i) {
    core::Mesh placed = parts[i]->mesh;
    if (parts[i]->printed)
      for (auto& p : placed.vertices) p = parts[i]->print.apply(p);
    if (auto w = core::write_mesh(placed, dir / names[i]); !w) return w;
  }
  // assembly.ply: the composite mold in place (model frame): shells and silicone pieces; the two
  // metamolds beside it along +x (each occupies the space of the other piece and the model).
  core::BBox all;
  for (const auto* p : {&s.shell[0], &s.shell[1]}) {
    all.extend(p->bbox.min);
    all.extend(p->bbox.max);
  }
  const double step = all.size().x + 20;
  struct Shown {
    const MoldPart* part;
    std::array<std::uint8_t, 3> colour;
    double shift;
  };
  const std::array<Shown, 6> shown{
      Shown{&s.shell[0], kShellColour, 0},          Shown{&s.shell[1], kShellColour, 0},
      Shown{&s.silicone[0], kSiliconeColour[0], 0}, Shown{&s.silicone[1], kSiliconeColour[1], 0},
      Shown{&s.metamold[0], kMetamoldColour, step}, Shown{&s.metamold[1], kMetamoldColour, 2 * step}};
  std::size_t nv = 0, nf = 0;
  for (const auto& e : shown) nv += e.part->mesh.vertices.size(), nf += e.part->mesh.triangles.size();
  std::string out = fmt::format(
      "ply\nformat binary_little_endian 1.0\ncomment moldcell mold assembly: shells (sand) and silicone "
      "pieces "
      "(blue) in place; metamolds (red) beside them along +x\nelement vertex {}\nproperty float x\n"
      "property float y\nproperty float z\nelement face {}\nproperty list uchar int vertex_indices\n"
      "property uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n",
      nv, nf);
  out.reserve(out.size() + nv * 12 + nf * 16);
  for (const auto& e : shown)
    for (const auto& v : e.part->mesh.vertices) {
      put(out, static_cast<float>(v.x + e.shift));
      put(out, static_cast<float>(v.y));
      put(out, static_cast<float>(v.z));
    }
  std::int32_t base = 0;
  for (const auto& e : shown) {
    for (const auto& t : e.part->mesh.triangles) {
      put(out, std::uint8_t{3});
      for (auto v : t) put(out, static_cast<std::int32_t>(v) + base);
      for (auto c : e.colour) put(out, c);
    }
    base += static_cast<std::int32_t>(e.part->mesh.vertices.size());
  }
  return core::write_file_atomic(dir / "assembly.ply", out);
}

nlohmann::json mold_report(const MoldDesign& d) {
  using nlohmann::json;
  auto vec = [](const core::Vec3& v) { return json::array({v.x, v.y, v.z}); };
  auto box = [&](const core::BBox& b) {
    return json{{"min", vec(b.min)}, {"max", vec(b.max)}, {"size", vec(b.size())}};
  };
  const auto& s = d.solids;
  const auto names = mold_file_names();
  json parts = json::array();
  const std::array<const MoldPart*, 6> all{&s.shell[0],    &s.shell[1],    &s.metamold[0],
                                           &s.metamold[1], &s.silicone[0], &s.silicone[1]};
  for (std::size_t i = 0; i < all.size(); ++i) {
    const auto& p = *all[i];
    json j{{"name", p.name},
           {"file", names[i]},
           {"printed", p.printed},
           {"volume_mm3", p.volume_mm3},
           {"triangles", p.mesh.triangles.size()},
           {"bbox_mm", box(p.bbox)},
           {"crumbs_dropped", p.crumbs_dropped}};
    if (p.printed) {
      j["print"] = {{"rotation_rows", json::array({vec(p.print.rotation[0]), vec(p.print.rotation[1]),
                                                   vec(p.print.rotation[2])})},
                    {"offset_mm", vec(p.print.offset)},
                    {"bbox_mm", box(p.print_bbox)},
                    {"fits", p.fits}};
      if (!p.fits) j["print"]["note"] = p.fit_note;
    }
    parts.push_back(j);
  }
  auto channel_json = [&](const Channel& c) {
    return json{{"kind", to_string(c.kind)},
                {"container", c.container < 0 ? json(nullptr) : json(c.container + 1)},
                {"start_mm", vec(c.start)},
                {"end_mm", vec(c.end)},
                {"axis", vec(core::normalized(c.end - c.start))},
                {"diameter_mm", c.diameter_mm},
                {"funnel_diameter_mm", c.funnel_diameter_mm},
                {"funnel_length_mm", c.funnel_length_mm},
                {"tunnels", json::array({c.through[0], c.through[1]})}};
  };
  json channels = json::array();
  for (const auto& c : s.channels) channels.push_back(channel_json(c));
  json pieces = json::array();
  for (int k = 0; k < 2; ++k) {
    json list = json::array();
    int genus = 0;
    for (const auto& c : s.channels) {
      // Resin channels run through the silicone (a metamold pin makes them: an air pipe);
      // silicone channels belong to the container the piece is cast in.
      if (c.container < 0 && c.through[k] == 0) continue;
      if (c.container >= 0 && c.container != k) continue;
      json j = channel_json(c);
      j["role"] =
          c.container < 0
              ? (c.kind == ChannelKind::ResinSprue ? "resin sprue (air pipe of the metamold)"
                                                   : "resin vent (air pipe of the metamold)")
              : (c.kind == ChannelKind::SiliconeFunnel ? "silicone pour funnel" : "silicone air vent");
      if (c.container < 0) genus += c.through[k];
      list.push_back(j);
    }
    const auto& q = d.silicone[k];
    pieces.push_back({{"piece", k + 1},
                      {"file", names[4 + k]},
                      {"volume_mm3", s.silicone[k].volume_mm3},
                      {"expected_genus", genus},
                      {"channels", list},
                      {"volume_ml", q.volume_ml},
                      {"mass_g", q.mass_g},
                      {"part_a_g", q.part_a_g},
                      {"part_b_g", q.part_b_g},
                      {"mix_g", q.mix_g}});
  }
  auto pour_json = [&](const PourPlan& p) {
    json traps = json::array();
    for (const auto& t : p.traps)
      traps.push_back({{"position_mm", vec(t.position)},
                       {"relevance_mm2", t.relevance_mm2},
                       {"vent", t.channel < 0 ? json(nullptr) : json(t.channel)}});
    return json{{"direction", vec(p.direction)},      {"tilt_deg", p.tilt_deg},
                {"tilt_axis", vec(p.tilt_axis)},      {"score_mm2", p.score_mm2},
                {"pour_point_mm", vec(p.pour_point)}, {"trapped_air", traps}};
  };
  json times = json::object();
  double total = 0;
  for (const auto& t : s.times) times["solids: " + t.stage] = t.seconds;
  for (const auto& t : d.times) {
    times[t.stage] = t.seconds;
    total += t.seconds;
  }
  times["total"] = total;
  json j;
  j["voxel_mm"] = s.voxel_mm;
  j["lift_axis"] = vec(s.lift_axis);
  j["hull_relabelled_fraction"] = s.hull_relabelled_fraction;
  j["parts"] = parts;
  json cuts = json::array();
  for (const auto& h : s.handle_cuts) {
    json at = json::array();
    for (const auto& x : h.at) at.push_back(vec(x));
    cuts.push_back({{"slits", h.cuts},
                    {"slit_voxels", h.cut_voxels},
                    {"slits_at_mm", at},
                    {"detached_lumps", h.detached},
                    {"detached_mm3", h.detached_mm3},
                    {"lumps_given_to_other_piece", h.moved_lumps}});
  }
  j["handle_cuts"] = cuts;
  j["silicone_pieces"] = pieces;
  j["channels"] = channels;
  j["pour"] = {{"resin", pour_json(s.resin)},
               {"resin_score_plus_z_mm2", s.resin_score_plus_z_mm2},
               {"silicone", json::array({pour_json(s.silicone_pour[0]), pour_json(s.silicone_pour[1])})},
               {"silicone_angle_deg", s.silicone_angle_deg}};
  j["quantities"] = {{"silicone_material", d.silicone_material.name},
                     {"resin_material", d.resin_material.name},
                     {"model_volume_ml", d.model_volume_ml},
                     {"silicone_total_ml", d.silicone[0].volume_ml + d.silicone[1].volume_ml},
                     {"resin",
                      {{"volume_ml", d.resin.volume_ml},
                       {"mass_g", d.resin.mass_g},
                       {"part_a_g", d.resin.part_a_g},
                       {"part_b_g", d.resin.part_b_g},
                       {"mix_g", d.resin.mix_g}}}};
  j["checks"] = to_json(d.checks);
  j["removability"] = to_json(d.removability);
  j["warnings"] = s.warnings;
  j["times_s"] = times;
  return j;
}

}  // namespace moldcell::planner
