// Independent checks of the printable mold (mold_checks.hpp). The machinery is this file's own:
// a winding-number scanline rasteriser (exact 2D predicates and a top-left fill rule, so that a
// grid line through an edge or vertex of a closed mesh counts it once), masks of 64-bit rows with
// morphology by shifted words, span flood fills, an exact Euclidean distance transform
// (Felzenszwalb–Huttenlocher), and CGAL AABB trees for point–mesh distances.

#include <moldcell/planner/mold_checks.hpp>

#include <algorithm>
#include <atomic>
#include <bit>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <functional>
#include <limits>
#include <memory>
#include <numeric>
#include <optional>
#include <unordered_map>

#include <CGAL/AABB_traits.h>
#include <CGAL/AABB_tree.h>
#include <CGAL/AABB_triangle_primitive.h>
#include <CGAL/Exact_predicates_inexact_constructions_kernel.h>
#include <CGAL/Simple_cartesian.h>
#include <tbb/blocked_range.h>
#include <tbb/combinable.h>
#include <tbb/enumerable_thread_specific.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_invoke.h>
#include <tbb/parallel_reduce.h>
#include <tbb/parallel_sort.h>

#include <moldcell/core/validate.hpp>

namespace moldcell::planner {

void describe(MoldCheckParams& p, core::FieldVisitor& v) {
  v.field("volume_tolerance_rel", p.volume_tolerance_rel, {.min = 1e-4, .max = 0.5});
  v.field("hausdorff_max_voxels", p.hausdorff_max_voxels, {.min = 0.1, .max = 10});
  v.field("thin_silicone_mm", p.thin_silicone_mm, {.min = 0.1, .max = 100});
  v.field("nozzle_mm", p.nozzle_mm, {.min = 0, .max = 5});
  v.field("thin_wall_max_mm3", p.thin_wall_max_mm3, {.min = 0, .max = 1e6});
  v.field("undercut_max_mm2", p.undercut_max_mm2, {.min = 0, .max = 1e6});
  v.field("self_intersections", p.self_intersections);
  v.field("max_grid_mvoxels", p.max_grid_mvoxels, {.min = 1, .max = 4000});
}

namespace {

using core::Vec3;

constexpr int kPad = 3;  // free voxels around everything, so the outside is one connected region
// The check lattice is offset from the world lattice by these fractions of a voxel: the builder's
// level sets put flat faces (split planes, prism sides) exactly on its own voxel centres, and a
// centre lying exactly on a face that two separately meshed parts share may be claimed by
// neither, which would open one-voxel gaps between parts.
constexpr double kLatticeOffset[3] = {0.2371, 0.3813, 0.1597};

bool is_resin(ChannelKind kind) {
  return kind == ChannelKind::ResinSprue || kind == ChannelKind::ResinVent;
}

std::string fmt_mm(double x, int digits = 3) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.*f", digits, x);
  return buf;
}

// ---------------------------------------------------------------------------------------------
// Frame and grid: grid = R · world / voxel − lo, so that voxel (i, j, k) has its centre at the
// integer point (i, j, k) and the grid's third axis is the lift axis (R's rows are `axes`).

struct Frame {
  std::array<Vec3, 3> axes{Vec3{1, 0, 0}, Vec3{0, 1, 0}, Vec3{0, 0, 1}};
  double voxel = 1;
  std::array<double, 3> lo{0, 0, 0};
  std::array<int, 3> n{0, 0, 0};

  Vec3 to_grid(const Vec3& p) const {
    return {core::dot(axes[0], p) / voxel - lo[0], core::dot(axes[1], p) / voxel - lo[1],
            core::dot(axes[2], p) / voxel - lo[2]};
  }
  Vec3 to_world(const Vec3& g) const {
    const Vec3 f{(g.x + lo[0]) * voxel, (g.y + lo[1]) * voxel, (g.z + lo[2]) * voxel};
    return axes[0] * f.x + axes[1] * f.y + axes[2] * f.z;
  }
  Vec3 voxel_world(int i, int j, int k) const { return to_world(Vec3{double(i), double(j), double(k)}); }
};

std::array<Vec3, 3> lift_frame(const Vec3& lift) {
  const Vec3 e3 = core::normalized(lift);
  const Vec3 helper = std::abs(e3.x) < 0.9 ? Vec3{1, 0, 0} : Vec3{0, 1, 0};
  const Vec3 e1 = core::normalized(helper - e3 * core::dot(helper, e3));
  return {e1, core::cross(e3, e1), e3};
}

// ---------------------------------------------------------------------------------------------
// Masks: one bit per voxel, rows along x padded to 64-bit words; bits past nx stay zero.

struct Mask {
  int nx = 0, ny = 0, nz = 0, wpr = 0;
  std::vector<std::uint64_t> words;

  Mask() = default;
  Mask(int x, int y, int z) : nx(x), ny(y), nz(z), wpr((x + 63) / 64), words(std::size_t(wpr) * y * z, 0) {}

  std::size_t row(int j, int k) const { return (std::size_t(k) * ny + std::size_t(j)) * std::size_t(wpr); }
  const std::uint64_t* row_ptr(int j, int k) const {
    return (j < 0 || j >= ny || k < 0 || k >= nz) ? nullptr : words.data() + row(j, k);
  }
  bool get(int i, int j, int k) const { return (words[row(j, k) + std::size_t(i >> 6)] >> (i & 63)) & 1u; }
  bool get_safe(int i, int j, int k) const {
    return i >= 0 && i < nx && j >= 0 && j < ny && k >= 0 && k < nz && get(i, j, k);
  }
  void set(int i, int j, int k) { words[row(j, k) + std::size_t(i >> 6)] |= std::uint64_t{1} << (i & 63); }
  void set_run(int j, int k, int a, int b) {  // bits a..b inclusive
    std::uint64_t* r = words.data() + row(j, k);
    for (int w = a >> 6; w <= (b >> 6); ++w) {
      const int lo = std::max(a, w * 64) - w * 64, hi = std::min(b, w * 64 + 63) - w * 64;
      const std::uint64_t m = (hi == 63 ? ~std::uint64_t{0} : ((std::uint64_t{1} << (hi + 1)) - 1)) &
                              ~((std::uint64_t{1} << lo) - 1);
      r[w] |= m;
    }
  }
  std::uint64_t tail() const {
    const int rem = nx & 63;
    return rem == 0 ? ~std::uint64_t{0} : ((std::uint64_t{1} << rem) - 1);
  }
};

long long count(const Mask& m) {
  return tbb::parallel_reduce(
      tbb::blocked_range<std::size_t>(0, m.words.size(), 1 << 16), 0LL,
      [&](const auto& r, long long acc) {
        for (std::size_t w = r.begin(); w != r.end(); ++w) acc += std::popcount(m.words[w]);
        return acc;
      },
      std::plus<>());
}

// Combines masks word by word: out = f(word of a, word of b, ...) with the tail masked.
template <class F>
Mask combine(const Mask& shape, F&& f) {
  Mask out(shape.nx, shape.ny, shape.nz);
  const std::uint64_t tail = shape.tail();
  const int wpr = shape.wpr;
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, out.words.size(), 1 << 14), [&](const auto& r) {
    for (std::size_t w = r.begin(); w != r.end(); ++w) {
      std::uint64_t x = f(w);
      if (int(w % std::size_t(wpr)) == wpr - 1) x &= tail;
      out.words[w] = x;
    }
  });
  return out;
}

// The world position of a mask's first set voxel, if any.
std::optional<Vec3> first_voxel(const Mask& mask, const Frame& frame) {
  for (std::size_t w = 0; w < mask.words.size(); ++w)
    if (mask.words[w]) {
      const std::size_t row = w / std::size_t(mask.wpr);
      const int i = int(w % std::size_t(mask.wpr)) * 64 + std::countr_zero(mask.words[w]);
      return frame.voxel_world(i, int(row % std::size_t(mask.ny)), int(row / std::size_t(mask.ny)));
    }
  return std::nullopt;
}

std::int64_t floor_div64(std::int64_t a) {
  return a >= 0 ? a / 64 : -((-a + 63) / 64);
}

// Word w of `row` shifted so that bit b is the row's bit 64·w + b + s (zeros outside).
inline std::uint64_t shifted_word(const std::uint64_t* row, int wpr, int w, int s) {
  if (!row) return 0;
  const std::int64_t pos = std::int64_t(w) * 64 + s;
  const std::int64_t q = floor_div64(pos);
  const int r = int(pos - q * 64);
  auto at = [&](std::int64_t i) { return (i >= 0 && i < wpr) ? row[i] : std::uint64_t{0}; };
  const std::uint64_t lo = at(q) >> r;
  const std::uint64_t hi = r ? at(q + 1) << (64 - r) : 0;
  return lo | hi;
}

struct Offset {
  int dx, dy, dz;
  int d2;
};

// Integer offsets with |o|² ≤ r2 (or < r2 when strict), nearest first.
std::vector<Offset> ball_offsets(double r2, bool strict) {
  std::vector<Offset> out;
  const int r = int(std::floor(std::sqrt(std::max(0.0, r2)))) + 1;
  for (int dz = -r; dz <= r; ++dz)
    for (int dy = -r; dy <= r; ++dy)
      for (int dx = -r; dx <= r; ++dx) {
        const int d2 = dx * dx + dy * dy + dz * dz;
        if (strict ? (d2 < r2) : (d2 <= r2 + 1e-9)) out.push_back({dx, dy, dz, d2});
      }
  std::sort(out.begin(), out.end(), [](const Offset& a, const Offset& b) { return a.d2 < b.d2; });
  return out;
}

// Morphology with a structuring element given as offsets: erosion (every offset set) or
// dilation (some offset set).
Mask morph(const Mask& src, const std::vector<Offset>& offsets, bool erode) {
  Mask out(src.nx, src.ny, src.nz);
  const std::uint64_t tail = src.tail();
  tbb::parallel_for(tbb::blocked_range<int>(0, src.nz), [&](const auto& rk) {
    for (int k = rk.begin(); k != rk.end(); ++k)
      for (int j = 0; j < src.ny; ++j) {
        std::uint64_t* dst = out.words.data() + out.row(j, k);
        const std::uint64_t* centre = src.row_ptr(j, k);
        for (int w = 0; w < src.wpr; ++w) {
          std::uint64_t acc;
          if (erode) {
            acc = centre[w];
            for (const auto& o : offsets) {
              if (!acc) break;
              acc &= shifted_word(src.row_ptr(j + o.dy, k + o.dz), src.wpr, w, o.dx);
            }
          } else {
            acc = 0;
            for (const auto& o : offsets)
              acc |= shifted_word(src.row_ptr(j + o.dy, k + o.dz), src.wpr, w, o.dx);
          }
          if (w == src.wpr - 1) acc &= tail;
          dst[w] = acc;
        }
      }
  });
  return out;
}

const std::vector<Offset>& six_neighbourhood() {
  static const std::vector<Offset> six = ball_offsets(1.0, false);
  return six;
}

// ---------------------------------------------------------------------------------------------
// Rasteriser: lines along x through the voxel centres (j, k); each triangle adds a crossing
// (x, ±1) to the lines its (y, z) projection covers (exact orientation, top-left rule); a voxel
// is inside where the winding number of the crossings before it is positive.

using EK = CGAL::Exact_predicates_inexact_constructions_kernel;

struct Crossing {
  double x;
  std::uint32_t line;
  std::int32_t enter;
};

void rasterise(const core::Mesh& mesh, const Frame& frame, Mask& out) {
  const int ny = frame.n[1], nz = frame.n[2], nx = frame.n[0];
  std::vector<Vec3> g(mesh.vertices.size());
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, g.size(), 1 << 14), [&](const auto& r) {
    for (std::size_t i = r.begin(); i != r.end(); ++i) g[i] = frame.to_grid(mesh.vertices[i]);
  });
  tbb::enumerable_thread_specific<std::vector<Crossing>> local;
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, mesh.triangles.size(), 1 << 12), [&](const auto& r) {
    auto& cross = local.local();
    for (std::size_t t = r.begin(); t != r.end(); ++t) {
      const auto& tri = mesh.triangles[t];
      Vec3 A = g[tri[0]], B = g[tri[1]], C = g[tri[2]];
      EK::Point_2 a(A.y, A.z), b(B.y, B.z), c(C.y, C.z);
      const auto o = CGAL::orientation(a, b, c);
      if (o == CGAL::COLLINEAR) continue;
      // Counter-clockwise in (y, z) means the normal's x is positive: the line leaves the solid.
      int enter = -1;
      if (o == CGAL::CLOCKWISE) {
        std::swap(B, C);
        std::swap(b, c);
        enter = 1;
      }
      const Vec3 nrm = core::cross(B - A, C - A);
      const int j0 = std::max(0, int(std::ceil(std::min({A.y, B.y, C.y}))));
      const int j1 = std::min(ny - 1, int(std::floor(std::max({A.y, B.y, C.y}))));
      const int k0 = std::max(0, int(std::ceil(std::min({A.z, B.z, C.z}))));
      const int k1 = std::min(nz - 1, int(std::floor(std::max({A.z, B.z, C.z}))));
      if (j0 > j1 || k0 > k1) continue;
      const EK::Point_2* P[3] = {&a, &b, &c};
      bool top_left[3];
      for (int e = 0; e < 3; ++e) {
        const auto& p0 = *P[e];
        const auto& p1 = *P[(e + 1) % 3];
        top_left[e] = (p1.y() < p0.y()) || (p1.y() == p0.y() && p1.x() < p0.x());
      }
      for (int k = k0; k <= k1; ++k)
        for (int j = j0; j <= j1; ++j) {
          const EK::Point_2 q(j, k);
          bool in = true;
          for (int e = 0; e < 3 && in; ++e) {
            const auto oe = CGAL::orientation(*P[e], *P[(e + 1) % 3], q);
            in = oe == CGAL::LEFT_TURN || (oe == CGAL::COLLINEAR && top_left[e]);
          }
          if (!in) continue;
          const double x = A.x - (nrm.y * (j - A.y) + nrm.z * (k - A.z)) / nrm.x;
          cross.push_back({x, std::uint32_t(std::size_t(k) * std::size_t(ny) + std::size_t(j)), enter});
        }
    }
  });
  std::vector<Crossing> all;
  std::size_t total = 0;
  for (const auto& v : local) total += v.size();
  all.reserve(total);
  for (auto& v : local) {
    all.insert(all.end(), v.begin(), v.end());
    std::vector<Crossing>().swap(v);
  }
  tbb::parallel_sort(all.begin(), all.end(), [](const Crossing& p, const Crossing& q) {
    return p.line != q.line ? p.line < q.line : p.x < q.x;
  });
  std::vector<std::size_t> starts;
  for (std::size_t i = 0; i < all.size(); ++i)
    if (i == 0 || all[i].line != all[i - 1].line) starts.push_back(i);
  starts.push_back(all.size());
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, starts.size() - 1, 256), [&](const auto& r) {
    for (std::size_t s = r.begin(); s != r.end(); ++s) {
      const std::size_t b = starts[s], e = starts[s + 1];
      const int j = int(all[b].line % std::uint32_t(ny)), k = int(all[b].line / std::uint32_t(ny));
      int w = 0;
      for (std::size_t t = b; t + 1 < e; ++t) {
        w += all[t].enter;
        if (w <= 0) continue;
        const double xa = all[t].x, xb = all[t + 1].x;
        const int ia = std::max(0, int(std::floor(std::max(xa, -1.0))) + 1);
        const int ib = std::min(nx - 1, int(std::floor(std::min(xb, double(nx)))));
        if (ia <= ib) out.set_run(j, k, ia, ib);
      }
    }
  });
}

// ---------------------------------------------------------------------------------------------
// Channels as capsules (a cone over the funnel), in any units.

struct Capsule {
  Vec3 a, dir;
  double length = 0;
  double r0 = 0, r1 = 0, funnel_from = 0;

  double radius_at(double t) const {
    if (r1 > r0 && t > funnel_from && length > funnel_from)
      return r0 + (r1 - r0) * (t - funnel_from) / (length - funnel_from);
    return r0;
  }
  /// Distance to the axis point nearest along the axis, minus the radius there.
  double excess(const Vec3& p) const {
    const double t = std::clamp(core::dot(p - a, dir), 0.0, length);
    return core::norm(p - (a + dir * t)) - radius_at(t);
  }
  double max_radius() const { return std::max(r0, r1); }
  Vec3 b() const { return a + dir * length; }
};

Capsule make_capsule(const Channel& c, const std::function<Vec3(const Vec3&)>& map, double scale) {
  Capsule cap;
  cap.a = map(c.start);
  const Vec3 b = map(c.end);
  cap.length = core::norm(b - cap.a);
  cap.dir = cap.length > 0 ? (b - cap.a) / cap.length : Vec3{0, 0, 1};
  cap.r0 = 0.5 * c.diameter_mm / scale;
  cap.r1 = cap.r0;
  if (c.funnel_diameter_mm > c.diameter_mm && c.funnel_length_mm > 0) {
    cap.r1 = 0.5 * c.funnel_diameter_mm / scale;
    cap.funnel_from = std::max(0.0, cap.length - c.funnel_length_mm / scale);
  }
  return cap;
}

// Whether two capsules share space: some point of `a`'s axis lies within `a`'s radius of `b`.
bool overlaps(const Capsule& a, const Capsule& b) {
  const int n = std::max(2, int(std::ceil(2 * a.length)));
  for (int i = 0; i <= n; ++i) {
    const double t = a.length * i / n;
    if (b.excess(a.a + a.dir * t) < a.radius_at(t)) return true;
  }
  return false;
}

// Voxels of the grid within `margin` (grid units) of the capsule.
void rasterise_capsule(const Capsule& cap, double margin, Mask& out) {
  const Vec3 b = cap.b();
  const double r = cap.max_radius() + margin + 1;
  const int i0 = std::max(0, int(std::floor(std::min(cap.a.x, b.x) - r)));
  const int i1 = std::min(out.nx - 1, int(std::ceil(std::max(cap.a.x, b.x) + r)));
  const int j0 = std::max(0, int(std::floor(std::min(cap.a.y, b.y) - r)));
  const int j1 = std::min(out.ny - 1, int(std::ceil(std::max(cap.a.y, b.y) + r)));
  const int k0 = std::max(0, int(std::floor(std::min(cap.a.z, b.z) - r)));
  const int k1 = std::min(out.nz - 1, int(std::ceil(std::max(cap.a.z, b.z) + r)));
  if (i0 > i1 || j0 > j1 || k0 > k1) return;
  tbb::parallel_for(tbb::blocked_range<int>(k0, k1 + 1), [&](const auto& rk) {
    for (int k = rk.begin(); k != rk.end(); ++k)
      for (int j = j0; j <= j1; ++j)
        for (int i = i0; i <= i1; ++i)
          if (cap.excess(Vec3{double(i), double(j), double(k)}) <= margin) out.set(i, j, k);
  });
}

// ---------------------------------------------------------------------------------------------
// Flood fill (6-connected spans along x) of the voxels not in `block`, marking `vis`.

void flood(const Mask& block, Mask& vis, std::vector<std::array<int, 3>> stack) {
  const int nx = block.nx, ny = block.ny, nz = block.nz;
  auto free_at = [&](int i, int j, int k) { return !block.get(i, j, k) && !vis.get(i, j, k); };
  while (!stack.empty()) {
    const auto [i, j, k] = stack.back();
    stack.pop_back();
    if (!free_at(i, j, k)) continue;
    int l = i, r = i;
    while (l > 0 && free_at(l - 1, j, k)) --l;
    while (r < nx - 1 && free_at(r + 1, j, k)) ++r;
    vis.set_run(j, k, l, r);
    const int nb[4][2] = {{j - 1, k}, {j + 1, k}, {j, k - 1}, {j, k + 1}};
    for (const auto& q : nb) {
      if (q[0] < 0 || q[0] >= ny || q[1] < 0 || q[1] >= nz) continue;
      bool prev = false;
      for (int x = l; x <= r; ++x) {
        const bool f = free_at(x, q[0], q[1]);
        if (f && !prev) stack.push_back({x, q[0], q[1]});
        prev = f;
      }
    }
  }
}

// Flood from every voxel of `seeds` that is not blocked.
void flood_from(const Mask& block, Mask& vis, const Mask& seeds) {
  for (int k = 0; k < seeds.nz; ++k)
    for (int j = 0; j < seeds.ny; ++j) {
      const std::size_t row = seeds.row(j, k);
      for (int w = 0; w < seeds.wpr; ++w) {
        std::uint64_t m = seeds.words[row + w] & ~block.words[row + w] & ~vis.words[row + w];
        while (m) {
          const int b = std::countr_zero(m);
          const int i = w * 64 + b;
          if (!vis.get(i, j, k)) flood(block, vis, {{i, j, k}});
          m &= m - 1;
          m &= ~vis.words[row + w];
        }
      }
    }
}

// ---------------------------------------------------------------------------------------------
// Exact squared Euclidean distance transform (Felzenszwalb & Huttenlocher 2012) of a box of
// voxels: f = 0 at sites, +inf elsewhere, in place.

void edt_1d(const double* f, int n, double* d, int* v, double* z) {
  constexpr double inf = std::numeric_limits<double>::infinity();
  auto meet = [&](int q, int p) {
    return ((f[q] + double(q) * q) - (f[p] + double(p) * p)) / (2.0 * q - 2.0 * p);
  };
  int k = -1;
  for (int q = 0; q < n; ++q) {
    if (!std::isfinite(f[q])) continue;
    if (k < 0) {
      k = 0;
      v[0] = q;
      z[0] = -inf;
      z[1] = inf;
      continue;
    }
    double s = meet(q, v[k]);
    while (s <= z[k]) s = meet(q, v[--k]);  // z[0] = −inf stops it
    ++k;
    v[k] = q;
    z[k] = s;
    z[k + 1] = inf;
  }
  if (k < 0) {
    std::fill(d, d + n, inf);
    return;
  }
  k = 0;
  for (int q = 0; q < n; ++q) {
    while (z[k + 1] < q) ++k;
    d[q] = double(q - v[k]) * (q - v[k]) + f[v[k]];
  }
}

void edt_3d(std::vector<float>& a, int mx, int my, int mz) {
  constexpr int kBlock = 16;  // adjacent lines transformed together: one cache line per step
  const int nmax = std::max({mx, my, mz});
  struct Buf {
    std::vector<double> f, d, z;
    std::vector<int> v;
  };
  tbb::enumerable_thread_specific<Buf> bufs([&] {
    return Buf{std::vector<double>(std::size_t(nmax) * kBlock), std::vector<double>(nmax),
               std::vector<double>(nmax + 1), std::vector<int>(nmax)};
  });
  auto load = [](float x) { return x >= 1e30f ? std::numeric_limits<double>::infinity() : double(x); };
  auto store = [](double x) { return std::isfinite(x) ? float(x) : 1e30f; };
  const std::size_t sy = std::size_t(mx), sz = std::size_t(mx) * std::size_t(my);
  // Along x: contiguous lines.
  tbb::parallel_for(tbb::blocked_range<int>(0, my * mz, 16), [&](const auto& r) {
    auto& b = bufs.local();
    for (int l = r.begin(); l != r.end(); ++l) {
      float* line = a.data() + std::size_t(l) * sy;
      for (int q = 0; q < mx; ++q) b.f[q] = load(line[q]);
      edt_1d(b.f.data(), mx, b.d.data(), b.v.data(), b.z.data());
      for (int q = 0; q < mx; ++q) line[q] = store(b.d[q]);
    }
  });
  // Along y and z: kBlock lines adjacent in x at a time.
  auto strided = [&](int n, std::size_t stride, int outer, std::size_t outer_step) {
    const int xblocks = (mx + kBlock - 1) / kBlock;
    tbb::parallel_for(tbb::blocked_range<int>(0, outer * xblocks, 4), [&](const auto& r) {
      auto& b = bufs.local();
      for (int t = r.begin(); t != r.end(); ++t) {
        const int o = t / xblocks, x0 = (t % xblocks) * kBlock, w = std::min(kBlock, mx - x0);
        float* base = a.data() + std::size_t(o) * outer_step + std::size_t(x0);
        for (int q = 0; q < n; ++q)
          for (int c = 0; c < w; ++c) b.f[std::size_t(c) * n + q] = load(base[std::size_t(q) * stride + c]);
        for (int c = 0; c < w; ++c) {
          edt_1d(b.f.data() + std::size_t(c) * n, n, b.d.data(), b.v.data(), b.z.data());
          std::copy(b.d.begin(), b.d.begin() + n, b.f.begin() + std::ptrdiff_t(std::size_t(c) * n));
        }
        for (int q = 0; q < n; ++q)
          for (int c = 0; c < w; ++c) base[std::size_t(q) * stride + c] = store(b.f[std::size_t(c) * n + q]);
      }
    });
  };
  strided(my, sy, mz, sz);  // lines along y for each z
  strided(mz, sz, my, sy);  // lines along z for each y
}

// ---------------------------------------------------------------------------------------------
// CGAL AABB trees of triangles (world coordinates) for distances.

using SK = CGAL::Simple_cartesian<double>;
using STri = SK::Triangle_3;
using SPoint = SK::Point_3;
using Primitive = CGAL::AABB_triangle_primitive<SK, std::vector<STri>::const_iterator>;
using Tree = CGAL::AABB_tree<CGAL::AABB_traits<SK, Primitive>>;

struct TriangleTree {
  std::vector<STri> triangles;
  std::unique_ptr<Tree> tree;

  void add(const Vec3& a, const Vec3& b, const Vec3& c) {
    if (core::norm(core::cross(b - a, c - a)) <= 1e-18) return;
    triangles.emplace_back(SPoint(a.x, a.y, a.z), SPoint(b.x, b.y, b.z), SPoint(c.x, c.y, c.z));
  }
  void build() {
    if (triangles.empty()) return;
    tree = std::make_unique<Tree>(triangles.begin(), triangles.end());
    tree->build();
    tree->accelerate_distance_queries();
  }
  bool empty() const { return !tree; }
  double distance(const Vec3& p) const {
    return tree ? std::sqrt(tree->squared_distance(SPoint(p.x, p.y, p.z)))
                : std::numeric_limits<double>::infinity();
  }
  /// Distance, starting the search from `hint` (the previous nearby query's closest point), which
  /// is updated; without a hint the tree's own search structure supplies one.
  double distance(const Vec3& p, std::optional<SPoint>& hint) const {
    if (!tree) return std::numeric_limits<double>::infinity();
    const SPoint q(p.x, p.y, p.z);
    const SPoint c = hint ? tree->closest_point(q, *hint) : tree->closest_point(q);
    hint = c;
    return std::sqrt(CGAL::squared_distance(q, c));
  }
};

// Sample points of a triangle: its centroid's k² sub-triangles with k = ⌈longest edge / spacing⌉.
template <class F>
void sample_triangle(const Vec3& a, const Vec3& b, const Vec3& c, double spacing, F&& emit) {
  const double e = std::max({core::norm(b - a), core::norm(c - b), core::norm(a - c)});
  const int k = std::clamp(int(std::ceil(e / spacing)), 1, 64);
  const Vec3 u = (b - a) / double(k), v = (c - a) / double(k);
  for (int i = 0; i < k; ++i)
    for (int j = 0; i + j < k; ++j) {
      emit(a + u * (i + 1.0 / 3) + v * (j + 1.0 / 3));
      if (i + j < k - 1) emit(a + u * (i + 2.0 / 3) + v * (j + 2.0 / 3));
    }
}

// Forwards cancellation only: validate runs on several parts at once, and a caller's progress
// need not take updates from several threads.
class CancelOnly final : public core::Progress {
 public:
  explicit CancelOnly(const core::Progress& p) : p_(p) {}
  void update(std::string_view, double) override {}
  bool cancelled() const override { return p_.cancelled(); }

 private:
  const core::Progress& p_;
};

struct Timer {
  std::chrono::steady_clock::time_point t0 = std::chrono::steady_clock::now();
  double lap() {
    const auto t = std::chrono::steady_clock::now();
    const double s = std::chrono::duration<double>(t - t0).count();
    t0 = t;
    return s;
  }
};

// Local thickness of silicone piece `bit_mask` (check h).
SiliconeThickness thickness(const Mask& piece, const Frame& frame, double thin_mm, int index) {
  SiliconeThickness out;
  out.piece = index;
  const double v = frame.voxel;
  // Bounding box of the piece's voxels, one voxel of margin.
  int lo[3] = {piece.nx, piece.ny, piece.nz}, hi[3] = {-1, -1, -1};
  for (int k = 0; k < piece.nz; ++k)
    for (int j = 0; j < piece.ny; ++j) {
      const auto* r = piece.row_ptr(j, k);
      for (int w = 0; w < piece.wpr; ++w)
        if (r[w]) {
          lo[0] = std::min(lo[0], w * 64 + std::countr_zero(r[w]));
          hi[0] = std::max(hi[0], w * 64 + 63 - std::countl_zero(r[w]));
          lo[1] = std::min(lo[1], j), hi[1] = std::max(hi[1], j);
          lo[2] = std::min(lo[2], k), hi[2] = std::max(hi[2], k);
        }
    }
  if (hi[0] < 0) return out;
  for (int a = 0; a < 3; ++a) lo[a] -= 1, hi[a] += 1;  // the grid has kPad free voxels around
  const int mx = hi[0] - lo[0] + 1, my = hi[1] - lo[1] + 1, mz = hi[2] - lo[2] + 1;
  const std::size_t sy = std::size_t(mx), sz = std::size_t(mx) * my;
  std::vector<float> d2(std::size_t(mx) * my * mz);
  tbb::parallel_for(tbb::blocked_range<int>(0, mz), [&](const auto& rk) {
    for (int k = rk.begin(); k != rk.end(); ++k)
      for (int j = 0; j < my; ++j)
        for (int i = 0; i < mx; ++i)
          d2[std::size_t(k) * sz + std::size_t(j) * sy + i] =
              piece.get(i + lo[0], j + lo[1], k + lo[2]) ? 1e30f : 0.f;
  });
  edt_3d(d2, mx, my, mz);
  // Distances (voxels) in place; the squared distances are integers, kept as sort keys.
  std::vector<float>& dist = d2;
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, dist.size(), 1 << 16), [&](const auto& r) {
    for (std::size_t p = r.begin(); p != r.end(); ++p) dist[p] = dist[p] > 0 ? std::sqrt(dist[p]) : 0.f;
  });

  // Local thickness in voxels: 2·D − 1 at the medial voxel; resolved below t_cap = 2·thin.
  const double t_cap = 2 * thin_mm / v;
  const double d_cap = 0.5 * (t_cap + 1);
  const float d_capf = float(d_cap);
  static const std::vector<Offset> n26 = [] {
    std::vector<Offset> o;
    for (const auto& x : ball_offsets(3.0, false))
      if (x.d2 > 0) o.push_back(x);
    return o;
  }();
  std::array<std::ptrdiff_t, 26> step{};
  std::array<float, 26> inv_len{};
  for (std::size_t o = 0; o < n26.size(); ++o) {
    step[o] = std::ptrdiff_t(n26[o].dx) + std::ptrdiff_t(n26[o].dy) * std::ptrdiff_t(sy) +
              std::ptrdiff_t(n26[o].dz) * std::ptrdiff_t(sz);
    inv_len[o] = float(1 / std::sqrt(double(n26[o].d2)));
  }
  struct Candidate {
    std::uint32_t idx;
    std::uint32_t key;   // squared distance (an integer)
    std::uint8_t succ;   // index into n26, 255: none
    std::uint8_t flags;  // 1: medial, 2: successor beyond the resolved range
  };
  tbb::enumerable_thread_specific<std::vector<Candidate>> local;
  std::atomic<long long> inside{0};
  tbb::parallel_for(tbb::blocked_range<int>(1, mz - 1), [&](const auto& rk) {
    auto& cands = local.local();
    long long in = 0;
    for (int k = rk.begin(); k != rk.end(); ++k)
      for (int j = 1; j < my - 1; ++j)
        for (int i = 1; i < mx - 1; ++i) {
          const std::size_t p = std::size_t(k) * sz + std::size_t(j) * sy + std::size_t(i);
          const float d = dist[p];
          if (d <= 0) continue;
          ++in;
          if (d >= d_capf) continue;
          const float gx = 0.5f * (dist[p + 1] - dist[p - 1]);
          const float gy = 0.5f * (dist[p + sy] - dist[p - sy]);
          const float gz = 0.5f * (dist[p + sz] - dist[p - sz]);
          Candidate c{std::uint32_t(p), std::uint32_t(std::lround(double(d) * d)), 255, 0};
          if (gx * gx + gy * gy + gz * gz <= 0.25f) c.flags |= 1;
          float best = 0;
          for (std::size_t o = 0; o < 26; ++o) {
            const float slope = (dist[std::size_t(std::ptrdiff_t(p) + step[o])] - d) * inv_len[o];
            if (slope > best) best = slope, c.succ = std::uint8_t(o);
          }
          if (c.succ != 255 && dist[std::size_t(std::ptrdiff_t(p) + step[c.succ])] >= d_capf) c.flags |= 2;
          cands.push_back(c);
        }
    inside += in;
  });
  // Highest distance first (counting sort on the integer keys): a successor is strictly further
  // from the surface, so it is resolved before the voxels that ascend to it.
  std::vector<Candidate> cands;
  {
    std::size_t total = 0;
    std::uint32_t max_key = 0;
    for (const auto& l : local) {
      total += l.size();
      for (const auto& c : l) max_key = std::max(max_key, c.key);
    }
    std::vector<std::size_t> start(std::size_t(max_key) + 2, 0);
    for (const auto& l : local)
      for (const auto& c : l) ++start[std::size_t(max_key - c.key) + 1];
    for (std::size_t b = 1; b < start.size(); ++b) start[b] += start[b - 1];
    cands.resize(total);
    for (auto& l : local) {
      for (const auto& c : l) cands[start[std::size_t(max_key - c.key)]++] = c;
      std::vector<Candidate>().swap(l);
    }
  }
  // Overwrite each candidate's distance with its thickness, negated, so it cannot be mistaken for
  // a distance: every later reader is a candidate reading its successor's slot.
  constexpr float thick = -1e30f;
  double min_t = std::numeric_limits<double>::infinity();
  std::size_t min_idx = 0;
  std::vector<float> finite;
  finite.reserve(cands.size());
  long long thin = 0;
  for (const auto& c : cands) {
    const double d = std::sqrt(double(c.key));
    float t;
    if ((c.flags & 1) || c.succ == 255) {
      t = -float(std::max(1.0, 2 * d - 1));
      if ((c.flags & 1) && -t < min_t) min_t = -t, min_idx = c.idx;
    } else if (c.flags & 2) {
      t = thick;
    } else {
      t = dist[std::size_t(std::ptrdiff_t(c.idx) + step[c.succ])];
      if (t > 0) t = thick;  // cannot happen (the successor was resolved first); be conservative
    }
    dist[c.idx] = t;
    if (t != thick && -t < t_cap) {
      finite.push_back(-t);
      if (-t * v < thin_mm) ++thin;
    }
  }
  const long long n_in = inside.load();
  out.thin_volume_mm3 = double(thin) * v * v * v;
  out.thin_fraction = n_in > 0 ? double(thin) / double(n_in) : 0;
  if (std::isfinite(min_t)) {
    out.min_thickness_mm = min_t * v;
    const std::size_t i = min_idx % sy, j = (min_idx / sy) % std::size_t(my), k = min_idx / sz;
    out.min_point = frame.voxel_world(int(i) + lo[0], int(j) + lo[1], int(k) + lo[2]);
  } else {
    out.min_thickness_mm = t_cap * v;
    out.min_at_least = true;
  }
  const std::size_t rank = std::size_t(0.01 * double(n_in));
  if (finite.size() > rank) {
    std::nth_element(finite.begin(), finite.begin() + std::ptrdiff_t(rank), finite.end());
    out.p1_thickness_mm = finite[rank] * v;
  } else {
    out.p1_thickness_mm = t_cap * v;
    out.p1_at_least = true;
  }
  return out;
}

}  // namespace

core::Result<MoldChecks> check_mold(const MoldCheckInput& in, const MoldCheckParams& params,
                                    core::Progress& progress) {
  using core::ErrorCode;
  using core::fail;
  const std::array<const core::Mesh*, 6> parts{in.silicone[0], in.silicone[1], in.shell[0],
                                               in.shell[1],    in.metamold[0], in.metamold[1]};
  // As the files are named (mold_design.hpp): piece, shell and metamold 1 and 2.
  const std::array<std::string, 6> names{"silicone_1", "silicone_2", "shell_1",
                                         "shell_2",    "metamold_1", "metamold_2"};
  if (!in.model || in.model->empty())
    return fail(ErrorCode::InvalidArgument, "mold checks: the model mesh is missing");
  for (std::size_t p = 0; p < parts.size(); ++p)
    if (!parts[p] || parts[p]->empty())
      return fail(ErrorCode::InvalidArgument, "mold checks: part " + names[p] + " is missing or empty");
  if (!(in.voxel_mm > 0) || !std::isfinite(in.voxel_mm))
    return fail(ErrorCode::InvalidArgument, "mold checks: the voxel size must be a positive number of mm");
  if (!(in.fin_mm > 0) || !std::isfinite(in.fin_mm))
    return fail(ErrorCode::InvalidArgument, "mold checks: the fin thickness must be a positive number of mm");
  if (!(core::norm(in.lift_axis) > 1e-12) || !core::is_finite(in.lift_axis))
    return fail(ErrorCode::InvalidArgument, "mold checks: the lift axis must be a non-zero vector");
  // The printer's nozzle, unless the check parameters name one.
  const double nozzle = params.nozzle_mm > 0 ? params.nozzle_mm : in.nozzle_mm;
  if (!(params.volume_tolerance_rel > 0) || !(nozzle > 0) || !(params.thin_silicone_mm > 0) ||
      !(params.hausdorff_max_voxels > 0) || params.max_grid_mvoxels < 1)
    return fail(ErrorCode::InvalidArgument, "mold checks: a parameter is out of range");

  static const std::vector<Channel> no_channels;
  static const std::vector<std::array<Vec3, 3>> no_fins;
  const auto& channels = in.channels ? *in.channels : no_channels;
  const auto& fins = in.fins ? *in.fins : no_fins;
  const double vb = in.voxel_mm;

  MoldChecks out;
  out.voxel_mm = vb;
  Timer timer;
  auto cancelled = [&] { return progress.cancelled(); };
  auto cancel_error = [] { return fail(ErrorCode::Cancelled, "mold checks cancelled"); };

  try {
    // ---- a: every part's mesh ----------------------------------------------------------------
    progress.update("mold checks: validate", 0);
    out.parts.resize(parts.size());
    std::vector<core::Error> errors(parts.size());
    std::atomic<bool> failed{false};
    CancelOnly cancel_only(progress);
    tbb::parallel_for(std::size_t(0), parts.size(), [&](std::size_t p) {
      core::ValidateParams vp;
      vp.check_self_intersections = params.self_intersections;
      auto rep = core::validate(*parts[p], vp, &cancel_only);
      if (!rep) {
        errors[p] = rep.error();
        failed = true;
        return;
      }
      PartCheck& pc = out.parts[p];
      pc.name = names[p];
      pc.triangles = rep->triangles;
      pc.closed = rep->closed;
      pc.manifold = rep->manifold;
      pc.outward = rep->outward;
      pc.self_intersections = rep->self_intersecting_pairs;
      pc.shells = int(rep->shells.size());
      pc.genus = 0;
      for (const auto& s : rep->shells) pc.genus = (s.genus < 0 || pc.genus < 0) ? -1 : pc.genus + s.genus;
      pc.volume_mm3 = rep->volume_mm3;
      pc.area_mm2 = rep->area_mm2;
      pc.bbox = rep->bbox;
      pc.pass = pc.closed && pc.manifold && pc.outward && pc.self_intersections <= 0;
    });
    if (failed) {
      if (cancelled()) return cancel_error();
      for (const auto& e : errors)
        if (!e.message.empty()) return tl::unexpected(e);
    }
    out.stage_seconds.emplace_back("validate", timer.lap());
    if (cancelled()) return cancel_error();

    // ---- the check grid ----------------------------------------------------------------------
    progress.update("mold checks: voxelise", 0);
    Frame frame;
    frame.axes = lift_frame(in.lift_axis);
    Vec3 fmin{1e300, 1e300, 1e300}, fmax{-1e300, -1e300, -1e300};
    auto extend = [&](const Vec3& p, double r) {
      const Vec3 f{core::dot(frame.axes[0], p), core::dot(frame.axes[1], p), core::dot(frame.axes[2], p)};
      fmin = core::min(fmin, f - Vec3{r, r, r});
      fmax = core::max(fmax, f + Vec3{r, r, r});
    };
    for (const auto* m : parts)
      for (const auto& p : m->vertices) extend(p, 0);
    for (const auto& p : in.model->vertices) extend(p, 0);
    for (const auto& c : channels) {
      const double r = 0.5 * std::max(c.diameter_mm, c.funnel_diameter_mm);
      extend(c.start, r);
      extend(c.end, r);
    }
    double vg = vb;
    const double max_voxels = double(params.max_grid_mvoxels) * 1e6;
    for (int attempt = 0;; ++attempt) {
      frame.voxel = vg;
      double total = 1;
      for (int a = 0; a < 3; ++a) {
        frame.lo[a] = std::floor(fmin[a] / vg) - kPad - 2 + kLatticeOffset[a];
        const double hi = std::ceil(fmax[a] / vg) + kPad + 2 + kLatticeOffset[a];
        frame.n[a] = int(std::min(hi - frame.lo[a] + 1, 1e9));
        total *= double(frame.n[a]);
      }
      if (total <= max_voxels) break;
      if (attempt > 20)
        return fail(ErrorCode::Unsupported, "mold checks: the mold is too large for the check grid");
      vg *= std::cbrt(total / max_voxels) * 1.01;
    }
    out.grid_voxel_mm = vg;
    out.nozzle_mm = nozzle;
    out.grid_size = frame.n;
    if (vg > vb * 1.0001)
      out.warnings.push_back("the mold needs more than " + std::to_string(params.max_grid_mvoxels) +
                             " million voxels at " + fmt_mm(vb) + " mm: checks b, c, e, f and h ran on " +
                             fmt_mm(vg) + " mm voxels.");
    if (nozzle < 1.5 * vg)
      out.warnings.push_back("the check grid (" + fmt_mm(vg) + " mm) is too coarse to resolve walls of 2 × " +
                             fmt_mm(nozzle, 2) + " mm (it needs voxels of at most " + fmt_mm(nozzle / 1.5) +
                             " mm): check e is not conclusive.");
    const int nx = frame.n[0], ny = frame.n[1], nz = frame.n[2];
    const double vox3 = vg * vg * vg;

    enum { Sil0, Sil1, Shell0, Shell1, Meta0, Meta1, Model, Count };
    std::vector<Mask> m(Count);
    for (int p = 0; p < Count; ++p) {
      m[p] = Mask(nx, ny, nz);
      rasterise(p == Model ? *in.model : *parts[std::size_t(p)], frame, m[p]);
      if (cancelled()) return cancel_error();
      progress.update("mold checks: voxelise", double(p + 1) / double(int(Count)));
    }
    for (int p = 0; p < 6; ++p) out.parts[std::size_t(p)].grid_volume_mm3 = double(count(m[p])) * vox3;

    // Plugs: resin channels (composite), silicone channels of each container. One voxel beyond
    // the channel's radius, so that voxelisation of the hole's wall leaves no gap.
    Mask resin_plug(nx, ny, nz);
    std::array<Mask, 2> silicone_plug{Mask(nx, ny, nz), Mask(nx, ny, nz)};
    auto to_grid = [&](const Vec3& p) { return frame.to_grid(p); };
    std::vector<Capsule> grid_caps, world_caps;
    for (const auto& c : channels) {
      grid_caps.push_back(make_capsule(c, to_grid, vg));
      world_caps.push_back(make_capsule(
          c, [](const Vec3& p) { return p; }, 1.0));
      if (is_resin(c.kind)) {
        rasterise_capsule(grid_caps.back(), 1.0, resin_plug);
      } else if (c.container == 0 || c.container == 1) {
        rasterise_capsule(grid_caps.back(), 1.0, silicone_plug[std::size_t(c.container)]);
      }
    }
    out.stage_seconds.emplace_back("voxelise", timer.lap());
    if (cancelled()) return cancel_error();

    // ---- floods: containers (b), composite outside and inside (c) ----------------------------
    progress.update("mold checks: flood fills", 0);
    std::array<Mask, 2> container_block{
        combine(m[Sil0],
                [&](std::size_t w) {
                  return m[Shell0].words[w] | m[Meta0].words[w] | silicone_plug[0].words[w];
                }),
        combine(m[Sil0], [&](std::size_t w) {
          return m[Shell1].words[w] | m[Meta1].words[w] | silicone_plug[1].words[w];
        })};
    const Mask composite_block = combine(m[Sil0], [&](std::size_t w) {
      return m[Sil0].words[w] | m[Sil1].words[w] | m[Shell0].words[w] | m[Shell1].words[w] |
             resin_plug.words[w];
    });
    std::array<Mask, 2> container_out{Mask(nx, ny, nz), Mask(nx, ny, nz)};
    Mask outside(nx, ny, nz), interior(nx, ny, nz);
    const std::vector<std::array<int, 3>> corner{{0, 0, 0}};
    tbb::parallel_invoke([&] { flood(container_block[0], container_out[0], corner); },
                         [&] { flood(container_block[1], container_out[1], corner); },
                         [&] { flood(composite_block, outside, corner); },
                         [&] { flood_from(composite_block, interior, m[Model]); });
    out.stage_seconds.emplace_back("flood fills", timer.lap());

    // ---- b: container i encloses exactly silicone piece i -----------------------------------
    for (int i = 0; i < 2; ++i) {
      const Mask& sil = m[Sil0 + i];
      const Mask& shell = m[Shell0 + i];
      const Mask& meta = m[Meta0 + i];
      const Mask cavity = combine(sil, [&](std::size_t w) {
        return ~container_out[i].words[w] & ~shell.words[w] & ~meta.words[w] &
               (~silicone_plug[i].words[w] | sil.words[w]);
      });
      const Mask near_sil = morph(sil, six_neighbourhood(), false);
      const Mask deep_sil = morph(sil, six_neighbourhood(), true);
      const Mask excess = combine(sil, [&](std::size_t w) { return cavity.words[w] & ~near_sil.words[w]; });
      const Mask missing = combine(sil, [&](std::size_t w) { return deep_sil.words[w] & ~cavity.words[w]; });
      ContainerCheck& cc = out.containers[std::size_t(i)];
      cc.cavity_mm3 = double(count(cavity)) * vox3;
      // Against the piece's voxels (the same discretisation as the cavity's): the voxel count of
      // a part differs from its mesh volume by up to half a voxel times the area of its flat faces.
      cc.silicone_mm3 = out.parts[std::size_t(i)].volume_mm3;
      cc.silicone_grid_mm3 = out.parts[std::size_t(i)].grid_volume_mm3;
      cc.volume_error_rel = cc.silicone_grid_mm3 > 0
                                ? std::abs(cc.cavity_mm3 - cc.silicone_grid_mm3) / cc.silicone_grid_mm3
                                : 1.0;
      cc.excess_mm3 = double(count(excess)) * vox3;
      cc.missing_mm3 = double(count(missing)) * vox3;
      // Where the outside gets in: with the piece a wall too, the outside flood reaches the piece's
      // voxels only through the holes of its container (and the pockets behind them).
      const Mask reached =
          combine(sil, [&](std::size_t w) { return sil.words[w] & container_out[i].words[w]; });
      if (count(reached) > 0) {
        const Mask walled =
            combine(sil, [&](std::size_t w) { return container_block[i].words[w] | sil.words[w]; });
        Mask out_walled(nx, ny, nz);
        flood(walled, out_walled, corner);
        const Mask near_out = morph(out_walled, six_neighbourhood(), false);
        const auto p = first_voxel(
            combine(sil, [&](std::size_t w) { return reached.words[w] & near_out.words[w]; }), frame);
        cc.open = p.has_value();
        if (p) cc.open_point = *p;
      }
      cc.pass = cc.volume_error_rel <= params.volume_tolerance_rel &&
                cc.excess_mm3 + cc.missing_mm3 <= params.volume_tolerance_rel * cc.silicone_grid_mm3;
    }
    out.stage_seconds.emplace_back("containers", timer.lap());

    // ---- c: leak check and channel connections ----------------------------------------------
    {
      LeakCheck& lc = out.leak;
      const Mask leak = combine(outside, [&](std::size_t w) { return outside.words[w] & m[Model].words[w]; });
      lc.leak_voxels = count(leak);
      lc.leak_mm3 = double(lc.leak_voxels) * vox3;
      if (const auto p = first_voxel(leak, frame)) lc.leak_point = *p;
      bool all_connected = true;
      for (std::size_t c = 0; c < channels.size(); ++c) {
        if (!is_resin(channels[c].kind)) continue;
        const Capsule& cap = grid_caps[c];
        std::vector<char> crossing(channels.size(), 0);
        for (std::size_t o = 0; o < channels.size(); ++o)
          crossing[o] = o != c && is_resin(channels[o].kind) &&
                        (overlaps(cap, grid_caps[o]) || overlaps(grid_caps[o], cap));
        // The capsule two voxels beyond the channel's radius: its own plug's voxels and one more
        // layer, which lies in the interior region at the start and outside at the end. Another
        // resin channel blocks it, unless the two cross: then they are one opening, and the way
        // out may go on through the other (a vent from a trap just below the sprue runs up beside
        // it, into its funnel).
        Vec3 lo{1e300, 1e300, 1e300}, hi{-1e300, -1e300, -1e300};
        for (std::size_t o = 0; o < channels.size(); ++o) {
          if (o != c && !crossing[o]) continue;
          const double r = grid_caps[o].max_radius() + 3;
          lo = core::min(lo, core::min(grid_caps[o].a, grid_caps[o].b()) - Vec3{r, r, r});
          hi = core::max(hi, core::max(grid_caps[o].a, grid_caps[o].b()) + Vec3{r, r, r});
        }
        const int i0 = std::max(0, int(std::floor(lo.x))), i1 = std::min(nx - 1, int(std::ceil(hi.x)));
        const int j0 = std::max(0, int(std::floor(lo.y))), j1 = std::min(ny - 1, int(std::ceil(hi.y)));
        const int k0 = std::max(0, int(std::floor(lo.z))), k1 = std::min(nz - 1, int(std::ceil(hi.z)));
        const int lx = i1 - i0 + 1, ly = j1 - j0 + 1, lz = k1 - k0 + 1;
        std::vector<std::uint8_t> state(std::size_t(std::max(0, lx)) * std::max(0, ly) * std::max(0, lz), 0);
        auto lidx = [&](int i, int j, int k) {
          return (std::size_t(k - k0) * std::size_t(ly) + std::size_t(j - j0)) * std::size_t(lx) +
                 std::size_t(i - i0);
        };
        auto passable = [&](int i, int j, int k) {
          const Vec3 p{double(i), double(j), double(k)};
          bool within = cap.excess(p) <= 2.0;
          for (std::size_t o = 0; !within && o < channels.size(); ++o)
            within = crossing[o] && grid_caps[o].excess(p) <= 2.0;
          if (!within) return false;
          if (m[Sil0].get(i, j, k) || m[Sil1].get(i, j, k) || m[Shell0].get(i, j, k) ||
              m[Shell1].get(i, j, k))
            return false;
          for (std::size_t o = 0; o < channels.size(); ++o)
            if (o != c && is_resin(channels[o].kind) && !crossing[o] && grid_caps[o].excess(p) <= 1.0)
              return false;
          return true;
        };
        std::vector<std::array<int, 3>> queue;
        for (int k = k0; k <= k1; ++k)
          for (int j = j0; j <= j1; ++j)
            for (int i = i0; i <= i1; ++i)
              if (interior.get(i, j, k) && cap.excess(Vec3{double(i), double(j), double(k)}) <= 2.0 &&
                  passable(i, j, k)) {
                state[lidx(i, j, k)] = 1;
                queue.push_back({i, j, k});
              }
        bool connected = false;
        for (std::size_t h = 0; h < queue.size() && !connected; ++h) {
          const auto [i, j, k] = queue[h];
          const int nb[6][3] = {{i - 1, j, k}, {i + 1, j, k}, {i, j - 1, k},
                                {i, j + 1, k}, {i, j, k - 1}, {i, j, k + 1}};
          for (const auto& q : nb) {
            if (q[0] < i0 || q[0] > i1 || q[1] < j0 || q[1] > j1 || q[2] < k0 || q[2] > k1) continue;
            auto& s = state[lidx(q[0], q[1], q[2])];
            if (s) continue;
            s = 2;
            if (!passable(q[0], q[1], q[2])) continue;
            if (outside.get(q[0], q[1], q[2])) {
              connected = true;
              break;
            }
            queue.push_back({q[0], q[1], q[2]});
          }
        }
        lc.channels.push_back({int(c), channels[c].kind, connected});
        all_connected = all_connected && connected;
      }
      lc.pass = lc.leak_voxels == 0 && all_connected;
    }
    out.stage_seconds.emplace_back("leak", timer.lap());
    if (cancelled()) return cancel_error();

    // ---- d: cavity fidelity -----------------------------------------------------------------
    progress.update("mold checks: cavity fidelity", 0);
    TriangleTree fin_tree;
    for (const auto& f : fins) fin_tree.add(f[0], f[1], f[2]);
    fin_tree.build();
    // Meshing rounds the crease where a slit meets the parting surface, which opens a hairline
    // wedge between the pieces along the slit's edge up to about two voxels wide.
    const double slit_margin = 2 * vb;
    const double fin_reach = 0.5 * in.fin_mm + slit_margin;
    // Prefilter: voxels within the reach plus one voxel of a fin triangle.
    Mask fin_zone(nx, ny, nz);
    for (const auto& f : fins) {
      const Vec3 a = frame.to_grid(f[0]), b = frame.to_grid(f[1]), c = frame.to_grid(f[2]);
      const STri t(SPoint(a.x, a.y, a.z), SPoint(b.x, b.y, b.z), SPoint(c.x, c.y, c.z));
      if (t.is_degenerate()) continue;
      const double r = fin_reach / vg + 1;
      const Vec3 lo = core::min(core::min(a, b), c) - Vec3{r, r, r},
                 hi = core::max(core::max(a, b), c) + Vec3{r, r, r};
      for (int k = std::max(0, int(std::floor(lo.z))); k <= std::min(nz - 1, int(std::ceil(hi.z))); ++k)
        for (int j = std::max(0, int(std::floor(lo.y))); j <= std::min(ny - 1, int(std::ceil(hi.y))); ++j)
          for (int i = std::max(0, int(std::floor(lo.x))); i <= std::min(nx - 1, int(std::ceil(hi.x))); ++i)
            if (!fin_zone.get(i, j, k) && CGAL::squared_distance(SPoint(i, j, k), t) <= r * r)
              fin_zone.set(i, j, k);
    }
    auto in_fin_zone = [&](const Vec3& p) {
      if (fin_tree.empty()) return false;
      const Vec3 g = frame.to_grid(p);
      if (!fin_zone.get_safe(int(std::lround(g.x)), int(std::lround(g.y)), int(std::lround(g.z))))
        return false;
      return fin_tree.distance(p) <= fin_reach;
    };
    // Slit balls bucketed on a grid of their largest diameter.
    std::unordered_map<std::uint64_t, std::vector<std::pair<Vec3, double>>> ball_cells;
    double ball_cell = 1;
    if (in.slit_balls) {
      for (const auto& b : *in.slit_balls) ball_cell = std::max(ball_cell, 2 * (b.second + slit_margin));
      for (const auto& b : *in.slit_balls) {
        const auto key = [&](const Vec3& p) {
          return (static_cast<std::uint64_t>(std::int64_t(std::floor(p.x / ball_cell)) & 0x1fffff) << 42) |
                 (static_cast<std::uint64_t>(std::int64_t(std::floor(p.y / ball_cell)) & 0x1fffff) << 21) |
                 static_cast<std::uint64_t>(std::int64_t(std::floor(p.z / ball_cell)) & 0x1fffff);
        };
        ball_cells[key(b.first)].push_back(b);
      }
    }
    auto in_slit_ball = [&](const Vec3& p) {
      if (ball_cells.empty()) return false;
      const std::int64_t cx = std::int64_t(std::floor(p.x / ball_cell)),
                         cy = std::int64_t(std::floor(p.y / ball_cell)),
                         cz = std::int64_t(std::floor(p.z / ball_cell));
      for (int dx = -1; dx <= 1; ++dx)
        for (int dy = -1; dy <= 1; ++dy)
          for (int dz = -1; dz <= 1; ++dz) {
            const std::uint64_t k = (static_cast<std::uint64_t>((cx + dx) & 0x1fffff) << 42) |
                                    (static_cast<std::uint64_t>((cy + dy) & 0x1fffff) << 21) |
                                    static_cast<std::uint64_t>((cz + dz) & 0x1fffff);
            const auto it = ball_cells.find(k);
            if (it == ball_cells.end()) continue;
            for (const auto& [c, r] : it->second)
              if (core::norm(p - c) <= r + slit_margin) return true;
          }
      return false;
    };
    auto excluded = [&](const Vec3& p) {
      for (std::size_t c = 0; c < channels.size(); ++c)
        if (is_resin(channels[c].kind) && world_caps[c].excess(p) <= 2.5 * vb) return true;
      return in_fin_zone(p) || in_slit_ball(p);
    };
    {
      CavityFidelity& cf = out.cavity;
      TriangleTree model_tree, cavity_tree;
      for (const auto& t : in.model->triangles)
        model_tree.add(in.model->vertices[t[0]], in.model->vertices[t[1]], in.model->vertices[t[2]]);
      // The space the resin fills: free voxels joined to the model through passages more than
      // two voxels wide between the silicone pieces (opened by one voxel). A hairline gap between the two
      // separately meshed pieces (their faces on the parting surface differ by a fraction of a
      // voxel) holds voxel centres here and there, and a flood fill would follow them far along
      // the parting surface; pressed together in the shell the pieces close it.
      // Nor do the voids resin reaches only through a slit count (a slit's edges and the
      // rounded creases where it meets the parting surface): the slits, to half the fin plus a
      // voxel from a fin and a voxel beyond a slit ball, block the flood.
      Mask slit_block(nx, ny, nz);
      const double slit_core = 0.5 * in.fin_mm + vb;
      tbb::parallel_for(0, nz, [&](int k) {
        for (int j = 0; j < ny; ++j)
          for (int i = 0; i < nx; ++i)
            if (fin_zone.get(i, j, k) && fin_tree.distance(frame.voxel_world(i, j, k)) <= slit_core)
              slit_block.set(i, j, k);
      });
      if (in.slit_balls)
        for (const auto& [c, r] : *in.slit_balls) {
          const Vec3 g = frame.to_grid(c);
          const double rg = (r + vb) / vg;
          for (int k = std::max(0, int(std::floor(g.z - rg)));
               k <= std::min(nz - 1, int(std::ceil(g.z + rg))); ++k)
            for (int j = std::max(0, int(std::floor(g.y - rg)));
                 j <= std::min(ny - 1, int(std::ceil(g.y + rg))); ++j)
              for (int i = std::max(0, int(std::floor(g.x - rg)));
                   i <= std::min(nx - 1, int(std::ceil(g.x + rg))); ++i)
                if (core::norm(Vec3{double(i), double(j), double(k)} - g) <= rg) slit_block.set(i, j, k);
        }
      Mask resin_space(nx, ny, nz);
      {
        const Mask pieces =
            combine(m[Sil0], [&](std::size_t w) { return m[Sil0].words[w] | m[Sil1].words[w]; });
        const Mask dilated = morph(pieces, six_neighbourhood(), false);
        const Mask narrowed = combine(dilated, [&](std::size_t w) {
          return dilated.words[w] | composite_block.words[w] | slit_block.words[w];
        });
        Mask reached(nx, ny, nz);
        flood_from(narrowed, reached, m[Model]);
        const Mask grown = morph(reached, six_neighbourhood(), false);
        // Not the resin channels: their walls are left out of the measure, and the silicone's
        // faces round a channel's mouth on ∂H would look like cavity far from M.
        // The model itself is resin space wherever a slit's block or a piece's one-voxel
        // dilation lies over it (a small model's slits block the flood within it).
        resin_space = combine(interior, [&](std::size_t w) {
          return (grown.words[w] | m[Model].words[w]) & interior.words[w];
        });
      }
      std::vector<Vec3> cavity_samples;
      std::vector<int> sample_piece;
      std::vector<Vec3> sample_normal;
      std::size_t cavity_triangles = 0;
      // The pieces' faces against each other or inside each other are not cavity (below).
      TriangleTree piece_tree[2];
      for (int i = 0; i < 2; ++i)
        for (const auto& t : parts[std::size_t(i)]->triangles)
          piece_tree[i].add(parts[std::size_t(i)]->vertices[t[0]], parts[std::size_t(i)]->vertices[t[1]],
                            parts[std::size_t(i)]->vertices[t[2]]);
      tbb::parallel_invoke([&] { piece_tree[0].build(); }, [&] { piece_tree[1].build(); });
      for (int i = 0; i < 2; ++i) {
        const core::Mesh& s = *parts[std::size_t(i)];
        std::vector<char> used(s.vertices.size(), 0);
        for (const auto& t : s.triangles) {
          const Vec3 a = s.vertices[t[0]], b = s.vertices[t[1]], c = s.vertices[t[2]];
          const Vec3 n = core::cross(b - a, c - a);
          const double len = core::norm(n);
          if (!(len > 0)) continue;
          const Vec3 probe = frame.to_grid((a + b + c) / 3.0 + n * (1.5 * vg / len));
          const int pi = int(std::lround(probe.x)), pj = int(std::lround(probe.y)),
                    pk = int(std::lround(probe.z));
          // A channel's wall bounds the cavity too: without it, the model round an oblique
          // channel mouth would find no cavity face near it. Its samples are not measured (they
          // lie next to the channel, and no resin space is beyond them).
          if (!resin_space.get_safe(pi, pj, pk) && !resin_plug.get_safe(pi, pj, pk)) continue;
          ++cavity_triangles;
          cavity_tree.add(a, b, c);
          for (int e = 0; e < 3; ++e)
            if (!used[t[e]])
              used[t[e]] = 1, cavity_samples.push_back(s.vertices[t[e]]), sample_piece.push_back(i),
              sample_normal.push_back(n / len);
          sample_triangle(a, b, c, vb, [&](const Vec3& p) {
            cavity_samples.push_back(p);
            sample_piece.push_back(i);
            sample_normal.push_back(n / len);
          });
        }
      }
      // A sample is cavity where resin lies beyond it (its own probe) and it is not inside the
      // other piece: a face across the crease where the parting surface meets M lies partly
      // against or within the other piece, whose faces there bound the cavity instead.
      {
        std::vector<char> against(cavity_samples.size(), 0);
        tbb::parallel_for(
            tbb::blocked_range<std::size_t>(0, cavity_samples.size(), 1024), [&](const auto& r) {
              for (std::size_t k = r.begin(); k != r.end(); ++k) {
                const Vec3 probe = frame.to_grid(cavity_samples[k] + sample_normal[k] * (1.5 * vg));
                const bool resin_beyond = resin_space.get_safe(
                    int(std::lround(probe.x)), int(std::lround(probe.y)), int(std::lround(probe.z)));
                const Vec3 g = frame.to_grid(cavity_samples[k]);
                const bool in_other = m[Sil0 + 1 - sample_piece[k]].get_safe(
                    int(std::lround(g.x)), int(std::lround(g.y)), int(std::lround(g.z)));
                const bool near_other =
                    piece_tree[1 - sample_piece[k]].distance(cavity_samples[k]) <= 0.5 * vb;
                against[k] = !resin_beyond || (in_other && !near_other);
              }
            });
        std::size_t kept = 0;
        for (std::size_t k = 0; k < cavity_samples.size(); ++k)
          if (!against[k]) cavity_samples[kept++] = cavity_samples[k];
        cavity_samples.resize(kept);
      }
      std::vector<Vec3> model_samples(in.model->vertices);
      for (const auto& t : in.model->triangles)
        sample_triangle(in.model->vertices[t[0]], in.model->vertices[t[1]], in.model->vertices[t[2]], vb,
                        [&](const Vec3& p) { model_samples.push_back(p); });
      tbb::parallel_invoke([&] { model_tree.build(); }, [&] { cavity_tree.build(); });
      cf.cavity_triangles = cavity_triangles;
      struct Stat {
        double max = 0, sum2 = 0;
        std::size_t n = 0, excluded = 0;
        Vec3 worst{};
      };
      auto measure = [&](const std::vector<Vec3>& samples, const TriangleTree& target) {
        tbb::combinable<Stat> acc;
        tbb::parallel_for(tbb::blocked_range<std::size_t>(0, samples.size(), 1024), [&](const auto& r) {
          Stat& s = acc.local();
          std::optional<SPoint> hint;  // samples come triangle by triangle: neighbours are near
          for (std::size_t i = r.begin(); i != r.end(); ++i) {
            if (excluded(samples[i])) {
              ++s.excluded;
              continue;
            }
            const double d = target.distance(samples[i], hint);
            ++s.n;
            s.sum2 += d * d;
            if (d > s.max) s.max = d, s.worst = samples[i];
          }
        });
        Stat total;
        acc.combine_each([&](const Stat& s) {
          total.n += s.n;
          total.excluded += s.excluded;
          total.sum2 += s.sum2;
          if (s.max > total.max) total.max = s.max, total.worst = s.worst;
        });
        return total;
      };
      Stat to_cavity, to_model;
      if (!cavity_tree.empty()) {
        tbb::parallel_invoke([&] { to_cavity = measure(model_samples, cavity_tree); },
                             [&] { to_model = measure(cavity_samples, model_tree); });
      }
      cf.model_samples = to_cavity.n;
      cf.cavity_samples = to_model.n;
      cf.excluded_samples = to_cavity.excluded + to_model.excluded;
      cf.model_to_cavity_max_mm = to_cavity.max;
      cf.model_to_cavity_rms_mm = to_cavity.n ? std::sqrt(to_cavity.sum2 / double(to_cavity.n)) : 0;
      cf.cavity_to_model_max_mm = to_model.max;
      cf.cavity_to_model_rms_mm = to_model.n ? std::sqrt(to_model.sum2 / double(to_model.n)) : 0;
      cf.max_mm = std::max(to_cavity.max, to_model.max);
      cf.worst_point = to_cavity.max >= to_model.max ? to_cavity.worst : to_model.worst;
      const double n = double(to_cavity.n + to_model.n);
      cf.rms_mm = n > 0 ? std::sqrt((to_cavity.sum2 + to_model.sum2) / n) : 0;
      cf.pass = !cavity_tree.empty() && to_cavity.n > 0 && cf.max_mm <= params.hausdorff_max_voxels * vb;
      if (cavity_tree.empty()) cf.max_mm = std::numeric_limits<double>::infinity();
    }
    out.stage_seconds.emplace_back("cavity fidelity", timer.lap());
    if (cancelled()) return cancel_error();

    // ---- e: printed walls -------------------------------------------------------------------
    progress.update("mold checks: printed walls", 0);
    {
      const double rho = nozzle / vg;
      const auto core_offsets = ball_offsets(rho * rho, true);
      const auto keep_offsets = ball_offsets((rho + 0.5) * (rho + 0.5), false);
      const auto far_offsets = ball_offsets((2 * rho + 1) * (2 * rho + 1), false);
      for (int p : {Shell0, Shell1, Meta0, Meta1}) {
        const Mask& part = m[p];
        const Mask core_mask = morph(part, core_offsets, true);
        const Mask kept = morph(core_mask, keep_offsets, false);
        WallCheck wc;
        wc.part = names[std::size_t(p)];
        struct Acc {
          long long lost = 0, thin = 0;
          bool has_point = false;
          Vec3 point{};
        };
        tbb::combinable<Acc> acc;
        tbb::parallel_for(tbb::blocked_range<int>(0, nz), [&](const auto& rk) {
          Acc& a = acc.local();
          for (int k = rk.begin(); k != rk.end(); ++k)
            for (int j = 0; j < ny; ++j) {
              const std::size_t row = part.row(j, k);
              for (int w = 0; w < part.wpr; ++w) {
                std::uint64_t lost = part.words[row + w] & ~kept.words[row + w];
                while (lost) {
                  const int i = w * 64 + std::countr_zero(lost);
                  lost &= lost - 1;
                  const Vec3 world = frame.voxel_world(i, j, k);
                  if (in_fin_zone(world)) continue;
                  ++a.lost;
                  bool near_core = false;
                  for (const auto& o : far_offsets)
                    if (core_mask.get_safe(i + o.dx, j + o.dy, k + o.dz)) {
                      near_core = true;
                      break;
                    }
                  if (!near_core) {
                    ++a.thin;
                    if (!a.has_point) a.has_point = true, a.point = world;
                  }
                }
              }
            }
        });
        Acc total;
        acc.combine_each([&](const Acc& a) {
          total.lost += a.lost;
          total.thin += a.thin;
          if (a.has_point && !total.has_point) total.has_point = true, total.point = a.point;
        });
        wc.opening_loss_mm3 = double(total.lost) * vox3;
        wc.thin_wall_mm3 = double(total.thin) * vox3;
        wc.thin_point = total.point;
        wc.pass = wc.thin_wall_mm3 <= params.thin_wall_max_mm3;
        out.walls.push_back(wc);
      }
    }
    out.stage_seconds.emplace_back("printed walls", timer.lap());
    if (cancelled()) return cancel_error();

    // ---- f: lift-off --------------------------------------------------------------------------
    progress.update("mold checks: lift-off", 0);
    for (int s = 0; s < 2; ++s) {
      const Mask deep_shell = morph(m[Shell0 + s], six_neighbourhood(), true);
      const Mask others = combine(m[Sil0], [&](std::size_t w) {
        return m[Shell1 - s].words[w] | m[Sil0].words[w] | m[Sil1].words[w];
      });
      const Mask deep_other = morph(others, six_neighbourhood(), true);
      struct Acc {
        long long voxels = 0, lines = 0;
        bool has_point = false;
        Vec3 point{};
      };
      tbb::combinable<Acc> acc;
      tbb::parallel_for(tbb::blocked_range<int>(0, ny), [&](const auto& rj) {
        Acc& a = acc.local();
        std::vector<std::uint64_t> seen(std::size_t(deep_shell.wpr)), blocked(std::size_t(deep_shell.wpr));
        for (int j = rj.begin(); j != rj.end(); ++j) {
          std::fill(seen.begin(), seen.end(), 0);
          std::fill(blocked.begin(), blocked.end(), 0);
          for (int step = 0; step < nz; ++step) {
            const int k = s == 0 ? nz - 1 - step : step;  // shell 0 moves towards +k: look from +k down
            const std::size_t row = deep_shell.row(j, k);
            for (int w = 0; w < deep_shell.wpr; ++w) {
              seen[std::size_t(w)] |= deep_other.words[row + w];
              const std::uint64_t b = deep_shell.words[row + w] & seen[std::size_t(w)];
              if (b) {
                a.voxels += std::popcount(b);
                blocked[std::size_t(w)] |= b;
                if (!a.has_point)
                  a.has_point = true, a.point = frame.voxel_world(w * 64 + std::countr_zero(b), j, k);
              }
            }
          }
          for (auto b : blocked) a.lines += std::popcount(b);
        }
      });
      Acc total;
      acc.combine_each([&](const Acc& a) {
        total.voxels += a.voxels;
        total.lines += a.lines;
        if (a.has_point && !total.has_point) total.has_point = true, total.point = a.point;
      });
      LiftCheck& lc = out.lift[std::size_t(s)];
      lc.shell = s;
      lc.blocked_voxels = total.voxels;
      lc.blocked_volume_mm3 = double(total.voxels) * vox3;
      lc.blocked_lines = total.lines;
      lc.blocked_area_mm2 = double(total.lines) * vg * vg;
      lc.blocked_point = total.point;
      lc.pass = lc.blocked_area_mm2 <= params.undercut_max_mm2;
    }
    out.stage_seconds.emplace_back("lift-off", timer.lap());

    // ---- g: silicone topology ---------------------------------------------------------------
    for (int i = 0; i < 2; ++i) {
      SiliconeTopology& st = out.silicone_topology[std::size_t(i)];
      st.piece = i;
      st.shells = out.parts[std::size_t(i)].shells;
      st.genus = out.parts[std::size_t(i)].genus;
      for (const auto& c : channels) st.declared_through += c.through[std::size_t(i)];
      st.pass = st.shells == 1 && st.genus == st.declared_through;
    }

    // ---- h: silicone thickness (M2) ---------------------------------------------------------
    progress.update("mold checks: silicone thickness", 0);
    for (int i = 0; i < 2; ++i) {
      out.silicone_thickness[std::size_t(i)] = thickness(m[Sil0 + i], frame, params.thin_silicone_mm, i);
      if (cancelled()) return cancel_error();
    }
    out.stage_seconds.emplace_back("silicone thickness", timer.lap());
    progress.update("mold checks: silicone thickness", 1);
  } catch (const std::bad_alloc&) {
    return fail(ErrorCode::Internal, "mold checks ran out of memory; lower max_grid_mvoxels");
  } catch (const std::exception& e) {
    return fail(ErrorCode::Internal, std::string("mold checks failed: ") + e.what());
  }

  // ---- verdict ----------------------------------------------------------------------------
  auto& f = out.failures;
  for (const auto& p : out.parts) {
    if (p.pass) continue;
    std::string why;
    if (!p.closed) why += " not closed,";
    if (!p.manifold) why += " not manifold,";
    if (!p.outward) why += " not outward,";
    if (p.self_intersections > 0)
      why += " " + std::to_string(p.self_intersections) + " self-intersecting face pairs,";
    why.pop_back();
    f.push_back(p.name + " is" + why + ".");
  }
  for (int i = 0; i < 2; ++i) {
    const auto& c = out.containers[std::size_t(i)];
    if (!c.pass)
      f.push_back("shell_" + std::to_string(i + 1) + " ∪ metamold_" + std::to_string(i + 1) + " encloses " +
                  fmt_mm(c.cavity_mm3, 1) + " mm³ but silicone_" + std::to_string(i + 1) + " is " +
                  fmt_mm(c.silicone_grid_mm3, 1) + " mm³ (" + fmt_mm(100 * c.volume_error_rel, 2) + " %; " +
                  fmt_mm(c.excess_mm3, 1) + " mm³ of cavity outside the piece, " + fmt_mm(c.missing_mm3, 1) +
                  " mm³ of the piece outside the cavity)" +
                  (c.open ? ", open to the outside at (" + fmt_mm(c.open_point.x, 2) + ", " +
                                fmt_mm(c.open_point.y, 2) + ", " + fmt_mm(c.open_point.z, 2) + ") mm"
                          : std::string()) +
                  ".");
  }
  if (out.leak.leak_voxels > 0) {
    const auto& p = out.leak.leak_point;
    f.push_back("the assembled mold leaks: with every resin channel plugged, the outside reaches " +
                fmt_mm(out.leak.leak_mm3, 1) + " mm³ inside the model, e.g. at (" + fmt_mm(p.x, 2) + ", " +
                fmt_mm(p.y, 2) + ", " + fmt_mm(p.z, 2) + ") mm.");
  }
  for (const auto& c : out.leak.channels)
    if (!c.connected)
      f.push_back("resin channel " + std::to_string(c.index) + " (" + std::string(to_string(c.kind)) +
                  ") does not connect the cavity to the outside.");
  if (!out.cavity.pass) {
    const auto& c = out.cavity;
    if (c.cavity_triangles == 0)
      f.push_back("no silicone surface faces the model's cavity.");
    else
      f.push_back("the cavity differs from the model by up to " + fmt_mm(c.max_mm) + " mm (limit " +
                  fmt_mm(params.hausdorff_max_voxels * vb) + " mm) near (" + fmt_mm(c.worst_point.x, 2) +
                  ", " + fmt_mm(c.worst_point.y, 2) + ", " + fmt_mm(c.worst_point.z, 2) + ") mm.");
  }
  for (const auto& w : out.walls)
    if (!w.pass)
      f.push_back(w.part + " has " + fmt_mm(w.thin_wall_mm3, 2) + " mm³ of wall thinner than " +
                  fmt_mm(2 * nozzle, 2) + " mm, e.g. at (" + fmt_mm(w.thin_point.x, 2) + ", " +
                  fmt_mm(w.thin_point.y, 2) + ", " + fmt_mm(w.thin_point.z, 2) + ") mm.");
  for (const auto& l : out.lift)
    if (!l.pass)
      f.push_back("shell_" + std::to_string(l.shell + 1) + " cannot lift off along " +
                  (l.shell == 0 ? "+" : "−") + "lift_axis: " + fmt_mm(l.blocked_area_mm2, 2) +
                  " mm² of undercut, e.g. at (" + fmt_mm(l.blocked_point.x, 2) + ", " +
                  fmt_mm(l.blocked_point.y, 2) + ", " + fmt_mm(l.blocked_point.z, 2) + ") mm.");
  for (const auto& t : out.silicone_topology)
    if (!t.pass)
      f.push_back("silicone_" + std::to_string(t.piece + 1) + " has " + std::to_string(t.shells) +
                  " shell(s) of genus " + std::to_string(t.genus) + " but its channels declare " +
                  std::to_string(t.declared_through) + " through-tunnel(s) in one shell.");
  out.pass = f.empty();
  return out;
}

namespace {
nlohmann::json vec_json(const Vec3& v) {
  return {v.x, v.y, v.z};
}
}  // namespace

nlohmann::json to_json(const MoldChecks& c) {
  nlohmann::json j;
  j["pass"] = c.pass;
  j["failures"] = c.failures;
  j["warnings"] = c.warnings;
  j["voxel_mm"] = c.voxel_mm;
  j["grid_voxel_mm"] = c.grid_voxel_mm;
  j["nozzle_mm"] = c.nozzle_mm;
  j["grid_size"] = c.grid_size;
  for (const auto& p : c.parts)
    j["parts"].push_back({{"name", p.name},
                          {"triangles", p.triangles},
                          {"closed", p.closed},
                          {"manifold", p.manifold},
                          {"outward", p.outward},
                          {"self_intersections", p.self_intersections},
                          {"shells", p.shells},
                          {"genus", p.genus},
                          {"volume_mm3", p.volume_mm3},
                          {"grid_volume_mm3", p.grid_volume_mm3},
                          {"area_mm2", p.area_mm2},
                          {"bbox_min", vec_json(p.bbox.min)},
                          {"bbox_max", vec_json(p.bbox.max)},
                          {"pass", p.pass}});
  for (std::size_t i = 0; i < 2; ++i) {
    const auto& k = c.containers[i];
    j["containers"].push_back({{"container", i},
                               {"cavity_mm3", k.cavity_mm3},
                               {"silicone_mm3", k.silicone_mm3},
                               {"silicone_grid_mm3", k.silicone_grid_mm3},
                               {"volume_error_rel", k.volume_error_rel},
                               {"excess_mm3", k.excess_mm3},
                               {"missing_mm3", k.missing_mm3},
                               {"pass", k.pass}});
    if (k.open) j["containers"].back()["open_point"] = vec_json(k.open_point);
  }
  nlohmann::json ch = nlohmann::json::array();
  for (const auto& x : c.leak.channels)
    ch.push_back({{"index", x.index}, {"kind", to_string(x.kind)}, {"connected", x.connected}});
  j["leak"] = {{"leak_voxels", c.leak.leak_voxels},
               {"leak_mm3", c.leak.leak_mm3},
               {"leak_point", vec_json(c.leak.leak_point)},
               {"resin_channels", ch},
               {"pass", c.leak.pass}};
  const auto& f = c.cavity;
  j["cavity"] = {
      {"hausdorff_mm", std::isfinite(f.max_mm) ? nlohmann::json(f.max_mm) : nlohmann::json(nullptr)},
      {"rms_mm", f.rms_mm},
      {"model_to_cavity_max_mm", f.model_to_cavity_max_mm},
      {"model_to_cavity_rms_mm", f.model_to_cavity_rms_mm},
      {"cavity_to_model_max_mm", f.cavity_to_model_max_mm},
      {"cavity_to_model_rms_mm", f.cavity_to_model_rms_mm},
      {"worst_point", vec_json(f.worst_point)},
      {"model_samples", f.model_samples},
      {"cavity_samples", f.cavity_samples},
      {"excluded_samples", f.excluded_samples},
      {"cavity_triangles", f.cavity_triangles},
      {"pass", f.pass}};
  for (const auto& w : c.walls)
    j["walls"].push_back({{"part", w.part},
                          {"opening_loss_mm3", w.opening_loss_mm3},
                          {"thin_wall_mm3", w.thin_wall_mm3},
                          {"thin_point", vec_json(w.thin_point)},
                          {"pass", w.pass}});
  for (const auto& l : c.lift)
    j["lift"].push_back({{"shell", l.shell + 1},
                         {"blocked_voxels", l.blocked_voxels},
                         {"blocked_volume_mm3", l.blocked_volume_mm3},
                         {"blocked_lines", l.blocked_lines},
                         {"blocked_area_mm2", l.blocked_area_mm2},
                         {"blocked_point", vec_json(l.blocked_point)},
                         {"pass", l.pass}});
  for (const auto& t : c.silicone_topology)
    j["silicone_topology"].push_back({{"piece", t.piece + 1},
                                      {"shells", t.shells},
                                      {"genus", t.genus},
                                      {"declared_through", t.declared_through},
                                      {"pass", t.pass}});
  for (const auto& t : c.silicone_thickness)
    j["silicone_thickness"].push_back({{"piece", t.piece + 1},
                                       {"min_thickness_mm", t.min_thickness_mm},
                                       {"min_at_least", t.min_at_least},
                                       {"min_point", vec_json(t.min_point)},
                                       {"p1_thickness_mm", t.p1_thickness_mm},
                                       {"p1_at_least", t.p1_at_least},
                                       {"thin_volume_mm3", t.thin_volume_mm3},
                                       {"thin_fraction", t.thin_fraction}});
  nlohmann::json times = nlohmann::json::object();
  for (const auto& [stage, s] : c.stage_seconds) times[stage] = s;
  j["stage_seconds"] = times;
  return j;
}

}  // namespace moldcell::planner
