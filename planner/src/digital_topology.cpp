#include "digital_topology.hpp"

#include <array>
#include <bit>
#include <cstdlib>
#include <utility>

namespace moldcell::planner::topology {

namespace {

constexpr int kCentre = 13;

struct Tables {
  std::array<std::uint32_t, 27> adj26{}, adj6{};
  std::uint32_t n18 = 0, n6 = 0;
  Tables() {
    for (int a = 0; a < 27; ++a) {
      const int ax = a % 3, ay = a / 3 % 3, az = a / 9;
      const int nonzero = (ax != 1) + (ay != 1) + (az != 1);
      if (a != kCentre && nonzero <= 2) n18 |= 1u << a;
      if (nonzero == 1) n6 |= 1u << a;
      for (int b = 0; b < 27; ++b) {
        if (a == b) continue;
        const int dx = std::abs(ax - b % 3), dy = std::abs(ay - b / 3 % 3), dz = std::abs(az - b / 9);
        if (dx <= 1 && dy <= 1 && dz <= 1) adj26[a] |= 1u << b;
        if (dx + dy + dz == 1) adj6[a] |= 1u << b;
      }
    }
  }
};

const Tables& tables() {
  static const Tables t;
  return t;
}

// The bits of `set` connected to `start` through `adj`.
std::uint32_t flood(std::uint32_t set, int start, const std::array<std::uint32_t, 27>& adj) {
  std::uint32_t reached = 1u << start, frontier = reached;
  while (frontier) {
    std::uint32_t next = 0;
    for (std::uint32_t f = frontier; f; f &= f - 1) next |= adj[std::countr_zero(f)];
    next &= set & ~reached;
    reached |= next;
    frontier = next;
  }
  return reached;
}

// Calls f(index) for every 26-neighbour of cell c inside the grid.
template <class F>
void for_each_neighbour(const VoxelGrid& g, std::size_t c, F&& f) {
  const auto nx = static_cast<std::size_t>(g.n[0]), nxy = nx * g.n[1];
  const int i = static_cast<int>(c % nx), j = static_cast<int>(c / nx % g.n[1]),
            k = static_cast<int>(c / nxy);
  for (int dz = -1; dz <= 1; ++dz)
    for (int dy = -1; dy <= 1; ++dy)
      for (int dx = -1; dx <= 1; ++dx) {
        const int x = i + dx, y = j + dy, z = k + dz;
        if ((dx | dy | dz) == 0 || x < 0 || y < 0 || z < 0 || x >= g.n[0] || y >= g.n[1] || z >= g.n[2])
          continue;
        f(g.at(x, y, z));
      }
}

}  // namespace

bool simple_26_6(std::uint32_t neighbours) {
  const Tables& t = tables();
  const std::uint32_t object = neighbours & ~(1u << kCentre) & ((1u << 27) - 1);
  if (!object) return false;  // an isolated voxel: adding it makes a component
  if (flood(object, std::countr_zero(object), t.adj26) != object) return false;
  const std::uint32_t background = ~neighbours & t.n18;
  std::uint32_t faces = background & t.n6;
  if (!faces) return false;  // fully surrounded: adding it closes a cavity
  const std::uint32_t first = flood(background, std::countr_zero(faces), t.adj6);
  return (faces & ~first) == 0;
}

std::uint32_t neighbourhood(const VoxelGrid& mask, int i, int j, int k) {
  std::uint32_t bits = 0;
  for (int dz = -1; dz <= 1; ++dz)
    for (int dy = -1; dy <= 1; ++dy)
      for (int dx = -1; dx <= 1; ++dx) {
        const int x = i + dx, y = j + dy, z = k + dz;
        if (x < 0 || y < 0 || z < 0 || x >= mask.n[0] || y >= mask.n[1] || z >= mask.n[2]) continue;
        if (mask.inside[mask.at(x, y, z)]) bits |= 1u << ((dx + 1) + 3 * (dy + 1) + 9 * (dz + 1));
      }
  return bits;
}

VoxelGrid grow_ball(const VoxelGrid& solid, const std::vector<std::uint16_t>& priority) {
  VoxelGrid ball;
  for (int a = 0; a < 3; ++a) ball.n[a] = solid.n[a];
  ball.inside.assign(solid.size(), 0);
  std::size_t seed = solid.size();
  for (std::size_t c = 0; c < solid.size(); ++c)
    if (solid.inside[c] && (seed == solid.size() || priority[c] > priority[seed])) seed = c;
  if (seed == solid.size()) return ball;
  // One byte per voxel (solid, in the ball, queued), and the 27 neighbours' index offsets for
  // voxels off the grid's faces, which need no bounds checks.
  enum : std::uint8_t { Solid = 1, Ball = 2, Queued = 4 };
  std::vector<std::uint8_t> state(solid.size());
  for (std::size_t c = 0; c < solid.size(); ++c) state[c] = solid.inside[c] ? Solid : 0;
  const auto nx = static_cast<std::size_t>(solid.n[0]), nxy = nx * solid.n[1];
  std::array<std::ptrdiff_t, 27> offset{};
  for (int b = 0; b < 27; ++b)
    offset[b] = (b % 3 - 1) + (b / 3 % 3 - 1) * static_cast<std::ptrdiff_t>(nx) +
                (b / 9 - 1) * static_cast<std::ptrdiff_t>(nxy);
  auto interior = [&](std::size_t c) {
    const int i = static_cast<int>(c % nx), j = static_cast<int>(c / nx % solid.n[1]),
              k = static_cast<int>(c / nxy);
    return i > 0 && j > 0 && k > 0 && i < solid.n[0] - 1 && j < solid.n[1] - 1 && k < solid.n[2] - 1;
  };
  // A bucket queue over the priorities; `top` never lies below a non-empty bucket.
  std::vector<std::vector<std::size_t>> buckets(static_cast<std::size_t>(priority[seed]) + 1);
  std::vector<std::size_t> head(buckets.size(), 0);
  std::size_t top = 0;
  auto offer = [&](std::size_t d) {
    if ((state[d] & (Solid | Ball | Queued)) != Solid) return;
    state[d] |= Queued;
    const std::size_t b = std::min<std::size_t>(priority[d], buckets.size() - 1);
    buckets[b].push_back(d);
    top = std::max(top, b);
  };
  auto push_neighbours = [&](std::size_t c) {
    if (interior(c)) {
      for (int b = 0; b < 27; ++b)
        if (b != kCentre) offer(static_cast<std::size_t>(static_cast<std::ptrdiff_t>(c) + offset[b]));
    } else {
      for_each_neighbour(solid, c, offer);
    }
  };
  auto ball_bits = [&](std::size_t c) {
    if (!interior(c))
      return neighbourhood(ball, static_cast<int>(c % nx), static_cast<int>(c / nx % solid.n[1]),
                           static_cast<int>(c / nxy));
    std::uint32_t bits = 0;
    for (int b = 0; b < 27; ++b)
      if (state[static_cast<std::size_t>(static_cast<std::ptrdiff_t>(c) + offset[b])] & Ball) bits |= 1u << b;
    return bits;
  };
  auto join = [&](std::size_t c) {
    state[c] |= Ball;
    ball.inside[c] = 1;
    push_neighbours(c);
  };
  join(seed);
  while (true) {
    while (head[top] == buckets[top].size() && top > 0) {
      buckets[top].clear();
      head[top] = 0;
      --top;
    }
    if (head[top] == buckets[top].size()) break;
    const std::size_t c = buckets[top][head[top]++];
    state[c] &= static_cast<std::uint8_t>(~Queued);
    if (!simple_26_6(ball_bits(c))) continue;  // queued again when a neighbour joins
    join(c);
  }
  return ball;
}

std::vector<int> components_26(const VoxelGrid& mask, int* count) {
  std::vector<int> id(mask.size(), -1);
  int next = 0;
  std::vector<std::size_t> stack;
  for (std::size_t s = 0; s < mask.size(); ++s) {
    if (!mask.inside[s] || id[s] >= 0) continue;
    id[s] = next;
    stack.push_back(s);
    while (!stack.empty()) {
      const std::size_t c = stack.back();
      stack.pop_back();
      for_each_neighbour(mask, c, [&](std::size_t d) {
        if (!mask.inside[d] || id[d] >= 0) return;
        id[d] = next;
        stack.push_back(d);
      });
    }
    ++next;
  }
  if (count) *count = next;
  return id;
}

}  // namespace moldcell::planner::topology
