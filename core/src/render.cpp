// The software rasteriser, PNG output through libpng's simplified API, and the coloured PLY reader.

#include <moldcell/core/render.hpp>

#include <moldcell/core/atomic_file.hpp>
#include <moldcell/core/config.hpp>

#include <algorithm>
#include <atomic>
#include <bit>
#include <charconv>
#include <cmath>
#include <cstring>
#include <limits>
#include <memory>
#include <numbers>
#include <optional>
#include <string_view>
#include <type_traits>

#include <fmt/format.h>
#include <png.h>
#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_reduce.h>

namespace moldcell::core {

namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

// A Vec3 as a JSON array of three numbers; any other length leaves NaN, which check_params reports.
void vec3_field(FieldVisitor& v, const char* key, Vec3& value) {
  std::vector<double> a{value.x, value.y, value.z};
  v.field(key, a);
  value = a.size() == 3 ? Vec3{a[0], a[1], a[2]} : Vec3{kNaN, kNaN, kNaN};
}

}  // namespace

void describe(RenderParams& p, FieldVisitor& v) {
  v.field("width", p.width, {.min = 16, .max = 16384});
  v.field("height", p.height, {.min = 16, .max = 16384});
  v.field("supersample", p.supersample, {.min = 1, .max = 4});
  vec3_field(v, "view_dir", p.view_dir);
  vec3_field(v, "up", p.up);
  v.field("margin_rel", p.margin_rel, {.min = 0, .max = 0.45});
  v.object("background", [&](FieldVisitor& w) {
    int c[3] = {p.background[0], p.background[1], p.background[2]};
    w.field("r", c[0], {.min = 0, .max = 255});
    w.field("g", c[1], {.min = 0, .max = 255});
    w.field("b", c[2], {.min = 0, .max = 255});
    for (int k = 0; k < 3; ++k) p.background[k] = static_cast<std::uint8_t>(c[k]);
  });
  v.field("outlines", p.outlines);
  v.field("crease_deg", p.crease_deg, {.min = 1, .max = 180});
}

Result<void> check_params(const RenderParams& p) {
  auto in = [](double x, double lo, double hi) { return std::isfinite(x) && x >= lo && x <= hi; };
  if (!in(p.width, 16, 16384))
    return fail(ErrorCode::InvalidArgument, fmt::format("width = {} is outside [16, 16384]", p.width));
  if (!in(p.height, 16, 16384))
    return fail(ErrorCode::InvalidArgument, fmt::format("height = {} is outside [16, 16384]", p.height));
  if (!in(p.supersample, 1, 4))
    return fail(ErrorCode::InvalidArgument, fmt::format("supersample = {} is outside [1, 4]", p.supersample));
  const double samples = double(p.width) * p.height * p.supersample * p.supersample;
  if (samples > double(1 << 27))
    return fail(
        ErrorCode::InvalidArgument,
        fmt::format("{} × {} pixels at supersample {} need {:.0f} million samples, more than the 134 million "
                    "allowed: lower the size or the supersampling",
                    p.width, p.height, p.supersample, samples / 1e6));
  if (!is_finite(p.view_dir) || norm(p.view_dir) == 0)
    return fail(ErrorCode::InvalidArgument, "view_dir must be three finite numbers, not all zero");
  if (!is_finite(p.up) || norm(p.up) == 0)
    return fail(ErrorCode::InvalidArgument, "up must be three finite numbers, not all zero");
  if (!in(p.margin_rel, 0, 0.45))
    return fail(ErrorCode::InvalidArgument,
                fmt::format("margin_rel = {} is outside [0, 0.45]", p.margin_rel));
  if (!in(p.crease_deg, 1, 180))
    return fail(ErrorCode::InvalidArgument, fmt::format("crease_deg = {} is outside [1, 180]", p.crease_deg));
  if (!p.fit_box.empty() && (!is_finite(p.fit_box.min) || !is_finite(p.fit_box.max)))
    return fail(ErrorCode::InvalidArgument, "fit_box must be finite");
  return {};
}

Vec2 ViewTransform::to_pixel(const Vec3& p) const {
  return {(dot(p, right) - centre_right) * px_per_mm + 0.5 * width,
          0.5 * height - (dot(p, up) - centre_up) * px_per_mm};
}

namespace {

// An array of trivially copyable values left uninitialised (std::vector would zero it first).
template <class T>
class Buffer {
 public:
  explicit Buffer(std::size_t n) : data_(n ? new T[n] : nullptr) {}
  T* data() { return data_.get(); }
  const T* data() const { return data_.get(); }
  T& operator[](std::size_t i) { return data_[i]; }
  const T& operator[](std::size_t i) const { return data_[i]; }

 private:
  std::unique_ptr<T[]> data_;
};

// ---------------------------------------------------------------------------------------------
// Camera and projection

constexpr int kSubBits = 8;  // fixed-point sample coordinates: 1/256 sample
constexpr std::int64_t kSub = std::int64_t{1} << kSubBits;
// Fixed-point coordinates stay within ±2^29 so that edge functions (products of two differences
// of at most 2^30, summed) fit an int64 exactly.
constexpr double kFarLimit = double(1 << 29);
constexpr std::int32_t kInvalid = std::numeric_limits<std::int32_t>::min();
constexpr std::uint64_t kEmpty = ~std::uint64_t{0};
constexpr double kCoplanarCos = 0.985;  // cos 10°

struct Camera {
  Vec3 r, u, f;           // right, up, forward (unit)
  double cr = 0, cu = 0;  // scene coordinates at the image centre
  double scale = 1;       // samples per mm
  double depth_min = 0;   // dot(p, f) mapped to depth 0
  double depth_inv = 1;   // 1 / depth range: depth 1 at the farthest vertex
  int sw = 0, sh = 0;     // sample buffer size
  int ss = 1;

  double sx(const Vec3& p) const { return (dot(p, r) - cr) * scale + 0.5 * sw; }
  double sy(const Vec3& p) const { return 0.5 * sh - (dot(p, u) - cu) * scale; }
};

void camera_axes(const RenderParams& p, Camera& cam) {
  cam.f = normalized(p.view_dir);
  Vec3 right = cross(cam.f, normalized(p.up));
  for (const Vec3& alt : {Vec3{0, 1, 0}, Vec3{1, 0, 0}})
    if (norm(right) < 1e-9) right = cross(cam.f, alt);
  cam.r = normalized(right);
  cam.u = cross(cam.r, cam.f);
}

struct Extent {
  double lo[3] = {std::numeric_limits<double>::infinity(), std::numeric_limits<double>::infinity(),
                  std::numeric_limits<double>::infinity()};
  double hi[3] = {-std::numeric_limits<double>::infinity(), -std::numeric_limits<double>::infinity(),
                  -std::numeric_limits<double>::infinity()};
  void add(int axis, double v) {
    lo[axis] = std::min(lo[axis], v);
    hi[axis] = std::max(hi[axis], v);
  }
  void merge(const Extent& o) {
    for (int k = 0; k < 3; ++k) lo[k] = std::min(lo[k], o.lo[k]), hi[k] = std::max(hi[k], o.hi[k]);
  }
  bool empty(int axis) const { return lo[axis] > hi[axis]; }
};

Extent mesh_extent(const Mesh& m, const Camera& cam) {
  return tbb::parallel_reduce(
      tbb::blocked_range<std::size_t>(0, m.vertices.size(), 1 << 14), Extent{},
      [&](const tbb::blocked_range<std::size_t>& range, Extent e) {
        for (std::size_t i = range.begin(); i != range.end(); ++i) {
          const Vec3& p = m.vertices[i];
          const Vec3 q{dot(p, cam.r), dot(p, cam.u), dot(p, cam.f)};
          if (!is_finite(q)) continue;
          for (int k = 0; k < 3; ++k) e.add(k, q[k]);
        }
        return e;
      },
      [](Extent a, const Extent& b) {
        a.merge(b);
        return a;
      });
}

void fit_camera(std::span<const RenderMesh> meshes, std::span<const Arrow> arrows,
                std::span<const Marker> markers, const RenderParams& p, Camera& cam) {
  cam.ss = p.supersample;
  cam.sw = p.width * p.supersample;
  cam.sh = p.height * p.supersample;
  Extent scene;
  for (const auto& m : meshes) scene.merge(mesh_extent(*m.mesh, cam));
  Extent frame = scene;
  auto add_point = [&](Extent& e, const Vec3& q) {
    e.add(0, dot(q, cam.r));
    e.add(1, dot(q, cam.u));
  };
  for (const auto& a : arrows) add_point(frame, a.from), add_point(frame, a.to);
  for (const auto& m : markers) add_point(frame, m.at);
  if (!p.fit_box.empty()) {
    frame = Extent{};
    for (int c = 0; c < 8; ++c)
      add_point(frame, {c & 1 ? p.fit_box.max.x : p.fit_box.min.x, c & 2 ? p.fit_box.max.y : p.fit_box.min.y,
                        c & 4 ? p.fit_box.max.z : p.fit_box.min.z});
  }
  if (!frame.empty(0)) {
    cam.cr = 0.5 * frame.lo[0] + 0.5 * frame.hi[0];
    cam.cu = 0.5 * frame.lo[1] + 0.5 * frame.hi[1];
    const double ext_r = frame.hi[0] - frame.lo[0], ext_u = frame.hi[1] - frame.lo[1];
    const double avail_w = cam.sw * (1 - 2 * p.margin_rel), avail_h = cam.sh * (1 - 2 * p.margin_rel);
    double scale = std::numeric_limits<double>::infinity();
    if (ext_r > 0) scale = std::min(scale, avail_w / ext_r);
    if (ext_u > 0) scale = std::min(scale, avail_h / ext_u);
    cam.scale = std::isfinite(scale) && scale > 0 ? scale : 1.0;
  }
  if (!scene.empty(2)) {
    cam.depth_min = scene.lo[2];
    const double range = scene.hi[2] - scene.lo[2];
    cam.depth_inv = range > 0 ? 1 / range : 1;
  }
}

// A vertex in fixed-point sample coordinates with its depth in [0, 1]; x = kInvalid when unusable.
struct Projected {
  std::int32_t x, y;
  float z;
};

Buffer<Projected> project(const Mesh& m, const Camera& cam) {
  Buffer<Projected> out(m.vertices.size());
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, m.vertices.size(), 1 << 14),
                    [&](const tbb::blocked_range<std::size_t>& range) {
                      for (std::size_t i = range.begin(); i != range.end(); ++i) {
                        const Vec3& p = m.vertices[i];
                        const double x = cam.sx(p) * kSub, y = cam.sy(p) * kSub;
                        if (!(std::abs(x) < kFarLimit && std::abs(y) < kFarLimit)) {
                          out[i] = {kInvalid, kInvalid, 0.f};
                          continue;
                        }
                        const double z =
                            std::clamp((dot(p, cam.f) - cam.depth_min) * cam.depth_inv, 0.0, 1.0);
                        out[i] = {static_cast<std::int32_t>(std::lround(x)),
                                  static_cast<std::int32_t>(std::lround(y)), static_cast<float>(z)};
                      }
                    });
  return out;
}

// ---------------------------------------------------------------------------------------------
// Shading

// Face data the resolve pass needs: the shaded colour (bytes 0-2), the part it belongs to (mesh
// index and base colour: a line is drawn where parts meet), and the camera-frame normal turned
// towards the camera (nf <= 0).
struct FaceInfo {
  std::uint32_t rgb;
  std::uint32_t part;
  float nr, nu, nf;
};

struct Lights {
  Vec3 key, fill;  // unit directions towards the lights, scene coordinates
};

Lights make_lights(const Camera& cam) {
  // In the camera's frame: the key light from the upper left, in front; a weak fill from the lower right.
  return {normalized(-0.75 * cam.f + 0.8 * cam.u - 0.55 * cam.r),
          normalized(-0.5 * cam.f - 0.3 * cam.u + 0.8 * cam.r)};
}

std::uint32_t shade(const Rgb& base, const Vec3& n, const Camera& cam, const Lights& lights) {
  const double facing = std::max(0.0, -dot(n, cam.f));
  const double intensity = 0.30 + 0.62 * std::max(0.0, dot(n, lights.key)) +
                           0.14 * std::max(0.0, dot(n, lights.fill)) + 0.10 * facing;
  const double rim = 0.22 * (1 - facing) * (1 - facing) * (1 - facing);
  std::uint32_t out = 0;
  for (int k = 0; k < 3; ++k) {
    const double c = base[k] * intensity + 255 * rim;
    out |= static_cast<std::uint32_t>(std::clamp(std::lround(c), 0L, 255L)) << (8 * k);
  }
  return out;
}

// ---------------------------------------------------------------------------------------------
// Rasterising

// Keeps the nearer key: (depth bits << 32 | face). Positive floats order like their bit patterns.
inline void depth_min(std::uint64_t& slot, std::uint64_t key) {
  std::atomic_ref<std::uint64_t> ref(slot);
  std::uint64_t cur = ref.load(std::memory_order_relaxed);
  while (key < cur && !ref.compare_exchange_weak(cur, key, std::memory_order_relaxed)) {
  }
}

inline std::int64_t floor_div(std::int64_t a, std::int64_t b) {
  return a >= 0 ? a / b : -((-a + b - 1) / b);
}
inline std::int64_t ceil_div(std::int64_t a, std::int64_t b) {
  return -floor_div(-a, b);
}

// Which side owns the samples exactly on an edge: an edge and its reverse always answer differently,
// so the two triangles sharing an edge never both draw, nor both skip, a sample on it.
inline bool owns_edge(std::int64_t dx, std::int64_t dy) {
  return dy > 0 || (dy == 0 && dx < 0);
}

void rasterise(Projected a, Projected b, Projected c, std::uint32_t face, const Camera& cam,
               std::uint64_t* samples) {
  if (a.x == kInvalid || b.x == kInvalid || c.x == kInvalid) return;
  std::int64_t area = (std::int64_t(b.x) - a.x) * (std::int64_t(c.y) - a.y) -
                      (std::int64_t(b.y) - a.y) * (std::int64_t(c.x) - a.x);
  if (area == 0) return;
  if (area < 0) {
    std::swap(b, c);
    area = -area;
  }
  const std::int64_t min_x = std::min({a.x, b.x, c.x}), max_x = std::max({a.x, b.x, c.x});
  const std::int64_t min_y = std::min({a.y, b.y, c.y}), max_y = std::max({a.y, b.y, c.y});
  const std::int64_t i0 = std::max<std::int64_t>(0, ceil_div(min_x - kSub / 2, kSub));
  const std::int64_t i1 = std::min<std::int64_t>(cam.sw - 1, floor_div(max_x - kSub / 2, kSub));
  const std::int64_t j0 = std::max<std::int64_t>(0, ceil_div(min_y - kSub / 2, kSub));
  const std::int64_t j1 = std::min<std::int64_t>(cam.sh - 1, floor_div(max_y - kSub / 2, kSub));
  if (i0 > i1 || j0 > j1) return;

  // Edge functions E(p, q)(s) = (q - p) × (s - p), opposite the vertex whose weight they are.
  struct Edge {
    std::int64_t step_x, step_y, row;
  };
  const std::int64_t sx0 = i0 * kSub + kSub / 2, sy0 = j0 * kSub + kSub / 2;
  auto edge = [&](const Projected& p, const Projected& q) {
    const std::int64_t dx = std::int64_t(q.x) - p.x, dy = std::int64_t(q.y) - p.y;
    const std::int64_t bias = owns_edge(dx, dy) ? 0 : -1;
    return Edge{-dy * kSub, dx * kSub, dx * (sy0 - p.y) - dy * (sx0 - p.x) + bias};
  };
  Edge wa = edge(b, c), wb = edge(c, a), wc = edge(a, b);
  const double inv_area = 1.0 / static_cast<double>(area);
  const double za = a.z * inv_area, zb = b.z * inv_area, zc = c.z * inv_area;
  for (std::int64_t j = j0; j <= j1; ++j) {
    std::int64_t ea = wa.row, eb = wb.row, ec = wc.row;
    std::uint64_t* row = samples + static_cast<std::size_t>(j) * cam.sw;
    for (std::int64_t i = i0; i <= i1; ++i) {
      if ((ea | eb | ec) >= 0) {
        const double z = std::clamp(double(ea) * za + double(eb) * zb + double(ec) * zc, 0.0, 1.0);
        const std::uint64_t key =
            (std::uint64_t{std::bit_cast<std::uint32_t>(static_cast<float>(z))} << 32) | face;
        depth_min(row[i], key);
      }
      ea += wa.step_x, eb += wb.step_x, ec += wc.step_x;
    }
    wa.row += wa.step_y, wb.row += wb.step_y, wc.row += wc.step_y;
  }
}

// ---------------------------------------------------------------------------------------------
// Resolving samples to colours, with outlines

struct Resolver {
  const std::uint64_t* samples;
  const FaceInfo* faces;
  const Camera& cam;
  Rgb background;
  bool outlines;
  double cos_crease;
  double sample_depth;  // the depth of one sample's width, in normalised depth units

  static float depth_of(std::uint64_t key) {
    return std::bit_cast<float>(static_cast<std::uint32_t>(key >> 32));
  }

  // The depth change of a face's plane over `k` samples in direction d (orthographic: linear), in
  // normalised depth; faces seen nearly edge-on are capped at a slope of 20 sample widths a sample.
  double slope(const FaceInfo& f, const int d[2], int k) const {
    const double nf = std::min(-0.05, double(f.nf));
    return k * (-(f.nr / nf) * d[0] + (f.nu / nf) * d[1]) * sample_depth;
  }

  // 0: no line, 1: crease, 2: silhouette, occluding edge or a boundary between parts (meshes or base
  // colours). A sample is on an occluding edge when a sample within `ss` of it is background or
  // farther than either face's plane explains (the nearer side carries the line, so lines are `ss`
  // samples wide: one pixel); on a part boundary when such a neighbour belongs to another part and
  // touches it; and on a crease when its direct neighbour continues the surface with a normal turned
  // by more than the crease angle (both sides carry it).
  int line_at(int i, int j) const {
    const std::uint64_t key = samples[std::size_t(j) * cam.sw + i];
    const std::uint32_t face = static_cast<std::uint32_t>(key);
    const FaceInfo& fs = faces[face];
    const double ds = depth_of(key);
    int line = 0;
    constexpr int dirs[4][2] = {{1, 0}, {-1, 0}, {0, 1}, {0, -1}};
    for (const auto& d : dirs)
      for (int k = 1; k <= cam.ss; ++k) {
        const int ni = i + d[0] * k, nj = j + d[1] * k;
        if (ni < 0 || nj < 0 || ni >= cam.sw || nj >= cam.sh) break;
        const std::uint64_t nkey = samples[std::size_t(nj) * cam.sw + ni];
        if (nkey == kEmpty) return 2;
        const std::uint32_t nface = static_cast<std::uint32_t>(nkey);
        if (nface == face) continue;
        const FaceInfo& fn = faces[nface];
        const double gap = depth_of(nkey) - ds;
        const double tol = 3.0 * k * sample_depth;
        const double a = slope(fs, d, k), b = slope(fn, d, k);
        if (gap > std::max(a, b) + tol) return 2;
        if (gap < std::min(a, b) - tol) continue;  // the neighbour is in front: its line
        const double cos_normals = double(fs.nr) * fn.nr + double(fs.nu) * fn.nu + double(fs.nf) * fn.nf;
        // Touching parts are outlined, except where they coincide in one plane: a seam there shows by
        // its colours, while coincident surfaces would fill with z-fighting lines.
        if (fn.part != fs.part && cos_normals < kCoplanarCos) return 2;
        if (k == 1 && cos_normals < cos_crease) line = 1;
      }
    return line;
  }

  void row(int j, std::uint8_t* out) const {
    for (int i = 0; i < cam.sw; ++i, out += 3) {
      const std::uint64_t key = samples[std::size_t(j) * cam.sw + i];
      if (key == kEmpty) {
        out[0] = background[0], out[1] = background[1], out[2] = background[2];
        continue;
      }
      const std::uint32_t c = faces[static_cast<std::uint32_t>(key)].rgb;
      const int line = outlines ? line_at(i, j) : 0;
      const int keep = line == 2 ? 77 : line == 1 ? 150 : 256;  // out of 256
      for (int k = 0; k < 3; ++k) out[k] = static_cast<std::uint8_t>((((c >> (8 * k)) & 0xff) * keep) >> 8);
    }
  }
};

// ---------------------------------------------------------------------------------------------
// Overlays: arrows and markers, by signed distance (negative inside), in sample units

struct P2 {
  double x, y;
};
inline P2 operator-(P2 a, P2 b) {
  return {a.x - b.x, a.y - b.y};
}
inline P2 operator+(P2 a, P2 b) {
  return {a.x + b.x, a.y + b.y};
}
inline P2 operator*(P2 a, double s) {
  return {a.x * s, a.y * s};
}
inline double dot2(P2 a, P2 b) {
  return a.x * b.x + a.y * b.y;
}
inline double cross2(P2 a, P2 b) {
  return a.x * b.y - a.y * b.x;
}
inline double len2(P2 a) {
  return std::sqrt(dot2(a, a));
}

double segment_distance(P2 p, P2 a, P2 b) {
  const P2 ab = b - a;
  const double l = dot2(ab, ab);
  const double t = l > 0 ? std::clamp(dot2(p - a, ab) / l, 0.0, 1.0) : 0.0;
  return len2(p - (a + ab * t));
}

double triangle_sd(P2 p, P2 a, P2 b, P2 c) {
  const double d =
      std::min({segment_distance(p, a, b), segment_distance(p, b, c), segment_distance(p, c, a)});
  const double s0 = cross2(b - a, p - a), s1 = cross2(c - b, p - b), s2 = cross2(a - c, p - c);
  const bool inside = (s0 >= 0 && s1 >= 0 && s2 >= 0) || (s0 <= 0 && s1 <= 0 && s2 <= 0);
  return inside ? -d : d;
}

struct Canvas {
  std::uint8_t* rgb;
  int w, h;

  // Paints every sample whose centre has sd <= 0 in `fill` and 0 < sd <= outline in `edge`, over the
  // box [x0, x1] × [y0, y1] (sample units).
  template <class Sd>
  void paint(double x0, double y0, double x1, double y1, double outline, Rgb fill, Rgb edge, Sd&& sd) {
    // Clamped as doubles first: a point far outside the frame (params.fit_box) must not overflow an int.
    auto clamp_to = [](double v, int hi) { return int(std::clamp(v, -1.0, double(hi))); };
    const int i0 = std::max(0, clamp_to(std::floor(x0 - outline - 1), w)),
              i1 = std::min(w - 1, clamp_to(std::ceil(x1 + outline + 1), w));
    const int j0 = std::max(0, clamp_to(std::floor(y0 - outline - 1), h)),
              j1 = std::min(h - 1, clamp_to(std::ceil(y1 + outline + 1), h));
    for (int j = j0; j <= j1; ++j)
      for (int i = i0; i <= i1; ++i) {
        const double d = sd(P2{i + 0.5, j + 0.5});
        if (d > outline) continue;
        const Rgb& c = d <= 0 ? fill : edge;
        std::uint8_t* o = &rgb[(std::size_t(j) * w + i) * 3];
        o[0] = c[0], o[1] = c[1], o[2] = c[2];
      }
  }
};

Rgb darker(const Rgb& c) {
  return {static_cast<std::uint8_t>(c[0] * 45 / 100), static_cast<std::uint8_t>(c[1] * 45 / 100),
          static_cast<std::uint8_t>(c[2] * 45 / 100)};
}

void draw_arrow(Canvas& canvas, const Arrow& a, const Camera& cam) {
  const P2 tail{cam.sx(a.from), cam.sy(a.from)}, tip{cam.sx(a.to), cam.sy(a.to)};
  const double ss = cam.ss, w = a.width_px * ss, outline = ss;
  const double head_w = 3.5 * w;
  const double length = len2(tip - tail);
  const double head = a.head_length_px > 0 ? a.head_length_px * ss : std::min(4 * w, 0.5 * length);
  const Rgb edge = darker(a.colour);
  if (length < head_w) {
    // Seen end-on: a ring with a dot at the tip.
    const double r = 0.5 * head_w;
    canvas.paint(tip.x - r, tip.y - r, tip.x + r, tip.y + r, outline, a.colour, edge, [&](P2 p) {
      const double d = len2(p - tip);
      return std::min(std::abs(d - (r - 0.25 * w)) - 0.25 * w, d - 0.4 * w);
    });
    return;
  }
  const P2 dir = (tip - tail) * (1 / length), side{-dir.y, dir.x};
  const double head_len = std::min(head, length);
  const P2 base = tip - dir * head_len;
  const P2 b1 = base + side * (0.5 * head_w), b2 = base - side * (0.5 * head_w);
  const bool shaft = length - head_len > 0;
  // The shaft stops half a width inside the head so that its round end never shows.
  const P2 shaft_end = tip - dir * std::max(0.0, head_len - 0.5 * w);
  canvas.paint(std::min({tail.x, b1.x, b2.x, tip.x}) - w, std::min({tail.y, b1.y, b2.y, tip.y}) - w,
               std::max({tail.x, b1.x, b2.x, tip.x}) + w, std::max({tail.y, b1.y, b2.y, tip.y}) + w, outline,
               a.colour, edge, [&](P2 p) {
                 double d = triangle_sd(p, tip, b1, b2);
                 if (shaft) d = std::min(d, segment_distance(p, tail, shaft_end) - 0.5 * w);
                 return d;
               });
}

void draw_marker(Canvas& canvas, const Marker& m, const Camera& cam) {
  const P2 c{cam.sx(m.at), cam.sy(m.at)};
  const double r = m.radius_px * cam.ss;
  canvas.paint(c.x - r, c.y - r, c.x + r, c.y + r, cam.ss, m.colour, darker(m.colour),
               [&](P2 p) { return len2(p - c) - r; });
}

Result<void> check_scene(std::span<const RenderMesh> meshes, std::span<const Arrow> arrows,
                         std::span<const Marker> markers) {
  std::size_t total = 0;
  for (std::size_t k = 0; k < meshes.size(); ++k) {
    const RenderMesh& m = meshes[k];
    if (!m.mesh) return fail(ErrorCode::InvalidArgument, fmt::format("render: mesh {} is null", k));
    if (!m.face_colours.empty() && m.face_colours.size() != m.mesh->triangles.size())
      return fail(ErrorCode::InvalidArgument,
                  fmt::format("render: mesh {} has {} face colours for {} triangles", k,
                              m.face_colours.size(), m.mesh->triangles.size()));
    const std::size_t nv = m.mesh->vertices.size();
    const bool bad = tbb::parallel_reduce(
        tbb::blocked_range<std::size_t>(0, m.mesh->triangles.size(), 1 << 14), false,
        [&](const tbb::blocked_range<std::size_t>& r, bool acc) {
          for (std::size_t t = r.begin(); t != r.end() && !acc; ++t)
            for (auto v : m.mesh->triangles[t]) acc |= v >= nv;
          return acc;
        },
        [](bool a, bool b) { return a || b; });
    if (bad)
      return fail(ErrorCode::InvalidArgument,
                  fmt::format("render: mesh {} has a vertex index out of range ({} vertices)", k, nv));
    total += m.mesh->triangles.size();
  }
  if (total >= std::size_t{0xffffffff})
    return fail(ErrorCode::InvalidArgument, fmt::format("render: {} triangles, more than 2^32 - 2", total));
  for (std::size_t k = 0; k < arrows.size(); ++k) {
    const Arrow& a = arrows[k];
    if (!is_finite(a.from) || !is_finite(a.to))
      return fail(ErrorCode::InvalidArgument, fmt::format("render: arrow {} has a non-finite end", k));
    if (!(a.width_px > 0 && a.width_px <= 200))
      return fail(ErrorCode::InvalidArgument,
                  fmt::format("render: arrow {} width_px = {} is outside (0, 200]", k, a.width_px));
    if (!(a.head_length_px >= 0 && a.head_length_px <= 1000))
      return fail(
          ErrorCode::InvalidArgument,
          fmt::format("render: arrow {} head_length_px = {} is outside [0, 1000]", k, a.head_length_px));
  }
  for (std::size_t k = 0; k < markers.size(); ++k) {
    const Marker& m = markers[k];
    if (!is_finite(m.at))
      return fail(ErrorCode::InvalidArgument, fmt::format("render: marker {} is not finite", k));
    if (!(m.radius_px > 0 && m.radius_px <= 500))
      return fail(ErrorCode::InvalidArgument,
                  fmt::format("render: marker {} radius_px = {} is outside (0, 500]", k, m.radius_px));
  }
  return {};
}

}  // namespace

Result<Image> render(std::span<const RenderMesh> meshes, std::span<const Arrow> arrows,
                     std::span<const Marker> markers, const RenderParams& params) {
  if (auto c = check_params(params); !c) return fail(c.error().code, "render: " + c.error().message);
  if (auto c = check_scene(meshes, arrows, markers); !c) return tl::unexpected(c.error());

  Camera cam;
  camera_axes(params, cam);
  fit_camera(meshes, arrows, markers, params, cam);
  const Lights lights = make_lights(cam);

  std::size_t total = 0;
  for (const auto& m : meshes) total += m.mesh->triangles.size();
  // The big buffers are left uninitialised and filled in parallel: first touches of fresh pages
  // dominate the time of a simple scene, and so are shared between the threads.
  const std::size_t sample_count = std::size_t(cam.sw) * cam.sh;
  Buffer<FaceInfo> faces(total);
  Buffer<std::uint64_t> samples(sample_count);
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, sample_count, 1 << 16),
                    [&](const tbb::blocked_range<std::size_t>& r) {
                      std::fill(samples.data() + r.begin(), samples.data() + r.end(), kEmpty);
                    });

  std::size_t offset = 0;
  for (std::size_t k = 0; k < meshes.size(); ++k) {
    const RenderMesh& rm = meshes[k];
    const Mesh& m = *rm.mesh;
    const auto projected = project(m, cam);
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, m.triangles.size(), 1 << 10),
                      [&](const tbb::blocked_range<std::size_t>& r) {
                        for (std::size_t t = r.begin(); t != r.end(); ++t) {
                          const Triangle& tri = m.triangles[t];
                          Vec3 n = normalized(cross(m.vertices[tri[1]] - m.vertices[tri[0]],
                                                    m.vertices[tri[2]] - m.vertices[tri[0]]));
                          if (!is_finite(n)) n = Vec3{};
                          if (dot(n, cam.f) > 0) n = -n;
                          const Rgb& base = rm.face_colours.empty() ? rm.colour : rm.face_colours[t];
                          const std::size_t g = offset + t;
                          const std::uint32_t part = std::uint32_t(k) << 24 | std::uint32_t(base[0]) << 16 |
                                                     std::uint32_t(base[1]) << 8 | base[2];
                          faces[g] = {shade(base, n, cam, lights), part, float(dot(n, cam.r)),
                                      float(dot(n, cam.u)), float(dot(n, cam.f))};
                          rasterise(projected[tri[0]], projected[tri[1]], projected[tri[2]],
                                    static_cast<std::uint32_t>(g), cam, samples.data());
                        }
                      });
    offset += m.triangles.size();
  }

  Buffer<std::uint8_t> fine(sample_count * 3);
  const Resolver resolver{.samples = samples.data(),
                          .faces = faces.data(),
                          .cam = cam,
                          .background = params.background,
                          .outlines = params.outlines,
                          .cos_crease = std::cos(params.crease_deg * std::numbers::pi / 180),
                          .sample_depth = cam.depth_inv / cam.scale};
  tbb::parallel_for(tbb::blocked_range<int>(0, cam.sh, 8), [&](const tbb::blocked_range<int>& r) {
    for (int j = r.begin(); j != r.end(); ++j) resolver.row(j, fine.data() + std::size_t(j) * cam.sw * 3);
  });
  samples = Buffer<std::uint64_t>(0);

  Canvas canvas{fine.data(), cam.sw, cam.sh};
  for (const auto& a : arrows) draw_arrow(canvas, a, cam);
  for (const auto& m : markers) draw_marker(canvas, m, cam);

  Image image;
  image.width = params.width;
  image.height = params.height;
  image.rgb.resize(std::size_t(params.width) * params.height * 3);
  const int ss = cam.ss, n = ss * ss;
  tbb::parallel_for(tbb::blocked_range<int>(0, params.height, 8), [&](const tbb::blocked_range<int>& r) {
    for (int y = r.begin(); y != r.end(); ++y)
      for (int x = 0; x < params.width; ++x)
        for (int k = 0; k < 3; ++k) {
          int sum = 0;
          for (int dy = 0; dy < ss; ++dy)
            for (int dx = 0; dx < ss; ++dx)
              sum += fine[((std::size_t(y) * ss + dy) * cam.sw + x * ss + dx) * 3 + k];
          image.rgb[(std::size_t(y) * params.width + x) * 3 + k] =
              static_cast<std::uint8_t>((sum + n / 2) / n);
        }
  });
  image.view = {cam.r, cam.u, cam.f, cam.cr, cam.cu, cam.scale / ss, params.width, params.height};
  return image;
}

// ---------------------------------------------------------------------------------------------
// PNG

Result<std::string> encode_png(const Image& image) {
  if (image.width <= 0 || image.height <= 0 ||
      image.rgb.size() != std::size_t(image.width) * std::size_t(image.height) * 3)
    return fail(ErrorCode::InvalidArgument, fmt::format("encode_png: {} bytes for a {} × {} RGB image",
                                                        image.rgb.size(), image.width, image.height));
  png_image png{};
  png.version = PNG_IMAGE_VERSION;
  png.width = static_cast<png_uint_32>(image.width);
  png.height = static_cast<png_uint_32>(image.height);
  png.format = PNG_FORMAT_RGB;
  png_alloc_size_t size = PNG_IMAGE_PNG_SIZE_MAX(png);
  Buffer<char> buffer(size);
  if (!png_image_write_to_memory(&png, buffer.data(), &size, 0, image.rgb.data(), 0, nullptr)) {
    std::string message = png.message;
    png_image_free(&png);
    return fail(ErrorCode::Internal, "libpng failed to encode the image: " + message);
  }
  return std::string(buffer.data(), size);
}

Result<void> write_png(const Image& image, const std::filesystem::path& path) {
  auto bytes = encode_png(image);
  if (!bytes) return fail(bytes.error().code, path.string() + ": " + bytes.error().message);
  return write_file_atomic(path, *bytes);
}

// ---------------------------------------------------------------------------------------------
// Coloured PLY

namespace {

enum class PlyType { I8, U8, I16, U16, I32, U32, F32, F64 };

std::optional<PlyType> ply_type(std::string_view s) {
  if (s == "char" || s == "int8") return PlyType::I8;
  if (s == "uchar" || s == "uint8") return PlyType::U8;
  if (s == "short" || s == "int16") return PlyType::I16;
  if (s == "ushort" || s == "uint16") return PlyType::U16;
  if (s == "int" || s == "int32") return PlyType::I32;
  if (s == "uint" || s == "uint32") return PlyType::U32;
  if (s == "float" || s == "float32") return PlyType::F32;
  if (s == "double" || s == "float64") return PlyType::F64;
  return std::nullopt;
}

std::size_t size_of(PlyType t) {
  switch (t) {
    case PlyType::I8:
    case PlyType::U8:
      return 1;
    case PlyType::I16:
    case PlyType::U16:
      return 2;
    case PlyType::I32:
    case PlyType::U32:
    case PlyType::F32:
      return 4;
    case PlyType::F64:
      return 8;
  }
  return 1;
}

bool is_float(PlyType t) {
  return t == PlyType::F32 || t == PlyType::F64;
}

struct PlyProperty {
  std::string name;
  PlyType type = PlyType::U8;
  bool list = false;
  PlyType count_type = PlyType::U8;
};

struct PlyElement {
  std::string name;
  std::uint64_t count = 0;
  std::vector<PlyProperty> props;
};

enum class PlyFormat { Ascii, Little, Big };

struct PlyHeader {
  PlyFormat format = PlyFormat::Ascii;
  std::vector<PlyElement> elements;
  std::size_t body = 0;  // offset of the first byte after end_header
};

std::vector<std::string_view> words(std::string_view line) {
  std::vector<std::string_view> out;
  std::size_t i = 0;
  while (i < line.size()) {
    while (i < line.size() && (line[i] == ' ' || line[i] == '\t' || line[i] == '\r')) ++i;
    const std::size_t start = i;
    while (i < line.size() && line[i] != ' ' && line[i] != '\t' && line[i] != '\r') ++i;
    if (i > start) out.push_back(line.substr(start, i - start));
  }
  return out;
}

// The header, or nothing when the file is not a PLY this reader handles (then read_mesh decides).
std::optional<PlyHeader> parse_ply_header(std::string_view text) {
  PlyHeader h;
  std::size_t pos = 0;
  bool first = true, have_format = false;
  while (pos < text.size() && pos < (std::size_t{1} << 20)) {
    const std::size_t nl = text.find('\n', pos);
    if (nl == std::string_view::npos) return std::nullopt;
    const auto w = words(text.substr(pos, nl - pos));
    pos = nl + 1;
    if (first) {
      if (w.size() != 1 || w[0] != "ply") return std::nullopt;
      first = false;
      continue;
    }
    if (w.empty() || w[0] == "comment" || w[0] == "obj_info") continue;
    if (w[0] == "format") {
      if (w.size() < 2) return std::nullopt;
      if (w[1] == "ascii")
        h.format = PlyFormat::Ascii;
      else if (w[1] == "binary_little_endian")
        h.format = PlyFormat::Little;
      else if (w[1] == "binary_big_endian")
        h.format = PlyFormat::Big;
      else
        return std::nullopt;
      have_format = true;
    } else if (w[0] == "element") {
      if (w.size() != 3) return std::nullopt;
      PlyElement e;
      e.name = std::string(w[1]);
      const auto r = std::from_chars(w[2].data(), w[2].data() + w[2].size(), e.count);
      if (r.ec != std::errc{} || r.ptr != w[2].data() + w[2].size()) return std::nullopt;
      h.elements.push_back(std::move(e));
    } else if (w[0] == "property") {
      if (h.elements.empty()) return std::nullopt;
      PlyProperty p;
      if (w.size() == 5 && w[1] == "list") {
        const auto ct = ply_type(w[2]), it = ply_type(w[3]);
        if (!ct || !it || is_float(*ct)) return std::nullopt;
        p = {std::string(w[4]), *it, true, *ct};
      } else if (w.size() == 3) {
        const auto t = ply_type(w[1]);
        if (!t) return std::nullopt;
        p = {std::string(w[2]), *t, false, PlyType::U8};
      } else {
        return std::nullopt;
      }
      h.elements.back().props.push_back(std::move(p));
    } else if (w[0] == "end_header") {
      if (!have_format) return std::nullopt;
      h.body = pos;
      return h;
    } else {
      return std::nullopt;
    }
  }
  return std::nullopt;
}

// Reads successive values of the body as doubles (every PLY scalar fits one exactly).
class BinaryValues {
 public:
  BinaryValues(std::span<const std::byte> b, bool big) : p_(b.data()), end_(b.data() + b.size()), big_(big) {}
  bool next(PlyType t, double& out) {
    const std::size_t n = size_of(t);
    if (static_cast<std::size_t>(end_ - p_) < n) return false;
    unsigned char raw[8];
    std::memcpy(raw, p_, n);
    p_ += n;
    if (big_ != (std::endian::native == std::endian::big)) std::reverse(raw, raw + n);
    switch (t) {
      case PlyType::I8:
        out = static_cast<signed char>(raw[0]);
        break;
      case PlyType::U8:
        out = raw[0];
        break;
      case PlyType::I16:
        out = load<std::int16_t>(raw);
        break;
      case PlyType::U16:
        out = load<std::uint16_t>(raw);
        break;
      case PlyType::I32:
        out = load<std::int32_t>(raw);
        break;
      case PlyType::U32:
        out = load<std::uint32_t>(raw);
        break;
      case PlyType::F32:
        out = load<float>(raw);
        break;
      case PlyType::F64:
        out = load<double>(raw);
        break;
    }
    return true;
  }
  std::size_t remaining() const { return static_cast<std::size_t>(end_ - p_); }

 private:
  template <class T>
  static T load(const unsigned char* raw) {
    T v;
    std::memcpy(&v, raw, sizeof v);
    return v;
  }
  const std::byte* p_;
  const std::byte* end_;
  bool big_;
};

class AsciiValues {
 public:
  explicit AsciiValues(std::string_view t) : t_(t) {}
  bool next(PlyType, double& out) {
    while (pos_ < t_.size() && (t_[pos_] == ' ' || t_[pos_] == '\t' || t_[pos_] == '\r' || t_[pos_] == '\n'))
      ++pos_;
    if (pos_ >= t_.size()) return false;
    const char* b = t_.data() + pos_;
    const char* e = t_.data() + t_.size();
    if (*b == '+') ++b;
    const auto r = std::from_chars(b, e, out);
    if (r.ec != std::errc{}) {
      // "nan" and "inf" parse; anything else is a malformed value.
      return false;
    }
    pos_ = static_cast<std::size_t>(r.ptr - t_.data());
    return true;
  }
  std::size_t remaining() const { return t_.size() - pos_; }

 private:
  std::string_view t_;
  std::size_t pos_ = 0;
};

int colour_channel(std::string_view name) {
  if (name == "red" || name == "diffuse_red" || name == "r") return 0;
  if (name == "green" || name == "diffuse_green" || name == "g") return 1;
  if (name == "blue" || name == "diffuse_blue" || name == "b") return 2;
  return -1;
}

std::uint8_t to_channel(double v, PlyType t) {
  if (is_float(t)) v *= 255;
  if (!std::isfinite(v)) return 0;
  return static_cast<std::uint8_t>(std::clamp(std::lround(v), 0L, 255L));
}

struct PlyData {
  std::vector<Vec3> points;
  std::vector<Rgb> point_colours;  // empty unless the vertices carry all three channels
  std::vector<Triangle> triangles;
  std::vector<Rgb> face_colours;  // empty unless the faces carry all three channels
};

template <class Values>
Result<PlyData> read_ply_body(const PlyHeader& h, Values values, const std::string& name) {
  PlyData d;
  auto truncated = [&](const PlyElement& e, std::uint64_t k) {
    return fail(ErrorCode::Parse,
                fmt::format("{}: the file ends in {} {} of {} (truncated?)", name, e.name, k, e.count));
  };
  constexpr bool ascii = std::is_same_v<Values, AsciiValues>;
  for (const PlyElement& e : h.elements) {
    if (e.props.empty()) continue;
    // The fewest bytes a record can take (a value and a separator in text), so that a count the file
    // cannot hold is refused before anything is allocated.
    std::size_t record = 0;
    for (const auto& p : e.props) record += ascii ? 2 : p.list ? size_of(p.count_type) : size_of(p.type);
    if (e.count > values.remaining() / record)
      return fail(ErrorCode::Parse,
                  fmt::format("{}: declares {} {} records, but only {} bytes follow (truncated?)", name,
                              e.count, e.name, values.remaining()));
    const bool is_vertex = e.name == "vertex", is_face = e.name == "face";
    int xyz[3] = {-1, -1, -1}, rgb[3] = {-1, -1, -1}, list = -1;
    for (int k = 0; k < int(e.props.size()); ++k) {
      const auto& p = e.props[k];
      if (is_vertex && !p.list && (p.name == "x" || p.name == "y" || p.name == "z")) xyz[p.name[0] - 'x'] = k;
      if (!p.list && colour_channel(p.name) >= 0) rgb[colour_channel(p.name)] = k;
      if (is_face && p.list && (p.name == "vertex_indices" || p.name == "vertex_index")) list = k;
    }
    const bool coloured = rgb[0] >= 0 && rgb[1] >= 0 && rgb[2] >= 0;
    if (is_vertex) {
      d.points.reserve(e.count);
      if (coloured) d.point_colours.reserve(e.count);
    }
    if (is_face) {
      d.triangles.reserve(e.count);
      if (coloured) d.face_colours.reserve(e.count);
    }
    std::vector<double> scalars(e.props.size());
    std::vector<std::uint32_t> poly;
    for (std::uint64_t r = 0; r < e.count; ++r) {
      poly.clear();
      for (int k = 0; k < int(e.props.size()); ++k) {
        const auto& p = e.props[k];
        if (!p.list) {
          if (!values.next(p.type, scalars[k])) return truncated(e, r);
          continue;
        }
        double count = 0;
        if (!values.next(p.count_type, count)) return truncated(e, r);
        if (count < 0 || count > 1e6)
          return fail(ErrorCode::Parse,
                      fmt::format("{}: {} {} has a list of {} entries", name, e.name, r, count));
        for (int i = 0; i < int(count); ++i) {
          double v = 0;
          if (!values.next(p.type, v)) return truncated(e, r);
          if (k == list) {
            if (!(v >= 0 && v < 4294967295.0))
              return fail(ErrorCode::Parse, fmt::format("{}: face {} has the vertex index {}", name, r, v));
            poly.push_back(static_cast<std::uint32_t>(v));
          }
        }
      }
      if (is_vertex) {
        d.points.push_back({scalars[xyz[0]], scalars[xyz[1]], scalars[xyz[2]]});
        if (coloured)
          d.point_colours.push_back({to_channel(scalars[rgb[0]], e.props[rgb[0]].type),
                                     to_channel(scalars[rgb[1]], e.props[rgb[1]].type),
                                     to_channel(scalars[rgb[2]], e.props[rgb[2]].type)});
      } else if (is_face) {
        const Rgb c = coloured ? Rgb{to_channel(scalars[rgb[0]], e.props[rgb[0]].type),
                                     to_channel(scalars[rgb[1]], e.props[rgb[1]].type),
                                     to_channel(scalars[rgb[2]], e.props[rgb[2]].type)}
                               : Rgb{};
        for (std::size_t i = 1; i + 1 < poly.size(); ++i) {
          d.triangles.push_back({poly[0], poly[i], poly[i + 1]});
          if (coloured) d.face_colours.push_back(c);
        }
      }
    }
  }
  return d;
}

bool supported_layout(const PlyHeader& h) {
  int vertex = 0, face = 0;
  for (const auto& e : h.elements) {
    if (e.name == "vertex") {
      ++vertex;
      int found = 0;
      for (const auto& p : e.props) found += !p.list && (p.name == "x" || p.name == "y" || p.name == "z");
      if (found != 3) return false;
    } else if (e.name == "face") {
      ++face;
      int lists = 0;
      for (const auto& p : e.props)
        lists += p.list && (p.name == "vertex_indices" || p.name == "vertex_index");
      if (lists != 1) return false;
    }
  }
  return vertex == 1 && face == 1;
}

Result<ColouredMesh> read_coloured_bytes(std::span<const std::byte> bytes, const std::string& name,
                                         const ReadMeshParams& params) {
  const std::string_view text(reinterpret_cast<const char*>(bytes.data()), bytes.size());
  const auto header = text.substr(0, 3) == "ply" ? parse_ply_header(text) : std::nullopt;
  if (!header || !supported_layout(*header)) {
    auto r = read_mesh_from_memory(bytes, name, params);
    if (!r) return tl::unexpected(r.error());
    return ColouredMesh{std::move(r->mesh), {}, std::move(r->warnings)};
  }
  const auto body = bytes.subspan(header->body);
  auto data = header->format == PlyFormat::Ascii
                  ? read_ply_body(*header,
                                  AsciiValues({text.data() + header->body, text.size() - header->body}), name)
                  : read_ply_body(*header, BinaryValues(body, header->format == PlyFormat::Big), name);
  if (!data) return tl::unexpected(data.error());
  const std::size_t nv = data->points.size();
  for (std::size_t t = 0; t < data->triangles.size(); ++t)
    for (auto v : data->triangles[t])
      if (v >= nv)
        return fail(
            ErrorCode::Parse,
            fmt::format("{}: face {} has the vertex index {}, but there are {} vertices", name, t, v, nv));

  ColouredMesh out;
  if (data->face_colours.empty() && !data->point_colours.empty()) {
    data->face_colours.reserve(data->triangles.size());
    for (const auto& t : data->triangles) {
      Rgb c{};
      for (int k = 0; k < 3; ++k)
        c[k] = static_cast<std::uint8_t>((int(data->point_colours[t[0]][k]) + data->point_colours[t[1]][k] +
                                          data->point_colours[t[2]][k] + 1) /
                                         3);
      data->face_colours.push_back(c);
    }
  }
  std::size_t bad_vertices = 0;
  for (const auto& p : data->points) bad_vertices += !is_finite(p);
  if (bad_vertices > 0) {
    if (!params.drop_non_finite)
      return fail(
          ErrorCode::Parse,
          fmt::format("{}: {} vertices have non-finite coordinates (NaN or infinity)", name, bad_vertices));
    std::size_t kept = 0;
    for (std::size_t t = 0; t < data->triangles.size(); ++t) {
      const auto& tri = data->triangles[t];
      if (!is_finite(data->points[tri[0]]) || !is_finite(data->points[tri[1]]) ||
          !is_finite(data->points[tri[2]]))
        continue;
      data->triangles[kept] = tri;
      if (!data->face_colours.empty()) data->face_colours[kept] = data->face_colours[t];
      ++kept;
    }
    const std::size_t dropped = data->triangles.size() - kept;
    data->triangles.resize(kept);
    if (!data->face_colours.empty()) data->face_colours.resize(kept);
    if (dropped > 0)
      out.warnings.push_back(
          fmt::format("dropped {} triangles with non-finite coordinates (NaN or infinity)", dropped));
  }
  out.mesh.vertices = std::move(data->points);
  out.mesh.triangles = std::move(data->triangles);
  out.face_colours = std::move(data->face_colours);
  compact_vertices(out.mesh);
  if (out.mesh.triangles.empty())
    return fail(ErrorCode::InvalidMesh, name + ": the file contains no usable triangles");
  return out;
}

}  // namespace

Result<ColouredMesh> read_coloured_mesh(const std::filesystem::path& path, const ReadMeshParams& params) {
  auto bytes = read_file_bytes(path, params.max_bytes);
  if (!bytes) return tl::unexpected(bytes.error());
  return read_coloured_bytes(*bytes, path.string(), params);
}

}  // namespace moldcell::core
