// Membrane meshing (planner step 8): the 64-case table and the extracted surface on tet grids.
#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>
#include <map>
#include <random>
#include <set>

#include <moldcell/planner/membrane_mesh.hpp>

#include "membrane_grid.hpp"

using namespace moldcell;
using namespace moldcell::planner;
using moldcell::core::Vec3;

namespace {

using LocalEdge = std::pair<int, int>;
LocalEdge local_edge(int a, int b) {
  return {std::min(a, b), std::max(a, b)};
}

// Bit f set when local vertex l lies on face f (face f is opposite corner f).
unsigned faces_of(int l) {
  if (l < 6) {
    unsigned bits = 0;
    for (int f = 0; f < 4; ++f)
      if (kTetEdges[l][0] != f && kTetEdges[l][1] != f) bits |= 1u << f;
    return bits;
  }
  if (l < kTetCentre) return 1u << (l - 6);
  return 0;
}

// Cut edges of face f in `mask`.
int face_cut_count(int f, unsigned mask) {
  int n = 0;
  for (int e : kTetFaceEdges[f]) n += (mask >> e) & 1u;
  return n;
}

// An irregular reference tet: the table is affine invariant, so any tet will do.
const std::array<Vec3, 4> kCorner{{{0.1, 0.0, 0.2}, {1.3, 0.1, -0.1}, {0.2, 1.1, 0.3}, {0.4, 0.3, 1.7}}};

Vec3 local_position(int l) {
  if (l < 6) return (kCorner[kTetEdges[l][0]] + kCorner[kTetEdges[l][1]]) * 0.5;
  if (l < kTetCentre) {
    Vec3 s;
    for (int c = 0; c < 4; ++c)
      if (c != l - 6) s += kCorner[c];
    return s / 3.0;
  }
  return (kCorner[0] + kCorner[1] + kCorner[2] + kCorner[3]) * 0.25;
}

// Whether the open segment p–q crosses the interior of triangle abc (away from its edges).
bool segment_crosses(const Vec3& p, const Vec3& q, const Vec3& a, const Vec3& b, const Vec3& c,
                     double eps = 1e-9) {
  const Vec3 d = q - p, e1 = b - a, e2 = c - a;
  const Vec3 h = core::cross(d, e2);
  const double det = core::dot(e1, h);
  if (std::abs(det) < 1e-14) return false;
  const Vec3 s = p - a;
  const double u = core::dot(s, h) / det;
  const Vec3 qq = core::cross(s, e1);
  const double v = core::dot(d, qq) / det;
  const double t = core::dot(e2, qq) / det;
  return t > eps && t < 1 - eps && u > eps && v > eps && u + v < 1 - eps;
}

std::map<LocalEdge, int> case_edge_use(const MarchingCase& mc) {
  std::map<LocalEdge, int> use;
  for (int i = 0; i < mc.triangle_count; ++i)
    for (int k = 0; k < 3; ++k) ++use[local_edge(mc.triangles[i][k], mc.triangles[i][(k + 1) % 3])];
  return use;
}

// The 15 set partitions of the 4 corners (restricted growth strings) and their cut masks.
std::vector<std::pair<std::array<int, 4>, unsigned>> bell_partitions() {
  std::vector<std::pair<std::array<int, 4>, unsigned>> out;
  for (int b = 0; b <= 1; ++b)
    for (int c = 0; c <= std::max(b, 0) + 1; ++c)
      for (int d = 0; d <= std::max({b, c}) + 1; ++d) {
        const std::array<int, 4> lab{0, b, c, d};
        unsigned mask = 0;
        for (int e = 0; e < 6; ++e)
          if (lab[kTetEdges[e][0]] != lab[kTetEdges[e][1]]) mask |= 1u << e;
        out.push_back({lab, mask});
      }
  return out;
}

bool is_bell_mask(unsigned mask) {
  for (const auto& [lab, m] : bell_partitions())
    if (m == mask) return true;
  return false;
}

}  // namespace

TEST_CASE("marching table: the 15 partition masks are the ones the notes list", "[membrane]") {
  std::set<unsigned> masks;
  for (const auto& [lab, m] : bell_partitions()) masks.insert(m);
  REQUIRE(bell_partitions().size() == 15);
  CHECK(masks == std::set<unsigned>{0, 7, 25, 30, 31, 42, 45, 47, 51, 52, 55, 59, 61, 62, 63});
}

TEST_CASE("marching table: every cut edge is crossed, uncut edges are untouched", "[membrane]") {
  for (unsigned mask = 0; mask < 64; ++mask)
    for (unsigned add = 0; add < 64; ++add) {
      if (add & ~mask) continue;
      const auto& mc = marching_case(std::uint8_t(mask), std::uint8_t(add));
      INFO("mask " << mask << " additional " << add);
      CHECK((mc.used_vertices & 63u) == mask);
      CHECK((mask == 0) == (mc.triangle_count == 0));
      for (int i = 0; i < mc.triangle_count; ++i) {
        const auto& t = mc.triangles[i];
        CHECK(t[0] != t[1]);
        CHECK(t[1] != t[2]);
        CHECK(t[0] != t[2]);
        const auto a = local_position(t[0]), b = local_position(t[1]), c = local_position(t[2]);
        CHECK(core::norm(core::cross(b - a, c - a)) > 1e-3);
        // A triangle's kind is the kind of the cut edges whose midpoints it uses.
        for (int k = 0; k < 3; ++k)
          if (t[k] < 6) CHECK(mc.triangle_kind[i] == ((add >> t[k]) & 1u));
      }
    }
}

TEST_CASE("marching table: a face's trace depends only on that face's cut pattern", "[membrane]") {
  // For every face, the triangle edges lying on it (its trace) must be the same in every case
  // that agrees on the face's three edges: this is what makes neighbouring tets close up.
  for (int f = 0; f < 4; ++f) {
    unsigned face_mask = 0;
    for (int e : kTetFaceEdges[f]) face_mask |= 1u << e;
    std::map<std::pair<unsigned, unsigned>, std::set<LocalEdge>> trace_of_pattern;
    for (unsigned mask = 0; mask < 64; ++mask)
      for (unsigned add = 0; add < 64; ++add) {
        if (add & ~mask) continue;
        const auto& mc = marching_case(std::uint8_t(mask), std::uint8_t(add));
        std::set<LocalEdge> trace;
        for (const auto& [edge, count] : case_edge_use(mc))
          if (faces_of(edge.first) & faces_of(edge.second) & (1u << f)) {
            INFO("mask " << mask << " additional " << add << " face " << f);
            CHECK(count == 1);  // exactly one triangle of this tet on each trace segment
            trace.insert(edge);
          }
        const std::pair<unsigned, unsigned> pattern{mask & face_mask, add & face_mask};
        auto [it, inserted] = trace_of_pattern.emplace(pattern, trace);
        INFO("mask " << mask << " additional " << add << " face " << f);
        CHECK(it->second == trace);
        // The trace crosses exactly the cut edges of the face, and reaches the face centre when
        // the face has one or three cut edges.
        const int cuts = face_cut_count(f, mask);
        bool centre = false;
        for (const auto& e : trace) centre = centre || e.second == 6 + f;
        if (cuts == 1 || cuts == 3) CHECK(centre);
        if (cuts == 0) CHECK(trace.empty());
      }
  }
}

TEST_CASE("marching table: free boundaries only in the 49 open cases, ending at 1-cut faces", "[membrane]") {
  int open_masks = 0;
  for (unsigned mask = 0; mask < 64; ++mask) {
    bool has_one_cut_face = false;
    for (int f = 0; f < 4; ++f) has_one_cut_face = has_one_cut_face || face_cut_count(f, mask) == 1;
    CHECK(has_one_cut_face == (mask != 0 && !is_bell_mask(mask)));
    open_masks += has_one_cut_face;
    for (unsigned add = 0; add < 64; ++add) {
      if (add & ~mask) continue;
      const auto& mc = marching_case(std::uint8_t(mask), std::uint8_t(add));
      int free_edges = 0;
      for (const auto& [edge, count] : case_edge_use(mc)) {
        if (faces_of(edge.first) & faces_of(edge.second)) continue;  // on a face: the trace
        if (count != 1) continue;                                    // interior of the piece
        ++free_edges;
        INFO("mask " << mask << " additional " << add << " free edge " << edge.first << "-" << edge.second);
        for (int l : {edge.first, edge.second}) {
          const bool legal =
              l == kTetCentre || (l >= 6 && l < kTetCentre && face_cut_count(l - 6, mask) == 1);
          CHECK(legal);
        }
      }
      INFO("mask " << mask << " additional " << add);
      CHECK((free_edges > 0) == has_one_cut_face);
    }
  }
  CHECK(open_masks == 49);
}

TEST_CASE("marching table: the triangles of a case do not cross each other", "[membrane]") {
  for (unsigned mask = 1; mask < 64; ++mask)
    for (unsigned add = 0; add < 64; ++add) {
      if (add & ~mask) continue;
      const auto& mc = marching_case(std::uint8_t(mask), std::uint8_t(add));
      for (int i = 0; i < mc.triangle_count; ++i)
        for (int j = 0; j < mc.triangle_count; ++j) {
          if (i == j) continue;
          const auto& ti = mc.triangles[i];
          const auto& tj = mc.triangles[j];
          for (int k = 0; k < 3; ++k) {
            const int a = ti[k], b = ti[(k + 1) % 3];
            INFO("mask " << mask << " additional " << add << " triangles " << i << " " << j);
            CHECK_FALSE(segment_crosses(local_position(a), local_position(b), local_position(tj[0]),
                                        local_position(tj[1]), local_position(tj[2])));
          }
        }
    }
}

TEST_CASE("marching table: partition masks separate differently labelled corners", "[membrane]") {
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> u(0, 1);
  // A random point of the tet whose barycentric weight on corner c is > 0.55 (no membrane there:
  // every membrane vertex has weight <= 1/2 on every corner).
  auto near_corner = [&](int c) {
    std::array<double, 4> w{};
    double rest = 0;
    for (int i = 0; i < 4; ++i) rest += (w[i] = i == c ? 0 : u(rng));
    const double wc = 0.55 + 0.45 * u(rng);
    Vec3 p = kCorner[c] * wc;
    for (int i = 0; i < 4; ++i)
      if (i != c) p += kCorner[i] * ((1 - wc) * w[i] / rest);
    return p;
  };
  for (const auto& [lab, mask] : bell_partitions()) {
    for (unsigned add : {0u, mask, mask & 21u}) {
      const auto& mc = marching_case(std::uint8_t(mask), std::uint8_t(add));
      for (int a = 0; a < 4; ++a)
        for (int b = a + 1; b < 4; ++b) {
          if (lab[a] == lab[b]) continue;
          for (int trial = 0; trial < 200; ++trial) {
            const Vec3 p = near_corner(a), q = near_corner(b);
            int crossings = 0;
            for (int i = 0; i < mc.triangle_count; ++i)
              crossings +=
                  segment_crosses(p, q, local_position(mc.triangles[i][0]),
                                  local_position(mc.triangles[i][1]), local_position(mc.triangles[i][2]), 0);
            INFO("mask " << mask << " corners " << a << " " << b);
            REQUIRE(crossings >= 1);
          }
        }
    }
  }
}

namespace {

// What a membrane vertex was made from, recovered from its position on the unit grid.
struct Origin {
  int type = -1;                       // 0 edge midpoint, 1 face centre, 2 tet centre
  std::array<std::uint32_t, 3> key{};  // sorted corners (edge: 2, face: 3) or the tet
};

using Key3 = std::array<long long, 3>;
Key3 scaled(const Vec3& p) {
  return {std::llround(p.x * 12), std::llround(p.y * 12), std::llround(p.z * 12)};
}

struct GridIndex {
  std::map<Key3, Origin> origin;
  std::map<std::array<std::uint32_t, 3>, std::vector<std::uint32_t>> face_tets;
  std::set<std::array<std::uint32_t, 3>> object_faces, hull_faces;
  std::set<std::pair<std::uint32_t, std::uint32_t>> object_edges, hull_edges;
};

std::array<std::uint32_t, 3> sorted3(std::uint32_t a, std::uint32_t b, std::uint32_t c) {
  std::array<std::uint32_t, 3> k{a, b, c};
  std::sort(k.begin(), k.end());
  return k;
}

GridIndex index_grid(const TetVolume& vol) {
  GridIndex g;
  const auto& P = vol.points;
  for (std::uint32_t t = 0; t < vol.tets.size(); ++t) {
    const auto& tet = vol.tets[t];
    for (const auto& e : kTetEdges) {
      auto a = tet[e[0]], b = tet[e[1]];
      if (a > b) std::swap(a, b);
      g.origin[scaled((P[a] + P[b]) * 0.5)] = {0, {a, b, 0}};
    }
    for (int f = 0; f < 4; ++f) {
      const auto k = sorted3(tet[(f + 1) % 4], tet[(f + 2) % 4], tet[(f + 3) % 4]);
      g.origin[scaled((P[k[0]] + P[k[1]] + P[k[2]]) / 3.0)] = {1, k};
      g.face_tets[k].push_back(t);
    }
    g.origin[scaled((P[tet[0]] + P[tet[1]] + P[tet[2]] + P[tet[3]]) * 0.25)] = {2, {t, 0, 0}};
  }
  auto add = [](const auto& faces, auto& fs, auto& es) {
    for (const auto& f : faces) {
      fs.insert(sorted3(f[0], f[1], f[2]));
      for (int i = 0; i < 3; ++i) es.insert({std::min(f[i], f[(i + 1) % 3]), std::max(f[i], f[(i + 1) % 3])});
    }
  };
  add(vol.object_faces, g.object_faces, g.object_edges);
  add(vol.hull_faces, g.hull_faces, g.hull_edges);
  return g;
}

// Whether a vertex of the given origin lies on the tet face with sorted corners `face`.
bool on_face(const Origin& o, const std::array<std::uint32_t, 3>& face) {
  auto has = [&](std::uint32_t v) { return std::find(face.begin(), face.end(), v) != face.end(); };
  if (o.type == 0) return has(o.key[0]) && has(o.key[1]);
  if (o.type == 1) return o.key == face;
  return false;
}

// Checks every invariant of an extracted surface against the grid it came from; `rule` gives
// the edge cuts (0 none, 1 parting, 2 additional). Returns the number of free-boundary edges
// inside the volume.
int check_surface(const TetVolume& vol, const EdgeCuts& cuts, const MembraneSurface& s,
                  const std::function<int(std::uint32_t, std::uint32_t)>& rule) {
  const auto g = index_grid(vol);
  REQUIRE(s.face_kind.size() == s.faces.size());
  REQUIRE(s.face_patch.size() == s.faces.size());
  REQUIRE(s.face_tet.size() == s.faces.size());
  REQUIRE(s.point_constraint.size() == s.points.size());
  std::vector<Origin> origin(s.points.size());
  std::set<std::pair<std::uint32_t, std::uint32_t>> midpoints;
  for (std::size_t v = 0; v < s.points.size(); ++v) {
    auto it = g.origin.find(scaled(s.points[v]));
    REQUIRE(it != g.origin.end());
    origin[v] = it->second;
    if (origin[v].type == 0) {
      CHECK(rule(origin[v].key[0], origin[v].key[1]) != 0);
      CHECK(midpoints.insert({origin[v].key[0], origin[v].key[1]}).second);  // shared, not duplicated
    }
  }
  // Every cut edge is crossed.
  std::set<std::pair<std::uint32_t, std::uint32_t>> cut_edges;
  for (const auto& tet : vol.tets)
    for (const auto& e : kTetEdges) {
      const auto a = std::min(tet[e[0]], tet[e[1]]), b = std::max(tet[e[0]], tet[e[1]]);
      if (rule(a, b)) cut_edges.insert({a, b});
    }
  CHECK(midpoints == cut_edges);

  const auto edges = test::edge_faces(s.faces);
  int free_edges = 0;
  for (const auto& [edge, fs] : edges) {
    const auto& ou = origin[edge.first];
    const auto& ov = origin[edge.second];
    const auto t = s.face_tet[fs[0]];
    const auto& tet = vol.tets[t];
    bool on_tet_face = false;
    for (int f = 0; f < 4; ++f) {
      const auto face = sorted3(tet[(f + 1) % 4], tet[(f + 2) % 4], tet[(f + 3) % 4]);
      if (!on_face(ou, face) || !on_face(ov, face)) continue;
      on_tet_face = true;
      const auto& tets = g.face_tets.at(face);
      INFO("edge on a tet face shared by " << tets.size() << " tets");
      REQUIRE(fs.size() == tets.size());  // one triangle per side: closed across the face
      std::set<std::uint32_t> from;
      for (auto fi : fs) from.insert(s.face_tet[fi]);
      CHECK(from == std::set<std::uint32_t>(tets.begin(), tets.end()));
      // On the boundary the trace lies on M or ∂H and so do its vertices.
      if (tets.size() == 1) {
        const auto want =
            std::uint8_t(g.object_faces.count(face) ? MembranePoint::Object : MembranePoint::Hull);
        CHECK(s.point_constraint[edge.first] == want);
        CHECK(s.point_constraint[edge.second] == want);
      }
    }
    if (on_tet_face) continue;
    for (auto fi : fs) CHECK(s.face_tet[fi] == t);  // inside one tet
    if (fs.size() == 1) {
      ++free_edges;
      for (const auto* o : {&ou, &ov}) {
        bool legal = o->type == 2;
        if (o->type == 1) {
          int n = 0;
          const auto& k = o->key;
          for (auto [a, b] : {std::pair{k[0], k[1]}, {k[0], k[2]}, {k[1], k[2]}}) n += rule(a, b) != 0;
          legal = n == 1;
        }
        CHECK(legal);
      }
    }
  }
  // Constraints: Object/Hull exactly for vertices on M/∂H, Polyline on feature edges.
  std::vector<bool> on_feature(s.points.size(), false);
  for (const auto& [edge, fs] : edges)
    if (fs.size() != 2 || s.face_kind[fs[0]] != s.face_kind[fs[1]])
      on_feature[edge.first] = on_feature[edge.second] = true;
  for (std::size_t v = 0; v < s.points.size(); ++v) {
    const auto& o = origin[v];
    MembranePoint want = MembranePoint::Interior;
    if (o.type == 0) {
      const std::pair<std::uint32_t, std::uint32_t> e{o.key[0], o.key[1]};
      if (g.object_edges.count(e)) want = MembranePoint::Object;
      if (g.hull_edges.count(e)) want = MembranePoint::Hull;
    } else if (o.type == 1) {
      if (g.object_faces.count(o.key)) want = MembranePoint::Object;
      if (g.hull_faces.count(o.key)) want = MembranePoint::Hull;
    }
    if (want == MembranePoint::Interior && on_feature[v]) want = MembranePoint::Polyline;
    CHECK(s.point_constraint[v] == std::uint8_t(want));
  }
  // Patches: one kind each, connected through manifold same-kind edges only.
  for (const auto& [edge, fs] : edges) {
    if (fs.size() == 2 && s.face_kind[fs[0]] == s.face_kind[fs[1]])
      CHECK(s.face_patch[fs[0]] == s.face_patch[fs[1]]);
  }
  for (std::size_t f = 0; f < s.faces.size(); ++f) {
    CHECK(s.face_patch[f] < s.patch_count);
    // A face's kind is that of some cut edge of its tet.
    const auto mask = cuts.tet_edge_mask[s.face_tet[f]], additional = cuts.tet_edge_kind[s.face_tet[f]];
    if (s.face_kind[f] == std::uint8_t(MembraneKind::Additional))
      CHECK((mask & additional) != 0);
    else
      CHECK((mask & ~additional) != 0);
  }
  return free_edges;
}

// Manifold edges traversed in the same direction by both faces (0 for a consistent orientation).
int misoriented_edges(const MembraneSurface& s) {
  std::map<std::pair<std::uint32_t, std::uint32_t>, int> directed;
  for (const auto& t : s.faces)
    for (int i = 0; i < 3; ++i) ++directed[{t[i], t[(i + 1) % 3]}];
  int bad = 0;
  for (const auto& [e, n] : directed) bad += n > 1;
  return bad;
}

}  // namespace

TEST_CASE("random cuts on a grid: all 64 cases occur and close up across every shared face", "[membrane]") {
  const auto grid = test::make_grid(6, 2, 4);
  for (std::uint64_t seed : {1u, 2u, 3u}) {
    auto rule = [seed](std::uint32_t a, std::uint32_t b) {
      const double r = test::edge_noise(a, b, seed);
      return r < 0.2 ? 1 : (r < 0.4 ? 2 : 0);
    };
    const auto cuts = test::cuts_from_edges(grid.volume, rule);
    std::set<unsigned> masks(cuts.tet_edge_mask.begin(), cuts.tet_edge_mask.end());
    CHECK(masks.size() == 64);
    auto s = extract_membranes(grid.volume, cuts);
    REQUIRE(s);
    CHECK(s->faces.size() > 1000);
    const int free_edges = check_surface(grid.volume, cuts, *s, rule);
    CHECK(free_edges > 0);
    // Serial and parallel topology agree.
    auto serial = extract_membranes(grid.volume, cuts, {.orient_patches = true, .parallel = false});
    REQUIRE(serial);
    CHECK(serial->faces == s->faces);
    CHECK(serial->face_patch == s->face_patch);
  }
}

TEST_CASE("two labels: a closed, oriented, manifold parting disc without free boundary", "[membrane]") {
  const auto grid = test::make_grid(8, 2, 4);
  const auto& P = grid.volume.points;
  std::vector<int> label(P.size());
  for (std::size_t v = 0; v < P.size(); ++v) label[v] = P[v].z + 0.1 * P[v].x + 0.05 * P[v].y > 5.2;
  const auto cuts = test::cuts_from_labels(grid.volume, label);
  auto rule = [&](std::uint32_t a, std::uint32_t b) { return label[a] != label[b] ? 1 : 0; };
  auto s = extract_membranes(grid.volume, cuts);
  REQUIRE(s);
  CHECK(check_surface(grid.volume, cuts, *s, rule) == 0);
  const auto edges = test::edge_faces(s->faces);
  std::size_t boundary = 0;
  for (const auto& [e, fs] : edges) {
    REQUIRE(fs.size() <= 2);
    if (fs.size() == 1) {
      ++boundary;
      CHECK(s->point_constraint[e.first] == std::uint8_t(MembranePoint::Hull));
      CHECK(s->point_constraint[e.second] == std::uint8_t(MembranePoint::Hull));
    }
  }
  CHECK(boundary > 0);
  // A disc: Euler characteristic 1, one patch, consistently oriented.
  CHECK(long(s->points.size()) - long(edges.size()) + long(s->faces.size()) == 1);
  CHECK(s->patch_count == 1);
  CHECK(misoriented_edges(*s) == 0);
  for (auto c : s->point_constraint) CHECK(c != std::uint8_t(MembranePoint::Object));
}

TEST_CASE("two labels: a ball of points gives a closed sphere", "[membrane]") {
  const auto grid = test::make_grid(8, 2, 4);
  const auto& P = grid.volume.points;
  std::vector<int> label(P.size());
  for (std::size_t v = 0; v < P.size(); ++v) label[v] = core::norm(P[v] - Vec3{5.5, 5.5, 5.5}) < 1.3;
  const auto cuts = test::cuts_from_labels(grid.volume, label);
  auto s = extract_membranes(grid.volume, cuts);
  REQUIRE(s);
  const auto edges = test::edge_faces(s->faces);
  for (const auto& [e, fs] : edges) REQUIRE(fs.size() == 2);
  CHECK(long(s->points.size()) - long(edges.size()) + long(s->faces.size()) == 2);
  CHECK(misoriented_edges(*s) == 0);
  for (auto c : s->point_constraint) CHECK(c == std::uint8_t(MembranePoint::Interior));
}

TEST_CASE("three labels: junction lines where three pieces meet, no free boundary", "[membrane]") {
  const auto grid = test::make_grid(7, 2, 5);
  const auto& P = grid.volume.points;
  std::vector<int> label(P.size());
  for (std::size_t v = 0; v < P.size(); ++v) {
    const double a = std::atan2(P[v].y - 3.4, P[v].x - 3.6);
    label[v] = a < -1.0 ? 0 : (a < 1.2 ? 1 : 2);
  }
  const auto cuts = test::cuts_from_labels(grid.volume, label);
  auto rule = [&](std::uint32_t a, std::uint32_t b) { return label[a] != label[b] ? 1 : 0; };
  auto s = extract_membranes(grid.volume, cuts);
  REQUIRE(s);
  CHECK(check_surface(grid.volume, cuts, *s, rule) == 0);
  std::size_t junction = 0;
  for (const auto& [e, fs] : test::edge_faces(s->faces)) {
    REQUIRE(fs.size() <= 3);
    junction += fs.size() == 3;
    if (fs.size() == 1) CHECK(s->point_constraint[e.first] == s->point_constraint[e.second]);
  }
  CHECK(junction > 0);
  CHECK(std::count(s->point_constraint.begin(), s->point_constraint.end(),
                   std::uint8_t(MembranePoint::Polyline)) > 0);
  CHECK(std::count(s->point_constraint.begin(), s->point_constraint.end(),
                   std::uint8_t(MembranePoint::Object)) > 0);
}

TEST_CASE("additional membranes meeting the parting surface are separate patches", "[membrane]") {
  const auto grid = test::make_grid(6, 2, 4);
  const auto& P = grid.volume.points;
  // Parting: z > 4.5 (above the hole); additional: the half-plane x = 3.5 below it, ending at
  // y = 3.5 inside the volume (an open membrane with a free boundary).
  auto rule = [&](std::uint32_t a, std::uint32_t b) {
    if ((P[a].z > 4.5) != (P[b].z > 4.5)) return 1;
    const bool below = P[a].z <= 4.5 && P[b].z <= 4.5;
    if (below && (P[a].x > 3.5) != (P[b].x > 3.5) && P[a].y < 3.5 && P[b].y < 3.5) return 2;
    return 0;
  };
  const auto cuts = test::cuts_from_edges(grid.volume, rule);
  auto s = extract_membranes(grid.volume, cuts);
  REQUIRE(s);
  CHECK(check_surface(grid.volume, cuts, *s, rule) > 0);
  std::set<std::uint32_t> parting, additional;
  for (std::size_t f = 0; f < s->faces.size(); ++f)
    (s->face_kind[f] == std::uint8_t(MembraneKind::Parting) ? parting : additional).insert(s->face_patch[f]);
  CHECK(!parting.empty());
  CHECK(!additional.empty());
  for (auto p : parting) CHECK(additional.count(p) == 0);
}

TEST_CASE("membrane extraction rejects inconsistent input", "[membrane]") {
  const auto grid = test::make_grid(2);
  EdgeCuts cuts;
  cuts.tet_edge_mask.assign(grid.volume.tets.size() - 1, 0);
  auto r = extract_membranes(grid.volume, cuts);
  REQUIRE_FALSE(r);
  CHECK(r.error().code == core::ErrorCode::InvalidArgument);

  cuts.tet_edge_mask.assign(grid.volume.tets.size(), 1);
  cuts.tet_edge_kind.assign(3, 0);
  CHECK_FALSE(extract_membranes(grid.volume, cuts));

  cuts.tet_edge_kind.clear();  // no kinds: everything is parting
  auto ok = extract_membranes(grid.volume, cuts);
  REQUIRE(ok);
  for (auto k : ok->face_kind) CHECK(k == std::uint8_t(MembraneKind::Parting));

  auto bad = grid.volume;
  bad.tets[0][2] = std::uint32_t(bad.points.size() + 5);
  auto r2 = extract_membranes(bad, cuts);
  REQUIRE_FALSE(r2);
  CHECK(r2.error().code == core::ErrorCode::InvalidArgument);

  core::CancelFlag cancel;
  cancel.cancel();
  const auto big = test::make_grid(24);
  EdgeCuts all;
  all.tet_edge_mask.assign(big.volume.tets.size(), 63);
  auto r3 = extract_membranes(big.volume, all, {}, &cancel);
  REQUIRE_FALSE(r3);
  CHECK(r3.error().code == core::ErrorCode::Cancelled);
}
