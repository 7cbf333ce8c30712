#include "placement.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <numeric>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include <fmt/format.h>
#include <tbb/parallel_for.h>

namespace moldcell::fabrication {
namespace {

using core::ErrorCode;
using core::Vec2;
using core::Vec3;
using Mat3 = std::array<double, 9>;

constexpr double kPi = 3.14159265358979323846;
/// A face whose three vertices are this close to the lowest point rests on the bed, mm.
constexpr double kBedTolMm = 0.05;
/// Planar clusters: normals within this angle of the seed's, vertices within this of its plane.
constexpr double kClusterAngleDeg = 1.0;
constexpr double kClusterPlaneTolMm = 0.05;
/// Clusters examined for coplanar merging, and cluster normals kept as candidates.
constexpr std::size_t kClustersMerged = 200;
constexpr std::size_t kClusterCandidates = 20;
/// Smaller clusters are no candidates (a facet of a curved surface), fraction of the surface.
constexpr double kClusterMinAreaRel = 0.002;
/// Vertices this close to the bed after lowering are put on it, mm.
constexpr double kFlattenMm = 1e-6;
/// Tie-breaker weights of the orientation cost (see placement.hpp).
constexpr double kContactWeight = 0.05;
constexpr double kHeightWeight = 0.02;
/// Another orientation must save more than this fraction of the given orientation's overhang:
/// a part is not stood on its edge to save a sliver of support.
constexpr double kTurnThresholdRel = 0.05;
/// Slack of the size checks, mm.
constexpr double kFitEps = 1e-6;

constexpr Mat3 kIdentity{1, 0, 0, 0, 1, 0, 0, 0, 1};

Vec3 mul(const Mat3& m, const Vec3& p) {
  return {m[0] * p.x + m[1] * p.y + m[2] * p.z, m[3] * p.x + m[4] * p.y + m[5] * p.z,
          m[6] * p.x + m[7] * p.y + m[8] * p.z};
}

Mat3 mul(const Mat3& a, const Mat3& b) {
  Mat3 r{};
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j)
      r[3 * i + j] = a[3 * i] * b[j] + a[3 * i + 1] * b[3 + j] + a[3 * i + 2] * b[6 + j];
  return r;
}

/// Rotation about +z by `deg`; exact (entries 0, ±1) for multiples of 90°.
Mat3 rot_z(double deg) {
  double c = 0, s = 0;
  const double quarter = deg / 90.0;
  if (quarter == std::round(quarter)) {
    const int q = ((static_cast<int>(std::round(quarter)) % 4) + 4) % 4;
    constexpr double cs[4][2] = {{1, 0}, {0, 1}, {-1, 0}, {0, -1}};
    c = cs[q][0];
    s = cs[q][1];
  } else {
    c = std::cos(deg * kPi / 180.0);
    s = std::sin(deg * kPi / 180.0);
  }
  return {c, -s, 0, s, c, 0, 0, 0, 1};
}

/// The rotation R with R · down = (0, 0, −1), down a unit vector: the shortest one (Rodrigues),
/// which is exact for the six axis directions. Near +z it goes through a half turn about x to
/// stay well conditioned.
Mat3 rotation_to_down(const Vec3& down) {
  const Mat3 half_turn_x{1, 0, 0, 0, -1, 0, 0, 0, -1};
  Vec3 d = down;
  const bool flip = d.z > 0.5;
  if (flip) d = mul(half_turn_x, d);
  const Vec3 t{0, 0, -1};
  const Vec3 v = cross(d, t);
  const double k = 1.0 / (1.0 + dot(d, t));
  const Mat3 vx{0, -v.z, v.y, v.z, 0, -v.x, -v.y, v.x, 0};
  const Mat3 vx2 = mul(vx, vx);
  Mat3 r{};
  for (int i = 0; i < 9; ++i) r[i] = kIdentity[i] + vx[i] + vx2[i] * k;
  return flip ? mul(r, half_turn_x) : r;
}

/// Per-face unit normal and area, and which vertices the triangles use.
struct Faces {
  std::vector<Vec3> normal;
  std::vector<double> area;
  std::vector<char> used;
  double total_area = 0;
};

Faces faces_of(const core::Mesh& mesh) {
  Faces f;
  f.normal.resize(mesh.triangles.size());
  f.area.resize(mesh.triangles.size());
  f.used.assign(mesh.vertices.size(), 0);
  for (std::size_t i = 0; i < mesh.triangles.size(); ++i) {
    const Vec3 n = core::triangle_normal(mesh, mesh.triangles[i]);
    const double len = norm(n);
    f.area[i] = 0.5 * len;
    f.normal[i] = len > 0 ? n / len : Vec3{};
    f.total_area += f.area[i];
    for (auto v : mesh.triangles[i]) f.used[v] = 1;
  }
  return f;
}

/// Outward normals of the largest planar face clusters, largest first (area-weighted means).
std::vector<Vec3> planar_cluster_normals(const core::Mesh& mesh, const Faces& f) {
  const std::size_t n = mesh.triangles.size();
  // Triangles around each vertex (CSR); the neighbours of a triangle across edge (a, b) are the
  // triangles around a that also use b.
  std::vector<std::uint32_t> start(mesh.vertices.size() + 1, 0);
  for (const auto& tri : mesh.triangles)
    for (auto v : tri) ++start[v + 1];
  for (std::size_t v = 0; v < mesh.vertices.size(); ++v) start[v + 1] += start[v];
  std::vector<std::uint32_t> fill(start.begin(), start.end() - 1), around(start.back());
  for (std::uint32_t t = 0; t < n; ++t)
    for (auto v : mesh.triangles[t]) around[fill[v]++] = t;

  // Grow clusters over shared edges; each keeps its seed's plane, so a gently curved surface
  // does not creep into one cluster. Seeds in triangle order: on a planar face any seed spans
  // the same plane.
  struct Cluster {
    Vec3 seed_normal;
    double seed_offset = 0;
    Vec3 normal_sum;
    double area = 0;
  };
  std::vector<Cluster> clusters;
  const double cos_tol = std::cos(kClusterAngleDeg * kPi / 180.0);
  constexpr auto kNone = static_cast<std::uint32_t>(-1);
  std::vector<std::uint32_t> label(n, kNone), stack;
  for (std::uint32_t seed = 0; seed < n; ++seed) {
    if (label[seed] != kNone || f.area[seed] <= 0) continue;
    const auto id = static_cast<std::uint32_t>(clusters.size());
    Cluster c{f.normal[seed], dot(f.normal[seed], mesh.vertices[mesh.triangles[seed][0]]), {}, 0};
    label[seed] = id;
    stack.assign(1, seed);
    while (!stack.empty()) {
      const auto t = stack.back();
      stack.pop_back();
      c.normal_sum += f.normal[t] * f.area[t];
      c.area += f.area[t];
      const auto& tri = mesh.triangles[t];
      for (int e = 0; e < 3; ++e) {
        const auto a = tri[e], b = tri[(e + 1) % 3];
        for (auto k = start[a]; k < start[a + 1]; ++k) {
          const auto u = around[k];
          if (label[u] != kNone || f.area[u] <= 0) continue;
          const auto& other = mesh.triangles[u];
          if (other[0] != b && other[1] != b && other[2] != b) continue;
          if (dot(f.normal[u], c.seed_normal) < cos_tol) continue;
          bool in_plane = true;
          for (auto v : other)
            in_plane = in_plane &&
                       std::abs(dot(c.seed_normal, mesh.vertices[v]) - c.seed_offset) <= kClusterPlaneTolMm;
          if (!in_plane) continue;
          label[u] = id;
          stack.push_back(u);
        }
      }
    }
    clusters.push_back(c);
  }

  // Merge coplanar clusters that do not touch (two feet of one part), among the largest.
  const auto larger = [](const Cluster& a, const Cluster& b) { return a.area > b.area; };
  if (clusters.size() > kClustersMerged) {
    std::nth_element(clusters.begin(), clusters.begin() + kClustersMerged, clusters.end(), larger);
    clusters.resize(kClustersMerged);
  }
  std::sort(clusters.begin(), clusters.end(), larger);
  std::vector<Cluster> merged;
  for (const auto& c : clusters) {
    auto same = std::find_if(merged.begin(), merged.end(), [&](const Cluster& m) {
      return dot(m.seed_normal, c.seed_normal) >= cos_tol &&
             std::abs(m.seed_offset - c.seed_offset) <= kClusterPlaneTolMm;
    });
    if (same == merged.end()) {
      merged.push_back(c);
    } else {
      same->normal_sum += c.normal_sum;
      same->area += c.area;
    }
  }
  std::stable_sort(merged.begin(), merged.end(), larger);
  std::vector<Vec3> normals;
  for (std::size_t i = 0; i < merged.size() && normals.size() < kClusterCandidates; ++i) {
    if (merged[i].area < kClusterMinAreaRel * f.total_area) break;
    const Vec3 nrm = normalized(merged[i].normal_sum);
    if (norm(nrm) > 0) normals.push_back(nrm);
  }
  return normals;
}

struct Score {
  double overhang_mm2 = 0;
  double contact_mm2 = 0;
  double height_mm = 0;
  double cost = 0;
};

/// Overhang and contact area and height with `down` pointing at the bed (unit vector).
Score score(const core::Mesh& mesh, const Faces& f, const Vec3& down, double sin_support, double diagonal,
            std::vector<double>& depth) {
  depth.resize(mesh.vertices.size());
  double lowest = -std::numeric_limits<double>::infinity(), highest = std::numeric_limits<double>::infinity();
  for (std::size_t v = 0; v < mesh.vertices.size(); ++v) {
    depth[v] = dot(down, mesh.vertices[v]);
    if (!f.used[v]) continue;
    lowest = std::max(lowest, depth[v]);
    highest = std::min(highest, depth[v]);
  }
  Score s;
  s.height_mm = lowest - highest;
  const double bed = lowest - kBedTolMm;
  for (std::size_t t = 0; t < mesh.triangles.size(); ++t) {
    if (f.area[t] <= 0) continue;
    const double c = dot(f.normal[t], down);
    const auto& tri = mesh.triangles[t];
    if (depth[tri[0]] >= bed && depth[tri[1]] >= bed && depth[tri[2]] >= bed) {
      if (c > 0) s.contact_mm2 += f.area[t];
    } else if (c > sin_support) {
      s.overhang_mm2 += f.area[t];
    }
  }
  s.cost = s.overhang_mm2 - kContactWeight * s.contact_mm2 +
           (diagonal > 0 ? kHeightWeight * f.total_area * s.height_mm / diagonal : 0.0);
  return s;
}

/// Convex hull, counter-clockwise, without collinear points (Andrew's monotone chain).
std::vector<Vec2> convex_hull(std::vector<Vec2> p) {
  std::sort(p.begin(), p.end(),
            [](const Vec2& a, const Vec2& b) { return a.x < b.x || (a.x == b.x && a.y < b.y); });
  p.erase(std::unique(p.begin(), p.end()), p.end());
  if (p.size() < 3) return p;
  std::vector<Vec2> h(2 * p.size());
  std::size_t k = 0;
  for (std::size_t i = 0; i < p.size(); ++i) {
    while (k >= 2 && cross(h[k - 1] - h[k - 2], p[i] - h[k - 2]) <= 0) --k;
    h[k++] = p[i];
  }
  for (std::size_t i = p.size() - 1, lower = k + 1; i-- > 0;) {
    while (k >= lower && cross(h[k - 1] - h[k - 2], p[i] - h[k - 2]) <= 0) --k;
    h[k++] = p[i];
  }
  h.resize(k - 1);
  return h;
}

/// The rotation about z, degrees in (−45, 45], that makes the hull's minimum-area bounding
/// rectangle axis-aligned (rotating calipers).
double min_area_rect_turn_deg(const std::vector<Vec2>& p) {
  const std::size_t h = p.size();
  if (h < 3) return 0;
  const auto next = [h](std::size_t i) { return (i + 1) % h; };
  double best_area = std::numeric_limits<double>::infinity(), best_angle = 0;
  std::size_t j = 0, k = 0, l = 0;
  for (std::size_t i = 0; i < h; ++i) {
    const Vec2 e = p[next(i)] - p[i];
    const Vec2 u = e * (1.0 / norm(e)), w{-u.y, u.x};
    if (i == 0) {
      for (std::size_t q = 1; q < h; ++q) {
        if (dot(p[q], u) > dot(p[j], u)) j = q;
        if (dot(p[q], w) > dot(p[k], w)) k = q;
        if (dot(p[q], u) < dot(p[l], u)) l = q;
      }
    } else {
      for (std::size_t s = 0; s < h && dot(p[next(j)] - p[j], u) > 0; ++s) j = next(j);
      for (std::size_t s = 0; s < h && dot(p[next(k)] - p[k], w) > 0; ++s) k = next(k);
      for (std::size_t s = 0; s < h && dot(p[next(l)] - p[l], u) < 0; ++s) l = next(l);
    }
    const double area = dot(p[j] - p[l], u) * dot(p[k] - p[i], w);
    if (area < best_area) {
      best_area = area;
      best_angle = std::atan2(u.y, u.x);
    }
  }
  double turn = -best_angle * 180.0 / kPi;
  turn -= 90.0 * std::round(turn / 90.0);
  if (turn <= -45.0) turn += 90.0;
  return std::abs(turn) < 1e-9 ? 0.0 : turn;
}

struct Orientation {
  Mat3 rotation = kIdentity;
  Vec3 size;  ///< bounding box after rotation, mm
};

bool fits(double x, double y, double z, const PlacementParams& p) {
  return x + 2 * p.edge_margin_mm <= p.bed_x_mm + kFitEps &&
         y + 2 * p.edge_margin_mm <= p.bed_y_mm + kFitEps && z <= p.max_z_mm + kFitEps;
}

/// The turn about z after `down_rotation` that fits the build volume with the smallest
/// footprint (0°, then 90°, then the minimum-area rectangle's angle, then every whole degree).
std::optional<Orientation> fit_turn(const core::Mesh& mesh, const Faces& f, const Mat3& down_rotation,
                                    const PlacementParams& params) {
  std::vector<Vec2> xy;
  xy.reserve(mesh.vertices.size());
  double zmin = std::numeric_limits<double>::infinity(), zmax = -zmin;
  for (std::size_t v = 0; v < mesh.vertices.size(); ++v) {
    if (!f.used[v]) continue;
    const Vec3 q = mul(down_rotation, mesh.vertices[v]);
    xy.push_back({q.x, q.y});
    zmin = std::min(zmin, q.z);
    zmax = std::max(zmax, q.z);
  }
  if (zmax - zmin > params.max_z_mm + kFitEps) return std::nullopt;
  const std::vector<Vec2> hull = convex_hull(std::move(xy));
  std::optional<Orientation> best;
  double best_area = 0;
  const auto consider = [&](double turn_deg, double prefer) {
    const Mat3 rz = rot_z(turn_deg);
    core::BBox box;
    for (const auto& p : hull) box.extend(mul(rz, Vec3{p.x, p.y, 0}));
    const Vec3 s = box.size();
    if (!fits(s.x, s.y, zmax - zmin, params)) return;
    const double area = s.x * s.y;
    if (!best || area < prefer * best_area) {
      best = Orientation{mul(rz, down_rotation), {s.x, s.y, zmax - zmin}};
      best_area = area;
    }
  };
  const double turn = min_area_rect_turn_deg(hull);
  consider(0, 1);
  consider(90, 1);
  // The rectangle's own angle only when it is clearly (1 %) smaller: axis turns stay exact.
  if (turn != 0) {
    consider(turn, 0.99);
    consider(turn + 90, 0.99);
  }
  for (int deg = 1; deg < 180 && !best; ++deg) consider(deg, 1);
  return best;
}

std::string size_text(const Vec3& s) {
  return fmt::format("{:.1f} × {:.1f} × {:.1f} mm", s.x, s.y, s.z);
}

std::string names_text(const std::vector<SlicePart>& parts, const std::vector<std::size_t>& which) {
  std::string out;
  for (std::size_t i = 0; i < which.size(); ++i) {
    if (i > 0) out += i + 1 == which.size() ? " and " : ", ";
    out += fmt::format("\"{}\"", parts[which[i]].name);
  }
  return out;
}

core::Result<void> check(const PlacementParams& p) {
  const auto bad = [](const char* key, double value, const char* range) {
    return core::fail(ErrorCode::InvalidArgument,
                      fmt::format("placement: {} = {} is outside {}", key, value, range));
  };
  if (!(p.support_angle_deg >= 0 && p.support_angle_deg <= 89))
    return bad("support_angle_deg", p.support_angle_deg, "[0, 89]");
  if (!(p.spacing_mm >= 0 && std::isfinite(p.spacing_mm))) return bad("spacing_mm", p.spacing_mm, "[0, ∞)");
  if (!(p.edge_margin_mm >= 0 && std::isfinite(p.edge_margin_mm)))
    return bad("edge_margin_mm", p.edge_margin_mm, "[0, ∞)");
  for (auto [key, value] :
       {std::pair{"bed_x_mm", p.bed_x_mm}, {"bed_y_mm", p.bed_y_mm}, {"max_z_mm", p.max_z_mm}})
    if (!(value > 0 && std::isfinite(value))) return bad(key, value, "(0, ∞)");
  if (2 * p.edge_margin_mm >= std::min(p.bed_x_mm, p.bed_y_mm))
    return core::fail(ErrorCode::InvalidArgument,
                      fmt::format("placement: edge_margin_mm = {} leaves no room on the {} × {} mm bed",
                                  p.edge_margin_mm, p.bed_x_mm, p.bed_y_mm));
  return {};
}

/// Bottom-left skyline packing of rectangles in [0, width] × [0, height].
class Skyline {
 public:
  Skyline(double width, double height) : width_(width), height_(height), segments_{{0, 0, width}} {}

  struct Spot {
    std::size_t segment = 0;
    double x = 0, y = 0;
  };
  /// The lowest-topped position for a w × h rectangle, leftmost among equals.
  std::optional<Spot> find(double w, double h) const {
    std::optional<Spot> best;
    double best_top = 0;
    for (std::size_t i = 0; i < segments_.size(); ++i) {
      const double x = segments_[i].x;
      if (x + w > width_ + kFitEps) break;
      double y = 0;
      for (std::size_t j = i; j < segments_.size() && segments_[j].x < x + w - kFitEps; ++j)
        y = std::max(y, segments_[j].y);
      if (y + h > height_ + kFitEps) continue;
      if (!best || y + h < best_top - kFitEps) {
        best = Spot{i, x, y};
        best_top = y + h;
      }
    }
    return best;
  }
  void place(const Spot& s, double w, double h) {
    const double right = s.x + w;
    std::size_t i = s.segment;
    segments_.insert(segments_.begin() + static_cast<std::ptrdiff_t>(i), Segment{s.x, s.y + h, w});
    ++i;
    while (i < segments_.size() && segments_[i].x < right) {
      Segment& seg = segments_[i];
      if (seg.x + seg.w <= right + kFitEps) {
        segments_.erase(segments_.begin() + static_cast<std::ptrdiff_t>(i));
      } else {
        seg.w -= right - seg.x;
        seg.x = right;
        break;
      }
    }
    for (std::size_t k = 0; k + 1 < segments_.size();) {
      if (segments_[k].y == segments_[k + 1].y) {
        segments_[k].w += segments_[k + 1].w;
        segments_.erase(segments_.begin() + static_cast<std::ptrdiff_t>(k + 1));
      } else {
        ++k;
      }
    }
  }

 private:
  struct Segment {
    double x, y, w;
  };
  double width_, height_;
  std::vector<Segment> segments_;
};

struct Slot {
  bool placed = false;
  bool turned = false;
  double x = 0, y = 0;  ///< lower-left corner of the footprint in the packing frame, mm
};

/// Packs the footprints (x × y, turnable where allowed) in `order`; returns one slot per part.
std::vector<Slot> pack(const std::vector<Orientation>& parts, const std::vector<std::size_t>& order,
                       bool can_turn, const PlacementParams& params) {
  const double s = params.spacing_mm;
  const double width = params.bed_x_mm - 2 * params.edge_margin_mm,
               height = params.bed_y_mm - 2 * params.edge_margin_mm;
  Skyline sky(width + s, height + s);
  std::vector<Slot> slots(parts.size());
  for (const auto i : order) {
    const double w = parts[i].size.x, h = parts[i].size.y;
    auto spot = sky.find(w + s, h + s);
    bool turned = false;
    if (can_turn && w != h) {
      const auto other = sky.find(h + s, w + s);
      if (other && (!spot || other->y + w < spot->y + h - kFitEps)) {
        spot = other;
        turned = true;
      }
    }
    if (!spot) continue;
    sky.place(*spot, turned ? h + s : w + s, turned ? w + s : h + s);
    slots[i] = Slot{true, turned, spot->x, spot->y};
  }
  return slots;
}

}  // namespace

core::Result<Placement> place_parts(const std::vector<SlicePart>& parts, const PlacementParams& params) {
  if (auto ok = check(params); !ok) return tl::unexpected(ok.error());
  const double sin_support = std::sin(params.support_angle_deg * kPi / 180.0);
  const std::array<Vec3, 6> axes{Vec3{0, 0, -1}, {0, 0, 1}, {-1, 0, 0}, {1, 0, 0}, {0, -1, 0}, {0, 1, 0}};

  std::vector<Orientation> chosen(parts.size());
  std::vector<double> before(parts.size());
  std::vector<double> depth;
  for (std::size_t i = 0; i < parts.size(); ++i) {
    const core::Mesh& mesh = parts[i].mesh;
    if (mesh.empty())
      return core::fail(ErrorCode::InvalidArgument,
                        fmt::format("part \"{}\" has no triangles", parts[i].name));
    for (const auto& t : mesh.triangles)
      for (auto v : t)
        if (v >= mesh.vertices.size())
          return core::fail(ErrorCode::InvalidArgument,
                            fmt::format("part \"{}\" has a triangle index past its {} vertices",
                                        parts[i].name, mesh.vertices.size()));
    const core::BBox box = core::bounding_box(mesh);
    if (!is_finite(box.min) || !is_finite(box.max))
      return core::fail(ErrorCode::InvalidArgument,
                        fmt::format("part \"{}\" has a non-finite vertex coordinate", parts[i].name));
    const Faces faces = faces_of(mesh);
    const double diagonal = box.diagonal();
    before[i] = score(mesh, faces, axes[0], sin_support, diagonal, depth).overhang_mm2;

    std::optional<Orientation> pick;
    if (!params.auto_orient) {
      const Vec3 s = box.size();
      if (fits(s.x, s.y, s.z, params)) pick = Orientation{kIdentity, s};
    } else {
      std::vector<Vec3> downs(axes.begin(), axes.end());
      for (Vec3 d : planar_cluster_normals(mesh, faces)) {
        for (const auto& a : axes)
          if (dot(d, a) > 1 - 1e-12) d = a;
        if (std::none_of(downs.begin(), downs.end(), [&](const Vec3& e) { return dot(d, e) > 1 - 1e-12; }))
          downs.push_back(d);
      }
      // Costs rounded to 1e-9 of the surface area so that summation noise cannot beat the given
      // orientation (first, and kept first among equals by the stable sort).
      const double quantum = 1e-9 * std::max(faces.total_area, 1e-300);
      std::vector<std::pair<double, std::size_t>> ranked(downs.size());
      tbb::parallel_for(std::size_t{0}, downs.size(), [&](std::size_t c) {
        std::vector<double> local;
        const double cost = score(mesh, faces, downs[c], sin_support, diagonal, local).cost +
                            (c == 0 ? 0.0 : kTurnThresholdRel * before[i]);
        ranked[c] = {std::round(cost / quantum) * quantum, c};
      });
      std::stable_sort(ranked.begin(), ranked.end(),
                       [](const auto& a, const auto& b) { return a.first < b.first; });
      for (const auto& [cost, c] : ranked)
        if ((pick = fit_turn(mesh, faces, rotation_to_down(downs[c]), params))) break;
    }
    if (!pick)
      return core::fail(
          ErrorCode::InvalidArgument,
          fmt::format(
              "part \"{}\" ({}) does not fit the build volume {:g} × {:g} × {:g} mm ({:g} mm kept free at "
              "the bed edges) {}; {}scale it down or split it",
              parts[i].name, size_text(box.size()), params.bed_x_mm, params.bed_y_mm, params.max_z_mm,
              params.edge_margin_mm, params.auto_orient ? "in any orientation tried" : "in its orientation",
              params.auto_orient ? "" : "turn on auto-orientation, "));
    chosen[i] = *pick;
  }

  // Arrangement: a few orders, the first that places every part wins.
  std::vector<Slot> slots;
  std::vector<std::size_t> missing;
  {
    std::vector<std::size_t> base(parts.size());
    std::iota(base.begin(), base.end(), 0);
    const auto by = [&](auto key) {
      auto o = base;
      std::stable_sort(o.begin(), o.end(),
                       [&](auto a, auto b) { return key(chosen[a].size) > key(chosen[b].size); });
      return o;
    };
    const std::vector<std::vector<std::size_t>> orders{by([](const Vec3& s) { return s.x * s.y; }),
                                                       by([](const Vec3& s) { return std::max(s.x, s.y); }),
                                                       by([](const Vec3& s) { return std::min(s.x, s.y); })};
    for (const auto& order : orders) {
      auto attempt = pack(chosen, order, params.auto_orient, params);
      std::vector<std::size_t> left;
      for (std::size_t i = 0; i < attempt.size(); ++i)
        if (!attempt[i].placed) left.push_back(i);
      if (slots.empty() || left.size() < missing.size()) {
        slots = std::move(attempt);
        missing = std::move(left);
      }
      if (missing.empty()) break;
    }
  }
  if (!missing.empty())
    return core::fail(
        ErrorCode::InvalidArgument,
        fmt::format("{} {} {} the {:g} × {:g} mm bed one by one but not together with the others "
                    "({:g} mm apart, {:g} mm from the edges); slice {} in a separate run",
                    missing.size() == 1 ? "part" : "parts", names_text(parts, missing),
                    missing.size() == 1 ? "fits" : "fit", params.bed_x_mm, params.bed_y_mm, params.spacing_mm,
                    params.edge_margin_mm, missing.size() == 1 ? "it" : "them"));

  // Centre the packed group on the bed.
  core::BBox group;
  for (std::size_t i = 0; i < parts.size(); ++i) {
    const double w = slots[i].turned ? chosen[i].size.y : chosen[i].size.x;
    const double h = slots[i].turned ? chosen[i].size.x : chosen[i].size.y;
    group.extend({slots[i].x, slots[i].y, 0});
    group.extend({slots[i].x + w, slots[i].y + h, 0});
  }
  const Vec2 shift{0.5 * params.bed_x_mm - group.center().x, 0.5 * params.bed_y_mm - group.center().y};

  Placement out;
  out.meshes.reserve(parts.size());
  out.parts.reserve(parts.size());
  for (std::size_t i = 0; i < parts.size(); ++i) {
    const core::Mesh& in = parts[i].mesh;
    const Mat3 r = slots[i].turned ? mul(rot_z(90), chosen[i].rotation) : chosen[i].rotation;
    const Vec3 c = core::bounding_box(in).center();
    core::Mesh mesh;
    mesh.triangles = in.triangles;
    mesh.vertices.resize(in.vertices.size());
    for (std::size_t v = 0; v < in.vertices.size(); ++v) mesh.vertices[v] = mul(r, in.vertices[v] - c);
    const core::BBox rotated = core::bounding_box(mesh);
    const Vec3 t{slots[i].x + shift.x - rotated.min.x, slots[i].y + shift.y - rotated.min.y, -rotated.min.z};
    for (auto& p : mesh.vertices) {
      p += t;
      if (p.z < kFlattenMm) p.z = 0;
    }
    PlacedPart placed;
    placed.name = parts[i].name;
    placed.rotation = r;
    placed.bbox = core::bounding_box(mesh);
    placed.overhang_area_before_mm2 = before[i];
    const Faces faces = faces_of(mesh);
    placed.overhang_area_mm2 = score(mesh, faces, {0, 0, -1}, sin_support, 0, depth).overhang_mm2;
    out.meshes.push_back(std::move(mesh));
    out.parts.push_back(std::move(placed));
  }
  return out;
}

}  // namespace moldcell::fabrication
