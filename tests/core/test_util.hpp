#pragma once
// Helpers shared by the core tests: model paths, meshes built in code.

#include <filesystem>
#include <string>

#include <moldcell/core/mesh.hpp>

namespace moldcell::test {

inline std::filesystem::path models_dir() { return MOLDCELL_MODELS_DIR; }
inline std::filesystem::path model(const std::string& rel) { return models_dir() / rel; }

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

}  // namespace moldcell::test
