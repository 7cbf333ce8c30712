#include <moldcell/planner/mold_solids.hpp>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <numbers>
#include <numeric>
#include <optional>
#include <random>
#include <unordered_map>

#include <fmt/format.h>
#include <openvdb/tools/Composite.h>
#include <openvdb/tools/LevelSetUtil.h>
#include <openvdb/tools/Morphology.h>
#include <openvdb/tools/TopologyToLevelSet.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_invoke.h>

#include <moldcell/core/validate.hpp>
#include <moldcell/planner/boundary_partition.hpp>
#include <moldcell/planner/plan.hpp>
#include <moldcell/planner/pour_analysis.hpp>

#include "digital_topology.hpp"
#include "level_set.hpp"
#include "stopwatch.hpp"

namespace moldcell::planner {

void describe(MoldSolidParams& p, core::FieldVisitor& v) {
  v.field("voxel_mm", p.voxel_mm, {.min = 0.02, .max = 10});
  v.field("max_voxels", p.max_voxels, {.min = 1e5, .max = 2e9});
  v.field("wall_mm", p.wall_mm, {.min = 1, .max = 50});
  v.field("fin_mm", p.fin_mm, {.min = 0.2, .max = 10});
  v.field("noise_amplitude_mm", p.noise_amplitude_mm, {.min = 0, .max = 10});
  v.field("noise_wavelength_mm", p.noise_wavelength_mm, {.min = 1, .max = 500});
  v.field("noise_fade_mm", p.noise_fade_mm, {.min = 0, .max = 50});
  v.field("noise_seed", p.noise_seed, {.min = 0, .max = 1e9});
  v.field("sprue_diameter_mm", p.sprue_diameter_mm, {.min = 1, .max = 50});
  v.field("vent_diameter_mm", p.vent_diameter_mm, {.min = 1, .max = 20});
  v.field("silicone_funnel_diameter_mm", p.silicone_funnel_diameter_mm, {.min = 2, .max = 50});
  v.field("silicone_vent_diameter_mm", p.silicone_vent_diameter_mm, {.min = 1, .max = 20});
  v.field("funnel_top_diameter_mm", p.funnel_top_diameter_mm, {.min = 0, .max = 100});
  v.field("funnel_length_mm", p.funnel_length_mm, {.min = 0, .max = 100});
  v.field("keys", p.keys, {.min = 0, .max = 12});
  v.field("key_diameter_mm", p.key_diameter_mm, {.min = 1, .max = 30});
  v.field("key_height_mm", p.key_height_mm, {.min = 0.5, .max = 30});
  v.field("key_clearance_mm", p.key_clearance_mm, {.min = 0, .max = 1});
  v.field("band_notches", p.band_notches, {.min = 0, .max = 2});
  v.field("notch_width_mm", p.notch_width_mm, {.min = 1, .max = 30});
  v.field("notch_depth_mm", p.notch_depth_mm, {.min = 0.2, .max = 10});
  v.field("adaptivity", p.adaptivity, {.min = 0, .max = 1});
  v.field("parting_overlap_voxels", p.parting_overlap_voxels, {.min = 0, .max = 2});
  v.field("min_crumb_mm3", p.min_crumb_mm3, {.min = 0, .max = 1e6});
  v.choice("outer_surface", p.outer_surface, {"hull", "height_field"});
  v.field("outer_offset_mm", p.outer_offset_mm, {.min = 1, .max = 100});
}

std::string_view to_string(ChannelKind kind) {
  switch (kind) {
    case ChannelKind::ResinSprue:
      return "resin_sprue";
    case ChannelKind::ResinVent:
      return "resin_vent";
    case ChannelKind::SiliconeFunnel:
      return "silicone_funnel";
    case ChannelKind::SiliconeVent:
      return "silicone_vent";
  }
  return "?";
}

namespace {

using openvdb::Vec3d;
using vdb::Grid;

double smoothstep(double e0, double e1, double x) {
  const double t = std::clamp((x - e0) / (e1 - e0), 0.0, 1.0);
  return t * t * (3 - 2 * t);
}

// An orthonormal frame whose third axis is `axis`.
struct Frame {
  Vec3d a, b, c;
  explicit Frame(const core::Vec3& axis) {
    c = vdb::to_vdb(core::normalized(axis));
    const Vec3d helper = std::abs(c.x()) < 0.9 ? Vec3d(1, 0, 0) : Vec3d(0, 1, 0);
    a = helper.cross(c);
    a.normalize();
    b = c.cross(a);
  }
};

// 2D convex hull (Andrew's monotone chain), counter-clockwise.
std::vector<core::Vec2> convex_hull_2d(std::vector<core::Vec2> p) {
  std::sort(p.begin(), p.end(),
            [](const auto& u, const auto& v) { return u.x < v.x || (u.x == v.x && u.y < v.y); });
  if (p.size() < 3) return p;
  std::vector<core::Vec2> h(2 * p.size());
  std::size_t k = 0;
  for (std::size_t i = 0; i < p.size(); ++i) {
    while (k >= 2 && core::cross(h[k - 1] - h[k - 2], p[i] - h[k - 2]) <= 0) --k;
    h[k++] = p[i];
  }
  for (std::size_t i = p.size() - 1, t = k + 1; i > 0; --i) {
    while (k >= t && core::cross(h[k - 1] - h[k - 2], p[i - 1] - h[k - 2]) <= 0) --k;
    h[k++] = p[i - 1];
  }
  h.resize(k - 1);
  return h;
}

// Signed distance to a convex counter-clockwise polygon (negative inside).
double convex_polygon_sdf(const std::vector<core::Vec2>& poly, const core::Vec2& q) {
  double inside = -std::numeric_limits<double>::infinity();
  double outside = std::numeric_limits<double>::infinity();
  bool out = false;
  for (std::size_t i = 0; i < poly.size(); ++i) {
    const auto& a = poly[i];
    const auto& b = poly[(i + 1) % poly.size()];
    const core::Vec2 e = b - a;
    const double len = core::norm(e);
    if (len == 0) continue;
    const double side = core::cross(e, q - a) / len;  // > 0 inside (left of the edge)
    inside = std::max(inside, -side);
    if (side < 0) out = true;
    const double t = std::clamp(core::dot(q - a, e) / (len * len), 0.0, 1.0);
    outside = std::min(outside, core::norm(q - (a + e * t)));
  }
  return out ? outside : inside;
}

// Ken Perlin's improved gradient noise in 3D, in [-1, 1] (about ±0.9 in practice).
class Noise {
 public:
  explicit Noise(int seed) {
    std::iota(perm_.begin(), perm_.begin() + 256, 0);
    std::mt19937 rng(static_cast<std::uint32_t>(seed));
    std::shuffle(perm_.begin(), perm_.begin() + 256, rng);
    for (int i = 0; i < 256; ++i) perm_[256 + i] = perm_[i];
  }
  double operator()(double x, double y, double z) const {
    const int X = static_cast<int>(std::floor(x)) & 255, Y = static_cast<int>(std::floor(y)) & 255,
              Z = static_cast<int>(std::floor(z)) & 255;
    x -= std::floor(x);
    y -= std::floor(y);
    z -= std::floor(z);
    const double u = fade(x), v = fade(y), w = fade(z);
    const int A = perm_[X] + Y, AA = perm_[A] + Z, AB = perm_[A + 1] + Z;
    const int B = perm_[X + 1] + Y, BA = perm_[B] + Z, BB = perm_[B + 1] + Z;
    return lerp(
        w,
        lerp(v, lerp(u, grad(perm_[AA], x, y, z), grad(perm_[BA], x - 1, y, z)),
             lerp(u, grad(perm_[AB], x, y - 1, z), grad(perm_[BB], x - 1, y - 1, z))),
        lerp(v, lerp(u, grad(perm_[AA + 1], x, y, z - 1), grad(perm_[BA + 1], x - 1, y, z - 1)),
             lerp(u, grad(perm_[AB + 1], x, y - 1, z - 1), grad(perm_[BB + 1], x - 1, y - 1, z - 1))));
  }

 private:
  static double fade(double t) { return t * t * t * (t * (t * 6 - 15) + 10); }
  static double lerp(double t, double a, double b) { return a + t * (b - a); }
  static double grad(int hash, double x, double y, double z) {
    const int h = hash & 15;
    const double u = h < 8 ? x : y, v = h < 4 ? y : (h == 12 || h == 14 ? x : z);
    return ((h & 1) ? -u : u) + ((h & 2) ? -v : v);
  }
  std::array<int, 512> perm_{};
};

// Squared Euclidean distance transform along one line (Felzenszwalb–Huttenlocher), in place.
void edt_1d(float* f, std::size_t n, std::size_t stride, std::vector<float>& d, std::vector<int>& v,
            std::vector<float>& z) {
  constexpr float inf = std::numeric_limits<float>::infinity();
  int k = 0;
  v[0] = 0;
  z[0] = -inf;
  z[1] = inf;
  for (int q = 1; q < static_cast<int>(n); ++q) {
    if (f[q * stride] == inf) continue;
    if (f[v[k] * stride] == inf) {
      v[k] = q;
      continue;
    }
    float s;
    while (true) {
      const int p = v[k];
      s = ((f[q * stride] + float(q) * q) - (f[p * stride] + float(p) * p)) / (2.0f * (q - p));
      if (s > z[k] || k == 0) break;
      --k;
    }
    if (s <= z[k] && k == 0) {
      v[0] = q;
      z[1] = inf;
      continue;
    }
    ++k;
    v[k] = q;
    z[k] = s;
    z[k + 1] = inf;
  }
  if (f[v[0] * stride] == inf) return;  // no seed on this line
  k = 0;
  for (int q = 0; q < static_cast<int>(n); ++q) {
    while (z[k + 1] < q) ++k;
    const float dq = float(q - v[k]);
    d[q] = dq * dq + f[v[k] * stride];
  }
  for (std::size_t q = 0; q < n; ++q) f[q * stride] = d[q];
}

// A dense scalar grid over a box (cell centres at origin + (i, j, k) · h).
struct Dense {
  Vec3d origin;
  double h = 1;
  int n[3] = {0, 0, 0};
  std::vector<float> v;
  std::size_t at(int i, int j, int k) const { return (static_cast<std::size_t>(k) * n[1] + j) * n[0] + i; }
  float sample(const Vec3d& p) const {
    double f[3];
    int i0[3];
    for (int a = 0; a < 3; ++a) {
      const double x = std::clamp((p[a] - origin[a]) / h, 0.0, n[a] - 1.000001);
      i0[a] = static_cast<int>(x);
      f[a] = x - i0[a];
    }
    double r = 0;
    for (int c = 0; c < 8; ++c) {
      const int di = c & 1, dj = (c >> 1) & 1, dk = (c >> 2) & 1;
      const double w = (di ? f[0] : 1 - f[0]) * (dj ? f[1] : 1 - f[1]) * (dk ? f[2] : 1 - f[2]);
      r += w * v[at(std::min(i0[0] + di, n[0] - 1), std::min(i0[1] + dj, n[1] - 1),
                    std::min(i0[2] + dk, n[2] - 1))];
    }
    return static_cast<float>(r);
  }
};

// Distance (mm) to the nearest seed cell, for every cell: seeds 0, others +inf on input.
void distance_transform(Dense& g) {
  const int nmax = std::max({g.n[0], g.n[1], g.n[2]});
  const std::size_t strides[3] = {1, static_cast<std::size_t>(g.n[0]),
                                  static_cast<std::size_t>(g.n[0]) * g.n[1]};
  for (int axis = 0; axis < 3; ++axis) {
    const int a1 = (axis + 1) % 3, a2 = (axis + 2) % 3;
    tbb::parallel_for(0, g.n[a2], [&](int j2) {
      std::vector<float> d(nmax);
      std::vector<int> v(nmax);
      std::vector<float> z(nmax + 1);
      for (int j1 = 0; j1 < g.n[a1]; ++j1) {
        int idx[3];
        idx[axis] = 0;
        idx[a1] = j1;
        idx[a2] = j2;
        edt_1d(&g.v[g.at(idx[0], idx[1], idx[2])], g.n[axis], strides[axis], d, v, z);
      }
    });
  }
  for (auto& x : g.v) x = std::sqrt(x) * static_cast<float>(g.h);
}

// Box blur of a dense grid (one pass of 3×3×3).
void blur(Dense& g) {
  std::vector<float> out(g.v.size());
  tbb::parallel_for(0, g.n[2], [&](int k) {
    for (int j = 0; j < g.n[1]; ++j)
      for (int i = 0; i < g.n[0]; ++i) {
        double s = 0;
        int c = 0;
        for (int dk = -1; dk <= 1; ++dk)
          for (int dj = -1; dj <= 1; ++dj)
            for (int di = -1; di <= 1; ++di) {
              const int x = i + di, y = j + dj, z = k + dk;
              if (x < 0 || y < 0 || z < 0 || x >= g.n[0] || y >= g.n[1] || z >= g.n[2]) continue;
              s += g.v[g.at(x, y, z)];
              ++c;
            }
        out[g.at(i, j, k)] = static_cast<float>(s / c);
      }
  });
  g.v = std::move(out);
}

// The partition of the silicone as the tets cut it: the escape side of the tet points
// interpolated linearly in every tet, whose ½ level passes through the midpoints of the parting
// edges exactly as the membranes were extracted (membrane_mesh.hpp). As a field in mm, positive
// on side 1, on a dense grid of about `cells` cells: in a tet the parting surface crosses, the
// distance to its plane there; elsewhere half the difference of the distances to the nearest
// cells of each side (so the field has the tets' topology at the grid's resolution); then
// smoothed by two box blurs, as the membranes were smoothed.
Dense side_field(const TetVolume& vol, const std::vector<std::uint8_t>& point_side, const core::BBox& box,
                 double cells) {
  Dense g;
  const core::Vec3 size = box.size();
  g.h = std::cbrt(size.x * size.y * size.z / cells);
  g.origin = vdb::to_vdb(box.min) - Vec3d(g.h);
  for (int a = 0; a < 3; ++a) g.n[a] = static_cast<int>(std::ceil(size[a] / g.h)) + 3;
  const std::size_t total = static_cast<std::size_t>(g.n[0]) * g.n[1] * g.n[2];
  constexpr float inf = std::numeric_limits<float>::infinity();
  constexpr float none = std::numeric_limits<float>::quiet_NaN();
  // Per cell: the side (+1/−1) of the tet holding its centre, and where that tet is crossed by
  // the parting surface the exact distance to it.
  std::vector<float> exact(total, none);
  std::vector<std::int8_t> side(total, 0);
  for (const auto& t : vol.tets) {
    Vec3d p[4];
    double s[4];
    core::BBox tb;
    for (int c = 0; c < 4; ++c) {
      p[c] = vdb::to_vdb(vol.points[t[c]]);
      s[c] = point_side[t[c]] == 1 ? 0.5 : -0.5;
      tb.extend(vol.points[t[c]]);
    }
    const int ones = (s[0] > 0) + (s[1] > 0) + (s[2] > 0) + (s[3] > 0);
    // Barycentric coordinates λ1..λ3: with the edges p_c − p0 as the rows of A, x − p0 = Aᵀλ,
    // so λ = (A⁻¹)ᵀ (x − p0).
    const openvdb::math::Mat3d a(p[1] - p[0], p[2] - p[0], p[3] - p[0]);
    const double det = a.det();
    if (std::abs(det) < 1e-18) continue;
    const openvdb::math::Mat3d inv = a.inverse();
    // f(x) = Σ λ_c s_c is linear; its gradient gives the distance to the ½ level's plane.
    const Vec3d grad = inv * Vec3d(s[1] - s[0], s[2] - s[0], s[3] - s[0]);
    const double glen = grad.length();
    int lo[3], hi[3];
    for (int ax = 0; ax < 3; ++ax) {
      lo[ax] = std::max(0, static_cast<int>(std::ceil((tb.min[ax] - g.origin[ax]) / g.h)));
      hi[ax] = std::min(g.n[ax] - 1, static_cast<int>(std::floor((tb.max[ax] - g.origin[ax]) / g.h)));
    }
    for (int k = lo[2]; k <= hi[2]; ++k)
      for (int j = lo[1]; j <= hi[1]; ++j)
        for (int i = lo[0]; i <= hi[0]; ++i) {
          const Vec3d x = g.origin + Vec3d(i, j, k) * g.h;
          const Vec3d l = inv.transpose() * (x - p[0]);
          const double l0 = 1 - l[0] - l[1] - l[2];
          if (l0 < -1e-9 || l[0] < -1e-9 || l[1] < -1e-9 || l[2] < -1e-9) continue;
          const std::size_t c = g.at(i, j, k);
          if (ones == 0 || ones == 4 || glen <= 0) {
            side[c] = ones == 4 ? 1 : -1;
            continue;
          }
          const double f = l0 * s[0] + l[0] * s[1] + l[1] * s[2] + l[2] * s[3];
          exact[c] = static_cast<float>(f / glen);
          side[c] = f >= 0 ? 1 : -1;
        }
  }
  Dense d[2];
  for (int k = 0; k < 2; ++k) {
    d[k] = g;
    d[k].v.assign(total, inf);
  }
  for (std::size_t c = 0; c < total; ++c)
    if (side[c] != 0) d[side[c] > 0 ? 0 : 1].v[c] = 0;
  distance_transform(d[0]);
  distance_transform(d[1]);
  g.v.resize(total);
  for (std::size_t c = 0; c < total; ++c)
    g.v[c] = std::isnan(exact[c]) ? 0.5f * (d[1].v[c] - d[0].v[c]) : exact[c];
  blur(g);
  blur(g);
  return g;
}

// The split of the shell: a height field t = height(u, v) over the plane ⟂ the lift axis,
// through the middle of the hull where the hull is and continued outwards from its silhouette.
class SplitSurface {
 public:
  /// `reach_mm`: how far lipschitz_near() must hold around a point.
  SplitSurface(const core::Mesh& hull, const Frame& frame, double cell_mm, double margin_mm, double reach_mm)
      : f_(frame) {
    double lo[2] = {1e300, 1e300}, hi[2] = {-1e300, -1e300};
    for (const auto& p : hull.vertices) {
      const Vec3d q = vdb::to_vdb(p);
      const double u = q.dot(f_.a), v = q.dot(f_.b);
      lo[0] = std::min(lo[0], u), hi[0] = std::max(hi[0], u);
      lo[1] = std::min(lo[1], v), hi[1] = std::max(hi[1], v);
    }
    h_ = cell_mm;
    u0_ = lo[0] - margin_mm;
    v0_ = lo[1] - margin_mm;
    nu_ = static_cast<int>((hi[0] - lo[0] + 2 * margin_mm) / h_) + 2;
    nv_ = static_cast<int>((hi[1] - lo[1] + 2 * margin_mm) / h_) + 2;
    const std::size_t n = static_cast<std::size_t>(nu_) * nv_;
    std::vector<float> top(n, -std::numeric_limits<float>::infinity()),
        bottom(n, std::numeric_limits<float>::infinity());
    for (const auto& t : hull.triangles) {
      Vec3d p[3];
      double uv[3][2];
      for (int k = 0; k < 3; ++k) {
        p[k] = vdb::to_vdb(hull.vertices[t[k]]);
        uv[k][0] = (p[k].dot(f_.a) - u0_) / h_;
        uv[k][1] = (p[k].dot(f_.b) - v0_) / h_;
      }
      const double area =
          (uv[1][0] - uv[0][0]) * (uv[2][1] - uv[0][1]) - (uv[2][0] - uv[0][0]) * (uv[1][1] - uv[0][1]);
      if (std::abs(area) < 1e-12) continue;
      const int i0 = std::max(0, static_cast<int>(std::floor(std::min({uv[0][0], uv[1][0], uv[2][0]}))));
      const int i1 = std::min(nu_ - 1, static_cast<int>(std::ceil(std::max({uv[0][0], uv[1][0], uv[2][0]}))));
      const int j0 = std::max(0, static_cast<int>(std::floor(std::min({uv[0][1], uv[1][1], uv[2][1]}))));
      const int j1 = std::min(nv_ - 1, static_cast<int>(std::ceil(std::max({uv[0][1], uv[1][1], uv[2][1]}))));
      for (int j = j0; j <= j1; ++j)
        for (int i = i0; i <= i1; ++i) {
          const double x = i, y = j;
          const double w1 =
              ((x - uv[0][0]) * (uv[2][1] - uv[0][1]) - (uv[2][0] - uv[0][0]) * (y - uv[0][1])) / area;
          const double w2 =
              ((uv[1][0] - uv[0][0]) * (y - uv[0][1]) - (x - uv[0][0]) * (uv[1][1] - uv[0][1])) / area;
          const double w0 = 1 - w1 - w2;
          if (w0 < -1e-9 || w1 < -1e-9 || w2 < -1e-9) continue;
          const double t_at = w0 * p[0].dot(f_.c) + w1 * p[1].dot(f_.c) + w2 * p[2].dot(f_.c);
          const std::size_t c = static_cast<std::size_t>(j) * nu_ + i;
          top[c] = std::max(top[c], static_cast<float>(t_at));
          bottom[c] = std::min(bottom[c], static_cast<float>(t_at));
        }
    }
    // Inside the footprint the middle of the hull; outside, the mean of the lowest and the
    // highest surface of slope 2 over the footprint's heights: a continuation no steeper than
    // about 63°, whose slope lipschitz_near() knows. (The nearest footprint cell's height would
    // rise as a cliff where two footprint cells of different heights are equally near.)
    height_.assign(n, 0.0f);
    footprint_.resize(n);
    for (std::size_t c = 0; c < n; ++c) {
      footprint_[c] = top[c] >= bottom[c];
      if (footprint_[c]) height_[c] = 0.5f * (top[c] + bottom[c]);
    }
    constexpr double continuation_slope = 2;
    std::vector<double> upper(n, std::numeric_limits<double>::infinity()),
        lower(n, -std::numeric_limits<double>::infinity());
    for (std::size_t c = 0; c < n; ++c)
      if (footprint_[c]) upper[c] = lower[c] = height_[c];
    for (int pass = 0; pass < 2; ++pass)
      for (int step = 0; step < 2; ++step) {
        const int dir = step == 0 ? 1 : -1;
        for (int jj = 0; jj < nv_; ++jj) {
          const int j = dir > 0 ? jj : nv_ - 1 - jj;
          for (int ii = 0; ii < nu_; ++ii) {
            const int i = dir > 0 ? ii : nu_ - 1 - ii;
            const std::size_t c = static_cast<std::size_t>(j) * nu_ + i;
            if (footprint_[c]) continue;
            for (const auto& [di, dj] : {std::pair{-dir, 0}, {0, -dir}, {-dir, -dir}, {dir, -dir}}) {
              const int x = i + di, y = j + dj;
              if (x < 0 || y < 0 || x >= nu_ || y >= nv_) continue;
              const std::size_t d = static_cast<std::size_t>(y) * nu_ + x;
              const double rise = continuation_slope * h_ * std::hypot(di, dj);
              upper[c] = std::min(upper[c], upper[d] + rise);
              lower[c] = std::max(lower[c], lower[d] - rise);
            }
          }
        }
      }
    for (std::size_t c = 0; c < n; ++c)
      if (!footprint_[c] && std::isfinite(upper[c]) && std::isfinite(lower[c]))
        height_[c] = static_cast<float>(0.5 * (upper[c] + lower[c]));
    // The steepest slope within `reach_mm` of each cell (from its eight neighbours, then a square
    // window), for lipschitz_near().
    std::vector<float> steep(n, 1.0f);
    for (int j = 0; j < nv_; ++j)
      for (int i = 0; i < nu_; ++i) {
        const std::size_t c = static_cast<std::size_t>(j) * nu_ + i;
        for (int dj = -1; dj <= 1; ++dj)
          for (int di = -1; di <= 1; ++di) {
            const int x = i + di, y = j + dj;
            if ((di == 0 && dj == 0) || x < 0 || y < 0 || x >= nu_ || y >= nv_) continue;
            const double g = std::abs(double(height_[static_cast<std::size_t>(y) * nu_ + x]) - height_[c]) /
                             (h_ * std::hypot(di, dj));
            steep[c] = std::max(steep[c], static_cast<float>(g));
          }
      }
    const int r = static_cast<int>(std::ceil(reach_mm / h_)) + 1;
    steep_.assign(n, 1.0f);
    for (int j = 0; j < nv_; ++j)
      for (int i = 0; i < nu_; ++i) {
        float m = 1.0f;
        for (int x = std::max(0, i - r); x <= std::min(nu_ - 1, i + r); ++x)
          m = std::max(m, steep[static_cast<std::size_t>(j) * nu_ + x]);
        steep_[static_cast<std::size_t>(j) * nu_ + i] = m;
      }
    std::vector<float> rows = steep_;
    for (int j = 0; j < nv_; ++j)
      for (int i = 0; i < nu_; ++i) {
        float m = 1.0f;
        for (int y = std::max(0, j - r); y <= std::min(nv_ - 1, j + r); ++y)
          m = std::max(m, rows[static_cast<std::size_t>(y) * nu_ + i]);
        steep_[static_cast<std::size_t>(j) * nu_ + i] = m;
      }
  }

  double height(double u, double v) const {
    const double x = std::clamp((u - u0_) / h_, 0.0, nu_ - 1.000001),
                 y = std::clamp((v - v0_) / h_, 0.0, nv_ - 1.000001);
    const int i = static_cast<int>(x), j = static_cast<int>(y);
    const double fx = x - i, fy = y - j;
    auto at = [&](int a, int b) {
      return height_[static_cast<std::size_t>(std::min(b, nv_ - 1)) * nu_ + std::min(a, nu_ - 1)];
    };
    return (1 - fy) * ((1 - fx) * at(i, j) + fx * at(i + 1, j)) +
           fy * ((1 - fx) * at(i, j + 1) + fx * at(i + 1, j + 1));
  }
  /// Signed distance-like value: > 0 above the split (the side of +lift axis).
  double operator()(const Vec3d& p) const {
    const double u = p.dot(f_.a), v = p.dot(f_.b);
    const double t = height(u, v);
    const double e = 0.5 * h_;
    const double gu = (height(u + e, v) - height(u - e, v)) / (2 * e),
                 gv = (height(u, v + e) - height(u, v - e)) / (2 * e);
    return (p.dot(f_.c) - t) / std::sqrt(1 + gu * gu + gv * gv);
  }
  /// A Lipschitz bound of the height over the split, p·c − height(u, v), within `reach_mm` of p
  /// (its slope is at most √2 × the steepest cell slope along the grid's diagonals). operator()
  /// divides that height by a local gradient of at least 1, so it is never further from zero, and
  /// vdb::sample may skip the cubes this bound keeps the split out of.
  double lipschitz_near(const Vec3d& p) const {
    const double x = std::clamp((p.dot(f_.a) - u0_) / h_, 0.0, nu_ - 1.0),
                 y = std::clamp((p.dot(f_.b) - v0_) / h_, 0.0, nv_ - 1.0);
    const double s = steep_[static_cast<std::size_t>(std::lround(y)) * nu_ + std::lround(x)];
    return std::sqrt(1 + 2 * s * s);
  }
  /// Cells on the footprint's boundary: (u, v) and the outward direction in the plane.
  std::vector<std::pair<core::Vec2, core::Vec2>> rim() const {
    std::vector<std::pair<core::Vec2, core::Vec2>> out;
    core::Vec2 centre{};
    std::size_t count = 0;
    for (int j = 0; j < nv_; ++j)
      for (int i = 0; i < nu_; ++i)
        if (footprint_[static_cast<std::size_t>(j) * nu_ + i]) {
          centre = centre + core::Vec2{u0_ + i * h_, v0_ + j * h_};
          ++count;
        }
    if (count == 0) return out;
    centre = centre * (1.0 / count);
    for (int j = 1; j + 1 < nv_; ++j)
      for (int i = 1; i + 1 < nu_; ++i) {
        const std::size_t c = static_cast<std::size_t>(j) * nu_ + i;
        if (!footprint_[c]) continue;
        if (footprint_[c - 1] && footprint_[c + 1] && footprint_[c - nu_] && footprint_[c + nu_]) continue;
        const core::Vec2 p{u0_ + i * h_, v0_ + j * h_};
        core::Vec2 d = p - centre;
        const double n = core::norm(d);
        if (n > 0) out.push_back({p, d * (1.0 / n)});
      }
    return out;
  }

 private:
  Frame f_;
  double h_ = 1, u0_ = 0, v0_ = 0;
  int nu_ = 0, nv_ = 0;
  std::vector<float> height_, steep_;
  std::vector<char> footprint_;
};

// Signed distance to a capsule from p0 to p1 of radius r that widens linearly to radius R over
// the last `funnel` mm before p1.
double channel_sdf(const Channel& c, const Vec3d& x) {
  const Vec3d p0 = vdb::to_vdb(c.start), p1 = vdb::to_vdb(c.end);
  const Vec3d d = p1 - p0;
  const double len = d.length();
  const double r = 0.5 * c.diameter_mm;
  if (len < 1e-9) return (x - p0).length() - r;
  const Vec3d u = d / len;
  const double s = std::clamp((x - p0).dot(u), 0.0, len);
  double radius = r;
  if (c.funnel_length_mm > 0 && c.funnel_diameter_mm > c.diameter_mm) {
    const double start = len - c.funnel_length_mm;
    if (s > start) radius = r + (s - start) / c.funnel_length_mm * (0.5 * c.funnel_diameter_mm - r);
  }
  return (x - (p0 + u * s)).length() - radius;
}

// The union of channels as a field, skipping those whose box is far from x.
struct ChannelSet {
  std::vector<Channel> channels;
  std::vector<core::BBox> boxes;
  explicit ChannelSet(std::vector<Channel> c) : channels(std::move(c)) {
    for (const auto& ch : channels) {
      core::BBox b;
      b.extend(ch.start);
      b.extend(ch.end);
      const double r = 0.5 * std::max(ch.diameter_mm, ch.funnel_diameter_mm);
      b.min = b.min - core::Vec3{r, r, r};
      b.max = b.max + core::Vec3{r, r, r};
      boxes.push_back(b);
    }
  }
  double operator()(const Vec3d& x, double far) const {
    double best = far;
    for (std::size_t i = 0; i < channels.size(); ++i) {
      const auto& b = boxes[i];
      const double dx = std::max({b.min.x - x.x(), 0.0, x.x() - b.max.x});
      const double dy = std::max({b.min.y - x.y(), 0.0, x.y() - b.max.y});
      const double dz = std::max({b.min.z - x.z(), 0.0, x.z() - b.max.z});
      if (std::sqrt(dx * dx + dy * dy + dz * dz) > best) continue;
      best = std::min(best, channel_sdf(channels[i], x));
    }
    return best;
  }
  core::BBox bounds() const {
    core::BBox all;
    for (const auto& b : boxes) {
      all.extend(b.min);
      all.extend(b.max);
    }
    return all;
  }
};

// A union of balls as a field, bucketed on a grid of the largest radius.
class SphereSet {
 public:
  SphereSet(std::vector<std::pair<Vec3d, double>> balls) : balls_(std::move(balls)) {
    for (const auto& [c, r] : balls_) {
      cell_ = std::max(cell_, 2 * r);
      box_.extend(vdb::from_vdb(c) - core::Vec3{r, r, r});
      box_.extend(vdb::from_vdb(c) + core::Vec3{r, r, r});
    }
    for (std::size_t i = 0; i < balls_.size(); ++i)
      buckets_[key(balls_[i].first)].push_back(static_cast<std::uint32_t>(i));
  }
  double operator()(const Vec3d& x, double far) const {
    double best = far;
    const auto k = cell_of(x);
    for (int dx = -1; dx <= 1; ++dx)
      for (int dy = -1; dy <= 1; ++dy)
        for (int dz = -1; dz <= 1; ++dz) {
          const auto it = buckets_.find(pack(k[0] + dx, k[1] + dy, k[2] + dz));
          if (it == buckets_.end()) continue;
          for (auto i : it->second) best = std::min(best, (x - balls_[i].first).length() - balls_[i].second);
        }
    return best;
  }
  bool empty() const { return balls_.empty(); }
  const core::BBox& bounds() const { return box_; }

 private:
  std::array<std::int64_t, 3> cell_of(const Vec3d& x) const {
    return {static_cast<std::int64_t>(std::floor(x.x() / cell_)),
            static_cast<std::int64_t>(std::floor(x.y() / cell_)),
            static_cast<std::int64_t>(std::floor(x.z() / cell_))};
  }
  static std::uint64_t pack(std::int64_t a, std::int64_t b, std::int64_t c) {
    return (static_cast<std::uint64_t>(a & 0x1fffff) << 42) |
           (static_cast<std::uint64_t>(b & 0x1fffff) << 21) | static_cast<std::uint64_t>(c & 0x1fffff);
  }
  std::uint64_t key(const Vec3d& x) const {
    const auto k = cell_of(x);
    return pack(k[0], k[1], k[2]);
  }
  std::vector<std::pair<Vec3d, double>> balls_;
  double cell_ = 1e-3;
  core::BBox box_;
  std::unordered_map<std::uint64_t, std::vector<std::uint32_t>> buckets_;
};

Grid::Ptr intersect(const Grid& a, const Grid& b) {
  return openvdb::tools::csgIntersectionCopy(a, b);
}
Grid::Ptr subtract(const Grid& a, const Grid& b) {
  return openvdb::tools::csgDifferenceCopy(a, b);
}
Grid::Ptr unite(const Grid& a, const Grid& b) {
  return openvdb::tools::csgUnionCopy(a, b);
}

// The handles a silicone piece has that its cut layout does not (where the voxel fins and the
// voxel partition miss each other by less than a voxel, a silicone bridge is left): a ball grown
// in the piece's voxels thickest first (digital_topology.hpp) leaves out the thinnest cut of each
// such handle; those cuts, widened to `radius_mm` on each side, come out of the piece and so
// become part of its metamold's fins. Parts of the piece the ball cannot reach at all (a lump
// its voxels hold apart, joined to the rest below a voxel) come back in `lumps`, the lumps' voxels
// grown by one (no other voxel of the piece is within one of them). Returns null when there is
// nothing to cut.
Grid::Ptr handle_cuts(const Grid& piece, double radius_mm, HandleCuts& stats,
                      std::vector<std::pair<core::Vec3, double>>& slit_balls, Grid::Ptr& lumps) {
  const double voxel = piece.voxelSize().x();
  openvdb::CoordBBox box = piece.evalActiveVoxelBoundingBox();
  if (box.empty()) return nullptr;
  box.expand(2);
  topology::VoxelGrid solid;
  for (int a = 0; a < 3; ++a) solid.n[a] = box.dim()[a];
  solid.inside.assign(solid.size(), 0);
  tbb::parallel_for(0, solid.n[2], [&](int k) {
    auto acc = piece.getConstAccessor();
    for (int j = 0; j < solid.n[1]; ++j)
      for (int i = 0; i < solid.n[0]; ++i)
        solid.inside[solid.at(i, j, k)] = acc.getValue(box.min() + openvdb::Coord(i, j, k)) < 0;
  });
  // Priority: the distance to the outside in half voxels.
  std::vector<std::uint16_t> priority(solid.size());
  {
    Dense d;
    d.h = 1;
    for (int a = 0; a < 3; ++a) d.n[a] = solid.n[a];
    d.v.resize(solid.size());
    for (std::size_t c = 0; c < solid.size(); ++c)
      d.v[c] = solid.inside[c] ? std::numeric_limits<float>::infinity() : 0.0f;
    distance_transform(d);
    for (std::size_t c = 0; c < solid.size(); ++c)
      priority[c] = static_cast<std::uint16_t>(std::min(2.0f * d.v[c], 65535.0f));
  }
  const topology::VoxelGrid ball = topology::grow_ball(solid, priority);
  priority = {};
  topology::VoxelGrid rest = solid;
  for (std::size_t c = 0; c < solid.size(); ++c) rest.inside[c] = solid.inside[c] && !ball.inside[c];
  int count = 0;
  const std::vector<int> id = topology::components_26(rest, &count);
  // A component of the rest touching the ball is a cut; one that does not is detached.
  std::vector<char> touches(count, 0);
  std::vector<std::size_t> size(count, 0);
  std::vector<Vec3d> sum(count, Vec3d(0));
  for (int k = 0; k < solid.n[2]; ++k)
    for (int j = 0; j < solid.n[1]; ++j)
      for (int i = 0; i < solid.n[0]; ++i) {
        const int c = id[solid.at(i, j, k)];
        if (c < 0) continue;
        ++size[c];
        sum[c] += piece.indexToWorld(box.min() + openvdb::Coord(i, j, k));
        if (!touches[c] && (topology::neighbourhood(ball, i, j, k) & ~(1u << 13))) touches[c] = 1;
      }
  openvdb::BoolGrid cuts(false);
  cuts.setTransform(piece.transform().copy());
  auto acc = cuts.getAccessor();
  for (int k = 0; k < solid.n[2]; ++k)
    for (int j = 0; j < solid.n[1]; ++j)
      for (int i = 0; i < solid.n[0]; ++i) {
        const int c = id[solid.at(i, j, k)];
        if (c >= 0 && touches[c]) acc.setValueOn(box.min() + openvdb::Coord(i, j, k), true);
      }
  openvdb::BoolGrid detached(false);
  detached.setTransform(piece.transform().copy());
  {
    auto lump_acc = detached.getAccessor();
    for (int k = 0; k < solid.n[2]; ++k)
      for (int j = 0; j < solid.n[1]; ++j)
        for (int i = 0; i < solid.n[0]; ++i) {
          const int c = id[solid.at(i, j, k)];
          if (c >= 0 && !touches[c]) lump_acc.setValueOn(box.min() + openvdb::Coord(i, j, k), true);
        }
  }
  for (int c = 0; c < count; ++c) {
    if (!touches[c]) {
      ++stats.detached;
      stats.detached_mm3 += static_cast<double>(size[c]) * voxel * voxel * voxel;
      continue;
    }
    ++stats.cuts;
    stats.cut_voxels += size[c];
    stats.at.push_back(vdb::from_vdb(sum[c] / static_cast<double>(size[c])));
  }
  lumps = stats.detached > 0
              ? openvdb::tools::topologyToLevelSet(detached, static_cast<int>(vdb::kHalfBand), 0, 1, 0)
              : nullptr;
  if (stats.cuts == 0) return nullptr;
  const int dilation = std::max(1, static_cast<int>(std::lround(radius_mm / voxel)));
  for (auto it = cuts.cbeginValueOn(); it; ++it)
    slit_balls.emplace_back(vdb::from_vdb(cuts.indexToWorld(it.getCoord())),
                            (dilation + 0.5) * std::sqrt(3.0) * voxel);
  return openvdb::tools::topologyToLevelSet(cuts, static_cast<int>(vdb::kHalfBand), 0, dilation, 0);
}

// The voxels of `box` (index space of `set`'s transform) that lie between the lowest and the
// highest voxel of `set` on their line along `frame.c` (lines binned in cells one voxel across).
openvdb::BoolGrid::Ptr column_fill(const openvdb::BoolGrid& set, const openvdb::CoordBBox& box,
                                   const Frame& frame) {
  const auto& xf = set.transform();
  const double h = set.voxelSize().x();
  double lo_uv[2] = {1e300, 1e300}, hi_uv[2] = {-1e300, -1e300};
  for (int corner = 0; corner < 8; ++corner) {
    const Vec3d q = xf.indexToWorld(openvdb::Coord((corner & 1) ? box.max().x() : box.min().x(),
                                                   (corner & 2) ? box.max().y() : box.min().y(),
                                                   (corner & 4) ? box.max().z() : box.min().z()));
    lo_uv[0] = std::min(lo_uv[0], q.dot(frame.a)), hi_uv[0] = std::max(hi_uv[0], q.dot(frame.a));
    lo_uv[1] = std::min(lo_uv[1], q.dot(frame.b)), hi_uv[1] = std::max(hi_uv[1], q.dot(frame.b));
  }
  const int nu = static_cast<int>((hi_uv[0] - lo_uv[0]) / h) + 2,
            nv = static_cast<int>((hi_uv[1] - lo_uv[1]) / h) + 2;
  auto column = [&](const Vec3d& x) {
    const int i = std::clamp(static_cast<int>(std::floor((x.dot(frame.a) - lo_uv[0]) / h)), 0, nu - 1);
    const int j = std::clamp(static_cast<int>(std::floor((x.dot(frame.b) - lo_uv[1]) / h)), 0, nv - 1);
    return static_cast<std::size_t>(j) * nu + i;
  };
  std::vector<float> lo(static_cast<std::size_t>(nu) * nv, std::numeric_limits<float>::infinity()),
      hi(lo.size(), -std::numeric_limits<float>::infinity());
  for (auto it = set.cbeginValueOn(); it; ++it) {
    openvdb::CoordBBox voxels;
    it.getBoundingBox(voxels);
    for (auto c = voxels.begin(); c; ++c) {
      const Vec3d x = xf.indexToWorld(*c);
      const std::size_t col = column(x);
      const auto t = static_cast<float>(x.dot(frame.c));
      lo[col] = std::min(lo[col], t);
      hi[col] = std::max(hi[col], t);
    }
  }
  const openvdb::Coord dim = box.dim();
  std::vector<std::uint8_t> filled(static_cast<std::size_t>(dim.x()) * dim.y() * dim.z(), 0);
  tbb::parallel_for(0, dim.z(), [&](int k) {
    for (int j = 0; j < dim.y(); ++j)
      for (int i = 0; i < dim.x(); ++i) {
        const Vec3d x = xf.indexToWorld(box.min() + openvdb::Coord(i, j, k));
        const std::size_t col = column(x);
        const double t = x.dot(frame.c);
        if (t >= lo[col] && t <= hi[col])
          filled[(static_cast<std::size_t>(k) * dim.y() + j) * dim.x() + i] = 1;
      }
  });
  auto out = openvdb::BoolGrid::create(false);
  out->setTransform(xf.copy());
  auto acc = out->getAccessor();
  for (int k = 0; k < dim.z(); ++k)
    for (int j = 0; j < dim.y(); ++j)
      for (int i = 0; i < dim.x(); ++i)
        if (filled[(static_cast<std::size_t>(k) * dim.y() + j) * dim.x() + i])
          acc.setValueOn(box.min() + openvdb::Coord(i, j, k), true);
  return out;
}

// The paper's second outer surface for the silicone (§5.1): M offset by `offset_mm`, filled along
// the lift axis `frame.c` so that every line along the axis meets it in one segment (the shell
// halves lift off it as off a convex hull), and kept within ∂H (the cut layout's domain). Built
// on voxels of a sixteenth of the offset (no finer than the solids'), with gaps narrower than
// 5 mm closed (the shell would fill them with walls too thin to print) and filled again after,
// smoothed, and meshed.
core::Mesh height_field_outer(const core::Mesh& model, const core::Mesh& hull, const Frame& frame,
                              double offset_mm, double voxel) {
  const double vc = std::max(voxel, offset_mm / 16);
  auto xf = openvdb::math::Transform::createLinearTransform(vc);
  xf->postTranslate(Vec3d(0.371, 0.293, 0.417) * vc);
  const auto dist = vdb::mesh_level_set(model, xf, static_cast<float>(offset_mm / vc + 3));
  openvdb::BoolGrid offset(false);
  offset.setTransform(xf->copy());
  {
    auto acc = offset.getAccessor();
    for (auto it = dist->cbeginValueOn(); it; ++it)
      if (it.isVoxelValue() && *it <= offset_mm) acc.setValueOn(it.getCoord(), true);
  }
  const int close = static_cast<int>(std::ceil(2.5 / vc));
  core::BBox box = core::bounding_box(model);
  const double pad = offset_mm + (close + 2) * vc;
  box.min = box.min - core::Vec3{pad, pad, pad};
  box.max = box.max + core::Vec3{pad, pad, pad};
  const auto index = vdb::index_box(box, *xf, 1);
  auto filled = column_fill(offset, index, frame);
  openvdb::tools::dilateActiveValues(filled->tree(), close, openvdb::tools::NN_FACE,
                                     openvdb::tools::IGNORE_TILES);
  openvdb::tools::erodeActiveValues(filled->tree(), close, openvdb::tools::NN_FACE,
                                    openvdb::tools::IGNORE_TILES);
  filled = column_fill(*filled, index, frame);
  auto field = openvdb::tools::topologyToLevelSet(*filled, static_cast<int>(vdb::kHalfBand), 0, 0, 2);
  field = intersect(*field, *vdb::mesh_level_set(hull, xf));
  return vdb::to_mesh(*field, 0.1, 8 * vc * vc * vc);
}

core::Mesh mesh_part(const Grid& g, const MoldSolidParams& params, double voxel, std::size_t* crumbs) {
  return vdb::to_mesh(g, params.adaptivity, std::max(params.min_crumb_mm3, 0.5 * voxel * voxel * voxel),
                      crumbs);
}

// Rotation rows that take `down` (unit, model frame) to −Z.
std::array<core::Vec3, 3> rotation_down(const core::Vec3& down) {
  const core::Vec3 z = core::normalized(down * -1.0);
  const core::Vec3 helper = std::abs(z.x) < 0.9 ? core::Vec3{1, 0, 0} : core::Vec3{0, 1, 0};
  const core::Vec3 x = core::normalized(core::cross(helper, z));
  const core::Vec3 y = core::cross(z, x);
  return {x, y, z};
}

// Area facing `down` steeper than 45° (needs support), minus twice the area lying flat on the
// lowest plane (a good base).
double placement_cost(const core::Mesh& m, const core::Vec3& down) {
  double lowest = std::numeric_limits<double>::infinity();
  for (const auto& p : m.vertices) lowest = std::min(lowest, -core::dot(p, down));
  double overhang = 0, base = 0;
  for (const auto& t : m.triangles) {
    const core::Vec3 n2 = core::triangle_normal(m, t);
    const double area = 0.5 * core::norm(n2);
    if (area == 0) continue;
    const double c = core::dot(n2, down) / (2 * area);
    const double h = -core::dot(m.vertices[t[0]], down) - lowest;
    if (c > 0.99 && h < 0.5)
      base += area;
    else if (c > std::cos(std::numbers::pi / 4))
      overhang += area;
  }
  return overhang - 2 * base;
}

void place_part(MoldPart& part, const core::Vec3& down, const core::PrinterProfile& printer) {
  part.print.rotation = rotation_down(down);
  part.print.centre = {};
  core::BBox rotated;
  for (const auto& p : part.mesh.vertices) rotated.extend(part.print.apply(p));
  // Centre on the bed, base on z = 0; turn by 90° about z when that fits and this does not.
  const core::Vec3 size = rotated.size();
  const bool fits_straight = size.x <= printer.bed_x_mm && size.y <= printer.bed_y_mm;
  const bool fits_turned = size.y <= printer.bed_x_mm && size.x <= printer.bed_y_mm;
  if (!fits_straight && fits_turned) {
    auto& r = part.print.rotation;
    r = {r[1], r[0] * -1.0, r[2]};
    rotated = {};
    for (const auto& p : part.mesh.vertices) rotated.extend(part.print.apply(p));
  }
  part.print.offset = core::Vec3{0.5 * printer.bed_x_mm, 0.5 * printer.bed_y_mm, 0} -
                      core::Vec3{rotated.center().x, rotated.center().y, rotated.min.z};
  part.print_bbox = {};
  for (const auto& p : part.mesh.vertices) part.print_bbox.extend(part.print.apply(p));
  const core::Vec3 s = part.print_bbox.size();
  part.fits =
      s.x <= printer.bed_x_mm + 1e-6 && s.y <= printer.bed_y_mm + 1e-6 && s.z <= printer.max_z_mm + 1e-6;
  if (!part.fits) {
    const double scale = std::min({printer.bed_x_mm / std::max(s.x, s.y),
                                   printer.bed_y_mm / std::min(s.x, s.y), printer.max_z_mm / s.z, 1.0});
    part.fit_note = fmt::format(
        "{} is {:.0f} × {:.0f} × {:.0f} mm and does not fit the {:.0f} × {:.0f} × {:.0f} mm build volume of "
        "{}: "
        "scale the model to at most {:.0f}% or give a larger printer (--printer), or split the part",
        part.name, s.x, s.y, s.z, printer.bed_x_mm, printer.bed_y_mm, printer.max_z_mm, printer.name,
        100 * scale);
  }
}

// Runs of consecutive samples of a segment inside a field (< 0); a run touching an end of the
// segment does not make a tunnel.
// The genus of a mesh summed over its shells, as the mold checks measure it; −1 when a shell is
// not a closed, oriented manifold.
int total_genus(const core::Mesh& m) {
  core::ValidateParams vp;
  vp.check_self_intersections = false;
  const auto rep = core::validate(m, vp);
  if (!rep) return -1;
  int genus = 0;
  for (const auto& shell : rep->shells) {
    if (shell.genus < 0) return -1;
    genus += shell.genus;
  }
  return genus;
}

// How many tunnels the resin channels bore through a silicone piece, per channel: the genus
// they add to it. The piece (before the channels) is a ball, so by Alexander duality each
// connected part of (channels ∩ piece) adds its openings onto the piece's outside less one: a
// channel through the piece opens at both ends (one tunnel), a groove along the parting surface
// opens along its whole length (none), two channels that meet inside the piece open four times
// (three). Counted on the piece's voxels, in a box round each cluster of channels whose boxes
// overlap; a part's count goes to the channel holding most of its voxels.
std::vector<int> channel_tunnels(const Grid& piece, const std::vector<Channel>& channels) {
  std::vector<int> count(channels.size(), 0);
  const auto& xform = piece.transform();
  struct Cluster {
    openvdb::CoordBBox box;
    std::vector<std::size_t> members;
  };
  std::vector<Cluster> clusters;
  for (std::size_t c = 0; c < channels.size(); ++c) {
    if (channels[c].container >= 0) continue;
    const double r = 0.5 * std::max(channels[c].diameter_mm, channels[c].funnel_diameter_mm);
    Cluster cl{vdb::index_box(core::BBox{channels[c].start, channels[c].start}, xform, 0), {c}};
    cl.box.expand(vdb::index_box(core::BBox{channels[c].end, channels[c].end}, xform, 0));
    cl.box.expand(static_cast<int>(std::ceil(r / piece.voxelSize().x())) + 3);
    for (bool merged = true; merged;) {
      merged = false;
      for (std::size_t o = 0; o < clusters.size(); ++o)
        if (clusters[o].box.hasOverlap(cl.box)) {
          cl.box.expand(clusters[o].box);
          cl.members.insert(cl.members.end(), clusters[o].members.begin(), clusters[o].members.end());
          clusters.erase(clusters.begin() + static_cast<std::ptrdiff_t>(o));
          merged = true;
          break;
        }
    }
    clusters.push_back(std::move(cl));
  }
  for (const auto& cl : clusters) {
    const openvdb::Coord lo = cl.box.min(), dim = cl.box.dim();
    const int nx = dim.x(), ny = dim.y(), nz = dim.z();
    const std::size_t n = static_cast<std::size_t>(nx) * ny * nz;
    auto at = [&](int i, int j, int k) { return (static_cast<std::size_t>(k) * ny + j) * nx + i; };
    // -1: outside the piece; -2: piece, no channel; ≥ 0: channel in the piece (which channel).
    std::vector<int> cell(n, -1);
    tbb::parallel_for(0, nz, [&](int k) {
      auto acc = piece.getConstAccessor();
      for (int j = 0; j < ny; ++j)
        for (int i = 0; i < nx; ++i) {
          const openvdb::Coord ijk = lo.offsetBy(i, j, k);
          if (!(acc.getValue(ijk) < 0)) continue;
          int& c = cell[at(i, j, k)];
          c = -2;
          const Vec3d x = xform.indexToWorld(ijk);
          for (std::size_t m : cl.members)
            if (channel_sdf(channels[m], x) < 0) {
              c = static_cast<int>(m);
              break;
            }
        }
    });
    std::vector<int> part(n, -1), opening(n, -1);
    std::vector<std::size_t> stack, rim;
    int parts = 0;
    // Calls f(neighbour, whether it shares a face) for each of the 26 neighbours of v in the box.
    auto around = [&](std::size_t v, const auto& f) {
      const int i = static_cast<int>(v % nx), j = static_cast<int>((v / nx) % ny),
                k = static_cast<int>(v / (static_cast<std::size_t>(nx) * ny));
      for (int dz = -1; dz <= 1; ++dz)
        for (int dy = -1; dy <= 1; ++dy)
          for (int dx = -1; dx <= 1; ++dx) {
            const int x = i + dx, y = j + dy, z = k + dz;
            if ((dx | dy | dz) == 0 || x < 0 || y < 0 || z < 0 || x >= nx || y >= ny || z >= nz) continue;
            f(at(x, y, z), std::abs(dx) + std::abs(dy) + std::abs(dz) == 1);
          }
    };
    for (std::size_t seed = 0; seed < n; ++seed) {
      if (cell[seed] < 0 || part[seed] >= 0) continue;
      // One part of channels ∩ piece (6-connected), its voxels per channel, and the voxels
      // outside the piece round it (among its 26 neighbours: the meshed piece does not close over
      // a channel through a gap between voxels that touch only at an edge or a corner).
      const int id = parts++;
      std::vector<std::size_t> per_channel(channels.size(), 0);
      rim.clear();
      stack.assign(1, seed);
      part[seed] = id;
      while (!stack.empty()) {
        const std::size_t v = stack.back();
        stack.pop_back();
        ++per_channel[static_cast<std::size_t>(cell[v])];
        around(v, [&](std::size_t w, bool face) {
          if (cell[w] == -1) {
            if (opening[w] != id) opening[w] = id, rim.push_back(w);
          } else if (cell[w] >= 0 && part[w] < 0 && face) {
            part[w] = id;
            stack.push_back(w);
          }
        });
      }
      // Openings: the 26-connected groups of those outside voxels.
      int openings = 0;
      for (std::size_t r0 : rim) {
        if (opening[r0] != id) continue;
        ++openings;
        stack.assign(1, r0);
        opening[r0] = -3 - id;
        while (!stack.empty()) {
          const std::size_t v = stack.back();
          stack.pop_back();
          around(v, [&](std::size_t w, bool) {
            if (opening[w] == id) opening[w] = -3 - id, stack.push_back(w);
          });
        }
      }
      const auto owner = std::max_element(per_channel.begin(), per_channel.end()) - per_channel.begin();
      count[static_cast<std::size_t>(owner)] += std::max(0, openings - 1);
    }
  }
  return count;
}

}  // namespace

core::Result<MoldSolids> build_mold_solids(const core::Mesh& model, const CutLayout& layout,
                                           const MoldSolidParams& params, const PourParams& pour,
                                           const core::PrinterProfile& printer, core::Progress& progress) {
  vdb::initialize();
  MoldSolids out;
  Stopwatch timer(out.times);
  const TetVolume& vol = layout.volume.volume;
  if (vol.hull_faces.empty() || vol.hull_side.size() != vol.hull_faces.size() ||
      layout.labels.point_side.size() != vol.points.size())
    return core::fail(
        core::ErrorCode::InvalidArgument,
        fmt::format("the cut layout has no partitioned hull ({} hull faces, {} sides, {} point sides for {} "
                    "points)",
                    vol.hull_faces.size(), vol.hull_side.size(), layout.labels.point_side.size(),
                    vol.points.size()));
  try {
    const core::Mesh convex_hull = hull_surface_mesh(vol);
    const core::BBox hull_box = core::bounding_box(convex_hull);
    const core::BBox model_box = core::bounding_box(model);

    // The lift axis of the shell halves: the cut layout split ∂H along its silhouette
    // (boundary_partition.hpp).
    out.lift_axis = lift_axis(layout.directions.d1, layout.directions.d2);
    const Frame lift_frame(out.lift_axis);
    // The silicone's outer surface (called the hull below): ∂H, or the offset of M made a height
    // field along the lift axis.
    const core::Mesh hull =
        params.outer_surface == "height_field"
            ? height_field_outer(model, convex_hull, lift_frame, params.outer_offset_mm, params.voxel_mm)
            : convex_hull;
    if (hull.empty())
      return core::fail(core::ErrorCode::Internal, "the height-field outer surface came out empty");

    // Voxel size: the requested one, coarser when the box around the mold would hold more
    // than max_voxels.
    const double wall = params.wall_mm;
    const core::Vec3 outer = hull_box.size() + core::Vec3{4 * wall, 4 * wall, 4 * wall};
    double voxel = params.voxel_mm;
    const double needed = std::cbrt(outer.x * outer.y * outer.z / params.max_voxels);
    if (needed > voxel) {
      out.warnings.push_back(
          fmt::format("the mold is large for {:.3g} mm voxels: built at {:.3g} mm "
                      "(solids.max_voxels)",
                      voxel, needed));
      voxel = needed;
    }
    out.voxel_mm = voxel;
    // Voxel centres off the model's round coordinates (a part face through a row of voxel centres
    // makes volumeToMesh fold triangles).
    auto xform = openvdb::math::Transform::createLinearTransform(voxel);
    xform->postTranslate(Vec3d(0.371, 0.293, 0.417) * voxel);
    const double band = vdb::kHalfBand * voxel;

    // φ_M from the full model, φ_H from ∂H.
    progress.update("mold solids: model and hull level sets", 0.0);
    auto model_ls = vdb::mesh_level_set(model, xform);
    auto hull_ls = vdb::mesh_level_set(hull, xform);
    const vdb::Probe model_probe(*model_ls);
    timer.lap("level sets");
    if (progress.cancelled()) return core::fail(core::ErrorCode::Cancelled, "planning cancelled");

    // The shell split.
    const SplitSurface split(hull, lift_frame, std::max(voxel, hull_box.diagonal() / 1500),
                             2 * wall + params.key_diameter_mm, 9 * voxel);
    // The partition field g (> 0 on side 1), as the level set of side 1.
    core::BBox field_box = hull_box;
    field_box.min = field_box.min - core::Vec3{wall, wall, wall} * 2.0;
    field_box.max = field_box.max + core::Vec3{wall, wall, wall} * 2.0;
    const double side_cells = std::clamp(
        std::pow(hull_box.diagonal() / std::max(layout.target_edge_mm, 1e-3) * 2, 3.0), 1e5, 1.2e7);
    const Dense sides = side_field(vol, layout.labels.point_side, field_box, side_cells);
    // The outer surface's area where the silicone's side is not the shell half that holds it:
    // covered by metamold lips (below).
    double relabelled = 0, hull_area = 0;
    for (const auto& t : hull.triangles) {
      const auto& p = hull.vertices;
      const core::Vec3 c = (p[t[0]] + p[t[1]] + p[t[2]]) * (1.0 / 3);
      const double a = 0.5 * core::norm(core::cross(p[t[1]] - p[t[0]], p[t[2]] - p[t[0]]));
      hull_area += a;
      if ((sides.sample(vdb::to_vdb(c)) > 0) != (split(vdb::to_vdb(c)) >= 0)) relabelled += a;
    }
    out.hull_relabelled_fraction = hull_area > 0 ? relabelled / hull_area : 0;
    const Noise noise(params.noise_seed);
    const double amplitude = params.noise_amplitude_mm, wavelength = params.noise_wavelength_mm;
    auto side_of = [&](const Vec3d& x) -> double {
      double g = sides.sample(x);
      if (amplitude > 0) {
        const double fade = smoothstep(0, params.noise_fade_mm + 1e-9, model_probe(x));
        g += amplitude * fade * noise(x.x() / wavelength, x.y() / wavelength, x.z() / wavelength);
      }
      return g;
    };
    const auto field_index = vdb::index_box(hull_box, *xform, 3);
    // The pieces overlap by `overlap` on each side of the parting surface: meshing rounds each
    // piece's edge along the parting line, and the other piece covers M there, so the cavity
    // keeps no groove at the parting line; pressed together in the shell, the overlap seals it.
    const double overlap = params.parting_overlap_voxels * voxel;
    auto side1_lo = vdb::sample([&](const Vec3d& x) { return static_cast<float>(-side_of(x) - overlap); },
                                field_index, xform, 2.5);
    auto side1_hi = vdb::sample([&](const Vec3d& x) { return static_cast<float>(-side_of(x) + overlap); },
                                field_index, xform, 2.5);
    timer.lap("partition");
    if (progress.cancelled()) return core::fail(core::ErrorCode::Cancelled, "planning cancelled");

    // The fins: the additional membranes, with their ends on M moved onto the full model and a
    // voxel into it. A fin cuts whichever piece it lies in (near the parting surface the side of
    // the tet a membrane face was extracted in is not the side of the voxels it passes through),
    // so every fin is taken out of both pieces; the part of a fin in the other piece's space is
    // metamold there anyway.
    progress.update("mold solids: fins", 0.2);
    const auto& c = layout.membranes;
    std::vector<core::Vec3> moved = c.points;
    for (std::size_t p = 0; p < moved.size(); ++p) {
      if (c.point_constraint[p] != static_cast<std::uint8_t>(MembranePoint::Object)) continue;
      Vec3d q = vdb::to_vdb(moved[p]);
      for (int it = 0; it < 3; ++it) {
        const float d = model_probe(q);
        if (std::abs(d) >= band * 0.999) break;
        q -= model_probe.normal(q) * d;
      }
      q -= model_probe.normal(q) * voxel;
      moved[p] = vdb::from_vdb(q);
    }
    for (std::size_t f = 0; f < c.faces.size(); ++f) {
      if (c.face_kind[f] != static_cast<std::uint8_t>(MembraneKind::Additional)) continue;
      const auto& t = c.faces[f];
      out.fins.push_back({moved[t[0]], moved[t[1]], moved[t[2]]});
    }
    // Where a fin meets the parting surface, the voxel partition (the tets' partition smoothed,
    // with noise) runs up to a cell away from the parting membrane the fin was meshed against:
    // beads of balls along those junction edges, as thick as that distance, close the slit up to
    // the partition so that no silicone bridge is left (it would be a handle).
    std::vector<char> on_parting(c.points.size(), 0);
    for (std::size_t f = 0; f < c.faces.size(); ++f)
      if (c.face_kind[f] == static_cast<std::uint8_t>(MembraneKind::Parting))
        for (auto v : c.faces[f]) on_parting[v] = 1;
    std::vector<std::pair<Vec3d, double>> beads;
    const double bead_cap = std::max(3 * params.fin_mm, 2 * layout.target_edge_mm);
    for (std::size_t f = 0; f < c.faces.size(); ++f) {
      if (c.face_kind[f] != static_cast<std::uint8_t>(MembraneKind::Additional)) continue;
      const auto& t = c.faces[f];
      for (int e = 0; e < 3; ++e) {
        const auto a = t[e], b = t[(e + 1) % 3];
        if (!(on_parting[a] && on_parting[b]) || a > b) continue;
        const Vec3d pa = vdb::to_vdb(moved[a]), pb = vdb::to_vdb(moved[b]);
        const double len = (pb - pa).length();
        const int n = std::max(1, static_cast<int>(std::ceil(len / (0.5 * params.fin_mm))));
        for (int i = 0; i <= n; ++i) {
          const Vec3d x = pa + (pb - pa) * (static_cast<double>(i) / n);
          // No wider than the fin where the bead reaches M: it must not pit the cast.
          const double r = std::min({bead_cap, 0.5 * params.fin_mm + std::abs(side_of(x)) + voxel,
                                     std::max(0.5 * params.fin_mm, static_cast<double>(model_probe(x)))});
          beads.emplace_back(x, r);
          out.slit_balls.emplace_back(vdb::from_vdb(x), r);
        }
      }
    }
    Grid::Ptr fins = vdb::thickened_surface(out.fins, 0.5 * params.fin_mm, xform);
    if (!beads.empty()) {
      const SphereSet set(beads);
      auto bead_grid = vdb::sample([&](const Vec3d& x) { return static_cast<float>(set(x, 4 * band)); },
                                   vdb::index_box(set.bounds(), *xform, 4), xform, 1.0);
      fins = unite(*fins, *bead_grid);
    }
    timer.lap("fins");

    // The silicone region and the two pieces before the channels, each opened wherever its
    // voxels kept a handle the cut layout does not have.
    progress.update("mold solids: silicone pieces", 0.3);
    auto silicone_space = subtract(*hull_ls, *model_ls);
    Grid::Ptr piece[2];
    piece[0] = subtract(*intersect(*silicone_space, *side1_lo), *fins);
    piece[1] = subtract(*subtract(*silicone_space, *side1_hi), *fins);
    // A lump of a piece cut off by its fins and the partition (a wedge between a fin and the
    // parting surface), or by the handle cuts below, joins the other piece, which it touches
    // across the parting surface; dropped, it would leave a void beside the slit.
    auto give_lumps_away = [&] {
      for (int k = 0; k < 2; ++k) {
        std::vector<Grid::Ptr> segments;
        openvdb::tools::segmentSDF(*piece[k], segments);
        if (segments.size() < 2) continue;
        for (std::size_t i = 1; i < segments.size(); ++i) piece[1 - k] = unite(*piece[1 - k], *segments[i]);
        out.handle_cuts[k].moved_lumps += static_cast<int>(segments.size() - 1);
        piece[k] = segments[0];
      }
    };
    give_lumps_away();
    timer.lap("pieces");
    {
      Grid::Ptr cuts[2], lumps[2];
      std::vector<std::pair<core::Vec3, double>> cut_balls[2];
      auto open_piece = [&](int k) {
        cuts[k] = handle_cuts(*piece[k], 0.5 * params.fin_mm, out.handle_cuts[k], cut_balls[k], lumps[k]);
      };
      tbb::parallel_invoke([&] { open_piece(0); }, [&] { open_piece(1); });
      // A lump the ball could not reach lies against the other piece across the parting
      // surface (the fins cut it off its own): it joins that piece, as the lumps above.
      Grid::Ptr given[2];
      for (int k = 0; k < 2; ++k)
        if (lumps[k]) {
          given[k] = intersect(*piece[k], *lumps[k]);
          piece[k] = subtract(*piece[k], *lumps[k]);
        }
      for (int k = 0; k < 2; ++k) {
        if (given[k]) piece[1 - k] = unite(*piece[1 - k], *given[k]);
        if (cuts[k]) piece[k] = subtract(*piece[k], *cuts[k]);
        out.slit_balls.insert(out.slit_balls.end(), cut_balls[k].begin(), cut_balls[k].end());
      }
      give_lumps_away();
    }
    timer.lap("handle cuts");

    // Pour analysis on coarse meshes of the pieces and on the analysis surface.
    progress.update("mold solids: pour analysis", 0.4);
    core::Mesh coarse[2];
    for (int k = 0; k < 2; ++k) coarse[k] = vdb::to_mesh(*piece[k], 0.6, 8 * voxel * voxel * voxel);
    if (coarse[0].empty() || coarse[1].empty())
      return core::fail(
          core::ErrorCode::Internal,
          fmt::format("silicone piece {} is empty: the parting surface leaves all silicone to one side",
                      coarse[0].empty() ? 1 : 2));
    auto directions = choose_pour_directions(coarse[0], coarse[1], layout.analysis_surface, pour, progress);
    if (!directions) return tl::unexpected(directions.error());
    auto to_plan = [&](const PourScore& s) {
      PourPlan p;
      p.direction = s.direction;
      p.tilt_axis = s.tilt_axis;
      p.tilt_deg = pour.tilt_deg;
      p.score_mm2 = s.score_mm2;
      p.pour_point = s.top;
      for (const auto& t : s.trapped) p.traps.push_back({t.maximum, t.relevance_mm2, -1});
      return p;
    };
    out.resin = to_plan(directions->resin);
    out.silicone_pour[0] = to_plan(directions->silicone[0]);
    out.silicone_pour[1] = to_plan(directions->silicone[1]);
    out.resin_score_plus_z_mm2 = directions->resin_plus_z.score_mm2;
    out.silicone_angle_deg = directions->silicone_angle_deg;
    timer.lap("pour analysis");
    if (progress.cancelled()) return core::fail(core::ErrorCode::Cancelled, "planning cancelled");

    // The prism along the resin direction: base = the hull's silhouette offset by the wall.
    const core::Vec3 up = core::normalized(out.resin.direction);
    const Frame prism_frame(up);
    std::vector<core::Vec2> silhouette;
    double t_lo = 1e300, t_hi = -1e300;
    for (const auto& p : hull.vertices) {
      const Vec3d q = vdb::to_vdb(p);
      silhouette.push_back({q.dot(prism_frame.a), q.dot(prism_frame.b)});
      t_lo = std::min(t_lo, q.dot(prism_frame.c));
      t_hi = std::max(t_hi, q.dot(prism_frame.c));
    }
    silhouette = convex_hull_2d(std::move(silhouette));
    const double slab_mid = 0.5 * (t_lo + t_hi), slab_half = 0.5 * (t_hi - t_lo) + wall;
    // The cross-section's signed distance on a 2D grid (exact at the cell centres, bilinear
    // between), so a voxel costs a lookup instead of a pass over the silhouette's edges.
    Dense section;
    {
      double lo[2] = {1e300, 1e300}, hi[2] = {-1e300, -1e300};
      for (const auto& p2 : silhouette) {
        lo[0] = std::min(lo[0], p2.x), hi[0] = std::max(hi[0], p2.x);
        lo[1] = std::min(lo[1], p2.y), hi[1] = std::max(hi[1], p2.y);
      }
      const double pad = wall + 4 * band + 2;
      section.h = std::max(0.5 * voxel, std::max(hi[0] - lo[0], hi[1] - lo[1]) / 1500);
      section.origin = Vec3d(lo[0] - pad, lo[1] - pad, 0);
      section.n[0] = static_cast<int>((hi[0] - lo[0] + 2 * pad) / section.h) + 2;
      section.n[1] = static_cast<int>((hi[1] - lo[1] + 2 * pad) / section.h) + 2;
      section.n[2] = 2;  // two equal layers: sample() interpolates in 3D
      section.v.resize(static_cast<std::size_t>(section.n[0]) * section.n[1] * 2);
      tbb::parallel_for(0, section.n[1], [&](int j) {
        for (int i = 0; i < section.n[0]; ++i)
          section.v[section.at(i, j, 0)] = section.v[section.at(i, j, 1)] =
              static_cast<float>(convex_polygon_sdf(silhouette, {section.origin.x() + i * section.h,
                                                                 section.origin.y() + j * section.h}) -
                                 wall);
      });
    }
    auto prism = [&](const Vec3d& x) {
      const double side = section.sample(Vec3d(x.dot(prism_frame.a), x.dot(prism_frame.b), 0));
      return std::max(side, std::abs(x.dot(prism_frame.c) - slab_mid) - slab_half);
    };
    core::BBox prism_box;
    for (const auto& p2 : silhouette)
      for (double t : {slab_mid - slab_half, slab_mid + slab_half})
        for (const auto& o : {core::Vec2{wall, wall}, core::Vec2{-wall, wall}, core::Vec2{wall, -wall},
                              core::Vec2{-wall, -wall}}) {
          const Vec3d q = prism_frame.a * (p2.x + o.x) + prism_frame.b * (p2.y + o.y) + prism_frame.c * t;
          prism_box.extend(vdb::from_vdb(q));
        }
    const double exit_t = slab_mid + slab_half + 1.0;  // just above the prism's top

    // Channels. Resin: the sprue from M's top and a vent from every trapped maximum, straight up
    // out of the prism. Silicone: a funnel from the top of each piece's hull contact and a vent
    // from every trapped maximum of the piece whose way up does not cross M.
    const double smallest_side = std::min({model_box.size().x, model_box.size().y, model_box.size().z});
    const double sprue_d = std::clamp(std::min(params.sprue_diameter_mm, smallest_side / 3),
                                      std::min(2.0, params.sprue_diameter_mm), params.sprue_diameter_mm);
    const double vent_d = std::clamp(std::min(params.vent_diameter_mm, smallest_side / 5),
                                     std::min(1.5, params.vent_diameter_mm), params.vent_diameter_mm);
    if (sprue_d < params.sprue_diameter_mm || vent_d < params.vent_diameter_mm)
      out.warnings.push_back(
          fmt::format("the model is small: sprue {:.1f} mm and vents {:.1f} mm instead of {:.1f} and {:.1f}",
                      sprue_d, vent_d, params.sprue_diameter_mm, params.vent_diameter_mm));
    auto onto_model = [&](const core::Vec3& p, double inset) {
      Vec3d q = vdb::to_vdb(p);
      for (int it = 0; it < 3; ++it) {
        const float d = model_probe(q);
        if (std::abs(d) >= band * 0.999) break;
        q -= model_probe.normal(q) * d;
      }
      return q - model_probe.normal(q) * inset;
    };
    auto exit_along = [&](const Vec3d& from, const Vec3d& dir) {
      const double t_now = from.dot(prism_frame.c), rate = dir.dot(prism_frame.c);
      // Leave the prism through its top (rate > 0) or, for a sideways direction, its box.
      double len = rate > 0.05 ? (exit_t - t_now) / rate : prism_box.diagonal();
      return from + dir * std::max(len, 1.0);
    };
    const Vec3d up_v = vdb::to_vdb(up);
    const double funnel_len = std::min(params.funnel_length_mm, wall);
    // A funnel's top shrinks with its channel (a 20 mm cup on a 2 mm sprue would be wider than the
    // mold of a 10 mm model and cut through its other channels).
    auto funnel_top = [&](double d, double nominal_d) {
      return std::max(d, params.funnel_top_diameter_mm * std::min(1.0, d / nominal_d));
    };
    auto add_resin = [&](ChannelKind kind, const core::Vec3& at, double d) {
      Channel ch;
      ch.kind = kind;
      const Vec3d s = onto_model(at, 0.5 * d);
      ch.start = vdb::from_vdb(s);
      ch.end = vdb::from_vdb(exit_along(s, up_v));
      ch.diameter_mm = d;
      if (kind == ChannelKind::ResinSprue) {
        ch.funnel_diameter_mm = funnel_top(d, params.sprue_diameter_mm);
        ch.funnel_length_mm = funnel_len;
      }
      out.channels.push_back(ch);
      return static_cast<int>(out.channels.size()) - 1;
    };
    add_resin(ChannelKind::ResinSprue, out.resin.pour_point, sprue_d);
    for (auto& trap : out.resin.traps) {
      bool near = false;
      for (const auto& ch : out.channels)
        if (core::norm(core::cross(trap.position - ch.start, up)) < 0.5 * (ch.diameter_mm + vent_d) + 2 &&
            core::dot(trap.position - ch.start, up) > -2)
          near = true;
      if (near) continue;
      trap.channel = add_resin(ChannelKind::ResinVent, trap.position, vent_d);
    }
    // A straight path from `from` along `dir` that keeps `clear` mm from M.
    auto clear_of_model = [&](const Vec3d& from, const Vec3d& to, double clear) {
      const double len = (to - from).length();
      const int n = std::max(2, static_cast<int>(len / (0.5 * voxel)));
      for (int i = 1; i <= n; ++i) {
        const Vec3d x = from + (to - from) * (static_cast<double>(i) / n);
        if (model_probe(x) < clear) return false;
      }
      return true;
    };
    auto segment_clear_of_resin = [&](const Vec3d& from, const Vec3d& to, double clear) {
      const double len = (to - from).length();
      const int n = std::max(2, static_cast<int>(len / (0.5 * voxel)));
      for (int i = 0; i <= n; ++i) {
        const Vec3d x = from + (to - from) * (static_cast<double>(i) / n);
        for (const auto& ch : out.channels)
          if (ch.container < 0 && channel_sdf(ch, x) < clear) return false;
      }
      return true;
    };
    for (int k = 0; k < 2; ++k) {
      const Vec3d f = vdb::to_vdb(core::normalized(out.silicone_pour[k].direction));
      // The funnel: the highest hull point of piece k's side whose hull faces up, with the
      // funnel clear of the resin channels by a millimetre (it would cut through the metamold's
      // pin for the sprue; both start at the top, as the directions nearly agree); where none
      // is, the highest point, and a warning.
      Channel funnel;
      funnel.kind = ChannelKind::SiliconeFunnel;
      funnel.container = k;
      funnel.diameter_mm = std::min(params.silicone_funnel_diameter_mm, std::max(sprue_d, 3.0));
      funnel.funnel_diameter_mm = funnel_top(funnel.diameter_mm, params.silicone_funnel_diameter_mm);
      const double out_len = prism_box.diagonal();
      auto clear_of_resin = [&](const Vec3d& from) {
        const double r = 0.5 * funnel.funnel_diameter_mm + 1.0;
        for (double t = 0; t < out_len; t += voxel) {
          const Vec3d x = from + f * t;
          for (const auto& ch : out.channels)
            if (ch.container < 0 && channel_sdf(ch, x) < r) return false;
          if (prism(x) > 1.0 && t > wall) break;
        }
        return true;
      };
      double best = -1e300;
      Vec3d top;
      for (int pass = 0; pass < 3 && best == -1e300; ++pass)
        for (const auto& t : hull.triangles) {
          const auto& pts = hull.vertices;
          const core::Vec3 cen = (pts[t[0]] + pts[t[1]] + pts[t[2]]) * (1.0 / 3);
          if ((split(vdb::to_vdb(cen)) >= 0 ? 0 : 1) != k) continue;
          const Vec3d n =
              vdb::to_vdb(core::normalized(core::cross(pts[t[1]] - pts[t[0]], pts[t[2]] - pts[t[0]])));
          if (pass != 1 && n.dot(f) < 0.3) continue;
          const double h = vdb::to_vdb(cen).dot(f);
          if (h <= best) continue;
          if (pass < 2 && !clear_of_resin(vdb::to_vdb(cen) - f * (0.5 * funnel.diameter_mm + voxel)))
            continue;
          best = h, top = vdb::to_vdb(cen);
        }
      if (!clear_of_resin(top - f * (0.5 * funnel.diameter_mm + voxel)))
        out.warnings.push_back(
            fmt::format("silicone piece {}: its funnel cannot keep clear of the resin channels", k + 1));
      const Vec3d fs = top - f * (0.5 * funnel.diameter_mm + voxel);
      funnel.start = vdb::from_vdb(fs);
      Vec3d fe = fs + f * out_len;
      // Stop a little outside the prism.
      for (double t = 0; t < out_len; t += voxel) {
        const Vec3d x = fs + f * t;
        if (prism(x) > 1.0 && (x - fs).length() > wall) {
          fe = x;
          break;
        }
      }
      funnel.end = vdb::from_vdb(fe);
      funnel.funnel_length_mm = funnel_len;
      out.channels.push_back(funnel);
      const double sd = std::min(params.silicone_vent_diameter_mm, vent_d);
      std::vector<core::Vec3> unvented;
      for (auto& trap : out.silicone_pour[k].traps) {
        const Vec3d s = vdb::to_vdb(trap.position);
        if ((s - top).length() < 0.5 * funnel.diameter_mm + 2) continue;
        // Try straight up, then tilted by 10°, 20° and 30° around it.
        bool placed = false;
        const Frame ff(vdb::from_vdb(f));
        for (int ring = 0; ring <= 3 && !placed; ++ring)
          for (int j = 0; j < (ring == 0 ? 1 : 8) && !placed; ++j) {
            const double tilt = ring * 10.0 * std::numbers::pi / 180, az = j * std::numbers::pi / 4;
            const Vec3d dir =
                ff.c * std::cos(tilt) + (ff.a * std::cos(az) + ff.b * std::sin(az)) * std::sin(tilt);
            Vec3d e = s + dir * out_len;
            for (double t = 0; t < out_len; t += voxel) {
              const Vec3d x = s + dir * t;
              if (prism(x) > 1.0) {
                e = x;
                break;
              }
            }
            // Clear of M, and of the resin channels by a millimetre (a vent through a metamold's
            // pin would fill with silicone across the resin channel it makes).
            if (!clear_of_model(s + dir * (0.5 * sd + voxel), e, 0.5 * sd + voxel) ||
                !segment_clear_of_resin(s, e, 0.5 * sd + 1.0))
              continue;
            Channel vent;
            vent.kind = ChannelKind::SiliconeVent;
            vent.container = k;
            vent.diameter_mm = sd;
            vent.start = vdb::from_vdb(s);
            vent.end = vdb::from_vdb(e);
            out.channels.push_back(vent);
            trap.channel = static_cast<int>(out.channels.size()) - 1;
            placed = true;
          }
        if (!placed) unvented.push_back(trap.position);
      }
      // One line per piece: where, the first three of them, and what to do.
      if (!unvented.empty()) {
        std::string where;
        for (std::size_t i = 0; i < std::min<std::size_t>(3, unvented.size()); ++i)
          where += fmt::format("{}({:.1f}, {:.1f}, {:.1f})", i ? ", " : "", unvented[i].x, unvented[i].y,
                               unvented[i].z);
        if (unvented.size() > 3) where += fmt::format(" and {} more", unvented.size() - 3);
        out.warnings.push_back(fmt::format(
            "silicone piece {}: {} air trap{} cannot be vented without crossing the model, at {}; tilt the "
            "container by {:.0f}° while pouring",
            k + 1, unvented.size(), unvented.size() == 1 ? "" : "s", where, pour.tilt_deg));
      }
    }
    std::vector<Channel> resin_channels, silicone_channels[2];
    for (const auto& ch : out.channels)
      (ch.container < 0 ? resin_channels : silicone_channels[ch.container]).push_back(ch);
    const ChannelSet resin_set(resin_channels);
    const ChannelSet silicone_set[2] = {ChannelSet(silicone_channels[0]), ChannelSet(silicone_channels[1])};
    const auto prism_index = vdb::index_box(prism_box, *xform, 4);
    const double far = 4 * band;
    auto channel_grid = [&](const ChannelSet& set) {
      if (set.channels.empty())
        return vdb::sample([&](const Vec3d&) { return static_cast<float>(far); },
                           openvdb::CoordBBox(openvdb::Coord(0), openvdb::Coord(0)), xform, 1.0);
      return vdb::sample([&](const Vec3d& x) { return static_cast<float>(set(x, far)); },
                         vdb::index_box(set.bounds(), *xform, 4), xform, 1.6);
    };
    auto resin_grid = channel_grid(resin_set);
    timer.lap("channels");
    if (progress.cancelled()) return core::fail(core::ErrorCode::Cancelled, "planning cancelled");

    // ∂H's distance further out than the CSG band (keys, lips, plugs below); the lip is two
    // nozzle widths thick, at least 1 mm and two voxels and a half (at 1 mm voxels a lip of one
    // voxel broke up, and the container leaked through it).
    const double lip = std::max({2 * printer.nozzle_diameter_mm, 1.0, 2.5 * voxel});
    // The metamolds' pins reach this far into the shells' holes for the resin channels: 2 mm, and
    // four voxels (at 1 mm voxels a pin of two left the sprue's hole open where ∂H crosses it
    // obliquely, and the container leaked through it).
    const double plug = std::max(2.0, 4 * voxel);
    auto wide_hull = vdb::mesh_level_set(
        hull, xform, static_cast<float>(std::max(lip, plug) / voxel + vdb::kHalfBand + 1));
    const vdb::Probe wide_probe(*wide_hull);

    // Keys between the shell halves: cones on half 2 standing up into sockets of half 1, where
    // the split surface crosses the most shell material; each reaches down into half 2 along
    // the lift axis.
    struct Key {
      Vec3d base;
    };
    std::vector<Key> keys;
    if (params.keys > 0) {
      struct Candidate {
        Vec3d centre;
        double room, angle;
      };
      std::vector<Candidate> candidates;
      // The socket round a key (in half 1, above the split) keeps two nozzle widths of shell from
      // the silicone and from the outside: where the outer surface curves in over the split (a
      // height field's), a socket reaching it opens container 1 through the split face.
      const double socket_r = 0.5 * params.key_diameter_mm + params.key_clearance_mm;
      const double socket_h = params.key_height_mm + params.key_clearance_mm;
      const double keep = 2 * printer.nozzle_diameter_mm;
      // The socket has no floor (see key_sdf): below the base it runs on down to the split where
      // the split slants across it.
      const double below = 2 * wall + socket_h;
      auto socket_clear = [&](const Vec3d& base) {
        const int rings = std::max(2, static_cast<int>(std::ceil((below + socket_h) / voxel)));
        for (int i = 0; i <= rings; ++i)
          for (int j = 0; j < 12; ++j) {
            const double a = j * std::numbers::pi / 6;
            const Vec3d x = base + lift_frame.c * (-below + (below + socket_h) * i / rings) +
                            (lift_frame.a * std::cos(a) + lift_frame.b * std::sin(a)) * socket_r;
            if (split(x) > 0 && (wide_probe(x) < keep || prism(x) > -keep)) return false;
          }
        return true;
      };
      const auto rim = split.rim();
      const std::size_t stride = std::max<std::size_t>(1, rim.size() / 720);
      for (std::size_t i = 0; i < rim.size(); i += stride) {
        const auto& [uv, dir] = rim[i];
        const double hgt = split.height(uv.x, uv.y);
        const Vec3d p0 = lift_frame.a * uv.x + lift_frame.b * uv.y + lift_frame.c * hgt;
        const Vec3d d = lift_frame.a * dir.x + lift_frame.b * dir.y;
        double first = -1, last = -1;
        for (double t = 0; t < 4 * wall + params.key_diameter_mm; t += 0.25 * voxel + 0.05) {
          const Vec3d x = p0 + d * t;
          const bool material = prism(x) < 0 && wide_probe(x) > 0;
          if (material && first < 0) first = t;
          if (material) last = t;
          if (!material && first >= 0) break;
        }
        if (first < 0) continue;
        candidates.push_back({p0 + d * (0.5 * (first + last)), last - first, std::atan2(dir.y, dir.x)});
      }
      std::sort(candidates.begin(), candidates.end(),
                [](const auto& a, const auto& b) { return a.room > b.room; });
      const double need =
          params.key_diameter_mm + 2 * params.key_clearance_mm + 4 * printer.nozzle_diameter_mm;
      const double spread = 2 * std::numbers::pi / params.keys * 0.6;
      std::vector<double> chosen_angles;
      for (const auto& cand : candidates) {
        if (static_cast<int>(keys.size()) >= params.keys || cand.room < need) break;
        bool apart = true;
        for (double a : chosen_angles) {
          const double gap = std::abs(std::remainder(cand.angle - a, 2 * std::numbers::pi));
          if (gap < spread) apart = false;
        }
        if (!apart || !socket_clear(cand.centre)) continue;
        keys.push_back({cand.centre});
        chosen_angles.push_back(cand.angle);
      }
      if (static_cast<int>(keys.size()) < params.keys)
        out.warnings.push_back(
            fmt::format("{} of {} registration keys fit in the shell wall (solids.wall_mm {:.1f})",
                        keys.size(), params.keys, wall));
    }
    const Vec3d lift_v = vdb::to_vdb(out.lift_axis);
    auto key_sdf = [&](const Vec3d& x, double grow) {
      double best = far;
      const double r = 0.5 * params.key_diameter_mm + grow, hk = params.key_height_mm + grow;
      for (const auto& k : keys) {
        const Vec3d rel = x - k.base;
        const double t = rel.dot(lift_v);
        const double rho = (rel - lift_v * t).length();
        const double radius = r * (1 - 0.35 * std::clamp(t / hk, 0.0, 1.0));
        // No floor: where the split slants across the key's footprint, a key that ended below
        // its base would leave half 1 a sliver under it, and neither half could move.
        best = std::min(best, std::max(rho - radius, t - hk));
      }
      return best;
    };
    // Band notches: grooves round the outside in planes containing the lift axis.
    std::vector<std::pair<Vec3d, double>> notch_planes;
    if (params.band_notches > 0) {
      Vec3d e = lift_frame.a;
      if (std::abs(lift_v.dot(prism_frame.c)) < 0.7) e = prism_frame.c.cross(lift_v).unit();
      double lo = 1e300, hi = -1e300;
      for (const auto& p : hull.vertices) {
        lo = std::min(lo, vdb::to_vdb(p).dot(e));
        hi = std::max(hi, vdb::to_vdb(p).dot(e));
      }
      if (params.band_notches == 1)
        notch_planes.push_back({e, 0.5 * (lo + hi)});
      else {
        notch_planes.push_back({e, lo + 0.3 * (hi - lo)});
        notch_planes.push_back({e, lo + 0.7 * (hi - lo)});
      }
    }
    auto notch_sdf = [&](const Vec3d& x) {
      double best = far;
      for (const auto& [n, off] : notch_planes)
        best = std::min(best, std::max(std::abs(x.dot(n) - off) - 0.5 * params.notch_width_mm,
                                       -(prism(x) + params.notch_depth_mm)));
      return best;
    };

    // The shell: the prism minus the silicone's outer surface, minus resin channels and notches,
    // split into halves; keys join half 2 and cut sockets into half 1.
    progress.update("mold solids: shells", 0.6);
    auto prism_ls =
        vdb::sample([&](const Vec3d& x) { return static_cast<float>(std::max(prism(x), -notch_sdf(x))); },
                    prism_index, xform, 1.5);
    timer.lap("prism");
    auto shell_all = subtract(*subtract(*prism_ls, *hull_ls), *resin_grid);
    timer.lap("shell csg");
    // The halves' fields change as fast as the split's height: the sampling may skip a cube of
    // voxels only where that bound keeps the split out of it.
    const auto split_lipschitz = [&](const Vec3d& x) { return std::max(2.0, split.lipschitz_near(x)); };
    auto half0 = vdb::sample(
        [&](const Vec3d& x) {
          return static_cast<float>(std::max(-split(x), -key_sdf(x, params.key_clearance_mm)));
        },
        prism_index, xform, split_lipschitz);
    auto half1 =
        vdb::sample([&](const Vec3d& x) { return static_cast<float>(std::min(split(x), key_sdf(x, 0.0))); },
                    prism_index, xform, split_lipschitz);
    timer.lap("shell fields");

    // The parts.
    progress.update("mold solids: parts", 0.7);
    Grid::Ptr silicone_grid[2], metamold_grid[2], shell_grid[2];
    // Where piece k reaches ∂H beyond the silhouette (the escape sides and the shell split differ
    // by up to a hull edge there), shell k does not cover it: metamold k gets a lip over that
    // patch, just outside ∂H in the other shell's space, so that its container stays closed. The
    // lip runs on over the metamold's own face of ∂H by `joint` mm to be one solid with it.
    auto plug_zone = vdb::sample(
        [&](const Vec3d& x) {
          const double d = wide_probe(x);
          return static_cast<float>(std::max(d - plug, -d - voxel));
        },
        vdb::index_box(hull_box, *xform, static_cast<int>(plug / voxel) + 4), xform, 1.0);
    const double joint = std::max(3.0, 4 * voxel);  // the lip overlaps the metamold's own ∂H by this
    // and reaches a voxel into shell k's split face: meshing rounds the edges where the two
    // parts meet ∂H by up to that much, which would leave a slit along the parting line.
    const double seal = voxel;
    for (int k = 0; k < 2; ++k) {
      auto sil_channels = channel_grid(silicone_set[k]);
      silicone_grid[k] = subtract(*piece[k], *resin_grid);
      const double sign = k == 0 ? 1.0 : -1.0;
      auto cap = vdb::sample(
          [&](const Vec3d& x) {
            const double d = wide_probe(x);
            return static_cast<float>(
                std::max({d - lip, -d, sign * split(x) - seal, -sign * side_of(x) - joint}));
          },
          vdb::index_box(hull_box, *xform, static_cast<int>(lip / voxel) + 4), xform,
          [&](const Vec3d& x) { return std::max(2.5, split.lipschitz_near(x)); });
      metamold_grid[k] = unite(*subtract(*subtract(*hull_ls, *silicone_grid[k]), *sil_channels), *cap);
      // The pins that make the resin channels go on `plug` mm into the shell's holes for them, which
      // they plug while the silicone is poured (the metamold and the cured piece come out of
      // the shell along the resin direction, the pins' axis).
      metamold_grid[k] = unite(*metamold_grid[k], *intersect(*resin_grid, *plug_zone));
      shell_grid[k] = subtract(*intersect(*shell_all, k == 0 ? *half0 : *half1), *sil_channels);
    }
    const vdb::Probe fin_probe(*fins);
    std::vector<std::pair<Vec3d, double>> balls;
    for (const auto& [c, r] : out.slit_balls) balls.emplace_back(vdb::to_vdb(c), r);
    const SphereSet slit_set(std::move(balls));
    auto near_slit = [&](const Vec3d& x) {
      return fin_probe(x) < 2 * voxel || (!slit_set.empty() && slit_set(x, far) < 2 * voxel);
    };
    const char* names[3] = {"shell", "metamold", "silicone"};
    std::array<MoldPart, 2>* parts[3] = {&out.shell, &out.metamold, &out.silicone};
    Grid::Ptr* grids[3] = {shell_grid, metamold_grid, silicone_grid};
    // The six parts are meshed side by side: much of meshing (welding, the self-intersection
    // sweep) runs on one thread.
    // Jobs 6 and 7 mesh the pieces without their channels, for the tunnels' count below (with
    // the genus of the pieces as cast).
    std::array<std::optional<core::Error>, 6> failed;
    std::array<std::string, 6> warned;
    int bare_genus[2] = {-1, -1}, cast_genus[2] = {-1, -1};
    tbb::parallel_for(0, 8, [&](int i) {
      if (i >= 6) {
        bare_genus[i - 6] = total_genus(mesh_part(*piece[i - 6], params, voxel, nullptr));
        return;
      }
      const int kind = i / 2, k = i % 2;
      MoldPart& part = (*parts[kind])[k];
      part.name = fmt::format("{}_{}", names[kind], k + 1);
      part.mesh = mesh_part(*grids[kind][k], params, voxel, &part.crumbs_dropped);
      if (part.mesh.empty()) {
        failed[i] = core::Error{core::ErrorCode::Internal, fmt::format("{} came out empty", part.name)};
        return;
      }
      if (kind == 2) {
        // Meshing rounds the edges where a piece meets M by up to a voxel: vertices within a
        // voxel of M go onto M. Not at a slit, whose two walls would fold onto M over each
        // other (the other piece covers M where the parting surface meets it: above).
        for (auto& v : part.mesh.vertices) {
          const Vec3d q = vdb::to_vdb(v);
          const float d = model_probe(q);
          if (std::abs(d) < std::min(voxel, 0.999 * band) && !near_slit(q))
            v = vdb::from_vdb(q - model_probe.normal(q) * d);
        }
      }
      const auto left = vdb::untangle(part.mesh, 6);
      if (!left) {
        failed[i] = left.error();
        return;
      }
      if (*left > 0)
        warned[i] =
            fmt::format("{} keeps {} self-intersecting face pairs after untangling", part.name, *left);
      part.volume_mm3 = core::signed_volume(part.mesh);
      part.bbox = core::bounding_box(part.mesh);
      part.printed = kind != 2;
      if (kind == 2) cast_genus[k] = total_genus(part.mesh);
    });
    for (int i = 0; i < 6; ++i) {
      if (failed[i]) return tl::unexpected(*failed[i]);
      if (!warned[i].empty()) out.warnings.push_back(warned[i]);
    }
    timer.lap("meshing");

    // Tunnels of the resin channels through the pieces (each adds one to a piece's genus).
    // The piece meshed without them is a ball (the handle cuts above), so the tunnels add
    // exactly the genus the cast piece has beyond it: that sum is kept, and the channels' share of
    // it comes from counting their openings on the voxels (which can differ from the meshes by one
    // where a channel grazes a piece through a gap between voxels touching at an edge).
    for (int k = 0; k < 2; ++k) {
      auto bored = channel_tunnels(*piece[k], out.channels);
      // Unknown (−1) when either mesh has a non-manifold shell: then the openings alone count.
      const int cast = cast_genus[k], bare = bare_genus[k];
      const int added = cast < 0 || bare < 0 ? -1 : std::max(0, cast - bare);
      int counted = std::accumulate(bored.begin(), bored.end(), 0);
      for (std::size_t c = 0; added >= 0 && counted != added && c < bored.size(); ++c) {
        if (out.channels[c].container >= 0) continue;
        const int step = counted < added ? added - counted : -std::min(bored[c], counted - added);
        bored[c] += step;
        counted += step;
      }
      for (std::size_t c = 0; c < out.channels.size(); ++c) out.channels[c].through[k] = bored[c];
    }
    timer.lap("tunnels");

    // Print placement: shells on the prism cap they hold most of; metamolds on the best of six
    // axis directions.
    for (int k = 0; k < 2; ++k) {
      auto& s = out.shell[k];
      double cap_down = 0, cap_up = 0;
      for (const auto& t : s.mesh.triangles) {
        const core::Vec3 n2 = core::triangle_normal(s.mesh, t);
        const double a = 0.5 * core::norm(n2);
        if (a == 0) continue;
        const double cz = core::dot(n2, up) / (2 * a);
        if (cz < -0.999) cap_down += a;
        if (cz > 0.999) cap_up += a;
      }
      place_part(s, cap_down >= cap_up ? up * -1.0 : up, printer);
      auto& m = out.metamold[k];
      const core::Vec3 axes[6] = {up,
                                  up * -1.0,
                                  out.lift_axis,
                                  out.lift_axis * -1.0,
                                  vdb::from_vdb(prism_frame.a),
                                  vdb::from_vdb(prism_frame.a) * -1.0};
      core::Vec3 best = axes[0];
      double best_cost = std::numeric_limits<double>::infinity();
      for (const auto& d : axes) {
        const double cost = placement_cost(m.mesh, d);
        if (cost < best_cost) best_cost = cost, best = d;
      }
      place_part(m, best, printer);
    }
    for (const auto* group : {&out.shell, &out.metamold})
      for (const auto& p : *group)
        if (!p.fits) out.warnings.push_back(p.fit_note);
    timer.lap("placement");
    progress.update("mold solids", 1.0);
    return out;
  } catch (const openvdb::Exception& e) {
    return core::fail(core::ErrorCode::Internal,
                      std::string("OpenVDB failed while building the mold: ") + e.what());
  } catch (const std::bad_alloc&) {
    return core::fail(core::ErrorCode::Internal,
                      "out of memory while building the mold solids; use larger voxels (solids.voxel_mm)");
  }
}

}  // namespace moldcell::planner
