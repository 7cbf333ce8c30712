#include <moldcell/planner/smoothing.hpp>

#include <algorithm>
#include <atomic>
#include <memory>

#include <fmt/format.h>

#include "membrane_topology.hpp"
#include "surface_index.hpp"

namespace moldcell::planner {

void describe(SmoothingParams& p, core::FieldVisitor& v) {
  v.field("iterations", p.iterations, {.min = 0, .max = 1000});
  v.field("damping", p.damping, {.min = 1e-6, .max = 1});
  v.field("keep_free_boundaries", p.keep_free_boundaries);
  v.field("parallel", p.parallel);
}

namespace {

enum class Role : std::uint8_t { Interior, Polyline, Trace, Corner };

// 0 free, 1 on M, 2 on ∂H.
int surface_of(std::uint8_t constraint) {
  if (constraint == std::uint8_t(MembranePoint::Object)) return 1;
  if (constraint == std::uint8_t(MembranePoint::Hull)) return 2;
  return 0;
}

}  // namespace

core::Result<SmoothingStats> smooth_membranes(MembraneSurface& surface, const core::Mesh& object,
                                              const core::Mesh& hull, const SmoothingParams& params,
                                              core::Progress* progress) {
  using core::ErrorCode;
  if (params.iterations < 0 || params.iterations > 1000)
    return core::fail(ErrorCode::InvalidArgument,
                      fmt::format("smoothing: iterations = {} is outside [0, 1000]", params.iterations));
  if (!(params.damping > 0 && params.damping <= 1))
    return core::fail(ErrorCode::InvalidArgument,
                      fmt::format("smoothing: damping = {} is outside (0, 1]", params.damping));
  const std::size_t nv = surface.points.size();
  if (surface.face_kind.size() != surface.faces.size() || surface.point_constraint.size() != nv)
    return core::fail(ErrorCode::InvalidArgument,
                      "smoothing: the membrane arrays do not match its faces and points");
  for (const auto& t : surface.faces)
    for (auto i : t)
      if (i >= nv)
        return core::fail(ErrorCode::InvalidArgument,
                          fmt::format("smoothing: a face has the out-of-range index {}", i));

  bool need[3] = {false, false, false};
  for (auto c : surface.point_constraint) need[surface_of(c)] = true;
  if (need[1] && object.empty())
    return core::fail(ErrorCode::InvalidArgument,
                      "smoothing: the membranes reach M but the object mesh is empty");
  if (need[2] && hull.empty())
    return core::fail(ErrorCode::InvalidArgument,
                      "smoothing: the membranes reach the hull but the hull mesh is empty");
  std::unique_ptr<SurfaceIndex> index[3];
  if (need[1]) index[1] = std::make_unique<SurfaceIndex>(object);
  if (need[2]) index[2] = std::make_unique<SurfaceIndex>(hull);

  const auto topo = detail::build_topology(surface.faces, nv, surface.face_kind, params.parallel);
  const auto& constraint = surface.point_constraint;

  // Classify the vertices (see the header).
  std::vector<Role> role(nv, Role::Corner);
  std::vector<std::array<std::uint32_t, 2>> along(nv);
  detail::for_range(nv, params.parallel, [&](std::size_t begin, std::size_t end) {
    for (std::size_t v = begin; v < end; ++v) {
      const int s = surface_of(constraint[v]);
      const auto k0 = topo.ring_begin(v), k1 = topo.ring_end(v);
      if (k0 == k1) continue;  // isolated: a corner
      int features = 0, on_surface = 0;
      bool free_boundary = false;
      std::array<std::uint32_t, 2> line{};
      for (auto k = k0; k < k1; ++k) {
        if (!topo.ring_feature[k]) continue;
        const auto w = topo.ring[k];
        const bool trace = s != 0 && topo.ring_faces[k] == 1 && surface_of(constraint[w]) == s;
        if (s != 0 && !trace) {
          features = 3;  // an inner feature line ends here
          break;
        }
        free_boundary = free_boundary || topo.ring_faces[k] == 1;
        if (features < 2) line[features] = w;
        ++features;
        on_surface += trace;
      }
      along[v] = line;
      if (s != 0) {
        role[v] = features == 2 && on_surface == 2 ? Role::Trace : Role::Corner;
      } else if (features == 0) {
        role[v] = Role::Interior;
      } else if (features == 2 && !(free_boundary && params.keep_free_boundaries)) {
        role[v] = Role::Polyline;
      }
    }
  });

  SmoothingStats stats;
  for (auto r : role) {
    stats.interior_points += r == Role::Interior;
    stats.polyline_points += r == Role::Polyline;
    stats.trace_points += r == Role::Trace;
    stats.corner_points += r == Role::Corner;
  }

  auto& pos = surface.points;
  // Per vertex on M or ∂H: the face of its last projection, the hint for the next query (its
  // position is the point that projection returned).
  std::vector<std::uint32_t> hint_face(nv, 0);
  std::atomic<double> max_moved{0.0};
  auto record_move = [&](double local) {
    double seen = max_moved.load(std::memory_order_relaxed);
    while (local > seen && !max_moved.compare_exchange_weak(seen, local, std::memory_order_relaxed)) {
    }
  };
  // First, every vertex on M or ∂H onto it.
  detail::for_range(nv, params.parallel, [&](std::size_t begin, std::size_t end) {
    double local = 0;
    for (std::size_t v = begin; v < end; ++v) {
      const int s = surface_of(constraint[v]);
      if (!s) continue;
      const auto c = index[s]->closest(pos[v]);
      local = std::max(local, core::norm(c.point - pos[v]));
      pos[v] = c.point;
      hint_face[v] = c.face;
    }
    record_move(local);
  });

  std::vector<core::Vec3> next(pos);
  const double lambda = params.damping;
  for (int it = 0; it < params.iterations; ++it) {
    if (progress) {
      if (progress->cancelled()) return core::fail(ErrorCode::Cancelled, "smoothing: cancelled");
      progress->update("smoothing", double(it) / params.iterations);
    }
    // 1. Polylines, re-projected onto M or ∂H.
    detail::for_range(nv, params.parallel, [&](std::size_t begin, std::size_t end) {
      double local = 0;
      for (std::size_t v = begin; v < end; ++v) {
        if (role[v] != Role::Polyline && role[v] != Role::Trace) {
          next[v] = pos[v];
          continue;
        }
        const auto& [a, b] = along[v];
        core::Vec3 q = pos[v] + ((pos[a] + pos[b]) * 0.5 - pos[v]) * lambda;
        if (role[v] == Role::Trace) {
          const int s = surface_of(constraint[v]);
          const auto c = index[s]->closest(q, SurfaceIndex::Closest{pos[v], hint_face[v]});
          local = std::max(local, core::norm(c.point - q));
          q = c.point;
          hint_face[v] = c.face;
        }
        next[v] = q;
      }
      record_move(local);
    });
    pos.swap(next);
    // 2. Interior vertices, polylines fixed.
    detail::for_range(nv, params.parallel, [&](std::size_t begin, std::size_t end) {
      for (std::size_t v = begin; v < end; ++v) {
        if (role[v] != Role::Interior) {
          next[v] = pos[v];
          continue;
        }
        core::Vec3 sum;
        const auto k0 = topo.ring_begin(v), k1 = topo.ring_end(v);
        for (auto k = k0; k < k1; ++k) sum += pos[topo.ring[k]];
        next[v] = pos[v] + (sum / double(k1 - k0) - pos[v]) * lambda;
      }
    });
    pos.swap(next);
  }
  stats.max_projection_mm = max_moved.load();
  if (progress) progress->update("smoothing", 1.0);
  return stats;
}

}  // namespace moldcell::planner
