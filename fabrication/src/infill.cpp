#include "infill.hpp"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>

namespace moldcell::fabrication {
namespace {

using core::Vec2;

constexpr double kPi = 3.14159265358979323846;
constexpr double kTwoPi = 2 * kPi;
/// Gyroid scale: mm per radian of the surface's coordinates, per mm of spacing. The curve length
/// per unit area of the section at height z, in radians⁻¹, ranges over 0.3675..0.4811 (mean
/// 0.393; the maximum at the layers where the two families of curves touch), so 0.42 keeps the
/// length per area within 0.875..1.145 of 1 / spacing at every z (PrusaSlicer's 1 / 2.44 = 0.41).
constexpr double kGyroidScalePerSpacing = 0.42;
/// Refuse work that could only come from nonsense input (a spacing of nanometres).
constexpr double kMaxScanlines = 1e7;
/// Connected lines may be joined by up to this many spacings of boundary: line ends lie s / sin θ
/// apart along an edge at θ to the lines, so edges down to 19.5° from the lines connect (2 would
/// stop at 30°, the angle between 60° lines and a horizontal edge).
constexpr double kMaxConnectorSpacings = 3;
/// Chains beyond this count are ordered by a serpentine pass instead of nearest neighbour.
constexpr std::size_t kMaxGreedyChains = 3000;

/// A closed contour in mm with the arc length at each vertex (cum[i] at pts[i]; cum[n] = total).
struct Contour {
  std::vector<Vec2> pts;
  std::vector<double> cum;
  double total = 0;
};

std::vector<Contour> make_contours(const Paths& area) {
  std::vector<Contour> out;
  out.reserve(area.size());
  for (const Path& path : area) {
    if (path.size() < 3) continue;
    Contour c;
    const std::size_t n = path.size();
    c.pts.reserve(n);
    for (const auto& p : path) c.pts.push_back(to_vec(p));
    c.cum.resize(n + 1);
    c.cum[0] = 0;
    for (std::size_t i = 0; i < n; ++i) c.cum[i + 1] = c.cum[i] + norm(c.pts[(i + 1) % n] - c.pts[i]);
    c.total = c.cum[n];
    if (c.total > 0) out.push_back(std::move(c));
  }
  return out;
}

/// Arc position on contour c of the point at parameter t of edge i, in [0, total).
double arc_position(const Contour& c, std::size_t i, double t) {
  const double s = t >= 1 ? c.cum[i + 1] : c.cum[i] + t * (c.cum[i + 1] - c.cum[i]);
  return s >= c.total ? s - c.total : s;
}

/// An infill line before connection; each end knows where it lies on the boundary (contour -1:
/// unknown, never connected).
struct Piece {
  Polyline pts;
  int contour[2] = {-1, -1};
  double s[2] = {0, 0};
};

/// Line direction d and its normal n (the scan direction).
struct Frame {
  Vec2 d, n;
};

Frame frame_of(double angle_deg) {
  const double a = angle_deg * kPi / 180;
  const double c = std::cos(a), s = std::sin(a);
  return {{c, s}, {-s, c}};
}

/// A crossing of scanline k (v = offset + k × step) with a contour edge: u along the line, the
/// arc position on the contour, and the winding change when the scanline passes it in +u.
struct Hit {
  std::int64_t k;
  double u;
  int contour;
  double s;
  int wind;
};

double scan_v(double offset, std::int64_t k, double step) {
  return offset + static_cast<double>(k) * step;
}

/// Every crossing of the scanlines with the contours. An edge spans [min v, max v): a vertex on a
/// scanline belongs to the edge leaving it upwards / arriving from above, so it is counted once
/// where the contour passes through and twice (a zero-length chord) where it only touches.
void scan_hits(const std::vector<Contour>& cs, const Frame& f, double step, double offset,
               std::vector<Hit>& hits) {
  hits.clear();
  std::vector<double> us, vs;
  for (std::size_t ci = 0; ci < cs.size(); ++ci) {
    const Contour& c = cs[ci];
    const std::size_t n = c.pts.size();
    us.resize(n);
    vs.resize(n);
    for (std::size_t i = 0; i < n; ++i) {
      us[i] = dot(c.pts[i], f.d);
      vs[i] = dot(c.pts[i], f.n);
    }
    for (std::size_t i = 0; i < n; ++i) {
      const std::size_t j = (i + 1) % n;
      const double v0 = vs[i], v1 = vs[j];
      if (v0 == v1) continue;
      const double lo = std::min(v0, v1), hi = std::max(v0, v1);
      auto k = static_cast<std::int64_t>(std::ceil((lo - offset) / step));
      while (scan_v(offset, k, step) < lo) ++k;
      while (scan_v(offset, k - 1, step) >= lo) --k;
      const int wind = v1 < v0 ? 1 : -1;
      for (double v = scan_v(offset, k, step); v < hi; v = scan_v(offset, ++k, step)) {
        const double t = (v - v0) / (v1 - v0);
        hits.push_back({k, us[i] + t * (us[j] - us[i]), static_cast<int>(ci), arc_position(c, i, t), wind});
      }
    }
  }
  std::sort(hits.begin(), hits.end(), [](const Hit& a, const Hit& b) {
    if (a.k != b.k) return a.k < b.k;
    if (a.u != b.u) return a.u < b.u;
    if (a.contour != b.contour) return a.contour < b.contour;
    return a.s < b.s;
  });
}

/// Calls emit(a, b) for each chord [a.u, b.u] of a scanline where the winding number is non-zero.
template <class Emit>
void for_each_chord(const std::vector<Hit>& hits, Emit&& emit) {
  std::size_t i = 0;
  while (i < hits.size()) {
    std::size_t j = i;
    int w = 0;
    std::size_t start = i;
    for (; j < hits.size() && hits[j].k == hits[i].k; ++j) {
      const int before = w;
      w += hits[j].wind;
      if (before == 0 && w != 0) start = j;
      if (before != 0 && w == 0) emit(hits[start], hits[j]);
    }
    i = j;
  }
}

double scan_extent(const std::vector<Contour>& cs, const Vec2& n, double& lo, double& hi) {
  lo = std::numeric_limits<double>::infinity();
  hi = -lo;
  for (const auto& c : cs)
    for (const auto& p : c.pts) {
      const double v = dot(p, n);
      lo = std::min(lo, v);
      hi = std::max(hi, v);
    }
  return hi - lo;
}

/// World-anchored straight lines at `angle_deg`, spacing apart, clipped to the contours.
void add_lines(const std::vector<Contour>& cs, double angle_deg, double spacing, double min_len,
               std::vector<Hit>& hits, std::vector<Piece>& out) {
  const Frame f = frame_of(angle_deg);
  double lo, hi;
  if (scan_extent(cs, f.n, lo, hi) / spacing > kMaxScanlines) return;
  scan_hits(cs, f, spacing, 0, hits);
  for_each_chord(hits, [&](const Hit& a, const Hit& b) {
    if (b.u - a.u < min_len) return;
    const double v = scan_v(0, a.k, spacing);
    Piece p;
    p.pts = {f.d * a.u + f.n * v, f.d * b.u + f.n * v};
    p.contour[0] = a.contour;
    p.s[0] = a.s;
    p.contour[1] = b.contour;
    p.s[1] = b.s;
    out.push_back(std::move(p));
  });
}

/// Contour edges bucketed on a uniform grid, to find the edge a point lies on.
class EdgeGrid {
 public:
  EdgeGrid(const std::vector<Contour>& cs, double cell_mm) : cs_(cs) {
    min_ = {std::numeric_limits<double>::infinity(), std::numeric_limits<double>::infinity()};
    Vec2 max{-min_.x, -min_.y};
    for (const auto& c : cs)
      for (const auto& p : c.pts) {
        min_ = {std::min(min_.x, p.x), std::min(min_.y, p.y)};
        max = {std::max(max.x, p.x), std::max(max.y, p.y)};
      }
    cell_ = std::max({cell_mm, (max.x - min_.x) / 256, (max.y - min_.y) / 256, 1e-3});
    nx_ = static_cast<int>((max.x - min_.x) / cell_) + 1;
    ny_ = static_cast<int>((max.y - min_.y) / cell_) + 1;
    // Each edge is registered in the cells of its points at cell / 2 steps; a point on the edge
    // then has a registered sample within cell / 4, so in its own cell or a neighbour.
    std::vector<std::pair<int, Ref>> entries;
    for (std::size_t ci = 0; ci < cs.size(); ++ci) {
      const auto& pts = cs[ci].pts;
      for (std::size_t i = 0; i < pts.size(); ++i) {
        const Vec2 a = pts[i], b = pts[(i + 1) % pts.size()];
        const int steps = static_cast<int>(norm(b - a) / (cell_ / 2)) + 1;
        int last = -1;
        for (int k = 0; k <= steps; ++k) {
          const int id = cell_id(a + (b - a) * (static_cast<double>(k) / steps));
          if (id != last) entries.push_back({id, {static_cast<int>(ci), static_cast<int>(i)}});
          last = id;
        }
      }
    }
    start_.assign(static_cast<std::size_t>(nx_) * ny_ + 1, 0);
    for (const auto& e : entries) ++start_[e.first + 1];
    for (std::size_t i = 1; i < start_.size(); ++i) start_[i] += start_[i - 1];
    refs_.resize(entries.size());
    std::vector<int> fill(start_.begin(), start_.end() - 1);
    for (const auto& e : entries) refs_[fill[e.first]++] = e.second;
  }

  /// The contour and arc position of the boundary point nearest to p, if within tol_mm.
  bool locate(const Vec2& p, double tol_mm, int& contour, double& s) const {
    const int cx = std::clamp(static_cast<int>((p.x - min_.x) / cell_), 0, nx_ - 1);
    const int cy = std::clamp(static_cast<int>((p.y - min_.y) / cell_), 0, ny_ - 1);
    double best = tol_mm * tol_mm;
    bool found = false;
    for (int y = std::max(cy - 1, 0); y <= std::min(cy + 1, ny_ - 1); ++y)
      for (int x = std::max(cx - 1, 0); x <= std::min(cx + 1, nx_ - 1); ++x) {
        const int id = y * nx_ + x;
        for (int r = start_[id]; r < start_[id + 1]; ++r) {
          const Contour& c = cs_[refs_[r].contour];
          const std::size_t i = refs_[r].edge;
          const Vec2 a = c.pts[i], b = c.pts[(i + 1) % c.pts.size()];
          const Vec2 ab = b - a;
          const double l2 = dot(ab, ab);
          const double t = l2 > 0 ? std::clamp(dot(p - a, ab) / l2, 0.0, 1.0) : 0.0;
          const Vec2 q = a + ab * t - p;
          const double d2 = dot(q, q);
          if (d2 <= best) {
            best = d2;
            found = true;
            contour = refs_[r].contour;
            s = arc_position(c, i, t);
          }
        }
      }
    return found;
  }

 private:
  struct Ref {
    int contour;
    int edge;
  };
  int cell_id(const Vec2& p) const {
    const int x = std::clamp(static_cast<int>((p.x - min_.x) / cell_), 0, nx_ - 1);
    const int y = std::clamp(static_cast<int>((p.y - min_.y) / cell_), 0, ny_ - 1);
    return y * nx_ + x;
  }

  const std::vector<Contour>& cs_;
  Vec2 min_;
  double cell_ = 1;
  int nx_ = 1, ny_ = 1;
  std::vector<int> start_;
  std::vector<Ref> refs_;
};

/// The gyroid section sin x cos y + sin y cos z + sin z cos x = 0 at height z (radians), as a
/// graph: w = g(t) + 2πk, with (x, y) = (t, w) when `over_x`, else (w, t). Writing the
/// equation as a cos w + b sin w = c gives w = atan2(b, a) ± acos(c / √(a² + b²)); when
/// |sin z| ≤ |cos z| it is solvable for every x (|c| < √(a² + b²)), otherwise for every y, and
/// each sign is one smooth family of curves, 2π-periodic in t.
struct GyroidSection {
  double sz, cz;
  bool over_x;

  double operator()(double t, int sign) const {
    double a, b, c;
    if (over_x) {
      a = std::sin(t);
      b = cz;
      c = -sz * std::cos(t);
    } else {
      a = sz;
      b = std::cos(t);
      c = -std::sin(t) * cz;
    }
    // atan2 stays continuous while (a, b) avoids the negative a axis: b has a fixed sign when
    // over_x; otherwise a does, and a < 0 is turned around.
    const double phi = a < 0 && !over_x ? std::atan2(-b, -a) + kPi : std::atan2(b, a);
    const double r = std::clamp(c / std::hypot(a, b), -1.0, 1.0);
    return phi + sign * std::acos(r);
  }
};

/// Samples t in [0, 2π] of one period of a family, where chords deviate at most tol (radians)
/// or are already shorter than min_chord (radians).
void sample_period(const GyroidSection& g, int sign, double tol, double min_chord, std::vector<double>& ts,
                   std::vector<double>& ws) {
  ts.clear();
  ws.clear();
  constexpr int kInitial = 8;
  struct Span {
    double t0, w0, t1, w1;
    int depth;
  };
  std::vector<Span> stack;
  ts.push_back(0);
  ws.push_back(g(0, sign));
  for (int i = kInitial; i > 0; --i) {
    const double t0 = kTwoPi * (i - 1) / kInitial, t1 = kTwoPi * i / kInitial;
    stack.push_back({t0, g(t0, sign), t1, g(t1, sign), 0});
  }
  while (!stack.empty()) {
    const Span sp = stack.back();
    stack.pop_back();
    const double tm = 0.5 * (sp.t0 + sp.t1), wm = g(tm, sign);
    const double dt = sp.t1 - sp.t0, dw = sp.w1 - sp.w0;
    const double chord = std::hypot(dt, dw);
    const double dev = std::abs(dt * (wm - sp.w0) - dw * (tm - sp.t0)) / chord;
    if (dev > tol && chord > min_chord && sp.depth < 12) {
      stack.push_back({tm, wm, sp.t1, sp.w1, sp.depth + 1});
      stack.push_back({sp.t0, sp.w0, tm, wm, sp.depth + 1});
    } else {
      ts.push_back(sp.t1);
      ws.push_back(sp.w1);
    }
  }
}

void add_gyroid(const Paths& area, const std::vector<Contour>& cs, const InfillParams& params, double min_len,
                std::vector<Piece>& out) {
  const double scale = kGyroidScalePerSpacing * params.spacing_mm;  // mm per radian
  double xlo = std::numeric_limits<double>::infinity(), ylo = xlo, xhi = -xlo, yhi = -xlo;
  for (const auto& c : cs)
    for (const auto& p : c.pts) {
      xlo = std::min(xlo, p.x);
      xhi = std::max(xhi, p.x);
      ylo = std::min(ylo, p.y);
      yhi = std::max(yhi, p.y);
    }
  if ((xhi - xlo) / scale * (yhi - ylo) / scale > kMaxScanlines * 10) return;
  const double zu = params.z_mm / scale;
  const GyroidSection g{std::sin(zu), std::cos(zu), std::abs(std::sin(zu)) <= std::abs(std::cos(zu))};
  // The bbox in radians with a margin so every curve starts and ends outside the area.
  const double margin = 0.1;
  const double tlo = (g.over_x ? xlo : ylo) / scale - margin, thi = (g.over_x ? xhi : yhi) / scale + margin;
  const double wlo = (g.over_x ? ylo : xlo) / scale - margin, whi = (g.over_x ? yhi : xhi) / scale + margin;
  // Chords deviate at most width / 16 from the curve, but are not split below width / 4.
  const double tol = params.line_width_mm / 16 / scale, min_chord = params.line_width_mm / 4 / scale;

  Paths curves;
  std::vector<double> ts, ws;
  for (const int sign : {1, -1}) {
    sample_period(g, sign, tol, min_chord, ts, ws);
    const double gmin = *std::min_element(ws.begin(), ws.end());
    const double gmax = *std::max_element(ws.begin(), ws.end());
    const auto k0 = static_cast<std::int64_t>(std::floor((wlo - gmax) / kTwoPi));
    const auto k1 = static_cast<std::int64_t>(std::ceil((whi - gmin) / kTwoPi));
    const auto m0 = static_cast<std::int64_t>(std::floor(tlo / kTwoPi));
    const auto m1 = static_cast<std::int64_t>(std::floor(thi / kTwoPi));
    for (std::int64_t k = k0; k <= k1; ++k) {
      // The samples of periods m0..m1 from the last one before tlo to the first one after thi.
      Path curve;
      const double shift = kTwoPi * static_cast<double>(k);
      cl::IntPoint before;
      bool have_before = false, done = false;
      for (std::int64_t m = m0; m <= m1 + 1 && !done; ++m) {
        const double base = kTwoPi * static_cast<double>(m);
        for (std::size_t i = m == m0 ? 0 : 1; i < ts.size(); ++i) {
          const double t = base + ts[i], w = ws[i] + shift;
          const cl::IntPoint q = g.over_x ? cl::IntPoint{to_units(t * scale), to_units(w * scale)}
                                          : cl::IntPoint{to_units(w * scale), to_units(t * scale)};
          if (t < tlo) {
            before = q;
            have_before = true;
            continue;
          }
          if (curve.empty() && have_before) curve.push_back(before);
          curve.push_back(q);
          if (t > thi) {
            done = true;
            break;
          }
        }
      }
      if (curve.size() >= 2) curves.push_back(std::move(curve));
    }
  }

  cl::Clipper clipper;
  clipper.AddPaths(curves, cl::ptSubject, false);
  clipper.AddPaths(area, cl::ptClip, true);
  cl::PolyTree tree;
  clipper.Execute(cl::ctIntersection, tree, cl::pftNonZero, cl::pftNonZero);
  Paths open;
  cl::OpenPathsFromPolyTree(tree, open);

  const EdgeGrid grid(cs, params.spacing_mm);
  for (const Path& path : open) {
    if (path.size() < 2) continue;
    Piece p;
    p.pts.reserve(path.size());
    for (const auto& q : path) p.pts.push_back(to_vec(q));
    if (length_mm(p.pts) < min_len) continue;
    for (int side = 0; side < 2; ++side) {
      const Vec2& e = side == 0 ? p.pts.front() : p.pts.back();
      if (!grid.locate(e, 1e-3, p.contour[side], p.s[side])) p.contour[side] = -1;
    }
    out.push_back(std::move(p));
  }
}

/// Appends the vertices of contour c strictly between arc positions a and b, walking forward
/// (the contour's direction) or backward.
void append_boundary(const Contour& c, double a, double b, bool forward, Polyline& out) {
  const std::size_t n = c.pts.size();
  const auto cum_begin = c.cum.begin(), cum_end = c.cum.begin() + static_cast<std::ptrdiff_t>(n);
  if (forward) {
    auto j = static_cast<std::size_t>(std::upper_bound(cum_begin, cum_end, a) - cum_begin);
    if (b >= a) {
      for (; j < n && c.cum[j] < b; ++j) out.push_back(c.pts[j]);
    } else {
      for (; j < n; ++j) out.push_back(c.pts[j]);
      for (j = 0; j < n && c.cum[j] < b; ++j) out.push_back(c.pts[j]);
    }
  } else {
    auto j = std::lower_bound(cum_begin, cum_end, a) - cum_begin - 1;
    if (b <= a) {
      for (; j >= 0 && c.cum[j] > b; --j) out.push_back(c.pts[j]);
    } else {
      for (; j >= 0; --j) out.push_back(c.pts[j]);
      for (j = static_cast<std::ptrdiff_t>(n) - 1; j >= 0 && c.cum[j] > b; --j) out.push_back(c.pts[j]);
    }
  }
}

void append_point(Polyline& out, const Vec2& p) {
  if (out.empty() || std::abs(out.back().x - p.x) > 1e-7 || std::abs(out.back().y - p.y) > 1e-7)
    out.push_back(p);
}

/// Joins pieces into chains: a piece's exit end is linked to the nearer of its two neighbouring
/// line ends along its contour (if that belongs to an unused piece and lies within max_len), the
/// connector being the contour between them. Consecutive line ends along a contour have no other
/// line end between them, so no connector meets a line.
std::vector<Polyline> connect_pieces(const std::vector<Piece>& pieces, const std::vector<Contour>& cs,
                                     double max_len) {
  const std::size_t np = pieces.size();
  const auto end_contour = [&](int e) { return pieces[e / 2].contour[e % 2]; };
  const auto end_s = [&](int e) { return pieces[e / 2].s[e % 2]; };
  std::vector<std::vector<int>> per(cs.size());
  for (std::size_t e = 0; e < 2 * np; ++e)
    if (const int c = end_contour(static_cast<int>(e)); c >= 0) per[c].push_back(static_cast<int>(e));
  std::vector<int> next(2 * np, -1), prev(2 * np, -1);
  for (auto& list : per) {
    std::sort(list.begin(), list.end(), [&](int a, int b) {
      const double sa = end_s(a), sb = end_s(b);
      return sa != sb ? sa < sb : a < b;
    });
    const std::size_t m = list.size();
    if (m < 2) continue;
    for (std::size_t i = 0; i < m; ++i) {
      next[list[i]] = list[(i + 1) % m];
      prev[list[i]] = list[(i + m - 1) % m];
    }
  }

  std::vector<char> used(np, 0);
  struct Link {
    int to = -1;
    bool forward = true;
  };
  const auto best_link = [&](int e) {
    Link best;
    double best_d = max_len;
    const int c = end_contour(e);
    if (c < 0) return best;
    const double total = cs[c].total;
    const auto wrap = [&](double d) { return d < 0 ? d + total : d; };
    if (const int o = next[e]; o >= 0 && o / 2 != e / 2 && !used[o / 2]) {
      if (const double d = wrap(end_s(o) - end_s(e)); d <= best_d) best = {o, true}, best_d = d;
    }
    if (const int o = prev[e]; o >= 0 && o / 2 != e / 2 && !used[o / 2]) {
      if (const double d = wrap(end_s(e) - end_s(o)); d < best_d || (best.to < 0 && d <= best_d))
        best = {o, false}, best_d = d;
    }
    return best;
  };

  struct Elem {
    int piece;
    bool reversed;
    bool forward_to_next;
  };
  std::vector<Polyline> chains;
  std::vector<Elem> front, back;
  for (std::size_t p0 = 0; p0 < np; ++p0) {
    if (used[p0]) continue;
    used[p0] = 1;
    front.clear();
    back.clear();
    front.push_back({static_cast<int>(p0), false, true});
    for (int exit = static_cast<int>(2 * p0 + 1);;) {
      const Link l = best_link(exit);
      if (l.to < 0) break;
      front.back().forward_to_next = l.forward;
      used[l.to / 2] = 1;
      front.push_back({l.to / 2, l.to % 2 == 1, true});
      exit = l.to ^ 1;
    }
    for (int entry = static_cast<int>(2 * p0);;) {
      const Link l = best_link(entry);
      if (l.to < 0) break;
      used[l.to / 2] = 1;
      back.push_back({l.to / 2, l.to % 2 == 0, !l.forward});
      entry = l.to ^ 1;
    }
    std::reverse(back.begin(), back.end());
    back.insert(back.end(), front.begin(), front.end());

    Polyline out;
    for (std::size_t i = 0; i < back.size(); ++i) {
      const Elem& el = back[i];
      const Piece& p = pieces[el.piece];
      if (el.reversed)
        for (auto it = p.pts.rbegin(); it != p.pts.rend(); ++it) append_point(out, *it);
      else
        for (const auto& q : p.pts) append_point(out, q);
      if (i + 1 == back.size()) break;
      const int exit = 2 * el.piece + (el.reversed ? 0 : 1);
      const int entry = 2 * back[i + 1].piece + (back[i + 1].reversed ? 1 : 0);
      append_boundary(cs[end_contour(exit)], end_s(exit), end_s(entry), el.forward_to_next, out);
    }
    if (out.size() >= 2) chains.push_back(std::move(out));
  }
  return chains;
}

/// Greedy nearest-neighbour order (each chain may be reversed), from the first chain's start.
std::vector<Polyline> order_for_printing(std::vector<Polyline> chains) {
  if (chains.size() < 2) return chains;
  const auto d2 = [](const Vec2& a, const Vec2& b) { return dot(a - b, a - b); };
  std::vector<Polyline> out;
  out.reserve(chains.size());
  if (chains.size() > kMaxGreedyChains) {
    for (auto& c : chains) {
      if (!out.empty() && d2(out.back().back(), c.back()) < d2(out.back().back(), c.front()))
        std::reverse(c.begin(), c.end());
      out.push_back(std::move(c));
    }
    return out;
  }
  std::vector<char> done(chains.size(), 0);
  std::size_t current = 0;
  for (;;) {
    done[current] = 1;
    out.push_back(std::move(chains[current]));
    const Vec2 at = out.back().back();
    double best = std::numeric_limits<double>::infinity();
    std::size_t best_i = chains.size();
    bool best_rev = false;
    for (std::size_t i = 0; i < chains.size(); ++i) {
      if (done[i]) continue;
      if (const double d = d2(at, chains[i].front()); d < best) best = d, best_i = i, best_rev = false;
      if (const double d = d2(at, chains[i].back()); d < best) best = d, best_i = i, best_rev = true;
    }
    if (best_i == chains.size()) break;
    if (best_rev) std::reverse(chains[best_i].begin(), chains[best_i].end());
    current = best_i;
  }
  return out;
}

double normalized_deg(double a) {
  a = std::fmod(a, 180.0);
  if (a < 0) a += 180;
  return a >= 180 ? a - 180 : a;
}

}  // namespace

std::optional<InfillPattern> parse_infill_pattern(std::string_view name) {
  if (name == "rectilinear") return InfillPattern::Rectilinear;
  if (name == "grid") return InfillPattern::Grid;
  if (name == "gyroid") return InfillPattern::Gyroid;
  return std::nullopt;
}

std::vector<Polyline> fill_area(const Paths& area, const InfillParams& params) {
  const auto positive = [](double v) { return std::isfinite(v) && v > 0; };
  if (!positive(params.spacing_mm) || !positive(params.line_width_mm) || !std::isfinite(params.angle_deg) ||
      !std::isfinite(params.z_mm) || !std::isfinite(params.min_length_mm))
    return {};
  const std::vector<Contour> cs = make_contours(area);
  if (cs.empty()) return {};
  const double min_len = params.min_length_mm > 0 ? params.min_length_mm : params.line_width_mm;

  std::vector<Piece> pieces;
  std::vector<Hit> hits;
  switch (params.pattern) {
    case InfillPattern::Rectilinear:
      add_lines(cs, params.angle_deg, params.spacing_mm, min_len, hits, pieces);
      break;
    case InfillPattern::Grid:
      add_lines(cs, params.angle_deg, params.spacing_mm, min_len, hits, pieces);
      add_lines(cs, params.angle_deg + 90, params.spacing_mm, min_len, hits, pieces);
      break;
    case InfillPattern::Gyroid:
      add_gyroid(area, cs, params, min_len, pieces);
      break;
  }
  if (pieces.empty()) return {};

  std::vector<Polyline> chains;
  if (params.connect) {
    chains = connect_pieces(pieces, cs, kMaxConnectorSpacings * params.spacing_mm);
  } else {
    chains.reserve(pieces.size());
    for (auto& p : pieces) chains.push_back(std::move(p.pts));
  }
  return order_for_printing(std::move(chains));
}

double bridge_angle_deg(const Paths& bridge, const Paths& anchors) {
  const std::vector<Contour> cs = make_contours(bridge);
  if (cs.empty()) return 0;
  constexpr double kBeyond = 0.3, kBefore = 0.05, kChords = 64;

  // Only the anchors near the bridge matter; clipping them keeps contains() cheap.
  cl::cInt x0 = std::numeric_limits<cl::cInt>::max(), y0 = x0, x1 = std::numeric_limits<cl::cInt>::min(),
           y1 = x1;
  for (const auto& path : bridge)
    for (const auto& q : path) {
      x0 = std::min(x0, q.X);
      x1 = std::max(x1, q.X);
      y0 = std::min(y0, q.Y);
      y1 = std::max(y1, q.Y);
    }
  const cl::cInt pad = to_units(1.0);
  const Path box{{x0 - pad, y0 - pad}, {x1 + pad, y0 - pad}, {x1 + pad, y1 + pad}, {x0 - pad, y1 + pad}};
  const Paths near = intersection(anchors, Paths{box});

  std::vector<double> candidates;
  for (int a = 0; a < 180; a += 5) candidates.push_back(a);
  struct Edge {
    double len, deg;
  };
  std::vector<Edge> edges;
  for (const auto& c : cs)
    for (std::size_t i = 0; i < c.pts.size(); ++i) {
      const Vec2 e = c.pts[(i + 1) % c.pts.size()] - c.pts[i];
      edges.push_back({norm(e), std::atan2(e.y, e.x) * 180 / kPi});
    }
  const std::size_t top = std::min<std::size_t>(4, edges.size());
  std::partial_sort(edges.begin(), edges.begin() + static_cast<std::ptrdiff_t>(top), edges.end(),
                    [](const Edge& a, const Edge& b) { return a.len > b.len; });
  for (std::size_t i = 0; i < top; ++i) {
    candidates.push_back(normalized_deg(edges[i].deg));
    candidates.push_back(normalized_deg(edges[i].deg + 90));
  }

  // Ties go to the shortest longest strand, then to the shortest mean. (The mean alone, area over
  // width, is smallest along the widest direction: across a slot's diagonal, not its width.)
  double best_deg = 0, best_score = -1, best_max = std::numeric_limits<double>::infinity(),
         best_mean = best_max;
  std::vector<Hit> hits;
  for (const double deg : candidates) {
    const Frame f = frame_of(deg);
    double lo, hi;
    const double extent = scan_extent(cs, f.n, lo, hi);
    if (!(extent > 0)) continue;
    const double step = extent / kChords;
    scan_hits(cs, f, step, lo + 0.5 * step, hits);
    double total = 0, anchored = 0, longest = 0;
    int count = 0;
    for_each_chord(hits, [&](const Hit& a, const Hit& b) {
      const double len = b.u - a.u;
      if (len <= 1e-6) return;
      const double v = scan_v(lo + 0.5 * step, a.k, step);
      const Vec2 p0 = f.d * a.u + f.n * v, p1 = f.d * b.u + f.n * v;
      const bool end0 = contains(near, p0 - f.d * kBeyond) || contains(near, p0 + f.d * kBefore);
      const bool end1 = contains(near, p1 + f.d * kBeyond) || contains(near, p1 - f.d * kBefore);
      total += len;
      longest = std::max(longest, len);
      ++count;
      if (end0 && end1) anchored += len;
    });
    if (count == 0) continue;
    const double score = anchored / total, mean = total / count;
    const bool tie = std::abs(score - best_score) <= 1e-6;
    const bool shorter = longest < best_max * (1 - 1e-6) ||
                         (longest <= best_max * (1 + 1e-6) && mean < best_mean * (1 - 1e-9));
    if (score > best_score + 1e-6 || (tie && shorter)) {
      best_score = score;
      best_max = longest;
      best_mean = mean;
      best_deg = deg;
    }
  }
  return normalized_deg(best_deg);
}

}  // namespace moldcell::fabrication
