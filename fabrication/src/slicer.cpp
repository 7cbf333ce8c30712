#include <moldcell/fabrication/slicer.hpp>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <limits>
#include <numbers>

#include <fmt/format.h>
#include <tbb/parallel_for.h>

#include <moldcell/core/validate.hpp>
#include <moldcell/fabrication/gcode_estimate.hpp>

#include "clipper_util.hpp"
#include "gcode_writer.hpp"
#include "infill.hpp"
#include "medial_axis.hpp"
#include "path_order.hpp"
#include "perimeters.hpp"
#include "placement.hpp"
#include "slice_layers.hpp"
#include "supports.hpp"

namespace moldcell::fabrication {

void describe(SliceParams& p, core::FieldVisitor& v) {
  v.field("layer_height_mm", p.layer_height_mm, {0.02, 2});
  v.field("first_layer_height_mm", p.first_layer_height_mm, {0.02, 2});
  v.field("extrusion_width_mm", p.extrusion_width_mm, {0, 5});
  v.field("first_layer_extrusion_width_mm", p.first_layer_extrusion_width_mm, {0, 5});
  v.field("perimeters", p.perimeters, {0, 20});
  v.field("external_perimeters_first", p.external_perimeters_first);
  v.choice("seam_position", p.seam_position, {"aligned", "nearest", "rear"});
  v.field("thin_walls", p.thin_walls);
  v.field("gap_fill", p.gap_fill);
  v.field("top_solid_layers", p.top_solid_layers, {0, 50});
  v.field("bottom_solid_layers", p.bottom_solid_layers, {0, 50});
  v.field("infill_density_percent", p.infill_density_percent, {0, 100});
  v.choice("infill_pattern", p.infill_pattern, {"rectilinear", "grid", "gyroid"});
  v.field("infill_angle_deg", p.infill_angle_deg, {-360, 360});
  v.field("infill_overlap_percent", p.infill_overlap_percent, {0, 100});
  v.field("solid_infill_margin_mm", p.solid_infill_margin_mm, {0, 20});
  v.field("bridges", p.bridges);
  v.field("bridge_flow_ratio", p.bridge_flow_ratio, {0.5, 2});
  v.field("support_material", p.support_material);
  v.field("support_angle_deg", p.support_angle_deg, {0, 89});
  v.field("support_z_gap_layers", p.support_z_gap_layers, {0, 10});
  v.field("support_xy_gap_mm", p.support_xy_gap_mm, {0, 10});
  v.field("support_density_percent", p.support_density_percent, {5, 100});
  v.field("support_interface_layers", p.support_interface_layers, {0, 10});
  v.field("skirt_loops", p.skirt_loops, {0, 20});
  v.field("skirt_distance_mm", p.skirt_distance_mm, {0, 100});
  v.field("skirt_height_layers", p.skirt_height_layers, {1, 1000});
  v.field("brim_width_mm", p.brim_width_mm, {0, 50});
  v.field("external_perimeter_speed_mm_s", p.external_perimeter_speed_mm_s, {1, 1000});
  v.field("perimeter_speed_mm_s", p.perimeter_speed_mm_s, {1, 1000});
  v.field("infill_speed_mm_s", p.infill_speed_mm_s, {1, 1000});
  v.field("solid_infill_speed_mm_s", p.solid_infill_speed_mm_s, {1, 1000});
  v.field("top_solid_infill_speed_mm_s", p.top_solid_infill_speed_mm_s, {1, 1000});
  v.field("gap_fill_speed_mm_s", p.gap_fill_speed_mm_s, {1, 1000});
  v.field("bridge_speed_mm_s", p.bridge_speed_mm_s, {1, 1000});
  v.field("support_speed_mm_s", p.support_speed_mm_s, {1, 1000});
  v.field("travel_speed_mm_s", p.travel_speed_mm_s, {1, 2000});
  v.field("first_layer_speed_mm_s", p.first_layer_speed_mm_s, {1, 1000});
  v.field("retract_before_travel_mm", p.retract_before_travel_mm, {0, 100});
  v.field("retract_lift_mm", p.retract_lift_mm, {0, 10});
  v.field("avoid_crossing_perimeters", p.avoid_crossing_perimeters);
  v.field("avoid_crossing_max_detour_percent", p.avoid_crossing_max_detour_percent, {0, 10000});
  v.field("fan_below_layer_time_s", p.fan_below_layer_time_s, {0, 10000});
  v.field("slowdown_below_layer_time_s", p.slowdown_below_layer_time_s, {0, 10000});
  v.field("min_print_speed_mm_s", p.min_print_speed_mm_s, {1, 1000});
  v.field("auto_orient", p.auto_orient);
  v.field("part_spacing_mm", p.part_spacing_mm, {0, 100});
  v.field("progress_m73", p.progress_m73);
  v.field("label_objects", p.label_objects);
  v.field("resolution_mm", p.resolution_mm, {0.001, 1});
  v.field("slice_closing_radius_mm", p.slice_closing_radius_mm, {0, 5});
}

namespace {

double now_s() {
  using namespace std::chrono;
  return duration<double>(steady_clock::now().time_since_epoch()).count();
}

struct Widths {
  double w;   // every line
  double w0;  // first layer
};

Widths widths(const SliceParams& p, const core::PrinterProfile& printer) {
  return {p.extrusion_width_mm > 0 ? p.extrusion_width_mm : 1.125 * printer.nozzle_diameter_mm,
          p.first_layer_extrusion_width_mm > 0 ? p.first_layer_extrusion_width_mm
                                               : 1.2 * printer.nozzle_diameter_mm};
}

// One island of one object on one layer, after perimeters.
struct Island {
  Paths area;
  IslandPerimeters perimeters;
};

struct ObjectLayer {
  std::vector<Island> islands;
  Paths slice;   // union of the islands
  Paths infill;  // union of the islands' infill areas
  // Infill areas by kind, after comparing with the neighbouring layers.
  Paths sparse, solid, top, bridge, internal_bridge;
  double bridge_angle_deg = 0;
  double internal_bridge_angle_deg = 0;
};

core::ExtrusionPath make_path(core::ExtrusionRole role, double width, double height, double speed, int object,
                              Polyline points, bool closed) {
  core::ExtrusionPath p;
  p.role = role;
  p.width_mm = width;
  p.height_mm = height;
  p.area_mm2 = line_area(width, height);
  p.speed_mm_s = speed;
  p.object = object;
  p.closed = closed;
  p.points = std::move(points);
  return p;
}

// A thick polyline split where its width changes by more than 15 %, each piece at its mean width.
void add_thick(const ThickPolyline& t, core::ExtrusionRole role, double height, double speed, int object,
               std::vector<core::ExtrusionPath>& out) {
  if (t.points.size() < 2) return;
  if (t.closed) {
    double mean = 0;
    for (double w : t.width_mm) mean += w;
    mean /= static_cast<double>(t.width_mm.size());
    out.push_back(make_path(role, mean, height, speed, object, t.points, true));
    return;
  }
  std::size_t begin = 0;
  while (begin + 1 < t.points.size()) {
    std::size_t end = begin + 1;
    double sum = t.width_mm[begin] + t.width_mm[end];
    while (end + 1 < t.points.size() &&
           std::abs(t.width_mm[end + 1] - t.width_mm[begin]) <= 0.15 * t.width_mm[begin]) {
      ++end;
      sum += t.width_mm[end];
    }
    Polyline pts(t.points.begin() + static_cast<std::ptrdiff_t>(begin),
                 t.points.begin() + static_cast<std::ptrdiff_t>(end) + 1);
    out.push_back(make_path(role, sum / static_cast<double>(end - begin + 1), height, speed, object,
                            std::move(pts), false));
    begin = end;
  }
}

void add_lines(const std::vector<Polyline>& lines, core::ExtrusionRole role, double width, double height,
               double area, double speed, int object, std::vector<core::ExtrusionPath>& out) {
  for (const auto& l : lines) {
    if (l.size() < 2) continue;
    auto p = make_path(role, width, height, speed, object, l, false);
    if (area > 0) p.area_mm2 = area;
    out.push_back(std::move(p));
  }
}

// Layer time at the paths' speeds (travel at travel speed), s.
double layer_time_s(const core::ToolpathLayer& layer, double travel_speed) {
  double t = 0;
  core::Vec2 pos{};
  bool has_pos = false;
  for (const auto& p : layer.paths) {
    if (has_pos) t += norm(p.points.front() - pos) / travel_speed;
    const double len = length_mm(p.points) + (p.closed ? norm(p.points.back() - p.points.front()) : 0);
    t += len / p.speed_mm_s;
    pos = p.closed ? p.points.front() : p.points.back();
    has_pos = true;
  }
  return t;
}

}  // namespace

core::Result<void> check_params(const SliceParams& p, const core::PrinterProfile& printer) {
  const double nozzle = printer.nozzle_diameter_mm;
  auto bad = [&](std::string key, std::string what) {
    return core::fail(core::ErrorCode::Config, fmt::format("{} {} (nozzle {} mm)", key, what, nozzle));
  };
  if (p.layer_height_mm > 0.8 * nozzle)
    return bad("layer_height_mm", fmt::format("= {} is over 0.8 × the nozzle", p.layer_height_mm));
  if (p.first_layer_height_mm > 0.8 * nozzle)
    return bad("first_layer_height_mm",
               fmt::format("= {} is over 0.8 × the nozzle", p.first_layer_height_mm));
  if (p.layer_height_mm < 0.1 * nozzle)
    return bad("layer_height_mm", fmt::format("= {} is under 0.1 × the nozzle", p.layer_height_mm));
  if (p.first_layer_height_mm < 0.1 * nozzle)
    return bad("first_layer_height_mm",
               fmt::format("= {} is under 0.1 × the nozzle", p.first_layer_height_mm));
  const Widths w = widths(p, printer);
  if (w.w < 0.5 * nozzle || w.w > 3 * nozzle)
    return bad("extrusion_width_mm", fmt::format("= {} is outside 0.5..3 × the nozzle", w.w));
  if (w.w0 < 0.5 * nozzle || w.w0 > 3 * nozzle)
    return bad("first_layer_extrusion_width_mm", fmt::format("= {} is outside 0.5..3 × the nozzle", w.w0));
  if (w.w <= p.layer_height_mm) return bad("extrusion_width_mm", "must be wider than the layer height");
  if (w.w0 <= p.first_layer_height_mm)
    return bad("first_layer_extrusion_width_mm", "must be wider than the first layer height");
  if (p.slowdown_below_layer_time_s > p.fan_below_layer_time_s && p.fan_below_layer_time_s > 0)
    return core::fail(core::ErrorCode::Config,
                      "slowdown_below_layer_time_s must not exceed fan_below_layer_time_s");
  return {};
}

core::Result<SliceResult> slice(const std::vector<SlicePart>& parts, const core::PrinterProfile& printer,
                                const core::FilamentProfile& material, const SliceParams& params,
                                core::Progress* progress) {
  core::NullProgress null_progress;
  core::Progress& prog = progress ? *progress : null_progress;
  if (parts.empty()) return core::fail(core::ErrorCode::InvalidArgument, "no part to slice");
  if (auto c = check_params(params, printer); !c) return tl::unexpected(c.error());
  auto cancelled = [&]() { return core::fail(core::ErrorCode::Cancelled, "slicing cancelled"); };

  SliceResult result;
  auto& stats = result.stats;
  double t0 = now_s();
  auto stage_done = [&](const char* name) {
    const double t = now_s();
    stats.stage_s.emplace_back(name, t - t0);
    t0 = t;
  };

  // 1. Every part must be a valid solid.
  prog.update("checking parts", 0);
  for (std::size_t i = 0; i < parts.size(); ++i) {
    auto rep = core::validate(parts[i].mesh, {}, &prog);
    if (!rep) return tl::unexpected(rep.error());
    if (rep->verdict != core::Verdict::Ready)
      return core::fail(
          core::ErrorCode::InvalidMesh,
          fmt::format("{}: cannot slice: {} (try moldcell repair)", parts[i].name, rep->reason));
    prog.update("checking parts", static_cast<double>(i + 1) / static_cast<double>(parts.size()));
  }
  stage_done("check");

  // 2. Orientation and arrangement.
  const Widths wd = widths(params, printer);
  PlacementParams pp;
  pp.auto_orient = params.auto_orient;
  pp.support_angle_deg = params.support_angle_deg;
  pp.spacing_mm = params.part_spacing_mm;
  pp.edge_margin_mm =
      std::max(2.0, (params.skirt_loops > 0 ? params.skirt_distance_mm + params.skirt_loops * wd.w0 : 0) +
                        params.brim_width_mm + wd.w0);
  pp.bed_x_mm = printer.bed_x_mm;
  pp.bed_y_mm = printer.bed_y_mm;
  pp.max_z_mm = printer.max_z_mm;
  auto placement = place_parts(parts, pp);
  if (!placement) return tl::unexpected(placement.error());
  result.parts = placement->parts;
  stage_done("placement");
  if (prog.cancelled()) return cancelled();

  // 3. Layers and cross-sections (all objects on one grid of heights).
  double height = 0;
  for (const auto& m : placement->meshes) height = std::max(height, core::bounding_box(m).max.z);
  const LayerHeights lh = layer_heights(height, params.first_layer_height_mm, params.layer_height_mm);
  const std::size_t n_layers = lh.top_z_mm.size();
  const std::size_t n_obj = parts.size();
  if (n_layers == 0) {
    std::string names;
    for (const auto& p : parts) names += (names.empty() ? "" : ", ") + p.name;
    return core::fail(core::ErrorCode::InvalidMesh,
                      fmt::format("{}: vanishes at first layer height {} mm (it is only {:.3f} mm tall)",
                                  names, params.first_layer_height_mm, height));
  }
  std::vector<std::vector<Paths>> slices(n_obj);
  for (std::size_t o = 0; o < n_obj; ++o) {
    prog.update("slicing", static_cast<double>(o) / static_cast<double>(n_obj));
    SliceReport rep;
    slices[o] = slice_mesh(placement->meshes[o], lh.slice_z_mm, params.slice_closing_radius_mm,
                           params.resolution_mm, &rep, &prog);
    if (prog.cancelled()) return cancelled();
    std::size_t printed = 0;
    for (const auto& s : slices[o]) printed += s.empty() ? 0 : 1;
    if (printed == 0)
      return core::fail(
          core::ErrorCode::InvalidMesh,
          fmt::format("{}: vanishes at layer height {} mm (it is too thin or too small to print)",
                      parts[o].name, params.layer_height_mm));
    if (rep.open_chains > 0)
      stats.warnings.push_back(fmt::format("{}: {} open contours, {} closed across a gap, {} left out",
                                           parts[o].name, rep.open_chains, rep.closed_by_gap,
                                           rep.dropped_open));
  }
  stage_done("slicing");

  // 4. Perimeters per island, in parallel over layers.
  std::vector<std::vector<ObjectLayer>> layers(n_obj, std::vector<ObjectLayer>(n_layers));
  std::atomic<bool> stop{false};
  for (std::size_t o = 0; o < n_obj; ++o) {
    prog.update("perimeters", static_cast<double>(o) / static_cast<double>(n_obj));
    tbb::parallel_for(std::size_t{0}, n_layers, [&](std::size_t l) {
      if (stop.load(std::memory_order_relaxed)) return;
      if (prog.cancelled()) stop = true;
      ObjectLayer& ol = layers[o][l];
      ol.slice = slices[o][l];
      PerimeterParams per;
      per.perimeters = params.perimeters;
      per.width_mm = l == 0 ? wd.w0 : wd.w;
      per.layer_height_mm = lh.height_mm[l];
      per.thin_walls = params.thin_walls;
      per.gap_fill = params.gap_fill;
      per.infill_overlap_mm =
          params.infill_overlap_percent / 100 * line_spacing(per.width_mm, per.layer_height_mm);
      per.resolution_mm = params.resolution_mm;
      Paths infill;
      for (auto& isl : islands(ol.slice)) {
        Island island;
        island.perimeters = make_perimeters(isl, per);
        island.area = std::move(isl);
        infill.insert(infill.end(), island.perimeters.infill_area.begin(),
                      island.perimeters.infill_area.end());
        ol.islands.push_back(std::move(island));
      }
      ol.infill = union_(infill);
    });
  }
  if (stop) return cancelled();
  stage_done("perimeters");

  // 5. Top and bottom skins, bridges and sparse infill: what lies within top_solid_layers of
  // open space above, or bottom_solid_layers of open space below, is solid.
  prog.update("skins", 0);
  for (std::size_t o = 0; o < n_obj; ++o) {
    tbb::parallel_for(std::size_t{0}, n_layers, [&](std::size_t l) {
      ObjectLayer& ol = layers[o][l];
      if (ol.infill.empty()) return;
      auto covered = [&](std::ptrdiff_t from, std::ptrdiff_t to) {  // intersection of slices [from, to]
        Paths acc;
        for (std::ptrdiff_t j = from; j <= to; ++j) {
          if (j < 0 || j >= static_cast<std::ptrdiff_t>(n_layers)) return Paths{};
          acc = j == from ? slices[o][static_cast<std::size_t>(j)]
                          : intersection(acc, slices[o][static_cast<std::size_t>(j)]);
          if (acc.empty()) return acc;
        }
        return acc;
      };
      const auto li = static_cast<std::ptrdiff_t>(l);
      const double w = l == 0 ? wd.w0 : wd.w;
      // An exposed surface, slivers thinner than a line dropped, grown into the infill area by
      // the margin so that the skin is anchored beyond the edge it covers (PrusaSlicer's 3 mm).
      auto exposed = [&](const Paths& area) {
        Paths a = opening(area, w / 4);
        if (a.empty() || params.solid_infill_margin_mm <= 0) return a;
        return intersection(offset(a, params.solid_infill_margin_mm), ol.infill);
      };
      Paths solid;
      if (params.top_solid_layers > 0)
        solid = exposed(difference(ol.infill, covered(li + 1, li + params.top_solid_layers)));
      if (params.bottom_solid_layers > 0)
        solid =
            union_(solid, exposed(difference(ol.infill, covered(li - params.bottom_solid_layers, li - 1))));
      if (params.top_solid_layers > 0)
        ol.top = l + 1 < n_layers ? exposed(difference(ol.infill, slices[o][l + 1])) : solid;
      if (params.bridges && l > 0) {
        ol.bridge = opening(difference(difference(ol.infill, slices[o][l - 1]), ol.top), w / 2);
        if (!ol.bridge.empty()) {
          // Let the strands reach into their anchors.
          ol.bridge = intersection(offset(ol.bridge, w), ol.infill);
          ol.bridge_angle_deg = bridge_angle_deg(ol.bridge, slices[o][l - 1]);
        }
      }
      ol.solid = difference(difference(solid, ol.top), ol.bridge);
      ol.sparse = difference(difference(ol.infill, solid), ol.bridge);
    });
    // Internal bridges: the first solid layer over sparse infill (or over the hollow of a part
    // without infill) is laid as bridge strands, which hold on the sparse lines below.
    if (params.bridges)
      tbb::parallel_for(std::size_t{1}, n_layers, [&](std::size_t l) {
        ObjectLayer& ol = layers[o][l];
        const ObjectLayer& below = layers[o][l - 1];
        if (ol.solid.empty() || below.sparse.empty()) return;
        const double w = wd.w;
        Paths ib = opening(intersection(ol.solid, below.sparse), w / 2);
        if (ib.empty()) return;
        ib = intersection(offset(ib, w), ol.solid);
        ol.solid = difference(ol.solid, ib);
        ol.internal_bridge = std::move(ib);
        ol.internal_bridge_angle_deg =
            bridge_angle_deg(ol.internal_bridge, difference(slices[o][l - 1], below.sparse));
      });
    if (params.infill_density_percent >= 99.999)
      for (auto& ol : layers[o]) {
        ol.solid = union_(ol.solid, ol.sparse);
        ol.sparse.clear();
      }
    if (prog.cancelled()) return cancelled();
  }
  stage_done("skins");

  // 6. Supports, for all objects together.
  SupportLayers support;
  if (params.support_material) {
    prog.update("supports", 0);
    std::vector<Paths> all(n_layers);
    for (std::size_t l = 0; l < n_layers; ++l) {
      Paths u;
      for (std::size_t o = 0; o < n_obj; ++o) u.insert(u.end(), slices[o][l].begin(), slices[o][l].end());
      all[l] = union_(u);
    }
    SupportParams sp;
    sp.angle_deg = params.support_angle_deg;
    sp.z_gap_layers = params.support_z_gap_layers;
    sp.xy_gap_mm = params.support_xy_gap_mm;
    sp.interface_layers = params.support_interface_layers;
    sp.line_width_mm = wd.w;
    support = generate_supports(all, lh.top_z_mm, lh.height_mm, sp, &prog);
    if (prog.cancelled()) return cancelled();
  }
  stage_done("supports");

  // 7. Toolpaths per layer, in parallel: fill every region, order, cool.
  prog.update("toolpaths", 0);
  const auto pattern = parse_infill_pattern(params.infill_pattern).value_or(InfillPattern::Grid);
  SeamPosition seam = params.seam_position == "nearest" ? SeamPosition::Nearest
                      : params.seam_position == "rear"  ? SeamPosition::Rear
                                                        : SeamPosition::Aligned;
  std::vector<core::Vec2> seam_refs(n_obj);
  for (std::size_t o = 0; o < n_obj; ++o) {
    const core::BBox b = core::bounding_box(placement->meshes[o]);
    seam_refs[o] = {b.max.x, b.max.y};  // rear right: away from the front a person looks at
  }
  // Skirt and brim from the first layer.
  std::vector<core::ExtrusionPath> brim_paths, skirt_paths;
  {
    const double w0 = wd.w0, h0 = lh.height_mm[0], s0 = line_spacing(w0, h0);
    Paths first;
    for (std::size_t o = 0; o < n_obj; ++o) {
      first.insert(first.end(), slices[o][0].begin(), slices[o][0].end());
      const int loops = static_cast<int>(std::floor(params.brim_width_mm / s0 + 1e-9));
      for (int k = loops - 1; k >= 0; --k)
        for (const auto& c : offset(slices[o][0], w0 / 2 + k * s0))
          if (cl::Orientation(c))
            brim_paths.push_back(make_path(core::ExtrusionRole::Skirt, w0, h0, params.first_layer_speed_mm_s,
                                           static_cast<int>(o), to_polyline(c), true));
      if (loops > 0) first = union_(first, offset(slices[o][0], params.brim_width_mm));
    }
    if (!support.base.empty()) {
      first.insert(first.end(), support.base[0].begin(), support.base[0].end());
      first.insert(first.end(), support.interface[0].begin(), support.interface[0].end());
    }
    first = union_(first);
    for (int k = params.skirt_loops - 1; k >= 0; --k)
      for (const auto& c : offset(first, params.skirt_distance_mm + w0 / 2 + k * s0, true))
        if (cl::Orientation(c))
          skirt_paths.push_back(make_path(core::ExtrusionRole::Skirt, w0, h0, params.first_layer_speed_mm_s,
                                          -1, to_polyline(c), true));
  }

  auto& tp = result.toolpath;
  for (const auto& p : parts) tp.objects.push_back(p.name);
  tp.layers.resize(n_layers);
  const double travel_speed =
      std::min({params.travel_speed_mm_s, printer.max_speed_x_mm_s, printer.max_speed_y_mm_s});
  const double nozzle = printer.nozzle_diameter_mm;
  // Filling is per layer and runs in parallel; ordering then runs layer after layer, each
  // starting where the nozzle left the previous one.
  struct LayerWork {
    std::vector<IslandWork> support;
    std::vector<std::vector<IslandWork>> objects;
  };
  std::vector<LayerWork> work_by_layer(n_layers);
  stop = false;
  tbb::parallel_for(std::size_t{0}, n_layers, [&](std::size_t l) {
    if (stop.load(std::memory_order_relaxed)) return;
    if (prog.cancelled()) stop = true;
    auto& layer = tp.layers[l];
    LayerWork& lw = work_by_layer[l];
    lw.objects.resize(n_obj);
    layer.z_mm = lh.top_z_mm[l];
    layer.height_mm = lh.height_mm[l];
    const double h = lh.height_mm[l];
    const double w = l == 0 ? wd.w0 : wd.w;
    const double s = line_spacing(w, h);
    const bool first_layer = l == 0;
    auto speed = [&](double v) { return first_layer ? std::min(v, params.first_layer_speed_mm_s) : v; };
    // Support first: it must stand before the part leans on it.
    if (!support.base.empty()) {
      std::vector<IslandWork>& work = lw.support;
      const double spacing = w / (params.support_density_percent / 100);
      for (int kind = 0; kind < 2; ++kind) {
        // Support outlines step raggedly from layer to layer; they are printed simplified to
        // 0.15 mm (well inside the xy gap), which saves most of their G-code lines.
        Paths area;
        for (const auto& c : kind == 0 ? support.base[l] : support.interface[l]) {
          Path q = to_path(simplify_polyline(to_polyline(c), 0.15, true));
          if (q.size() >= 3) area.push_back(std::move(q));
        }
        area = union_(area);
        for (auto& isl : islands(area)) {
          IslandWork iw;
          iw.area = isl;
          iw.travel_area = offset(isl, -w / 2);
          iw.anchor = to_vec(isl.front().front());
          InfillParams ip;
          ip.pattern = InfillPattern::Rectilinear;
          // Interface lines lie 0.2 mm apart (PrusaSlicer's profiles): dense enough to carry
          // the part, open enough to come off.
          ip.spacing_mm = kind == 0 ? spacing : line_spacing(w, h) + 0.2;
          ip.angle_deg = kind == 0 ? 0 : (l % 2 == 0 ? 90 : 0);
          ip.line_width_mm = w;
          ip.z_mm = layer.z_mm;
          iw.groups.resize(1);
          // One wall around each support island holds its lines together.
          const Paths inner = kind == 0 ? offset(isl, -w / 2) : isl;
          if (kind == 0)
            for (const auto& c : inner)
              if (cl::Orientation(c) && c.size() >= 3)
                iw.perimeter_trees.push_back(
                    {make_path(core::ExtrusionRole::SupportMaterial, w, h, speed(params.support_speed_mm_s),
                               -1, to_polyline(c), true)});
          add_lines(fill_area(inner, ip),
                    kind == 0 ? core::ExtrusionRole::SupportMaterial
                              : core::ExtrusionRole::SupportMaterialInterface,
                    w, h, 0, speed(params.support_speed_mm_s), -1, iw.groups[0]);
          work.push_back(std::move(iw));
        }
      }
    }
    for (std::size_t o = 0; o < n_obj; ++o) {
      ObjectLayer& ol = layers[o][l];
      if (ol.islands.empty()) continue;
      const int obj = static_cast<int>(o);
      std::vector<IslandWork>& work = lw.objects[o];
      for (auto& island : ol.islands) {
        IslandWork iw;
        iw.area = island.area;
        iw.travel_area = island.perimeters.travel_area.empty() ? island.area : island.perimeters.travel_area;
        iw.anchor = to_vec(island.area.front().front());
        iw.groups.resize(4);
        // Perimeters, one contour's loops together: innermost first unless the external one
        // goes first.
        for (const auto& tree : perimeter_trees(island.perimeters.loops, params.external_perimeters_first)) {
          std::vector<core::ExtrusionPath> loops;
          for (const auto& [k, c] : tree) {
            if (c.size() < 3) continue;
            const auto role =
                k == 0 ? core::ExtrusionRole::ExternalPerimeter : core::ExtrusionRole::Perimeter;
            const double v =
                speed(k == 0 ? params.external_perimeter_speed_mm_s : params.perimeter_speed_mm_s);
            loops.push_back(make_path(role, w, h, v, obj, to_polyline(c), true));
          }
          if (!loops.empty()) iw.perimeter_trees.push_back(std::move(loops));
        }
        for (const auto& t : island.perimeters.thin_walls)
          add_thick(t, core::ExtrusionRole::ExternalPerimeter, h, speed(params.external_perimeter_speed_mm_s),
                    obj, iw.groups[0]);
        for (const auto& t : island.perimeters.gap_fill)
          add_thick(t, core::ExtrusionRole::GapFill, h, speed(params.gap_fill_speed_mm_s), obj, iw.groups[0]);
        // Infill regions of this island.
        const Paths& inner = island.perimeters.infill_area;
        if (!inner.empty()) {
          InfillParams ip;
          ip.line_width_mm = w;
          ip.z_mm = layer.z_mm;
          const double solid_angle = params.infill_angle_deg + (l % 2 == 0 ? 0 : 90);
          if (params.infill_density_percent > 0) {
            const Paths area = intersection(ol.sparse, inner);
            if (!area.empty()) {
              ip.pattern = pattern;
              const double d = params.infill_density_percent / 100;
              ip.spacing_mm = (pattern == InfillPattern::Grid ? 2 * s : s) / d;
              ip.angle_deg = pattern == InfillPattern::Rectilinear ? solid_angle : params.infill_angle_deg;
              add_lines(fill_area(area, ip), core::ExtrusionRole::InternalInfill, w, h, 0,
                        speed(params.infill_speed_mm_s), obj, iw.groups[1]);
            }
          }
          ip.pattern = InfillPattern::Rectilinear;
          ip.spacing_mm = s;
          ip.angle_deg = solid_angle;
          const Paths solid = intersection(ol.solid, inner);
          add_lines(fill_area(solid, ip), core::ExtrusionRole::SolidInfill, w, h, 0,
                    speed(params.solid_infill_speed_mm_s), obj, iw.groups[1]);
          // Round strands of the nozzle's diameter (scaled by the flow ratio), laid straight
          // across the gap.
          const double d = nozzle * std::sqrt(params.bridge_flow_ratio);
          for (const auto& [region, angle] : {std::pair{&ol.bridge, ol.bridge_angle_deg},
                                              std::pair{&ol.internal_bridge, ol.internal_bridge_angle_deg}}) {
            const Paths bridge = intersection(*region, inner);
            if (bridge.empty()) continue;
            InfillParams bp = ip;
            bp.spacing_mm = d;
            bp.angle_deg = angle;
            bp.line_width_mm = d;
            add_lines(fill_area(bridge, bp), core::ExtrusionRole::BridgeInfill, d, d,
                      std::numbers::pi * d * d / 4, speed(params.bridge_speed_mm_s), obj, iw.groups[2]);
          }
          const Paths top = intersection(ol.top, inner);
          add_lines(fill_area(top, ip), core::ExtrusionRole::TopSolidInfill, w, h, 0,
                    speed(params.top_solid_infill_speed_mm_s), obj, iw.groups[3]);
        }
        work.push_back(std::move(iw));
      }
    }
  });
  if (stop) return cancelled();

  core::Vec2 position{0, 0};
  for (std::size_t l = 0; l < n_layers; ++l) {
    auto& layer = tp.layers[l];
    LayerWork& lw = work_by_layer[l];
    const double h = lh.height_mm[l];
    if (static_cast<int>(l) < params.skirt_height_layers)
      for (auto p : skirt_paths) {
        p.height_mm = h;
        p.area_mm2 = line_area(p.width_mm, h);
        place_seam(p, SeamPosition::Nearest, {}, position);
        position = p.points.front();
        p.retract_before = true;
        layer.paths.push_back(std::move(p));
      }
    if (l == 0)
      for (auto p : brim_paths) {
        place_seam(p, SeamPosition::Nearest, {}, position);
        position = p.points.front();
        layer.paths.push_back(std::move(p));
      }
    // Support first: it must stand before the part leans on it.
    OrderParams sop;
    sop.seam = SeamPosition::Nearest;
    sop.avoid_crossing_perimeters = false;
    sop.retract_before_travel_mm = params.retract_before_travel_mm;
    order_islands(lw.support, sop, position, layer.paths);
    // Objects nearest first.
    std::vector<char> done(n_obj, 0);
    for (std::size_t k = 0; k < n_obj; ++k) {
      std::size_t o = n_obj;
      double best = std::numeric_limits<double>::infinity();
      for (std::size_t i = 0; i < n_obj; ++i) {
        if (done[i] || lw.objects[i].empty()) continue;
        const core::Vec2 d = lw.objects[i].front().anchor - position;
        if (dot(d, d) < best) best = dot(d, d), o = i;
      }
      if (o == n_obj) break;
      done[o] = 1;
      OrderParams op;
      op.seam = seam;
      op.seam_reference = seam_refs[o];
      op.avoid_crossing_perimeters = params.avoid_crossing_perimeters;
      op.max_detour_percent = params.avoid_crossing_max_detour_percent;
      op.retract_before_travel_mm = params.retract_before_travel_mm;
      order_islands(lw.objects[o], op, position, layer.paths);
    }
    // Cooling: slow a short layer down to the minimum layer time, and ramp the fan up.
    const double t = layer_time_s(layer, travel_speed);
    if (params.slowdown_below_layer_time_s > 0 && t > 0 && t < params.slowdown_below_layer_time_s) {
      const double factor = t / params.slowdown_below_layer_time_s;
      for (auto& p : layer.paths)
        if (p.role != core::ExtrusionRole::BridgeInfill)
          p.speed_mm_s = std::max(std::min(p.speed_mm_s, params.min_print_speed_mm_s), p.speed_mm_s * factor);
    }
    double fan = material.fan_percent;
    if (params.fan_below_layer_time_s > 0 && t < params.fan_below_layer_time_s) {
      const double span = params.fan_below_layer_time_s - params.slowdown_below_layer_time_s;
      const double x = span > 0 ? std::clamp((params.fan_below_layer_time_s - t) / span, 0.0, 1.0) : 1.0;
      fan = material.fan_percent + (100 - material.fan_percent) * x;
    }
    layer.fan_percent = static_cast<int>(l) < material.fan_disable_first_layers ? 0 : fan;
  }
  stage_done("toolpaths");

  // 8. G-code.
  prog.update("g-code", 0);
  auto g = write_gcode(tp, printer, material, params);
  if (!g) return tl::unexpected(g.error());
  stage_done("gcode");
  prog.update("g-code", 1);

  result.gcode = std::move(g->text);
  stats.layer_count = static_cast<int>(n_layers);
  stats.gcode_lines = g->lines;
  stats.print_time_s = g->time_s;
  stats.filament_mm = g->filament_mm;
  const FilamentUse use = filament_use(g->filament_mm, printer, material);
  stats.filament_cm3 = use.cm3;
  stats.filament_g = use.g;
  stats.filament_cost = use.cost;
  stats.retractions = g->retractions;
  return result;
}

}  // namespace moldcell::fabrication
