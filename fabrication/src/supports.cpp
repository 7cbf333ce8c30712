#include "supports.hpp"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <numbers>

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <moldcell/core/error.hpp>

namespace moldcell::fabrication {
namespace {

/// Differences below this are rounding between neighbouring slices, not geometry, mm.
constexpr double kNoiseMm = 0.005;
/// Areas smaller than this are debris of near-coincident edges, mm².
constexpr double kSpeckMm2 = 1e-3;
/// Support areas need not follow their outline closer than this, mm (the part's edges, cut out
/// of them, stay exact).
constexpr double kTolMm = 0.05;

/// body(i) for every i in [0, n), in parallel; false when cancellation stopped it. Each index
/// writes only its own outputs, so the result does not depend on the scheduling.
template <class Body>
bool for_layers(std::size_t n, core::Progress* progress, const Body& body) {
  std::atomic<bool> stop{false};
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n), [&](const tbb::blocked_range<std::size_t>& r) {
    for (std::size_t i = r.begin(); i != r.end(); ++i) {
      if (stop.load(std::memory_order_relaxed)) return;
      if (progress != nullptr && progress->cancelled()) {
        stop.store(true, std::memory_order_relaxed);
        return;
      }
      body(i);
    }
  });
  return !stop.load();
}

void append(Paths& to, const Paths& from) {
  to.insert(to.end(), from.begin(), from.end());
}

/// The area of `layer` that needs support over `below`, with `d` the self-supported step.
Paths detect_overhang(const Paths& layer, const Paths& below, double d, double min_area_mm2) {
  if (layer.empty()) return {};
  Paths needs = difference(layer, offset(below, d));
  if (needs.empty()) return {};
  needs = opening(needs, kNoiseMm);
  if (needs.empty()) return {};
  // The whole step near what failed the test, so the column below gets its full width.
  const Paths full = difference(intersection(offset(needs, d + kNoiseMm), layer), below);
  // The filters judge each island by its opened copy but keep the island as it is: its edges
  // are then those of the two slices, exactly, and the columns built from them subtract the
  // slices below cleanly. Re-offset edges would lie within a few nm of the slices' and cross
  // them at every chord of a curved wall, leaving thousands of slivers.
  const double r = std::max(0.5 * d, kNoiseMm);
  Paths kept;
  for (const Paths& island : islands(full))
    if (area_mm2(opening(island, r)) >= std::max(min_area_mm2, kNoiseMm * kNoiseMm)) append(kept, island);
  return kept;
}

/// Drops the paths (outer contours and holes) smaller than `min_mm2`. Unions and differences of
/// near-coincident contours leave such debris, and a column would accumulate it layer after
/// layer: on a bumpy surface (a scanned figure) hundreds of fragments a few nm to 0.1 mm wide.
void drop_small(Paths& a, double min_mm2) {
  std::erase_if(a, [&](const Path& p) { return std::abs(area_mm2(p)) < min_mm2; });
}

/// Bounding box in Clipper units; empty when x0 > x1.
struct Box {
  cl::cInt x0 = 1, y0 = 1, x1 = 0, y1 = 0;
};

Box box_of(const Paths& a) {
  Box b;
  bool first = true;
  for (const Path& p : a)
    for (const cl::IntPoint& q : p) {
      if (first) {
        b = {q.X, q.Y, q.X, q.Y};
        first = false;
      }
      b = {std::min(b.x0, q.X), std::min(b.y0, q.Y), std::max(b.x1, q.X), std::max(b.y1, q.Y)};
    }
  return b;
}

bool overlap(const Box& a, const Box& b, cl::cInt margin = 0) {
  return a.x0 <= a.x1 && b.x0 <= b.x1 && a.x0 <= b.x1 + margin && b.x0 <= a.x1 + margin &&
         a.y0 <= b.y1 + margin && b.y0 <= a.y1 + margin;
}

/// An outer contour with its holes, and its box: operations are run per island, with only the
/// geometry whose box meets it, since Clipper's sweep costs grow with everything that shares
/// its scan lines.
struct Island {
  Paths paths;
  Box box;
  /// Columns: the same id on two layers is the same geometry (passed down untouched).
  std::size_t id = 0;
};

void collect(const cl::PolyNode& node, std::vector<Island>& out) {
  for (const cl::PolyNode* outer : node.Childs) {
    Island island{{outer->Contour}, {}};
    for (const cl::PolyNode* hole : outer->Childs) {
      island.paths.push_back(hole->Contour);
      collect(*hole, out);
    }
    island.box = box_of(island.paths);
    out.push_back(std::move(island));
  }
}

std::vector<Island> boolean_islands(cl::ClipType type, const Paths& subject, const Paths& clip) {
  cl::Clipper c;
  c.AddPaths(subject, cl::ptSubject, true);
  if (!clip.empty()) c.AddPaths(clip, cl::ptClip, true);
  cl::PolyTree tree;
  c.Execute(type, tree, cl::pftNonZero, cl::pftNonZero);
  std::vector<Island> out;
  collect(tree, out);
  return out;
}

/// Morphological closing (as clipper_util's), returned as islands.
std::vector<Island> closing_islands(const Paths& a, double r_mm) {
  const Paths grown = offset(a, r_mm);
  if (grown.empty()) return {};
  cl::ClipperOffset o(3.0, 0.005 * kScale);
  o.AddPaths(grown, cl::jtMiter, cl::etClosedPolygon);
  cl::PolyTree tree;
  o.Execute(tree, -r_mm * kScale);
  std::vector<Island> out;
  collect(tree, out);
  return out;
}

}  // namespace

SupportLayers generate_supports(const std::vector<Paths>& slices, const std::vector<double>& layer_z_mm,
                                const std::vector<double>& layer_height_mm, const SupportParams& params,
                                core::Progress* progress) {
  const std::size_t n = slices.size();
  MOLDCELL_ASSERT(layer_z_mm.size() == n && layer_height_mm.size() == n);
  MOLDCELL_ASSERT(params.line_width_mm > 0 && params.xy_gap_mm >= 0);
  MOLDCELL_ASSERT(params.z_gap_layers >= 0 && params.interface_layers >= 0);
  const auto cancelled = [&] { return progress != nullptr && progress->cancelled(); };
  const auto report = [&](double f) {
    if (progress != nullptr) progress->update("supports", f);
  };
  if (n == 0) return {};

  const double lw = params.line_width_mm;
  const double tan_angle = std::tan(std::clamp(params.angle_deg, 0.0, 89.0) * std::numbers::pi / 180.0);
  const std::size_t gap = static_cast<std::size_t>(params.z_gap_layers);
  const std::size_t interface_layers = static_cast<std::size_t>(params.interface_layers);

  // Per layer: what needs support, and the part as islands.
  std::vector<Paths> overhang(n);
  std::vector<std::vector<Island>> part(n);
  bool ok = for_layers(n, progress, [&](std::size_t i) {
    part[i] = boolean_islands(cl::ctUnion, slices[i], {});
    if (i == 0 || slices[i] == slices[i - 1]) return;  // prismatic layers are frequent
    const double d = std::min(layer_height_mm[i] * tan_angle, lw);
    overhang[i] = detect_overhang(slices[i], slices[i - 1], d, params.min_area_mm2);
  });
  if (!ok) return {};
  SupportLayers out;
  for (const Paths& o : overhang) out.overhang_area_mm2 += area_mm2(o);
  report(0.3);

  // A column piece, or a gap in one, smaller than a disc of a line's width never prints (the
  // final opening removes it): dropping it at once keeps the columns simple.
  const double fragment_mm2 = std::numbers::pi * 0.25 * lw * lw;

  if (params.build_plate_only) {
    // covered[j]: all that a column standing on the bed would meet up to layer j, the part
    // grown by the clearance (gaps in it too small to print are filled).
    std::vector<Paths> grown(n);
    ok = for_layers(n, progress, [&](std::size_t j) { grown[j] = offset(slices[j], params.xy_gap_mm); });
    if (!ok) return {};
    std::vector<Paths> covered(n);
    for (std::size_t j = 0; j < n; ++j) {
      if (cancelled()) return {};
      if (j > 0 && grown[j] == grown[j - 1]) {
        covered[j] = covered[j - 1];
        continue;
      }
      covered[j] = simplify(j == 0 ? union_(grown[0]) : union_(covered[j - 1], grown[j]), kTolMm);
      drop_small(covered[j], fragment_mm2);
    }
    ok = for_layers(n, progress, [&](std::size_t i) {
      if (i > 0 && !overhang[i].empty()) overhang[i] = difference(overhang[i], covered[i - 1]);
    });
    if (!ok) return {};
  }

  std::vector<std::vector<Island>> overhang_islands(n);
  ok = for_layers(n, progress, [&](std::size_t i) {
    if (!overhang[i].empty()) overhang_islands[i] = boolean_islands(cl::ctUnion, overhang[i], {});
  });
  if (!ok) return {};

  // Downward pass: a column stops for good where it meets the part itself. The clearance is
  // cut out per layer below, not here: a wall leaning out by less than the clearance per layer
  // would otherwise lose each new step to the clearance of the layer just under it.
  // lands[j]: a column met the part on layer j (then the layers above get the bottom z gap).
  std::vector<std::vector<Island>> column(n);
  std::vector<char> lands(n, 0);
  // A miter closing by lw reaches at most 3 lw beyond its input (the miter limit).
  const cl::cInt reach = to_units(4 * lw);
  std::vector<Island> down;
  std::size_t merges = 0;
  std::size_t next_id = 1;
  for (std::size_t j = n - 1; j-- > 0;) {
    if (cancelled()) return {};
    if (!overhang[j + 1].empty()) {
      // New overhang merges into the columns it comes near. Simplifying the union keeps the
      // vertex count (and every later operation) small; closing it, every fourth merge, keeps
      // a column one blob rather than a stack of crescents (a closing costs two offsets of the
      // whole column, and a union in between loses little). Only here: subtracting the part
      // cannot fragment a column in a way a closing would usefully repair. Taking every column
      // within `reach` of the new overhang, or of a column already taken, keeps them disjoint.
      std::vector<Box> near{box_of(overhang[j + 1])};
      std::vector<char> taken(down.size(), 0);
      for (bool grew = true; grew;) {
        grew = false;
        for (std::size_t k = 0; k < down.size(); ++k) {
          if (taken[k]) continue;
          if (std::none_of(near.begin(), near.end(),
                           [&](const Box& b) { return overlap(b, down[k].box, reach); }))
            continue;
          taken[k] = 1;
          near.push_back(down[k].box);
          grew = true;
        }
      }
      Paths merged = overhang[j + 1];
      std::vector<Island> rest;
      for (std::size_t k = 0; k < down.size(); ++k) {
        if (taken[k])
          append(merged, down[k].paths);
        else
          rest.push_back(std::move(down[k]));
      }
      const Paths joined = simplify(union_(merged), kTolMm);
      for (Island& island :
           ++merges % 4 == 0 ? closing_islands(joined, lw) : boolean_islands(cl::ctUnion, joined, {})) {
        island.id = next_id++;
        rest.push_back(std::move(island));
      }
      down = std::move(rest);
    }
    if (down.empty()) continue;
    if (!(overhang[j + 1].empty() && slices[j] == slices[j + 1])) {  // else already clear of it
      std::vector<Island> rest;
      double removed = 0;
      for (Island& island : down) {
        Paths clip;
        for (const Island& p : part[j])
          if (overlap(p.box, island.box)) append(clip, p.paths);
        if (clip.empty()) {
          rest.push_back(std::move(island));
          continue;
        }
        removed += area_mm2(island.paths);
        for (Island& piece : boolean_islands(cl::ctDifference, island.paths, clip)) {
          removed -= area_mm2(piece.paths);
          if (area_mm2(piece.paths[0]) < fragment_mm2) continue;
          drop_small(piece.paths, fragment_mm2);
          piece.id = next_id++;
          rest.push_back(std::move(piece));
        }
      }
      lands[j] = removed > kSpeckMm2;
      down = std::move(rest);
    }
    column[j] = down;
  }
  report(0.6);

  // Printed areas: the clearance and the z gaps cut out, smoothed, split into interface and
  // base. Part layers that cannot reach the column are left out of the cut: the column holds
  // the part of layer j+k only if an overhang of layers j+1..j+k fed it, and that of layer j-k
  // only if it landed on one of layers j-k..j-1.
  // A layer whose column and slice equal those of the layer below, neither cut by a neighbour
  // nor under a contact, prints what that layer prints (a support under a slab).
  std::vector<char> alone(n, 0);
  for (std::size_t j = 0; j < n; ++j) {
    bool a = true;
    for (std::size_t k = j + 1; k <= j + gap + std::max<std::size_t>(interface_layers, 1) && k < n; ++k)
      a = a && overhang[k].empty();
    for (std::size_t k = j; k-- > 0 && k + gap >= j;) a = a && lands[k] == 0;
    alone[j] = a;
  }
  const auto same_column = [&](std::size_t a, std::size_t b) {
    return std::equal(column[a].begin(), column[a].end(), column[b].begin(), column[b].end(),
                      [](const Island& x, const Island& y) { return x.id == y.id; });
  };
  std::vector<std::size_t> same_as(n);
  for (std::size_t j = 0; j < n; ++j) {
    const bool repeat =
        j > 0 && alone[j] && alone[j - 1] && slices[j] == slices[j - 1] && same_column(j, j - 1);
    same_as[j] = repeat ? same_as[j - 1] : j;
  }
  // Opened column islands per layer; an island the part does not reach is opened once, for
  // every layer it passes down untouched (a column standing free under a ledge).
  const auto near = [](const std::vector<Island>& from, const Box& box) {
    Paths met;
    for (const Island& i : from)
      if (overlap(i.box, box)) append(met, i.paths);
    return met;
  };
  std::vector<std::vector<Paths>> opened(n);
  std::vector<std::vector<char>> free_standing(n);
  ok = for_layers(n, progress, [&](std::size_t j) {
    if (column[j].empty() || same_as[j] != j) return;
    std::vector<Island> forbidden;
    for (const Island& p : part[j]) {
      Paths g = offset(p.paths, params.xy_gap_mm);
      const Box b = box_of(g);
      forbidden.push_back({std::move(g), b});
    }
    bool fed = false;
    for (std::size_t k = j + 1; k <= j + gap && k < n; ++k) {
      fed = fed || !overhang[k].empty();
      if (fed) forbidden.insert(forbidden.end(), part[k].begin(), part[k].end());
    }
    bool landed = false;
    for (std::size_t k = j; k-- > 0 && k + gap >= j;) {
      landed = landed || lands[k] != 0;
      if (landed) forbidden.insert(forbidden.end(), part[k].begin(), part[k].end());
    }
    opened[j].resize(column[j].size());
    free_standing[j].assign(column[j].size(), 0);
    for (std::size_t k = 0; k < column[j].size(); ++k) {
      const Island& island = column[j][k];
      // Clip paths may overlap: Clipper's non-zero rule treats them as their union.
      const Paths cut = near(forbidden, island.box);
      if (cut.empty())
        free_standing[j][k] = 1;
      else
        opened[j][k] = opening(difference(island.paths, cut), 0.5 * lw);
    }
  });
  if (!ok) return {};
  std::vector<const Island*> once;  // the free-standing islands, each id once, in layer order
  std::vector<std::size_t> slot_of(next_id, 0);
  for (std::size_t j = n; j-- > 0;)
    for (std::size_t k = 0; k < free_standing[j].size(); ++k)
      if (free_standing[j][k] && slot_of[column[j][k].id] == 0) {
        once.push_back(&column[j][k]);
        slot_of[column[j][k].id] = once.size();
      }
  std::vector<Paths> opened_once(once.size());
  ok = for_layers(once.size(), progress,
                  [&](std::size_t u) { opened_once[u] = opening(once[u]->paths, 0.5 * lw); });
  if (!ok) return {};

  out.base.assign(n, {});
  out.interface.assign(n, {});
  ok = for_layers(n, progress, [&](std::size_t j) {
    if (column[j].empty() || same_as[j] != j) return;
    std::vector<Island> contact;
    for (std::size_t k = j + 1 + gap; k <= j + gap + interface_layers && k < n; ++k)
      contact.insert(contact.end(), overhang_islands[k].begin(), overhang_islands[k].end());
    for (std::size_t k = 0; k < column[j].size(); ++k) {
      const Paths& area = free_standing[j][k] ? opened_once[slot_of[column[j][k].id] - 1] : opened[j][k];
      if (area.empty()) continue;
      const Paths top = near(contact, box_of(area));
      if (top.empty()) {
        append(out.base[j], area);
        continue;
      }
      Paths interface = intersection(area, top);
      Paths base = difference(area, top);
      drop_small(interface, fragment_mm2);
      drop_small(base, fragment_mm2);
      append(out.interface[j], interface);
      append(out.base[j], base);
    }
  });
  if (!ok) return {};
  for (std::size_t j = 0; j < n; ++j) {
    if (same_as[j] == j) continue;
    out.base[j] = out.base[same_as[j]];
    out.interface[j] = out.interface[same_as[j]];
  }
  report(1.0);
  return out;
}

}  // namespace moldcell::fabrication
