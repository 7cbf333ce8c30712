#include "medial_axis.hpp"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <functional>
#include <limits>
#include <numeric>
#include <queue>
#include <utility>

#include <boost/polygon/point_data.hpp>
#include <boost/polygon/segment_data.hpp>
#include <boost/polygon/voronoi.hpp>

namespace moldcell::fabrication {
namespace {

namespace bp = boost::polygon;
using core::Vec2;
using Diagram = bp::voronoi_diagram<double>;
using VEdge = Diagram::edge_type;
using VCell = Diagram::cell_type;

/// Units per mm of the coordinates fed to Boost: 0.1 µm, far below any print resolution. Coarser
/// than Clipper's 1 nm because Boost's multiprecision fallback, which thin walls trigger for most
/// of their circle events, costs less on smaller integers (−30 % time against 1 nm).
constexpr double kLocalUnitsPerMm = 1e4;
/// Largest coordinate span fed to Boost, in local units: 2^30, a factor 2 under int32 (107 m at
/// 0.1 µm; larger regions get coarser units).
constexpr double kMaxLocalSpan = 1073741824.0;
/// Pieces of axis along which the half thickness varies by more than this per unit length
/// (total variation over arc length) are corner bisectors, not walls (see the header). Along the
/// bisector of a corner of angle a it is sin(a / 2): corners under 74° are followed as tips.
constexpr double kMaxSlope = 0.6;
/// A free end at a Voronoi vertex is a tip (and extended) when the boundary straight ahead is at
/// most this many local widths away: 0.5 at a square end, 0.83 at the sharpest tip not followed
/// (74°, see kMaxSlope).
constexpr double kTipReach = 1.5;
/// The boundary is simplified to this fraction of the resolution before the Voronoi diagram: it
/// moves the axis by at most that much and the width by at most twice that.
constexpr double kSimplifyRel = 1.0;

Vec2 unit(const Vec2& v) {
  const double n = norm(v);
  return n > 0 ? v * (1.0 / n) : Vec2{};
}

double dist_point_segment(const Vec2& p, const Vec2& a, const Vec2& b) {
  const Vec2 ab = b - a;
  const double l2 = dot(ab, ab);
  const double t = l2 > 0 ? std::clamp(dot(p - a, ab) / l2, 0.0, 1.0) : 0.0;
  return norm(p - (a + ab * t));
}

double dist_point_line(const Vec2& p, const Vec2& a, const Vec2& b) {
  const double l = norm(b - a);
  return l > 0 ? std::abs(cross(b - a, p - a)) / l : norm(p - a);
}

/// Counter-clockwise angle from a to b in [0, 2π).
double ccw_angle(const Vec2& a, const Vec2& b) {
  double t = std::atan2(cross(a, b), dot(a, b));
  if (t < 0) t += 2 * M_PI;
  return t;
}

/// Boundary segment `index` of path `path`: from its vertex `index` to the next one. The region
/// lies on the left (Clipper orientation: outer contours CCW, holes CW).
struct Site {
  Vec2 a, b;
  int path = 0;
  int index = 0;
};

/// The boundary in local integer units: (X − min) / div.
struct Boundary {
  std::vector<std::vector<Vec2>> paths;
  std::vector<Site> sites;
  std::vector<bp::segment_data<int>> segments;
  cl::cInt min_x = 0, min_y = 0;
  double div = 1;

  double units_per_mm() const { return kScale / div; }
  Vec2 to_mm(const Vec2& p) const {
    return {(p.x * div + static_cast<double>(min_x)) / kScale,
            (p.y * div + static_cast<double>(min_y)) / kScale};
  }
};

/// Union with strictly simple output: no self-touching contours, so that no boundary vertex lies
/// inside another segment (Boost.Polygon requires segments that meet only at endpoints).
Paths strictly_simple_union(const Paths& a) {
  cl::Clipper c;
  c.StrictlySimple(true);
  c.AddPaths(a, cl::ptSubject, true);
  Paths out;
  c.Execute(cl::ctUnion, out, cl::pftNonZero, cl::pftNonZero);
  return out;
}

/// Douglas–Peucker on a closed path: every dropped vertex lies within tol of the result. Dense
/// boundaries (curves, tessellation noise) would otherwise cost Boost dearly: its circle events
/// between nearly parallel segments - the two sides of a thin wall, consecutive segments of a
/// curve - fall back to multiprecision arithmetic (several µs each).
Path simplify_closed(const Path& p, double tol) {
  const std::size_t n = p.size();
  if (n < 4 || tol <= 0) return p;
  auto dist2 = [](const cl::IntPoint& a, const cl::IntPoint& b) {
    const double dx = static_cast<double>(a.X - b.X), dy = static_cast<double>(a.Y - b.Y);
    return dx * dx + dy * dy;
  };
  std::size_t far = 0;
  for (std::size_t i = 1; i < n; ++i)
    if (dist2(p[i], p[0]) > dist2(p[far], p[0])) far = i;
  if (far == 0) return p;
  std::vector<char> keep(n, 0);
  keep[0] = keep[far] = 1;
  std::vector<std::pair<std::size_t, std::size_t>> stack{{0, far}, {far, n}};  // index n is vertex 0
  const double tol2 = tol * tol;
  while (!stack.empty()) {
    const auto [i, j] = stack.back();
    stack.pop_back();
    if (j <= i + 1) continue;
    const cl::IntPoint& a = p[i];
    const cl::IntPoint& b = p[j % n];
    const double ex = static_cast<double>(b.X - a.X), ey = static_cast<double>(b.Y - a.Y);
    const double l2 = ex * ex + ey * ey;
    double worst = -1;
    std::size_t at = i;
    for (std::size_t k = i + 1; k < j; ++k) {
      const double px = static_cast<double>(p[k].X - a.X), py = static_cast<double>(p[k].Y - a.Y);
      const double t = l2 > 0 ? std::clamp((px * ex + py * ey) / l2, 0.0, 1.0) : 0.0;
      const double dx = px - t * ex, dy = py - t * ey;
      const double d2 = dx * dx + dy * dy;
      if (d2 > worst) {
        worst = d2;
        at = k;
      }
    }
    if (worst > tol2) {
      keep[at] = 1;
      stack.push_back({i, at});
      stack.push_back({at, j});
    }
  }
  Path out;
  for (std::size_t i = 0; i < n; ++i)
    if (keep[i]) out.push_back(p[i]);
  return out;
}

/// The boundary of `area`, simplified to tol_units, in local units and cleaned for Boost.
Boundary make_boundary(const Paths& area, double tol_units) {
  Boundary bd;
  cl::cInt min_x = std::numeric_limits<cl::cInt>::max(), min_y = min_x;
  cl::cInt max_x = std::numeric_limits<cl::cInt>::min(), max_y = max_x;
  for (const Path& p : area)
    for (const cl::IntPoint& q : p) {
      min_x = std::min(min_x, q.X);
      min_y = std::min(min_y, q.Y);
      max_x = std::max(max_x, q.X);
      max_y = std::max(max_y, q.Y);
    }
  if (min_x > max_x) return bd;
  bd.min_x = min_x;
  bd.min_y = min_y;
  const double span = static_cast<double>(std::max(max_x - min_x, max_y - min_y));
  bd.div = std::max(kScale / kLocalUnitsPerMm, std::ceil(span / kMaxLocalSpan));
  // Simplify, move to local units, and union there, so that what Boost gets is free of
  // intersections after the rounding.
  Paths local;
  local.reserve(area.size());
  for (const Path& p : area) {
    Path q;
    for (const cl::IntPoint& v : simplify_closed(p, tol_units)) {
      const cl::IntPoint l{std::llround(static_cast<double>(v.X - min_x) / bd.div),
                           std::llround(static_cast<double>(v.Y - min_y) / bd.div)};
      if (q.empty() || !(q.back() == l)) q.push_back(l);
    }
    local.push_back(std::move(q));
  }
  for (const Path& q : strictly_simple_union(local)) {
    if (q.size() < 3) continue;
    const int pi = static_cast<int>(bd.paths.size());
    std::vector<Vec2> dp;
    dp.reserve(q.size());
    for (const cl::IntPoint& v : q) dp.push_back({static_cast<double>(v.X), static_cast<double>(v.Y)});
    for (std::size_t j = 0; j < q.size(); ++j) {
      const std::size_t k = (j + 1) % q.size();
      bd.segments.emplace_back(bp::point_data<int>(static_cast<int>(q[j].X), static_cast<int>(q[j].Y)),
                               bp::point_data<int>(static_cast<int>(q[k].X), static_cast<int>(q[k].Y)));
      bd.sites.push_back({dp[j], dp[k], pi, static_cast<int>(j)});
    }
    bd.paths.push_back(std::move(dp));
  }
  return bd;
}

/// The polygon vertex a point cell stands for, as (path, vertex index).
std::pair<int, int> point_vertex(const Boundary& bd, const VCell& c) {
  const Site& s = bd.sites[c.source_index()];
  if (c.source_category() == bp::SOURCE_CATEGORY_SEGMENT_START_POINT) return {s.path, s.index};
  const int n = static_cast<int>(bd.paths[s.path].size());
  return {s.path, (s.index + 1) % n};
}

Vec2 point_of(const Boundary& bd, const VCell& c) {
  const auto [p, i] = point_vertex(bd, c);
  return bd.paths[p][i];
}

/// Whether x, whose nearest boundary feature is the vertex of point cell c, lies inside: x − v
/// points into the interior wedge at v (from the outgoing edge counter-clockwise to the incoming).
bool inside_of_vertex(const Boundary& bd, const VCell& c, const Vec2& x) {
  const auto [p, i] = point_vertex(bd, c);
  const auto& path = bd.paths[p];
  const int n = static_cast<int>(path.size());
  const Vec2 v = path[i];
  const Vec2 a = path[(i + 1) % n] - v;
  const Vec2 b = path[(i + n - 1) % n] - v;
  return ccw_angle(a, x - v) < ccw_angle(a, b);
}

/// Parabola of the points equidistant from a focus and the line of a segment, in the segment's
/// frame (x along it, y towards the focus).
struct Parabola {
  Vec2 origin, u, n;
  double fx = 0, fy = 0;

  double local_x(const Vec2& p) const { return dot(p - origin, u); }
  Vec2 at(double x) const {
    const double y = ((x - fx) * (x - fx) + fy * fy) / (2 * fy);
    return origin + u * x + n * y;
  }
};

/// Appends the points of the parabola after pa up to pb, subdivided until the chord error is
/// at most tol (for a parabola the farthest point from a chord is at the middle abscissa).
void subdivide(const Parabola& par, double xa, double xb, const Vec2& pa, const Vec2& pb, double tol,
               int depth, std::vector<Vec2>& out) {
  const double xm = 0.5 * (xa + xb);
  const Vec2 pm = par.at(xm);
  if (depth >= 18 || dist_point_line(pm, pa, pb) <= tol) {
    out.push_back(pb);
    return;
  }
  subdivide(par, xa, xm, pa, pm, tol, depth + 1, out);
  subdivide(par, xm, xb, pm, pb, tol, depth + 1, out);
}

enum class NodeKind : std::uint8_t { Voronoi, MinCut, MaxCut };

struct GEdge {
  int a = 0, b = 0;
  std::vector<Vec2> pts;
  std::vector<double> d;  ///< distance to the boundary at pts (local units)
  double length = 0;
  bool alive = true;
};

struct Graph {
  std::vector<NodeKind> kind;
  std::vector<std::vector<int>> inc;
  std::vector<int> deg;
  std::vector<GEdge> edges;

  int add_node(NodeKind k) {
    kind.push_back(k);
    inc.emplace_back();
    deg.push_back(0);
    return static_cast<int>(kind.size()) - 1;
  }
  void add_edge(GEdge e) {
    const int id = static_cast<int>(edges.size());
    inc[e.a].push_back(id);
    inc[e.b].push_back(id);
    ++deg[e.a];
    ++deg[e.b];
    edges.push_back(std::move(e));
  }
  void remove_edge(int id) {
    GEdge& e = edges[id];
    if (!e.alive) return;
    e.alive = false;
    --deg[e.a];
    --deg[e.b];
  }
  int other(int e, int node) const { return edges[e].a == node ? edges[e].b : edges[e].a; }
  /// An alive edge at `node` other than `except` (−1 if none).
  int next_edge(int node, int except) const {
    for (int e : inc[node])
      if (e != except && edges[e].alive) return e;
    return -1;
  }
};

struct Limits {
  double dmin = 0, dmax = 0;  ///< half widths, local units
  double res = 0;             ///< resolution, local units
};

/// Splits one Voronoi edge (points pts from node n0 to node n1, distances d) into the pieces
/// where dmin ≤ d ≤ dmax, drops those that are corner bisectors (too steep), adds the rest.
void add_pieces(const std::vector<Vec2>& pts, const std::vector<double>& d, int n0, int n1,
                const std::function<double(const Vec2&)>& dist, const Limits& lim, Graph& g) {
  auto in = [&](double x) { return x >= lim.dmin && x <= lim.dmax; };
  // Where the distance crosses thr between a and b (d monotonic there: the minima are samples).
  auto crossing = [&](const Vec2& a, const Vec2& b, double da, double thr) {
    double lo = 0, hi = 1;
    const bool rising = da < thr;
    for (int it = 0; it < 40; ++it) {
      const double mid = 0.5 * (lo + hi);
      if ((dist(a + (b - a) * mid) < thr) == rising)
        lo = mid;
      else
        hi = mid;
    }
    return a + (b - a) * (0.5 * (lo + hi));
  };
  GEdge cur;
  bool open = false;
  auto finish = [&](int end_node) {
    open = false;
    if (cur.pts.size() < 2) return;
    double len = 0, tv = 0;
    for (std::size_t i = 1; i < cur.pts.size(); ++i) {
      len += norm(cur.pts[i] - cur.pts[i - 1]);
      tv += std::abs(cur.d[i] - cur.d[i - 1]);
    }
    const bool cut_end = g.kind[cur.a] != NodeKind::Voronoi || g.kind[end_node] != NodeKind::Voronoi;
    if (len < 1e-3 && cut_end) return;
    if (len >= 1e-3 && tv > kMaxSlope * len) return;
    cur.b = end_node;
    cur.length = len;
    g.add_edge(std::move(cur));
  };
  auto start = [&](int node, const Vec2& p, double dd) {
    cur = GEdge{};
    cur.a = node;
    cur.pts.push_back(p);
    cur.d.push_back(dd);
    open = true;
  };
  auto cut_node = [&](double thr) {
    return g.add_node(thr == lim.dmax ? NodeKind::MaxCut : NodeKind::MinCut);
  };
  if (in(d[0])) start(n0, pts[0], d[0]);
  for (std::size_t i = 0; i + 1 < pts.size(); ++i) {
    const double da = d[i], db = d[i + 1];
    const bool ia = in(da), ib = in(db);
    if (ia && ib) {
      cur.pts.push_back(pts[i + 1]);
      cur.d.push_back(db);
      continue;
    }
    if (ia) {  // leaving the range
      const double thr = db > lim.dmax ? lim.dmax : lim.dmin;
      cur.pts.push_back(crossing(pts[i], pts[i + 1], da, thr));
      cur.d.push_back(thr);
      finish(cut_node(thr));
      continue;
    }
    const bool a_low = da < lim.dmin, b_low = db < lim.dmin;
    if (ib) {  // entering the range
      const double thr = a_low ? lim.dmin : lim.dmax;
      start(cut_node(thr), crossing(pts[i], pts[i + 1], da, thr), thr);
      cur.pts.push_back(pts[i + 1]);
      cur.d.push_back(db);
      continue;
    }
    if (a_low != b_low) {  // across the whole range within one step
      const double t_in = a_low ? lim.dmin : lim.dmax, t_out = a_low ? lim.dmax : lim.dmin;
      start(cut_node(t_in), crossing(pts[i], pts[i + 1], da, t_in), t_in);
      cur.pts.push_back(crossing(pts[i], pts[i + 1], da, t_out));
      cur.d.push_back(t_out);
      finish(cut_node(t_out));
    }
  }
  if (open) finish(n1);
}

/// Builds the graph of the kept medial-axis pieces from the Voronoi diagram.
Graph build_graph(const Boundary& bd, const Diagram& vd, const Limits& lim) {
  Graph g;
  g.kind.assign(vd.num_vertices(), NodeKind::Voronoi);
  g.inc.resize(vd.num_vertices());
  g.deg.assign(vd.num_vertices(), 0);
  const auto* v_base = vd.vertices().data();
  std::vector<Vec2> pts;
  std::vector<double> d;
  for (const VEdge& e : vd.edges()) {
    if (!e.is_primary() || !e.is_finite() || e.twin() < &e) continue;
    const VCell& c1 = *e.cell();
    const VCell& c2 = *e.twin()->cell();
    const Vec2 v0{e.vertex0()->x(), e.vertex0()->y()};
    const Vec2 v1{e.vertex1()->x(), e.vertex1()->y()};
    const VCell* pc = c1.contains_point() ? &c1 : (c2.contains_point() ? &c2 : nullptr);
    const VCell* sc = c1.contains_segment() ? &c1 : (c2.contains_segment() ? &c2 : nullptr);
    const Vec2 focus = pc ? point_of(bd, *pc) : Vec2{};
    const Site* seg = sc ? &bd.sites[sc->source_index()] : nullptr;
    std::function<double(const Vec2&)> dist;
    if (pc)
      dist = [focus](const Vec2& x) { return norm(x - focus); };
    else
      dist = [seg](const Vec2& x) { return dist_point_segment(x, seg->a, seg->b); };

    pts.clear();
    pts.push_back(v0);
    Vec2 probe;  // a point of the edge off the boundary, to tell inside from outside
    bool curved = e.is_curved() && pc && seg;
    Parabola par;
    if (curved) {
      par.origin = seg->a;
      par.u = unit(seg->b - seg->a);
      par.n = Vec2{-par.u.y, par.u.x};
      par.fx = par.local_x(focus);
      par.fy = dot(focus - par.origin, par.n);
      if (par.fy < 0) {
        par.n = par.n * -1.0;
        par.fy = -par.fy;
      }
      curved = par.fy > 1e-6;
    }
    if (curved) {
      const double x0 = par.local_x(v0), x1 = par.local_x(v1);
      probe = par.at(0.5 * (x0 + x1));
      // Split at the apex (the point nearest the focus), where the distance is smallest.
      if ((par.fx - x0) * (x1 - par.fx) > 0) {
        const Vec2 apex = par.at(par.fx);
        subdivide(par, x0, par.fx, v0, apex, lim.res, 0, pts);
        subdivide(par, par.fx, x1, apex, v1, lim.res, 0, pts);
      } else {
        subdivide(par, x0, x1, v0, v1, lim.res, 0, pts);
      }
      pts.back() = v1;
    } else {
      probe = (v0 + v1) * 0.5;
      if (pc) {  // the distance to a point is smallest at the foot of the perpendicular
        const Vec2 dv = v1 - v0;
        const double l2 = dot(dv, dv);
        const double t = l2 > 0 ? dot(focus - v0, dv) / l2 : 0.0;
        if (t > 1e-9 && t < 1 - 1e-9) pts.push_back(v0 + dv * t);
      }
      pts.push_back(v1);
    }
    const bool inside = seg ? cross(seg->b - seg->a, probe - seg->a) > 0 : inside_of_vertex(bd, c1, probe);
    if (!inside) continue;
    d.resize(pts.size());
    for (std::size_t i = 0; i < pts.size(); ++i) d[i] = dist(pts[i]);
    const int n0 = static_cast<int>(e.vertex0() - v_base), n1 = static_cast<int>(e.vertex1() - v_base);
    add_pieces(pts, d, n0, n1, dist, lim, g);
  }
  return g;
}

/// Walks from a free end through degree-2 nodes to the first other node; returns that node, the
/// length and the edges walked.
int walk_branch(const Graph& g, int leaf, double& length, std::vector<int>* edges) {
  length = 0;
  int node = leaf, prev = -1;
  while (true) {
    const int e = g.next_edge(node, prev);
    if (e < 0) return node;
    length += g.edges[e].length;
    if (edges) edges->push_back(e);
    node = g.other(e, node);
    prev = e;
    if (g.deg[node] != 2 || node == leaf) return node;
  }
}

/// Removes spurs: branches from a free end (not a max-width cut, which is where the wall merely
/// gets thick) to a junction, shorter than min_len; shortest first, as removing one can merge
/// the junction's other two branches into one.
void prune_spurs(Graph& g, double min_len) {
  using Item = std::pair<double, int>;
  std::priority_queue<Item, std::vector<Item>, std::greater<Item>> queue;
  auto consider = [&](int n) {
    if (g.deg[n] != 1 || g.kind[n] == NodeKind::MaxCut) return;
    double len = 0;
    const int end = walk_branch(g, n, len, nullptr);
    if (g.deg[end] >= 3 && len < min_len) queue.push({len, n});
  };
  for (int n = 0; n < static_cast<int>(g.kind.size()); ++n) consider(n);
  std::vector<int> walked;
  while (!queue.empty()) {
    const auto [len0, n] = queue.top();
    queue.pop();
    if (g.deg[n] != 1) continue;
    double len = 0;
    walked.clear();
    const int end = walk_branch(g, n, len, &walked);
    if (g.deg[end] < 3 || len >= min_len) continue;
    if (len > len0 + 1e-9) {  // grew since queued: requeue in its place
      queue.push({len, n});
      continue;
    }
    for (int e : walked) g.remove_edge(e);
    consider(end);
  }
}

/// A maximal path between nodes of degree ≠ 2 (or a cycle), as oriented graph edges.
struct Branch {
  std::vector<std::pair<int, bool>> edges;  ///< (edge, traversed a → b)
  int from = -1, to = -1;
  double length = 0;
};

struct Chain {
  std::vector<Vec2> pts;
  std::vector<double> d;
  bool closed = false;
  int end_node[2] = {-1, -1};  ///< graph nodes at the ends (−1 for a loop)
};

void append_edge(const GEdge& e, bool forward, Chain& c) {
  const std::size_t n = e.pts.size();
  for (std::size_t k = 0; k < n; ++k) {
    const std::size_t i = forward ? k : n - 1 - k;
    if (!c.pts.empty() && k == 0) continue;  // the joint, already there
    c.pts.push_back(e.pts[i]);
    c.d.push_back(e.d[i]);
  }
}

int find(std::vector<int>& parent, int x) {
  while (parent[x] != x) x = parent[x] = parent[parent[x]];
  return x;
}

/// Splits the graph into branches and joins them into chains: at every junction the two
/// longest chains through it continue into each other, the others end there.
std::vector<Chain> make_chains(const Graph& g) {
  std::vector<Branch> branches;
  std::vector<char> used(g.edges.size(), 0);
  auto trace = [&](int start, int first_edge) {
    Branch b;
    b.from = start;
    int node = start, e = first_edge;
    while (true) {
      used[e] = 1;
      const bool fwd = g.edges[e].a == node;
      b.edges.push_back({e, fwd});
      b.length += g.edges[e].length;
      node = g.other(e, node);
      if (g.deg[node] != 2 || node == start) break;
      e = g.next_edge(node, e);
      if (e < 0 || used[e]) break;
    }
    b.to = node;
    branches.push_back(std::move(b));
  };
  const int num_nodes = static_cast<int>(g.kind.size());
  for (int n = 0; n < num_nodes; ++n) {
    if (g.deg[n] == 2 || g.deg[n] == 0) continue;
    for (int e : g.inc[n])
      if (g.edges[e].alive && !used[e]) trace(n, e);
  }
  const std::size_t open_branches = branches.size();
  for (std::size_t e = 0; e < g.edges.size(); ++e)  // what is left are cycles of degree-2 nodes
    if (g.edges[e].alive && !used[e]) trace(g.edges[e].a, static_cast<int>(e));

  // Branch ends 2b (at from) and 2b + 1 (at to); link[end] = the end it continues into.
  const int nb = static_cast<int>(open_branches);
  std::vector<int> link(2 * nb, -1);
  std::vector<int> parent(nb);
  std::iota(parent.begin(), parent.end(), 0);
  std::vector<double> chain_len(nb);
  for (int b = 0; b < nb; ++b) chain_len[b] = branches[b].length;
  std::vector<std::vector<int>> ends_at(num_nodes);
  for (int b = 0; b < nb; ++b) {
    ends_at[branches[b].from].push_back(2 * b);
    ends_at[branches[b].to].push_back(2 * b + 1);
  }
  std::vector<int> junctions;
  for (int n = 0; n < num_nodes; ++n)
    if (g.deg[n] >= 3) junctions.push_back(n);
  auto longest_at = [&](int n) {
    double m = 0;
    for (int end : ends_at[n]) m = std::max(m, branches[end / 2].length);
    return m;
  };
  std::sort(junctions.begin(), junctions.end(), [&](int a, int b) { return longest_at(a) > longest_at(b); });
  for (int n : junctions) {
    std::vector<int>& ends = ends_at[n];
    std::sort(ends.begin(), ends.end(),
              [&](int a, int b) { return chain_len[find(parent, a / 2)] > chain_len[find(parent, b / 2)]; });
    if (ends.size() < 2) continue;
    const int x = ends[0], y = ends[1];
    link[x] = y;
    link[y] = x;
    const int rx = find(parent, x / 2), ry = find(parent, y / 2);
    if (rx != ry) {
      parent[ry] = rx;
      chain_len[rx] += chain_len[ry];
    }
  }

  std::vector<Chain> chains;
  std::vector<char> done(branches.size(), 0);
  auto emit = [&](int first_end) {  // first_end: the end of the branch the chain starts at
    Chain c;
    int end = first_end;
    c.end_node[0] = (end % 2 == 0) ? branches[end / 2].from : branches[end / 2].to;
    while (true) {
      const int b = end / 2;
      if (done[b]) {  // came back to the start: a loop
        c.closed = true;
        break;
      }
      done[b] = 1;
      const Branch& br = branches[b];
      const bool fwd = end % 2 == 0;
      for (std::size_t k = 0; k < br.edges.size(); ++k) {
        const auto& [e, dir] = fwd ? br.edges[k] : br.edges[br.edges.size() - 1 - k];
        append_edge(g.edges[e], fwd ? dir : !dir, c);
      }
      const int exit = end ^ 1;
      c.end_node[1] = fwd ? br.to : br.from;
      if (link[exit] < 0) break;
      end = link[exit];
    }
    if (c.closed) {
      c.end_node[0] = c.end_node[1] = -1;
      if (c.pts.size() > 1 && norm(c.pts.back() - c.pts.front()) < 1e-6) {
        c.pts.pop_back();
        c.d.pop_back();
      }
    }
    chains.push_back(std::move(c));
  };
  for (int b = 0; b < nb; ++b) {
    if (done[b]) continue;
    if (link[2 * b] < 0)
      emit(2 * b);
    else if (link[2 * b + 1] < 0)
      emit(2 * b + 1);
  }
  for (int b = 0; b < nb; ++b)  // linked all round: loops through junctions
    if (!done[b]) emit(2 * b);
  for (std::size_t b = open_branches; b < branches.size(); ++b) {  // plain cycles
    Chain c;
    for (const auto& [e, dir] : branches[b].edges) append_edge(g.edges[e], dir, c);
    if (c.pts.size() > 1 && norm(c.pts.back() - c.pts.front()) < 1e-6) {
      c.pts.pop_back();
      c.d.pop_back();
    }
    c.closed = true;
    chains.push_back(std::move(c));
  }
  return chains;
}

/// Distance along the ray from p in direction u (unit) to the first boundary crossing, or ∞.
double ray_to_boundary(const Boundary& bd, const Vec2& p, const Vec2& u) {
  double best = std::numeric_limits<double>::infinity();
  for (const Site& s : bd.sites) {
    const Vec2 e = s.b - s.a;
    const double den = cross(u, e);
    if (std::abs(den) < 1e-12) continue;
    const Vec2 w = s.a - p;
    const double t = cross(w, e) / den;  // along the ray
    const double r = cross(w, u) / den;  // along the segment
    if (t > 1e-9 && r >= 0 && r <= 1) best = std::min(best, t);
  }
  return best;
}

/// Extends the back end of c along its last stretch of axis to half the local width short of
/// the boundary, when that end is a narrow tip.
void extend_back(const Boundary& bd, const Graph& g, int node, const Limits& lim, double max_ext, Chain& c) {
  if (node < 0 || g.deg[node] != 1 || g.kind[node] == NodeKind::MaxCut || c.pts.size() < 2) return;
  const Vec2 end = c.pts.back();
  const double w = 2 * c.d.back();
  // Direction of the last stretch about one width long (the last segment alone may be tiny).
  Vec2 back = c.pts[c.pts.size() - 2];
  for (std::size_t i = c.pts.size() - 1; i-- > 0;) {
    back = c.pts[i];
    if (norm(end - back) >= std::max(w, 4 * lim.res)) break;
  }
  const Vec2 u = unit(end - back);
  if (norm(u) == 0) return;
  const double reach = ray_to_boundary(bd, end, u);
  if (!std::isfinite(reach)) return;
  if (g.kind[node] == NodeKind::Voronoi && reach > kTipReach * w) return;
  const double ext = std::min(reach - 0.5 * w, max_ext);
  if (ext <= 0.25 * lim.res) return;
  // Only into a narrowing tip: not through a neck thinner than min_width into a wider part.
  const Vec2 tip = end + u * ext;
  for (const Site& s : bd.sites)
    if (dist_point_segment(tip, s.a, s.b) < 0.5 * w + lim.res) {
      c.pts.push_back(tip);
      c.d.push_back(c.d.back());
      return;
    }
}

double chain_length(const Chain& c) {
  double s = 0;
  for (std::size_t i = 1; i < c.pts.size(); ++i) s += norm(c.pts[i] - c.pts[i - 1]);
  if (c.closed && c.pts.size() > 2) s += norm(c.pts.front() - c.pts.back());
  return s;
}

/// Douglas–Peucker on position and distance together: keeps a point when dropping it would move
/// the line or change the interpolated width by more than tol.
void simplify_chain(Chain& c, double tol) {
  const std::size_t n = c.pts.size();
  if (n < 3) return;
  std::vector<char> keep(n, 0);
  keep[0] = keep[n - 1] = 1;
  std::vector<std::pair<std::size_t, std::size_t>> stack{{0, n - 1}};
  while (!stack.empty()) {
    const auto [i, j] = stack.back();
    stack.pop_back();
    if (j <= i + 1) continue;
    const Vec2 a = c.pts[i], b = c.pts[j];
    const Vec2 ab = b - a;
    const double l2 = dot(ab, ab);
    double worst = -1;
    std::size_t at = i;
    for (std::size_t k = i + 1; k < j; ++k) {
      const double t = l2 > 0 ? std::clamp(dot(c.pts[k] - a, ab) / l2, 0.0, 1.0) : 0.0;
      const double err =
          std::max(norm(c.pts[k] - (a + ab * t)), 2 * std::abs(c.d[k] - (c.d[i] + (c.d[j] - c.d[i]) * t)));
      if (err > worst) {
        worst = err;
        at = k;
      }
    }
    if (worst > tol) {
      keep[at] = 1;
      stack.push_back({i, at});
      stack.push_back({at, j});
    }
  }
  std::size_t w = 0;
  for (std::size_t k = 0; k < n; ++k)
    if (keep[k]) {
      c.pts[w] = c.pts[k];
      c.d[w] = c.d[k];
      ++w;
    }
  c.pts.resize(w);
  c.d.resize(w);
}

}  // namespace

double length_mm(const ThickPolyline& line) {
  double s = length_mm(line.points);
  if (line.closed && line.points.size() > 2) s += norm(line.points.front() - line.points.back());
  return s;
}

std::vector<ThickPolyline> medial_axis(const Paths& area, const MedialAxisParams& params) {
  std::vector<ThickPolyline> out;
  if (area.empty() || !(params.max_width_mm > 0) || params.max_width_mm < params.min_width_mm) return out;
  const Boundary bd = make_boundary(area, kSimplifyRel * std::max(params.resolution_mm, 1e-6) * kScale);
  if (bd.segments.empty()) return out;

  Diagram vd;
  bp::construct_voronoi(bd.segments.begin(), bd.segments.end(), &vd);

  const double upm = bd.units_per_mm();
  Limits lim;
  lim.dmin = std::max(0.0, 0.5 * params.min_width_mm * upm);
  lim.dmax = 0.5 * params.max_width_mm * upm;
  lim.res = std::max(params.resolution_mm, 1e-6) * upm;
  const double min_len = params.min_length_mm * upm;

  Graph g = build_graph(bd, vd, lim);
  prune_spurs(g, min_len);
  std::vector<Chain> chains = make_chains(g);

  for (Chain& c : chains) {
    if (!c.closed) {
      extend_back(bd, g, c.end_node[1], lim, params.max_width_mm * upm, c);
      std::reverse(c.pts.begin(), c.pts.end());
      std::reverse(c.d.begin(), c.d.end());
      extend_back(bd, g, c.end_node[0], lim, params.max_width_mm * upm, c);
    }
    // Isolated pieces, and the short links left between two junctions, are not worth printing.
    if (chain_length(c) < min_len) continue;
    simplify_chain(c, lim.res);
    ThickPolyline t;
    t.closed = c.closed;
    t.points.reserve(c.pts.size());
    t.width_mm.reserve(c.pts.size());
    for (std::size_t i = 0; i < c.pts.size(); ++i) {
      t.points.push_back(bd.to_mm(c.pts[i]));
      t.width_mm.push_back(std::clamp(2 * c.d[i] / upm, params.min_width_mm, params.max_width_mm));
    }
    out.push_back(std::move(t));
  }
  return out;
}

}  // namespace moldcell::fabrication
