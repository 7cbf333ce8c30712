#include <moldcell/planner/membrane_mesh.hpp>

#include <algorithm>
#include <bit>
#include <numeric>
#include <utility>

#include <fmt/format.h>

#include "membrane_topology.hpp"

namespace moldcell::planner {

void describe(MembraneParams& p, core::FieldVisitor& v) {
  v.field("orient_patches", p.orient_patches);
  v.field("parallel", p.parallel);
}

namespace {

// ---------------------------------------------------------------------------------------------
// The marching table.

constexpr int kFaceCentre0 = 6;

// Corners of face f (opposite corner f), ascending.
constexpr std::array<std::array<int, 3>, 4> kFaceCorners{{{1, 2, 3}, {0, 2, 3}, {0, 1, 3}, {0, 1, 2}}};

// Bit f set when local vertex l lies on face f.
std::uint8_t faces_of_local(int l) {
  if (l < 6) {
    std::uint8_t bits = 0;
    for (int f = 0; f < 4; ++f)
      for (int e : kTetFaceEdges[f])
        if (e == l) bits |= std::uint8_t(1u << f);
    return bits;
  }
  if (l < kTetCentre) return std::uint8_t(1u << (l - kFaceCentre0));
  return 0;
}

// Local vertex positions in a regular reference tet: used only to pick well-shaped triangulations.
core::Vec3 reference_position(int l) {
  static const std::array<core::Vec3, 4> corner{{{1, 1, 1}, {1, -1, -1}, {-1, 1, -1}, {-1, -1, 1}}};
  if (l < 6) return (corner[kTetEdges[l][0]] + corner[kTetEdges[l][1]]) * 0.5;
  if (l < kTetCentre) {
    const auto& c = kFaceCorners[l - kFaceCentre0];
    return (corner[c[0]] + corner[c[1]] + corner[c[2]]) / 3.0;
  }
  return {};
}

double triangle_quality(int a, int b, int c) {
  const auto pa = reference_position(a), pb = reference_position(b), pc = reference_position(c);
  const double area2 = core::norm(core::cross(pb - pa, pc - pa));
  const double sum = core::dot(pb - pa, pb - pa) + core::dot(pc - pb, pc - pb) + core::dot(pa - pc, pa - pc);
  return sum > 0 ? 2.0 * std::sqrt(3.0) * area2 / sum : 0.0;
}

struct Segment {
  int a, b;
  std::uint8_t kind;
};

// The face traces (header, point 2).
std::vector<Segment> face_segments(std::uint8_t mask, std::uint8_t additional) {
  std::vector<Segment> segs;
  for (int f = 0; f < 4; ++f) {
    const int centre = kFaceCentre0 + f;
    int cut[3], n = 0;
    for (int e : kTetFaceEdges[f])
      if (mask & (1u << e)) cut[n++] = e;
    auto kind = [&](int e) { return std::uint8_t((additional >> e) & 1u); };
    if (n == 2 && kind(cut[0]) == kind(cut[1])) {
      segs.push_back({cut[0], cut[1], kind(cut[0])});
    } else {
      for (int i = 0; i < n; ++i) segs.push_back({cut[i], centre, kind(cut[i])});
    }
  }
  return segs;
}

void add_triangle(MarchingCase& mc, int a, int b, int c, std::uint8_t kind) {
  MOLDCELL_ASSERT(mc.triangle_count < MarchingCase::kMaxTriangles);
  mc.triangles[mc.triangle_count] = {std::uint8_t(a), std::uint8_t(b), std::uint8_t(c)};
  mc.triangle_kind[mc.triangle_count] = kind;
  ++mc.triangle_count;
  mc.used_vertices |= std::uint16_t((1u << a) | (1u << b) | (1u << c));
}

// Fan-triangulates the closed polygon `poly` from the apex giving the best worst triangle, never
// using a diagonal that lies on a tet face (it would add a segment to that face's trace).
// Returns false when no apex qualifies.
bool triangulate_polygon(MarchingCase& mc, const std::vector<int>& poly, std::uint8_t kind) {
  const int n = static_cast<int>(poly.size());
  int best = -1;
  double best_quality = -1;
  for (int k = 0; k < n; ++k) {
    bool valid = true;
    for (int j = 2; j < n - 1 && valid; ++j)
      if (faces_of_local(poly[k]) & faces_of_local(poly[(k + j) % n])) valid = false;
    if (!valid) continue;
    double q = 1e300;
    for (int j = 1; j < n - 1; ++j)
      q = std::min(q, triangle_quality(poly[k], poly[(k + j) % n], poly[(k + j + 1) % n]));
    if (q > best_quality + 1e-12) {
      best_quality = q;
      best = k;
    }
  }
  if (best < 0 || best_quality <= 1e-9) return false;
  for (int j = 1; j < n - 1; ++j)
    add_triangle(mc, poly[best], poly[(best + j) % n], poly[(best + j + 1) % n], kind);
  return true;
}

// Joins the face traces inside the tet (header, point 3).
MarchingCase build_case(std::uint8_t mask, std::uint8_t additional) {
  MarchingCase mc;
  const auto segs = face_segments(mask, additional);
  if (segs.empty()) return mc;
  std::array<int, kLocalVertexCount> degree{};
  for (const auto& s : segs) ++degree[s.a], ++degree[s.b];
  bool simple = std::all_of(degree.begin(), degree.end(), [](int d) { return d <= 2; });

  // Chains: walk each connected component of the segment graph.
  std::vector<std::vector<int>> polygons;
  std::vector<std::uint8_t> polygon_kind;
  if (simple) {
    std::vector<bool> used(segs.size(), false);
    auto next_segment = [&](int vertex) -> int {
      for (std::size_t i = 0; i < segs.size(); ++i)
        if (!used[i] && (segs[i].a == vertex || segs[i].b == vertex)) return static_cast<int>(i);
      return -1;
    };
    for (std::size_t s0 = 0; s0 < segs.size() && simple; ++s0) {
      if (used[s0]) continue;
      // Start an open chain at an end (degree 1) if its component has one.
      int start = segs[s0].a;
      {
        std::vector<int> stack{segs[s0].a}, seen;
        while (!stack.empty()) {
          const int v = stack.back();
          stack.pop_back();
          if (std::find(seen.begin(), seen.end(), v) != seen.end()) continue;
          seen.push_back(v);
          if (degree[v] == 1) start = v;
          for (const auto& s : segs) {
            if (s.a == v) stack.push_back(s.b);
            if (s.b == v) stack.push_back(s.a);
          }
        }
      }
      std::vector<int> poly{start};
      std::uint8_t kind = 0;
      bool first = true;
      for (int v = start, si; (si = next_segment(v)) >= 0;) {
        used[si] = true;
        if (!first && segs[si].kind != kind) simple = false;
        kind = segs[si].kind;
        first = false;
        v = segs[si].a == v ? segs[si].b : segs[si].a;
        if (v != start) poly.push_back(v);
      }
      polygons.push_back(std::move(poly));
      polygon_kind.push_back(kind);
    }
  }
  if (simple) {
    for (std::size_t i = 0; i < polygons.size() && simple; ++i)
      simple = triangulate_polygon(mc, polygons[i], polygon_kind[i]);
    if (simple) return mc;
    mc = MarchingCase{};
  }
  for (const auto& s : segs) add_triangle(mc, s.a, s.b, kTetCentre, s.kind);
  return mc;
}

const std::vector<MarchingCase>& marching_table() {
  static const std::vector<MarchingCase> table = [] {
    std::vector<MarchingCase> t(64 * 64);
    for (int mask = 0; mask < 64; ++mask)
      for (int add = 0; add < 64; ++add)
        if ((add & ~mask) == 0) t[mask * 64 + add] = build_case(std::uint8_t(mask), std::uint8_t(add));
    return t;
  }();
  return table;
}

// ---------------------------------------------------------------------------------------------
// Open-addressing hash maps for the shared vertices (edge midpoints, face centres).

std::uint64_t mix(std::uint64_t x) {
  x ^= x >> 30;
  x *= 0xbf58476d1ce4e5b9ull;
  x ^= x >> 27;
  x *= 0x94d049bb133111ebull;
  x ^= x >> 31;
  return x;
}

// An edge (a < b) as a 64-bit key; never 0 because b > 0.
std::uint64_t edge_key(std::uint32_t a, std::uint32_t b) {
  if (a > b) std::swap(a, b);
  return (std::uint64_t(a) << 32) | b;
}

struct FaceKey {
  std::uint64_t ab = 0;  // sorted corners a < b < c; ab == 0 marks an empty slot
  std::uint32_t c = 0;
  friend bool operator==(const FaceKey&, const FaceKey&) = default;
};

FaceKey face_key(std::uint32_t a, std::uint32_t b, std::uint32_t c) {
  if (a > b) std::swap(a, b);
  if (b > c) std::swap(b, c);
  if (a > b) std::swap(a, b);
  return {(std::uint64_t(a) << 32) | b, c};
}

bool is_empty(std::uint64_t k) {
  return k == 0;
}
bool is_empty(const FaceKey& k) {
  return k.ab == 0;
}
std::uint64_t hash_of(std::uint64_t k) {
  return mix(k);
}
std::uint64_t hash_of(const FaceKey& k) {
  return mix(k.ab ^ mix(k.c));
}

template <class Key>
class OpenMap {
 public:
  explicit OpenMap(std::size_t expected = 16) {
    reset(std::bit_ceil(std::max<std::size_t>(16, 2 * expected)));
  }

  /// The value stored for `key`, inserting `value` if absent; second is true when inserted.
  std::pair<std::uint32_t, bool> insert(const Key& key, std::uint32_t value) {
    if (2 * (size_ + 1) > keys_.size()) grow();
    std::size_t i = hash_of(key) & mask_;
    while (!is_empty(keys_[i])) {
      if (keys_[i] == key) return {values_[i], false};
      i = (i + 1) & mask_;
    }
    keys_[i] = key;
    values_[i] = value;
    ++size_;
    return {value, true};
  }
  const std::uint32_t* find(const Key& key) const {
    std::size_t i = hash_of(key) & mask_;
    while (!is_empty(keys_[i])) {
      if (keys_[i] == key) return &values_[i];
      i = (i + 1) & mask_;
    }
    return nullptr;
  }

 private:
  void reset(std::size_t capacity) {
    keys_.assign(capacity, Key{});
    values_.assign(capacity, 0);
    mask_ = capacity - 1;
    size_ = 0;
  }
  void grow() {
    auto keys = std::move(keys_);
    auto values = std::move(values_);
    reset(2 * keys.size());
    for (std::size_t i = 0; i < keys.size(); ++i)
      if (!is_empty(keys[i])) insert(keys[i], values[i]);
  }

  std::vector<Key> keys_;
  std::vector<std::uint32_t> values_;
  std::size_t mask_ = 0, size_ = 0;
};

}  // namespace

const MarchingCase& marching_case(std::uint8_t cut_mask, std::uint8_t additional_mask) {
  cut_mask &= 63;
  return marching_table()[cut_mask * 64 + (additional_mask & cut_mask)];
}

core::Result<MembraneSurface> extract_membranes(const TetVolume& volume, const EdgeCuts& cuts,
                                                const MembraneParams& params, core::Progress* progress) {
  using core::ErrorCode;
  const std::size_t nt = volume.tets.size(), np = volume.points.size();
  if (cuts.tet_edge_mask.size() != nt)
    return core::fail(ErrorCode::InvalidArgument,
                      fmt::format("membranes: {} edge masks for {} tets", cuts.tet_edge_mask.size(), nt));
  if (!cuts.tet_edge_kind.empty() && cuts.tet_edge_kind.size() != nt)
    return core::fail(ErrorCode::InvalidArgument,
                      fmt::format("membranes: {} edge kinds for {} tets", cuts.tet_edge_kind.size(), nt));
  if (np >= 0xffffffffu) return core::fail(ErrorCode::InvalidArgument, "membranes: too many points");

  // Edges and faces on M and ∂H, for the constraints of the vertices placed on them.
  OpenMap<std::uint64_t> boundary_edges(3 * (volume.object_faces.size() + volume.hull_faces.size()));
  OpenMap<FaceKey> boundary_faces(volume.object_faces.size() + volume.hull_faces.size());
  auto add_boundary = [&](const std::vector<std::array<std::uint32_t, 3>>& faces,
                          MembranePoint kind) -> bool {
    for (const auto& f : faces) {
      if (f[0] >= np || f[1] >= np || f[2] >= np || f[0] == f[1] || f[1] == f[2] || f[0] == f[2])
        return false;
      boundary_faces.insert(face_key(f[0], f[1], f[2]), std::uint32_t(kind));
      for (int i = 0; i < 3; ++i) boundary_edges.insert(edge_key(f[i], f[(i + 1) % 3]), std::uint32_t(kind));
    }
    return true;
  };
  if (!add_boundary(volume.object_faces, MembranePoint::Object) ||
      !add_boundary(volume.hull_faces, MembranePoint::Hull))
    return core::fail(ErrorCode::InvalidArgument,
                      "membranes: a boundary face has a bad or repeated corner index");

  // Sizes: exact for faces, upper bounds for points; shared midpoints and centres are expected
  // in about 4 (edges) and 2 (faces) tets each, the maps grow if that is too few.
  std::size_t active = 0, triangle_count = 0, edge_refs = 0, face_refs = 0, centres = 0;
  for (std::size_t t = 0; t < nt; ++t)
    if (const auto m = cuts.tet_edge_mask[t] & 63) {
      ++active;
      const auto& mc = marching_case(m, cuts.tet_edge_kind.empty() ? 0 : cuts.tet_edge_kind[t]);
      triangle_count += mc.triangle_count;
      edge_refs += std::popcount(unsigned(mc.used_vertices & 63u));
      face_refs += std::popcount(unsigned(mc.used_vertices >> kFaceCentre0) & 15u);
      centres += (mc.used_vertices >> kTetCentre) & 1u;
    }

  MembraneSurface out;
  out.faces.reserve(triangle_count);
  out.face_kind.reserve(triangle_count);
  out.face_tet.reserve(triangle_count);
  out.points.reserve(edge_refs / 3 + face_refs / 2 + centres + 16);
  out.point_constraint.reserve(out.points.capacity());
  OpenMap<std::uint64_t> edge_ids(edge_refs / 4);
  OpenMap<FaceKey> face_ids(face_refs / 2);
  auto new_point = [&](const core::Vec3& p, std::uint8_t constraint) {
    out.points.push_back(p);
    out.point_constraint.push_back(constraint);
    return static_cast<std::uint32_t>(out.points.size() - 1);
  };

  std::size_t done = 0;
  for (std::size_t t = 0; t < nt; ++t) {
    const auto mask = std::uint8_t(cuts.tet_edge_mask[t] & 63);
    if (!mask) continue;
    if ((++done & 0xffff) == 0 && progress) {
      if (progress->cancelled()) return core::fail(ErrorCode::Cancelled, "membranes: cancelled");
      progress->update("membranes", 0.8 * double(done) / double(active));
    }
    const auto& mc = marching_case(mask, cuts.tet_edge_kind.empty() ? 0 : cuts.tet_edge_kind[t]);
    const auto& tet = volume.tets[t];
    for (auto i : tet)
      if (i >= np)
        return core::fail(ErrorCode::InvalidArgument,
                          fmt::format("membranes: tet {} has the out-of-range index {}", t, i));
    const auto& p = volume.points;
    std::array<std::uint32_t, kLocalVertexCount> global{};
    for (unsigned bits = mc.used_vertices; bits; bits &= bits - 1) {
      const int l = std::countr_zero(bits);
      const auto next = static_cast<std::uint32_t>(out.points.size());
      if (l < 6) {
        const auto a = tet[kTetEdges[l][0]], b = tet[kTetEdges[l][1]];
        const auto key = edge_key(a, b);
        const auto [id, inserted] = edge_ids.insert(key, next);
        if (inserted) {
          const auto* on = boundary_edges.find(key);
          new_point((p[a] + p[b]) * 0.5, std::uint8_t(on ? *on : 0));
        }
        global[l] = id;
      } else if (l < kTetCentre) {
        const auto& c = kFaceCorners[l - kFaceCentre0];
        const auto a = tet[c[0]], b = tet[c[1]], d = tet[c[2]];
        const auto key = face_key(a, b, d);
        const auto [id, inserted] = face_ids.insert(key, next);
        if (inserted) {
          const auto* on = boundary_faces.find(key);
          new_point((p[a] + p[b] + p[d]) / 3.0, std::uint8_t(on ? *on : 0));
        }
        global[l] = id;
      } else {
        global[l] = new_point((p[tet[0]] + p[tet[1]] + p[tet[2]] + p[tet[3]]) * 0.25, 0);
      }
    }
    for (int i = 0; i < mc.triangle_count; ++i) {
      const auto& tri = mc.triangles[i];
      out.faces.push_back({global[tri[0]], global[tri[1]], global[tri[2]]});
      out.face_kind.push_back(mc.triangle_kind[i]);
      out.face_tet.push_back(static_cast<std::uint32_t>(t));
    }
  }
  if (progress) progress->update("membranes", 0.8);

  auto topo = detail::build_topology(out.faces, out.points.size(), out.face_kind, params.parallel);
  out.patch_count = detail::label_patches(out.faces, topo, out.face_patch, params.orient_patches);
  for (std::size_t v = 0; v < out.points.size(); ++v) {
    if (out.point_constraint[v] == std::uint8_t(MembranePoint::Interior) && topo.on_feature(v))
      out.point_constraint[v] = std::uint8_t(MembranePoint::Polyline);
  }
  if (progress) progress->update("membranes", 1.0);
  return out;
}

}  // namespace moldcell::planner
