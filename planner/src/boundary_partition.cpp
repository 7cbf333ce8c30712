#include <moldcell/planner/boundary_partition.hpp>

#include <algorithm>
#include <queue>
#include <unordered_map>

#include <moldcell/core/error.hpp>

namespace moldcell::planner {

std::vector<std::uint8_t> partition_boundary(const std::vector<core::Vec3>& points,
                                             const std::vector<std::array<std::uint32_t, 3>>& hull_faces,
                                             const core::Vec3& d1, const core::Vec3& d2) {
  const auto nf = hull_faces.size();
  MOLDCELL_ASSERT(nf >= 2);
  std::vector<core::Vec3> normal(nf);
  for (std::size_t f = 0; f < nf; ++f) {
    const auto& t = hull_faces[f];
    normal[f] = core::normalized(core::cross(points[t[1]] - points[t[0]], points[t[2]] - points[t[0]]));
  }
  // Face adjacency over shared edges.
  std::vector<std::array<std::uint32_t, 3>> neighbour(nf, {UINT32_MAX, UINT32_MAX, UINT32_MAX});
  {
    std::unordered_map<std::uint64_t, std::uint32_t> open;
    open.reserve(nf * 2);
    for (std::uint32_t f = 0; f < nf; ++f)
      for (int k = 0; k < 3; ++k) {
        const auto a = hull_faces[f][k], b = hull_faces[f][(k + 1) % 3];
        const std::uint64_t key = (std::uint64_t{std::min(a, b)} << 32) | std::max(a, b);
        auto [it, fresh] = open.try_emplace(key, f * 3 + k);
        if (!fresh) {
          const auto g = it->second / 3, kg = it->second % 3;
          neighbour[f][k] = g;
          neighbour[g][kg] = f;
        }
      }
  }
  const core::Vec3 dirs[2] = {d1, d2};
  std::vector<std::uint8_t> side(nf, 0);
  // Priority: alignment of the candidate face with its region's direction; ties by face id.
  using Entry = std::tuple<double, std::uint32_t, std::uint8_t>;
  std::priority_queue<Entry> queue;
  for (std::uint8_t s = 0; s < 2; ++s) {
    std::uint32_t best = 0;
    for (std::uint32_t f = 1; f < nf; ++f)
      if (core::dot(normal[f], dirs[s]) > core::dot(normal[best], dirs[s])) best = f;
    queue.emplace(2.0, best, static_cast<std::uint8_t>(s + 1));  // the seed goes first
  }
  while (!queue.empty()) {
    const auto [priority, f, s] = queue.top();
    queue.pop();
    if (side[f] != 0) continue;
    side[f] = s;
    for (auto g : neighbour[f])
      if (g != UINT32_MAX && side[g] == 0) queue.emplace(core::dot(normal[g], dirs[s - 1]), g, s);
  }
  for (auto& s : side)
    if (s == 0) s = 1;  // a face in a component no seed reached (not a closed connected hull)
  return side;
}

}  // namespace moldcell::planner
