#include <moldcell/planner/pour_analysis.hpp>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <limits>
#include <numbers>
#include <string>
#include <utility>

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include "union_find.hpp"

namespace moldcell::planner {

void describe(PourParams& p, core::FieldVisitor& v) {
  v.field("tilt_deg", p.tilt_deg, {.min = 0, .max = 45});
  v.field("relevance_threshold_mm2", p.relevance_threshold_mm2, {.min = 0, .max = 1e6});
  v.field("direction_samples", p.direction_samples, {.min = 6, .max = 4096});
  v.field("alignment_deg", p.alignment_deg, {.min = 0, .max = 90});
  v.field("resin_cone_deg", p.resin_cone_deg, {.min = 0, .max = 90});
  v.field("resin_cone_samples", p.resin_cone_samples, {.min = 1, .max = 1000});
}

namespace {

using core::Vec3;
constexpr std::uint32_t kNone = std::numeric_limits<std::uint32_t>::max();
/// A face is a ceiling when its unit outward normal has dot(n, dir) above this (about 89.99994°).
constexpr double kCeilingCos = 1e-6;
constexpr double kDegree = std::numbers::pi / 180.0;

Vec3 any_perpendicular(const Vec3& d) {
  const Vec3 a = std::abs(d.x) < 0.9 ? Vec3{1, 0, 0} : Vec3{0, 1, 0};
  return core::normalized(core::cross(d, a));
}

/// Area of the part of a triangle of area `area` where the linear interpolant of the vertex
/// values a, b, c exceeds `level`.
double area_above(double a, double b, double c, double level, double area) {
  if (a < b) std::swap(a, b);
  if (b < c) std::swap(b, c);
  if (a < b) std::swap(a, b);
  if (a <= level) return 0;
  if (c > level) return area;
  if (b <= level) return area * ((a - level) * (a - level)) / ((a - b) * (a - c));
  return area * (1.0 - ((level - c) * (level - c)) / ((a - c) * (b - c)));
}

/// Compressed rows: the items of row i are items[offset[i] .. offset[i + 1]).
struct Rows {
  std::vector<std::uint32_t> offset, items;
  std::span<const std::uint32_t> operator[](std::size_t i) const {
    return {items.data() + offset[i], items.data() + offset[i + 1]};
  }
};

/// Builds rows from (row, item) pairs.
Rows make_rows(std::size_t rows, const std::vector<std::pair<std::uint32_t, std::uint32_t>>& pairs) {
  Rows r;
  r.offset.assign(rows + 1, 0);
  for (const auto& [row, item] : pairs) ++r.offset[row + 1];
  for (std::size_t i = 0; i < rows; ++i) r.offset[i + 1] += r.offset[i];
  r.items.resize(pairs.size());
  std::vector<std::uint32_t> fill(r.offset.begin(), r.offset.end() - 1);
  for (const auto& [row, item] : pairs) r.items[fill[row]++] = item;
  return r;
}

}  // namespace

struct detail::PourSurfaceData {
  std::vector<Vec3> points;
  std::vector<core::Triangle> triangles;
  std::vector<Vec3> face_normal;    // unit outward (zero for degenerate faces)
  std::vector<double> face_area;    // mm²
  std::vector<Vec3> vertex_normal;  // area-weighted sum of the incident face normals
  Rows vertex_faces, vertex_neighbours, face_neighbours;
  std::vector<std::uint32_t> used;  // vertices some triangle uses, by index
  double tolerance_mm = 0;          // persistence and clipping tolerance
};

PourSurface::PourSurface(const core::Mesh& cavity) {
  auto d = std::make_shared<detail::PourSurfaceData>();
  const std::size_t nv = cavity.vertices.size(), nf = cavity.triangles.size();
  MOLDCELL_ASSERT(nv < kNone && nf < kNone);
  d->points = cavity.vertices;
  d->triangles = cavity.triangles;
  d->face_normal.resize(nf);
  d->face_area.resize(nf);
  d->vertex_normal.assign(nv, Vec3{});
  std::vector<std::pair<std::uint32_t, std::uint32_t>> vf;
  vf.reserve(3 * nf);
  struct EdgeFace {
    std::uint64_t key;
    std::uint32_t face;
  };
  std::vector<EdgeFace> edges;
  edges.reserve(3 * nf);
  std::vector<char> used(nv, 0);
  for (std::uint32_t f = 0; f < nf; ++f) {
    const auto& t = cavity.triangles[f];
    for (int k = 0; k < 3; ++k) MOLDCELL_ASSERT(t[k] < nv);
    const Vec3 n = core::triangle_normal(cavity, t);
    const double len = core::norm(n);
    d->face_area[f] = 0.5 * len;
    d->face_normal[f] = len > 0 ? n / len : Vec3{};
    for (int k = 0; k < 3; ++k) {
      d->vertex_normal[t[k]] += n;
      used[t[k]] = 1;
      // A vertex repeated in a degenerate face is listed once.
      if (k == 0 || (t[k] != t[0] && (k == 1 || t[k] != t[1]))) vf.emplace_back(t[k], f);
      const std::uint32_t a = t[k], b = t[(k + 1) % 3];
      if (a == b) continue;
      edges.push_back({(std::uint64_t{std::min(a, b)} << 32) | std::max(a, b), f});
    }
  }
  d->vertex_faces = make_rows(nv, vf);
  std::sort(edges.begin(), edges.end(), [](const EdgeFace& x, const EdgeFace& y) {
    return x.key < y.key || (x.key == y.key && x.face < y.face);
  });
  std::vector<std::pair<std::uint32_t, std::uint32_t>> vv, ff;
  for (std::size_t i = 0; i < edges.size();) {
    std::size_t j = i;
    while (j < edges.size() && edges[j].key == edges[i].key) ++j;
    const auto a = static_cast<std::uint32_t>(edges[i].key >> 32),
               b = static_cast<std::uint32_t>(edges[i].key);
    vv.emplace_back(a, b);
    vv.emplace_back(b, a);
    for (std::size_t p = i; p < j; ++p)
      for (std::size_t q = i; q < j; ++q)
        if (edges[p].face != edges[q].face) ff.emplace_back(edges[p].face, edges[q].face);
    i = j;
  }
  d->vertex_neighbours = make_rows(nv, vv);
  d->face_neighbours = make_rows(nf, ff);
  core::BBox box;
  for (std::uint32_t v = 0; v < nv; ++v)
    if (used[v]) {
      d->used.push_back(v);
      box.extend(cavity.vertices[v]);
    }
  d->tolerance_mm = 1e-9 * box.diagonal();
  data_ = std::move(d);
}

namespace {

/// The sweep over one direction: union–find with member lists, and the evaluation of each
/// dying component.
class Sweep {
 public:
  Sweep(const detail::PourSurfaceData& m, const Vec3& dir, const PourParams& params)
      : m_(m),
        dir_(dir),
        threshold_(params.relevance_threshold_mm2),
        shallow_cos_(std::cos(params.tilt_deg * kDegree)),
        nv_(m.points.size()),
        nf_(m.triangles.size()),
        f_(nv_, 0.0),
        rank_(nv_, kNone),
        face_top_(nf_, kNone),
        uf_(nv_),
        birth_(nv_, kNone),
        head_(nv_, kNone),
        tail_(nv_, kNone),
        next_(nv_, kNone),
        upper_mm2_(nv_, 0.0),
        face_mark_(nf_, 0),
        drain_mark_(nf_, 0),
        claimed_level_(nf_, std::numeric_limits<double>::infinity()) {}

  PourScore run() {
    PourScore out;
    out.direction = dir_;
    out.tilt_axis = any_perpendicular(dir_);
    if (m_.used.empty()) return out;
    struct Key {
      double f;
      std::uint32_t v;
    };
    std::vector<Key> keys;
    keys.reserve(m_.used.size());
    for (const auto v : m_.used) {
      f_[v] = core::dot(m_.points[v], dir_);
      keys.push_back({f_[v], v});
    }
    std::sort(keys.begin(), keys.end(),
              [](const Key& a, const Key& b) { return a.f > b.f || (a.f == b.f && a.v < b.v); });
    std::vector<std::uint32_t> order(keys.size());
    for (std::uint32_t i = 0; i < keys.size(); ++i) {
      order[i] = keys[i].v;
      rank_[keys[i].v] = i;
    }
    // The full area of the faces each vertex is the first of (added to its component when taken).
    std::vector<double> top_area(nv_, 0.0);
    for (std::uint32_t face = 0; face < nf_; ++face) {
      const auto& t = m_.triangles[face];
      std::uint32_t top = t[0];
      for (int k = 1; k < 3; ++k)
        if (rank_[t[k]] < rank_[top]) top = t[k];
      face_top_[face] = top;
      top_area[top] += m_.face_area[face];
    }

    std::vector<std::uint32_t> roots;
    for (std::uint32_t i = 0; i < order.size(); ++i) {
      const std::uint32_t v = order[i];
      roots.clear();
      for (const auto u : m_.vertex_neighbours[v]) {
        if (rank_[u] >= i) continue;
        const auto r = uf_.find(u);
        if (std::find(roots.begin(), roots.end(), r) == roots.end()) roots.push_back(r);
      }
      std::uint32_t root = v;
      if (roots.empty()) {
        birth_[v] = v;
        head_[v] = tail_[v] = v;
      } else {
        std::uint32_t elder = roots[0];
        for (const auto r : roots)
          if (rank_[birth_[r]] < rank_[birth_[elder]]) elder = r;
        for (const auto r : roots)
          if (r != elder) die(r, v, out);
        // Concatenate the member lists into the elder's, then append v.
        std::uint32_t first = head_[elder], last = tail_[elder];
        double upper = upper_mm2_[elder];
        for (const auto r : roots) {
          if (r == elder) continue;
          next_[last] = head_[r];
          last = tail_[r];
          upper += upper_mm2_[r];
        }
        next_[last] = v;
        last = v;
        const std::uint32_t born = birth_[elder];
        for (const auto r : roots) uf_.unite(r, v);
        root = uf_.find(v);
        birth_[root] = born;
        head_[root] = first;
        tail_[root] = last;
        upper_mm2_[root] = upper;
      }
      upper_mm2_[root] += top_area[v];
    }

    out.top_vertex = order[0];
    out.top = m_.points[order[0]];
    std::stable_sort(out.trapped.begin(), out.trapped.end(), [](const TrappedAir& a, const TrappedAir& b) {
      return a.relevance_mm2 > b.relevance_mm2;
    });
    for (const auto& t : out.trapped) out.score_mm2 += t.relevance_mm2;
    if (!out.trapped.empty()) {
      const Vec3 up = out.trapped.front().saddle - out.trapped.front().maximum;
      const Vec3 horizontal = up - dir_ * core::dot(up, dir_);
      if (core::norm(horizontal) > m_.tolerance_mm)
        out.tilt_axis = core::normalized(core::cross(dir_, horizontal));
    }
    return out;
  }

 private:
  /// Component `root` dies at saddle `s` (before s joins it).
  void die(std::uint32_t root, std::uint32_t s, PourScore& out) {
    const std::uint32_t m = birth_[root];
    const double c = f_[s];
    if (f_[m] - c <= m_.tolerance_mm) return;
    if (core::dot(m_.vertex_normal[m], dir_) <= 0) return;  // a floor peak: the liquid covers it
    ++out.pairs_total;
    // relevance ≤ area(A) ≤ the full area of the component's faces.
    if (upper_mm2_[root] < threshold_) return;
    const std::uint32_t id = ++stamp_;
    const double level = c + m_.tolerance_mm;

    region_.clear();
    for (std::uint32_t v = head_[root]; v != kNone; v = next_[v])
      for (const auto face : m_.vertex_faces[v])
        if (face_top_[face] == v) {
          face_mark_[face] = id;
          region_.push_back(face);
        }

    // T: from the faces of A at the saddle, over shallow faces of A.
    auto shallow = [&](std::uint32_t face) { return core::dot(m_.face_normal[face], dir_) > shallow_cos_; };
    stack_.clear();
    for (const auto face : m_.vertex_faces[s])
      if (face_mark_[face] == id && shallow(face)) {
        drain_mark_[face] = id;
        stack_.push_back(face);
      }
    while (!stack_.empty()) {
      const auto face = stack_.back();
      stack_.pop_back();
      for (const auto g : m_.face_neighbours[face])
        if (face_mark_[g] == id && drain_mark_[g] != id && shallow(g)) {
          drain_mark_[g] = id;
          stack_.push_back(g);
        }
    }

    double total = 0, ceiling = 0, drained = 0;
    for (const auto face : region_) {
      const auto& t = m_.triangles[face];
      auto above = [&](double lv) {
        return area_above(f_[t[0]], f_[t[1]], f_[t[2]], lv, m_.face_area[face]);
      };
      const double a = std::max(0.0, above(level) - above(claimed_level_[face]));
      total += a;
      if (core::dot(m_.face_normal[face], dir_) > kCeilingCos) {
        ceiling += a;
        if (drain_mark_[face] == id) drained += a;
      }
    }
    const double kept = ceiling - drained;
    const double relevance = ceiling > 0 && kept > 1e-12 * ceiling ? total * (kept / ceiling) : 0.0;
    if (relevance < threshold_) return;
    for (const auto face : region_)
      if (drain_mark_[face] != id) claimed_level_[face] = std::min(claimed_level_[face], level);
    TrappedAir air;
    air.maximum = m_.points[m];
    air.saddle = m_.points[s];
    air.height_mm = f_[m] - c;
    air.area_mm2 = total;
    air.ceiling_area_mm2 = ceiling;
    air.drained_area_mm2 = drained;
    air.relevance_mm2 = relevance;
    air.max_vertex = m;
    air.saddle_vertex = s;
    out.trapped.push_back(air);
  }

  const detail::PourSurfaceData& m_;
  const Vec3 dir_;
  const double threshold_;
  const double shallow_cos_;
  const std::size_t nv_, nf_;
  std::vector<double> f_;
  std::vector<std::uint32_t> rank_, face_top_;
  UnionFind uf_;
  // Per component root: its maximum, member list (head, tail; next per vertex) and the full area
  // of the faces whose first vertex it holds.
  std::vector<std::uint32_t> birth_, head_, tail_, next_;
  std::vector<double> upper_mm2_;
  // Scratch of die(), stamped per pair.
  std::uint32_t stamp_ = 0;
  std::vector<std::uint32_t> face_mark_, drain_mark_;
  std::vector<double> claimed_level_;
  std::vector<std::uint32_t> region_, stack_;
};

}  // namespace

PourScore PourSurface::score(const core::Vec3& dir, const PourParams& params) const {
  MOLDCELL_ASSERT(core::is_finite(dir) && core::norm(dir) > 0);
  return Sweep(*data_, core::normalized(dir), params).run();
}

PourScore pour_score(const core::Mesh& cavity, const core::Vec3& dir, const PourParams& params) {
  return PourSurface(cavity).score(dir, params);
}

std::vector<core::Vec3> sphere_directions(int count) {
  std::vector<Vec3> dirs(std::max(count, 0));
  const double golden = std::numbers::pi * (3.0 - std::sqrt(5.0));
  for (int i = 0; i < count; ++i) {
    const double z = 1.0 - (2.0 * i + 1.0) / count, r = std::sqrt(std::max(0.0, 1.0 - z * z));
    dirs[i] = {r * std::cos(golden * i), r * std::sin(golden * i), z};
  }
  return dirs;
}

std::vector<core::Vec3> cone_directions(const core::Vec3& axis, double opening_deg, int count) {
  const Vec3 a = core::normalized(axis);
  std::vector<Vec3> dirs{a};
  if (!(opening_deg > 0) || count <= 1) return dirs;
  const Vec3 e1 = any_perpendicular(a), e2 = core::cross(a, e1);
  const double cos_half = std::cos(0.5 * opening_deg * kDegree);
  const double golden = std::numbers::pi * (3.0 - std::sqrt(5.0));
  const int n = count - 1;
  for (int i = 0; i < n; ++i) {
    // Uniform in cos(angle) over the cap: uniform by area.
    const double z = 1.0 - (1.0 - cos_half) * (i + 0.5) / n, r = std::sqrt(std::max(0.0, 1.0 - z * z));
    dirs.push_back(
        core::normalized(a * z + e1 * (r * std::cos(golden * i)) + e2 * (r * std::sin(golden * i))));
  }
  return dirs;
}

namespace {

core::Result<void> check_mesh(const core::Mesh& mesh, const char* what) {
  if (mesh.empty()) return core::fail(core::ErrorCode::InvalidArgument, std::string(what) + " mesh is empty");
  const auto nv = mesh.vertices.size();
  for (const auto& t : mesh.triangles)
    for (const auto i : t)
      if (i >= nv)
        return core::fail(core::ErrorCode::InvalidMesh,
                          std::string(what) + " mesh has a triangle index out of range (" +
                              std::to_string(i) + " ≥ " + std::to_string(nv) + " vertices)");
  for (const auto& p : mesh.vertices)
    if (!core::is_finite(p))
      return core::fail(core::ErrorCode::InvalidMesh, std::string(what) + " mesh has a non-finite vertex");
  return {};
}

core::Result<void> check_params(const PourParams& p) {
  auto bad = [](const char* key) {
    return core::fail(core::ErrorCode::InvalidArgument,
                      std::string("pour parameter ") + key + " is out of range");
  };
  if (!(p.tilt_deg >= 0 && p.tilt_deg <= 45)) return bad("tilt_deg");
  if (!(p.relevance_threshold_mm2 >= 0 && p.relevance_threshold_mm2 <= 1e6))
    return bad("relevance_threshold_mm2");
  if (p.direction_samples < 6 || p.direction_samples > 4096) return bad("direction_samples");
  if (!(p.alignment_deg >= 0 && p.alignment_deg <= 90)) return bad("alignment_deg");
  if (!(p.resin_cone_deg >= 0 && p.resin_cone_deg <= 90)) return bad("resin_cone_deg");
  if (p.resin_cone_samples < 1 || p.resin_cone_samples > 1000) return bad("resin_cone_samples");
  return {};
}

double angle_deg(const Vec3& a, const Vec3& b) {
  return std::acos(std::clamp(core::dot(a, b), -1.0, 1.0)) / kDegree;
}

/// Scores jobs (surface, direction) in parallel. False when cancelled.
bool score_all(const std::vector<std::pair<const PourSurface*, Vec3>>& jobs, std::vector<PourScore>& scores,
               const PourParams& params, core::Progress& progress, double from, double to) {
  scores.assign(jobs.size(), PourScore{});
  std::atomic<std::size_t> finished{0};
  std::atomic<bool> cancelled{false};
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, jobs.size(), 1), [&](const auto& r) {
    for (std::size_t i = r.begin(); i != r.end(); ++i) {
      if (cancelled || progress.cancelled()) {
        cancelled = true;
        return;
      }
      scores[i] = jobs[i].first->score(jobs[i].second, params);
      progress.update("pour directions", from + (to - from) * static_cast<double>(++finished) / jobs.size());
    }
  });
  return !cancelled && !progress.cancelled();
}

}  // namespace

core::Result<PourDirections> choose_pour_directions(const core::Mesh& piece1, const core::Mesh& piece2,
                                                    const core::Mesh& model, const PourParams& params,
                                                    core::Progress& progress) {
  return choose_pour_directions(piece1, piece2, model, params, progress, {});
}

core::Result<PourDirections> choose_pour_directions(const core::Mesh& piece1, const core::Mesh& piece2,
                                                    const core::Mesh& model, const PourParams& params,
                                                    core::Progress& progress,
                                                    std::span<const core::Vec3> silicone_candidates) {
  if (auto r = check_params(params); !r) return tl::unexpected(r.error());
  if (auto r = check_mesh(piece1, "silicone piece 1"); !r) return tl::unexpected(r.error());
  if (auto r = check_mesh(piece2, "silicone piece 2"); !r) return tl::unexpected(r.error());
  if (auto r = check_mesh(model, "model"); !r) return tl::unexpected(r.error());
  std::vector<Vec3> dirs;
  if (silicone_candidates.empty()) {
    dirs = sphere_directions(params.direction_samples);
  } else {
    for (const auto& c : silicone_candidates) {
      if (!core::is_finite(c) || !(core::norm(c) > 0))
        return core::fail(core::ErrorCode::InvalidArgument,
                          "a silicone candidate direction is zero or not finite");
      dirs.push_back(core::normalized(c));
    }
  }
  if (progress.cancelled()) return core::fail(core::ErrorCode::Cancelled, "planning cancelled");
  progress.update("pour directions", 0.0);

  const PourSurface p1(piece1), p2(piece2), m(model);
  const std::size_t k = dirs.size();
  std::vector<std::pair<const PourSurface*, Vec3>> jobs;
  for (const auto& d : dirs) jobs.emplace_back(&p1, d);
  for (const auto& d : dirs) jobs.emplace_back(&p2, d);
  std::vector<PourScore> scores;
  if (!score_all(jobs, scores, params, progress, 0.0, 0.8))
    return core::fail(core::ErrorCode::Cancelled, "planning cancelled");

  // Pair: lowest sum, then the smaller angle, then the earlier candidates.
  const double min_cos = std::cos(params.alignment_deg * kDegree) - 1e-12;
  std::size_t bi = 0, bj = 0;
  double best_sum = std::numeric_limits<double>::infinity(), best_cos = -2;
  for (std::size_t i = 0; i < k; ++i)
    for (std::size_t j = 0; j < k; ++j) {
      const double cij = core::dot(dirs[i], dirs[j]);
      if (cij < min_cos) continue;
      const double sum = scores[i].score_mm2 + scores[k + j].score_mm2;
      const double tie = 1e-9 * (1.0 + std::abs(best_sum));
      if (sum < best_sum - tie || (sum <= best_sum + tie && cij > best_cos + 1e-12)) {
        best_sum = sum;
        best_cos = cij;
        bi = i;
        bj = j;
      }
    }

  PourDirections out;
  out.silicone[0] = std::move(scores[bi]);
  out.silicone[1] = std::move(scores[k + bj]);
  out.silicone_angle_deg = angle_deg(dirs[bi], dirs[bj]);
  out.directions_tested = static_cast<int>(k);
  out.bisector = core::normalized(dirs[bi] + dirs[bj]);

  const auto cone = cone_directions(out.bisector, params.resin_cone_deg, params.resin_cone_samples);
  jobs.clear();
  for (const auto& d : cone) jobs.emplace_back(&m, d);
  jobs.emplace_back(&m, Vec3{0, 0, 1});
  if (!score_all(jobs, scores, params, progress, 0.8, 1.0))
    return core::fail(core::ErrorCode::Cancelled, "planning cancelled");
  std::size_t best = 0;
  for (std::size_t i = 1; i < cone.size(); ++i)
    if (scores[i].score_mm2 < scores[best].score_mm2 - 1e-9 * (1.0 + scores[best].score_mm2)) best = i;
  out.resin = std::move(scores[best]);
  out.resin_plus_z = std::move(scores.back());
  out.resin_offset_deg = angle_deg(out.resin.direction, out.bisector);
  out.resin_directions_tested = static_cast<int>(cone.size());
  progress.update("pour directions", 1.0);
  return out;
}

}  // namespace moldcell::planner
