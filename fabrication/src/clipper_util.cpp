#include "clipper_util.hpp"

#include <cmath>

namespace moldcell::fabrication {
namespace {

Paths run(cl::ClipType type, const Paths& subject, const Paths& clip) {
  cl::Clipper c;
  c.AddPaths(subject, cl::ptSubject, true);
  if (!clip.empty()) c.AddPaths(clip, cl::ptClip, true);
  Paths out;
  c.Execute(type, out, cl::pftNonZero, cl::pftNonZero);
  return out;
}

void collect_islands(const cl::PolyNode& node, std::vector<Paths>& out) {
  for (const cl::PolyNode* child : node.Childs) {
    // child is an outer contour; its children are holes, whose children are outers again.
    Paths island{child->Contour};
    for (const cl::PolyNode* hole : child->Childs) {
      island.push_back(hole->Contour);
      collect_islands(*hole, out);
    }
    out.push_back(std::move(island));
  }
}

}  // namespace

Polyline to_polyline(const Path& path) {
  Polyline out;
  out.reserve(path.size());
  for (const auto& p : path) out.push_back(to_vec(p));
  return out;
}

Path to_path(const Polyline& line) {
  Path out;
  out.reserve(line.size());
  for (const auto& p : line) out.push_back(to_point(p));
  return out;
}

Paths union_(const Paths& a) {
  return run(cl::ctUnion, a, {});
}
Paths union_(const Paths& a, const Paths& b) {
  return run(cl::ctUnion, a, b);
}
Paths difference(const Paths& a, const Paths& b) {
  if (a.empty()) return {};
  if (b.empty()) return a;
  return run(cl::ctDifference, a, b);
}
Paths intersection(const Paths& a, const Paths& b) {
  if (a.empty() || b.empty()) return {};
  return run(cl::ctIntersection, a, b);
}

Paths offset(const Paths& a, double delta_mm, bool round) {
  if (a.empty()) return {};
  cl::ClipperOffset o(3.0, 0.005 * kScale);
  o.AddPaths(a, round ? cl::jtRound : cl::jtMiter, cl::etClosedPolygon);
  Paths out;
  o.Execute(out, delta_mm * kScale);
  return out;
}

Paths opening(const Paths& a, double r_mm) {
  return offset(offset(a, -r_mm), r_mm);
}
Paths closing(const Paths& a, double r_mm) {
  return offset(offset(a, r_mm), -r_mm);
}

double area_mm2(const Path& a) {
  return cl::Area(a) / (kScale * kScale);
}
double area_mm2(const Paths& a) {
  double s = 0;
  for (const auto& p : a) s += area_mm2(p);
  return s;
}

double perimeter_mm(const Path& a) {
  double s = 0;
  for (std::size_t i = 0; i < a.size(); ++i) {
    const auto& p = a[i];
    const auto& q = a[(i + 1) % a.size()];
    s += std::hypot(to_mm(q.X - p.X), to_mm(q.Y - p.Y));
  }
  return s;
}

double length_mm(const Polyline& line) {
  double s = 0;
  for (std::size_t i = 1; i < line.size(); ++i) s += norm(line[i] - line[i - 1]);
  return s;
}

Paths simplify(const Paths& a, double tol_mm) {
  Paths out;
  cl::CleanPolygons(a, out, tol_mm * kScale * 1.4142);
  std::erase_if(out, [](const Path& p) { return p.size() < 3; });
  return out;
}

Polyline simplify_polyline(const Polyline& line, double tol_mm, bool closed) {
  const std::size_t n = line.size();
  if (n < 3 || tol_mm <= 0) return line;
  // A loop is split at its first point and at the point farthest from it.
  std::vector<char> keep(n + (closed ? 1 : 0), 0);
  auto at = [&](std::size_t i) { return line[i % n]; };
  const std::size_t last = closed ? n : n - 1;
  keep[0] = keep[last] = 1;
  std::vector<std::pair<std::size_t, std::size_t>> stack;
  if (closed) {
    std::size_t far = 1;
    double far_d = -1;
    for (std::size_t i = 1; i < n; ++i) {
      const double d = norm(line[i] - line[0]);
      if (d > far_d) far_d = d, far = i;
    }
    keep[far] = 1;
    stack.emplace_back(0, far);
    stack.emplace_back(far, last);
  } else {
    stack.emplace_back(0, last);
  }
  const double tol2 = tol_mm * tol_mm;
  while (!stack.empty()) {
    const auto [a, b] = stack.back();
    stack.pop_back();
    if (b <= a + 1) continue;
    const core::Vec2 p = at(a), q = at(b), d = q - p;
    const double len2 = dot(d, d);
    std::size_t worst = a;
    double worst_d2 = tol2;
    for (std::size_t i = a + 1; i < b; ++i) {
      const core::Vec2 v = at(i) - p;
      const double c = cross(d, v);
      const double d2 = len2 > 0 ? c * c / len2 : dot(v, v);
      if (d2 > worst_d2) worst_d2 = d2, worst = i;
    }
    if (worst != a) {
      keep[worst] = 1;
      stack.emplace_back(a, worst);
      stack.emplace_back(worst, b);
    }
  }
  Polyline out;
  for (std::size_t i = 0; i < n; ++i)
    if (keep[i]) out.push_back(line[i]);
  if (!closed && out.back() != line.back()) out.push_back(line.back());
  return out;
}

std::vector<Polyline> clip_lines(const std::vector<Polyline>& lines, const Paths& area) {
  if (lines.empty() || area.empty()) return {};
  cl::Clipper c;
  for (const auto& l : lines)
    if (l.size() >= 2) c.AddPath(to_path(l), cl::ptSubject, false);
  c.AddPaths(area, cl::ptClip, true);
  cl::PolyTree tree;
  c.Execute(cl::ctIntersection, tree, cl::pftNonZero, cl::pftNonZero);
  Paths open;
  cl::OpenPathsFromPolyTree(tree, open);
  std::vector<Polyline> out;
  out.reserve(open.size());
  for (const auto& p : open)
    if (p.size() >= 2) out.push_back(to_polyline(p));
  return out;
}

std::vector<Paths> islands(const Paths& a) {
  if (a.empty()) return {};
  cl::Clipper c;
  c.AddPaths(a, cl::ptSubject, true);
  cl::PolyTree tree;
  c.Execute(cl::ctUnion, tree, cl::pftNonZero, cl::pftNonZero);
  std::vector<Paths> out;
  collect_islands(tree, out);
  return out;
}

bool contains(const Paths& area, const core::Vec2& p) {
  const auto q = to_point(p);
  int winding = 0;
  for (const auto& path : area) {
    const int r = cl::PointInPolygon(q, path);
    if (r == -1) return true;
    if (r == 1) winding += cl::Orientation(path) ? 1 : -1;
  }
  return winding != 0;
}

}  // namespace moldcell::fabrication
