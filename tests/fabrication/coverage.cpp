#include "coverage.hpp"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>

namespace moldcell::test {
namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();
constexpr std::size_t kMaxPixels = 100'000'000;
constexpr int kMaxSide = 60'000;  // keeps column distances within std::uint16_t

struct Grid {
  double x0 = 0, y0 = 0, pixel = 1;
  int nx = 0, ny = 0;

  double cx(int i) const { return x0 + (i + 0.5) * pixel; }
  double cy(int j) const { return y0 + (j + 0.5) * pixel; }
  /// Pixels whose centre lies in [lo, hi] along x: [first, last] (empty when first > last).
  void x_range(double lo, double hi, int& first, int& last) const {
    first = std::max(0, static_cast<int>(std::ceil((lo - x0) / pixel - 0.5)));
    last = std::min(nx - 1, static_cast<int>(std::floor((hi - x0) / pixel - 0.5)));
  }
  void y_range(double lo, double hi, int& first, int& last) const {
    first = std::max(0, static_cast<int>(std::ceil((lo - y0) / pixel - 0.5)));
    last = std::min(ny - 1, static_cast<int>(std::floor((hi - y0) / pixel - 0.5)));
  }
  std::size_t size() const { return static_cast<std::size_t>(nx) * static_cast<std::size_t>(ny); }
};

/// Nonzero-winding fill of the oriented edges: a pixel is inside when the winding number at its
/// centre is not 0. Crossings use the half-open rule min(y) <= yc < max(y), so an edge end on a
/// scan line is counted once, by exactly one of the two edges meeting there.
void fill_section(const std::vector<SectionEdge>& edges, const Grid& grid, std::vector<std::uint8_t>& out) {
  struct Crossing {
    double x;
    int winding;
  };
  // Bucket the crossings per row (counting pass, then filling pass: one flat array).
  std::vector<std::uint32_t> start(static_cast<std::size_t>(grid.ny) + 1, 0);
  auto for_rows = [&](const SectionEdge& e, auto&& fn) {
    const double lo = std::min(e.a.y, e.b.y), hi = std::max(e.a.y, e.b.y);
    int j0, j1;
    grid.y_range(lo, hi, j0, j1);
    for (int j = std::max(0, j0 - 1); j <= std::min(grid.ny - 1, j1 + 1); ++j) {
      const double yc = grid.cy(j);
      if ((e.a.y <= yc) == (e.b.y <= yc)) continue;
      fn(j, yc);
    }
  };
  for (const SectionEdge& e : edges)
    for_rows(e, [&](int j, double) { ++start[static_cast<std::size_t>(j) + 1]; });
  for (int j = 0; j < grid.ny; ++j)
    start[static_cast<std::size_t>(j) + 1] += start[static_cast<std::size_t>(j)];
  std::vector<Crossing> crossings(start.back());
  std::vector<std::uint32_t> fill(start.begin(), start.end() - 1);
  for (const SectionEdge& e : edges)
    for_rows(e, [&](int j, double yc) {
      const double t = (yc - e.a.y) / (e.b.y - e.a.y);
      crossings[fill[static_cast<std::size_t>(j)]++] = {e.a.x + t * (e.b.x - e.a.x), e.b.y > e.a.y ? 1 : -1};
    });
  for (int j = 0; j < grid.ny; ++j) {
    auto* b = crossings.data() + start[static_cast<std::size_t>(j)];
    auto* en = crossings.data() + start[static_cast<std::size_t>(j) + 1];
    std::sort(b, en, [](const Crossing& p, const Crossing& q) { return p.x < q.x; });
    int winding = 0;
    std::uint8_t* row = out.data() + static_cast<std::size_t>(j) * grid.nx;
    for (auto* c = b; c != en; ++c) {
      const int before = winding;
      winding += c->winding;
      if (before != 0 && c != b) {
        int i0, i1;
        // Pixels with centre in [prev.x, c.x): the span closes just before c.x.
        grid.x_range((c - 1)->x, c->x, i0, i1);
        if (i1 >= 0 && i1 < grid.nx && grid.cx(i1) >= c->x) --i1;
        for (int i = i0; i <= i1; ++i) row[i] = 1;
      }
    }
  }
}

/// Marks the pixels whose centre lies within r of the segment p–q.
void fill_capsule(core::Vec2 p, core::Vec2 q, double r, const Grid& grid, std::vector<std::uint8_t>& out) {
  if (!(r > 0)) return;
  const core::Vec2 d = q - p;
  const double len = norm(d);
  int j0, j1;
  grid.y_range(std::min(p.y, q.y) - r, std::max(p.y, q.y) + r, j0, j1);
  const core::Vec2 u = len > 0 ? d * (1.0 / len) : core::Vec2{1, 0};
  for (int j = j0; j <= j1; ++j) {
    const double yc = grid.cy(j);
    double lo = kInf, hi = -kInf;
    auto disc = [&](core::Vec2 c) {
      const double dy = yc - c.y;
      if (std::abs(dy) > r) return;
      const double h = std::sqrt(r * r - dy * dy);
      lo = std::min(lo, c.x - h);
      hi = std::max(hi, c.x + h);
    };
    disc(p);
    disc(q);
    if (len > 0) {
      // x' = x - p.x; t = x' u.x + dy u.y in [0, len], s = -x' u.y + dy u.x in [-r, r].
      const double dy = yc - p.y;
      double a = -kInf, b = kInf;
      bool empty = false;
      auto clamp = [&](double coef, double off, double vlo, double vhi) {
        if (std::abs(coef) < 1e-15) {
          if (off < vlo || off > vhi) empty = true;
          return;
        }
        double l = (vlo - off) / coef, h = (vhi - off) / coef;
        if (l > h) std::swap(l, h);
        a = std::max(a, l);
        b = std::min(b, h);
      };
      clamp(u.x, dy * u.y, 0, len);
      clamp(-u.y, dy * u.x, -r, r);
      if (!empty && a <= b) {
        lo = std::min(lo, p.x + a);
        hi = std::max(hi, p.x + b);
      }
    }
    if (lo > hi) continue;
    int i0, i1;
    grid.x_range(lo, hi, i0, i1);
    std::uint8_t* row = out.data() + static_cast<std::size_t>(j) * grid.nx;
    for (int i = i0; i <= i1; ++i) row[i] = 1;
  }
}

/// Exact squared Euclidean distance (in pixels²) from pixel centres to the nearest pixel with
/// feat != 0, computed where asked. A column pass gives each pixel its vertical distance g to
/// the nearest feature in its column; then d²(i) = min over columns k of (i - k)² + g(k)².
/// row_fn(j, d2) is called per row with d2(i) computing that minimum lazily: by a window search
/// outwards from i, which may stop once (i - k)² exceeds the best so far (exact, and quick
/// where features are near: the common case), or, when the window passes kWindow pixels, by
/// the lower envelope of parabolas over the whole row (Felzenszwalb & Huttenlocher 2012),
/// computed once for that row. There must be at least one feature.
template <class RowFn>
void distance_transform(const std::vector<std::uint8_t>& feat, const Grid& grid, RowFn&& row_fn) {
  const int nx = grid.nx, ny = grid.ny;
  constexpr std::uint16_t kFar = 0xFFFF;
  constexpr int kWindow = 96;
  std::vector<std::uint16_t> g(grid.size());
  for (int i = 0; i < nx; ++i) g[static_cast<std::size_t>(i)] = feat[static_cast<std::size_t>(i)] ? 0 : kFar;
  for (int j = 1; j < ny; ++j) {
    const std::size_t o = static_cast<std::size_t>(j) * nx, po = o - nx;
    for (int i = 0; i < nx; ++i)
      g[o + i] = feat[o + i] ? 0 : (g[po + i] == kFar ? kFar : static_cast<std::uint16_t>(g[po + i] + 1));
  }
  for (int j = ny - 2; j >= 0; --j) {
    const std::size_t o = static_cast<std::size_t>(j) * nx, no = o + nx;
    for (int i = 0; i < nx; ++i)
      if (g[no + i] != kFar && g[no + i] + 1 < g[o + i]) g[o + i] = static_cast<std::uint16_t>(g[no + i] + 1);
  }
  std::vector<double> f(static_cast<std::size_t>(nx)), d(static_cast<std::size_t>(nx)),
      z(static_cast<std::size_t>(nx) + 1);
  std::vector<int> v(static_cast<std::size_t>(nx));
  for (int j = 0; j < ny; ++j) {
    const std::uint16_t* gr = g.data() + static_cast<std::size_t>(j) * nx;
    bool full = false;
    auto envelope = [&]() {
      for (int i = 0; i < nx; ++i) f[i] = gr[i] == kFar ? 1e20 : static_cast<double>(gr[i]) * gr[i];
      int k = 0;
      v[0] = 0;
      z[0] = -kInf;
      z[1] = kInf;
      for (int q = 1; q < nx; ++q) {
        auto meet = [&](int p) {  // where the parabolas of q and p intersect
          return ((f[q] + static_cast<double>(q) * q) - (f[p] + static_cast<double>(p) * p)) /
                 (2.0 * (q - p));
        };
        double s = meet(v[k]);
        while (s <= z[k]) {  // z[0] = -inf ends the loop
          --k;
          s = meet(v[k]);
        }
        ++k;
        v[k] = q;
        z[k] = s;
        z[k + 1] = kInf;
      }
      k = 0;
      for (int q = 0; q < nx; ++q) {
        while (z[k + 1] < q) ++k;
        const double dq = q - v[k];
        d[q] = dq * dq + f[v[k]];
      }
      full = true;
    };
    auto d2 = [&](int i) -> double {
      if (full) return d[i];
      if (gr[i] == 0) return 0;
      double best = gr[i] == kFar ? kInf : static_cast<double>(gr[i]) * gr[i];
      for (int dx = 1;; ++dx) {
        const double dx2 = static_cast<double>(dx) * dx;
        if (dx2 >= best) return best;
        if (i - dx < 0 && i + dx >= nx) return best;
        if (dx > kWindow) {
          envelope();
          return d[i];
        }
        if (i - dx >= 0 && gr[i - dx] != kFar)
          best = std::min(best, dx2 + static_cast<double>(gr[i - dx]) * gr[i - dx]);
        if (i + dx < nx && gr[i + dx] != kFar)
          best = std::min(best, dx2 + static_cast<double>(gr[i + dx]) * gr[i + dx]);
      }
    };
    row_fn(j, d2);
  }
}

}  // namespace

std::vector<SectionEdge> cross_section(const core::Mesh& mesh, double z_mm) {
  std::vector<SectionEdge> out;
  const auto& V = mesh.vertices;
  for (const core::Triangle& t : mesh.triangles) {
    bool above[3];
    for (int k = 0; k < 3; ++k) above[k] = V[t[k]].z >= z_mm;
    if (above[0] == above[1] && above[1] == above[2]) continue;
    // The isolated vertex k (its class differs from the other two).
    const int k = above[0] == above[1] ? 2 : (above[0] == above[2] ? 1 : 0);
    const std::uint32_t ik = t[k], i1 = t[(k + 1) % 3], i2 = t[(k + 2) % 3];
    // Intersection on an edge, computed from the lower vertex index first so that the two
    // triangles sharing the edge get bit-identical points.
    auto cut = [&](std::uint32_t ia, std::uint32_t ib) {
      if (ia > ib) std::swap(ia, ib);
      const core::Vec3& a = V[ia];
      const core::Vec3& b = V[ib];
      const double s = (z_mm - a.z) / (b.z - a.z);
      return core::Vec2{a.x + s * (b.x - a.x), a.y + s * (b.y - a.y)};
    };
    const core::Vec2 p = cut(ik, i1), q = cut(ik, i2);
    if (p == q) continue;
    // For a counter-clockwise (outward) triangle whose isolated vertex is above, p -> q keeps
    // the solid on the left; below, the other way round.
    out.push_back(above[k] ? SectionEdge{p, q} : SectionEdge{q, p});
  }
  return out;
}

double section_area_mm2(const std::vector<SectionEdge>& edges) {
  double a = 0;
  for (const SectionEdge& e : edges) a += cross(e.a, e.b);
  return 0.5 * a;
}

CoverageReport layer_coverage(const core::Mesh& mesh, double z_mm, const std::vector<Segment>& segments,
                              double default_width_mm, double pixel_mm, double tolerance_mm) {
  return layer_coverage(cross_section(mesh, z_mm), segments, default_width_mm, pixel_mm, tolerance_mm);
}

CoverageReport layer_coverage(const std::vector<SectionEdge>& section, const std::vector<Segment>& segments,
                              double default_width_mm, double pixel_mm, double tolerance_mm) {
  CoverageReport rep;
  const double tol = std::max(0.0, tolerance_mm);
  auto radius = [&](const Segment& s) { return 0.5 * (s.width_mm > 0 ? s.width_mm : default_width_mm); };
  double minx = kInf, miny = kInf, maxx = -kInf, maxy = -kInf;
  for (const SectionEdge& e : section)
    for (const core::Vec2& p : {e.a, e.b}) {
      minx = std::min(minx, p.x), maxx = std::max(maxx, p.x);
      miny = std::min(miny, p.y), maxy = std::max(maxy, p.y);
    }
  for (const Segment& s : segments) {
    const double r = radius(s);
    minx = std::min({minx, s.x0 - r, s.x1 - r}), maxx = std::max({maxx, s.x0 + r, s.x1 + r});
    miny = std::min({miny, s.y0 - r, s.y1 - r}), maxy = std::max({maxy, s.y0 + r, s.y1 + r});
  }
  double pixel = pixel_mm > 0 ? pixel_mm : 0.05;
  rep.pixel_mm = pixel;
  if (!(minx <= maxx) || !std::isfinite(maxx - minx) || !std::isfinite(maxy - miny)) return rep;

  Grid grid;
  for (;;) {
    const double pad = tol + 2 * pixel;
    grid.pixel = pixel;
    grid.x0 = minx - pad;
    grid.y0 = miny - pad;
    const double w = maxx - minx + 2 * pad, h = maxy - miny + 2 * pad;
    const double n = std::ceil(w / pixel) * std::ceil(h / pixel);
    if (n <= static_cast<double>(kMaxPixels) && w / pixel <= kMaxSide && h / pixel <= kMaxSide) {
      grid.nx = static_cast<int>(std::ceil(w / pixel));
      grid.ny = static_cast<int>(std::ceil(h / pixel));
      break;
    }
    pixel *= std::max(
        {1.01, std::sqrt(n / static_cast<double>(kMaxPixels)), w / pixel / kMaxSide, h / pixel / kMaxSide});
  }
  rep.pixel_mm = pixel;

  std::vector<std::uint8_t> in_section(grid.size(), 0), in_path(grid.size(), 0);
  fill_section(section, grid, in_section);
  for (const Segment& s : segments) fill_capsule({s.x0, s.y0}, {s.x1, s.y1}, radius(s), grid, in_path);

  std::size_t n_section = 0, n_path = 0, n_covered = 0;
  for (std::size_t i = 0; i < grid.size(); ++i) {
    n_section += in_section[i];
    n_path += in_path[i];
    n_covered += in_section[i] & in_path[i];
  }
  const double px2 = pixel * pixel;
  rep.section_area_mm2 = static_cast<double>(n_section) * px2;
  rep.toolpath_area_mm2 = static_cast<double>(n_path) * px2;
  rep.covered_area_mm2 = static_cast<double>(n_covered) * px2;
  const double tol_px2 = (tol / pixel) * (tol / pixel) + 1e-9;

  if (n_section > 0) {
    if (n_path == 0) {
      rep.uncovered_area_mm2 = rep.section_area_mm2;
      rep.max_uncovered_distance_mm = rep.max_section_distance_mm = kInf;
    } else {
      std::size_t n_uncovered = 0;
      double max_d2 = 0;
      distance_transform(in_path, grid, [&](int j, auto&& d2) {
        const std::uint8_t* row = in_section.data() + static_cast<std::size_t>(j) * grid.nx;
        for (int i = 0; i < grid.nx; ++i) {
          if (!row[i]) continue;
          const double di = d2(i);
          max_d2 = std::max(max_d2, di);
          n_uncovered += di > tol_px2;
        }
      });
      rep.uncovered_area_mm2 = static_cast<double>(n_uncovered) * px2;
      rep.max_section_distance_mm = std::sqrt(max_d2) * pixel;
      rep.max_uncovered_distance_mm = n_uncovered > 0 ? rep.max_section_distance_mm : 0.0;
    }
  }
  if (n_path > 0) {
    if (n_section == 0) {
      rep.overflow_area_mm2 = rep.toolpath_area_mm2;
    } else {
      std::size_t n_overflow = 0;
      distance_transform(in_section, grid, [&](int j, auto&& d2) {
        const std::uint8_t* row = in_path.data() + static_cast<std::size_t>(j) * grid.nx;
        for (int i = 0; i < grid.nx; ++i) n_overflow += row[i] && d2(i) > tol_px2;
      });
      rep.overflow_area_mm2 = static_cast<double>(n_overflow) * px2;
    }
  }
  return rep;
}

}  // namespace moldcell::test
