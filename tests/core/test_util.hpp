#pragma once
// Helpers shared by the core tests: model paths, meshes built in code.

#include <cmath>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>

#include <unistd.h>

#include <moldcell/core/mesh.hpp>

namespace moldcell::test {

inline std::filesystem::path models_dir() {
  return MOLDCELL_MODELS_DIR;
}
inline std::filesystem::path model(const std::string& rel) {
  return models_dir() / rel;
}

/// A fresh folder under the system's temporary folder, named `prefix` and the pid, removed at the end.
struct TempDir {
  std::filesystem::path path;
  explicit TempDir(const std::string& prefix)
      : path(std::filesystem::temp_directory_path() / (prefix + std::to_string(getpid()))) {
    std::filesystem::create_directories(path);
  }
  ~TempDir() {
    std::error_code ec;
    std::filesystem::remove_all(path, ec);
  }
};

/// The whole file ("" when it cannot be read).
inline std::string slurp(const std::filesystem::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

/// Axis-aligned cube of side `s` with corner at `origin`, outward, 12 triangles.
inline core::Mesh cube(double s = 10, core::Vec3 origin = {}) {
  core::Mesh m;
  for (int i = 0; i < 8; ++i)
    m.vertices.push_back(origin + core::Vec3{(i & 1) * s, ((i >> 1) & 1) * s, ((i >> 2) & 1) * s});
  const std::uint32_t f[12][3] = {{0, 2, 1}, {1, 2, 3}, {4, 5, 6}, {5, 7, 6}, {0, 1, 4}, {1, 5, 4},
                                  {2, 6, 3}, {3, 6, 7}, {0, 4, 2}, {2, 4, 6}, {1, 3, 5}, {3, 7, 5}};
  for (auto& t : f) m.triangles.push_back({t[0], t[1], t[2]});
  return m;
}

/// UV sphere of radius r about c, outward: `segments` around the z axis, `rings` from pole to pole.
inline core::Mesh uv_sphere(double r, int segments, int rings, core::Vec3 c = {}) {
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
  return m;
}

}  // namespace moldcell::test
