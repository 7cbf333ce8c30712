// bench_validate_shells [SHELLS] [RUNS]: how long validation takes on a model of many shells, every
// one of them checked for nesting (one ray per shell against an AABB tree of the closed shells).
// The model: SHELLS − 2 UV spheres (r = 1 mm, 80 triangles) on a 3 mm grid, a small sphere nested
// inside one of them and an inward-facing one (a sealed void) inside another. Prints the median
// wall time of validate() with and without the exact self-intersection test over RUNS runs.

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <string>
#include <vector>

#include <fmt/format.h>

#include <moldcell/core/validate.hpp>

using namespace moldcell;

namespace {

core::Mesh uv_sphere(double r, core::Vec3 c, bool inward) {
  constexpr int segments = 8, rings = 6;
  core::Mesh m;
  m.vertices.push_back(c + core::Vec3{0, 0, r});
  for (int i = 1; i < rings; ++i)
    for (int j = 0; j < segments; ++j) {
      const double theta = M_PI * i / rings, phi = 2 * M_PI * j / segments;
      m.vertices.push_back(c + core::Vec3{r * std::sin(theta) * std::cos(phi),
                                          r * std::sin(theta) * std::sin(phi), r * std::cos(theta)});
    }
  m.vertices.push_back(c + core::Vec3{0, 0, -r});
  const auto south = static_cast<std::uint32_t>(m.vertices.size() - 1);
  auto at = [&](int i, int j) { return static_cast<std::uint32_t>(1 + (i - 1) * segments + (j % segments)); };
  for (int j = 0; j < segments; ++j) m.triangles.push_back({0, at(1, j), at(1, j + 1)});
  for (int i = 1; i + 1 < rings; ++i)
    for (int j = 0; j < segments; ++j) {
      m.triangles.push_back({at(i, j), at(i + 1, j), at(i + 1, j + 1)});
      m.triangles.push_back({at(i, j), at(i + 1, j + 1), at(i, j + 1)});
    }
  for (int j = 0; j < segments; ++j) m.triangles.push_back({south, at(rings - 1, j + 1), at(rings - 1, j)});
  if (inward)
    for (auto& t : m.triangles) std::swap(t[1], t[2]);
  return m;
}

core::Vec3 grid(int k, int side) {
  return {3.0 * (k % side), 3.0 * ((k / side) % side), 3.0 * (k / (side * side))};
}

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v[v.size() / 2];
}

}  // namespace

int main(int argc, char** argv) {
  const int shells = argc > 1 ? std::max(3, std::atoi(argv[1])) : 10000;
  const int runs = argc > 2 ? std::max(1, std::atoi(argv[2])) : 5;
  const int outer = shells - 2;
  const int side = static_cast<int>(std::ceil(std::cbrt(outer)));
  core::Mesh m;
  for (int k = 0; k < outer; ++k) core::append(m, uv_sphere(1, grid(k, side), false));
  core::append(m, uv_sphere(0.3, grid(outer / 3, side), false));
  core::append(m, uv_sphere(0.3, grid(2 * outer / 3, side), true));

  for (const bool exact : {false, true}) {
    core::ValidateParams p;
    p.check_self_intersections = exact;
    std::vector<double> times;
    core::MeshReport last;
    for (int r = 0; r < runs; ++r) {
      const auto t0 = std::chrono::steady_clock::now();
      auto report = core::validate(m, p);
      times.push_back(std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
      if (!report) {
        std::fprintf(stderr, "validate failed: %s\n", report.error().message.c_str());
        return 1;
      }
      last = std::move(*report);
    }
    std::size_t nested = 0;
    for (const auto& s : last.shells) nested += s.enclosed_by >= 0;
    fmt::print(
        "validate, {:<26} {} shells, {} triangles: median {:.3f} s (min {:.3f}, max {:.3f}, {} runs); "
        "{} nested, {} void, {} not checked; verdict {}\n",
        exact ? "with self-intersections:" : "topology and nesting:", last.shells.size(), last.triangles,
        median(times), *std::min_element(times.begin(), times.end()),
        *std::max_element(times.begin(), times.end()), runs, nested, last.internal_voids,
        last.nesting_unchecked, core::to_string(last.verdict));
  }
  return 0;
}
